//! `batch-gen`: the replay buffer and its file format, behavioural training,
//! and the batch types of the paper: final buffer, concurrent, imitation,
//! imperfect demonstrations, random.
//!
//! In batchrl's stack (`runner` → `eval` → `batch-gen` → `agents` → `nn`)
//! it is where agents meet the tasks of `mjenv`: it trains behavioural DDPG
//! agents on them and collects their transitions into batch files, which
//! `eval` trains offline agents on. It knows nothing of evaluation or specs.
//! A new batch type is a variant of [`BatchKind`] with its name in
//! [`BATCH_KINDS`] and its generation in [`Cache::generate`] (see
//! docs/ARCHITECTURE.md).
//!
//! A batch is named by the hash of everything that determines it (the model
//! file's bytes included) and cached: [`Cache::generate`] reuses a batch that
//! exists and shares behavioural trainings between the batch types that need
//! the same one. [`BatchFile`] opens a batch, checking its checksum.
//!
//! Recorded datasets become batches too: [`DatasetSource`] reads a Minari
//! dataset or a D4RL file and [`Cache::import`] turns it into a batch named
//! by the hash of its bytes ([`dataset`]); [`minari_export`] writes a batch
//! back out as a Minari dataset.

mod buffer;
mod d4rl;
pub mod dataset;
mod evaluate;
mod format;
mod generate;
pub mod minari;
mod minari_arrow;
pub mod minari_export;
mod minari_hdf5;
pub mod npz;
pub mod output;
mod progress;
mod recorder;
mod spec;

pub use buffer::{BufferDims, Prefix, ReplayBuffer, Transition};
pub use dataset::{DATASET_KIND, DatasetCell, Imported};
pub use evaluate::{Rollouts, episode_returns, eval_reset_seeds, mean_std};
pub use format::{BatchError, BatchFile, BatchHeader, Column, FORMAT_VERSION, MAGIC, write_batch};
pub use generate::{
    BehavioralOutcome, Cache, RANDOM_RETURN_EPISODES, open_cached, random_policy_return,
    rank_experts, replay_concurrent, set_aside_if_bad, train_behavioral,
};
pub use minari::{DatasetSource, ImportError};
pub use output::{Output, OutputError};
pub use progress::{Progress, Silent};
pub use spec::{BATCH_KINDS, BatchCell, BatchKind, BehavioralCell, BehavioralConfig, ExpertConfig};

/// Errors of generating a batch.
#[derive(Debug, thiserror::Error)]
pub enum GenError {
    /// An impossible setting.
    #[error("{0}")]
    Config(String),
    /// The env could not be made.
    #[error(transparent)]
    Env(#[from] mjenv::EnvError),
    /// A batch file could not be read or written.
    #[error(transparent)]
    Batch(#[from] BatchError),
    /// An agent could not be built or restored.
    #[error(transparent)]
    Agent(#[from] agents::AgentError),
    /// A policy checkpoint could not be written or read.
    #[error(transparent)]
    Checkpoint(#[from] nn::CheckpointError),
    /// [`Progress::stopped`] asked the work to stop before it was finished.
    #[error("stopped before it was finished")]
    Stopped,
}
