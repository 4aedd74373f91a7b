//! Batches from recorded datasets: episodes read from a Minari dataset
//! ([`crate::minari`]) or a D4RL file ([`crate::d4rl`]) become a batch in the cache, named by the hash of the
//! source's bytes, with the same transition semantics as our own batches.
//!
//! Transition `t` of an episode of `T` steps is `(observations[t],
//! actions[t], rewards[t], observations[t + 1])`. A termination cuts the
//! bootstrap (`not_done = 0`); a truncation (a time limit) does not, nor does
//! a termination on the step a truncation also ends, which is our own
//! batches' rule (`Recorder::record`, paper eq. 12). The physics state before
//! each step is kept where the source records `qpos` and `qvel`; otherwise
//! the batch has none (`dims.state == 0`) and Monte Carlo true values are
//! skipped on it, never made up.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::buffer::{BufferDims, ReplayBuffer, Transition};
use crate::format::{BatchError, BatchHeader, write_batch};
use crate::generate::Cache;
use crate::minari::{DatasetSource, ImportError, Shape};

/// The `kind` of a dataset batch's header.
pub const DATASET_KIND: &str = "dataset";

/// One episode as a source holds it, checked by its reader: `steps` actions,
/// rewards and flags, `steps + 1` observations.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Episode {
    /// Observations, `(steps + 1) × obs`, row-major.
    pub observations: Vec<f64>,
    /// Each step's next observation, `steps × obs`, where the source
    /// records it apart (D4RL's `next_observations`); otherwise row t + 1
    /// of `observations`.
    pub next_observations: Option<Vec<f64>>,
    /// Actions, `steps × action`.
    pub actions: Vec<f64>,
    /// Rewards, `steps`.
    pub rewards: Vec<f64>,
    /// Whether step `t` ended in a true terminal state.
    pub terminations: Vec<bool>,
    /// Whether step `t` was cut by a time limit.
    pub truncations: Vec<bool>,
    /// The physics state before each step, if the source records it.
    pub physics: Option<Physics>,
}

impl Episode {
    /// Steps of the episode.
    pub fn steps(&self) -> usize {
        self.rewards.len()
    }
}

/// `qpos` and `qvel` before each step of an episode.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Physics {
    /// Generalised positions, `steps × nq`.
    pub qpos: Vec<f64>,
    /// Generalised velocities, `steps × nv`.
    pub qvel: Vec<f64>,
}

impl Physics {
    /// The state before each of `steps` steps from Minari's `infos/qpos`
    /// and `infos/qvel` of `steps + 1` rows: row t is the state before step
    /// t, the last the state after the final step, which is dropped.
    pub(crate) fn before_steps(
        mut qpos: Vec<f64>,
        mut qvel: Vec<f64>,
        steps: usize,
        (nq, nv): (usize, usize),
    ) -> Physics {
        qpos.truncate(steps * nq);
        qvel.truncate(steps * nv);
        Physics { qpos, qvel }
    }
}

/// What determines a dataset batch, and so its name: the task its
/// transitions are replayed on and the source's bytes.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetCell {
    /// Our task the dataset is trained and evaluated on.
    pub env: String,
    /// The source's format, e.g. `minari-hdf5`.
    pub format: String,
    /// sha256 of the source's bytes ([`DatasetSource::sha256`]).
    pub source_sha256: String,
}

impl DatasetCell {
    /// Content hash (the model file's bytes and the format version included,
    /// as for every batch).
    ///
    /// # Errors
    /// If the env is unknown.
    pub fn hash(&self) -> Result<String, crate::GenError> {
        crate::spec::content_hash(DATASET_KIND, &self.env, self)
    }
}

/// Where each part of our physics state lies: MuJoCo's `mjSTATE_TIME |
/// QPOS | QVEL | ACT | WARMSTART` (mjenv's snapshot), in that order, or
/// just qpos and qvel (Pendulum-v0's angle and angular velocity).
struct StateLayout {
    size: usize,
    /// Where qpos starts: 1 after MuJoCo's time, 0 without one.
    at: usize,
    nq: usize,
    nv: usize,
    dt: f64,
}

impl StateLayout {
    /// The layout of `env`'s snapshots, checked against a reset state: its
    /// qpos and qvel must lie right after the time, or be the whole state.
    fn of(env: &str) -> Result<StateLayout, ImportError> {
        let mut e = mjenv::make(env)?;
        e.reset(Some(0));
        let mut state = vec![0.0; e.state_size()];
        e.write_state(&mut state);
        let spec = e.spec();
        let (nq, nv) = (spec.nq, spec.nv);
        let fits = |at: usize| {
            state.len() >= at + nq + nv
                && state[at..at + nq] == *e.qpos()
                && state[at + nq..at + nq + nv] == *e.qvel()
        };
        let at = if state.len() > nq + nv && fits(1) {
            1
        } else if state.len() == nq + nv && fits(0) {
            0
        } else {
            return Err(ImportError::NoStateLayout { env: env.into() });
        };
        Ok(StateLayout {
            size: state.len(),
            at,
            nq,
            nv,
            dt: spec.dt,
        })
    }

    /// The state before step `t` from its qpos and qvel: time `t·dt`, the
    /// actuator activations and the solver's warm start zero (the source
    /// does not record them; a cold warm start only changes the solver's
    /// first iterate, so rollouts from it are close to, not bit for bit,
    /// the recorded ones).
    fn fill(&self, t: usize, qpos: &[f64], qvel: &[f64], out: &mut [f64]) {
        out.fill(0.0);
        if self.at == 1 {
            out[0] = t as f64 * self.dt;
        }
        let (q, v) = (self.at, self.at + self.nq);
        out[q..v].copy_from_slice(qpos);
        out[v..v + self.nv].copy_from_slice(qvel);
    }
}

/// The outcome of an import.
#[derive(Clone, Debug)]
pub struct Imported {
    /// The batch file in the cache.
    pub path: PathBuf,
    /// Its header.
    pub header: BatchHeader,
    /// Whether the cache held it already.
    pub reused: bool,
    /// Steps that end in a termination (not_done = 0).
    pub terminals: u64,
    /// Steps cut by a time limit.
    pub truncations: u64,
}

impl Cache {
    /// Where the batch of a dataset lives.
    ///
    /// # Errors
    /// If the env is unknown.
    pub fn dataset_path(&self, cell: &DatasetCell) -> Result<PathBuf, crate::GenError> {
        Ok(self.dir().join(format!("{}.bin", cell.hash()?)))
    }

    /// Imports `source` as a batch on `cell.env` (made by
    /// [`DatasetSource::cell`]), or finds it in the cache.
    ///
    /// # Errors
    /// [`ImportError`] naming the source file and key of bad input, or the
    /// cache file that cannot be written.
    pub fn import(
        &self,
        source: &DatasetSource,
        cell: &DatasetCell,
    ) -> Result<Imported, ImportError> {
        let path = self.dataset_path(cell)?;
        if let Some(message) = crate::set_aside_if_bad(&path)? {
            log::warn!("{message}");
        }
        if path.is_file() {
            let file = crate::open_cached(&path)?;
            let b = file.buffer();
            let terminals = (0..b.len()).filter(|&i| !b.not_done(i)).count() as u64;
            let truncations = file.header().config["truncations"].as_u64().unwrap_or(0);
            return Ok(Imported {
                path,
                header: file.header().clone(),
                reused: true,
                terminals,
                truncations,
            });
        }
        std::fs::create_dir_all(self.dir()).map_err(|e| BatchError::Io {
            path: self.dir().to_path_buf(),
            source: e,
        })?;
        write_dataset(source, cell, &path)
    }

    /// Reads every episode of `source` as [`Cache::import`] would, writing
    /// nothing (so that any process may, lock or none): the contents' first
    /// defect, or `Ok` when the dataset imports (or is in the cache).
    ///
    /// # Errors
    /// [`ImportError`] naming the source file and key of bad input.
    pub fn check_import(
        &self,
        source: &DatasetSource,
        cell: &DatasetCell,
    ) -> Result<(), ImportError> {
        if self.dataset_path(cell)?.is_file() {
            return Ok(());
        }
        let (shape, _) = import_shape(source, cell)?;
        source.read_episodes(shape, &mut |_, _| Ok(()))
    }
}

/// The shape `source` is read in on `cell.env`, and its physics layout.
fn import_shape(
    source: &DatasetSource,
    cell: &DatasetCell,
) -> Result<(Shape, Option<StateLayout>), ImportError> {
    let spec = mjenv::make(&cell.env)?.spec().clone();
    let layout = if source.has_physics() {
        Some(StateLayout::of(&cell.env)?)
    } else {
        None
    };
    let shape = Shape {
        obs: spec.obs_dim,
        action: spec.act_dim,
        physics: layout.as_ref().map(|l| (l.nq, l.nv)),
    };
    Ok((shape, layout))
}

/// Reads every episode of `source` into the batch file `path`.
fn write_dataset(
    source: &DatasetSource,
    cell: &DatasetCell,
    path: &Path,
) -> Result<Imported, ImportError> {
    let spec = mjenv::make(&cell.env)?.spec().clone();
    let (shape, layout) = import_shape(source, cell)?;
    let (obs_dim, act_dim) = (spec.obs_dim, spec.act_dim);
    let mut buffer = ReplayBuffer::with_capacity(obs_dim, act_dim, source.total_steps());
    let states_path = path.with_extension("states.tmp");
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |e| BatchError::Io { path: p, source: e }
    };
    let file = File::create(&states_path).map_err(io(&states_path))?;
    let mut states = BufWriter::with_capacity(1 << 20, file);
    let mut state = vec![0.0; layout.as_ref().map_or(0, |l| l.size)];
    let mut returns = Vec::new();
    let (mut terminals, mut truncations) = (0u64, 0u64);
    let result = source.read_episodes(shape, &mut |index, episode| {
        let mut total = 0.0;
        for t in 0..episode.steps() {
            let terminal = episode.terminations[t] && !episode.truncations[t];
            terminals += u64::from(terminal);
            truncations += u64::from(episode.truncations[t]);
            buffer.push(Transition {
                obs: &episode.observations[t * obs_dim..(t + 1) * obs_dim],
                action: &episode.actions[t * act_dim..(t + 1) * act_dim],
                reward: episode.rewards[t],
                next_obs: match &episode.next_observations {
                    Some(next) => &next[t * obs_dim..(t + 1) * obs_dim],
                    None => &episode.observations[(t + 1) * obs_dim..(t + 2) * obs_dim],
                },
                not_done: !terminal,
                episode: index as u32,
                t: t as u32,
            });
            total += episode.rewards[t];
            if let (Some(layout), Some(p)) = (&layout, &episode.physics) {
                layout.fill(
                    t,
                    &p.qpos[t * layout.nq..(t + 1) * layout.nq],
                    &p.qvel[t * layout.nv..(t + 1) * layout.nv],
                    &mut state,
                );
                for v in &state {
                    states
                        .write_all(&v.to_le_bytes())
                        .map_err(io(&states_path))?;
                }
            }
        }
        returns.push(total);
        Ok(())
    });
    let written = result.and_then(|()| {
        states.flush().map_err(io(&states_path))?;
        drop(states);
        let episodes = returns.len() as u64;
        let header = BatchHeader {
            hash: cell.hash()?,
            env: spec.name.to_string(),
            model_sha256: spec.model.map(|m| m.sha256()),
            kind: DATASET_KIND.into(),
            config: serde_json::json!({
                "cell": cell,
                "source": source.describe(),
                "physics_state": layout.is_some(),
                "truncations": truncations,
            }),
            dims: BufferDims {
                obs: obs_dim,
                action: act_dim,
                state: layout.as_ref().map_or(0, |l| l.size),
            },
            transitions: 0,
            episodes,
            // Every episode of a Minari dataset ends in a termination or a
            // truncation (DataCollector._flush_to_storage marks a cut one truncated).
            complete_episodes: episodes,
            mean_episode_return: crate::evaluate::mean_std(&returns).0,
            schedule: Vec::new(),
            behavioral_curve: Vec::new(),
            columns: Vec::new(),
        };
        let mut states = File::open(&states_path).map_err(io(&states_path))?;
        write_batch(path, header.clone(), &buffer, &mut states)?;
        Ok(header)
    });
    let _ = std::fs::remove_file(&states_path);
    let mut header = written?;
    header.transitions = buffer.len() as u64;
    Ok(Imported {
        path: path.to_path_buf(),
        header,
        reused: false,
        terminals,
        truncations,
    })
}
