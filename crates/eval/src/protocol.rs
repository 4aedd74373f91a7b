//! The paper's evaluation protocol (SPEC.md §5, supplementary §F): returns of
//! noise-free episodes, value estimates on batch pairs, and Monte Carlo true
//! values from restored batch states, each run side by side through
//! [`VecEnv`] with one batched policy call per step.

use agents::{Agent, AgentRng};
use batch_gen::{BatchError, BatchFile, Rollouts, episode_returns, eval_reset_seeds, mean_std};
use mjenv::{EnvError, VecEnv};
use nn::Matrix;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

/// Cadences and counts of the evaluation; the defaults are SPEC.md §5's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// Training iterations between evaluations of the return (5000; also at 0).
    pub every: u64,
    /// Noise-free episodes per evaluation (10).
    pub episodes: usize,
    /// Training iterations between value estimates (2500).
    pub value_every: u64,
    /// Batch pairs averaged by a value estimate (100).
    pub value_samples: usize,
    /// Batch pairs rolled out for the Monte Carlo true value at every evaluation (100).
    pub mc_samples: usize,
    /// Discount of the true value (0.99, the agents' γ).
    pub gamma: f64,
    /// Training iterations per logged loss: the mean over each window (1000).
    pub loss_every: u64,
    /// Where value estimates and true values draw their pairs on a
    /// concurrent batch (other batches: the same either way).
    #[serde(skip_serializing_if = "PairSource::is_batch")]
    pub pairs: PairSource,
}

/// The transitions a value estimate's and a true value's pairs are drawn
/// from. They differ only on a concurrent batch, whose agent trains on a
/// growing prefix of the behavioural buffer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PairSource {
    /// The whole batch, SPEC.md §5's "sampled from the batch": one
    /// distribution of pairs at every evaluation (the default).
    #[default]
    Batch,
    /// The prefix the agent has trained on so far, the buffer as it stood
    /// (at iteration 0, the one its first iteration samples).
    Seen,
}

impl PairSource {
    fn is_batch(&self) -> bool {
        *self == PairSource::Batch
    }

    /// How many of a batch's first transitions the pairs come from, when
    /// the agent has trained on the first `seen` of its `len`.
    pub fn pool(self, seen: usize, len: usize) -> usize {
        match self {
            PairSource::Batch => len,
            PairSource::Seen => seen,
        }
    }
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            every: 5000,
            episodes: 10,
            value_every: 2500,
            value_samples: 100,
            mc_samples: 100,
            gamma: 0.99,
            loss_every: 1000,
            pairs: PairSource::Batch,
        }
    }
}

impl EvalConfig {
    /// Checks every value; returns the first impossible one as `(key, reason)`.
    pub fn check(&self) -> Result<(), (&'static str, &'static str)> {
        let positive = "must be at least 1";
        if self.every == 0 {
            return Err(("every", positive));
        }
        if self.episodes == 0 {
            return Err(("episodes", positive));
        }
        if self.value_every == 0 {
            return Err(("value_every", positive));
        }
        if self.value_samples == 0 {
            return Err(("value_samples", positive));
        }
        if self.mc_samples == 0 {
            return Err(("mc_samples", positive));
        }
        if self.loss_every == 0 {
            return Err(("loss_every", positive));
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(("gamma", "must lie in [0, 1]"));
        }
        Ok(())
    }
}

/// Errors of an evaluation.
#[derive(Debug, thiserror::Error)]
pub enum ProtocolError {
    /// The env could not be made or a state not restored.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The batch's states could not be read.
    #[error(transparent)]
    Batch(#[from] BatchError),
}

/// A Monte Carlo estimate of the true value of batch pairs under the current policy.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MonteCarlo {
    /// Mean discounted return.
    pub mean: f64,
    /// Its standard deviation over the pairs.
    pub std: f64,
    /// Pairs rolled out.
    pub n: usize,
    /// Env steps the rollouts took.
    pub env_steps: usize,
}

/// Evaluates one run: owns the evaluation envs and the generator that draws
/// batch pairs (seeded from the run seed, so a run's evaluations are
/// reproducible and resumable).
pub struct Evaluator {
    config: EvalConfig,
    seed: u64,
    returns_env: VecEnv,
    mc_env: VecEnv,
    rng: AgentRng,
    rollouts: Rollouts,
    states: Vec<f64>,
    s: Matrix<f32>,
    a: Matrix<f32>,
}

impl Evaluator {
    /// The evaluator of the run seeded `seed` on `env`.
    ///
    /// # Errors
    /// If the env cannot be made.
    pub fn new(env: &str, seed: u64, config: &EvalConfig) -> Result<Self, ProtocolError> {
        let mut rng = AgentRng::seed_from_u64(seed);
        rng.set_stream(11);
        Ok(Evaluator {
            config: config.clone(),
            seed,
            returns_env: VecEnv::new(env, config.episodes)?,
            mc_env: VecEnv::new(env, config.mc_samples)?,
            rng,
            rollouts: Rollouts::default(),
            states: Vec::new(),
            s: Matrix::zeros(0, 0),
            a: Matrix::zeros(0, 0),
        })
    }

    /// The pair-sampling generator (saved in checkpoints).
    pub fn rng(&self) -> &AgentRng {
        &self.rng
    }

    /// Restores the pair-sampling generator.
    pub fn set_rng(&mut self, rng: AgentRng) {
        self.rng = rng;
    }

    /// Undiscounted returns of the evaluation episodes (the same start states
    /// at every evaluation of the run: reset seeds from `seed + 100`).
    pub fn returns(&mut self, agent: &mut dyn Agent) -> Vec<f64> {
        let seeds = eval_reset_seeds(self.seed, self.config.episodes);
        episode_returns(&mut self.returns_env, agent, &seeds)
    }

    /// `n` indices drawn uniformly from the batch's first `len` transitions.
    fn draw(&mut self, len: usize, n: usize) -> Vec<usize> {
        (0..n).map(|_| self.rng.random_range(0..len)).collect()
    }

    /// Mean of the agent's Q(s, a) over `value_samples` pairs drawn from the
    /// batch's first `len` transitions (`None` for agents without a critic;
    /// the pairs are drawn anyway, so every agent's evaluations see the same
    /// pairs).
    ///
    /// # Panics
    /// If `len` is 0 or exceeds the batch.
    pub fn value_estimate(
        &mut self,
        agent: &mut dyn Agent,
        batch: &BatchFile,
        len: usize,
    ) -> Option<f64> {
        assert!(len <= batch.buffer().len(), "pairs beyond the batch");
        let idx = self.draw(len, self.config.value_samples);
        let b = batch.buffer();
        self.s.resize(idx.len(), b.obs_dim());
        self.a.resize(idx.len(), b.action_dim());
        for (r, &i) in idx.iter().enumerate() {
            self.s.row_mut(r).copy_from_slice(b.obs(i));
            self.a.row_mut(r).copy_from_slice(b.action(i));
        }
        let q = agent.value(&self.s, &self.a)?;
        Some(q.as_slice().iter().map(|&v| f64::from(v)).sum::<f64>() / idx.len() as f64)
    }

    /// The Monte Carlo true value (SPEC.md §5): `mc_samples` pairs drawn from
    /// the batch's first `len` transitions; each pair's physics state is restored (with its step index,
    /// so the time limit stays `max_steps − t` away), its action taken, then the
    /// current policy followed to a terminal or the time limit; the discounted
    /// return, all pairs rolled out side by side.
    ///
    /// # Errors
    /// If a state cannot be read or restored.
    pub fn true_value(
        &mut self,
        agent: &mut dyn Agent,
        batch: &BatchFile,
        len: usize,
    ) -> Result<MonteCarlo, ProtocolError> {
        assert!(len <= batch.buffer().len(), "pairs beyond the batch");
        let idx = self.draw(len, self.config.mc_samples);
        self.true_value_of(agent, batch, &idx)
    }

    /// [`Evaluator::true_value`] of the given batch pairs (at most `mc_samples`).
    ///
    /// # Errors
    /// If a state cannot be read or restored.
    ///
    /// # Panics
    /// If more pairs are given than there are rollout envs.
    pub fn true_value_of(
        &mut self,
        agent: &mut dyn Agent,
        batch: &BatchFile,
        idx: &[usize],
    ) -> Result<MonteCarlo, ProtocolError> {
        let n = self.mc_env.len();
        assert!(idx.len() <= n, "{} pairs for {n} rollout envs", idx.len());
        let d = batch.header().dims.state;
        self.states.resize(idx.len() * d, 0.0);
        batch.read_states(idx, &mut self.states)?;
        let b = batch.buffer();
        let act = self.mc_env.spec().act_dim;
        let mut first = vec![0.0; n * act];
        for (k, &i) in idx.iter().enumerate() {
            self.mc_env
                .restore(k, &self.states[k * d..(k + 1) * d], b.t(i) as usize)?;
            for (dst, &x) in first[k * act..(k + 1) * act].iter_mut().zip(b.action(i)) {
                *dst = f64::from(x);
            }
        }
        let mut returns = vec![0.0; n];
        let mut steps = 0;
        for (k, step) in self.mc_env.step(&first).iter().enumerate() {
            if let Some(step) = step {
                returns[k] = step.reward;
                steps += 1;
            }
        }
        let mut tail = vec![0.0; n];
        steps += self
            .rollouts
            .run(&mut self.mc_env, agent, self.config.gamma, &mut tail);
        let returns: Vec<f64> = returns
            .iter()
            .zip(&tail)
            .take(idx.len())
            .map(|(r, t)| r + self.config.gamma * t)
            .collect();
        let (mean, std) = mean_std(&returns);
        Ok(MonteCarlo {
            mean,
            std,
            n: idx.len(),
            env_steps: steps,
        })
    }
}
