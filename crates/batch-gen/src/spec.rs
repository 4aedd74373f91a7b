//! What determines a batch: typed configs with SPEC.md §4's paper-scale
//! defaults, and the content hash that names a batch in the cache.

use agents::DdpgConfig;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::GenError;
use crate::format::FORMAT_VERSION;

/// How the behavioural DDPG is trained (SPEC.md §4, paper §F).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BehavioralConfig {
    /// Env steps of training (1 000 000).
    pub steps: u64,
    /// First steps that act uniformly at random; `None`: 10 000 for
    /// HalfCheetah, 1 000 for the others **(decision)**.
    pub start_steps: Option<u64>,
    /// Std of the Gaussian exploration noise, in units of max_action (0.1;
    /// the final-buffer batch uses 0.5).
    pub exploration_noise: f64,
    /// Env steps between evaluations of the behavioural policy (5 000).
    pub eval_every: u64,
    /// Noise-free episodes per evaluation (10).
    pub eval_episodes: usize,
    /// The DDPG agent.
    pub ddpg: DdpgConfig,
}

impl Default for BehavioralConfig {
    fn default() -> Self {
        BehavioralConfig {
            steps: 1_000_000,
            start_steps: None,
            exploration_noise: 0.1,
            eval_every: 5_000,
            eval_episodes: 10,
            ddpg: DdpgConfig::default(),
        }
    }
}

impl BehavioralConfig {
    /// The configuration with `start_steps` resolved for `env`.
    pub fn resolved(&self, env: &str) -> BehavioralConfig {
        let start = self
            .start_steps
            .unwrap_or(if env.starts_with("HalfCheetah") {
                10_000
            } else {
                1_000
            });
        BehavioralConfig {
            start_steps: Some(start),
            ..self.clone()
        }
    }

    fn validate(&self) -> Result<(), GenError> {
        check(
            self.steps >= 1,
            "behavioral.steps",
            self.steps,
            "must be at least 1",
        )?;
        let noise = self.exploration_noise;
        check(
            noise >= 0.0 && noise.is_finite(),
            "behavioral.exploration_noise",
            noise,
            "must be non-negative",
        )?;
        check(
            self.eval_every >= 1,
            "behavioral.eval_every",
            self.eval_every,
            "must be at least 1",
        )?;
        check(
            self.eval_episodes >= 1,
            "behavioral.eval_episodes",
            self.eval_episodes,
            "must be at least 1",
        )?;
        self.ddpg
            .validate()
            .map_err(|e| GenError::Config(e.to_string()))
    }
}

/// How an expert collects a batch (imitation and imperfect demonstrations).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExpertConfig {
    /// The behavioural training of every candidate expert.
    pub behavioral: BehavioralConfig,
    /// Candidate behavioural seeds 0..candidates (15).
    pub candidates: u64,
    /// The best `experts` candidates by final evaluation are the experts (5).
    pub experts: u64,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        ExpertConfig {
            behavioral: BehavioralConfig::default(),
            candidates: 15,
            experts: 5,
        }
    }
}

/// The five batch types of SPEC.md §4, with their paper-scale defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum BatchKind {
    /// Every transition of a DDPG trained with exploration noise 0.5.
    Final {
        /// The behavioural run (its noise defaults to 0.5 here).
        #[serde(default = "final_behavioral")]
        behavioral: BehavioralConfig,
    },
    /// The buffer of a DDPG trained with noise 0.1, with its schedule of
    /// episode ends, which offline agents replay.
    Concurrent {
        /// The behavioural run.
        #[serde(default)]
        behavioral: BehavioralConfig,
    },
    /// Expert k collects noise-free.
    Imitation {
        /// The experts.
        #[serde(default)]
        expert: ExpertConfig,
        /// Transitions collected (1 000 000).
        #[serde(default = "million")]
        transitions: u64,
    },
    /// Expert k collects acting uniformly at random with probability
    /// `random_prob`, otherwise its action plus N(0, noise²), clipped.
    Imperfect {
        /// The experts.
        #[serde(default)]
        expert: ExpertConfig,
        /// Transitions collected (100 000).
        #[serde(default = "hundred_thousand")]
        transitions: u64,
        /// Probability of a uniformly random action (0.3).
        #[serde(default = "point_three")]
        random_prob: f64,
        /// Std of the Gaussian noise on the expert's action, in units of max_action (0.3).
        #[serde(default = "point_three")]
        noise: f64,
    },
    /// Uniformly random actions (§D.3).
    Random {
        /// Transitions collected (5 000).
        #[serde(default = "five_thousand")]
        transitions: u64,
    },
}

fn final_behavioral() -> BehavioralConfig {
    BehavioralConfig {
        exploration_noise: 0.5,
        ..BehavioralConfig::default()
    }
}
fn million() -> u64 {
    1_000_000
}
fn hundred_thousand() -> u64 {
    100_000
}
fn five_thousand() -> u64 {
    5_000
}
fn point_three() -> f64 {
    0.3
}

/// Names of the batch types, as specs write them.
pub const BATCH_KINDS: &[&str] = &["final", "concurrent", "imitation", "imperfect", "random"];

impl BatchKind {
    /// The type's paper-scale defaults, by name.
    pub fn paper(name: &str) -> Option<BatchKind> {
        Some(match name {
            "final" => BatchKind::Final {
                behavioral: final_behavioral(),
            },
            "concurrent" => BatchKind::Concurrent {
                behavioral: BehavioralConfig::default(),
            },
            "imitation" => BatchKind::Imitation {
                expert: ExpertConfig::default(),
                transitions: million(),
            },
            "imperfect" => BatchKind::Imperfect {
                expert: ExpertConfig::default(),
                transitions: hundred_thousand(),
                random_prob: 0.3,
                noise: 0.3,
            },
            "random" => BatchKind::Random {
                transitions: five_thousand(),
            },
            _ => return None,
        })
    }

    /// The type's name.
    pub fn name(&self) -> &'static str {
        match self {
            BatchKind::Final { .. } => "final",
            BatchKind::Concurrent { .. } => "concurrent",
            BatchKind::Imitation { .. } => "imitation",
            BatchKind::Imperfect { .. } => "imperfect",
            BatchKind::Random { .. } => "random",
        }
    }
}

/// One batch: a type on a task for a seed. For final and concurrent batches
/// the seed is the behavioural run's; for imitation and imperfect batches it
/// picks expert k (the k-th best candidate) and seeds its collection; for
/// random batches it seeds the env and the actions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BatchCell {
    /// Task name.
    pub env: String,
    /// Seed k.
    pub seed: u64,
    /// The batch type and its settings.
    pub kind: BatchKind,
}

/// One behavioural training: a DDPG run on a task with a seed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BehavioralCell {
    /// Task name.
    pub env: String,
    /// Seed of the env, the networks and the noise.
    pub seed: u64,
    /// The run's settings (`start_steps` resolved).
    pub config: BehavioralConfig,
}

fn check(ok: bool, key: &str, value: impl std::fmt::Display, reason: &str) -> Result<(), GenError> {
    if ok {
        Ok(())
    } else {
        Err(GenError::Config(format!("{key} = {value}: {reason}")))
    }
}

pub(crate) fn content_hash(
    what: &str,
    env: &str,
    body: &impl Serialize,
) -> Result<String, GenError> {
    let model = mjenv::model_of(env)?.map(|m| m.sha256());
    let canonical = serde_json::json!({
        "format_version": FORMAT_VERSION,
        "what": what,
        "env": env,
        "model_sha256": model,
        "body": body,
    });
    let digest = Sha256::digest(canonical.to_string().as_bytes());
    Ok(digest.iter().map(|b| format!("{b:02x}")).collect())
}

impl BehavioralCell {
    /// A behavioural run with `start_steps` resolved for `env`.
    pub fn new(env: &str, seed: u64, config: &BehavioralConfig) -> Self {
        BehavioralCell {
            env: env.to_string(),
            seed,
            config: config.resolved(env),
        }
    }

    /// Content hash: everything that determines the run, the model file included.
    ///
    /// # Errors
    /// If the env is unknown.
    pub fn hash(&self) -> Result<String, GenError> {
        content_hash("behavioral", &self.env, self)
    }
}

impl BatchCell {
    /// Checks the settings.
    ///
    /// # Errors
    /// [`GenError::Config`] naming the impossible value.
    pub fn validate(&self) -> Result<(), GenError> {
        mjenv::model_of(&self.env)?;
        match &self.kind {
            BatchKind::Final { behavioral } | BatchKind::Concurrent { behavioral } => {
                behavioral.validate()
            }
            BatchKind::Imitation {
                expert,
                transitions,
            } => {
                validate_expert(expert, self.seed)?;
                check(
                    *transitions >= 1,
                    "transitions",
                    transitions,
                    "must be at least 1",
                )
            }
            BatchKind::Imperfect {
                expert,
                transitions,
                random_prob,
                noise,
            } => {
                validate_expert(expert, self.seed)?;
                check(
                    *transitions >= 1,
                    "transitions",
                    transitions,
                    "must be at least 1",
                )?;
                check(
                    (0.0..=1.0).contains(random_prob),
                    "random_prob",
                    random_prob,
                    "must lie in [0, 1]",
                )?;
                check(
                    *noise >= 0.0 && noise.is_finite(),
                    "noise",
                    noise,
                    "must be non-negative",
                )
            }
            BatchKind::Random { transitions } => check(
                *transitions >= 1,
                "transitions",
                transitions,
                "must be at least 1",
            ),
        }
    }

    /// The behavioural trainings this batch needs.
    pub fn behavioral_needs(&self) -> Vec<BehavioralCell> {
        match &self.kind {
            BatchKind::Final { behavioral } | BatchKind::Concurrent { behavioral } => {
                vec![BehavioralCell::new(&self.env, self.seed, behavioral)]
            }
            BatchKind::Imitation { expert, .. } | BatchKind::Imperfect { expert, .. } => (0
                ..expert.candidates)
                .map(|s| BehavioralCell::new(&self.env, s, &expert.behavioral))
                .collect(),
            BatchKind::Random { .. } => Vec::new(),
        }
    }

    /// Content hash of the batch (for final and concurrent batches, that of
    /// the behavioural run whose buffer they are).
    ///
    /// # Errors
    /// If the env is unknown.
    pub fn hash(&self) -> Result<String, GenError> {
        match &self.kind {
            BatchKind::Final { .. } | BatchKind::Concurrent { .. } => {
                self.behavioral_needs()[0].hash()
            }
            _ => {
                let needs: Result<Vec<String>, GenError> = self
                    .behavioral_needs()
                    .iter()
                    .map(BehavioralCell::hash)
                    .collect();
                content_hash(
                    "batch",
                    &self.env,
                    &serde_json::json!({ "cell": self, "behavioral": needs? }),
                )
            }
        }
    }
}

fn validate_expert(expert: &ExpertConfig, seed: u64) -> Result<(), GenError> {
    expert.behavioral.validate()?;
    check(
        expert.experts >= 1,
        "expert.experts",
        expert.experts,
        "must be at least 1",
    )?;
    check(
        expert.candidates >= expert.experts,
        "expert.candidates",
        expert.candidates,
        "must be at least expert.experts",
    )?;
    check(
        seed < expert.experts,
        "seed",
        seed,
        "picks expert k, so it must be below expert.experts",
    )
}
