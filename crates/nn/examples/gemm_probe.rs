use std::time::Instant;
fn mm(m: usize, k: usize, n: usize, a: &[f32], rsa: isize, csa: isize, b: &[f32], rsb: isize, csb: isize, c: &mut [f32]) {
    unsafe { matrixmultiply::sgemm(m, k, n, 1.0, a.as_ptr(), rsa, csa, b.as_ptr(), rsb, csb, 0.0, c.as_mut_ptr(), n as isize, 1) }
}
fn gm(m: usize, k: usize, n: usize, a: &[f32], rsa: isize, csa: isize, b: &[f32], rsb: isize, csb: isize, c: &mut [f32]) {
    unsafe { gemm::gemm(m, n, k, c.as_mut_ptr(), 1, n as isize, false, a.as_ptr(), csa, rsa, b.as_ptr(), csb, rsb, 0.0f32, 1.0f32, false, false, false, gemm::Parallelism::None) }
}
type F = fn(usize, usize, usize, &[f32], isize, isize, &[f32], isize, isize, &mut [f32]);
fn time(name: &str, f: F, m: usize, k: usize, n: usize, at: bool, bt: bool) {
    let a: Vec<f32> = (0..m * k).map(|i| (i % 7) as f32 * 0.1).collect();
    let b: Vec<f32> = (0..k * n).map(|i| (i % 5) as f32 * 0.1).collect();
    let mut c = vec![0f32; m * n];
    let (rsa, csa) = if at { (1, m as isize) } else { (k as isize, 1) };
    let (rsb, csb) = if bt { (1, k as isize) } else { (n as isize, 1) };
    let flop = 2.0 * (m * k * n) as f64;
    let reps = ((3e9 / flop) as usize).max(3);
    for _ in 0..2 { f(m, k, n, &a, rsa, csa, &b, rsb, csb, &mut c); }
    let t = Instant::now();
    for _ in 0..reps { f(m, k, n, &a, rsa, csa, &b, rsb, csb, &mut c); }
    let s = t.elapsed().as_secs_f64();
    println!("{name:5} m{m:5} k{k:5} n{n:5} at{at:1} bt{bt:1}: {:7.1} GFLOP/s", flop * reps as f64 / s / 1e9);
}
fn gm_sw(m: usize, k: usize, n: usize, a: &[f32], rsa: isize, csa: isize, b: &[f32], rsb: isize, csb: isize, c: &mut [f32]) {
    // C^T = B^T A^T : m'=n, n'=m, A'=B^T (rs=csb, cs=rsb), B'=A^T (rs=csa, cs=rsa), C^T (rs=1, cs=n)
    unsafe { gemm::gemm(n, m, k, c.as_mut_ptr(), n as isize, 1, false, b.as_ptr(), rsb, csb, a.as_ptr(), rsa, csa, 0.0f32, 1.0f32, false, false, false, gemm::Parallelism::None) }
}
fn main() {
    let shapes = [
        (1024, 1024, 1024, false, false),
        (2048, 2048, 2048, false, false),
        (100, 750, 750, false, true),   // fwd y = x W^T
        (100, 750, 750, false, false),  // bwd dx = dy W
        (750, 100, 750, true, false),   // bwd dW = dy^T x
        (100, 14, 750, false, true),
        (750, 100, 14, true, false),
        (1000, 750, 750, false, true),
        (1000, 17, 750, false, true),
        (1000, 750, 3, false, true),
    ];
    for &(m, k, n, at, bt) in &shapes {
        time("mm", mm, m, k, n, at, bt);
        time("gemm", gm, m, k, n, at, bt);
        time("gmsw", gm_sw, m, k, n, at, bt);
    }
}
