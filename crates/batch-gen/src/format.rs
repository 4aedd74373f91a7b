//! The batch file format (version 1), little-endian throughout:
//!
//! ```text
//! offset  size  field
//! 0       8     magic "BRLBATCH"
//! 8       4     format version (u32)
//! 12      8     header length H in bytes (u64)
//! 20      H     header: UTF-8 JSON (BatchHeader): env, kind, the generating
//!               config, its content hash, dims, counts, mean episode return,
//!               the concurrent schedule, the behavioural curve, and the
//!               column table (name, dtype, offset, bytes)
//! 20+H    …     the columns, in the table's order: obs f32 [n×obs],
//!               action f32 [n×act], reward f32 [n], next_obs f32 [n×obs],
//!               not_done u8 [n], episode u32 [n], t u32 [n],
//!               state f64 [n×state] (the physics state before each step)
//! end−32  32    sha256 of every byte before it
//! ```
//!
//! A file is written under a temporary name and renamed into place, so a
//! killed writer never leaves a file that looks finished. Opening checks the
//! magic, version, every length and the checksum: a truncated or corrupted
//! file is an error, never garbage.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::buffer::{BufferDims, ReplayBuffer};

/// First bytes of every batch file.
pub const MAGIC: &[u8; 8] = b"BRLBATCH";
/// The format version this library writes and reads.
pub const FORMAT_VERSION: u32 = 1;
const PREAMBLE: u64 = 20;

/// One column of the file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Column {
    /// Field name.
    pub name: String,
    /// Element type: `f32`, `f64`, `u8` or `u32`.
    pub dtype: String,
    /// Values per transition.
    pub width: usize,
    /// Offset of the column's first byte from the start of the file.
    pub offset: u64,
    /// Length of the column in bytes.
    pub bytes: u64,
}

/// The JSON header of a batch file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatchHeader {
    /// Content hash of everything that determines the batch (hex sha256).
    pub hash: String,
    /// Task name.
    pub env: String,
    /// sha256 of the task's model file (`None` for Pendulum-v0).
    pub model_sha256: Option<String>,
    /// Batch type: `behavioral` (final and concurrent batches are behavioural
    /// runs), `imitation`, `imperfect` or `random`.
    pub kind: String,
    /// The generating configuration.
    pub config: serde_json::Value,
    /// Row dimensions.
    pub dims: BufferDims,
    /// Number of transitions.
    pub transitions: u64,
    /// Number of episodes the transitions belong to (the last may be cut short).
    pub episodes: u64,
    /// Episodes that ended by a terminal or the time limit.
    pub complete_episodes: u64,
    /// Mean undiscounted return of the complete episodes (of all, if none is complete).
    pub mean_episode_return: f64,
    /// Concurrent-learning schedule: after each episode end, `(transitions
    /// collected so far, training iterations the behavioural agent then ran)`.
    pub schedule: Vec<(u64, u64)>,
    /// Behavioural policy evaluations: `(env steps, mean return)`.
    pub behavioral_curve: Vec<(u64, f64)>,
    /// Where each column lies.
    pub columns: Vec<Column>,
}

/// Errors of reading or writing a batch file; every one names the file.
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Not a batch file.
    #[error("{path}: not a batchrl batch file (bad magic bytes)")]
    NotABatch {
        /// The file.
        path: PathBuf,
    },
    /// A format version this build cannot read.
    #[error("{path}: batch format version {found}, this batchrl reads version {FORMAT_VERSION}")]
    Version {
        /// The file.
        path: PathBuf,
        /// The version found.
        found: u32,
    },
    /// The file is shorter or longer than its header says.
    #[error("{path}: truncated or padded: {got} bytes, the header describes {expected}")]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Bytes the header implies.
        expected: u64,
        /// Bytes found.
        got: u64,
    },
    /// The checksum does not match.
    #[error("{path}: corrupted: the sha256 of its contents does not match the one stored in it")]
    Corrupt {
        /// The file.
        path: PathBuf,
    },
    /// The header is malformed.
    #[error("{path}: malformed header: {message}")]
    Header {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A transition holds NaN or an infinity.
    #[error(
        "{path}: column {column} holds a non-finite value ({value}) at transition {index}; \
         a batch holds finite numbers only"
    )]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// The column (`obs`, `action`, `reward` or `next_obs`).
        column: &'static str,
        /// The transition's index.
        index: usize,
        /// The value found.
        value: f32,
    },
    /// The file is a valid batch, but not the one its name says.
    #[error("{path}: {message}")]
    Identity {
        /// The file.
        path: PathBuf,
        /// What does not match.
        message: String,
    },
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> BatchError + '_ {
    move |source| BatchError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The column layout for `n` transitions of `dims`, starting at `start`.
fn layout(dims: BufferDims, n: u64, start: u64) -> Vec<Column> {
    let specs = [
        ("obs", "f32", dims.obs, 4),
        ("action", "f32", dims.action, 4),
        ("reward", "f32", 1, 4),
        ("next_obs", "f32", dims.obs, 4),
        ("not_done", "u8", 1, 1),
        ("episode", "u32", 1, 4),
        ("t", "u32", 1, 4),
        ("state", "f64", dims.state, 8),
    ];
    let mut offset = start;
    specs
        .iter()
        .map(|&(name, dtype, width, size)| {
            let bytes = n * width as u64 * size;
            let column = Column {
                name: name.into(),
                dtype: dtype.into(),
                width,
                offset,
                bytes,
            };
            offset += bytes;
            column
        })
        .collect()
}

/// A writer that hashes what it writes.
struct Hashing<W: Write> {
    inner: W,
    hasher: Sha256,
}

impl<W: Write> Write for Hashing<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hasher.update(&buf[..n]);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// Writes a batch atomically: to `<path>.tmp` first, then renamed to `path`.
/// `header` gives everything but the column table and counts, which are
/// filled in here; `states` streams `buffer.len() × dims.state` physics values.
///
/// # Errors
/// [`BatchError::Io`] naming the file.
pub fn write_batch(
    path: &Path,
    mut header: BatchHeader,
    buffer: &ReplayBuffer,
    states: &mut dyn Read,
) -> Result<(), BatchError> {
    let n = buffer.len() as u64;
    header.transitions = n;
    // The column offsets depend on the header's length, which depends on the
    // offsets' digits: iterate to the fixed point (lengths only grow, so it is reached).
    let mut json = Vec::new();
    loop {
        header.columns = layout(header.dims, n, PREAMBLE + json.len() as u64);
        let next = serde_json::to_vec(&header).expect("a header serialises");
        if next.len() == json.len() {
            json = next;
            break;
        }
        json = next;
    }
    let tmp = path.with_extension("bin.tmp");
    let result = (|| {
        let file = File::create(&tmp).map_err(io(&tmp))?;
        let mut w = Hashing {
            inner: BufWriter::with_capacity(1 << 20, file),
            hasher: Sha256::new(),
        };
        let e = io(&tmp);
        w.write_all(MAGIC).map_err(&e)?;
        w.write_all(&FORMAT_VERSION.to_le_bytes()).map_err(&e)?;
        w.write_all(&(json.len() as u64).to_le_bytes())
            .map_err(&e)?;
        w.write_all(&json).map_err(&e)?;
        write_f32(&mut w, &buffer.obs).map_err(&e)?;
        write_f32(&mut w, &buffer.action).map_err(&e)?;
        write_f32(&mut w, &buffer.reward).map_err(&e)?;
        write_f32(&mut w, &buffer.next_obs).map_err(&e)?;
        w.write_all(&buffer.not_done).map_err(&e)?;
        for column in [&buffer.episode, &buffer.t] {
            for v in column.iter() {
                w.write_all(&v.to_le_bytes()).map_err(&e)?;
            }
        }
        let state_bytes = n * header.dims.state as u64 * 8;
        let copied = std::io::copy(&mut states.take(state_bytes), &mut w).map_err(&e)?;
        if copied != state_bytes {
            return Err(BatchError::Truncated {
                path: tmp.clone(),
                expected: state_bytes,
                got: copied,
            });
        }
        let digest = w.hasher.finalize_reset();
        w.inner.write_all(&digest).map_err(&e)?;
        let file = w.inner.into_inner().map_err(|e| io(&tmp)(e.into_error()))?;
        file.sync_all().map_err(&e)?;
        std::fs::rename(&tmp, path).map_err(io(path))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn write_f32(w: &mut impl Write, values: &[f32]) -> std::io::Result<()> {
    for v in values {
        w.write_all(&v.to_le_bytes())?;
    }
    Ok(())
}

/// A batch file opened and checked: its header, its transitions in memory,
/// and random access to the physics states on disk.
#[derive(Debug)]
pub struct BatchFile {
    path: PathBuf,
    header: BatchHeader,
    buffer: ReplayBuffer,
    state_offset: u64,
}

impl BatchFile {
    /// Opens `path`, checks the magic, version, lengths and checksum, and
    /// loads the transitions.
    ///
    /// # Errors
    /// [`BatchError`] naming the file and what is wrong with it.
    pub fn open(path: &Path) -> Result<Self, BatchError> {
        let e = io(path);
        let file = File::open(path).map_err(&e)?;
        let len = file.metadata().map_err(&e)?.len();
        let mut r = BufReader::with_capacity(1 << 20, file);
        let mut hasher = Sha256::new();
        let mut preamble = [0u8; PREAMBLE as usize];
        if len < PREAMBLE + 32 {
            return Err(if len >= 8 && read_magic(path)? != *MAGIC {
                BatchError::NotABatch {
                    path: path.to_path_buf(),
                }
            } else {
                BatchError::Truncated {
                    path: path.to_path_buf(),
                    expected: PREAMBLE + 32,
                    got: len,
                }
            });
        }
        r.read_exact(&mut preamble).map_err(&e)?;
        hasher.update(preamble);
        if &preamble[..8] != MAGIC {
            return Err(BatchError::NotABatch {
                path: path.to_path_buf(),
            });
        }
        let version = u32::from_le_bytes(preamble[8..12].try_into().expect("4 bytes"));
        if version != FORMAT_VERSION {
            return Err(BatchError::Version {
                path: path.to_path_buf(),
                found: version,
            });
        }
        let header_len = u64::from_le_bytes(preamble[12..20].try_into().expect("8 bytes"));
        if header_len > len - PREAMBLE - 32 {
            return Err(BatchError::Truncated {
                path: path.to_path_buf(),
                expected: PREAMBLE + header_len + 32,
                got: len,
            });
        }
        let mut json = vec![0u8; header_len as usize];
        r.read_exact(&mut json).map_err(&e)?;
        hasher.update(&json);
        let header: BatchHeader =
            serde_json::from_slice(&json).map_err(|err| BatchError::Header {
                path: path.to_path_buf(),
                message: err.to_string(),
            })?;
        let n = header.transitions;
        let expected_columns = layout(header.dims, n, PREAMBLE + header_len);
        if header.columns != expected_columns {
            return Err(BatchError::Header {
                path: path.to_path_buf(),
                message: "the column table does not match the dimensions and counts".into(),
            });
        }
        let state_col = expected_columns.last().expect("a state column");
        let expected = state_col.offset + state_col.bytes + 32;
        if len != expected {
            return Err(BatchError::Truncated {
                path: path.to_path_buf(),
                expected,
                got: len,
            });
        }

        let dims = header.dims;
        let n = n as usize;
        let mut read = |bytes: usize| -> Result<Vec<u8>, BatchError> {
            let mut buf = vec![0u8; bytes];
            r.read_exact(&mut buf).map_err(io(path))?;
            hasher.update(&buf);
            Ok(buf)
        };
        let f32s = |b: Vec<u8>| -> Vec<f32> {
            b.chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().expect("4")))
                .collect()
        };
        let u32s = |b: Vec<u8>| -> Vec<u32> {
            b.chunks_exact(4)
                .map(|c| u32::from_le_bytes(c.try_into().expect("4")))
                .collect()
        };
        let buffer = ReplayBuffer {
            obs_dim: dims.obs,
            action_dim: dims.action,
            obs: f32s(read(n * dims.obs * 4)?),
            action: f32s(read(n * dims.action * 4)?),
            reward: f32s(read(n * 4)?),
            next_obs: f32s(read(n * dims.obs * 4)?),
            not_done: read(n)?,
            episode: u32s(read(n * 4)?),
            t: u32s(read(n * 4)?),
        };
        // The states stay on disk; hash them in passing.
        let mut remaining = state_col.bytes;
        let mut chunk = vec![0u8; 1 << 20];
        while remaining > 0 {
            let k = remaining.min(chunk.len() as u64) as usize;
            r.read_exact(&mut chunk[..k]).map_err(&e)?;
            hasher.update(&chunk[..k]);
            remaining -= k as u64;
        }
        let mut stored = [0u8; 32];
        r.read_exact(&mut stored).map_err(&e)?;
        if hasher.finalize().as_slice() != stored {
            return Err(BatchError::Corrupt {
                path: path.to_path_buf(),
            });
        }
        check_finite(path, &buffer)?;
        Ok(BatchFile {
            path: path.to_path_buf(),
            header,
            buffer,
            state_offset: state_col.offset,
        })
    }

    /// The header.
    pub fn header(&self) -> &BatchHeader {
        &self.header
    }

    /// The transitions.
    pub fn buffer(&self) -> &ReplayBuffer {
        &self.buffer
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Reads the physics states (before the step) of the transitions
    /// `indices` from disk into `out` (`indices.len() × dims.state`).
    ///
    /// # Errors
    /// [`BatchError::Io`] if the file cannot be read.
    ///
    /// # Panics
    /// If an index is out of range or `out` has the wrong length.
    pub fn read_states(&self, indices: &[usize], out: &mut [f64]) -> Result<(), BatchError> {
        let d = self.header.dims.state;
        assert_eq!(out.len(), indices.len() * d, "state buffer of wrong length");
        let e = io(&self.path);
        let mut file = File::open(&self.path).map_err(&e)?;
        let mut bytes = vec![0u8; d * 8];
        for (k, &i) in indices.iter().enumerate() {
            assert!(
                i < self.buffer.len(),
                "transition {i} of {}",
                self.buffer.len()
            );
            file.seek(SeekFrom::Start(self.state_offset + (i * d * 8) as u64))
                .map_err(&e)?;
            file.read_exact(&mut bytes).map_err(&e)?;
            for (o, c) in out[k * d..(k + 1) * d]
                .iter_mut()
                .zip(bytes.chunks_exact(8))
            {
                *o = f64::from_le_bytes(c.try_into().expect("8 bytes"));
            }
        }
        Ok(())
    }

    /// Every physics state, `len × dims.state` (for export).
    ///
    /// # Errors
    /// [`BatchError::Io`] if the file cannot be read.
    pub fn all_states(&self) -> Result<Vec<f64>, BatchError> {
        let n = self.buffer.len();
        let mut out = vec![0.0; n * self.header.dims.state];
        let e = io(&self.path);
        let mut file = BufReader::new(File::open(&self.path).map_err(&e)?);
        file.seek(SeekFrom::Start(self.state_offset)).map_err(&e)?;
        let mut bytes = [0u8; 8];
        for o in out.iter_mut() {
            file.read_exact(&mut bytes).map_err(&e)?;
            *o = f64::from_le_bytes(bytes);
        }
        Ok(out)
    }
}

/// A checksum proves a file is what its writer wrote, not that the numbers
/// are usable: a forged or foreign file may carry NaN or infinities, which
/// would poison every gradient. They are refused, naming the first one.
fn check_finite(path: &Path, buffer: &ReplayBuffer) -> Result<(), BatchError> {
    let columns: [(&'static str, &[f32], usize); 4] = [
        ("obs", &buffer.obs, buffer.obs_dim),
        ("action", &buffer.action, buffer.action_dim),
        ("reward", &buffer.reward, 1),
        ("next_obs", &buffer.next_obs, buffer.obs_dim),
    ];
    for (column, values, width) in columns {
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(BatchError::NonFinite {
                path: path.to_path_buf(),
                column,
                index: i / width.max(1),
                value: values[i],
            });
        }
    }
    Ok(())
}

fn read_magic(path: &Path) -> Result<[u8; 8], BatchError> {
    let mut magic = [0u8; 8];
    File::open(path)
        .and_then(|mut f| f.read_exact(&mut magic))
        .map_err(io(path))?;
    Ok(magic)
}
