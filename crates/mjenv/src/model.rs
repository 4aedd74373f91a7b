//! The project's MJCF files (compiled into the library, so a binary needs no
//! data directory) and loading them into MuJoCo.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Once};

use mujoco_rs::prelude::MjModel;
use sha2::{Digest, Sha256};

/// One MJCF file of `models/`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ModelFile {
    /// Path relative to the repository root, e.g. `models/hopper.xml`.
    pub path: &'static str,
    /// The file's bytes as built into this library.
    pub xml: &'static str,
}

impl ModelFile {
    /// Hex sha256 of the file's bytes (part of every batch's content address).
    pub fn sha256(&self) -> String {
        hex_sha256(self.xml.as_bytes())
    }

    /// Compiles the file with MuJoCo.
    ///
    /// # Errors
    /// [`ModelError`] naming the file and carrying MuJoCo's message.
    pub fn load(&self) -> Result<Arc<MjModel>, ModelError> {
        load_xml(self.xml, Path::new(self.path))
    }
}

macro_rules! model_files {
    ($($name:literal),* $(,)?) => {
        &[$(ModelFile {
            path: concat!("models/", $name),
            xml: include_str!(concat!("../../../models/", $name)),
        }),*]
    };
}

const MODEL_FILES: &[ModelFile] = model_files![
    "hopper.xml",
    "walker2d.xml",
    "half_cheetah.xml",
    "reacher.xml",
    "inverted_pendulum.xml",
    "walker2d_v5.xml",
    "ant.xml",
];

/// The built-in model file called `file_name` (e.g. `hopper.xml`).
pub fn model_file(file_name: &str) -> Option<ModelFile> {
    MODEL_FILES
        .iter()
        .copied()
        .find(|m| m.path.strip_prefix("models/") == Some(file_name))
}

/// A model that MuJoCo could not load.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why it could not be read.
        source: std::io::Error,
    },
    /// MuJoCo rejected the model.
    #[error("{path}: MuJoCo could not load the model: {message}")]
    Mujoco {
        /// The file.
        path: PathBuf,
        /// MuJoCo's message.
        message: String,
    },
}

/// Compiles MJCF text; `path` names it in errors.
pub(crate) fn load_xml(xml: &str, path: &Path) -> Result<Arc<MjModel>, ModelError> {
    route_mujoco_log();
    MjModel::from_xml_string(xml)
        .map(Arc::new)
        .map_err(|e| ModelError::Mujoco {
            path: path.to_path_buf(),
            message: match e {
                mujoco_rs::error::MjModelError::LoadFailed(msg) => msg,
                other => other.to_string(),
            },
        })
}

/// Compiles an MJCF file from disk (for models other than the built-in ones).
///
/// # Errors
/// [`ModelError`] naming the file.
pub fn load_file(path: &Path) -> Result<Arc<MjModel>, ModelError> {
    let xml = std::fs::read_to_string(path).map_err(|source| ModelError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    load_xml(&xml, path)
}

/// Sends MuJoCo's warnings to the `log` crate instead of MuJoCo's default
/// (stderr and a `MUJOCO_LOG.TXT` in the working directory). Runs once, before
/// the first model exists, so no simulation can be running concurrently.
fn route_mujoco_log() {
    static HOOK: Once = Once::new();
    HOOK.call_once(|| {
        // SAFETY: called before any model is loaded in this process (every load
        // passes through this `Once` first), so no other thread uses MuJoCo yet.
        unsafe { mujoco_rs::logging::install_logging_hook() }
    });
}

pub(crate) fn hex_sha256(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_built_in_model_loads() {
        for file in MODEL_FILES {
            let model = file.load().unwrap_or_else(|e| panic!("{e}"));
            assert!(model.ffi().nq > 0, "{}", file.path);
        }
    }

    #[test]
    fn broken_model_error_names_file_and_mujoco_message() {
        let dir = std::env::temp_dir().join(format!("mjenv-broken-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("broken.xml");
        std::fs::write(
            &path,
            "<mujoco><worldbody><body><geom type=\"nonsense\"/></body></worldbody></mujoco>",
        )
        .unwrap();
        let message = load_file(&path).unwrap_err().to_string();
        assert!(message.contains("broken.xml"), "{message}");
        assert!(
            message.contains("nonsense"),
            "MuJoCo's message missing: {message}"
        );
        let missing = load_file(&dir.join("missing.xml")).unwrap_err().to_string();
        assert!(missing.contains("missing.xml"), "{missing}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn sha256_is_of_the_file_bytes() {
        let hopper = model_file("hopper.xml").unwrap();
        assert_eq!(hopper.sha256(), hex_sha256(hopper.xml.as_bytes()));
        assert_eq!(hopper.sha256().len(), 64);
        assert!(model_file("nope.xml").is_none());
    }
}
