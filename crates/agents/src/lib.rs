//! `agents`: the [`Agent`] trait and one file per algorithm of the paper:
//! BCQ, DDPG, discretised DQN, BC, VAE-BC, uncertainty ensembles, and the
//! tabular BCQL, batch Q-learning and KBRL; and the post-2019 baselines
//! under the same protocol: TD3+BC, IQL and CQL. Every agent has a typed `Config`
//! whose defaults are the paper's values, and is deterministic given its seed.
//!
//! In batchrl's stack (`runner` → `eval` → `batch-gen` → `agents` → `nn`)
//! it sits on `nn` and knows nothing of envs or files: an agent trains on a
//! sampler of transitions, acts on a matrix of observations and saves to a
//! checkpoint. [`AgentConfig`] is the registry specs name agents through,
//! and `bench` times every agent (`bench agent`). A new agent is a file with
//! a `Config` and an [`Agent`] impl, plus a variant of [`AgentConfig`] and
//! its name in [`AGENT_NAMES`] (see docs/ARCHITECTURE.md).
//!
//! [`tabular`] holds the tabular part: BCQL (Algorithm 1), plain batch
//! Q-learning and KBRL on finite MDPs, and the report of `batchrl toy`.

mod agent;
mod bc;
mod bcq;
pub mod bench;
mod cql;
mod ddpg;
mod dqn;
mod ensemble;
mod footprint;
mod iql;
mod nets;
mod registry;
mod return_range;
mod state_norm;
pub mod tabular;
mod td3_bc;
#[cfg(test)]
mod testutil;
mod vae_bc;

pub use agent::{
    Agent, AgentError, AgentRng, Dims, Losses, MiniBatch, Sampler, Transitions, decode_rng,
    encode_rng, prefetch, sample_rows,
};
pub use bc::{Bc, BcConfig};
pub use bcq::{Bcq, BcqConfig};
pub use cql::{Cql, CqlConfig};
pub use ddpg::{Ddpg, DdpgConfig};
pub use dqn::{Dqn, DqnConfig};
pub use ensemble::{Ensemble, EnsembleConfig};
pub use iql::{IQL_LOG_STD_MAX, IQL_LOG_STD_MIN, Iql, IqlConfig, IqlPolicy};
pub use nets::HIDDEN;
pub use registry::{AGENT_NAMES, AgentConfig, make_default};
pub use td3_bc::{Td3Bc, Td3BcConfig};
pub use vae_bc::{VaeBc, VaeBcConfig};
