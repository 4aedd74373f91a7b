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
}

/// Every measured agent.
#[derive(Clone, Debug)]
pub struct AgentBenchReport {
    /// One row per agent and size.
    pub rows: Vec<AgentBench>,
}

impl fmt::Display for AgentBenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "agent bench: one thread, f32; % peak against the single-core sgemm peak (2048³) \
             measured in alternation with each row's iterations (both means over the same seconds)"
        )?;
        writeln!(
            f,
            "{:<14}{:>10}{:>12}{:>14}{:>11}{:>9}{:>9}",
            "agent", "(s, a)", "iter/s", "GFLOP/iter", "GFLOP/s", "peak", "% peak"
        )?;
        for r in &self.rows {
            writeln!(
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
    Ok(AgentBenchReport { rows })
}
