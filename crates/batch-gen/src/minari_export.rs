//! `batchrl batch export FILE --minari DIR`: a batch as a Minari dataset
//! (Farama-Foundation/Minari 0.5) that `minari.load_dataset` opens, in
//! either storage backend, laid out as minari's own writers lay it out
//! (see [`crate::minari`], [`crate::minari_hdf5`], [`crate::minari_arrow`]
//! for the reading side).
//!
//! A batch's transitions become episodes: transitions of one episode index
//! in a row, chained (`next_obs` of a step is `obs` of the next). Each
//! episode gets T + 1 observations (its first `obs`, then every `next_obs`)
//! and T actions, rewards, terminations and truncations: `terminations` is
//! true where the batch has a true terminal (`not_done = 0`), which ends an
//! episode; `truncations` is true on the last step of every other episode
//! (cut by the time limit, by a refused step or by the end of the buffer),
//! so a truncated episode keeps its bootstrap. A batch whose transitions do
//! not chain, or whose terminal is not an episode's last step, is refused.
//!
//! Element types follow what minari's `DataCollector` writes for a
//! Gymnasium MuJoCo task: observations and rewards `float64` (the batch's
//! `f32` values widened, so exact), actions `float32` (as stored), flags
//! `bool`. With a physics state, `infos/qpos` and `infos/qvel` (`float64`,
//! exact) hold the state before each step and, in the last row, the state
//! after the final step, replayed from the stored state and action.
//!
//! The dataset is written into a temporary directory beside `DIR` and
//! renamed into place when complete, so a killed export leaves nothing
//! that looks like a dataset at `DIR`.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{ArrayRef, BooleanArray, FixedSizeListArray, Float64Array, RecordBatch};
use arrow_schema::{DataType, Field, Fields, Schema};
use serde_json::{Value, json};

use crate::format::{BatchError, BatchFile, BatchHeader};
use crate::minari::{HDF5_FILE, METADATA_FILE};

/// The minari version whose layout is written (`metadata.json`'s `minari_version`).
pub const MINARI_VERSION: &str = "0.5.4";

/// Minari's storage backends.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// `main_data.hdf5`, one group per episode.
    Hdf5,
    /// One directory of Arrow IPC files per episode.
    Arrow,
}

impl Format {
    /// `metadata.json`'s `data_format`.
    pub fn name(self) -> &'static str {
        match self {
            Format::Hdf5 => "hdf5",
            Format::Arrow => "arrow",
        }
    }
}

/// Errors of a Minari export.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The batch could not be read.
    #[error(transparent)]
    Batch(#[from] BatchError),
    /// The batch, a flag or the target cannot be exported as asked.
    #[error("{}: {key}: {message}", path.display())]
    Bad {
        /// The batch file or the target directory.
        path: PathBuf,
        /// What in it (`episode`, `--id`, a transition).
        key: String,
        /// What is wrong.
        message: String,
    },
    /// The batch's task could not be made to replay its physics state.
    #[error(transparent)]
    Env(#[from] mjenv::EnvError),
    /// Writing the dataset failed.
    #[error("{}: writing failed: {message}", path.display())]
    Write {
        /// The file or directory being written.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

impl ExportError {
    /// Whether the error is the input's fault (exit 2) rather than a failed
    /// write (exit 1).
    pub fn is_bad_input(&self) -> bool {
        match self {
            ExportError::Batch(e) => !matches!(e, BatchError::Io { .. }),
            ExportError::Bad { .. } => true,
            ExportError::Env(mjenv::EnvError::Unknown { .. }) => true,
            ExportError::Env(_) | ExportError::Write { .. } => false,
        }
    }
}

fn bad(path: &Path, key: impl Into<String>, message: impl Into<String>) -> ExportError {
    ExportError::Bad {
        path: path.to_path_buf(),
        key: key.into(),
        message: message.into(),
    }
}

fn write_err(path: &Path) -> impl Fn(String) -> ExportError + '_ {
    move |message| ExportError::Write {
        path: path.to_path_buf(),
        message,
    }
}

/// What an export wrote.
#[derive(Clone, Debug)]
pub struct Exported {
    /// `metadata.json`'s `dataset_id`.
    pub dataset_id: String,
    /// Episodes written.
    pub episodes: usize,
    /// Steps written.
    pub steps: usize,
    /// Whether the episodes' infos hold `qpos` and `qvel`.
    pub physics: bool,
}

/// One episode of a batch, its arrays as Minari stores them.
#[derive(Clone, Debug, Default)]
struct Episode {
    /// `(T + 1) × obs`.
    observations: Vec<f64>,
    /// `T × action`.
    actions: Vec<f32>,
    rewards: Vec<f64>,
    terminations: Vec<bool>,
    truncations: Vec<bool>,
    /// `(T + 1) × nq` and `(T + 1) × nv`, when the batch has a physics state.
    physics: Option<(Vec<f64>, Vec<f64>)>,
}

impl Episode {
    fn steps(&self) -> usize {
        self.rewards.len()
    }
}

/// The episodes of a batch as index ranges, checked to be representable:
/// chained, with a terminal only at an episode's last step.
fn episode_ranges(batch: &BatchFile) -> Result<Vec<std::ops::Range<usize>>, ExportError> {
    let b = batch.buffer();
    let path = batch.path();
    let mut ranges = Vec::new();
    let mut start = 0;
    for i in 0..b.len() {
        let last = i + 1 == b.len() || b.episode(i + 1) != b.episode(i);
        if !last {
            if !b.not_done(i) {
                return Err(bad(
                    path,
                    format!("transition {i}"),
                    format!(
                        "a terminal inside episode {} (not its last step); a Minari \
                         episode ends at its terminal",
                        b.episode(i)
                    ),
                ));
            }
            if b.next_obs(i) != b.obs(i + 1) {
                return Err(bad(
                    path,
                    format!("transition {}", i + 1),
                    format!(
                        "its obs is not the next_obs of transition {i} in the same episode {}: \
                         the transitions do not chain into a trajectory, which a Minari \
                         episode is",
                        b.episode(i)
                    ),
                ));
            }
            continue;
        }
        ranges.push(start..i + 1);
        start = i + 1;
    }
    Ok(ranges)
}

/// The physics state rows of every transition of `range` and the state
/// after its last step, as `(qpos, qvel)`, replayed on `env`.
fn physics(
    batch: &BatchFile,
    env: &mut dyn mjenv::Env,
    states: &[f64],
    range: std::ops::Range<usize>,
) -> Result<(Vec<f64>, Vec<f64>), ExportError> {
    let b = batch.buffer();
    let d = batch.header().dims.state;
    let (mut qpos, mut qvel) = (Vec::new(), Vec::new());
    let last = range.end - 1;
    for i in range {
        env.restore_state(&states[i * d..(i + 1) * d], b.t(i) as usize)?;
        qpos.extend_from_slice(env.qpos());
        qvel.extend_from_slice(env.qvel());
        if i == last {
            let action: Vec<f64> = b.action(i).iter().map(|&a| f64::from(a)).collect();
            if let Some(fault) = env.step(&action).fault {
                return Err(bad(
                    batch.path(),
                    format!("transition {i}"),
                    format!("replaying its step for the final physics state: {fault}"),
                ));
            }
            qpos.extend_from_slice(env.qpos());
            qvel.extend_from_slice(env.qvel());
        }
    }
    Ok((qpos, qvel))
}

/// The batch's episodes as Minari arrays.
fn episodes(batch: &BatchFile) -> Result<Vec<Episode>, ExportError> {
    let b = batch.buffer();
    let header = batch.header();
    let ranges = episode_ranges(batch)?;
    let (mut env, states) = if header.dims.state > 0 {
        (Some(mjenv::make(&header.env)?), batch.all_states()?)
    } else {
        (None, Vec::new())
    };
    let widen = |row: &[f32]| row.iter().map(|&v| f64::from(v)).collect::<Vec<f64>>();
    ranges
        .into_iter()
        .map(|range| {
            let mut e = Episode::default();
            for i in range.clone() {
                e.observations.extend(widen(b.obs(i)));
                e.actions.extend_from_slice(b.action(i));
                e.rewards.push(f64::from(b.reward(i)));
                e.terminations.push(!b.not_done(i));
                e.truncations.push(false);
            }
            e.observations.extend(widen(b.next_obs(range.end - 1)));
            let end = e.steps() - 1;
            e.truncations[end] = !e.terminations[end];
            if let Some(env) = env.as_mut() {
                e.physics = Some(physics(batch, env.as_mut(), &states, range)?);
            }
            Ok(e)
        })
        .collect()
}

/// A Minari dataset id: `(namespace/)name-vN`, as `minari.dataset.
/// minari_dataset.parse_dataset_id` accepts it.
fn check_id(id: &str) -> Result<(), String> {
    let (name, version) = id
        .rsplit_once("-v")
        .ok_or("a Minari dataset id ends in -v<version>, e.g. batchrl/hopper-v1/final-v0")?;
    let word = |c: char| c.is_alphanumeric() || "_-.:".contains(c);
    if version.is_empty() || !version.chars().all(|c| c.is_ascii_digit()) {
        return Err(format!("version '{version}' after -v is not a number"));
    }
    let parts: Vec<&str> = name.split('/').collect();
    if parts.iter().any(|p| p.is_empty() || !p.chars().all(word)) {
        return Err(
            "namespaces and the name are non-empty words (letters, digits, _ - . :) split by /"
                .into(),
        );
    }
    Ok(())
}

/// The default dataset id: the source's for an imported dataset, else
/// `batchrl/<env>/<kind>-v0`, like Minari's `mujoco/hopper/expert-v0`.
fn default_id(header: &BatchHeader) -> String {
    match header.config["source"]["dataset_id"].as_str() {
        Some(id) if header.kind == crate::DATASET_KIND && check_id(id).is_ok() => id.to_string(),
        _ => format!(
            "batchrl/{}/{}-v0",
            header.env.to_lowercase(),
            header.kind.to_lowercase()
        ),
    }
}

/// Who collected the batch (`algorithm_name`).
fn algorithm_name(header: &BatchHeader) -> Option<String> {
    let source = &header.config["source"];
    match header.kind.as_str() {
        "behavioral" => Some(
            "DDPG behavioural training with exploration noise (batchrl final and concurrent \
             batches)"
                .into(),
        ),
        "imitation" => Some("DDPG expert policy (batchrl imitation batch)".into()),
        "imperfect" => Some(
            "DDPG expert policy with Gaussian noise and random actions (batchrl imperfect batch)"
                .into(),
        ),
        "random" => Some("uniform random actions (batchrl random batch)".into()),
        _ => source["algorithm_name"].as_str().map(str::to_string),
    }
}

/// Gymnasium's (or, for the Gym v1 tasks and Pendulum-v0, old Gym's)
/// registration of a task: entry point and reward threshold.
fn registration(env: &str) -> (&'static str, Option<f64>) {
    match env {
        "Hopper-v5" => ("gymnasium.envs.mujoco.hopper_v5:HopperEnv", Some(3800.0)),
        "Walker2d-v5" => ("gymnasium.envs.mujoco.walker2d_v5:Walker2dEnv", None),
        "HalfCheetah-v5" => (
            "gymnasium.envs.mujoco.half_cheetah_v5:HalfCheetahEnv",
            Some(4800.0),
        ),
        "Ant-v5" => ("gymnasium.envs.mujoco.ant_v5:AntEnv", Some(6000.0)),
        "Reacher-v5" => ("gymnasium.envs.mujoco.reacher_v5:ReacherEnv", Some(-3.75)),
        "InvertedPendulum-v5" => (
            "gymnasium.envs.mujoco.inverted_pendulum_v5:InvertedPendulumEnv",
            Some(950.0),
        ),
        "Hopper-v1" => ("gym.envs.mujoco:HopperEnv", Some(3800.0)),
        "Walker2d-v1" => ("gym.envs.mujoco:Walker2dEnv", None),
        "HalfCheetah-v1" => ("gym.envs.mujoco:HalfCheetahEnv", Some(4800.0)),
        "Reacher-v1" => ("gym.envs.mujoco:ReacherEnv", Some(-3.75)),
        "InvertedPendulum-v1" => ("gym.envs.mujoco:InvertedPendulumEnv", Some(950.0)),
        _ => ("gym.envs.classic_control:PendulumEnv", None),
    }
}

/// `EnvSpec.to_json()` of the task. The v5 tasks are Gymnasium's own; the
/// v1 tasks and Pendulum-v0 are old Gym's ids, which Gymnasium 1.4 no longer
/// registers: their spec names them (so `batch import` finds the task
/// again and `load_dataset` opens the dataset) but `recover_environment`
/// cannot make them.
fn env_spec(spec: &mjenv::EnvSpec) -> String {
    let (entry_point, threshold) = registration(spec.name);
    // Gymnasium's key order and `json.dumps` separators, as `to_json` writes them.
    format!(
        r#"{{"id": "{}", "entry_point": "{entry_point}", "reward_threshold": {}, "nondeterministic": false, "max_episode_steps": {}, "order_enforce": true, "disable_env_checker": false, "kwargs": {{}}, "additional_wrappers": [], "vector_entry_point": null}}"#,
        spec.name,
        threshold.map_or("null".into(), python_float),
        spec.max_steps
    )
}

/// A float as Python's `json.dump` writes it (`repr`, `Infinity`).
fn python_float(v: f64) -> String {
    if v.is_infinite() {
        if v > 0.0 { "Infinity" } else { "-Infinity" }.into()
    } else {
        format!("{v:?}")
    }
}

/// `minari.serialization.serialize_space` of a flat Box.
fn box_space(dtype: &str, low: &[f64], high: &[f64]) -> String {
    let list = |v: &[f64]| {
        v.iter()
            .map(|&x| python_float(x))
            .collect::<Vec<_>>()
            .join(", ")
    };
    format!(
        r#"{{"type": "Box", "dtype": "{dtype}", "shape": [{}], "low": [{}], "high": [{}]}}"#,
        low.len(),
        list(low),
        list(high)
    )
}

/// Writes the episodes of `batch` as a Minari dataset directory `dir`
/// (holding `data/metadata.json` and the backend's data), named `id` (by
/// default `batchrl/<env>/<kind>-v0`, or an imported dataset's own id).
/// `dir` must not exist or be empty.
///
/// # Errors
/// [`ExportError::Bad`] for a batch that is not a set of trajectories, a
/// malformed id or a non-empty `dir`; [`ExportError::Write`] when writing fails.
pub fn export(
    batch: &BatchFile,
    dir: &Path,
    format: Format,
    id: Option<&str>,
) -> Result<Exported, ExportError> {
    let header = batch.header();
    let dataset_id = id.map_or_else(|| default_id(header), str::to_string);
    check_id(&dataset_id).map_err(|m| bad(dir, "--id", format!("'{dataset_id}': {m}")))?;
    match std::fs::read_dir(dir).map(|mut entries| entries.next().is_some()) {
        Ok(true) => {
            return Err(bad(
                dir,
                "--minari",
                "exists and is not empty; name a new or empty directory",
            ));
        }
        Ok(false) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotADirectory => {
            return Err(bad(dir, "--minari", "is a file; name a directory"));
        }
        Err(e) => return Err(bad(dir, "--minari", e.to_string())),
    }
    let episodes = episodes(batch)?;
    let spec = mjenv::make(&header.env)?.spec().clone();

    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| bad(dir, "--minari", "names no directory"))?;
    let parent = dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(|e| bad(parent, "--minari", e.to_string()))?;
    remove_stale_exports(parent, &name);
    let tmp = parent.join(format!(".{name}.export-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let result = (|| {
        let data = tmp.join("data");
        std::fs::create_dir_all(&data).map_err(|e| write_err(&data)(e.to_string()))?;
        match format {
            Format::Hdf5 => write_hdf5(&data.join(HDF5_FILE), &episodes)?,
            Format::Arrow => write_arrow(&data, &episodes)?,
        }
        let metadata = metadata(header, &spec, &dataset_id, format, &episodes, &data)?;
        let path = data.join(METADATA_FILE);
        std::fs::write(&path, metadata).map_err(|e| write_err(&path)(e.to_string()))?;
        // An empty directory the user made is replaced; a non-empty one was refused.
        if dir.is_dir() {
            std::fs::remove_dir(dir).map_err(|e| write_err(dir)(e.to_string()))?;
        }
        std::fs::rename(&tmp, dir).map_err(|e| write_err(dir)(e.to_string()))
    })();
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    result?;
    Ok(Exported {
        dataset_id,
        episodes: episodes.len(),
        steps: episodes.iter().map(Episode::steps).sum(),
        physics: header.dims.state > 0,
    })
}

/// Removes what killed exports to `parent/name` left: `.name.export-PID`
/// directories whose process is gone (on this host: /proc tells).
fn remove_stale_exports(parent: &Path, name: &str) {
    let prefix = format!(".{name}.export-");
    let Ok(entries) = std::fs::read_dir(parent) else {
        return;
    };
    for entry in entries.flatten() {
        let file_name = entry.file_name();
        let Some(pid) = file_name
            .to_str()
            .and_then(|n| n.strip_prefix(&prefix))
            .and_then(|p| p.parse::<u32>().ok())
        else {
            continue;
        };
        let alive = Path::new("/proc").join(pid.to_string()).exists();
        if !alive && pid != std::process::id() {
            let _ = std::fs::remove_dir_all(entry.path());
        }
    }
}

/// `data/metadata.json`, with the keys minari 0.5.4's `create_dataset`
/// writes (`MinariStorage.new`, `_generate_dataset_metadata`, `update_episodes`).
fn metadata(
    header: &BatchHeader,
    spec: &mjenv::EnvSpec,
    dataset_id: &str,
    format: Format,
    episodes: &[Episode],
    data: &Path,
) -> Result<String, ExportError> {
    let obs_inf = vec![f64::INFINITY; spec.obs_dim];
    let obs_low: Vec<f64> = obs_inf.iter().map(|v| -v).collect();
    // The action space is float32, as Gymnasium's MuJoCo tasks declare it.
    let f32s = |v: &[f64]| v.iter().map(|&x| f64::from(x as f32)).collect::<Vec<_>>();
    let mut m = serde_json::Map::new();
    m.insert("total_episodes".into(), json!(episodes.len()));
    m.insert(
        "total_steps".into(),
        json!(episodes.iter().map(Episode::steps).sum::<usize>()),
    );
    m.insert("data_format".into(), json!(format.name()));
    m.insert("jpeg_encoding".into(), json!(true));
    m.insert(
        "observation_space".into(),
        json!(box_space("float64", &obs_low, &obs_inf)),
    );
    m.insert(
        "action_space".into(),
        json!(box_space(
            "float32",
            &f32s(&spec.action_low),
            &f32s(&spec.action_high)
        )),
    );
    m.insert("env_spec".into(), json!(env_spec(spec)));
    m.insert("dataset_size".into(), json!(size_mb(data)?));
    m.insert("dataset_id".into(), json!(dataset_id));
    if let Some(url) = option_env!("CARGO_PKG_REPOSITORY").filter(|u| !u.is_empty()) {
        m.insert("code_permalink".into(), json!(url));
    }
    if let Some(name) = algorithm_name(header) {
        m.insert("algorithm_name".into(), json!(name));
    }
    m.insert(
        "description".into(),
        json!(format!(
            "batchrl {} batch {} on {}, exported by batchrl {}",
            header.kind,
            header.hash,
            header.env,
            env!("CARGO_PKG_VERSION")
        )),
    );
    m.insert("minari_version".into(), json!(MINARI_VERSION));
    if let Some((min, max)) = reference_scores(header) {
        m.insert("ref_max_score".into(), json!(max));
        m.insert("ref_min_score".into(), json!(min));
    }
    Ok(Value::Object(m).to_string())
}

/// A batch's reference returns `(ref_min_score, ref_max_score)`, where
/// known: those an imported dataset came with, or for our own batches those
/// their normalized scores use (docs/DATASETS.md), the uniform random
/// policy's return ([`crate::random_policy_return`]) and the batch's mean
/// episode return when it is the higher. A random batch's policy is the
/// random one: none.
pub fn reference_scores(header: &BatchHeader) -> Option<(f64, f64)> {
    let source = &header.config["source"];
    match (
        source["ref_min_score"].as_f64(),
        source["ref_max_score"].as_f64(),
    ) {
        (Some(min), Some(max)) => Some((min, max)),
        _ if ["behavioral", "imitation", "imperfect"].contains(&header.kind.as_str()) => {
            crate::random_policy_return(&header.env)
                .ok()
                .map(|min| (min, header.mean_episode_return))
                .filter(|&(min, max)| max > min)
        }
        _ => None,
    }
}

/// Megabytes under `dir`, rounded to 0.1 (`MinariStorage.get_size`).
fn size_mb(dir: &Path) -> Result<f64, ExportError> {
    fn bytes(dir: &Path) -> std::io::Result<u64> {
        let mut total = 0;
        for entry in std::fs::read_dir(dir)? {
            let entry = entry?;
            let meta = entry.metadata()?;
            total += if meta.is_dir() {
                bytes(&entry.path())?
            } else {
                meta.len()
            };
        }
        Ok(total)
    }
    let b = bytes(dir).map_err(|e| write_err(dir)(e.to_string()))?;
    Ok((b as f64 / 1e5).round() / 10.0)
}

/// `main_data.hdf5` as `HDF5Storage.update_episodes` writes it: groups
/// `episode_{i}` (attributes `id`, `total_steps`) of chunked, resizable
/// arrays, in a root that tracks creation order.
fn write_hdf5(path: &Path, episodes: &[Episode]) -> Result<(), ExportError> {
    use rust_hdf5::types::HBool;
    let e = write_err(path);
    let h = |r: rust_hdf5::Result<()>| r.map_err(|err| e(err.to_string()));
    let file = rust_hdf5::H5File::options()
        .track_order(true)
        .create(path)
        .map_err(|err| e(err.to_string()))?;
    for (i, ep) in episodes.iter().enumerate() {
        let g = file
            .create_group(&format!("episode_{i}"))
            .map_err(|err| e(err.to_string()))?;
        h(g.set_attr_numeric("id", &(i as i64)))?;
        h(g.set_attr_numeric("total_steps", &(ep.steps() as i64)))?;
        let steps = ep.steps();
        let width = |v: &[f64]| Some(v.len() / (steps + 1));
        h(array(
            &g,
            "observations",
            steps + 1,
            width(&ep.observations),
            &ep.observations,
        ))?;
        h(array(
            &g,
            "actions",
            steps,
            Some(ep.actions.len() / steps),
            &ep.actions,
        ))?;
        h(array(&g, "rewards", steps, None, &ep.rewards))?;
        let flags = |v: &[bool]| v.iter().map(|&b| HBool::from(b)).collect::<Vec<_>>();
        h(array(
            &g,
            "terminations",
            steps,
            None,
            &flags(&ep.terminations),
        ))?;
        h(array(
            &g,
            "truncations",
            steps,
            None,
            &flags(&ep.truncations),
        ))?;
        if let Some((qpos, qvel)) = &ep.physics {
            let infos = g.create_group("infos").map_err(|err| e(err.to_string()))?;
            h(array(&infos, "qpos", steps + 1, width(qpos), qpos))?;
            h(array(&infos, "qvel", steps + 1, width(qvel), qvel))?;
        }
    }
    file.close().map_err(|err| e(err.to_string()))
}

/// One array of `rows` × `cols` (`None`: one dimension), chunked whole and
/// resizable along its rows, as h5py's `create_dataset(..., chunks=True,
/// maxshape=(None, ...))` makes it.
fn array<T: rust_hdf5::types::H5Type>(
    g: &rust_hdf5::H5Group,
    name: &str,
    rows: usize,
    cols: Option<usize>,
    values: &[T],
) -> rust_hdf5::Result<()> {
    let builder = g.new_dataset::<T>();
    let ds = match cols {
        None => builder.shape([rows]).chunk(&[rows]).max_shape(&[None]),
        Some(cols) => builder
            .shape([rows, cols])
            .chunk(&[rows, cols])
            .max_shape(&[None, Some(cols)]),
    }
    .create(name)?;
    ds.write_raw(values)
}

/// One directory per episode, `<i>/part-0.arrow` and `<i>/metadata.json`,
/// as `ArrowStorage.update_episodes` writes them (`pyarrow.dataset.
/// write_dataset` partitioned by episode id): one record batch of T + 1
/// rows, the step columns padded with a last zero row.
fn write_arrow(data: &Path, episodes: &[Episode]) -> Result<(), ExportError> {
    for (i, ep) in episodes.iter().enumerate() {
        let dir = data.join(i.to_string());
        std::fs::create_dir_all(&dir).map_err(|e| write_err(&dir)(e.to_string()))?;
        let path = dir.join("part-0.arrow");
        let e = write_err(&path);
        let steps = ep.steps();
        let pad = |v: &[bool]| -> ArrayRef {
            Arc::new(BooleanArray::from(
                v.iter().copied().chain([false]).collect::<Vec<_>>(),
            ))
        };
        let mut actions = ep.actions.clone();
        actions.resize(ep.actions.len() + ep.actions.len() / steps, 0.0);
        let mut rewards = ep.rewards.clone();
        rewards.push(0.0);
        let mut columns: Vec<(&str, ArrayRef)> = vec![
            ("observations", fixed_list_f64(&ep.observations, steps + 1)),
            (
                "actions",
                fixed_list(
                    Arc::new(arrow_array::Float32Array::from(actions)),
                    DataType::Float32,
                    steps + 1,
                ),
            ),
            ("rewards", Arc::new(Float64Array::from(rewards))),
            ("terminations", pad(&ep.terminations)),
            ("truncations", pad(&ep.truncations)),
        ];
        if let Some((qpos, qvel)) = &ep.physics {
            // `_encode_info` records each key's row shape for `_decode_info`.
            let field = |name: &str, a: &ArrayRef, width: usize| {
                Field::new(name, a.data_type().clone(), true)
                    .with_metadata([("shape".to_string(), width.to_string())])
            };
            let (p, v) = (
                fixed_list_f64(qpos, steps + 1),
                fixed_list_f64(qvel, steps + 1),
            );
            let fields = Fields::from(vec![
                field("qpos", &p, qpos.len() / (steps + 1)),
                field("qvel", &v, qvel.len() / (steps + 1)),
            ]);
            let infos = arrow_array::StructArray::try_new(fields, vec![p, v], None)
                .map_err(|err| e(err.to_string()))?;
            columns.push(("infos", Arc::new(infos)));
        }
        let schema = Arc::new(Schema::new(
            columns
                .iter()
                .map(|(name, a)| Field::new(*name, a.data_type().clone(), true))
                .collect::<Vec<_>>(),
        ));
        let batch =
            RecordBatch::try_new(schema.clone(), columns.into_iter().map(|c| c.1).collect())
                .map_err(|err| e(err.to_string()))?;
        let file = File::create(&path).map_err(|err| e(err.to_string()))?;
        let mut w = arrow_ipc::writer::FileWriter::try_new(file, &schema)
            .map_err(|err| e(err.to_string()))?;
        w.write(&batch).map_err(|err| e(err.to_string()))?;
        w.finish().map_err(|err| e(err.to_string()))?;
        let meta = dir.join(METADATA_FILE);
        std::fs::write(&meta, json!({ "id": i, "total_steps": steps }).to_string())
            .map_err(|err| write_err(&meta)(err.to_string()))?;
    }
    Ok(())
}

fn fixed_list_f64(values: &[f64], rows: usize) -> ArrayRef {
    fixed_list(
        Arc::new(Float64Array::from(values.to_vec())),
        DataType::Float64,
        rows,
    )
}

/// Rows of `values` as pyarrow's `FixedSizeListArray.from_arrays` makes them.
fn fixed_list(values: ArrayRef, item: DataType, rows: usize) -> ArrayRef {
    let width = values.len() / rows.max(1);
    Arc::new(
        FixedSizeListArray::try_new(
            Arc::new(Field::new_list_field(item, true)),
            width as i32,
            values,
            None,
        )
        .expect("rows of equal width"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffer::{BufferDims, ReplayBuffer, Transition};

    /// A Pendulum-v0 batch file of `(obs, next_obs, not_done, episode)` rows.
    fn batch(name: &str, rows: &[(f64, f64, bool, u32)]) -> (PathBuf, BatchFile) {
        let dir = std::env::temp_dir().join(format!("minari-export-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut b = ReplayBuffer::new(3, 1);
        for (t, &(obs, next, not_done, episode)) in rows.iter().enumerate() {
            b.push(Transition {
                obs: &[obs, 0.0, 0.0],
                action: &[0.5],
                reward: 1.0,
                next_obs: &[next, 0.0, 0.0],
                not_done,
                episode,
                t: t as u32,
            });
        }
        let header = BatchHeader {
            hash: "0".repeat(64),
            env: "Pendulum-v0".into(),
            model_sha256: None,
            kind: "random".into(),
            config: Value::Null,
            dims: BufferDims {
                obs: 3,
                action: 1,
                state: 0,
            },
            transitions: 0,
            episodes: 0,
            complete_episodes: 0,
            mean_episode_return: 0.0,
            schedule: Vec::new(),
            behavioral_curve: Vec::new(),
            columns: Vec::new(),
        };
        let path = dir.join("batch.bin");
        crate::format::write_batch(&path, header, &b, &mut std::io::empty()).unwrap();
        let file = BatchFile::open(&path).unwrap();
        (dir, file)
    }

    #[test]
    fn a_killed_exports_leftovers_are_removed_and_no_other() {
        let parent = std::env::temp_dir().join(format!("stale-exports-{}", std::process::id()));
        // Above any pid_max: no such process.
        let dead = parent.join(".ds.export-4194999");
        let mine = parent.join(format!(".ds.export-{}", std::process::id()));
        let other = parent.join(".other.export-4194999");
        for d in [&dead, &mine, &other] {
            std::fs::create_dir_all(d.join("data")).unwrap();
        }
        remove_stale_exports(&parent, "ds");
        assert!(!dead.exists() && mine.exists() && other.exists());
        std::fs::remove_dir_all(&parent).unwrap();
    }

    #[test]
    fn episodes_end_at_terminals_and_index_changes_and_must_chain() {
        let (dir, b) = batch(
            "ok",
            &[
                (0.0, 1.0, true, 0),
                (1.0, 2.0, false, 0),
                (5.0, 6.0, true, 1),
            ],
        );
        let e = episodes(&b).unwrap();
        assert_eq!(e.len(), 2);
        assert_eq!(
            e[0].observations[..],
            [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 2.0, 0.0, 0.0]
        );
        assert_eq!(e[0].terminations, [false, true]);
        assert_eq!(e[0].truncations, [false, false]);
        // Cut by the end of the buffer: truncated, so it keeps its bootstrap.
        assert_eq!(e[1].terminations, [false]);
        assert_eq!(e[1].truncations, [true]);
        std::fs::remove_dir_all(dir).unwrap();

        let (dir, b) = batch("gap", &[(0.0, 1.0, true, 0), (3.0, 4.0, true, 0)]);
        let err = episodes(&b).unwrap_err().to_string();
        assert!(
            err.contains("transition 1") && err.contains("do not chain"),
            "{err}"
        );
        std::fs::remove_dir_all(dir).unwrap();

        let (dir, b) = batch("mid", &[(0.0, 1.0, false, 0), (1.0, 2.0, true, 0)]);
        let err = episodes(&b).unwrap_err();
        assert!(err.is_bad_input());
        assert!(
            err.to_string().contains("a terminal inside episode 0"),
            "{err}"
        );
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn dataset_ids_are_checked_as_minari_parses_them() {
        for ok in ["batchrl/hopper-v1/final-v0", "hopper-qpos-v0", "a/b-v12"] {
            assert!(check_id(ok).is_ok(), "{ok}");
        }
        for no in ["hopper", "hopper-vx", "/a-v0", "a//b-v0", "a b-v0", "-v0"] {
            assert!(check_id(no).is_err(), "{no}");
        }
    }

    #[test]
    fn env_specs_are_gymnasiums_to_json() {
        let spec = mjenv::make("Hopper-v5").unwrap().spec().clone();
        assert_eq!(
            env_spec(&spec),
            r#"{"id": "Hopper-v5", "entry_point": "gymnasium.envs.mujoco.hopper_v5:HopperEnv", "reward_threshold": 3800.0, "nondeterministic": false, "max_episode_steps": 1000, "order_enforce": true, "disable_env_checker": false, "kwargs": {}, "additional_wrappers": [], "vector_entry_point": null}"#
        );
        let spec = mjenv::make("Walker2d-v1").unwrap().spec().clone();
        let v: Value = serde_json::from_str(&env_spec(&spec)).unwrap();
        assert_eq!(v["reward_threshold"], Value::Null);
        assert_eq!(v["id"], "Walker2d-v1");
    }

    #[test]
    fn spaces_serialise_as_python_json_dump_writes_them() {
        assert_eq!(
            box_space("float32", &[-1.0, f64::NEG_INFINITY], &[0.4f32 as f64, 1.0]),
            r#"{"type": "Box", "dtype": "float32", "shape": [2], "low": [-1.0, -Infinity], "high": [0.4000000059604645, 1.0]}"#
        );
    }
}
