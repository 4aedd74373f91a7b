//! Agent names and constructors with default configurations.

use crate::agent::{Agent, AgentError, Dims};
use crate::bc::{Bc, BcConfig};
use crate::bcq::{Bcq, BcqConfig};
use crate::cql::{Cql, CqlConfig};
use crate::ddpg::{Ddpg, DdpgConfig};
use crate::dqn::{Dqn, DqnConfig};
use crate::ensemble::{Ensemble, EnsembleConfig};
use crate::iql::{Iql, IqlConfig};
use crate::td3_bc::{Td3Bc, Td3BcConfig};
use crate::vae_bc::{VaeBc, VaeBcConfig};

/// The deep agents by name, in the paper's order, then the post-2019 baselines.
pub const AGENT_NAMES: &[&str] = &[
    "BCQ", "DDPG", "DQN", "BC", "VAE-BC", "Ensemble", "TD3+BC", "IQL", "CQL",
];

/// An algorithm with its typed configuration, as an experiment spec names it.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(tag = "algo", content = "config")]
pub enum AgentConfig {
    /// BCQ.
    #[serde(rename = "BCQ")]
    Bcq(BcqConfig),
    /// DDPG.
    #[serde(rename = "DDPG")]
    Ddpg(DdpgConfig),
    /// Discretised DQN.
    #[serde(rename = "DQN")]
    Dqn(DqnConfig),
    /// Behavioural cloning.
    #[serde(rename = "BC")]
    Bc(BcConfig),
    /// VAE behavioural cloning.
    #[serde(rename = "VAE-BC")]
    VaeBc(VaeBcConfig),
    /// Uncertainty ensemble.
    #[serde(rename = "Ensemble")]
    Ensemble(EnsembleConfig),
    /// TD3+BC (Fujimoto & Gu 2021).
    #[serde(rename = "TD3+BC")]
    Td3Bc(Td3BcConfig),
    /// Implicit Q-learning (Kostrikov et al. 2022).
    #[serde(rename = "IQL")]
    Iql(IqlConfig),
    /// Conservative Q-learning, CQL(H) (Kumar et al. 2020).
    #[serde(rename = "CQL")]
    Cql(CqlConfig),
}

impl AgentConfig {
    /// Parses the settings of algorithm `algo` from `settings` (a table whose
    /// keys are the algorithm's config fields; unknown keys are errors), then
    /// validates them.
    ///
    /// # Errors
    /// [`AgentError::Unknown`] for an unknown algorithm, [`AgentError::Settings`]
    /// for an unknown key or a value of the wrong type, [`AgentError::Config`]
    /// for an impossible value.
    pub fn parse(algo: &str, settings: serde_json::Value) -> Result<Self, AgentError> {
        fn typed<T: serde::de::DeserializeOwned>(
            algo: &str,
            v: serde_json::Value,
        ) -> Result<T, AgentError> {
            serde_json::from_value(v).map_err(|e| AgentError::Settings {
                agent: algo.to_string(),
                message: e.to_string(),
            })
        }
        let config = match algo {
            "BCQ" => AgentConfig::Bcq(typed(algo, settings)?),
            "DDPG" => AgentConfig::Ddpg(typed(algo, settings)?),
            "DQN" => AgentConfig::Dqn(typed(algo, settings)?),
            "BC" => AgentConfig::Bc(typed(algo, settings)?),
            "VAE-BC" => AgentConfig::VaeBc(typed(algo, settings)?),
            "Ensemble" => AgentConfig::Ensemble(typed(algo, settings)?),
            "TD3+BC" => AgentConfig::Td3Bc(typed(algo, settings)?),
            "IQL" => AgentConfig::Iql(typed(algo, settings)?),
            "CQL" => AgentConfig::Cql(typed(algo, settings)?),
            _ => {
                return Err(AgentError::Unknown {
                    name: algo.to_string(),
                    known: AGENT_NAMES.join(", "),
                });
            }
        };
        config.validate()?;
        Ok(config)
    }

    /// Checks every value.
    ///
    /// # Errors
    /// [`AgentError::Config`] naming the first impossible value.
    pub fn validate(&self) -> Result<(), AgentError> {
        match self {
            AgentConfig::Bcq(c) => c.validate(),
            AgentConfig::Ddpg(c) => c.validate(),
            AgentConfig::Dqn(c) => c.validate(),
            AgentConfig::Bc(c) => c.validate(),
            AgentConfig::VaeBc(c) => c.validate(),
            AgentConfig::Ensemble(c) => c.validate(),
            AgentConfig::Td3Bc(c) => c.validate(),
            AgentConfig::Iql(c) => c.validate(),
            AgentConfig::Cql(c) => c.validate(),
        }
    }

    /// The algorithm's name.
    pub fn algo(&self) -> &'static str {
        match self {
            AgentConfig::Bcq(_) => "BCQ",
            AgentConfig::Ddpg(_) => "DDPG",
            AgentConfig::Dqn(_) => "DQN",
            AgentConfig::Bc(_) => "BC",
            AgentConfig::VaeBc(_) => "VAE-BC",
            AgentConfig::Ensemble(_) => "Ensemble",
            AgentConfig::Td3Bc(_) => "TD3+BC",
            AgentConfig::Iql(_) => "IQL",
            AgentConfig::Cql(_) => "CQL",
        }
    }

    /// The configuration a run of `iterations` iterations trains with:
    /// settings that default to the run's length get it (IQL's
    /// `actor_lr_decay_steps`); every other configuration is unchanged.
    pub fn for_run(&self, iterations: u64) -> AgentConfig {
        match self {
            AgentConfig::Iql(c) if c.actor_lr_decay_steps.is_none() => {
                AgentConfig::Iql(IqlConfig {
                    actor_lr_decay_steps: Some(iterations),
                    ..c.clone()
                })
            }
            other => other.clone(),
        }
    }

    /// A freshly initialised agent.
    ///
    /// # Errors
    /// If the configuration is invalid.
    pub fn build(&self, dims: Dims, seed: u64) -> Result<Box<dyn Agent>, AgentError> {
        Ok(match self.clone() {
            AgentConfig::Bcq(c) => Box::new(Bcq::new(c, dims, seed)?),
            AgentConfig::Ddpg(c) => Box::new(Ddpg::new(c, dims, seed)?),
            AgentConfig::Dqn(c) => Box::new(Dqn::new(c, dims, seed)?),
            AgentConfig::Bc(c) => Box::new(Bc::new(c, dims, seed)?),
            AgentConfig::VaeBc(c) => Box::new(VaeBc::new(c, dims, seed)?),
            AgentConfig::Ensemble(c) => Box::new(Ensemble::new(c, dims, seed)?),
            AgentConfig::Td3Bc(c) => Box::new(Td3Bc::new(c, dims, seed)?),
            AgentConfig::Iql(c) => Box::new(Iql::new(c, dims, seed)?),
            AgentConfig::Cql(c) => Box::new(Cql::new(c, dims, seed)?),
        })
    }
}

/// The agent `name` with its default configuration (the ensemble with N = 4).
///
/// # Errors
/// [`AgentError::Unknown`] for an unknown name.
pub fn make_default(name: &str, dims: Dims, seed: u64) -> Result<Box<dyn Agent>, AgentError> {
    AgentConfig::parse(name, serde_json::json!({}))?.build(dims, seed)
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
        let run = make_default("IQL", dims, 0).unwrap().config();
        assert_eq!(
            run["config"]["actor_lr_decay_steps"],
            serde_json::Value::Null
        );
        let iql = AgentConfig::parse("IQL", serde_json::json!({})).unwrap();
        let AgentConfig::Iql(c) = iql.for_run(30_000) else {
            panic!("IQL")
        };
        assert_eq!(c.actor_lr_decay_steps, Some(30_000));
        let set =
            AgentConfig::parse("IQL", serde_json::json!({ "actor_lr_decay_steps": 7 })).unwrap();
        assert_eq!(set.for_run(30_000), set);
        let bcq = AgentConfig::parse("BCQ", serde_json::json!({})).unwrap();
        assert_eq!(bcq.for_run(30_000), bcq);
        let err = make_default("PPO", dims, 0).err().unwrap().to_string();
        assert!(
            err.contains("unknown agent 'PPO'") && err.contains("BCQ"),
            "{err}"
        );
    }
}
