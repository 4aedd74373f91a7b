//! `batchrl bench nn`: throughput of the network shapes that dominate BCQ,
//! next to this machine's single-core sgemm peak measured in the same run.

use std::fmt;
use std::time::{Duration, Instant};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::kernels::{KernelPath, kernel_path};
use crate::matmul::{View, ViewMut, matmul, matmul_gemm_crate};
use crate::{Activation, Linear, Matrix, MlpBuilder};

/// What to measure and for how long.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchOptions {
    /// Wall time spent timing each case (default 1.5 s).
    pub time_per_case: Duration,
    /// Side of the square sgemm that measures the peak (default 2048).
    pub peak_size: usize,
    /// State dimension of the benchmarked networks (default 11, Hopper).
    pub state_dim: usize,
    /// Action dimension of the benchmarked networks (default 3, Hopper).
    pub action_dim: usize,
}

impl Default for BenchOptions {
    fn default() -> Self {
        Self {
            time_per_case: Duration::from_millis(1500),
            peak_size: 2048,
            state_dim: 11,
            action_dim: 3,
        }
    }
}

/// One measured case.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchCase {
    /// What was run.
    pub name: String,
    /// Floating-point operations of one run (matrix products only).
    pub flops: f64,
    /// Mean wall time of one run, in seconds.
    pub seconds: f64,
    /// The sgemm peak (GFLOP/s) measured in alternation with this case
    /// ([`paired`]); for the peak's own row, its rate.
    pub peak_gflops: f64,
}

/// Rounds the peak's own row is timed in (its median round is reported).
pub const ROUNDS: usize = 7;

impl BenchCase {
    /// Throughput in GFLOP/s.
    pub fn gflops(&self) -> f64 {
        self.flops / self.seconds / 1e9
    }

    /// Share of the peak measured with this case, in per cent.
    pub fn percent_of_peak(&self) -> f64 {
        100.0 * self.gflops() / self.peak_gflops
    }
}

/// The results of [`run`]: the peak and every case.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchReport {
    /// The large square sgemm on its own, at the start of the run (each
    /// case's share is against the peak measured with it).
    pub peak: BenchCase,
    /// The network cases.
    pub cases: Vec<BenchCase>,
    /// [`fma_ceiling`], measured after the peak.
    pub fma_ceiling: Option<f64>,
}

/// The header line of [`fma_ceiling`]'s figure, for the bench reports.
pub fn fma_ceiling_line(ceiling: Option<f64>) -> String {
    match ceiling {
        Some(g) => format!(
            "FMA ceiling: {g:.1} GFLOP/s, this path's FMA on registers alone (no loads): no product can pass it"
        ),
        None => "FMA ceiling: none on the portable path".to_string(),
    }
}

impl fmt::Display for BenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "nn bench: f32, one thread, {}", crate::matmul::backend())?;
        writeln!(
            f,
            "% peak: against the sgemm peak measured in alternation with each case (both means over the same seconds)"
        )?;
        writeln!(f, "{}", fma_ceiling_line(self.fma_ceiling))?;
        writeln!(
            f,
            "{:<52} {:>9} {:>10} {:>9} {:>9} {:>7}",
            "case", "MFLOP", "µs/run", "GFLOP/s", "peak", "% peak"
        )?;
        for c in std::iter::once(&self.peak).chain(&self.cases) {
            writeln!(
                f,
                "{:<52} {:>9.1} {:>10.1} {:>9.1} {:>9.1} {:>6.1}%",
                c.name,
                c.flops / 1e6,
                c.seconds * 1e6,
                c.gflops(),
                c.peak_gflops,
                c.percent_of_peak()
            )?;
        }
        Ok(())
    }
}

/// The median of `xs` (the upper one of an even count).
fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

/// Median time of one call of `f` over [`ROUNDS`] rounds that together take
/// about `budget` (for the peak's own row, which has nothing to pair with).
fn time(budget: Duration, mut f: impl FnMut()) -> f64 {
    let start = Instant::now();
    f();
    let once = start.elapsed().as_secs_f64().max(1e-7);
    let per_round = ((budget.as_secs_f64() / ROUNDS as f64 / once) as usize).max(1);
    let times = (0..ROUNDS)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..per_round {
                f();
            }
            t.elapsed().as_secs_f64() / per_round as f64
        })
        .collect();
    median(times)
}

/// A function timed in alternation with the sgemm peak ([`paired`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Paired {
    /// Calls of the function.
    pub calls: u64,
    /// Seconds spent in those calls.
    pub seconds: f64,
    /// The sgemm peak over the same span (GFLOP/s): the mean rate of the
    /// faster of the two kernels the products alternated between.
    pub peak_gflops: f64,
}

/// Fewest peak products [`paired`] takes (so at least two per kernel).
pub const MIN_PEAK_PRODUCTS: u32 = 4;

/// Times `f` for about `budget` in chunks, each about as long as one peak
/// product, with a peak product before every chunk and after the last,
/// alternately through this crate's kernels and the `gemm` crate.
///
/// This machine's throughput drifts by tens of per cent within seconds (it
/// shares its cores), so a share of the peak is only meaningful when both
/// rates are taken over the same seconds: here they interleave at the
/// granularity of one product (~0.15 s at 2048³) and both are means over
/// the whole span. The faster kernel's mean is the peak, so no case is
/// flattered by a slow reference.
pub fn paired(budget: Duration, sampler: &mut PeakSampler, mut f: impl FnMut()) -> Paired {
    let start = Instant::now();
    f();
    let once = start.elapsed().as_secs_f64().max(1e-7);
    // (products, seconds) through our kernels and through the gemm crate.
    let mut kernels = [(0u32, 0.0f64); 2];
    let mut product = |kernels: &mut [(u32, f64); 2]| {
        let which = usize::from(kernels[0].0 > kernels[1].0);
        let seconds = sampler.once(which == 1);
        kernels[which].0 += 1;
        kernels[which].1 += seconds;
        seconds
    };
    let chunk = ((product(&mut kernels) / once).round() as u64).max(1);
    let (mut calls, mut seconds) = (0u64, 0.0);
    while seconds < budget.as_secs_f64() || kernels[0].0 + kernels[1].0 < MIN_PEAK_PRODUCTS {
        let t = Instant::now();
        for _ in 0..chunk {
            f();
        }
        seconds += t.elapsed().as_secs_f64();
        calls += chunk;
        product(&mut kernels);
    }
    let flops = sampler.flops();
    let peak_gflops = kernels
        .iter()
        .map(|&(n, s)| f64::from(n) * flops / s / 1e9)
        .fold(0.0, f64::max);
    Paired {
        calls,
        seconds,
        peak_gflops,
    }
}

fn filled(rows: usize, cols: usize) -> Matrix<f32> {
    Matrix::from_fn(rows, cols, |i, j| {
        ((i * 31 + j * 17) % 23) as f32 / 23.0 - 0.5
    })
}

/// Times `f` as the case `name` of `flops` per call, with the peak sampled
/// around it.
fn case(
    name: String,
    flops: f64,
    budget: Duration,
    sampler: &mut PeakSampler,
    f: impl FnMut(),
) -> BenchCase {
    let timed = paired(budget, sampler, f);
    BenchCase {
        name,
        flops,
        seconds: timed.seconds / timed.calls as f64,
        peak_gflops: timed.peak_gflops,
    }
}

fn mlp_cases(
    name: &str,
    arch: &MlpBuilder,
    rows: usize,
    // Backward too, else inference ([`crate::Mlp::predict`]).
    backward: bool,
    (budget, sampler): (Duration, &mut PeakSampler),
    out: &mut Vec<BenchCase>,
) {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let Ok(mut net) = arch.build::<f32, _>(&mut rng) else {
        return;
    };
    let inputs: Vec<Matrix<f32>> = arch
        .input_widths()
        .iter()
        .map(|&w| filled(rows, w))
        .collect();
    let refs: Vec<&Matrix<f32>> = inputs.iter().collect();
    let flops = net.forward_flops(rows);
    out.push(case(
        format!("{name} forward"),
        flops,
        budget,
        sampler,
        || {
            net.forward(&refs);
        },
    ));
    if backward {
        let dy = filled(rows, net.output_width());
        net.forward(&refs);
        let flops = net.backward_flops(rows);
        out.push(case(
            format!("{name} backward"),
            flops,
            budget,
            sampler,
            || {
                net.backward(&dy);
            },
        ));
    } else {
        // Inference as BCQ's target runs it: in row blocks, no gradients.
        out.push(case(
            format!("{name} predict"),
            flops,
            budget,
            sampler,
            || {
                net.predict(&refs);
            },
        ));
    }
}

fn linear_cases(
    rows: usize,
    width: usize,
    (budget, sampler): (Duration, &mut PeakSampler),
    out: &mut Vec<BenchCase>,
) {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut layer = Linear::<f32>::new(&[width], width, &mut rng);
    let x = filled(rows, width);
    let mut y = Matrix::zeros(rows, width);
    let flops = 2.0 * (rows * width * width) as f64;
    let name = format!("layer {width}→{width}, batch {rows}");
    out.push(case(
        format!("{name} forward"),
        flops,
        budget,
        sampler,
        || layer.forward(&[&x], &mut y),
    ));
    let mut dx = vec![Matrix::zeros(rows, width)];
    let name = format!("{name} backward");
    out.push(case(name, 2.0 * flops, budget, sampler, || {
        layer.backward(&[&x], &y, &mut dx)
    }));
}

/// This machine's single-core sgemm peak: one square `n × n × n` product,
/// through the networks' GEMM or through the `gemm` crate (see [`paired`]).
pub struct PeakSampler {
    n: usize,
    a: Matrix<f32>,
    b: Matrix<f32>,
    c: Matrix<f32>,
}

impl PeakSampler {
    /// Operands for the `n × n × n` product.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            a: filled(n, n),
            b: filled(n, n),
            c: Matrix::zeros(n, n),
        }
    }

    /// Floating-point operations of one product.
    pub fn flops(&self) -> f64 {
        let n = self.n as f64;
        2.0 * n * n * n
    }

    /// Seconds of one product, through this crate's kernels or (`reference`)
    /// the `gemm` crate.
    fn once(&mut self, reference: bool) -> f64 {
        let n = self.n;
        let t = Instant::now();
        let av = View::new(self.a.as_slice(), 0, n, n, n, 1);
        let bv = View::new(self.b.as_slice(), 0, n, n, n, 1);
        let cv = ViewMut::new(self.c.as_mut_slice(), 0, n, n, n, 1);
        if reference {
            matmul_gemm_crate(cv, av, bv, false);
        } else {
            matmul(cv, av, bv, false);
        }
        t.elapsed().as_secs_f64()
    }
}

/// The sgemm peak as a case of its own: the square product through the
/// networks' GEMM and through the `gemm` crate, the faster of the two, each
/// timed for about `budget`.
pub fn sgemm_peak(n: usize, budget: Duration) -> BenchCase {
    let mut sampler = PeakSampler::new(n);
    let ours = time(budget, || {
        sampler.once(false);
    });
    let reference = time(budget, || {
        sampler.once(true);
    });
    let seconds = ours.min(reference);
    let flops = sampler.flops();
    BenchCase {
        name: format!("sgemm {n}×{n}×{n} (peak)"),
        flops,
        seconds,
        peak_gflops: flops / seconds / 1e9,
    }
}

/// Measures the sgemm peak and the BCQ network shapes.
pub fn run(opts: &BenchOptions) -> BenchReport {
    let peak = sgemm_peak(opts.peak_size, opts.time_per_case);
    let (s, a_dim) = (opts.state_dim, opts.action_dim);
    let j = 2 * a_dim;
    let trunk = |second: usize| {
        MlpBuilder::new()
            .input_no_grad(s)
            .input_no_grad(second)
            .layer(750, Activation::Relu)
            .layer(750, Activation::Relu)
    };
    let mut cases = Vec::new();
    let mut sampler = PeakSampler::new(opts.peak_size);
    let budget = opts.time_per_case;
    linear_cases(100, 750, (budget, &mut sampler), &mut cases);
    mlp_cases(
        &format!("VAE encoder [100,{}]→750→750", s + a_dim),
        &trunk(a_dim),
        100,
        true,
        (budget, &mut sampler),
        &mut cases,
    );
    let decoder = trunk(j).layer(a_dim, Activation::ScaledTanh(1.0));
    mlp_cases(
        &format!("VAE decoder [1000,{}]→750→750→{a_dim}", s + j),
        &decoder,
        1000,
        false,
        (budget, &mut sampler),
        &mut cases,
    );
    let critic = MlpBuilder::paper_default(&[s, a_dim], 1, Activation::Identity);
    mlp_cases(
        &format!("critic [100,{}]→400→300→1", s + a_dim),
        &critic,
        100,
        true,
        (budget, &mut sampler),
        &mut cases,
    );
    let fma_ceiling = fma_ceiling(opts.time_per_case);
    BenchReport {
        peak,
        cases,
        fma_ceiling,
    }
}

/// GFLOP/s of this thread's kernel path's FMA instruction on registers
/// alone (independent chains, no loads or stores): the ceiling no product
/// on that path can pass, as against the sgemm peak, which is what a large
/// product reaches. The best of [`ROUNDS`] rounds over about `budget`;
/// `None` on the portable path, which has no vector instruction of its own.
pub fn fma_ceiling(budget: Duration) -> Option<f64> {
    let flops = budget.as_secs_f64() / ROUNDS as f64 * 1e11;
    let best = (0..ROUNDS)
        .map(|_| fma_probe_seconds(kernel_path(), flops))
        .try_fold(f64::INFINITY, |best, s| s.map(|s| best.min(s)))?;
    Some(flops / best / 1e9)
}

/// Seconds the FMA probe of `path` takes for `flops` FLOP; `None` for the
/// portable path and for a path the CPU lacks.
pub(crate) fn fma_probe_seconds(path: KernelPath, flops: f64) -> Option<f64> {
    if !path.available() {
        return None;
    }
    #[cfg(target_arch = "x86_64")]
    {
        // The probe and its FLOP per trip of the loop.
        let (probe, per_trip): (unsafe fn(usize) -> f32, f64) = match path {
            KernelPath::Avx512 => (fma_probe_avx512, 2.0 * 24.0 * 16.0),
            KernelPath::Avx2 => (fma_probe_avx2, 2.0 * 12.0 * 8.0),
            KernelPath::Portable => return None,
        };
        let trips = ((flops / per_trip) as usize).max(1);
        let t = Instant::now();
        // SAFETY: the CPU has `path` (checked above).
        std::hint::black_box(unsafe { probe(trips) });
        // Scaled to `flops` exactly, as `trips` rounds them.
        Some(t.elapsed().as_secs_f64() * flops / (trips as f64 * per_trip))
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (path, flops);
        None
    }
}

/// `unsafe fn $name(trips) -> f32`: `trips` rounds of `$chains`
/// independent FMAs on `$v` registers (`$set1`, `$fma`), then the lanes'
/// sum, so the loop is not optimised away.
macro_rules! fma_probe {
    ($(#[$doc:meta])* $name:ident, $feature:literal, $chains:literal, $v:ty, $set1:ident, $fma:ident) => {
        $(#[$doc])*
        ///
        /// # Safety
        #[doc = concat!("The CPU has `", $feature, "`.")]
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        unsafe fn $name(trips: usize) -> f32 {
            use std::arch::x86_64::*;
            let mut acc: [$v; $chains] = [$set1(1.0); $chains];
            let (b0, b1) = ($set1(0.999), $set1(1e-7));
            for _ in 0..trips {
                for x in acc.iter_mut() {
                    *x = $fma(*x, b0, b1);
                }
                std::hint::black_box(());
            }
            let lanes = std::mem::size_of::<$v>() / 4;
            acc.iter()
                .map(|x| {
                    let mut out = [0.0f32; 16];
                    // SAFETY: a vector of `lanes` ≤ 16 floats into `out`.
                    unsafe { std::ptr::copy_nonoverlapping((x as *const $v).cast::<f32>(), out.as_mut_ptr(), lanes) };
                    out.iter().sum::<f32>()
                })
                .sum()
        }
    };
}

fma_probe!(
    /// 24 chains of 16-lane FMAs (the avx512 kernel's accumulator count).
    fma_probe_avx512, "avx512f", 24, __m512, _mm512_set1_ps, _mm512_fmadd_ps
);
fma_probe!(
    /// 12 chains of 8-lane FMAs (the avx2 kernel's accumulator count).
    fma_probe_avx2, "avx2,fma", 12, __m256, _mm256_set1_ps, _mm256_fmadd_ps
);

#[cfg(test)]
mod tests {
    use super::*;

    /// Every vector path has a ceiling (a positive, finite rate); the
    /// portable path has none.
    #[test]
    fn the_fma_ceiling_is_measured_on_every_vector_path_and_on_none_other() {
        for path in crate::kernels::available_paths() {
            let ceiling = crate::with_kernel_path(path, || fma_ceiling(Duration::from_millis(20)));
            match path {
                KernelPath::Portable => assert_eq!(ceiling, None),
                _ => assert!(
                    ceiling.is_some_and(|g| g.is_finite() && g > 0.0),
                    "{path:?}"
                ),
            }
        }
        assert_eq!(
            fma_ceiling_line(Some(95.04)),
            "FMA ceiling: 95.0 GFLOP/s, this path's FMA on registers alone (no loads): no product can pass it"
        );
    }

    #[test]
    fn paired_alternates_the_two_kernels_around_every_chunk() {
        let mut sampler = PeakSampler::new(32);
        let mut calls = 0u64;
        let timed = paired(Duration::from_millis(2), &mut sampler, || {
            calls += 1;
            std::hint::black_box(&mut calls);
        });
        // Every call timed is counted, and the budget was spent in them.
        assert_eq!(
            timed.calls,
            calls - 1,
            "the first call only sizes the chunks"
        );
        assert!(timed.seconds >= 0.002 && timed.peak_gflops > 0.0);
        // With a budget of zero, the minimum of products still brackets
        // at least three chunks.
        let mut chunks = 0;
        let timed = paired(Duration::ZERO, &mut sampler, || chunks += 1);
        assert!(timed.calls >= 3 && timed.calls == chunks - 1);
    }

    #[test]
    fn report_lists_every_case() {
        let opts = BenchOptions {
            time_per_case: Duration::from_millis(5),
            peak_size: 64,
            ..BenchOptions::default()
        };
        let report = run(&opts);
        assert_eq!(report.cases.len(), 8);
        let text = report.to_string();
        assert!(
            text.contains("% peak") && text.contains("VAE decoder [1000,17]→750→750→3 forward")
        );
        assert!(
            report
                .cases
                .iter()
                .all(|c| c.seconds > 0.0 && c.flops > 0.0)
        );
    }
}
