//! `batchrl bench agent`: training iterations per second of each agent,
//! single-threaded, with the achieved GFLOP/s against this machine's
//! single-core sgemm peak measured in the same run.

use std::fmt;
use std::time::Duration;

use rand::{RngExt, SeedableRng};

use crate::agent::{Agent, AgentError, AgentRng, Dims, Transitions};

/// One agent at one size.
#[derive(Clone, Debug)]
pub struct AgentBench {
    /// Agent name.
    pub agent: String,
    /// `(state_dim, action_dim)`.
    pub dims: (usize, usize),
    /// Training iterations per second.
    pub iterations_per_s: f64,
    /// GFLOP in the matrix products of one iteration.
    pub gflop_per_iteration: f64,
    /// GFLOP in the matrix products of the same iteration in the authors'
    /// PyTorch code ([`Agent::reference_flops_per_iteration`]), if it has one.
    pub reference_gflop_per_iteration: Option<f64>,
    /// The single-core sgemm peak (GFLOP/s, 2048³) measured in alternation
    /// with this row's iterations ([`nn::bench::paired`]).
    pub peak_gflops: f64,
}

impl AgentBench {
    /// Achieved GFLOP/s.
    pub fn gflops(&self) -> f64 {
        self.gflop_per_iteration * self.iterations_per_s
    }

    /// Share of the peak sampled with this row, in per cent.
    pub fn percent_of_peak(&self) -> f64 {
        100.0 * self.gflops() / self.peak_gflops
    }

    /// The share of the peak by the reference count: the rate at which
    /// this row does the authors' code's iterations, in its GFLOP.
    pub fn reference_percent_of_peak(&self) -> Option<f64> {
        self.reference_gflop_per_iteration
            .map(|g| 100.0 * g * self.iterations_per_s / self.peak_gflops)
    }
}

/// Every measured agent.
#[derive(Clone, Debug)]
pub struct AgentBenchReport {
    /// One row per agent and size.
    pub rows: Vec<AgentBench>,
    /// [`nn::bench::fma_ceiling`], measured before the rows.
    pub fma_ceiling: Option<f64>,
}

impl fmt::Display for AgentBenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "agent bench: one thread, f32 kernels: {} on {}; % peak against the single-core sgemm peak (2048³) \
             measured in alternation with each row's iterations (both means over the same seconds)",
            nn::kernel_path(),
            nn::cpu_model()
        )?;
        writeln!(
            f,
            "GFLOP/iter: the products this code computes. ref GFLOP: those of the authors' \
             PyTorch code (sfujim/BCQ) for the same iteration, whose autograd also takes \
             gradients nothing reads (≈ 3.25 for BCQ, ≈ 0.28 for DDPG)"
        )?;
        writeln!(
            f,
            "ref %: iter/s × ref GFLOP / peak, the share of the peak the authors' code would \
             need to match this row's speed; it can pass 100%, as this code skips those products"
        )?;
        writeln!(f, "{}", nn::bench::fma_ceiling_line(self.fma_ceiling))?;
        writeln!(
            f,
            "{:<14}{:>10}{:>12}{:>14}{:>11}{:>9}{:>9}{:>11}{:>9}",
            "agent",
            "(s, a)",
            "iter/s",
            "GFLOP/iter",
            "GFLOP/s",
            "peak",
            "% peak",
            "ref GFLOP",
            "ref %"
        )?;
        for r in &self.rows {
            write!(
                f,
                "{:<14}{:>10}{:>12.1}{:>14.3}{:>11.1}{:>9.1}{:>8.1}%",
                r.agent,
                format!("({}, {})", r.dims.0, r.dims.1),
                r.iterations_per_s,
                r.gflop_per_iteration,
                r.gflops(),
                r.peak_gflops,
                r.percent_of_peak()
            )?;
            match (
                r.reference_gflop_per_iteration,
                r.reference_percent_of_peak(),
            ) {
                (Some(g), Some(p)) => writeln!(f, "{g:>11.3}{p:>8.1}%")?,
                _ => writeln!(f, "{:>11}{:>9}", "—", "—")?,
            }
        }
        Ok(())
    }
}

/// Random transitions of the given size, as a stand-in batch.
pub fn random_transitions(dims: Dims, n: usize, seed: u64) -> Transitions {
    let mut rng = AgentRng::seed_from_u64(seed);
    let max = dims.max_action as f32;
    let mut t = Transitions::new(dims.state_dim, dims.action_dim);
    let v = |k: usize, scale: f32, rng: &mut AgentRng| -> Vec<f32> {
        (0..k).map(|_| rng.random_range(-scale..scale)).collect()
    };
    for _ in 0..n {
        let (s, a, s2) = (
            v(dims.state_dim, 1.0, &mut rng),
            v(dims.action_dim, max, &mut rng),
            v(dims.state_dim, 1.0, &mut rng),
        );
        let r = rng.random_range(-1.0..1.0);
        t.push(&s, &a, r, &s2, rng.random_range(0.0..1.0) > 0.01);
    }
    t
}

/// Times `agent`'s training iterations on random data for about `budget`
/// (after a few warm-up iterations that size every buffer), in alternation
/// with products of the sgemm peak on `sampler`.
pub fn measure(
    agent: &mut dyn Agent,
    dims: Dims,
    budget: Duration,
    sampler: &mut nn::bench::PeakSampler,
) -> AgentBench {
    let data = random_transitions(dims, 10_000, 0);
    for _ in 0..3 {
        agent.train(&data);
    }
    let timed = nn::bench::paired(budget, sampler, || {
        agent.train(&data);
    });
    AgentBench {
        agent: agent.name().to_string(),
        dims: (dims.state_dim, dims.action_dim),
        iterations_per_s: timed.calls as f64 / timed.seconds,
        gflop_per_iteration: agent.flops_per_iteration() / 1e9,
        reference_gflop_per_iteration: agent.reference_flops_per_iteration().map(|f| f / 1e9),
        peak_gflops: timed.peak_gflops,
    }
}

/// Benchmarks every agent `make` builds, at Hopper (11, 3) and HalfCheetah (17, 6) sizes.
///
/// # Errors
/// If an agent cannot be built.
pub fn run(
    agents: &[&str],
    budget: Duration,
    make: impl Fn(&str, Dims, u64) -> Result<Box<dyn Agent>, AgentError>,
) -> Result<AgentBenchReport, AgentError> {
    let fma_ceiling = nn::bench::fma_ceiling(Duration::from_secs(1));
    let mut sampler = nn::bench::PeakSampler::new(2048);
    let mut rows = Vec::new();
    for &(state_dim, action_dim) in &[(11, 3), (17, 6)] {
        let dims = Dims {
            state_dim,
            action_dim,
            max_action: 1.0,
        };
        for name in agents {
            let mut agent = make(name, dims, 0)?;
            rows.push(measure(agent.as_mut(), dims, budget, &mut sampler));
        }
    }
    Ok(AgentBenchReport { rows, fma_ceiling })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dims(state_dim: usize, action_dim: usize) -> Dims {
        Dims {
            state_dim,
            action_dim,
            max_action: 1.0,
        }
    }

    fn counts(name: &str, d: Dims) -> (f64, Option<f64>) {
        let agent = crate::make_default(name, d, 0).unwrap();
        (
            agent.flops_per_iteration(),
            agent.reference_flops_per_iteration(),
        )
    }

    #[test]
    fn reference_counts_are_the_authors_code_counted_by_hand() {
        // `BCQ.py` at Hopper's sizes (s = 11, a = 3, latent 6, batch 100,
        // n = 10), 2 · rows · in · out per product, in MFLOP:
        // - VAE step: encoder 116.4 and decoder 115.5 forward; backward,
        //   the weight gradients (231.9), the encoder's input gradients
        //   above e1 (114.3), the decoder's everywhere, d1 over [s, z]
        //   whole (115.5): 693.6.
        // - Target on 1000 rows: decoder 1155, ξ 253, Q1 and Q2 503.6: 1911.6.
        // - Critic step: 2 × (25.18 forward + 25.18 weight gradients +
        //   24.06 input gradients above l1) = 148.84.
        // - Actor step: decode 115.5, ξ 25.3, Q1 25.18 forward; Q1
        //   backward 50.36 (its weight gradients too), ξ backward 50.6 (l1
        //   over [s, a] whole), into the decoder 228.45 (all but d1's input
        //   gradient): 495.39.
        let (done, reference) = counts("BCQ", dims(11, 3));
        assert_eq!(reference, Some(3_249_430_000.0));
        // What this code skips there: Q1's weight gradients (25.18), the
        // backward into the decoder (228.45), the state columns of ξ's and
        // the decoder's first-layer input gradients.
        assert!(done < 3.0e9 && done > 2.9e9, "{done}");
        // `DDPG.py` at Hopper's sizes: target 25.06 + 25.12; critic step
        // 25.12 + 25.12 + 24.24 (l2 over [h, a] whole); actor step 25.06 +
        // 25.12, then the critic's weight and input gradients (25.12 +
        // 24.24) and the actor's (25.06 + 24.18).
        let (done, reference) = counts("DDPG", dims(11, 3));
        assert_eq!(reference, Some(273_440_000.0));
        // This code skips the critic's weight gradients in the actor step,
        // and in the critic step the input gradient of the action's columns.
        assert_eq!(done, 273_440_000.0 - 25_120_000.0 - 180_000.0);
        // HalfCheetah's sizes, by the same rules.
        assert_eq!(counts("BCQ", dims(17, 6)).1, Some(3_322_870_000.0));
        assert_eq!(counts("DDPG", dims(17, 6)).1, Some(279_260_000.0));
        for name in ["DQN", "BC", "VAE-BC", "Ensemble", "TD3+BC", "IQL", "CQL"] {
            assert_eq!(counts(name, dims(11, 3)).1, None, "{name}");
        }
    }

    #[test]
    fn report_shows_the_reference_count_where_there_is_one() {
        let row = |agent: &str, reference| AgentBench {
            agent: agent.into(),
            dims: (11, 3),
            iterations_per_s: 40.0,
            gflop_per_iteration: 2.992,
            reference_gflop_per_iteration: reference,
            peak_gflops: 160.0,
        };
        let report = AgentBenchReport {
            rows: vec![row("BCQ", Some(3.24943)), row("BC", None)],
            fma_ceiling: Some(190.04),
        };
        assert_eq!(
            report.rows[0].reference_percent_of_peak(),
            Some(100.0 * 3.24943 * 40.0 / 160.0)
        );
        let text = report.to_string();
        // The rows follow the header lines, in order.
        let rows: Vec<&str> = text.lines().filter(|l| l.starts_with("BC")).collect();
        assert_eq!(rows.len(), 2, "{text}");
        assert!(
            rows[0].starts_with("BCQ ") && rows[0].contains("3.249") && rows[0].ends_with("81.2%"),
            "{text}"
        );
        assert!(
            rows[1].starts_with("BC ") && rows[1].ends_with("—"),
            "{text}"
        );
        assert!(
            text.lines()
                .any(|l| l.starts_with("FMA ceiling: 190.0 GFLOP/s")),
            "{text}"
        );
    }
}
