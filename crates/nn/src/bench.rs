//! `batchrl bench nn`: throughput of the network shapes that dominate BCQ,
//! next to this machine's single-core sgemm peak measured in the same run.

use std::fmt;
use std::time::{Duration, Instant};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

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
    /// Median wall time of one run, in seconds.
    pub seconds: f64,
}

impl BenchCase {
    /// Throughput in GFLOP/s.
    pub fn gflops(&self) -> f64 {
        self.flops / self.seconds / 1e9
    }
}

/// The results of [`run`]: the peak and every case.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchReport {
    /// The large square sgemm that defines 100 %.
    pub peak: BenchCase,
    /// The network cases.
    pub cases: Vec<BenchCase>,
}

impl fmt::Display for BenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "nn bench: f32, one thread, {}", crate::matmul::BACKEND)?;
        writeln!(
            f,
            "{:<52} {:>9} {:>10} {:>9} {:>7}",
            "case", "MFLOP", "µs/run", "GFLOP/s", "% peak"
        )?;
        let peak = self.peak.gflops();
        for c in std::iter::once(&self.peak).chain(&self.cases) {
            writeln!(
                f,
                "{:<52} {:>9.1} {:>10.1} {:>9.1} {:>6.1}%",
                c.name,
                c.flops / 1e6,
                c.seconds * 1e6,
                c.gflops(),
                100.0 * c.gflops() / peak
            )?;
        }
        Ok(())
    }
}

/// Median time of one call of `f`, from rounds that together take about `budget`.
fn time(budget: Duration, mut f: impl FnMut()) -> f64 {
    let start = Instant::now();
    f();
    let once = start.elapsed().as_secs_f64().max(1e-7);
    let rounds = 7;
    let per_round = ((budget.as_secs_f64() / rounds as f64 / once) as usize).max(1);
    let mut times: Vec<f64> = (0..rounds)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..per_round {
                f();
            }
            t.elapsed().as_secs_f64() / per_round as f64
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[rounds / 2]
}

fn filled(rows: usize, cols: usize) -> Matrix<f32> {
    Matrix::from_fn(rows, cols, |i, j| {
        ((i * 31 + j * 17) % 23) as f32 / 23.0 - 0.5
    })
}

fn mlp_cases(
    name: &str,
    arch: &MlpBuilder,
    rows: usize,
    backward: bool,
    opts: &BenchOptions,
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
    let seconds = time(opts.time_per_case, || {
        net.forward(&refs);
    });
    out.push(BenchCase {
        name: format!("{name} forward"),
        flops,
        seconds,
    });
    if backward {
        let dy = filled(rows, net.output_width());
        net.forward(&refs);
        let seconds = time(opts.time_per_case, || {
            net.backward(&dy);
        });
        out.push(BenchCase {
            name: format!("{name} backward"),
            flops: net.backward_flops(rows),
            seconds,
        });
    }
}

fn linear_cases(rows: usize, width: usize, opts: &BenchOptions, out: &mut Vec<BenchCase>) {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut layer = Linear::<f32>::new(&[width], width, &mut rng);
    let x = filled(rows, width);
    let mut y = Matrix::zeros(rows, width);
    let flops = 2.0 * (rows * width * width) as f64;
    let seconds = time(opts.time_per_case, || layer.forward(&[&x], &mut y));
    let name = format!("layer {width}→{width}, batch {rows}");
    out.push(BenchCase {
        name: format!("{name} forward"),
        flops,
        seconds,
    });
    let mut dx = vec![Matrix::zeros(rows, width)];
    let seconds = time(opts.time_per_case, || layer.backward(&[&x], &y, &mut dx));
    out.push(BenchCase {
        name: format!("{name} backward"),
        flops: 2.0 * flops,
        seconds,
    });
}

/// This machine's single-core sgemm peak: a square `n × n × n` product
/// through the networks' GEMM and through the `gemm` crate, the faster of
/// the two, each timed for about `budget`.
pub fn sgemm_peak(n: usize, budget: Duration) -> BenchCase {
    let a = filled(n, n);
    let b = filled(n, n);
    let mut c = Matrix::zeros(n, n);
    // The faster of this crate's kernels and the `gemm` crate on the square
    // product, so no network case is flattered by a slow reference.
    let mut run = |reference: bool| {
        time(budget, || {
            let av = View::new(a.as_slice(), 0, n, n, n, 1);
            let bv = View::new(b.as_slice(), 0, n, n, n, 1);
            let cv = ViewMut::new(c.as_mut_slice(), 0, n, n, n, 1);
            if reference {
                matmul_gemm_crate(cv, av, bv, false);
            } else {
                matmul(cv, av, bv, false);
            }
        })
    };
    let seconds = run(false).min(run(true));
    BenchCase {
        name: format!("sgemm {n}×{n}×{n} (peak)"),
        flops: 2.0 * (n as f64).powi(3),
        seconds,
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
    linear_cases(100, 750, opts, &mut cases);
    mlp_cases(
        &format!("VAE encoder [100,{}]→750→750", s + a_dim),
        &trunk(a_dim),
        100,
        true,
        opts,
        &mut cases,
    );
    let decoder = trunk(j).layer(a_dim, Activation::ScaledTanh(1.0));
    mlp_cases(
        &format!("VAE decoder [1000,{}]→750→750→{a_dim}", s + j),
        &decoder,
        1000,
        false,
        opts,
        &mut cases,
    );
    let critic = MlpBuilder::paper_default(&[s, a_dim], 1, Activation::Identity);
    mlp_cases(
        &format!("critic [100,{}]→400→300→1", s + a_dim),
        &critic,
        100,
        true,
        opts,
        &mut cases,
    );
    BenchReport { peak, cases }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_lists_every_case() {
        let opts = BenchOptions {
            time_per_case: Duration::from_millis(5),
            peak_size: 64,
            ..BenchOptions::default()
        };
        let report = run(&opts);
        assert_eq!(report.cases.len(), 7);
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
