//! One run cell: train an agent on a batch for its iterations (or replay a
//! concurrent batch's schedule), evaluate it by the protocol, log everything
//! to MCAP, checkpoint at every evaluation, and resume from the last
//! checkpoint with exactly the metrics an uninterrupted run would have.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use agents::{Agent, AgentConfig, Dims, Sampler};
use batch_gen::{BatchFile, mean_std};
use nn::{Checkpoint, CheckpointError};

use crate::mcap_log::{
    BatchInfo, BehavioralReturn, EvalReturn, LogError, RunLog, RunMeta, TrainLoss, TrueValue,
    ValueEstimate,
};
use crate::protocol::{EvalConfig, Evaluator, ProtocolError};

/// Everything that determines one run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RunConfig {
    /// Task name.
    pub env: String,
    /// Batch type (`concurrent` replays the batch's schedule).
    pub batch_kind: String,
    /// The batch file.
    pub batch: PathBuf,
    /// The agent's label.
    pub label: String,
    /// The agent.
    pub agent: AgentConfig,
    /// Run seed (networks, sampling, evaluation).
    pub seed: u64,
    /// Training iterations (ignored by concurrent runs, whose schedule decides).
    pub iterations: u64,
    /// The evaluation protocol.
    pub eval: EvalConfig,
}

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// Every iteration ran; the log is finished.
    Finished,
    /// Stopped on request; the last checkpoint resumes it.
    Stopped,
}

/// What a run reports as it goes.
#[derive(Clone, Copy, Debug, Default)]
pub struct Status {
    /// Iterations done.
    pub iteration: u64,
    /// Iterations in all.
    pub total: u64,
    /// The last evaluation's mean return.
    pub last_return: Option<f64>,
    /// Wall seconds spent in evaluations (returns, value estimates, Monte
    /// Carlo rollouts) in this process.
    pub eval_seconds: f64,
    /// Wall seconds of the whole run in this process.
    pub wall_seconds: f64,
}

/// Errors of a run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The batch could not be read.
    #[error(transparent)]
    Batch(#[from] batch_gen::BatchError),
    /// The agent could not be built or restored.
    #[error(transparent)]
    Agent(#[from] agents::AgentError),
    /// An evaluation failed.
    #[error(transparent)]
    Protocol(#[from] ProtocolError),
    /// The log could not be written.
    #[error(transparent)]
    Log(#[from] LogError),
    /// A checkpoint could not be written or read.
    #[error("checkpoint {path}: {message}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// The seed of an offline agent's networks and mini-batch sampling.
///
/// The behavioural agent is DDPG seeded with the batch's seed, which is the
/// run's (`batch_gen`). An offline DDPG seeded alike would start from the
/// behavioural agent's very weights and, on a concurrent batch, retrace its
/// training bit for bit: no off-policy agent at all. The paper's is "a
/// second, randomly initialized agent" (supplementary §F), so DDPG runs draw
/// from a seed derived from the run seed. The other agents' networks are not
/// the behavioural agent's and keep the run seed **(decision)**.
pub fn agent_seed(agent: &AgentConfig, seed: u64) -> u64 {
    /// "offline" in ASCII: far from any seed a spec lists.
    const OFFLINE: u64 = 0x6f66_666c_696e_6500;
    match agent {
        AgentConfig::Ddpg(_) => seed ^ OFFLINE,
        _ => seed,
    }
}

/// Where each training iteration samples from: the whole batch, or for a
/// concurrent batch the prefix the behavioural buffer had at that point.
struct Schedule {
    /// `(last iteration of the entry, transitions to sample from)`, cumulative.
    ends: Vec<(u64, usize)>,
}

impl Schedule {
    fn new(batch: &BatchFile, config: &RunConfig) -> Self {
        if config.batch_kind == "concurrent" {
            let mut total = 0;
            let ends = batch
                .header()
                .schedule
                .iter()
                .map(|&(n, len)| {
                    total += len;
                    (total, n as usize)
                })
                .collect();
            Schedule { ends }
        } else {
            Schedule {
                ends: vec![(config.iterations, batch.buffer().len())],
            }
        }
    }

    fn total(&self) -> u64 {
        self.ends.last().map_or(0, |e| e.0)
    }

    /// Transitions iteration `i` (1-based) samples from.
    fn prefix(&self, i: u64) -> usize {
        let k = self.ends.partition_point(|e| e.0 < i);
        self.ends[k.min(self.ends.len() - 1)].1
    }
}

/// The checkpoint at `path`; one that cannot be read as a checkpoint (cut
/// short, overwritten, damaged) is moved aside to `<path>.corrupt`, said so,
/// and `None` returned: the run starts again from iteration 0, which gives
/// the uninterrupted run's numbers.
fn load_or_set_aside(path: &Path) -> Result<Option<Checkpoint>, RunError> {
    let e = match Checkpoint::load(path) {
        Ok(ckpt) => return Ok(Some(ckpt)),
        Err(CheckpointError::Io { source, .. }) => return Err(ckpt_err(path)(source.to_string())),
        Err(e) => e,
    };
    let mut aside = path.as_os_str().to_owned();
    aside.push(".corrupt");
    let aside = PathBuf::from(aside);
    std::fs::rename(path, &aside).map_err(|e| ckpt_err(path)(e.to_string()))?;
    log::warn!(
        "{}: {e}; moved aside to {}, running it again from the start",
        path.display(),
        aside.display()
    );
    Ok(None)
}

fn ckpt_err(path: &Path) -> impl Fn(String) -> RunError + '_ {
    move |message| RunError::Checkpoint {
        path: path.to_path_buf(),
        message,
    }
}

/// Runs (or resumes) one cell, logging to `log_path`, checkpointing to
/// `checkpoint_path` at every evaluation; `stop` ends it early (resumable),
/// `on_status` follows every iteration. Removes the checkpoint when finished.
/// A log that lacks the evaluation its checkpoint was taken at
/// ([`LogError::BehindCheckpoint`]) is not resumed: the run starts again
/// from iteration 0, with a warning.
///
/// # Errors
/// If the batch, the agent, an evaluation, the log or a checkpoint fails.
pub fn execute(
    config: &RunConfig,
    log_path: &Path,
    checkpoint_path: &Path,
    stop: &AtomicBool,
    on_status: &mut dyn FnMut(Status),
) -> Result<Outcome, RunError> {
    // The batch is the one the spec asked for, or the run does not start.
    let batch = batch_gen::open_cached(&config.batch).map_err(|e| match e {
        batch_gen::GenError::Batch(b) => RunError::Batch(b),
        other => RunError::Batch(batch_gen::BatchError::Identity {
            path: config.batch.clone(),
            message: other.to_string(),
        }),
    })?;
    let env = mjenv::make(&config.env).map_err(ProtocolError::from)?;
    let spec = env.spec();
    let dims = Dims {
        state_dim: spec.obs_dim,
        action_dim: spec.act_dim,
        max_action: spec.max_action(),
    };
    let schedule = Schedule::new(&batch, config);
    let total = schedule.total();
    // Settings that follow the run's length (IQL's lr schedule) get it.
    let agent_config = config.agent.for_run(total);
    let mut agent = agent_config.build(dims, agent_seed(&config.agent, config.seed))?;
    let mut evaluator = Evaluator::new(&config.env, config.seed, &config.eval)?;
    let cfg = &config.eval;

    let mut extra = BTreeMap::new();
    extra.insert("env".to_string(), config.env.clone());
    extra.insert("batch".to_string(), config.batch_kind.clone());
    extra.insert("agent".to_string(), config.label.clone());
    // Where the run ran (the numbers are the same on every path and CPU).
    extra.insert("kernel_path".to_string(), nn::kernel_path().to_string());
    extra.insert("cpu".to_string(), nn::cpu_model());
    // A batch without physics states (a dataset that records no qpos and
    // qvel) has nothing to restore: its Monte Carlo true value is skipped,
    // and the log says so, rather than being made up.
    let true_values = batch.header().dims.state > 0;
    if !true_values {
        let why = NO_TRUE_VALUE.to_string();
        log::warn!("{}: {why}", config.batch.display());
        extra.insert("true_value".to_string(), why);
    }
    // A dataset's own reference returns (Minari's ref_min_score and
    // ref_max_score) set its normalized scores' 0 and 100.
    let source = &batch.header().config["source"];
    for key in ["ref_min_score", "ref_max_score"] {
        if let Some(v) = source[key].as_f64().filter(|v| v.is_finite()) {
            extra.insert(key.to_string(), v.to_string());
        }
    }
    let meta = RunMeta {
        config: serde_json::json!({ "run": config, "agent_resolved": agent.config() }),
        crate_version: env!("CARGO_PKG_VERSION").to_string(),
        batch_hash: batch.header().hash.clone(),
        seed: config.seed,
        extra,
    };

    let mut last_return = None;
    let mut loss_sums: BTreeMap<&'static str, f64> = BTreeMap::new();
    let mut resumed = None;
    let ckpt = if checkpoint_path.is_file() && log_path.is_file() {
        load_or_set_aside(checkpoint_path)?
    } else {
        None
    };
    if let Some(ckpt) = ckpt {
        agent.restore(&ckpt)?;
        let rng = ckpt
            .metadata("eval_rng")
            .and_then(agents::decode_rng)
            .ok_or_else(|| {
                ckpt_err(checkpoint_path)(
                    "the evaluation generator's state is missing or malformed".into(),
                )
            })?;
        evaluator.set_rng(rng);
        let iteration = agent.iterations();
        match RunLog::resume(log_path, &meta, iteration) {
            Ok(log) => {
                last_return = ckpt.metadata("last_return").and_then(|v| v.parse().ok());
                resumed = Some((log, iteration));
            }
            // The log lost what came before the checkpoint: only a run from
            // the start gives the uninterrupted run's log.
            Err(e @ LogError::BehindCheckpoint { .. }) => {
                log::warn!("{e}: running it again from the start");
                std::fs::remove_file(checkpoint_path)
                    .map_err(|e| ckpt_err(checkpoint_path)(e.to_string()))?;
                agent = agent_config.build(dims, agent_seed(&config.agent, config.seed))?;
                evaluator = Evaluator::new(&config.env, config.seed, &config.eval)?;
            }
            Err(e) => return Err(e.into()),
        }
    }
    let (mut log, start) = match resumed {
        Some(resumed) => resumed,
        None => {
            let mut log = RunLog::create(log_path, &meta)?;
            let h = batch.header();
            log.log(&BatchInfo {
                iteration: 0,
                transitions: h.transitions,
                episodes: h.episodes,
                mean_episode_return: h.mean_episode_return,
            })?;
            if config.batch_kind == "concurrent" {
                for &(step, mean) in &h.behavioral_curve {
                    log.log(&BehavioralReturn {
                        iteration: step,
                        mean,
                    })?;
                }
            }
            let pairs = cfg.pairs.pool(schedule.prefix(0), batch.buffer().len());
            let r = evaluate_returns(
                &mut evaluator,
                agent.as_mut(),
                (&batch, pairs),
                true_values,
                0,
                &mut log,
            )?;
            last_return = Some(r);
            let q = value_estimate(&mut evaluator, agent.as_mut(), (&batch, pairs), 0);
            log.log(&q)?;
            log.flush()?;
            (log, 0)
        }
    };

    let b = batch.buffer();
    let started = std::time::Instant::now();
    let mut eval_seconds = 0.0;
    for i in start + 1..=total {
        if stop.load(Ordering::Relaxed) {
            log.flush()?;
            return Ok(Outcome::Stopped);
        }
        let n = schedule.prefix(i);
        let losses = if n == b.len() {
            agent.train(b)
        } else {
            agent.train(&b.prefix(n) as &dyn Sampler)
        };
        for &(name, v) in losses {
            *loss_sums.entry(name).or_insert(0.0) += v;
        }
        if i % cfg.loss_every == 0 || i == total {
            let window = if i % cfg.loss_every == 0 {
                cfg.loss_every
            } else {
                i % cfg.loss_every
            };
            let losses = loss_sums
                .iter()
                .map(|(k, v)| (k.to_string(), v / window as f64))
                .collect();
            log.log(&TrainLoss {
                iteration: i,
                losses,
            })?;
            loss_sums.clear();
        }
        let eval_started = std::time::Instant::now();
        let pairs = cfg.pairs.pool(n, b.len());
        if i % cfg.value_every == 0 {
            let q = value_estimate(&mut evaluator, agent.as_mut(), (&batch, pairs), i);
            log.log(&q)?;
        }
        if i % cfg.every == 0 || i == total {
            last_return = Some(evaluate_returns(
                &mut evaluator,
                agent.as_mut(),
                (&batch, pairs),
                true_values,
                i,
                &mut log,
            )?);
            log.flush()?;
            // A stop that came during the evaluation may mean that another
            // process owns the cell now: no checkpoint after it.
            if i < total && stop.load(Ordering::Relaxed) {
                return Ok(Outcome::Stopped);
            }
            if i < total && i % cfg.loss_every == 0 {
                save_checkpoint(agent.as_ref(), &evaluator, last_return, checkpoint_path)?;
            }
        }
        eval_seconds += eval_started.elapsed().as_secs_f64();
        on_status(Status {
            iteration: i,
            total,
            last_return,
            eval_seconds,
            wall_seconds: started.elapsed().as_secs_f64(),
        });
    }
    log.finish()?;
    let _ = std::fs::remove_file(checkpoint_path);
    Ok(Outcome::Finished)
}

/// What the `true_value` entry of a run's metadata says when the batch has
/// no physics state (no `/value/true` messages are logged then).
pub const NO_TRUE_VALUE: &str = "skipped: the batch has no physics state (a dataset without \
     infos/qpos and infos/qvel), so no Monte Carlo true value can be rolled out";

/// Logs the return and, when `true_values`, the Monte Carlo true value on
/// pairs from the batch's first `len` transitions at iteration `i`;
/// returns the mean return.
fn evaluate_returns(
    evaluator: &mut Evaluator,
    agent: &mut dyn Agent,
    (batch, len): (&BatchFile, usize),
    true_values: bool,
    i: u64,
    log: &mut RunLog,
) -> Result<f64, RunError> {
    let returns = evaluator.returns(agent);
    let (mean, std) = mean_std(&returns);
    log.log(&EvalReturn {
        iteration: i,
        mean,
        std,
        returns,
    })?;
    if !true_values {
        return Ok(mean);
    }
    let mc = evaluator.true_value(agent, batch, len)?;
    log.log(&TrueValue {
        iteration: i,
        mc_mean: mc.mean,
        mc_std: mc.std,
        n: mc.n as u64,
    })?;
    Ok(mean)
}

fn value_estimate(
    evaluator: &mut Evaluator,
    agent: &mut dyn Agent,
    (batch, len): (&BatchFile, usize),
    i: u64,
) -> ValueEstimate {
    let q = evaluator.value_estimate(agent, batch, len);
    ValueEstimate {
        iteration: i,
        q_mean: q.unwrap_or(f64::NAN),
    }
}

fn save_checkpoint(
    agent: &dyn Agent,
    evaluator: &Evaluator,
    last_return: Option<f64>,
    path: &Path,
) -> Result<(), RunError> {
    let mut ckpt = agent.checkpoint();
    let rng = evaluator.rng();
    let seed: String = rng.get_seed().iter().map(|b| format!("{b:02x}")).collect();
    ckpt.set_metadata(
        "eval_rng",
        format!("{seed}:{}:{}", rng.get_stream(), rng.get_word_pos()),
    );
    if let Some(r) = last_return {
        ckpt.set_metadata("last_return", r.to_string());
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| ckpt_err(path)(e.to_string()))?;
    }
    ckpt.save(path).map_err(|e| ckpt_err(path)(e.to_string()))
}
