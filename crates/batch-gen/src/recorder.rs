//! Recording an env's transitions: the buffer in memory, the physics states
//! streamed to a temporary file, episode bookkeeping.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use mjenv::{Env, make};

use crate::GenError;
use crate::buffer::{BufferDims, ReplayBuffer, Transition};
use crate::format::{BatchError, BatchHeader, write_batch};

/// What one recorded step did to the episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Outcome {
    /// The episode goes on.
    Running,
    /// The episode ended after this many stored transitions; the env was reset.
    Ended(u32),
}

/// Collects transitions of one env.
pub(crate) struct Recorder {
    env: Box<dyn Env>,
    pub buffer: ReplayBuffer,
    states: BufWriter<File>,
    states_path: PathBuf,
    state: Vec<f64>,
    obs: Vec<f64>,
    action: Vec<f64>,
    episode: u32,
    episode_len: u32,
    episode_return: f64,
    /// Returns of the episodes that ended by a terminal or the time limit.
    pub complete_returns: Vec<f64>,
    /// Steps the env refused (non-finite action or state).
    pub faults: u64,
}

impl Recorder {
    /// A recorder of `env_name` reset with `seed`, spilling states next to `out`.
    pub fn new(env_name: &str, seed: u64, capacity: usize, out: &Path) -> Result<Self, GenError> {
        let mut env = make(env_name)?;
        let obs = env.reset(Some(seed)).to_vec();
        let spec = env.spec();
        let states_path = out.with_extension("states.tmp");
        let file = File::create(&states_path).map_err(|source| BatchError::Io {
            path: states_path.clone(),
            source,
        })?;
        Ok(Recorder {
            buffer: ReplayBuffer::with_capacity(spec.obs_dim, spec.act_dim, capacity),
            state: vec![0.0; env.state_size()],
            states: BufWriter::with_capacity(1 << 20, file),
            states_path,
            obs,
            action: Vec::new(),
            env,
            episode: 0,
            episode_len: 0,
            episode_return: 0.0,
            complete_returns: Vec::new(),
            faults: 0,
        })
    }

    /// The env.
    pub fn env(&self) -> &dyn Env {
        self.env.as_ref()
    }

    /// The current observation.
    pub fn obs(&self) -> &[f64] {
        &self.obs
    }

    /// Row dimensions.
    pub fn dims(&self) -> BufferDims {
        BufferDims {
            obs: self.buffer.obs_dim(),
            action: self.buffer.action_dim(),
            state: self.state.len(),
        }
    }

    /// Applies `action` and stores the transition (not a faulted one); at an
    /// episode end resets the env and reports the episode's length.
    pub fn step(&mut self, action: &[f64]) -> Result<Outcome, GenError> {
        // The batch stores actions as f32: apply exactly what is stored, so that
        // restoring a state and taking its action replays the transition bit for bit.
        self.action.clear();
        self.action
            .extend(action.iter().map(|&a| f64::from(a as f32)));
        let action = std::mem::take(&mut self.action);
        let outcome = self.record(&action);
        self.action = action;
        outcome
    }

    fn record(&mut self, action: &[f64]) -> Result<Outcome, GenError> {
        self.env.write_state(&mut self.state);
        let t = self.env.t() as u32;
        let step = self.env.step(action);
        if let Some(fault) = step.fault {
            log::warn!(
                "{}: {fault} at step {t}; the transition is dropped and the episode ended",
                self.env.spec().name
            );
            self.faults += 1;
            return Ok(self.end_episode(false));
        }
        self.buffer.push(Transition {
            obs: &self.obs,
            action,
            reward: step.reward,
            next_obs: self.env.observation(),
            // Paper eq. 12: only a terminal before the time limit cuts the bootstrap.
            not_done: !step.terminal || step.truncated,
            episode: self.episode,
            t,
        });
        for v in &self.state {
            self.states
                .write_all(&v.to_le_bytes())
                .map_err(|source| BatchError::Io {
                    path: self.states_path.clone(),
                    source,
                })?;
        }
        self.episode_len += 1;
        self.episode_return += step.reward;
        if step.done() {
            return Ok(self.end_episode(true));
        }
        self.obs.copy_from_slice(self.env.observation());
        Ok(Outcome::Running)
    }

    fn end_episode(&mut self, complete: bool) -> Outcome {
        let len = self.episode_len;
        if complete {
            self.complete_returns.push(self.episode_return);
        }
        if len > 0 {
            self.episode += 1;
        }
        self.episode_len = 0;
        self.episode_return = 0.0;
        self.obs.copy_from_slice(self.env.reset(None));
        Outcome::Ended(len)
    }

    /// Writes the batch file at `path` (atomically) and removes the temporary states.
    pub fn write(mut self, path: &Path, mut header: BatchHeader) -> Result<(), GenError> {
        let e = |source| BatchError::Io {
            path: self.states_path.clone(),
            source,
        };
        self.states.flush().map_err(e)?;
        let episodes = u64::from(self.episode) + u64::from(self.episode_len > 0);
        header.dims = self.dims();
        header.episodes = episodes;
        header.complete_episodes = self.complete_returns.len() as u64;
        header.mean_episode_return = if self.complete_returns.is_empty() {
            // No episode ended: the mean of the partial one(s).
            let total: f64 = self.buffer.reward.iter().map(|&r| f64::from(r)).sum();
            total / episodes.max(1) as f64
        } else {
            crate::evaluate::mean_std(&self.complete_returns).0
        };
        let mut states = File::open(&self.states_path).map_err(e)?;
        let result = write_batch(path, header, &self.buffer, &mut states);
        let _ = std::fs::remove_file(&self.states_path);
        result.map_err(GenError::from)
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.states_path);
    }
}
