//! Behavioural cloning (BC, supplementary §G): an actor regressed on the
//! batch's actions.

use nn::{Activation, Checkpoint, Matrix};
use serde::{Deserialize, Serialize};

use crate::agent::{
    Agent, AgentError, AgentRng, Dims, Losses, MiniBatch, Sampler, check_batch_size, check_header,
    config_json, load_rng, rngs, save_header, save_rng,
};
use crate::nets::{HIDDEN, Trained, check_hidden, check_lr, mlp};

const NAME: &str = "BC";

/// BC's hyperparameters; the defaults are SPEC.md §2–3's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BcConfig {
    /// Mini-batch size (100).
    pub batch_size: usize,
    /// Adam learning rate of the actor (1e-3).
    pub lr: f64,
    /// Hidden widths of the actor (`[400, 300]`, the default architecture).
    pub hidden: Vec<usize>,
}

impl Default for BcConfig {
    fn default() -> Self {
        BcConfig {
            batch_size: 100,
            lr: 1e-3,
            hidden: HIDDEN.to_vec(),
        }
    }
}

impl BcConfig {
    /// Checks every value.
    ///
    /// # Errors
    /// [`AgentError::Config`] naming the first impossible value.
    pub fn validate(&self) -> Result<(), AgentError> {
        check_batch_size(NAME, self.batch_size)?;
        check_lr(NAME, "lr", self.lr)?;
        check_hidden(NAME, &self.hidden)
    }
}

/// BC: the default actor `s ↦ max_action · tanh(·)`, trained by MSE to the
/// batch's actions.
pub struct Bc {
    config: BcConfig,
    dims: Dims,
    seed: u64,
    actor: Trained,
    rng: AgentRng,
    iterations: u64,
    batch: MiniBatch,
    grad: Matrix<f32>,
    losses: Vec<(&'static str, f64)>,
}

impl Bc {
    /// A freshly initialised BC actor for `dims`, seeded from `seed`.
    ///
    /// # Errors
    /// If the configuration is invalid.
    pub fn new(config: BcConfig, dims: Dims, seed: u64) -> Result<Self, AgentError> {
        config.validate()?;
        let (mut init, rng, _) = rngs(seed);
        let head = Activation::ScaledTanh(dims.max_action);
        let actor = mlp(
            NAME,
            &[(dims.state_dim, false)],
            &config.hidden,
            dims.action_dim,
            head,
            &mut init,
        )?;
        Ok(Bc {
            actor: Trained::new(actor, config.lr, 0.0, false),
            config,
            dims,
            seed,
            rng,
            iterations: 0,
            batch: MiniBatch::default(),
            grad: Matrix::default(),
            losses: Vec::with_capacity(1),
        })
    }

    /// The configuration.
    pub fn bc_config(&self) -> &BcConfig {
        &self.config
    }
}

impl Agent for Bc {
    fn name(&self) -> &'static str {
        NAME
    }

    fn iterations(&self) -> u64 {
        self.iterations
    }

    fn train(&mut self, sampler: &dyn Sampler) -> &Losses {
        sampler.sample(self.config.batch_size, &mut self.rng, &mut self.batch);
        // MSE(π(s), a), averaged over batch and action dimensions.
        let pi = self.actor.net.forward(&[&self.batch.state]);
        let loss = nn::loss::mse_grad(pi, &self.batch.action, &mut self.grad);
        self.actor.learn(&self.grad);
        self.iterations += 1;
        self.losses.clear();
        self.losses.push(("bc", loss));
        &self.losses
    }

    fn act(&mut self, obs: &Matrix<f32>) -> &Matrix<f32> {
        self.actor.net.forward(&[obs])
    }

    fn value(&mut self, _state: &Matrix<f32>, _action: &Matrix<f32>) -> Option<&Matrix<f32>> {
        None
    }

    fn flops_per_iteration(&self) -> f64 {
        let b = self.config.batch_size;
        self.actor.net.forward_flops(b) + self.actor.net.backward_flops(b)
    }

    fn checkpoint(&self) -> Checkpoint {
        let mut ckpt = Checkpoint::new();
        save_header(&mut ckpt, self);
        self.actor.save(&mut ckpt, "actor");
        save_rng(&mut ckpt, "rng", &self.rng);
        ckpt
    }

    fn restore(&mut self, ckpt: &Checkpoint) -> Result<(), AgentError> {
        let iterations = check_header(ckpt, self)?;
        let rng = load_rng(ckpt, "rng")?;
        self.actor.load(ckpt, "actor")?;
        (self.rng, self.iterations) = (rng, iterations);
        Ok(())
    }

    fn config(&self) -> serde_json::Value {
        config_json(NAME, self.seed, self.dims, &self.config)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::Transitions;
    use crate::testutil::{self, DIMS};
    use rand::{RngExt, SeedableRng};

    /// The task of the linear policy.
    const LINEAR: Dims = Dims {
        state_dim: 3,
        action_dim: 2,
        max_action: 1.0,
    };

    /// The linear policy to recover, well inside tanh's range on states in ±1.
    const W: [[f32; 3]; 2] = [[0.3, -0.2, 0.1], [-0.1, 0.25, 0.3]];

    fn linear(s: &[f32]) -> Vec<f32> {
        W.iter()
            .map(|w| {
                w.iter()
                    .zip(s)
                    .map(|(w, x)| w * x)
                    .sum::<f32>()
                    .clamp(-1.0, 1.0)
            })
            .collect()
    }

    #[test]
    fn recovers_a_linear_policy() {
        let mut rng = AgentRng::seed_from_u64(5);
        let state = |rng: &mut AgentRng| -> Vec<f32> {
            (0..3).map(|_| rng.random_range(-1.0f32..1.0)).collect()
        };
        let mut data = Transitions::new(3, 2);
        for _ in 0..2000 {
            let s = state(&mut rng);
            data.push(&s, &linear(&s), 0.0, &s, true);
        }
        let held_out: Vec<Vec<f32>> = (0..200).map(|_| state(&mut rng)).collect();
        let obs = Matrix::from_fn(200, 3, |i, j| held_out[i][j]);
        let mse = |agent: &mut Bc| {
            let pi = agent.act(&obs);
            let sq: f32 = (0..200)
                .flat_map(|i| linear(&held_out[i]).into_iter().zip(pi.row(i).to_vec()))
                .map(|(a, p)| (a - p) * (a - p))
                .sum();
            sq / 400.0
        };
        let config = BcConfig {
            hidden: vec![64, 64],
            ..BcConfig::default()
        };
        let mut agent = Bc::new(config, LINEAR, 1).unwrap();
        let before = mse(&mut agent);
        for _ in 0..2000 {
            agent.train(&data);
        }
        let after = mse(&mut agent);
        assert!(before > 1e-2, "the untrained actor already fits: {before}");
        assert!(after < 1e-3, "held-out MSE {after} (untrained {before})");
        assert!(agent.value(&obs, &obs).is_none());
    }

    #[test]
    fn reproducible_and_resumable() {
        let small = || BcConfig {
            hidden: vec![16, 12],
            ..BcConfig::default()
        };
        let other = crate::Dqn::new(
            crate::DqnConfig {
                hidden: vec![8],
                ..Default::default()
            },
            DIMS,
            0,
        )
        .unwrap();
        testutil::check_determinism_and_checkpoints(
            |seed| Box::new(Bc::new(small(), DIMS, seed).unwrap()),
            &other,
        );
        let slower = Bc::new(
            BcConfig {
                lr: 1e-4,
                ..small()
            },
            DIMS,
            0,
        )
        .unwrap();
        let err = Bc::new(small(), DIMS, 0)
            .unwrap()
            .restore(&slower.checkpoint())
            .unwrap_err();
        assert!(matches!(err, AgentError::Mismatch(_)), "{err}");
    }

    #[test]
    fn defaults_are_the_papers() {
        let c = BcConfig::default();
        assert_eq!(
            (c.batch_size, c.lr, c.hidden.clone()),
            (100, 1e-3, vec![400, 300])
        );
        const HOPPER: Dims = Dims {
            state_dim: 11,
            action_dim: 3,
            max_action: 1.0,
        };
        let bc = Bc::new(c, HOPPER, 0).unwrap();
        assert_eq!(
            bc.actor
                .net
                .layers()
                .iter()
                .map(|l| (l.in_features(), l.out_features()))
                .collect::<Vec<_>>(),
            vec![(11, 400), (400, 300), (300, 3)]
        );
        assert_eq!(bc.actor.net.activations()[2], Activation::ScaledTanh(1.0));
    }

    #[test]
    fn invalid_configs_are_rejected() {
        for bad in [
            BcConfig {
                batch_size: 0,
                ..BcConfig::default()
            },
            BcConfig {
                lr: f64::NAN,
                ..BcConfig::default()
            },
            BcConfig {
                hidden: vec![0],
                ..BcConfig::default()
            },
        ] {
            assert!(matches!(
                Bc::new(bad, DIMS, 0),
                Err(AgentError::Config { .. })
            ));
        }
    }
}
