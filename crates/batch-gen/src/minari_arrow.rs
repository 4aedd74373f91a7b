//! Minari's Arrow backend (`minari/dataset/_storages/arrow_storage.py`):
//! the data directory holds one directory per episode, named by its id,
//! with a `metadata.json` and the Arrow IPC files `pyarrow.dataset.
//! write_dataset(..., format="arrow", partitioning=["episode_id"])` writes
//! (`part-0.arrow`, ...; files starting with `_` or `.` are not data, as
//! `ArrowStorage.get_episodes` ignores them). Every column has T + 1 rows:
//! `observations` (a fixed-size list per Box observation), and `actions`,
//! `rewards`, `terminations`, `truncations` padded with one row at the end
//! (`ArrowStorage.update_episodes` pads them to the observations' length;
//! `get_episodes` drops it); `infos`, when recorded, is a struct column
//! with one field per key.

use std::fs::File;
use std::path::{Path, PathBuf};

use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type};
use arrow_array::{Array, ArrayRef, RecordBatch};
use arrow_schema::DataType;

use crate::dataset::{Episode, Physics};
use crate::minari::{ImportError, METADATA_FILE, Shape, bad, check_ends, check_finite};

/// The data directory of an Arrow-backed dataset.
pub(crate) struct Arrow {
    dir: PathBuf,
}

impl Arrow {
    pub(crate) fn new(dir: &Path) -> Arrow {
        Arrow {
            dir: dir.to_path_buf(),
        }
    }

    fn episode_dir(&self, i: usize) -> Result<PathBuf, ImportError> {
        let dir = self.dir.join(i.to_string());
        if dir.is_dir() {
            Ok(dir)
        } else {
            Err(bad(&dir, i.to_string(), "missing: the episode's directory"))
        }
    }

    /// Every file of episode `i`'s directory, by name.
    fn episode_files(&self, i: usize) -> Result<Vec<PathBuf>, ImportError> {
        let dir = self.episode_dir(i)?;
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .map_err(|e| bad(&dir, i.to_string(), e.to_string()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file())
            .collect();
        files.sort();
        Ok(files)
    }

    /// Every file of every episode, named `<id>/<file>`, for hashing.
    pub(crate) fn files(&self, episodes: usize) -> Result<Vec<(String, PathBuf)>, ImportError> {
        let mut out = Vec::new();
        for i in 0..episodes {
            for f in self.episode_files(i)? {
                let name = f.file_name().map(|n| n.to_string_lossy().into_owned());
                out.push((format!("{i}/{}", name.unwrap_or_default()), f));
            }
        }
        Ok(out)
    }

    /// The Arrow IPC files of episode `i`, in name order.
    fn parts(&self, i: usize) -> Result<Vec<PathBuf>, ImportError> {
        let parts: Vec<PathBuf> = self
            .episode_files(i)?
            .into_iter()
            .filter(|p| {
                let name = p.file_name().map(|n| n.to_string_lossy().into_owned());
                name.is_some_and(|n| {
                    !n.starts_with('_') && !n.starts_with('.') && n != METADATA_FILE
                })
            })
            .collect();
        if parts.is_empty() {
            let dir = self.dir.join(i.to_string());
            return Err(bad(
                &dir,
                i.to_string(),
                "no Arrow file in the episode's directory",
            ));
        }
        Ok(parts)
    }

    /// Every record batch of episode `i`, with the file each came from.
    fn batches(&self, i: usize) -> Result<Vec<(PathBuf, RecordBatch)>, ImportError> {
        let mut out = Vec::new();
        for part in self.parts(i)? {
            let file = File::open(&part).map_err(|e| bad(&part, i.to_string(), e.to_string()))?;
            let reader = arrow_ipc::reader::FileReader::try_new(file, None).map_err(|e| {
                bad(
                    &part,
                    i.to_string(),
                    format!("not a readable Arrow IPC file: {e}"),
                )
            })?;
            for batch in reader {
                let batch = batch.map_err(|e| bad(&part, i.to_string(), e.to_string()))?;
                out.push((part.clone(), batch));
            }
        }
        Ok(out)
    }

    /// Whether the first episode's `infos` hold `qpos` and `qvel`.
    pub(crate) fn has_physics(&self) -> Result<bool, ImportError> {
        let Some((_, batch)) = self.batches(0)?.into_iter().next() else {
            return Ok(false);
        };
        Ok(
            match batch
                .schema()
                .field_with_name("infos")
                .map(|f| f.data_type().clone())
            {
                Ok(DataType::Struct(fields)) => {
                    fields.iter().any(|f| f.name() == "qpos")
                        && fields.iter().any(|f| f.name() == "qvel")
                }
                _ => false,
            },
        )
    }

    /// Episode `i`, checked against `shape`.
    pub(crate) fn episode(&self, i: usize, shape: Shape) -> Result<Episode, ImportError> {
        let batches = self.batches(i)?;
        let path = batches
            .first()
            .map_or_else(|| self.dir.join(i.to_string()), |b| b.0.clone());
        let key = |name: &str| format!("{i}/{name}");
        let column = |name: &str| -> Result<Vec<ArrayRef>, ImportError> {
            batches
                .iter()
                .map(|(_, b)| {
                    b.column_by_name(name)
                        .cloned()
                        .ok_or_else(|| bad(&path, key(name), "missing"))
                })
                .collect()
        };
        let (observations, rows) = floats(
            &path,
            &key("observations"),
            &column("observations")?,
            shape.obs,
        )?;
        if rows < 2 {
            return Err(bad(
                &path,
                key("observations"),
                format!("{rows} rows: an episode has at least one step"),
            ));
        }
        let steps = rows - 1;
        let same_rows = |name: &str, n: usize| -> Result<(), ImportError> {
            if n == rows {
                Ok(())
            } else {
                Err(bad(
                    &path,
                    key(name),
                    format!("{n} rows, but the observations have {rows} (every column has T + 1)"),
                ))
            }
        };
        let (mut actions, n) = floats(&path, &key("actions"), &column("actions")?, shape.action)?;
        same_rows("actions", n)?;
        let (mut rewards, n) = floats(&path, &key("rewards"), &column("rewards")?, 0)?;
        same_rows("rewards", n)?;
        let mut terminations = flags(&path, &key("terminations"), &column("terminations")?)?;
        same_rows("terminations", terminations.len())?;
        let mut truncations = flags(&path, &key("truncations"), &column("truncations")?)?;
        same_rows("truncations", truncations.len())?;
        // The last row of these is padding.
        actions.truncate(steps * shape.action);
        rewards.truncate(steps);
        terminations.truncate(steps);
        truncations.truncate(steps);
        check_ends(&path, &i.to_string(), &terminations, &truncations)?;
        let physics = match shape.physics {
            None => None,
            Some((nq, nv)) => {
                let infos = column("infos")?;
                let field = |name: &str| -> Result<Vec<ArrayRef>, ImportError> {
                    infos
                        .iter()
                        .map(|a| {
                            a.as_struct_opt()
                                .and_then(|s| s.column_by_name(name).cloned())
                                .ok_or_else(|| bad(&path, key(&format!("infos/{name}")), "missing"))
                        })
                        .collect()
                };
                let (qpos, n) = floats(&path, &key("infos/qpos"), &field("qpos")?, nq)?;
                same_rows("infos/qpos", n)?;
                let (qvel, n) = floats(&path, &key("infos/qvel"), &field("qvel")?, nv)?;
                same_rows("infos/qvel", n)?;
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

/// The values of a float column split over `chunks`: fixed-size lists of
/// `width` floats (a Box), or plain floats for `width == 0`; with its rows.
fn floats(
    path: &Path,
    key: &str,
    chunks: &[ArrayRef],
    width: usize,
) -> Result<(Vec<f64>, usize), ImportError> {
    let mut out = Vec::new();
    let mut rows = 0;
    for chunk in chunks {
        if chunk.null_count() > 0 {
            return Err(bad(path, key, "holds nulls"));
        }
        let values: ArrayRef = if width == 0 {
            chunk.clone()
        } else {
            let list = chunk.as_fixed_size_list_opt().ok_or_else(|| {
                bad(
                    path,
                    key,
                    format!(
                        "{}; fixed-size lists of floats are needed",
                        chunk.data_type()
                    ),
                )
            })?;
            if list.value_length() as usize != width {
                return Err(bad(
                    path,
                    key,
                    format!("rows of {} values, expected {width}", list.value_length()),
                ));
            }
            list.values()
                .slice(list.offset() * width, list.len() * width)
        };
        if values.null_count() > 0 {
            return Err(bad(path, key, "holds nulls"));
        }
        if let Some(a) = values.as_primitive_opt::<Float64Type>() {
            out.extend_from_slice(a.values());
        } else if let Some(a) = values.as_primitive_opt::<Float32Type>() {
            out.extend(a.values().iter().map(|&v| f64::from(v)));
        } else {
            return Err(bad(
                path,
                key,
                format!(
                    "{}; float32 or float64 values are needed",
                    values.data_type()
                ),
            ));
        }
        rows += chunk.len();
    }
    check_finite(path, key, &out, width)?;
    Ok((out, rows))
}

/// A boolean column split over `chunks`.
fn flags(path: &Path, key: &str, chunks: &[ArrayRef]) -> Result<Vec<bool>, ImportError> {
    let mut out = Vec::new();
    for chunk in chunks {
        let b = chunk.as_boolean_opt().ok_or_else(|| {
            bad(
                path,
                key,
                format!("{}; booleans are needed", chunk.data_type()),
            )
        })?;
        if b.null_count() > 0 {
            return Err(bad(path, key, "holds nulls"));
        }
        out.extend(b.values().iter());
    }
    Ok(out)
}
