//! Generating batches: behavioural trainings (shared between the batch types
//! that need the same one), expert and random collections, all cached under
//! their content hash and reused.

use std::path::{Path, PathBuf};

use agents::{Agent, AgentRng, Ddpg, Dims};
use detmath::StandardNormal;
use mjenv::VecEnv;
use nn::{Checkpoint, Matrix};
use rand::{RngExt, SeedableRng};

use crate::GenError;
use crate::buffer::ReplayBuffer;
use crate::evaluate::{episode_returns, eval_reset_seeds, mean_std};
use crate::format::{BatchFile, BatchHeader};
use crate::progress::Progress;
use crate::recorder::{Outcome, Recorder};
use crate::spec::{BatchCell, BatchKind, BehavioralCell};

/// The batch cache: `<dir>/<hash>.bin` for collected batches,
/// `<dir>/behavioral/<hash>.bin` and `.policy` for behavioural runs (their
/// buffers are the final and concurrent batches).
#[derive(Clone, Debug)]
pub struct Cache {
    dir: PathBuf,
}

/// What a behavioural run left.
#[derive(Clone, Debug)]
pub struct BehavioralOutcome {
    /// Its buffer, a batch file.
    pub batch: PathBuf,
    /// Its final policy, a safetensors checkpoint of the DDPG agent.
    pub policy: PathBuf,
    /// Mean return of its final evaluation.
    pub final_return: f64,
}

/// Expert candidates ranked by final evaluation, best first; ties go to the
/// lower seed. Returns the seeds.
pub fn rank_experts(final_returns: &[(u64, f64)]) -> Vec<u64> {
    let mut ranked = final_returns.to_vec();
    ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    ranked.into_iter().map(|(seed, _)| seed).collect()
}

/// Opens a cached batch file and checks that it is the batch its name says:
/// the file's stem is its header's hash, and the generating config in the
/// header hashes to it. A valid batch copied over another's name, or a
/// header edited and re-checksummed, is refused.
///
/// # Errors
/// [`crate::format::BatchError`] naming the file and what does not match.
pub fn open_cached(path: &Path) -> Result<BatchFile, GenError> {
    let file = BatchFile::open(path)?;
    let identity = |message: String| {
        GenError::Batch(crate::format::BatchError::Identity {
            path: path.to_path_buf(),
            message,
        })
    };
    let header = file.header();
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    if header.hash != name {
        return Err(identity(format!(
            "holds batch {} ({} {}), not {name} as its name says: a cached file was \
             replaced by another batch",
            short(&header.hash),
            header.env,
            header.kind
        )));
    }
    let recomputed = if header.kind == crate::dataset::DATASET_KIND {
        serde_json::from_value::<crate::dataset::DatasetCell>(header.config["cell"].clone())
            .map_err(|e| identity(format!("its header's config is not a dataset import: {e}")))?
            .hash()?
    } else if header.kind == "behavioral" {
        serde_json::from_value::<BehavioralCell>(header.config.clone())
            .map_err(|e| identity(format!("its header's config is not a behavioural run: {e}")))?
            .hash()?
    } else {
        serde_json::from_value::<BatchCell>(header.config["cell"].clone())
            .map_err(|e| identity(format!("its header's config is not a batch: {e}")))?
            .hash()?
    };
    if recomputed != header.hash {
        return Err(identity(format!(
            "its header's generating config hashes to {}, not to the {} it claims: the \
             header was edited",
            short(&recomputed),
            short(&header.hash)
        )));
    }
    Ok(file)
}

fn short(hash: &str) -> &str {
    &hash[..hash.len().min(12)]
}

/// Checks a cached batch (see [`open_cached`]); a damaged or misnamed one is
/// moved aside to `<file>.corrupt`, so that it is generated again, and the
/// message says so. `Ok(None)` when the file is absent or sound.
///
/// # Errors
/// If the file cannot be read or moved (I/O), rather than being bad.
pub fn set_aside_if_bad(path: &Path) -> Result<Option<String>, GenError> {
    use crate::format::BatchError as E;
    if !path.is_file() {
        return Ok(None);
    }
    match open_cached(path) {
        Ok(_) => Ok(None),
        Err(GenError::Batch(bad)) if !matches!(bad, E::Io { .. }) => {
            let aside = PathBuf::from(format!("{}.corrupt", path.display()));
            match std::fs::rename(path, &aside) {
                Ok(()) => Ok(Some(format!(
                    "{bad}; kept as {} and generating it again",
                    aside.display()
                ))),
                // Another process set it aside first.
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
                Err(source) => Err(GenError::Batch(E::Io {
                    path: path.to_path_buf(),
                    source,
                })),
            }
        }
        Err(other) => Err(other),
    }
}

fn dims_of(env: &dyn mjenv::Env) -> Dims {
    let s = env.spec();
    Dims {
        state_dim: s.obs_dim,
        action_dim: s.act_dim,
        max_action: s.max_action(),
    }
}

/// Episodes of [`random_policy_return`] **(decision)**.
pub const RANDOM_RETURN_EPISODES: u64 = 10;

/// The uniform random policy's mean undiscounted return on `env`, over
/// [`RANDOM_RETURN_EPISODES`] episodes reset with seeds 0, 1, … and actions
/// from a generator seeded 0: the 0 of our batches' normalized scores, as a
/// random policy's return is D4RL's (`REF_MIN_SCORE`).
///
/// # Errors
/// If the env is unknown.
pub fn random_policy_return(env: &str) -> Result<f64, GenError> {
    let mut env = mjenv::make(env)?;
    let mut rng = AgentRng::seed_from_u64(0);
    let mut action = vec![0.0; env.spec().act_dim];
    let mut total = 0.0;
    for seed in 0..RANDOM_RETURN_EPISODES {
        env.reset(Some(seed));
        loop {
            uniform_action(env.as_ref(), &mut rng, &mut action);
            let step = env.step(&action);
            total += step.reward;
            if step.terminal || step.truncated {
                break;
            }
        }
    }
    Ok(total / RANDOM_RETURN_EPISODES as f64)
}

fn uniform_action(env: &dyn mjenv::Env, rng: &mut AgentRng, out: &mut [f64]) {
    let s = env.spec();
    for (j, a) in out.iter_mut().enumerate() {
        *a = rng.random_range(s.action_low[j]..s.action_high[j]);
    }
}

impl Cache {
    /// A cache in `dir` (created when first written).
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Cache { dir: dir.into() }
    }

    /// The cache directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Where a behavioural run's buffer and policy live.
    ///
    /// # Errors
    /// If the env is unknown.
    pub fn behavioral_paths(&self, cell: &BehavioralCell) -> Result<(PathBuf, PathBuf), GenError> {
        let hash = cell.hash()?;
        let dir = self.dir.join("behavioral");
        Ok((
            dir.join(format!("{hash}.bin")),
            dir.join(format!("{hash}.policy")),
        ))
    }

    /// Where a batch lives (for final and concurrent batches: its behavioural run's buffer).
    ///
    /// # Errors
    /// If the env is unknown.
    pub fn batch_path(&self, cell: &BatchCell) -> Result<PathBuf, GenError> {
        match &cell.kind {
            BatchKind::Final { .. } | BatchKind::Concurrent { .. } => {
                Ok(self.behavioral_paths(&cell.behavioral_needs()[0])?.0)
            }
            _ => Ok(self.dir.join(format!("{}.bin", cell.hash()?))),
        }
    }

    /// The behavioural run `cell`, from the cache or trained now.
    ///
    /// # Errors
    /// If training or writing fails.
    pub fn behavioral(
        &self,
        cell: &BehavioralCell,
        progress: &dyn Progress,
    ) -> Result<BehavioralOutcome, GenError> {
        let (batch, policy) = self.behavioral_paths(cell)?;
        if let Some(message) = set_aside_if_bad(&batch)? {
            progress.note(&message);
        }
        if batch.is_file() && policy.is_file() {
            let file = open_cached(&batch)?;
            let final_return = file
                .header()
                .behavioral_curve
                .last()
                .map_or(f64::NAN, |c| c.1);
            return Ok(BehavioralOutcome {
                batch,
                policy,
                final_return,
            });
        }
        std::fs::create_dir_all(batch.parent().expect("a cache subdirectory")).map_err(
            |source| crate::format::BatchError::Io {
                path: batch.clone(),
                source,
            },
        )?;
        let final_return = train_behavioral(cell, &batch, &policy, progress, &mut |_, _| {})?;
        Ok(BehavioralOutcome {
            batch,
            policy,
            final_return,
        })
    }

    /// The batch `cell`, from the cache or generated now (with the behavioural
    /// runs it needs). Returns its path.
    ///
    /// # Errors
    /// If the settings are invalid, or generation or writing fails.
    pub fn generate(&self, cell: &BatchCell, progress: &dyn Progress) -> Result<PathBuf, GenError> {
        cell.validate()?;
        let path = self.batch_path(cell)?;
        if let Some(message) = set_aside_if_bad(&path)? {
            progress.note(&message);
        }
        if path.is_file() {
            return Ok(path);
        }
        match &cell.kind {
            BatchKind::Final { .. } | BatchKind::Concurrent { .. } => {
                self.behavioral(&cell.behavioral_needs()[0], progress)?;
            }
            BatchKind::Imitation { transitions, .. } => {
                self.collect_expert(cell, *transitions, 0.0, 0.0, &path, progress)?;
            }
            BatchKind::Imperfect {
                transitions,
                random_prob,
                noise,
                ..
            } => {
                self.collect_expert(cell, *transitions, *random_prob, *noise, &path, progress)?;
            }
            BatchKind::Random { transitions } => {
                collect_random(cell, *transitions, &path, progress)?
            }
        }
        Ok(path)
    }

    fn collect_expert(
        &self,
        cell: &BatchCell,
        transitions: u64,
        random_prob: f64,
        noise: f64,
        path: &Path,
        progress: &dyn Progress,
    ) -> Result<(), GenError> {
        let mut finals = Vec::new();
        let mut policies = Vec::new();
        for candidate in cell.behavioral_needs() {
            let outcome = self.behavioral(&candidate, progress)?;
            finals.push((candidate.seed, outcome.final_return));
            policies.push((candidate, outcome));
        }
        let ranked = rank_experts(&finals);
        let expert_seed = ranked[cell.seed as usize];
        let (candidate, outcome) = policies
            .iter()
            .find(|(c, _)| c.seed == expert_seed)
            .expect("a ranked candidate");
        std::fs::create_dir_all(&self.dir).map_err(|source| crate::format::BatchError::Io {
            path: self.dir.clone(),
            source,
        })?;

        let kind_offset = if random_prob > 0.0 || noise > 0.0 {
            2000
        } else {
            1000
        };
        let env_seed = kind_offset + cell.seed;
        let mut rec = Recorder::new(&cell.env, env_seed, transitions as usize, path)?;
        let dims = dims_of(rec.env());
        let mut policy = Ddpg::new(candidate.config.ddpg.clone(), dims, candidate.seed)?;
        policy.restore(&Checkpoint::load(&outcome.policy)?)?;
        let mut rng = AgentRng::seed_from_u64(env_seed);
        let mut obs = Matrix::zeros(1, dims.state_dim);
        let mut action = vec![0.0; dims.action_dim];
        let max = dims.max_action;
        let mut randoms = 0u64;
        progress.start(
            &format!(
                "{} {} expert {} (seed {expert_seed})",
                cell.env,
                cell.kind.name(),
                cell.seed
            ),
            transitions,
        );
        while (rec.buffer.len() as u64) < transitions {
            if progress.stopped() {
                return Err(GenError::Stopped);
            }
            if random_prob > 0.0 && rng.random_range(0.0..1.0) < random_prob {
                uniform_action(rec.env(), &mut rng, &mut action);
                randoms += 1;
            } else {
                for (o, &x) in obs.row_mut(0).iter_mut().zip(rec.obs()) {
                    *o = x as f32;
                }
                let acted = policy.act(&obs);
                for (a, &x) in action.iter_mut().zip(acted.row(0)) {
                    let n: f64 = if noise > 0.0 {
                        rng.sample(StandardNormal)
                    } else {
                        0.0
                    };
                    *a = (f64::from(x) + noise * max * n).clamp(-max, max);
                }
            }
            let before = rec.buffer.len();
            rec.step(&action)?;
            progress.advance((rec.buffer.len() - before) as u64);
        }
        let ranking: Vec<serde_json::Value> = ranked
            .iter()
            .map(|s| {
                let r = finals.iter().find(|f| f.0 == *s).expect("ranked").1;
                serde_json::json!({ "seed": s, "final_return": r })
            })
            .collect();
        let header = header_for(
            cell.hash()?,
            rec.env(),
            cell.kind.name(),
            serde_json::json!({
                "cell": cell,
                "expert_seed": expert_seed,
                "candidates_ranked": ranking,
                "random_actions": randoms,
            }),
            Vec::new(),
            BatchFile::open(&outcome.batch)?
                .header()
                .behavioral_curve
                .clone(),
        );
        let mean =
            rec.complete_returns.iter().sum::<f64>() / rec.complete_returns.len().max(1) as f64;
        rec.write(path, header)?;
        progress.finish(&format!(
            "{} transitions, mean episode return {mean:.1}",
            transitions
        ));
        Ok(())
    }
}

fn header_for(
    hash: String,
    env: &dyn mjenv::Env,
    kind: &str,
    config: serde_json::Value,
    schedule: Vec<(u64, u64)>,
    behavioral_curve: Vec<(u64, f64)>,
) -> BatchHeader {
    BatchHeader {
        hash,
        env: env.spec().name.to_string(),
        model_sha256: env.spec().model.map(|m| m.sha256()),
        kind: kind.to_string(),
        config,
        dims: crate::buffer::BufferDims {
            obs: 0,
            action: 0,
            state: 0,
        },
        transitions: 0,
        episodes: 0,
        complete_episodes: 0,
        mean_episode_return: 0.0,
        schedule,
        behavioral_curve,
        columns: Vec::new(),
    }
}

/// Mean return of `policy` over the evaluation episodes of a run seeded `seed`.
fn evaluate(venv: &mut VecEnv, policy: &mut dyn Agent, seeds: &[u64]) -> f64 {
    mean_std(&episode_returns(venv, policy, seeds)).0
}

/// Trains the behavioural DDPG of `cell` (SPEC.md §4): uniform random actions
/// for the first `start_steps`, then the policy's action plus exploration
/// noise; after each episode, as many training iterations as it had steps;
/// an evaluation at step 0, every `eval_every` steps and at the end. Writes
/// the policy, then the buffer (with the schedule and the curve).
///
/// `at_episode_end(buffer, len)` is called at each episode end, before the
/// behavioural agent trains, with the live buffer and the episode's length:
/// what a concurrently trained agent would see.
pub fn train_behavioral(
    cell: &BehavioralCell,
    batch: &Path,
    policy_path: &Path,
    progress: &dyn Progress,
    at_episode_end: &mut dyn FnMut(&ReplayBuffer, u64),
) -> Result<f64, GenError> {
    let cfg = &cell.config;
    let start = cfg.start_steps.expect("a resolved behavioural config");
    let mut rec = Recorder::new(&cell.env, cell.seed, cfg.steps as usize, batch)?;
    let dims = dims_of(rec.env());
    let mut agent = Ddpg::new(cfg.ddpg.clone(), dims, cell.seed)?;
    let mut rng = AgentRng::seed_from_u64(cell.seed);
    rng.set_stream(7);
    let mut venv = VecEnv::new(&cell.env, cfg.eval_episodes)?;
    let seeds = eval_reset_seeds(cell.seed, cfg.eval_episodes);
    let mut curve = vec![(0, evaluate(&mut venv, &mut agent, &seeds))];
    let mut schedule = Vec::new();
    let mut obs = Matrix::zeros(1, dims.state_dim);
    let mut action = vec![0.0; dims.action_dim];
    progress.start(
        &format!(
            "{} behavioral seed {} (noise {})",
            cell.env, cell.seed, cfg.exploration_noise
        ),
        cfg.steps,
    );
    for step in 0..cfg.steps {
        if progress.stopped() {
            return Err(GenError::Stopped);
        }
        if step < start {
            uniform_action(rec.env(), &mut rng, &mut action);
        } else {
            for (o, &x) in obs.row_mut(0).iter_mut().zip(rec.obs()) {
                *o = x as f32;
            }
            let acted = agent.act_explore(&obs, cfg.exploration_noise, &mut rng);
            for (a, &x) in action.iter_mut().zip(acted.row(0)) {
                *a = f64::from(x);
            }
        }
        if let Outcome::Ended(len) = rec.step(&action)? {
            schedule.push((rec.buffer.len() as u64, u64::from(len)));
            at_episode_end(&rec.buffer, u64::from(len));
            for _ in 0..len {
                agent.train(&rec.buffer);
            }
        }
        if (step + 1) % cfg.eval_every == 0 {
            curve.push((step + 1, evaluate(&mut venv, &mut agent, &seeds)));
        }
        progress.advance(1);
    }
    if !cfg.steps.is_multiple_of(cfg.eval_every) {
        curve.push((cfg.steps, evaluate(&mut venv, &mut agent, &seeds)));
    }
    let final_return = curve.last().expect("an evaluation").1;

    let tmp = policy_path.with_extension("policy.tmp");
    agent.checkpoint().save(&tmp)?;
    std::fs::rename(&tmp, policy_path).map_err(|source| crate::format::BatchError::Io {
        path: policy_path.to_path_buf(),
        source,
    })?;
    let header = header_for(
        cell.hash()?,
        rec.env(),
        "behavioral",
        serde_json::to_value(cell).expect("serialises"),
        schedule,
        curve,
    );
    rec.write(batch, header)?;
    progress.finish(&format!("final evaluation {final_return:.1}"));
    Ok(final_return)
}

/// `transitions` of uniformly random actions (§D.3), env and actions seeded by the cell's seed.
fn collect_random(
    cell: &BatchCell,
    transitions: u64,
    path: &Path,
    progress: &dyn Progress,
) -> Result<(), GenError> {
    std::fs::create_dir_all(path.parent().expect("a cache dir")).map_err(|source| {
        crate::format::BatchError::Io {
            path: path.to_path_buf(),
            source,
        }
    })?;
    let mut rec = Recorder::new(&cell.env, 3000 + cell.seed, transitions as usize, path)?;
    let mut rng = AgentRng::seed_from_u64(3000 + cell.seed);
    let mut action = vec![0.0; rec.env().spec().act_dim];
    progress.start(
        &format!("{} random seed {}", cell.env, cell.seed),
        transitions,
    );
    while (rec.buffer.len() as u64) < transitions {
        if progress.stopped() {
            return Err(GenError::Stopped);
        }
        uniform_action(rec.env(), &mut rng, &mut action);
        let before = rec.buffer.len();
        rec.step(&action)?;
        progress.advance((rec.buffer.len() - before) as u64);
    }
    let header = header_for(
        cell.hash()?,
        rec.env(),
        "random",
        serde_json::json!({ "cell": cell }),
        Vec::new(),
        Vec::new(),
    );
    rec.write(path, header)?;
    progress.finish(&format!("{transitions} transitions"));
    Ok(())
}

/// Trains `agent` "concurrently" from a finished behavioural buffer: after
/// each recorded episode end `(n, len)`, `len` iterations sampling uniformly
/// from the first `n` transitions, exactly as an agent trained alongside the
/// behavioural one would have. `on_iteration(iteration, losses)` follows each
/// iteration; replay starts after `skip` iterations (to resume).
pub fn replay_concurrent(
    schedule: &[(u64, u64)],
    buffer: &ReplayBuffer,
    agent: &mut dyn Agent,
    skip: u64,
    on_iteration: &mut dyn FnMut(u64, &agents::Losses),
) {
    let mut iteration = 0u64;
    for &(n, len) in schedule {
        let prefix = buffer.prefix(n as usize);
        for _ in 0..len {
            iteration += 1;
            if iteration <= skip {
                continue;
            }
            let losses = agent.train(&prefix);
            on_iteration(iteration, losses);
        }
    }
}
