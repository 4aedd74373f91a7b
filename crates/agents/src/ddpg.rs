//! DDPG as the paper uses it (supplementary §G; Lillicrap et al. 2015): the
//! behavioural agent of every batch and an offline baseline.

use detmath::StandardNormal;
use nn::{Activation, Checkpoint, Matrix, MlpBuilder};
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::agent::{
    Agent, AgentError, AgentRng, Dims, Losses, MiniBatch, Sampler, check_header, config_json,
    load_rng, require, rngs, save_header, save_rng,
};
use crate::bcq::common_checks;
use crate::nets::{HIDDEN, Trained, default_mlp, negative_mean_grad};

const NAME: &str = "DDPG";

/// DDPG's hyperparameters; the defaults are SPEC.md §3's (the original DDPG's).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DdpgConfig {
    /// γ: discount (0.99).
    pub gamma: f64,
    /// τ: Polyak rate of the target networks (0.005).
    pub tau: f64,
    /// Mini-batch size (100).
    pub batch_size: usize,
    /// Adam learning rate of the actor (1e-4).
    pub actor_lr: f64,
    /// Adam learning rate of the critic (1e-3).
    pub critic_lr: f64,
    /// L2 weight decay of the critic (1e-2).
    pub critic_weight_decay: f64,
}

impl Default for DdpgConfig {
    fn default() -> Self {
        DdpgConfig {
            gamma: 0.99,
            tau: 0.005,
            batch_size: 100,
            actor_lr: 1e-4,
            critic_lr: 1e-3,
            critic_weight_decay: 1e-2,
        }
    }
}

impl DdpgConfig {
    /// Checks every value.
    ///
    /// # Errors
    /// [`AgentError::Config`] naming the first impossible value.
    pub fn validate(&self) -> Result<(), AgentError> {
        common_checks(NAME, self.gamma, self.tau, self.batch_size)?;
        for (key, lr) in [("actor_lr", self.actor_lr), ("critic_lr", self.critic_lr)] {
            require(
                lr > 0.0 && lr.is_finite(),
                NAME,
                key,
                lr,
                "must be positive",
            )?;
        }
        let wd = self.critic_weight_decay;
        require(
            wd >= 0.0 && wd.is_finite(),
            NAME,
            "critic_weight_decay",
            wd,
            "must be non-negative",
        )
    }
}

/// DDPG: actor `(s,400) ReLU (400,300) ReLU (300,a) tanh·max`, critic
/// `(s,400) ReLU (400+a,300) ReLU (300,1)` with the action entering at the
/// second layer; both with Polyak targets.
pub struct Ddpg {
    config: DdpgConfig,
    dims: Dims,
    seed: u64,
    actor: Trained,
    critic: Trained,
    rng: AgentRng,
    iterations: u64,
    batch: MiniBatch,
    next_action: Matrix<f32>,
    target: Matrix<f32>,
    policy_action: Matrix<f32>,
    grad: Matrix<f32>,
    actions: Matrix<f32>,
    losses: Vec<(&'static str, f64)>,
}

impl Ddpg {
    /// A freshly initialised DDPG for `dims`, every generator seeded from `seed`.
    ///
    /// # Errors
    /// If the configuration is invalid.
    pub fn new(config: DdpgConfig, dims: Dims, seed: u64) -> Result<Self, AgentError> {
        config.validate()?;
        let (mut init, rng, _) = rngs(seed);
        let (s, a) = (dims.state_dim, dims.action_dim);
        let head = Activation::ScaledTanh(dims.max_action);
        let actor = default_mlp(NAME, &[(s, false)], a, head, &mut init)?;
        let critic = MlpBuilder::new()
            .input_no_grad(s)
            .layer(HIDDEN[0], Activation::Relu)
            .input(a)
            .layer(HIDDEN[1], Activation::Relu)
            .layer(1, Activation::Identity)
            .build(&mut init)
            .map_err(|source| AgentError::Architecture {
                agent: NAME,
                source,
            })?;
        Ok(Ddpg {
            actor: Trained::new(actor, config.actor_lr, 0.0, true),
            critic: Trained::new(critic, config.critic_lr, config.critic_weight_decay, true),
            config,
            dims,
            seed,
            rng,
            iterations: 0,
            batch: MiniBatch::default(),
            next_action: Matrix::zeros(0, 0),
            target: Matrix::zeros(0, 0),
            policy_action: Matrix::zeros(0, 0),
            grad: Matrix::zeros(0, 0),
            actions: Matrix::zeros(0, 0),
            losses: Vec::with_capacity(2),
        })
    }

    /// Actions with exploration noise, as the behavioural agent collects data:
    /// `clip(π(s) + N(0, (noise·max_action)²), ±max_action)`, the noise drawn from `rng`.
    pub fn act_explore(
        &mut self,
        obs: &Matrix<f32>,
        noise: f64,
        rng: &mut AgentRng,
    ) -> &Matrix<f32> {
        let max = self.dims.max_action;
        let scale = noise * max;
        self.act(obs);
        for a in self.actions.as_mut_slice() {
            let n: f64 = rng.sample(StandardNormal);
            *a = (f64::from(*a) + scale * n).clamp(-max, max) as f32;
        }
        &self.actions
    }
}

impl Agent for Ddpg {
    fn name(&self) -> &'static str {
        NAME
    }

    fn iterations(&self) -> u64 {
        self.iterations
    }

    fn train(&mut self, sampler: &dyn Sampler) -> &Losses {
        sampler.sample(self.config.batch_size, &mut self.rng, &mut self.batch);
        let b = &self.batch;

        // Critic: y = r + not_done · γ · Q'(s', π'(s')) (eq. 12), MSE.
        let next = self.actor.target().forward(&[&b.next_state]);
        self.next_action.copy_from(next);
        let q_next = self
            .critic
            .target()
            .forward(&[&b.next_state, &self.next_action]);
        let gamma = self.config.gamma as f32;
        self.target.resize(b.len(), 1);
        for i in 0..b.len() {
            let y = b.reward.get(i, 0) + b.not_done.get(i, 0) * gamma * q_next.get(i, 0);
            self.target.set(i, 0, y);
        }
        let q = self.critic.net.forward(&[&b.state, &b.action]);
        let critic_loss = nn::loss::mse_grad(q, &self.target, &mut self.grad);
        self.critic.learn(&self.grad);

        // Actor: maximise Q(s, π(s)) (deterministic policy gradient).
        let pi = self.actor.net.forward(&[&b.state]);
        self.policy_action.copy_from(pi);
        let q = self.critic.net.forward(&[&b.state, &self.policy_action]);
        let actor_loss = negative_mean_grad(q, &mut self.grad);
        let dq_da = &self.critic.net.backward_inputs(&self.grad)[1];
        self.actor.learn(dq_da);

        let tau = self.config.tau;
        self.actor.soft_update(tau);
        self.critic.soft_update(tau);
        self.iterations += 1;
        self.losses.clear();
        self.losses
            .extend([("critic", critic_loss), ("actor", actor_loss)]);
        &self.losses
    }

    fn act(&mut self, obs: &Matrix<f32>) -> &Matrix<f32> {
        let pi = self.actor.net.forward(&[obs]);
        self.actions.copy_from(pi);
        &self.actions
    }

    fn value(&mut self, state: &Matrix<f32>, action: &Matrix<f32>) -> Option<&Matrix<f32>> {
        Some(self.critic.net.forward(&[state, action]))
    }

    fn flops_per_iteration(&self) -> f64 {
        let b = self.config.batch_size;
        let (actor, critic) = (&self.actor.net, &self.critic.net);
        // Target: π' and Q' forward; critic forward and backward; actor step:
        // π forward and backward, Q forward and backward to its input.
        actor.forward_flops(b)
            + critic.forward_flops(b)
            + critic.forward_flops(b)
            + critic.backward_params_flops(b)
            + actor.forward_flops(b)
            + actor.backward_flops(b)
            + critic.forward_flops(b)
            + critic.backward_inputs_flops(b)
    }

    fn reference_flops_per_iteration(&self) -> Option<f64> {
        let b = self.config.batch_size;
        let (actor, critic) = (&self.actor.net, &self.critic.net);
        // `DDPG.py`'s `train`: the target; the critic step (its input
        // gradients over `[h, a]` whole); the actor step, which also takes
        // the critic's weight gradients.
        Some(
            actor.forward_flops(b)
                + critic.forward_flops(b)
                + critic.forward_flops(b)
                + critic.autograd_backward_flops(b, false)
                + actor.forward_flops(b)
                + critic.forward_flops(b)
                + critic.autograd_backward_flops(b, false)
                + actor.autograd_backward_flops(b, false),
        )
    }

    fn checkpoint(&self) -> Checkpoint {
        let mut ckpt = Checkpoint::new();
        save_header(&mut ckpt, self);
        self.actor.save(&mut ckpt, "actor");
        self.critic.save(&mut ckpt, "critic");
        save_rng(&mut ckpt, "rng", &self.rng);
        ckpt
    }

    fn restore(&mut self, ckpt: &Checkpoint) -> Result<(), AgentError> {
        let iterations = check_header(ckpt, self)?;
        let rng = load_rng(ckpt, "rng")?;
        self.actor.load(ckpt, "actor")?;
        self.critic.load(ckpt, "critic")?;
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
    use rand::SeedableRng;

    #[test]
    fn critic_converges_to_the_reward_on_a_one_step_bandit() {
        // One state, terminal after one step: Q(s, a) must become r(a) = 1 − (a − 0.4)².
        let dims = Dims {
            state_dim: 2,
            action_dim: 1,
            max_action: 1.0,
        };
        let reward = |a: f32| 1.0 - (a - 0.4) * (a - 0.4);
        let mut data = Transitions::new(2, 1);
        let s = [0.3, -0.2];
        for i in 0..201 {
            let a = -1.0 + i as f32 / 100.0;
            data.push(&s, &[a], reward(a), &s, false);
        }
        let config = DdpgConfig {
            critic_weight_decay: 0.0,
            ..DdpgConfig::default()
        };
        let mut ddpg = Ddpg::new(config, dims, 0).unwrap();
        for _ in 0..3000 {
            ddpg.train(&data);
        }
        let grid: Vec<f32> = (0..9).map(|i| -0.8 + 0.2 * i as f32).collect();
        let states = Matrix::from_fn(grid.len(), 2, |_, j| s[j]);
        let actions = Matrix::from_vec(grid.len(), 1, grid.clone()).unwrap();
        let q = ddpg.value(&states, &actions).unwrap().clone();
        for (i, &a) in grid.iter().enumerate() {
            assert!(
                (q.get(i, 0) - reward(a)).abs() < 0.05,
                "Q(s, {a}) = {} vs r = {}",
                q.get(i, 0),
                reward(a)
            );
        }
        // The actor climbs the critic towards argmax r = 0.4.
        let pi = ddpg.act(&Matrix::from_fn(1, 2, |_, j| s[j])).get(0, 0);
        assert!((pi - 0.4).abs() < 0.1, "π(s) = {pi}");
    }

    #[test]
    fn exploration_noise_is_clipped_and_seeded() {
        let mut ddpg = Ddpg::new(DdpgConfig::default(), DIMS, 0).unwrap();
        let obs = Matrix::from_fn(500, DIMS.state_dim, |i, j| ((i + j) % 7) as f32 * 0.1);
        let clean = ddpg.act(&obs).clone();
        let mut rng = AgentRng::seed_from_u64(1);
        let noisy = ddpg.act_explore(&obs, 0.5, &mut rng).clone();
        let mut rng2 = AgentRng::seed_from_u64(1);
        assert_eq!(
            ddpg.act_explore(&obs, 0.5, &mut rng2).as_slice(),
            noisy.as_slice()
        );
        let diffs: Vec<f32> = noisy
            .as_slice()
            .iter()
            .zip(clean.as_slice())
            .map(|(n, c)| n - c)
            .collect();
        assert!(noisy.as_slice().iter().all(|a| a.abs() <= 1.0));
        let sd = (diffs.iter().map(|d| d * d).sum::<f32>() / diffs.len() as f32).sqrt();
        assert!(
            sd > 0.3 && sd < 0.5,
            "noise scale {sd} for N(0, 0.5) clipped"
        );
    }

    #[test]
    fn deterministic_and_resumable() {
        let other = crate::Bcq::new(
            crate::BcqConfig {
                vae_hidden: 16,
                ..Default::default()
            },
            DIMS,
            0,
        )
        .unwrap();
        testutil::check_determinism_and_checkpoints(
            |seed| Box::new(Ddpg::new(DdpgConfig::default(), DIMS, seed).unwrap()),
            &other,
        );
    }

    #[test]
    fn defaults_are_the_papers() {
        let c = DdpgConfig::default();
        assert_eq!(
            (c.actor_lr, c.critic_lr, c.critic_weight_decay),
            (1e-4, 1e-3, 1e-2)
        );
        assert_eq!((c.gamma, c.tau, c.batch_size), (0.99, 0.005, 100));
        let e = Ddpg::new(DdpgConfig { actor_lr: 0.0, ..c }, DIMS, 0)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("actor_lr"), "{e}");
    }
}
