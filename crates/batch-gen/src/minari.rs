//! Reading a Minari dataset (Farama-Foundation/Minari 0.5): its
//! `metadata.json` and its episodes, from either storage backend
//! ([`crate::minari_hdf5`], [`crate::minari_arrow`]), checked, for
//! [`crate::dataset`] to turn into a batch.
//!
//! A dataset directory holds `data/metadata.json` and the backend's data
//! beside it (`MinariStorage.new` writes the JSON into the data path;
//! `minari/utils.py` puts the data path at `<dataset>/data`).
//! `metadata.json` holds `data_format` (`hdf5` or `arrow`),
//! `total_episodes`, `total_steps`, and `observation_space`,
//! `action_space` and `env_spec` as JSON strings of their own
//! (`serialize_space`, `EnvSpec.to_json`). Every episode has T + 1
//! observations (the reset observation and one per step), T actions,
//! rewards, terminations and truncations, and optionally infos of T + 1
//! rows per key (the reset info first, `EpisodeBuffer.add_step_data`).

use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use serde_json::Value;
use sha2::{Digest, Sha256};

use crate::d4rl::D4rl;
use crate::dataset::{DatasetCell, Episode};
use crate::format::BatchError;
use crate::minari_arrow::Arrow;
use crate::minari_hdf5::Hdf5;

/// The metadata file of a Minari data dir (`minari_storage.METADATA_FILE_NAME`).
pub const METADATA_FILE: &str = "metadata.json";
/// The HDF5 backend's data file (`hdf5_storage._MAIN_FILE_NAME`).
pub const HDF5_FILE: &str = "main_data.hdf5";

/// Errors of importing a dataset; each names the file and, for bad data,
/// the key within it.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// The source is missing a file, holds malformed data, or does not fit
    /// the task.
    #[error("{}: {key}: {message}", path.display())]
    Bad {
        /// The file.
        path: PathBuf,
        /// The key in it (`episode_3/observations`, `env_spec`), or the file's name.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// The dataset's task is not one of ours.
    #[error(
        "{}: env_spec: the dataset was recorded on '{id}', which batchrl does not have \
         (its tasks: {}); name one with the same observation and action sizes with --env",
        path.display(), mjenv::TASK_NAMES.join(", ")
    )]
    UnknownEnv {
        /// The metadata file.
        path: PathBuf,
        /// The env id it names.
        id: String,
    },
    /// Our task's physics state does not start with qpos and qvel.
    #[error("{env}: its physics state does not hold qpos and qvel where batchrl expects them")]
    NoStateLayout {
        /// The task.
        env: String,
    },
    /// The task could not be made.
    #[error(transparent)]
    Env(#[from] mjenv::EnvError),
    /// The batch could not be written or an existing one read.
    #[error(transparent)]
    Batch(#[from] BatchError),
    /// Hashing the batch's identity failed.
    #[error(transparent)]
    Gen(#[from] Box<crate::GenError>),
}

impl From<crate::GenError> for ImportError {
    fn from(e: crate::GenError) -> Self {
        match e {
            crate::GenError::Env(e) => ImportError::Env(e),
            crate::GenError::Batch(e) => ImportError::Batch(e),
            other => ImportError::Gen(Box::new(other)),
        }
    }
}

impl ImportError {
    /// Whether the error is the input's fault (exit 2) rather than a failed
    /// write (exit 1).
    pub fn is_bad_input(&self) -> bool {
        !matches!(self, ImportError::Batch(BatchError::Io { .. }))
    }
}

pub(crate) fn bad(path: &Path, key: impl Into<String>, message: impl Into<String>) -> ImportError {
    ImportError::Bad {
        path: path.to_path_buf(),
        key: key.into(),
        message: message.into(),
    }
}

/// Refuses the first NaN or infinity of `values` (rows of `cols`, 0 for one
/// dimension), naming its row.
pub(crate) fn check_finite(
    path: &Path,
    key: &str,
    values: &[f64],
    cols: usize,
) -> Result<(), ImportError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(bad(
            path,
            key,
            format!(
                "{} at row {}; a batch holds finite numbers only",
                values[i],
                i / cols.max(1)
            ),
        )),
        None => Ok(()),
    }
}

/// An episode ends on its last step, by a termination or a truncation
/// (`DataCollector._flush_to_storage` marks a cut episode truncated), and
/// not before.
pub(crate) fn check_ends(
    path: &Path,
    episode: &str,
    terminations: &[bool],
    truncations: &[bool],
) -> Result<(), ImportError> {
    let steps = terminations.len();
    for (name, flags) in [("terminations", terminations), ("truncations", truncations)] {
        if let Some(t) = flags[..steps - 1].iter().position(|&f| f) {
            return Err(bad(
                path,
                format!("{episode}/{name}"),
                format!("true at step {t} of {steps}: an episode ends at its last step"),
            ));
        }
    }
    if !terminations[steps - 1] && !truncations[steps - 1] {
        return Err(bad(
            path,
            format!("{episode}/truncations"),
            "the last step is neither terminated nor truncated: the episode is incomplete",
        ));
    }
    Ok(())
}

/// Python's `json.dump` writes the non-finite floats of a space's bounds
/// as the bare tokens `Infinity`, `-Infinity` and `NaN`, which JSON has
/// not: they become `null` (outside strings), as nothing read here is a
/// bound.
fn python_json(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut in_string = false;
    let mut escaped = false;
    let mut rest = text;
    while let Some(c) = rest.chars().next() {
        if in_string {
            in_string = c != '"' || escaped;
            escaped = c == '\\' && !escaped;
        } else if c == '"' {
            in_string = true;
        } else if let Some(token) = ["-Infinity", "Infinity", "NaN"]
            .into_iter()
            .find(|t| rest.starts_with(t))
        {
            out.push_str("null");
            rest = &rest[token.len()..];
            continue;
        }
        out.push(c);
        rest = &rest[c.len_utf8()..];
    }
    out
}

/// A Box space of `metadata.json` (`minari.serialization.serialize_space`).
#[derive(Clone, Debug, PartialEq)]
struct BoxSpace {
    dtype: String,
    shape: Vec<usize>,
}

/// A Minari dataset found on disk, its metadata read and checked; the
/// episodes are read by [`DatasetSource::read_episodes`].
#[derive(Clone, Debug)]
pub struct DatasetSource {
    metadata_path: PathBuf,
    data_path: PathBuf,
    backend: Backend,
    metadata: Value,
    env_id: Option<String>,
    observation: BoxSpace,
    action: BoxSpace,
    total_episodes: usize,
    total_steps: usize,
    physics: bool,
}

/// Minari's two storage backends (`metadata.json`'s `data_format`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Backend {
    /// `main_data.hdf5`, one group per episode ([`crate::minari_hdf5`]).
    Hdf5,
    /// One directory of Arrow IPC files per episode ([`crate::minari_arrow`]).
    Arrow,
    /// Not Minari: a D4RL file's flat arrays ([`crate::d4rl`]).
    D4rl,
}

impl Backend {
    fn format(self) -> &'static str {
        match self {
            Backend::Hdf5 => "minari-hdf5",
            Backend::Arrow => "minari-arrow",
            Backend::D4rl => "d4rl-hdf5",
        }
    }
}

/// Row sizes the episodes must have: those of the task they are imported on.
#[derive(Clone, Copy, Debug)]
pub struct Shape {
    /// Observation length.
    pub obs: usize,
    /// Action length.
    pub action: usize,
    /// `(nq, nv)` when the physics state is read.
    pub physics: Option<(usize, usize)>,
}

impl DatasetSource {
    /// Finds the dataset at `path` (a Minari dataset directory holding
    /// `data/`, or that data directory itself, or a D4RL HDF5 file) and
    /// reads its metadata.
    ///
    /// # Errors
    /// [`ImportError::Bad`] naming a missing file or a malformed key.
    pub fn open(path: &Path) -> Result<DatasetSource, ImportError> {
        if path.is_file() {
            return Self::open_d4rl(path);
        }
        let dir = if path.join("data").join(METADATA_FILE).is_file() {
            path.join("data")
        } else if path.join(METADATA_FILE).is_file() {
            path.to_path_buf()
        } else if path.is_dir() {
            return Err(bad(
                &path.join("data").join(METADATA_FILE),
                METADATA_FILE,
                "missing: a Minari dataset directory holds data/metadata.json and its data",
            ));
        } else {
            return Err(bad(path, "dataset", "no such directory"));
        };
        let metadata_path = dir.join(METADATA_FILE);
        let text = std::fs::read_to_string(&metadata_path)
            .map_err(|e| bad(&metadata_path, METADATA_FILE, e.to_string()))?;
        let metadata: Value = serde_json::from_str(&python_json(&text))
            .map_err(|e| bad(&metadata_path, METADATA_FILE, format!("not JSON: {e}")))?;
        let m = |key: &str, message: String| bad(&metadata_path, key, message);
        let format = metadata["data_format"]
            .as_str()
            .ok_or_else(|| m("data_format", "missing or not a string".into()))?;
        let (backend, data_path) = match format {
            "hdf5" => (Backend::Hdf5, dir.join(HDF5_FILE)),
            "arrow" => (Backend::Arrow, dir.clone()),
            other => {
                return Err(m(
                    "data_format",
                    format!("'{other}': Minari's backends are \"hdf5\" and \"arrow\""),
                ));
            }
        };
        if backend == Backend::Hdf5 && !data_path.is_file() {
            return Err(bad(
                &data_path,
                HDF5_FILE,
                "missing: the HDF5 backend's data file",
            ));
        }
        let count = |key: &str| {
            metadata[key]
                .as_u64()
                .map(|n| n as usize)
                .ok_or_else(|| m(key, "missing or not a count".into()))
        };
        let total_episodes = count("total_episodes")?;
        let total_steps = count("total_steps")?;
        let space = |key: &str| -> Result<BoxSpace, ImportError> {
            let text = metadata[key]
                .as_str()
                .ok_or_else(|| m(key, "missing or not a serialized space".into()))?;
            let v: Value = serde_json::from_str(&python_json(text))
                .map_err(|e| m(key, format!("not a serialized space: {e}")))?;
            if v["type"] != "Box" {
                return Err(m(
                    key,
                    format!(
                        "a {} space; batchrl imports Box spaces only",
                        v["type"].as_str().unwrap_or("non-Box")
                    ),
                ));
            }
            let dtype = v["dtype"].as_str().unwrap_or_default().to_string();
            if dtype != "float32" && dtype != "float64" {
                return Err(m(
                    key,
                    format!("dtype '{dtype}'; batchrl imports float32 and float64 Boxes"),
                ));
            }
            let shape: Option<Vec<usize>> = v["shape"].as_array().map(|s| {
                s.iter()
                    .filter_map(|d| d.as_u64().map(|d| d as usize))
                    .collect()
            });
            match shape {
                Some(shape) if shape.len() == 1 && shape[0] >= 1 => Ok(BoxSpace { dtype, shape }),
                _ => Err(m(
                    key,
                    format!("shape {}: a flat Box is needed", v["shape"]),
                )),
            }
        };
        let observation = space("observation_space")?;
        let action = space("action_space")?;
        let env_id = match &metadata["env_spec"] {
            Value::Null => None,
            Value::String(text) => {
                let spec: Value = serde_json::from_str(text)
                    .map_err(|e| m("env_spec", format!("not a serialized EnvSpec: {e}")))?;
                Some(
                    spec["id"]
                        .as_str()
                        .ok_or_else(|| m("env_spec", "has no id".into()))?
                        .to_string(),
                )
            }
            other => {
                return Err(m(
                    "env_spec",
                    format!("{other} is not a serialized EnvSpec"),
                ));
            }
        };
        let physics = match backend {
            Backend::Hdf5 => Hdf5::open(&data_path)?.has_physics()?,
            Backend::Arrow if total_episodes == 0 => false,
            Backend::Arrow => Arrow::new(&data_path).has_physics()?,
            Backend::D4rl => unreachable!("a D4RL file is opened by open_d4rl"),
        };
        Ok(DatasetSource {
            metadata_path,
            data_path,
            backend,
            metadata,
            env_id,
            observation,
            action,
            total_episodes,
            total_steps,
            physics,
        })
    }

    /// A D4RL file: its sizes and episodes from its arrays; it names no
    /// task (the flat layout has no place for one).
    fn open_d4rl(path: &Path) -> Result<DatasetSource, ImportError> {
        if !D4rl::is_d4rl(path)? {
            return Err(bad(
                path,
                "observations",
                "missing: a D4RL file holds `observations`, `actions`, `rewards` and \
                 `terminals` at its root (a Minari dataset is a directory)",
            ));
        }
        let d4rl = D4rl::open(path)?;
        let flat = |n: usize| BoxSpace {
            dtype: "float64".into(),
            shape: vec![n],
        };
        let name = path.file_stem().map(|s| s.to_string_lossy().into_owned());
        Ok(DatasetSource {
            metadata_path: path.to_path_buf(),
            data_path: path.to_path_buf(),
            backend: Backend::D4rl,
            metadata: serde_json::json!({
                "dataset_id": name,
                "next_observations": d4rl.next_observations,
                "timeouts": d4rl.timeouts,
            }),
            env_id: None,
            observation: flat(d4rl.obs),
            action: flat(d4rl.action),
            total_episodes: d4rl.spans.len(),
            total_steps: d4rl.steps(),
            physics: d4rl.physics,
        })
    }

    /// The task id of `metadata.json`'s `env_spec`, if it has one.
    pub fn env_id(&self) -> Option<&str> {
        self.env_id.as_deref()
    }

    /// The dataset's own name (`dataset_id`), if it has one.
    pub fn dataset_id(&self) -> Option<&str> {
        self.metadata["dataset_id"].as_str()
    }

    /// Whether the episodes' infos hold `qpos` and `qvel`.
    pub fn has_physics(&self) -> bool {
        self.physics
    }

    /// Steps in all (`total_steps`).
    pub fn total_steps(&self) -> usize {
        self.total_steps
    }

    /// The data file (HDF5) or directory (Arrow).
    pub fn data_path(&self) -> &Path {
        &self.data_path
    }

    /// What the batch header records of the source.
    pub fn describe(&self) -> Value {
        let meta = |k: &str| self.metadata.get(k).cloned().unwrap_or(Value::Null);
        if self.backend == Backend::D4rl {
            return serde_json::json!({
                "format": self.backend.format(),
                "dataset_id": meta("dataset_id"),
                "next_observations": meta("next_observations"),
                "timeouts": meta("timeouts"),
                "total_episodes": self.total_episodes,
                "total_steps": self.total_steps,
            });
        }
        serde_json::json!({
            "format": self.backend.format(),
            "dataset_id": meta("dataset_id"),
            "env_spec_id": self.env_id,
            "algorithm_name": meta("algorithm_name"),
            "code_permalink": meta("code_permalink"),
            "minari_version": meta("minari_version"),
            "ref_min_score": meta("ref_min_score"),
            "ref_max_score": meta("ref_max_score"),
            "total_episodes": self.total_episodes,
            "total_steps": self.total_steps,
        })
    }

    /// sha256 over the bytes of `metadata.json` and the data files (the
    /// HDF5 file, or every file of every episode's directory), each framed
    /// by its name relative to the data directory and its length; of a
    /// D4RL file, over its bytes framed by its name and length.
    ///
    /// # Errors
    /// If a file cannot be read.
    pub fn sha256(&self) -> Result<String, ImportError> {
        let mut files = vec![(METADATA_FILE.to_string(), self.metadata_path.clone())];
        match self.backend {
            Backend::Hdf5 => files.push((HDF5_FILE.to_string(), self.data_path.clone())),
            Backend::Arrow => files.extend(Arrow::new(&self.data_path).files(self.total_episodes)?),
            Backend::D4rl => {
                let name = self.data_path.file_name().unwrap_or_default();
                files = vec![(name.to_string_lossy().into_owned(), self.data_path.clone())];
            }
        }
        let mut hasher = Sha256::new();
        for (name, path) in &files {
            let e = |err: std::io::Error| bad(path, name, err.to_string());
            let mut file = File::open(path).map_err(e)?;
            let len = file.metadata().map_err(e)?.len();
            hasher.update(name.as_bytes());
            hasher.update(len.to_le_bytes());
            let mut chunk = vec![0u8; 1 << 20];
            loop {
                let n = file.read(&mut chunk).map_err(e)?;
                if n == 0 {
                    break;
                }
                hasher.update(&chunk[..n]);
            }
        }
        Ok(hasher
            .finalize()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect())
    }

    /// The batch this dataset becomes on `env` (its own `env_spec` id when
    /// `None`), its sizes checked against the task's.
    ///
    /// # Errors
    /// [`ImportError::UnknownEnv`] for a task we do not have;
    /// [`ImportError::Bad`] when the sizes differ or no task is named.
    pub fn cell(&self, env: Option<&str>) -> Result<DatasetCell, ImportError> {
        let env = match (env, &self.env_id) {
            (Some(env), _) => env.to_string(),
            (None, Some(id)) if mjenv::TASK_NAMES.contains(&id.as_str()) => id.clone(),
            (None, Some(id)) => {
                return Err(ImportError::UnknownEnv {
                    path: self.metadata_path.clone(),
                    id: id.clone(),
                });
            }
            (None, None) if self.backend == Backend::D4rl => {
                return Err(bad(
                    &self.metadata_path,
                    "env",
                    "a D4RL file does not name its task: name one with the same observation \
                     and action sizes with --env (in a spec, the dataset entry's `env`)",
                ));
            }
            (None, None) => {
                return Err(bad(
                    &self.metadata_path,
                    "env_spec",
                    "absent: name the task with --env",
                ));
            }
        };
        let spec = mjenv::make(&env)?.spec().clone();
        for (key, space, ours, what) in [
            (
                "observation_space",
                &self.observation,
                spec.obs_dim,
                "observes",
            ),
            (
                "action_space",
                &self.action,
                spec.act_dim,
                "takes actions of",
            ),
        ] {
            if space.shape[0] != ours {
                return Err(bad(
                    &self.metadata_path,
                    key,
                    format!("shape [{}], but {env} {what} {ours} values", space.shape[0]),
                ));
            }
        }
        Ok(DatasetCell {
            env,
            format: self.backend.format().into(),
            source_sha256: self.sha256()?,
        })
    }

    /// Reads and checks every episode in order, handing each to `f` with its
    /// index: the shapes of `shape`, float observations, actions and
    /// rewards, finite numbers, a termination or truncation on the last step
    /// only, and the counts of `metadata.json`.
    ///
    /// # Errors
    /// [`ImportError::Bad`] naming the file and key of the first defect, or
    /// what `f` returns.
    pub fn read_episodes(
        &self,
        shape: Shape,
        f: &mut dyn FnMut(usize, &Episode) -> Result<(), ImportError>,
    ) -> Result<(), ImportError> {
        let mut steps = 0;
        let mut each = |i: usize, episode: Episode| -> Result<(), ImportError> {
            steps += episode.steps();
            f(i, &episode)
        };
        match self.backend {
            Backend::Hdf5 => {
                let h5 = Hdf5::open(&self.data_path)?;
                let groups = h5.episode_groups()?;
                if groups != self.total_episodes {
                    return Err(bad(
                        &self.data_path,
                        "/",
                        format!(
                            "{groups} episode groups, but {METADATA_FILE}'s total_episodes is {}",
                            self.total_episodes
                        ),
                    ));
                }
                for i in 0..self.total_episodes {
                    each(i, h5.episode(i, shape)?)?;
                }
            }
            Backend::Arrow => {
                let arrow = Arrow::new(&self.data_path);
                for i in 0..self.total_episodes {
                    each(i, arrow.episode(i, shape)?)?;
                }
            }
            Backend::D4rl => D4rl::open(&self.data_path)?.read_episodes(shape, &mut each)?,
        }
        if steps != self.total_steps {
            return Err(bad(
                &self.metadata_path,
                "total_steps",
                format!("{} but the episodes hold {steps} steps", self.total_steps),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn python_json_nulls_non_finite_tokens_outside_strings_only() {
        let text = r#"{"low": [-Infinity, 1.5, NaN], "high": [Infinity], "s": "NaN \" Infinity"}"#;
        let v: Value = serde_json::from_str(&python_json(text)).unwrap();
        assert_eq!(v["low"], serde_json::json!([null, 1.5, null]));
        assert_eq!(v["high"], serde_json::json!([null]));
        assert_eq!(v["s"], "NaN \" Infinity");
    }
}
