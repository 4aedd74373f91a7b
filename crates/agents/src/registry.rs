//! Agent names and constructors with default configurations.

use crate::agent::{Agent, AgentError, Dims};
use crate::bcq::{Bcq, BcqConfig};
use crate::ddpg::{Ddpg, DdpgConfig};

/// The deep agents by name.
pub const AGENT_NAMES: &[&str] = &["BCQ", "DDPG"];

/// The agent `name` with its default configuration.
///
/// # Errors
/// [`AgentError::Config`] for an unknown name.
pub fn make_default(name: &str, dims: Dims, seed: u64) -> Result<Box<dyn Agent>, AgentError> {
    Ok(match name {
        "BCQ" => Box::new(Bcq::new(BcqConfig::default(), dims, seed)?),
        "DDPG" => Box::new(Ddpg::new(DdpgConfig::default(), dims, seed)?),
        _ => {
            return Err(AgentError::Unknown {
                name: name.to_string(),
                known: AGENT_NAMES.join(", "),
            });
        }
    })
}
