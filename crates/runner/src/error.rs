//! The command line's errors and their exit codes.

/// An error to report to the user, with its exit code.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Bad input: a flag, a file, a spec (exit code 2).
    #[error("{0}")]
    BadInput(String),
    /// A run that failed (exit code 1).
    #[error("{0}")]
    Failed(String),
}

impl CliError {
    /// The process exit code for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            CliError::BadInput(_) => 2,
            CliError::Failed(_) => 1,
        }
    }
}

impl From<mjenv::EnvError> for CliError {
    fn from(e: mjenv::EnvError) -> Self {
        match e {
            mjenv::EnvError::Unknown { .. } => CliError::BadInput(e.to_string()),
            other => CliError::Failed(other.to_string()),
        }
    }
}

impl From<batch_gen::OutputError> for CliError {
    /// A path that cannot be written is bad input; a write that fails part
    /// way (a full disk) is a failure.
    fn from(e: batch_gen::OutputError) -> Self {
        if e.is_bad_path() {
            CliError::BadInput(e.to_string())
        } else {
            CliError::Failed(e.to_string())
        }
    }
}

impl From<batch_gen::npz::NpzError> for CliError {
    fn from(e: batch_gen::npz::NpzError) -> Self {
        match e {
            batch_gen::npz::NpzError::Output(e) => e.into(),
            batch_gen::npz::NpzError::Batch(_) => CliError::BadInput(e.to_string()),
            batch_gen::npz::NpzError::Npz { .. } => CliError::Failed(e.to_string()),
        }
    }
}

impl From<batch_gen::ImportError> for CliError {
    /// A dataset that is missing, malformed or does not fit the task is bad
    /// input; a batch that cannot be written is a failure.
    fn from(e: batch_gen::ImportError) -> Self {
        if e.is_bad_input() {
            CliError::BadInput(e.to_string())
        } else {
            CliError::Failed(e.to_string())
        }
    }
}

impl From<batch_gen::minari_export::ExportError> for CliError {
    /// A batch that is not a set of trajectories, a bad flag or a non-empty
    /// target is bad input; a write that fails is a failure.
    fn from(e: batch_gen::minari_export::ExportError) -> Self {
        if e.is_bad_input() {
            CliError::BadInput(e.to_string())
        } else {
            CliError::Failed(e.to_string())
        }
    }
}
