//! The [`Agent`] trait the rest of batchrl drives, and what it exchanges:
//! mini-batches drawn by a [`Sampler`], losses, checkpoints.

use nn::{Checkpoint, CheckpointError, Matrix};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The random generator of every agent: seeded, version-stable, and its
/// position can be saved and restored exactly.
pub type AgentRng = ChaCha8Rng;

/// One mini-batch of transitions, one row per transition, as `f32` matrices.
#[derive(Clone, Debug, Default)]
pub struct MiniBatch {
    /// States s, `n × state_dim`.
    pub state: Matrix<f32>,
    /// Actions a, `n × action_dim`.
    pub action: Matrix<f32>,
    /// Rewards r, `n × 1`.
    pub reward: Matrix<f32>,
    /// Next states s', `n × state_dim`.
    pub next_state: Matrix<f32>,
    /// 0 for a true terminal (the bootstrap is cut), else 1; `n × 1`.
    pub not_done: Matrix<f32>,
}

impl MiniBatch {
    /// Resizes every matrix for `n` transitions of the given dimensions.
    pub fn resize(&mut self, n: usize, state_dim: usize, action_dim: usize) {
        self.state.resize(n, state_dim);
        self.action.resize(n, action_dim);
        self.reward.resize(n, 1);
        self.next_state.resize(n, state_dim);
        self.not_done.resize(n, 1);
    }

    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.state.rows()
    }

    /// Whether the batch holds no transition.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A source of uniformly sampled mini-batches (a replay buffer).
pub trait Sampler {
    /// Length of a state.
    fn state_dim(&self) -> usize;
    /// Length of an action.
    fn action_dim(&self) -> usize;
    /// Number of transitions that can be drawn.
    fn len(&self) -> usize;
    /// Whether there is no transition to draw.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Fills `batch` with `n` transitions drawn uniformly with replacement,
    /// using `rng` (the agent's generator, so that training is reproducible).
    fn sample(&self, n: usize, rng: &mut AgentRng, batch: &mut MiniBatch);
    /// The state s of transition `i < len()`, for statistics over the batch
    /// (TD3+BC's state normalisation).
    fn state(&self, i: usize) -> &[f32];
    /// The next state s' of transition `i < len()` (for telling where
    /// trajectories end: IQL's return range).
    fn next_state(&self, i: usize) -> &[f32];
    /// The reward r of transition `i < len()`.
    fn reward(&self, i: usize) -> f32;
    /// Whether transition `i < len()` bootstraps (false at a true terminal).
    fn not_done(&self, i: usize) -> bool;
}

/// Draws `n` indices uniform in `[0, len)` with replacement (as the
/// authors' ReplayBuffer), in the order a row-by-row sampler draws them,
/// and hands each to `copy(index, row, batch)`. The indices are drawn a
/// chunk ahead and every row of the chunk is first asked for with
/// `prefetch(index)`, so that the cache misses of a large buffer overlap
/// instead of following one another; the numbers are the same.
///
/// # Panics
/// If `len` is zero.
pub fn sample_rows(
    n: usize,
    len: usize,
    rng: &mut AgentRng,
    batch: &mut MiniBatch,
    prefetch: impl Fn(usize),
    mut copy: impl FnMut(usize, usize, &mut MiniBatch),
) {
    assert!(len > 0, "cannot sample from an empty batch");
    const CHUNK: usize = 64;
    let mut indices = [0usize; CHUNK];
    for start in (0..n).step_by(CHUNK) {
        let chunk = &mut indices[..(n - start).min(CHUNK)];
        for i in chunk.iter_mut() {
            *i = rng.random_range(0..len);
            prefetch(*i);
        }
        for (row, &i) in (start..).zip(chunk.iter()) {
            copy(i, row, batch);
        }
    }
}

/// Asks the CPU to start loading every cache line of `data` into its
/// caches: a hint only (no value changes, and nothing can fault).
pub fn prefetch<T>(data: &[T]) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        let (start, bytes) = (data.as_ptr().cast::<i8>(), std::mem::size_of_val(data));
        let mut offset = 0;
        while offset < bytes {
            // SAFETY: `prefetch` reads nothing visibly and never faults; the
            // address is inside `data`. SSE is part of x86-64.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(start.wrapping_add(offset)) };
            offset += 64;
        }
        if bytes > 0 {
            // The last line, when `data` does not start on a line boundary.
            // SAFETY: as above.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(start.wrapping_add(bytes - 1)) };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = data;
}

/// Transitions held in memory, row-major: the simplest [`Sampler`].
#[derive(Clone, Debug, Default)]
pub struct Transitions {
    state_dim: usize,
    action_dim: usize,
    state: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    next_state: Vec<f32>,
    not_done: Vec<f32>,
}

impl Transitions {
    /// No transitions yet, of the given dimensions.
    pub fn new(state_dim: usize, action_dim: usize) -> Self {
        Transitions {
            state_dim,
            action_dim,
            ..Default::default()
        }
    }

    /// Appends one transition.
    ///
    /// # Panics
    /// If a slice has the wrong length.
    pub fn push(&mut self, s: &[f32], a: &[f32], r: f32, s2: &[f32], not_done: bool) {
        assert_eq!(s.len(), self.state_dim, "state of wrong length");
        assert_eq!(a.len(), self.action_dim, "action of wrong length");
        assert_eq!(s2.len(), self.state_dim, "next state of wrong length");
        self.state.extend_from_slice(s);
        self.action.extend_from_slice(a);
        self.reward.push(r);
        self.next_state.extend_from_slice(s2);
        self.not_done.push(if not_done { 1.0 } else { 0.0 });
    }

    /// Copies the transitions at `indices` into `batch`.
    pub fn gather(&self, indices: impl ExactSizeIterator<Item = usize>, batch: &mut MiniBatch) {
        batch.resize(indices.len(), self.state_dim, self.action_dim);
        for (row, i) in indices.enumerate() {
            self.copy_into(i, row, batch);
        }
    }

    fn copy_into(&self, i: usize, row: usize, batch: &mut MiniBatch) {
        let (sd, ad) = (self.state_dim, self.action_dim);
        batch
            .state
            .row_mut(row)
            .copy_from_slice(&self.state[i * sd..(i + 1) * sd]);
        batch
            .action
            .row_mut(row)
            .copy_from_slice(&self.action[i * ad..(i + 1) * ad]);
        batch.reward.row_mut(row)[0] = self.reward[i];
        batch
            .next_state
            .row_mut(row)
            .copy_from_slice(&self.next_state[i * sd..(i + 1) * sd]);
        batch.not_done.row_mut(row)[0] = self.not_done[i];
    }
}

impl Sampler for Transitions {
    fn state_dim(&self) -> usize {
        self.state_dim
    }

    fn action_dim(&self) -> usize {
        self.action_dim
    }

    fn len(&self) -> usize {
        self.reward.len()
    }

    fn state(&self, i: usize) -> &[f32] {
        &self.state[i * self.state_dim..(i + 1) * self.state_dim]
    }

    fn next_state(&self, i: usize) -> &[f32] {
        &self.next_state[i * self.state_dim..(i + 1) * self.state_dim]
    }

    fn reward(&self, i: usize) -> f32 {
        self.reward[i]
    }

    fn not_done(&self, i: usize) -> bool {
        self.not_done[i] != 0.0
    }

    fn sample(&self, n: usize, rng: &mut AgentRng, batch: &mut MiniBatch) {
        batch.resize(n, self.state_dim, self.action_dim);
        let (sd, ad) = (self.state_dim, self.action_dim);
        sample_rows(
            n,
            self.len(),
            rng,
            batch,
            |i| {
                prefetch(&self.state[i * sd..(i + 1) * sd]);
                prefetch(&self.action[i * ad..(i + 1) * ad]);
                prefetch(&self.next_state[i * sd..(i + 1) * sd]);
                prefetch(&self.reward[i..=i]);
                prefetch(&self.not_done[i..=i]);
            },
            |i, row, batch| self.copy_into(i, row, batch),
        );
    }
}

/// The losses of one training iteration, by name (`critic`, `actor`, `vae`, ...).
pub type Losses = [(&'static str, f64)];

/// Errors of building or restoring an agent.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    /// A configuration value is impossible.
    #[error("{agent}: {key} = {value}: {reason}")]
    Config {
        /// The agent.
        agent: &'static str,
        /// The setting.
        key: &'static str,
        /// Its value, as given.
        value: String,
        /// What it must be.
        reason: &'static str,
    },
    /// A network could not be built.
    #[error("{agent}: {source}")]
    Architecture {
        /// The agent.
        agent: &'static str,
        /// Why.
        source: nn::ArchitectureError,
    },
    /// A checkpoint could not be read or does not fit this agent.
    #[error("checkpoint: {0}")]
    Checkpoint(#[from] CheckpointError),
    /// A setting of the wrong type or an unknown one.
    #[error("{agent}: {message}")]
    Settings {
        /// The algorithm.
        agent: String,
        /// serde's message (names the key).
        message: String,
    },
    /// No agent has this name.
    #[error("unknown agent '{name}' (known: {known})")]
    Unknown {
        /// The name asked for.
        name: String,
        /// The known names.
        known: String,
    },
    /// A checkpoint of another agent or configuration.
    #[error("checkpoint: {0}")]
    Mismatch(String),
}

/// Checks `ok` or returns a [`AgentError::Config`].
/// The largest mini-batch an agent accepts. The paper's is 100; a batch of
/// 65 536 rows through a 750-wide layer already holds 0.2 GB of activations
/// per layer, and a typo such as `1e12` must be refused, not abort the run
/// when the allocation fails.
pub const MAX_BATCH_SIZE: usize = 1 << 16;

/// A mini-batch size in [1, [`MAX_BATCH_SIZE`]].
pub(crate) fn check_batch_size(agent: &'static str, batch_size: usize) -> Result<(), AgentError> {
    require(
        (1..=MAX_BATCH_SIZE).contains(&batch_size),
        agent,
        "batch_size",
        batch_size,
        "must lie in [1, 65536]",
    )
}

pub(crate) fn require(
    ok: bool,
    agent: &'static str,
    key: &'static str,
    value: impl std::fmt::Display,
    reason: &'static str,
) -> Result<(), AgentError> {
    if ok {
        Ok(())
    } else {
        Err(AgentError::Config {
            agent,
            key,
            value: value.to_string(),
            reason,
        })
    }
}

/// The dimensions of the task an agent acts in.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Dims {
    /// Length of a state.
    pub state_dim: usize,
    /// Length of an action.
    pub action_dim: usize,
    /// Bound of every action dimension: actions lie in `[−max_action, max_action]`.
    pub max_action: f64,
}

/// An offline (or behavioural) learner, as the rest of batchrl drives it.
///
/// Everything an agent does is determined by its configuration and seed:
/// the same calls give bit-identical losses, actions and values, and
/// [`Agent::checkpoint`] → [`Agent::restore`] continues exactly.
pub trait Agent: Send {
    /// The agent's name, e.g. `BCQ`.
    fn name(&self) -> &'static str;

    /// Training iterations done so far.
    fn iterations(&self) -> u64;

    /// One training iteration on mini-batches drawn from `sampler`; returns its losses.
    fn train(&mut self, sampler: &dyn Sampler) -> &Losses;

    /// Actions for a batch of observations (`n × state_dim`), without
    /// exploration noise, `n × action_dim`. Agents that sample to act draw
    /// from a generator of their own, separate from training's.
    fn act(&mut self, obs: &Matrix<f32>) -> &Matrix<f32>;

    /// The agent's value estimate Q(s, a) per row (`n × 1`), or `None` for
    /// agents without a critic.
    fn value(&mut self, state: &Matrix<f32>, action: &Matrix<f32>) -> Option<&Matrix<f32>>;

    /// Floating-point operations of the matrix products in one training iteration.
    fn flops_per_iteration(&self) -> f64;

    /// The same for the authors' PyTorch code of the same iteration
    /// (`sfujim/BCQ`: `BCQ.py`, `DDPG.py`), whose autograd also takes
    /// gradients that nothing reads; the count behind DESIGN.md's
    /// ≈ 3.25 GFLOP per BCQ iteration and ≈ 0.28 per DDPG one. `None` for
    /// agents without such a reference.
    fn reference_flops_per_iteration(&self) -> Option<f64> {
        None
    }

    /// Every parameter, optimiser state and generator position.
    fn checkpoint(&self) -> Checkpoint;

    /// Restores a [`Agent::checkpoint`] of the same agent and configuration.
    ///
    /// # Errors
    /// If the checkpoint is of another agent or configuration, or incomplete.
    fn restore(&mut self, checkpoint: &Checkpoint) -> Result<(), AgentError>;

    /// The fully resolved configuration, for the run log.
    fn config(&self) -> serde_json::Value;
}

/// The generators of an agent: one for initialisation, one for training, one
/// for acting; three streams of one seed.
pub(crate) fn rngs(seed: u64) -> (AgentRng, AgentRng, AgentRng) {
    let stream = |k| {
        let mut rng = AgentRng::seed_from_u64(seed);
        rng.set_stream(k);
        rng
    };
    (stream(0), stream(1), stream(2))
}

/// A generator's exact position as text: `seed-hex:stream:word-position`.
pub fn encode_rng(rng: &AgentRng) -> String {
    let seed: String = rng.get_seed().iter().map(|b| format!("{b:02x}")).collect();
    format!("{seed}:{}:{}", rng.get_stream(), rng.get_word_pos())
}

/// The generator [`encode_rng`] wrote, or `None` for malformed text.
pub fn decode_rng(text: &str) -> Option<AgentRng> {
    let mut parts = text.split(':');
    let (seed_hex, stream, pos) = (parts.next()?, parts.next()?, parts.next()?);
    if seed_hex.len() != 64 || parts.next().is_some() {
        return None;
    }
    let mut seed = [0u8; 32];
    for (i, b) in seed.iter_mut().enumerate() {
        *b = u8::from_str_radix(seed_hex.get(2 * i..2 * i + 2)?, 16).ok()?;
    }
    let mut rng = AgentRng::from_seed(seed);
    rng.set_stream(stream.parse().ok()?);
    rng.set_word_pos(pos.parse().ok()?);
    Some(rng)
}

/// Stores a generator's position in checkpoint metadata under `key`.
pub(crate) fn save_rng(ckpt: &mut Checkpoint, key: &str, rng: &AgentRng) {
    ckpt.set_metadata(key, encode_rng(rng));
}

/// Restores a generator saved by [`save_rng`].
pub(crate) fn load_rng(ckpt: &Checkpoint, key: &str) -> Result<AgentRng, AgentError> {
    ckpt.metadata(key).and_then(decode_rng).ok_or_else(|| {
        AgentError::Mismatch(format!("generator state '{key}' missing or malformed"))
    })
}

/// The resolved configuration every agent reports: its name, seed, dims and settings.
pub(crate) fn config_json(
    agent: &str,
    seed: u64,
    dims: Dims,
    config: &impl serde::Serialize,
) -> serde_json::Value {
    serde_json::json!({ "agent": agent, "seed": seed, "dims": dims, "config": config })
}

/// The configuration a checkpoint must match to be restored: everything but
/// the seed (which only chose the initial state the checkpoint replaces).
fn restorable_config(agent: &dyn Agent) -> String {
    let mut config = agent.config();
    if let Some(map) = config.as_object_mut() {
        map.remove("seed");
    }
    config.to_string()
}

/// Writes the common header of every agent's checkpoint.
pub(crate) fn save_header(ckpt: &mut Checkpoint, agent: &dyn Agent) {
    ckpt.set_metadata("agent", agent.name());
    ckpt.set_metadata("iterations", agent.iterations().to_string());
    ckpt.set_metadata("config", restorable_config(agent));
}

/// Checks the header written by [`save_header`] and returns the iteration count.
pub(crate) fn check_header(ckpt: &Checkpoint, agent: &dyn Agent) -> Result<u64, AgentError> {
    let name = ckpt.metadata("agent").unwrap_or("(none)");
    if name != agent.name() {
        return Err(AgentError::Mismatch(format!(
            "a checkpoint of agent '{name}' cannot restore a {}",
            agent.name()
        )));
    }
    if ckpt.metadata("config") != Some(restorable_config(agent).as_str()) {
        return Err(AgentError::Mismatch(format!(
            "the checkpoint's configuration differs from this {}'s",
            agent.name()
        )));
    }
    ckpt.metadata("iterations")
        .and_then(|i| i.parse().ok())
        .ok_or_else(|| AgentError::Mismatch("iteration count missing".into()))
}

/// The rows of `parts` one after another (`torch.cat(parts, 0)`).
pub(crate) fn stack_rows(parts: &[&Matrix<f32>], out: &mut Matrix<f32>) {
    let cols = parts.first().map_or(0, |m| m.cols());
    out.resize(parts.iter().map(|m| m.rows()).sum(), cols);
    let mut at = 0;
    for m in parts {
        assert_eq!(m.cols(), cols, "stacked matrices differ in width");
        let len = m.as_slice().len();
        out.as_mut_slice()[at..at + len].copy_from_slice(m.as_slice());
        at += len;
    }
}

/// Rows `0..first` of `x` into `head`, the rest into `tail`.
pub(crate) fn split_rows(
    x: &Matrix<f32>,
    first: usize,
    head: &mut Matrix<f32>,
    tail: &mut Matrix<f32>,
) {
    let split = first * x.cols();
    head.resize(first, x.cols());
    head.as_mut_slice().copy_from_slice(&x.as_slice()[..split]);
    tail.resize(x.rows() - first, x.cols());
    tail.as_mut_slice().copy_from_slice(&x.as_slice()[split..]);
}

/// `out[i·n + k] = x[i]` for k < n: each row repeated `n` times in place
/// (PyTorch's `repeat_interleave(x, n, 0)`).
pub(crate) fn repeat_rows(x: &Matrix<f32>, n: usize, out: &mut Matrix<f32>) {
    out.resize(x.rows() * n, x.cols());
    for i in 0..x.rows() {
        for k in 0..n {
            out.row_mut(i * n + k).copy_from_slice(x.row(i));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sampling draws its indices a chunk ahead (to prefetch the rows), in
    /// the order of one draw per row: the rows are those a row-by-row
    /// sampler picks, across chunk boundaries, and the generator ends in
    /// the same place.
    #[test]
    fn sampled_rows_are_those_of_one_draw_per_row() {
        let mut t = Transitions::new(2, 1);
        for i in 0..1000 {
            let x = i as f32;
            t.push(&[x, -x], &[x / 1000.0], x, &[x + 1.0, 0.0], i % 7 != 0);
        }
        for n in [1, 63, 64, 65, 150] {
            let (mut rng, mut want_rng) = (AgentRng::seed_from_u64(5), AgentRng::seed_from_u64(5));
            let mut batch = MiniBatch::default();
            t.sample(n, &mut rng, &mut batch);
            for row in 0..n {
                let i = want_rng.random_range(0..1000usize);
                let x = i as f32;
                assert_eq!(batch.state.row(row), &[x, -x]);
                assert_eq!(batch.action.row(row), &[x / 1000.0]);
                assert_eq!(batch.reward.row(row), &[x]);
                assert_eq!(batch.next_state.row(row), &[x + 1.0, 0.0]);
                assert_eq!(batch.not_done.row(row), &[f32::from(i % 7 != 0)]);
            }
            assert_eq!(rng.random::<u64>(), want_rng.random::<u64>());
        }
    }
}
