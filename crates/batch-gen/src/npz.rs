//! `batchrl batch export FILE --npz OUT`: a batch as a NumPy `.npz` archive,
//! one array per field, loadable by `numpy.load`.

use std::fs::File;
use std::path::Path;

use ndarray::{Array1, Array2};
use ndarray_npy::{NpzReader, NpzWriter};

use crate::format::{BatchError, BatchFile};
use crate::output::{Output, OutputError};

/// The arrays an export holds, in order: `obs`, `action`, `reward`,
/// `next_obs`, `not_done` (u8, 0 only for a true terminal), `episode`, `t`
/// (u32), `state` (f64, the physics state before each step).
pub const ARRAYS: &[&str] = &[
    "obs", "action", "reward", "next_obs", "not_done", "episode", "t", "state",
];

/// Errors of an export.
#[derive(Debug, thiserror::Error)]
pub enum NpzError {
    /// The batch could not be read.
    #[error(transparent)]
    Batch(#[from] BatchError),
    /// The output path is unusable, or writing to it failed.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// The archive could not be written or read.
    #[error("{path}: {message}")]
    Npz {
        /// The archive.
        path: std::path::PathBuf,
        /// What went wrong.
        message: String,
    },
}

fn npz_err(path: &Path) -> impl Fn(String) -> NpzError + '_ {
    move |message| NpzError::Npz {
        path: path.to_path_buf(),
        message,
    }
}

fn matrix<T: Clone>(values: Vec<T>, cols: usize) -> Array2<T> {
    let rows = values.len().checked_div(cols).unwrap_or(0);
    Array2::from_shape_vec((rows, cols), values).expect("a row-major matrix")
}

/// Writes every field of `batch` into the `.npz` archive `out` (through
/// [`Output`]: a regular file is replaced whole, a device or FIFO written
/// through, a symlink's target written).
///
/// # Errors
/// If the batch's states cannot be read or the archive cannot be written.
pub fn export(batch: &BatchFile, out: &Path) -> Result<(), NpzError> {
    let b = batch.buffer();
    let n = b.len();
    let dims = batch.header().dims;
    let e = npz_err(out);
    let mut output = Output::create_seekable(out)?;
    let mut npz = NpzWriter::new(&mut output);
    let w = |r: Result<(), ndarray_npy::WriteNpzError>| r.map_err(|err| e(err.to_string()));
    let rows =
        |i: usize, f: &dyn Fn(usize) -> Vec<f32>| -> Vec<f32> { (0..i).flat_map(f).collect() };
    w(npz.add_array("obs", &matrix(rows(n, &|i| b.obs(i).to_vec()), dims.obs)))?;
    w(npz.add_array(
        "action",
        &matrix(rows(n, &|i| b.action(i).to_vec()), dims.action),
    ))?;
    w(npz.add_array("reward", &Array1::from_iter((0..n).map(|i| b.reward(i)))))?;
    w(npz.add_array(
        "next_obs",
        &matrix(rows(n, &|i| b.next_obs(i).to_vec()), dims.obs),
    ))?;
    w(npz.add_array(
        "not_done",
        &Array1::from_iter((0..n).map(|i| u8::from(b.not_done(i)))),
    ))?;
    w(npz.add_array("episode", &Array1::from_iter((0..n).map(|i| b.episode(i)))))?;
    w(npz.add_array("t", &Array1::from_iter((0..n).map(|i| b.t(i)))))?;
    w(npz.add_array("state", &matrix(batch.all_states()?, dims.state)))?;
    npz.finish().map_err(|err| e(err.to_string()))?;
    Ok(output.commit()?)
}

/// The arrays of an exported archive, read back (for tests and tools).
#[derive(Debug)]
pub struct Exported {
    /// `obs`, `action`, `next_obs`.
    pub obs: Array2<f32>,
    /// Actions.
    pub action: Array2<f32>,
    /// Rewards.
    pub reward: Array1<f32>,
    /// Next observations.
    pub next_obs: Array2<f32>,
    /// 0 for a true terminal.
    pub not_done: Array1<u8>,
    /// Episode indices.
    pub episode: Array1<u32>,
    /// Step indices.
    pub t: Array1<u32>,
    /// Physics states.
    pub state: Array2<f64>,
}

/// Reads an archive written by [`export`].
///
/// # Errors
/// If the archive cannot be read or lacks an array.
pub fn read(path: &Path) -> Result<Exported, NpzError> {
    let e = npz_err(path);
    let file = File::open(path).map_err(|err| e(err.to_string()))?;
    let mut npz = NpzReader::new(file).map_err(|err| e(err.to_string()))?;
    macro_rules! get {
        ($name:literal) => {
            npz.by_name($name)
                .map_err(|err| e(format!("array {}: {err}", $name)))?
        };
    }
    Ok(Exported {
        obs: get!("obs"),
        action: get!("action"),
        reward: get!("reward"),
        next_obs: get!("next_obs"),
        not_done: get!("not_done"),
        episode: get!("episode"),
        t: get!("t"),
        state: get!("state"),
    })
}
