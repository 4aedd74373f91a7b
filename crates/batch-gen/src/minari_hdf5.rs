//! Minari's HDF5 backend (`minari/dataset/_storages/hdf5_storage.py`),
//! read through `rust-hdf5`: `main_data.hdf5` holds one group `episode_{i}`
//! per episode (`HDF5Storage.update_episodes`) with `observations` (T + 1
//! rows), `actions`, `rewards`, `terminations`, `truncations` (T rows;
//! h5py stores numpy's bool as an 8-bit enum FALSE/TRUE) and optionally an
//! `infos` group of T + 1 rows per key (the reset info first). Every array
//! is chunked (`create_dataset(..., chunks=True, maxshape=(None, ...))`)
//! and uncompressed; the file's root tracks link order (`track_order=True`).

use std::path::{Path, PathBuf};

use crate::dataset::{Episode, Physics};
use crate::minari::{HDF5_FILE, ImportError, Shape, bad, check_ends, check_finite};

/// The HDF5 file of a dataset, read through `rust-hdf5`.
pub(crate) struct Hdf5 {
    path: PathBuf,
    file: rust_hdf5::H5File,
}

/// What a dataset's element type is, as far as importing goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Elements {
    /// IEEE floats of this many bytes.
    Float(u32),
    /// One-byte integers, or an enum over one (h5py's bool: FALSE = 0, TRUE = 1).
    Byte,
    /// Anything else, described.
    Other(&'static str),
}

fn elements(dt: &rust_hdf5::DatatypeMessage) -> Elements {
    use rust_hdf5::DatatypeMessage as D;
    match dt {
        D::FloatingPoint { size, .. } => Elements::Float(*size),
        D::FixedPoint { size: 1, .. } => Elements::Byte,
        D::Enum { base, .. } if matches!(**base, D::FixedPoint { size: 1, .. }) => Elements::Byte,
        D::FixedPoint { .. } => Elements::Other("an integer type"),
        D::Enum { .. } => Elements::Other("an enum type"),
        D::FixedString { .. } | D::VarLenString { .. } => Elements::Other("a string type"),
        D::Compound { .. } => Elements::Other("a compound type"),
        _ => Elements::Other("a non-numeric type"),
    }
}

impl Hdf5 {
    pub(crate) fn open(path: &Path) -> Result<Hdf5, ImportError> {
        let file = rust_hdf5::H5File::open(path).map_err(|e| {
            let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
            let key = name.unwrap_or_else(|| HDF5_FILE.into());
            bad(path, key, format!("not a readable HDF5 file: {e}"))
        })?;
        Ok(Hdf5 {
            path: path.to_path_buf(),
            file,
        })
    }

    fn bad(&self, key: impl Into<String>, message: impl Into<String>) -> ImportError {
        bad(&self.path, key, message)
    }

    /// The group at `path` (`a/b`), if there is one.
    fn group(&self, path: &str) -> Option<rust_hdf5::H5Group> {
        path.split('/')
            .try_fold(self.file.root_group(), |g, name| g.group(name).ok())
    }

    /// Groups at the root named `episode_{i}`.
    pub(crate) fn episode_groups(&self) -> Result<usize, ImportError> {
        let names = self
            .file
            .root_group()
            .group_names()
            .map_err(|e| self.bad("/", e.to_string()))?;
        Ok(names.iter().filter(|n| n.starts_with("episode_")).count())
    }

    /// Whether the first episode's infos hold `qpos` and `qvel`.
    pub(crate) fn has_physics(&self) -> Result<bool, ImportError> {
        let Some(infos) = self.group("episode_0/infos") else {
            return Ok(false);
        };
        let names = infos
            .dataset_names()
            .map_err(|e| self.bad("episode_0/infos", e.to_string()))?;
        Ok(names.iter().any(|n| n == "qpos") && names.iter().any(|n| n == "qvel"))
    }

    fn dataset(&self, key: &str) -> Result<rust_hdf5::H5Dataset, ImportError> {
        self.file.dataset(key).map_err(|_| {
            if self.group(key).is_some() {
                self.bad(
                    key,
                    "a group, not an array (a Dict or Tuple space); batchrl imports Box spaces",
                )
            } else {
                self.bad(key, "missing")
            }
        })
    }

    /// Whether `key` is an array (not a group, not missing).
    pub(crate) fn has_array(&self, key: &str) -> bool {
        self.file.dataset(key).is_ok()
    }

    /// The `(cols, rows)` of the two-dimensional array `key`.
    pub(crate) fn matrix_shape(&self, key: &str) -> Result<(usize, usize), ImportError> {
        match self.dataset(key)?.shape()[..] {
            [rows, cols] if cols > 0 => Ok((cols, rows)),
            ref dims => Err(self.bad(key, format!("shape {dims:?}, expected [N, dim]"))),
        }
    }

    /// A float array of `rows × cols` (`cols == 0`: one dimension; `rows`
    /// `None`: any), as f64, with its row count.
    pub(crate) fn floats(
        &self,
        key: &str,
        rows: Option<usize>,
        cols: usize,
    ) -> Result<(Vec<f64>, usize), ImportError> {
        let ds = self.dataset(key)?;
        let dt = ds.datatype().map_err(|e| self.bad(key, e.to_string()))?;
        match elements(&dt) {
            Elements::Float(4 | 8) => {}
            Elements::Float(size) => {
                return Err(self.bad(
                    key,
                    format!("{}-bit floats; float32 or float64 are needed", 8 * size),
                ));
            }
            Elements::Byte => {
                return Err(self.bad(key, "bytes or booleans; a float array is needed"));
            }
            Elements::Other(what) => {
                return Err(self.bad(key, format!("{what}; a float array is needed")));
            }
        }
        let dims = ds.shape();
        let want_rank = if cols == 0 { 1 } else { 2 };
        let shape_ok = dims.len() == want_rank
            && (cols == 0 || dims[1] == cols)
            && rows.is_none_or(|r| dims[0] == r);
        if !shape_ok {
            let want = match (rows, cols) {
                (Some(r), 0) => format!("[{r}]"),
                (Some(r), c) => format!("[{r}, {c}]"),
                (None, 0) => "[T]".to_string(),
                (None, c) => format!("[T, {c}]"),
            };
            return Err(self.bad(key, format!("shape {dims:?}, expected {want}")));
        }
        let values = ds
            .read_numeric_as::<f64>()
            .map_err(|e| self.bad(key, e.to_string()))?;
        check_finite(&self.path, key, &values, cols)?;
        Ok((values, dims[0]))
    }

    /// A flag per step: numpy bools (h5py's FALSE/TRUE enum over int8) or
    /// 0/1 bytes.
    pub(crate) fn flags(&self, key: &str, rows: usize) -> Result<Vec<bool>, ImportError> {
        let ds = self.dataset(key)?;
        let dt = ds.datatype().map_err(|e| self.bad(key, e.to_string()))?;
        match elements(&dt) {
            Elements::Byte => {}
            Elements::Float(_) => return Err(self.bad(key, "floats; booleans are needed")),
            Elements::Other(what) => {
                return Err(self.bad(key, format!("{what}; booleans are needed")));
            }
        }
        let dims = ds.shape();
        if dims != [rows] {
            return Err(self.bad(
                key,
                format!("shape {dims:?}, expected [{rows}] (one per action)"),
            ));
        }
        let values = ds
            .read_raw::<u8>()
            .map_err(|e| self.bad(key, e.to_string()))?;
        self.zero_one(key, &values, "booleans")
    }

    /// `values` as flags, refusing the first that is neither 0 nor 1.
    fn zero_one<T: Copy + Into<f64> + std::fmt::Display>(
        &self,
        key: &str,
        values: &[T],
        what: &str,
    ) -> Result<Vec<bool>, ImportError> {
        values
            .iter()
            .enumerate()
            .map(|(i, &v)| match v.into() {
                0.0 => Ok(false),
                1.0 => Ok(true),
                _ => Err(self.bad(key, format!("{v} at row {i}; {what} are 0 or 1"))),
            })
            .collect()
    }

    /// A flag per row as [`Hdf5::flags`] reads them, or floats that are 0
    /// or 1 (older D4RL files keep `terminals` as float32).
    pub(crate) fn flags_or_floats(&self, key: &str, rows: usize) -> Result<Vec<bool>, ImportError> {
        let dt = self
            .dataset(key)?
            .datatype()
            .map_err(|e| self.bad(key, e.to_string()))?;
        if !matches!(elements(&dt), Elements::Float(_)) {
            return self.flags(key, rows);
        }
        let (values, _) = self.floats(key, Some(rows), 0)?;
        self.zero_one(key, &values, "flags")
    }

    /// Episode `i`, checked against `shape`.
    pub(crate) fn episode(&self, i: usize, shape: Shape) -> Result<Episode, ImportError> {
        let g = format!("episode_{i}");
        if self.group(&g).is_none() {
            return Err(self.bad(&g, "missing"));
        }
        let (actions, steps) = self.floats(&format!("{g}/actions"), None, shape.action)?;
        if steps == 0 {
            return Err(self.bad(format!("{g}/actions"), "no steps"));
        }
        let key = format!("{g}/observations");
        let (observations, _) = self.floats(&key, Some(steps + 1), shape.obs).map_err(|e| {
            match e {
                ImportError::Bad { path, key, message } if message.starts_with("shape") => {
                    ImportError::Bad {
                        path,
                        key,
                        message: format!(
                            "{message}: one row more than the {steps} actions (the reset observation)"
                        ),
                    }
                }
                other => other,
            }
        })?;
        let (rewards, _) = self.floats(&format!("{g}/rewards"), Some(steps), 0)?;
        let terminations = self.flags(&format!("{g}/terminations"), steps)?;
        let truncations = self.flags(&format!("{g}/truncations"), steps)?;
        check_ends(&self.path, &g, &terminations, &truncations)?;
        let physics = match shape.physics {
            None => None,
            Some((nq, nv)) => {
                let (qpos, _) = self.floats(&format!("{g}/infos/qpos"), Some(steps + 1), nq)?;
                let (qvel, _) = self.floats(&format!("{g}/infos/qvel"), Some(steps + 1), nv)?;
                Some(Physics::before_steps(qpos, qvel, steps, (nq, nv)))
            }
        };
        Ok(Episode {
            observations,
            next_observations: None,
            actions,
            rewards,
            terminations,
            truncations,
            physics,
        })
    }
}
