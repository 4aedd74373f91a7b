//! Typed errors of the crate.

use std::path::PathBuf;

/// A buffer had the wrong number of elements for the requested shape.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("expected {expected} elements, got {actual}")]
pub struct ShapeError {
    /// Elements the shape needs.
    pub expected: usize,
    /// Elements supplied.
    pub actual: usize,
}

/// Why a checkpoint could not be written, read or applied.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file could not be read or written.
    #[error("checkpoint {path}: {source}")]
    Io {
        /// The checkpoint file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file is not a valid safetensors file.
    #[error("checkpoint is not valid safetensors: {0}")]
    Format(#[from] safetensors::SafeTensorError),
    /// A tensor the network needs is absent.
    #[error("checkpoint has no tensor `{0}`")]
    MissingTensor(String),
    /// A tensor has another element type than the network.
    #[error("tensor `{name}` has dtype {actual:?}, expected {expected:?}")]
    Dtype {
        /// Tensor name.
        name: String,
        /// The network's element type.
        expected: safetensors::Dtype,
        /// The file's element type.
        actual: safetensors::Dtype,
    },
    /// A tensor has another shape than the network.
    #[error("tensor `{name}` has shape {actual:?}, expected {expected:?}")]
    Shape {
        /// Tensor name.
        name: String,
        /// The network's shape.
        expected: Vec<usize>,
        /// The file's shape.
        actual: Vec<usize>,
    },
    /// A metadata entry is absent or unparsable.
    #[error("checkpoint metadata `{key}`: {problem}")]
    Metadata {
        /// Metadata key.
        key: String,
        /// What is wrong with it.
        problem: String,
    },
}
