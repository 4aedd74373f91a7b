//! The replay buffer: every transition of a batch, in memory, as the agents
//! sample it; physics states go to a [`StateSink`] (they are only needed for
//! Monte Carlo rollouts, so they stay on disk).

use agents::{AgentRng, MiniBatch, Sampler};
use serde::{Deserialize, Serialize};

/// Dimensions of a buffer's rows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BufferDims {
    /// Observation length.
    pub obs: usize,
    /// Action length.
    pub action: usize,
    /// Physics state length (`Env::state_size`).
    pub state: usize,
}

/// Transitions of a batch, column by column: s, a, r, s', not_done, the
/// episode index and the step index t within the episode.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReplayBuffer {
    pub(crate) obs_dim: usize,
    pub(crate) action_dim: usize,
    pub(crate) obs: Vec<f32>,
    pub(crate) action: Vec<f32>,
    pub(crate) reward: Vec<f32>,
    pub(crate) next_obs: Vec<f32>,
    pub(crate) not_done: Vec<u8>,
    pub(crate) episode: Vec<u32>,
    pub(crate) t: Vec<u32>,
}

/// One transition to append.
#[derive(Clone, Copy, Debug)]
pub struct Transition<'a> {
    /// Observation before the step.
    pub obs: &'a [f64],
    /// Action taken.
    pub action: &'a [f64],
    /// Reward.
    pub reward: f64,
    /// Observation after the step.
    pub next_obs: &'a [f64],
    /// False only for a true terminal (a time-limit truncation is not one).
    pub not_done: bool,
    /// Episode index within the batch.
    pub episode: u32,
    /// Step index within the episode (of the state before the step).
    pub t: u32,
}

impl ReplayBuffer {
    /// An empty buffer for rows of these dimensions.
    pub fn new(obs_dim: usize, action_dim: usize) -> Self {
        ReplayBuffer {
            obs_dim,
            action_dim,
            ..Default::default()
        }
    }

    /// An empty buffer with room for `n` transitions.
    pub fn with_capacity(obs_dim: usize, action_dim: usize, n: usize) -> Self {
        ReplayBuffer {
            obs_dim,
            action_dim,
            obs: Vec::with_capacity(n * obs_dim),
            action: Vec::with_capacity(n * action_dim),
            reward: Vec::with_capacity(n),
            next_obs: Vec::with_capacity(n * obs_dim),
            not_done: Vec::with_capacity(n),
            episode: Vec::with_capacity(n),
            t: Vec::with_capacity(n),
        }
    }

    /// Appends a transition (stored as `f32`, as the networks read it).
    ///
    /// # Panics
    /// If a slice has the wrong length.
    pub fn push(&mut self, tr: Transition<'_>) {
        assert_eq!(tr.obs.len(), self.obs_dim, "observation of wrong length");
        assert_eq!(
            tr.next_obs.len(),
            self.obs_dim,
            "next observation of wrong length"
        );
        assert_eq!(tr.action.len(), self.action_dim, "action of wrong length");
        self.obs.extend(tr.obs.iter().map(|&x| x as f32));
        self.action.extend(tr.action.iter().map(|&x| x as f32));
        self.reward.push(tr.reward as f32);
        self.next_obs.extend(tr.next_obs.iter().map(|&x| x as f32));
        self.not_done.push(u8::from(tr.not_done));
        self.episode.push(tr.episode);
        self.t.push(tr.t);
    }

    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.reward.len()
    }

    /// Whether the buffer is empty.
    pub fn is_empty(&self) -> bool {
        self.reward.is_empty()
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action length.
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// Observation of transition `i`.
    pub fn obs(&self, i: usize) -> &[f32] {
        &self.obs[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    /// Action of transition `i`.
    pub fn action(&self, i: usize) -> &[f32] {
        &self.action[i * self.action_dim..(i + 1) * self.action_dim]
    }

    /// Next observation of transition `i`.
    pub fn next_obs(&self, i: usize) -> &[f32] {
        &self.next_obs[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    /// Reward of transition `i`.
    pub fn reward(&self, i: usize) -> f32 {
        self.reward[i]
    }

    /// Whether transition `i` bootstraps (is not a true terminal).
    pub fn not_done(&self, i: usize) -> bool {
        self.not_done[i] != 0
    }

    /// Episode index of transition `i`.
    pub fn episode(&self, i: usize) -> u32 {
        self.episode[i]
    }

    /// Step index within its episode of transition `i`.
    pub fn t(&self, i: usize) -> u32 {
        self.t[i]
    }

    /// Bytes the buffer's columns occupy in memory.
    pub fn memory_bytes(&self) -> usize {
        4 * (self.obs.capacity()
            + self.action.capacity()
            + self.reward.capacity()
            + self.next_obs.capacity())
            + self.not_done.capacity()
            + 4 * (self.episode.capacity() + self.t.capacity())
    }

    /// The first `n` transitions as a [`Sampler`] (what a concurrently trained
    /// agent saw once `n` transitions had been collected).
    ///
    /// # Panics
    /// If `n` exceeds the length.
    pub fn prefix(&self, n: usize) -> Prefix<'_> {
        assert!(
            n <= self.len(),
            "prefix of {n} transitions from a buffer of {}",
            self.len()
        );
        Prefix { buffer: self, n }
    }

    /// Undiscounted returns of the complete episodes (ended by a terminal or
    /// the time limit, `complete[e]`), in episode order.
    pub fn episode_returns(&self, complete: &dyn Fn(u32) -> bool) -> Vec<f64> {
        let mut returns: Vec<(u32, f64)> = Vec::new();
        for (&e, &r) in self.episode.iter().zip(&self.reward) {
            match returns.last_mut() {
                Some((last, sum)) if *last == e => *sum += f64::from(r),
                _ => returns.push((e, f64::from(r))),
            }
        }
        returns
            .into_iter()
            .filter(|(e, _)| complete(*e))
            .map(|(_, r)| r)
            .collect()
    }

    fn copy_into(&self, i: usize, row: usize, batch: &mut MiniBatch) {
        batch.state.row_mut(row).copy_from_slice(self.obs(i));
        batch.action.row_mut(row).copy_from_slice(self.action(i));
        batch.reward.row_mut(row)[0] = self.reward[i];
        batch
            .next_state
            .row_mut(row)
            .copy_from_slice(self.next_obs(i));
        batch.not_done.row_mut(row)[0] = f32::from(self.not_done[i]);
    }

    fn sample_first(&self, len: usize, n: usize, rng: &mut AgentRng, batch: &mut MiniBatch) {
        assert!(len > 0, "cannot sample from an empty buffer");
        batch.resize(n, self.obs_dim, self.action_dim);
        agents::sample_rows(
            n,
            len,
            rng,
            batch,
            |i| {
                agents::prefetch(self.obs(i));
                agents::prefetch(self.action(i));
                agents::prefetch(self.next_obs(i));
                agents::prefetch(&self.reward[i..=i]);
                agents::prefetch(&self.not_done[i..=i]);
            },
            |i, row, batch| self.copy_into(i, row, batch),
        );
    }
}

impl Sampler for ReplayBuffer {
    fn state_dim(&self) -> usize {
        self.obs_dim
    }

    fn action_dim(&self) -> usize {
        self.action_dim
    }

    fn len(&self) -> usize {
        self.reward.len()
    }

    fn sample(&self, n: usize, rng: &mut AgentRng, batch: &mut MiniBatch) {
        self.sample_first(self.len(), n, rng, batch);
    }

    fn state(&self, i: usize) -> &[f32] {
        self.obs(i)
    }

    fn next_state(&self, i: usize) -> &[f32] {
        self.next_obs(i)
    }

    fn reward(&self, i: usize) -> f32 {
        ReplayBuffer::reward(self, i)
    }

    fn not_done(&self, i: usize) -> bool {
        ReplayBuffer::not_done(self, i)
    }
}

/// The first `n` transitions of a [`ReplayBuffer`].
#[derive(Clone, Copy, Debug)]
pub struct Prefix<'a> {
    buffer: &'a ReplayBuffer,
    n: usize,
}

impl Sampler for Prefix<'_> {
    fn state_dim(&self) -> usize {
        self.buffer.obs_dim
    }

    fn action_dim(&self) -> usize {
        self.buffer.action_dim
    }

    fn len(&self) -> usize {
        self.n
    }

    fn sample(&self, n: usize, rng: &mut AgentRng, batch: &mut MiniBatch) {
        self.buffer.sample_first(self.n, n, rng, batch);
    }

    fn state(&self, i: usize) -> &[f32] {
        self.check(i);
        self.buffer.obs(i)
    }

    fn next_state(&self, i: usize) -> &[f32] {
        self.check(i);
        self.buffer.next_obs(i)
    }

    fn reward(&self, i: usize) -> f32 {
        self.check(i);
        self.buffer.reward(i)
    }

    fn not_done(&self, i: usize) -> bool {
        self.check(i);
        self.buffer.not_done(i)
    }
}

impl Prefix<'_> {
    fn check(&self, i: usize) {
        assert!(i < self.n, "transition {i} beyond the first {}", self.n);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn buffer(n: usize) -> ReplayBuffer {
        let mut b = ReplayBuffer::new(2, 1);
        for i in 0..n {
            let x = i as f64;
            b.push(Transition {
                obs: &[x, -x],
                action: &[0.5],
                reward: x,
                next_obs: &[x + 1.0, -x - 1.0],
                not_done: i % 4 != 3,
                episode: (i / 4) as u32,
                t: (i % 4) as u32,
            });
        }
        b
    }

    #[test]
    fn samples_are_rows_of_the_buffer_and_prefixes_stay_in_their_prefix() {
        let b = buffer(40);
        let mut rng = AgentRng::seed_from_u64(0);
        let mut mb = MiniBatch::default();
        b.prefix(10).sample(500, &mut rng, &mut mb);
        let mut seen = std::collections::BTreeSet::new();
        for r in 0..500 {
            let i = mb.state.get(r, 0) as usize;
            assert!(i < 10, "sampled transition {i} outside the prefix");
            assert_eq!(mb.state.row(r), &[i as f32, -(i as f32)]);
            assert_eq!(mb.next_state.row(r), &[i as f32 + 1.0, -(i as f32) - 1.0]);
            assert_eq!(mb.reward.get(r, 0), i as f32);
            assert_eq!(mb.not_done.get(r, 0), if i % 4 == 3 { 0.0 } else { 1.0 });
            seen.insert(i);
        }
        assert_eq!(seen.len(), 10, "uniform sampling reaches every transition");
        // Seeded: the same generator state gives the same batch.
        let mut a = MiniBatch::default();
        let mut c = MiniBatch::default();
        b.sample(100, &mut AgentRng::seed_from_u64(3), &mut a);
        b.sample(100, &mut AgentRng::seed_from_u64(3), &mut c);
        assert_eq!(a.state.as_slice(), c.state.as_slice());
    }

    #[test]
    fn episode_returns_of_complete_episodes() {
        let b = buffer(10); // episodes 0 (0..4), 1 (4..8), 2 (8, 9: incomplete)
        assert_eq!(b.episode_returns(&|e| e < 2), vec![6.0, 22.0]);
        assert_eq!(b.episode_returns(&|_| true), vec![6.0, 22.0, 17.0]);
    }
}
