//! `agents`: the [`Agent`] trait and one file per algorithm of the paper:
//! BCQ, DDPG, discretised DQN, BC, VAE-BC, uncertainty ensembles, and the
//! tabular BCQL, batch Q-learning and KBRL. Every agent has a typed `Config`
//! whose defaults are SPEC.md §3's values, and is deterministic given its seed.
//!
//! [`tabular`] holds the tabular part: BCQL (Algorithm 1), plain batch
//! Q-learning and KBRL on finite MDPs, and the report of `batchrl toy`.

mod agent;
mod bc;
mod bcq;
pub mod bench;
mod ddpg;
mod dqn;
mod ensemble;
mod nets;
mod registry;
pub mod tabular;
#[cfg(test)]
mod testutil;
mod vae_bc;

pub use agent::{
    Agent, AgentError, AgentRng, Dims, Losses, MiniBatch, Sampler, Transitions, decode_rng,
    encode_rng, prefetch, sample_rows,
};
pub use bc::{Bc, BcConfig};
pub use bcq::{Bcq, BcqConfig};
pub use ddpg::{Ddpg, DdpgConfig};
pub use dqn::{Dqn, DqnConfig};
pub use ensemble::{Ensemble, EnsembleConfig};
pub use nets::HIDDEN;
pub use registry::{AGENT_NAMES, AgentConfig, make_default};
pub use vae_bc::{VaeBc, VaeBcConfig};
