//! The portable f32 kernels: plain Rust over `f32::mul_add`, for every CPU.
//! They define the two summation orders (the parent module's docs) by the
//! most direct code that has them, and are the reference the vector paths
//! are tested against; on x86-64 with FMA the same code is also compiled
//! with AVX2 and FMA enabled (the bits are those of the scalar operations
//! either way: vectorising an element-wise `mul_add` reorders nothing).

use super::{Raw, SCRATCH, lines};

/// Lanes of the dot kernel's partial sums (`p ≡ l (mod 16)` in lane `l`).
pub(super) const DOT_LANES: usize = 16;

/// The dot kernel's reduction of its 16 lane sums: halves added lane by
/// lane, 16 → 8 → 4 → 2 → 1 (what `_mm512_reduce_add_ps` computes, and the
/// AVX2 kernel with its two 8-lane halves).
#[inline(always)]
pub(super) fn reduce16(x: [f32; DOT_LANES]) -> f32 {
    let s8: [f32; 8] = std::array::from_fn(|i| x[i] + x[i + 8]);
    let s4: [f32; 4] = std::array::from_fn(|i| s8[i] + s8[i + 4]);
    let s2: [f32; 2] = std::array::from_fn(|i| s4[i] + s4[i + 2]);
    s2[0] + s2[1]
}

/// The fused epilogue's ReLU: `max(x, 0)` with zero as the second operand
/// (`maxps`: zero for NaN and for −0), as the vector kernels compute it.
#[inline(always)]
pub(super) fn relu(x: f32) -> f32 {
    if x > 0.0 { x } else { 0.0 }
}

/// The broadcast order: `c[i, j] = act(((c₀ + a[i,0]·b[0,j]) + a[i,1]·b[1,j])
/// + … + bias[j])`, one FMA per term in the order `p = 0, 1, …`, `c₀` the
/// old value when `accumulate` else `+0`, then the fused bias and ReLU if
/// given. Any strides of `A`, `B` and `C`.
///
/// # Safety
/// `a`, `b` readable and `c` writable (and self-disjoint) at every element
/// of their `m × k`, `k × n`, `m × n` shapes; the bias has `n` elements.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(super) unsafe fn bcast_body(
    m: usize,
    k: usize,
    n: usize,
    a: Raw,
    b: Raw,
    c: *mut f32,
    (crs, ccs): (usize, usize),
    accumulate: bool,
    fused: Option<(*const f32, bool)>,
) {
    SCRATCH.with_borrow_mut(|s| {
        // `B` packed row-major and one row of accumulators, so that the inner
        // loop runs over contiguous memory.
        let pb = lines(&mut s.b, k * n + n);
        // SAFETY (whole body): the caller's bounds; the scratch holds
        // `k × n + n` floats.
        unsafe {
            for p in 0..k {
                for j in 0..n {
                    *pb.add(p * n + j) = *b.ptr.add(p * b.rs + j * b.cs);
                }
            }
            let bp = std::slice::from_raw_parts(pb, k * n);
            let acc = std::slice::from_raw_parts_mut(pb.add(k * n), n);
            for i in 0..m {
                for (j, x) in acc.iter_mut().enumerate() {
                    *x = if accumulate {
                        *c.add(i * crs + j * ccs)
                    } else {
                        0.0
                    };
                }
                for p in 0..k {
                    let x = *a.ptr.add(i * a.rs + p * a.cs);
                    for (s, &y) in acc.iter_mut().zip(&bp[p * n..(p + 1) * n]) {
                        *s = x.mul_add(y, *s);
                    }
                }
                if let Some((bias, with_relu)) = fused {
                    for (j, x) in acc.iter_mut().enumerate() {
                        *x += *bias.add(j);
                        if with_relu {
                            *x = relu(*x);
                        }
                    }
                }
                for (j, &x) in acc.iter().enumerate() {
                    *c.add(i * crs + j * ccs) = x;
                }
            }
        }
    });
}

/// The dot order: `c[i, j] = (c₀ +) reduce16(lane sums)`, lane `l` the FMA
/// chain over `p = l, l + 16, …` from `+0` (the last, partial step adds
/// `0 · 0` in the lanes past `k`, as a masked vector step does), `c₀` the
/// old value added once at the end when `accumulate`. Any strides.
///
/// # Safety
/// As [`bcast_body`].
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(super) unsafe fn dot_body(
    m: usize,
    k: usize,
    n: usize,
    a: Raw,
    b: Raw,
    c: *mut f32,
    (crs, ccs): (usize, usize),
    accumulate: bool,
) {
    // SAFETY (whole body): the caller's bounds.
    unsafe {
        for i in 0..m {
            for j in 0..n {
                let mut lanes = [0.0f32; DOT_LANES];
                for p0 in (0..k).step_by(DOT_LANES) {
                    for (l, s) in lanes.iter_mut().enumerate() {
                        let p = p0 + l;
                        let (x, y) = if p < k {
                            (
                                *a.ptr.add(i * a.rs + p * a.cs),
                                *b.ptr.add(p * b.rs + j * b.cs),
                            )
                        } else {
                            (0.0, 0.0)
                        };
                        *s = x.mul_add(y, *s);
                    }
                }
                let dst = c.add(i * crs + j * ccs);
                let sum = reduce16(lanes);
                *dst = if accumulate { *dst + sum } else { sum };
            }
        }
    }
}

/// [`bcast_body`] as compiled for any CPU.
///
/// # Safety
/// As [`bcast_body`].
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn bcast_gemm(
    m: usize,
    k: usize,
    n: usize,
    a: Raw,
    b: Raw,
    c: *mut f32,
    cs: (usize, usize),
    accumulate: bool,
    fused: Option<(*const f32, bool)>,
) {
    // SAFETY: the caller's contract.
    unsafe { bcast_body(m, k, n, a, b, c, cs, accumulate, fused) }
}

/// [`dot_body`] as compiled for any CPU.
///
/// # Safety
/// As [`bcast_body`].
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn dot_gemm(
    m: usize,
    k: usize,
    n: usize,
    a: Raw,
    b: Raw,
    c: *mut f32,
    cs: (usize, usize),
    accumulate: bool,
) {
    // SAFETY: the caller's contract.
    unsafe { dot_body(m, k, n, a, b, c, cs, accumulate) }
}

/// [`bcast_body`] compiled with AVX2 and FMA (the `mul_add` an instruction
/// instead of a call, the inner loop eight lanes wide).
///
/// # Safety
/// As [`bcast_body`]; the CPU has AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn bcast_gemm_fma(
    m: usize,
    k: usize,
    n: usize,
    a: Raw,
    b: Raw,
    c: *mut f32,
    cs: (usize, usize),
    accumulate: bool,
    fused: Option<(*const f32, bool)>,
) {
    // SAFETY: the caller's contract.
    unsafe { bcast_body(m, k, n, a, b, c, cs, accumulate, fused) }
}

/// [`dot_body`] compiled with AVX2 and FMA.
///
/// # Safety
/// As [`bcast_body`]; the CPU has AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn dot_gemm_fma(
    m: usize,
    k: usize,
    n: usize,
    a: Raw,
    b: Raw,
    c: *mut f32,
    cs: (usize, usize),
    accumulate: bool,
) {
    // SAFETY: the caller's contract.
    unsafe { dot_body(m, k, n, a, b, c, cs, accumulate) }
}
