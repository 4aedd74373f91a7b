//! Agent names and constructors with default configurations.

use crate::agent::{Agent, AgentError, Dims};
use crate::bc::{Bc, BcConfig};
use crate::bcq::{Bcq, BcqConfig};
use crate::ddpg::{Ddpg, DdpgConfig};
use crate::dqn::{Dqn, DqnConfig};
use crate::ensemble::{Ensemble, EnsembleConfig};
use crate::vae_bc::{VaeBc, VaeBcConfig};

/// The deep agents by name, in the paper's order.
pub const AGENT_NAMES: &[&str] = &["BCQ", "DDPG", "DQN", "BC", "VAE-BC", "Ensemble"];

/// The agent `name` with its default configuration (the ensemble with N = 4).
///
/// # Errors
/// [`AgentError::Unknown`] for an unknown name.
pub fn make_default(name: &str, dims: Dims, seed: u64) -> Result<Box<dyn Agent>, AgentError> {
    Ok(match name {
        "BCQ" => Box::new(Bcq::new(BcqConfig::default(), dims, seed)?),
        "DDPG" => Box::new(Ddpg::new(DdpgConfig::default(), dims, seed)?),
        "DQN" => Box::new(Dqn::new(DqnConfig::default(), dims, seed)?),
        "BC" => Box::new(Bc::new(BcConfig::default(), dims, seed)?),
        "VAE-BC" => Box::new(VaeBc::new(VaeBcConfig::default(), dims, seed)?),
        "Ensemble" => Box::new(Ensemble::new(EnsembleConfig::default(), dims, seed)?),
        _ => {
            return Err(AgentError::Unknown {
                name: name.to_string(),
                known: AGENT_NAMES.join(", "),
            });
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_builds_and_unknown_names_are_errors() {
        let dims = Dims {
            state_dim: 11,
            action_dim: 3,
            max_action: 1.0,
        };
        for name in AGENT_NAMES {
            assert_eq!(make_default(name, dims, 0).unwrap().name(), *name);
        }
        let err = make_default("PPO", dims, 0).err().unwrap().to_string();
        assert!(
            err.contains("unknown agent 'PPO'") && err.contains("BCQ"),
            "{err}"
        );
    }
}
