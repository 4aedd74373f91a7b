//! Implicit Q-Learning (IQL; Kostrikov, Nair & Levine, "Offline
//! Reinforcement Learning with Implicit Q-Learning", ICLR 2022): a value
//! V(s) fitted by expectile regression to the target critics' Q(s, a) on
//! the batch's own actions (eq. 5), critics regressed on `r + γV(s')`
//! (eq. 6), and a policy extracted by advantage-weighted regression
//! (eq. 7). No action outside the batch is ever evaluated. The defaults and
//! the order of the three updates are the authors' code
//! (`ikostrikov/implicit_q_learning`, `learner.py`, `configs/mujoco_config.py`).
//!
//! The authors scale D4RL locomotion rewards by c = 1000 / (max − min
//! trajectory return) (`train_offline.py`, `normalize`), so their β = 3
//! weighs advantages in those units. batchrl applies c where it matters,
//! in eq. 7's weights `exp(β·c·(Q − V))`, and keeps the rewards, Q and V
//! in the batch's own units, so that the value estimate stays comparable
//! with the Monte Carlo true values the paper's protocol logs
//! ([`IqlConfig::normalize_rewards`]).

use nn::{Activation, Adam, AdamConfig, Checkpoint, Matrix};
use serde::{Deserialize, Serialize};

use crate::agent::{
    Agent, AgentError, AgentRng, Dims, Losses, MiniBatch, Sampler, check_header, config_json,
    load_rng, require, rngs, save_header, save_rng,
};
use crate::bcq::common_checks;
use crate::nets::{ParamVector, Trained, check_hidden, check_lr, mlp, twin_min};
use crate::return_range::ReturnRange;

const NAME: &str = "IQL";

/// log σ of the Gaussian policy is clipped to [−5, 2] (the authors'
/// `NormalTanhPolicy(log_std_min=-5.0)` and its default `log_std_max`).
pub const IQL_LOG_STD_MIN: f32 = -5.0;
/// See [`IQL_LOG_STD_MIN`].
pub const IQL_LOG_STD_MAX: f32 = 2.0;

/// How the policy of eq. 7 is parameterised.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum IqlPolicy {
    /// N(μ(s), diag (mσ)²) with a state-independent, learnt log σ, σ in
    /// units of the action bound m (the authors', whose actions lie in
    /// [−1, 1]); it acts with μ(s). The loss is `−mean w·log π(a|s)`.
    Gaussian,
    /// π(s) alone, the loss `mean w·‖π(s) − a‖²` (CORL's
    /// `DeterministicPolicy`).
    Deterministic,
}

/// IQL's hyperparameters; the defaults are the paper's for MuJoCo
/// locomotion (Appendix B, Table 3) and the authors' `mujoco_config.py`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IqlConfig {
    /// τ of the expectile loss L₂^τ of V (eq. 5; 0.7 for locomotion).
    pub expectile: f64,
    /// β, the inverse temperature of the advantage weights `exp(β(Q − V))` (3.0).
    pub beta: f64,
    /// The weights are clipped at this value (100, the authors' code).
    pub max_weight: f64,
    /// Whether β weighs advantages in the units of the authors' D4RL
    /// locomotion rewards, `r · c` with c = 1000 / (max − min trajectory
    /// return) over the batch (`train_offline.py`, `normalize`; on a
    /// concurrent batch, over what the buffer holds so far): the weights
    /// are then `exp(β·c·(Q − V))`, what the authors' scaled rewards make
    /// them once Q and V have converged (the fixed points scale with the
    /// rewards; the way there differs), while the rewards, Q and V keep the
    /// batch's units (true, as the paper's locomotion runs). The authors'
    /// formula counts the batch's unfinished last trajectory, so a batch
    /// whose whole episodes all return alike gets its c from that one.
    /// The authors scale only their locomotion tasks (HalfCheetah, Hopper,
    /// Walker2d); batchrl scales every task by default, so that β = 3 keeps
    /// the meaning it was tuned with whatever a task's reward scale.
    /// False: `exp(β·(Q − V))` on the raw rewards, the authors' choice for
    /// their other tasks.
    pub normalize_rewards: bool,
    /// The policy's parameterisation (Gaussian, as the authors').
    pub policy: IqlPolicy,
    /// T: the actor's learning rate follows `lr·½(1 + cos(π·t/T))` over
    /// its first T steps, then 0 (the authors' `optax.cosine_decay_schedule`
    /// over their whole run). Unset (the default), T is the run's number of
    /// iterations, which batchrl's runner fills in
    /// ([`AgentConfig::for_run`](crate::AgentConfig::for_run)); 0, or unset
    /// outside a run, keeps the rate constant.
    pub actor_lr_decay_steps: Option<u64>,
    /// γ: discount (0.99).
    pub gamma: f64,
    /// τ: Polyak rate of the target critics (0.005).
    pub tau: f64,
    /// Mini-batch size (256).
    pub batch_size: usize,
    /// Adam learning rate of the actor (3e-4).
    pub actor_lr: f64,
    /// Adam learning rate of both critics (3e-4).
    pub critic_lr: f64,
    /// Adam learning rate of V (3e-4).
    pub value_lr: f64,
    /// Hidden widths of the actor, each critic and V (`[256, 256]`).
    pub hidden: Vec<usize>,
}

impl Default for IqlConfig {
    fn default() -> Self {
        IqlConfig {
            expectile: 0.7,
            beta: 3.0,
            max_weight: 100.0,
            normalize_rewards: true,
            policy: IqlPolicy::Gaussian,
            actor_lr_decay_steps: None,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 256,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            value_lr: 3e-4,
            hidden: vec![256, 256],
        }
    }
}

impl IqlConfig {
    /// Checks every value.
    ///
    /// # Errors
    /// [`AgentError::Config`] naming the first impossible value.
    pub fn validate(&self) -> Result<(), AgentError> {
        require(
            self.expectile > 0.0 && self.expectile < 1.0,
            NAME,
            "expectile",
            self.expectile,
            "must lie in (0, 1)",
        )?;
        require(
            self.beta >= 0.0 && self.beta.is_finite(),
            NAME,
            "beta",
            self.beta,
            "must be non-negative",
        )?;
        require(
            self.max_weight > 0.0 && self.max_weight.is_finite(),
            NAME,
            "max_weight",
            self.max_weight,
            "must be positive",
        )?;
        common_checks(NAME, self.gamma, self.tau, self.batch_size)?;
        check_lr(NAME, "actor_lr", self.actor_lr)?;
        check_lr(NAME, "critic_lr", self.critic_lr)?;
        check_lr(NAME, "value_lr", self.value_lr)?;
        check_hidden(NAME, &self.hidden)
    }

    /// The actor's learning rate at its step `t` (0-based).
    fn actor_lr_at(&self, t: u64) -> f64 {
        let total = self.actor_lr_decay_steps.unwrap_or(0);
        if total == 0 {
            return self.actor_lr;
        }
        let progress = t.min(total) as f64 / total as f64;
        self.actor_lr * 0.5 * (1.0 + libm::cos(std::f64::consts::PI * progress))
    }
}

/// The expectile loss of eq. 5 averaged over `diff = Q − V`:
/// `mean |τ − 1(diff < 0)|·diff²`; writes its gradient with respect to V
/// (`−2·weight·diff / n`) into `grad_v`.
pub(crate) fn expectile_loss(diff: &[f64], tau: f64, grad_v: &mut Matrix<f32>) -> f64 {
    let n = diff.len() as f64;
    grad_v.resize(diff.len(), 1);
    let mut loss = 0.0;
    for (g, &d) in grad_v.as_mut_slice().iter_mut().zip(diff) {
        // The authors' `jnp.where(diff > 0, expectile, 1 - expectile)`.
        let weight = if d > 0.0 { tau } else { 1.0 - tau };
        loss += weight * d * d;
        *g = (-2.0 * weight * d / n) as f32;
    }
    loss / n
}

/// IQL: V(s), twin critics Q₁, Q₂ on `[s, a]` with Polyak targets, and an
/// actor `s ↦ max_action·tanh(·)` (the Gaussian's mean).
pub struct Iql {
    config: IqlConfig,
    dims: Dims,
    seed: u64,
    actor: Trained,
    log_std: ParamVector,
    log_std_opt: Adam<f32>,
    critic1: Trained,
    critic2: Trained,
    value: Trained,
    returns: ReturnRange,
    rng: AgentRng,
    iterations: u64,
    batch: MiniBatch,
    q: Vec<f64>,
    diff: Vec<f64>,
    weight: Vec<f64>,
    q1: Matrix<f32>,
    target: Matrix<f32>,
    grad: Matrix<f32>,
    losses: Vec<(&'static str, f64)>,
}

impl Iql {
    /// A freshly initialised IQL for `dims`, every generator seeded from `seed`.
    ///
    /// # Errors
    /// If the configuration is invalid.
    pub fn new(config: IqlConfig, dims: Dims, seed: u64) -> Result<Self, AgentError> {
        config.validate()?;
        let (mut init, rng, _) = rngs(seed);
        let (s, a, hidden) = (dims.state_dim, dims.action_dim, &config.hidden);
        let head = Activation::ScaledTanh(dims.max_action);
        let actor = mlp(NAME, &[(s, false)], hidden, a, head, &mut init)?;
        let mut critic = || {
            let inputs = [(s, false), (a, false)];
            mlp(NAME, &inputs, hidden, 1, Activation::Identity, &mut init)
        };
        let (critic1, critic2) = (critic()?, critic()?);
        let value = mlp(
            NAME,
            &[(s, false)],
            hidden,
            1,
            Activation::Identity,
            &mut init,
        )?;
        // The authors' `self.param('log_stds', nn.initializers.zeros, ...)`.
        let log_std = ParamVector::new("log_std", a, 0.0);
        Ok(Iql {
            log_std_opt: Adam::new(&log_std, AdamConfig::with_lr(config.actor_lr)),
            log_std,
            actor: Trained::new(actor, config.actor_lr, 0.0, false),
            critic1: Trained::new(critic1, config.critic_lr, 0.0, true),
            critic2: Trained::new(critic2, config.critic_lr, 0.0, true),
            value: Trained::new(value, config.value_lr, 0.0, false),
            returns: ReturnRange::default(),
            config,
            dims,
            seed,
            rng,
            iterations: 0,
            batch: MiniBatch::default(),
            q: Vec::new(),
            diff: Vec::new(),
            weight: Vec::new(),
            q1: Matrix::default(),
            target: Matrix::default(),
            grad: Matrix::default(),
            losses: Vec::with_capacity(3),
        })
    }

    /// `min(Q'₁, Q'₂)(s, a)` of the target critics on the batch's pairs, into `self.q`.
    fn target_q(&mut self) {
        let b = &self.batch;
        let q1 = self.critic1.target().forward(&[&b.state, &b.action]);
        self.q1.copy_from(q1);
        let q2 = self.critic2.target().forward(&[&b.state, &b.action]);
        self.q.clear();
        let pairs = self.q1.as_slice().iter().zip(q2.as_slice());
        self.q.extend(pairs.map(|(&a, &b)| f64::from(a.min(b))));
    }

    /// Eq. 5: one step of V on `L₂^τ(Q̂(s, a) − V(s))`; returns the loss.
    fn value_step(&mut self) -> f64 {
        let v = self.value.net.forward(&[&self.batch.state]);
        self.diff.clear();
        let pairs = self.q.iter().zip(v.as_slice());
        self.diff.extend(pairs.map(|(&q, &v)| q - f64::from(v)));
        let loss = expectile_loss(&self.diff, self.config.expectile, &mut self.grad);
        self.value.learn(&self.grad);
        loss
    }

    /// Eq. 7: one step of advantage-weighted regression with the weights
    /// `min(exp(β·c·(Q̂(s, a) − V(s))), max_weight)` from the V just
    /// updated, c the reward scale (1 unless normalised); returns the loss.
    fn actor_step(&mut self) -> f64 {
        let v = self.value.net.forward(&[&self.batch.state]);
        self.weight.clear();
        let scale = if self.config.normalize_rewards {
            self.returns.scale()
        } else {
            1.0
        };
        let (beta, max_weight) = (self.config.beta * scale, self.config.max_weight);
        let pairs = self.q.iter().zip(v.as_slice());
        self.weight
            .extend(pairs.map(|(&q, &v)| libm::exp(beta * (q - f64::from(v))).min(max_weight)));
        let lr = self.config.actor_lr_at(self.actor.opt.steps());
        self.actor.opt.set_lr(lr);
        let mu = self.actor.net.forward(&[&self.batch.state]);
        let a = &self.batch.action;
        let (n, dim) = (mu.rows(), mu.cols());
        self.grad.resize(n, dim);
        let loss = match self.config.policy {
            IqlPolicy::Gaussian => {
                let log_std: Vec<f64> = self
                    .log_std
                    .value
                    .iter()
                    .map(|&l| f64::from(l.clamp(IQL_LOG_STD_MIN, IQL_LOG_STD_MAX)))
                    .collect();
                let mut grad_log_std = vec![0.0f64; dim];
                let mut loss = 0.0;
                // σ is in units of the action bound (the authors' actions
                // lie in [−1, 1]): the density of a is N(a; μ, (mσ)²).
                let m = self.dims.max_action;
                let log_norm = 0.5 * libm::log(2.0 * std::f64::consts::PI) + libm::log(m);
                for i in 0..n {
                    let w = self.weight[i] / n as f64;
                    for j in 0..dim {
                        let sigma = libm::exp(log_std[j]) * m;
                        let z = (f64::from(a.get(i, j)) - f64::from(mu.get(i, j))) / sigma;
                        // −w·log N(a; μ, (mσ)²) and its gradients.
                        loss += w * (0.5 * z * z + log_std[j] + log_norm);
                        self.grad.set(i, j, (-w * z / sigma) as f32);
                        grad_log_std[j] += w * (1.0 - z * z);
                    }
                }
                for (j, (g, &l)) in self
                    .log_std
                    .grad
                    .iter_mut()
                    .zip(&self.log_std.value)
                    .enumerate()
                {
                    let inside = (IQL_LOG_STD_MIN..=IQL_LOG_STD_MAX).contains(&l);
                    *g = if inside { grad_log_std[j] as f32 } else { 0.0 };
                }
                self.log_std_opt.set_lr(lr);
                self.log_std_opt.step(&mut self.log_std);
                loss
            }
            IqlPolicy::Deterministic => {
                let mut loss = 0.0;
                for i in 0..n {
                    let w = self.weight[i] / n as f64;
                    for j in 0..dim {
                        let d = f64::from(mu.get(i, j)) - f64::from(a.get(i, j));
                        loss += w * d * d;
                        self.grad.set(i, j, (2.0 * w * d) as f32);
                    }
                }
                loss
            }
        };
        self.actor.learn(&self.grad);
        loss
    }

    /// Eq. 6: both critics regress on `r + not_done·γ·V(s')` with the V
    /// just updated; returns the sum of their losses.
    fn critic_step(&mut self) -> f64 {
        let b = &self.batch;
        let next_v = self.value.net.forward(&[&b.next_state]);
        let gamma = self.config.gamma as f32;
        self.target.resize(b.len(), 1);
        for i in 0..b.len() {
            let y = b.reward.get(i, 0) + b.not_done.get(i, 0) * gamma * next_v.get(i, 0);
            self.target.set(i, 0, y);
        }
        let mut loss = 0.0;
        for critic in [&mut self.critic1, &mut self.critic2] {
            let q = critic.net.forward(&[&b.state, &b.action]);
            loss += nn::loss::mse_grad(q, &self.target, &mut self.grad);
            critic.learn(&self.grad);
        }
        loss
    }
}

impl Agent for Iql {
    fn name(&self) -> &'static str {
        NAME
    }

    fn iterations(&self) -> u64 {
        self.iterations
    }

    fn train(&mut self, sampler: &dyn Sampler) -> &Losses {
        if self.config.normalize_rewards {
            self.returns.update(sampler);
        }
        sampler.sample(self.config.batch_size, &mut self.rng, &mut self.batch);
        // The authors' order: V from the target critics, then the actor and
        // the critics from the new V, then the critics' targets.
        self.target_q();
        let value_loss = self.value_step();
        let actor_loss = self.actor_step();
        let critic_loss = self.critic_step();
        let tau = self.config.tau;
        self.critic1.soft_update(tau);
        self.critic2.soft_update(tau);
        self.iterations += 1;
        self.losses.clear();
        self.losses.extend([
            ("value", value_loss),
            ("actor", actor_loss),
            ("critic", critic_loss),
        ]);
        &self.losses
    }

    fn act(&mut self, obs: &Matrix<f32>) -> &Matrix<f32> {
        // The authors act with the mean (`temperature=0.0`).
        self.actor.net.forward(&[obs])
    }

    /// min(Q₁, Q₂)(s, a) of the online critics (not V).
    fn value(&mut self, state: &Matrix<f32>, action: &Matrix<f32>) -> Option<&Matrix<f32>> {
        let (c1, c2) = (&mut self.critic1.net, &mut self.critic2.net);
        Some(twin_min(c1, c2, state, action, &mut self.q1))
    }

    fn flops_per_iteration(&self) -> f64 {
        let b = self.config.batch_size;
        let (actor, critic, value) = (&self.actor.net, &self.critic1.net, &self.value.net);
        // Both target critics forward; V forward and backward; V forward,
        // the actor forward and backward; V on s' forward, both critics
        // forward and backward.
        2.0 * critic.forward_flops(b)
            + value.forward_flops(b)
            + value.backward_params_flops(b)
            + value.forward_flops(b)
            + actor.forward_flops(b)
            + actor.backward_params_flops(b)
            + value.forward_flops(b)
            + 2.0 * (critic.forward_flops(b) + critic.backward_params_flops(b))
    }

    fn checkpoint(&self) -> Checkpoint {
        let mut ckpt = Checkpoint::new();
        save_header(&mut ckpt, self);
        self.actor.save(&mut ckpt, "actor");
        ckpt.insert_params("log_std", &self.log_std);
        ckpt.insert_adam("log_std.adam", &self.log_std_opt, &self.log_std);
        self.critic1.save(&mut ckpt, "critic1");
        self.critic2.save(&mut ckpt, "critic2");
        self.value.save(&mut ckpt, "value");
        save_rng(&mut ckpt, "rng", &self.rng);
        ckpt
    }

    fn restore(&mut self, ckpt: &Checkpoint) -> Result<(), AgentError> {
        let iterations = check_header(ckpt, self)?;
        let rng = load_rng(ckpt, "rng")?;
        self.actor.load(ckpt, "actor")?;
        ckpt.restore_params("log_std", &mut self.log_std)?;
        ckpt.restore_adam("log_std.adam", &mut self.log_std_opt, &self.log_std)?;
        self.critic1.load(ckpt, "critic1")?;
        self.critic2.load(ckpt, "critic2")?;
        self.value.load(ckpt, "value")?;
        // Recounted from the sampler at the next step: the same bits.
        self.returns = ReturnRange::default();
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
    use crate::testutil::{self, DIMS};

    #[test]
    fn the_expectile_loss_against_hand_values_and_at_one_half_mse() {
        // diff = [2, −1, 0.5] at τ = 0.7: weights 0.7, 0.3, 0.7;
        // loss = (0.7·4 + 0.3·1 + 0.7·0.25)/3 = 3.275/3.
        let mut grad = Matrix::default();
        let loss = expectile_loss(&[2.0, -1.0, 0.5], 0.7, &mut grad);
        assert!((loss - 3.275 / 3.0).abs() < 1e-15, "{loss}");
        let want = [
            -2.0 * 0.7 * 2.0 / 3.0,
            2.0 * 0.3 / 3.0,
            -2.0 * 0.7 * 0.5 / 3.0,
        ];
        for (g, w) in grad.as_slice().iter().zip(want) {
            assert_eq!(*g, w as f32);
        }
        // τ = 0.5 weighs both sides alike: half the MSE of V against Q.
        let diff: Vec<f64> = (0..20).map(|i| f64::from(i) * 0.37 - 3.0).collect();
        let mse = diff.iter().map(|d| d * d).sum::<f64>() / 20.0;
        assert!((expectile_loss(&diff, 0.5, &mut grad) - 0.5 * mse).abs() < 1e-12);
        // Finite differences in V: ∂/∂V of L(Q − V).
        let eps = 1e-6;
        for (i, &g) in grad.as_slice().iter().enumerate() {
            let mut up = diff.clone();
            up[i] -= eps; // V + ε
            let mut down = diff.clone();
            down[i] += eps;
            let mut scratch = Matrix::default();
            let fd = (expectile_loss(&up, 0.5, &mut scratch)
                - expectile_loss(&down, 0.5, &mut scratch))
                / (2.0 * eps);
            assert!((fd - f64::from(g)).abs() < 1e-6, "row {i}: {fd} vs {g}");
        }
    }

    #[test]
    fn the_cosine_schedule_starts_at_the_lr_halves_midway_and_ends_at_zero() {
        let c = IqlConfig {
            actor_lr_decay_steps: Some(1000),
            ..IqlConfig::default()
        };
        assert_eq!(c.actor_lr_at(0), 3e-4);
        assert!((c.actor_lr_at(500) - 1.5e-4).abs() < 1e-18);
        assert!(c.actor_lr_at(1000).abs() < 1e-18 && c.actor_lr_at(5000).abs() < 1e-18);
        for flat in [None, Some(0)] {
            let flat = IqlConfig {
                actor_lr_decay_steps: flat,
                ..IqlConfig::default()
            };
            assert_eq!(flat.actor_lr_at(123_456), 3e-4);
        }
    }

    /// [`testutil::two_armed`] with its actions and bound times `m`, `n`
    /// iterations, β on the raw rewards.
    fn two_armed(policy: IqlPolicy, n: usize, m: f32) -> Iql {
        let arms = (0..100).map(|i| if i % 2 == 0 { (-0.5, 0.0) } else { (0.5, 1.0) });
        let (dims, data) = testutil::one_state(arms.map(|(a, r)| (a * m, r)));
        let dims = Dims {
            max_action: f64::from(m),
            ..dims
        };
        let config = IqlConfig {
            policy,
            normalize_rewards: false,
            hidden: vec![64, 64],
            actor_lr_decay_steps: None,
            // Adam moves log σ by about lr per step: 1e-3 lets it reach
            // log √var ≈ −1.55 from 0 well within the run.
            actor_lr: 1e-3,
            ..IqlConfig::default()
        };
        let mut agent = Iql::new(config, dims, 0).unwrap();
        for _ in 0..n {
            agent.train(&data);
        }
        agent
    }

    #[test]
    fn on_a_two_armed_bandit_v_is_the_expectile_and_the_policy_the_weighted_mean() {
        // Q(−0.5) = 0, Q(0.5) = 1, equally often: V is the 0.7-expectile
        // of {0, 1}, 0.7(1 − V) = 0.3V, V = 0.7. The weights are e^{3·0.3}
        // and e^{−3·0.7}; both policies regress on their weighted mean of
        // the actions, 0.5·(e^0.9 − e^−2.1)/(e^0.9 + e^−2.1) = 0.4527, and
        // the Gaussian's σ² on their weighted variance. With the actions
        // and their bound doubled, π doubles and σ, in units of the bound,
        // stays.
        let (w1, w0) = (0.9f64.exp(), (-2.1f64).exp());
        let mean = 0.5 * (w1 - w0) / (w1 + w0);
        let var = (w1 * (0.5 - mean).powi(2) + w0 * (-0.5 - mean).powi(2)) / (w1 + w0);
        let s = Matrix::from_vec(1, 2, vec![0.3, -0.2]).unwrap();
        let cases = [
            (IqlPolicy::Gaussian, 1.0),
            (IqlPolicy::Deterministic, 1.0),
            (IqlPolicy::Gaussian, 2.0),
        ];
        for (policy, m) in cases {
            let mut agent = two_armed(policy, 3000, m);
            let v = f64::from(agent.value.net.forward(&[&s]).get(0, 0));
            assert!((v - 0.7).abs() < 0.02, "{policy:?}, m {m}: V = {v}");
            let pi = f64::from(agent.act(&s).get(0, 0) / m);
            assert!(
                (pi - mean).abs() < 0.02,
                "{policy:?}, m {m}: π/m = {pi}, want {mean:.4}"
            );
            let actions = Matrix::from_vec(2, 1, vec![-0.5 * m, 0.5 * m]).unwrap();
            let states = Matrix::from_fn(2, 2, |_, j| [0.3, -0.2][j]);
            let q = agent.value(&states, &actions).unwrap().clone();
            assert!(q.get(0, 0).abs() < 0.05 && (q.get(1, 0) - 1.0).abs() < 0.05);
            if policy == IqlPolicy::Gaussian {
                let sigma2 = (2.0 * f64::from(agent.log_std.value[0])).exp();
                assert!(
                    (sigma2 - var).abs() < 0.05 * var,
                    "m {m}: σ² = {sigma2}, want {var:.4}"
                );
            }
        }
    }

    #[test]
    fn normalised_rewards_scale_beta_by_1000_over_the_return_range() {
        // The bandit's trajectories are single steps with returns 0 and 1:
        // c = 1000, so β = 0.003 on normalised rewards is β = 3 on raw ones,
        // bit for bit, and nothing else changes.
        let (dims, data) = testutil::two_armed();
        let run = |normalize_rewards, beta| {
            let config = IqlConfig {
                normalize_rewards,
                beta,
                hidden: vec![16, 16],
                ..IqlConfig::default()
            };
            let mut agent = Iql::new(config, dims, 3).unwrap();
            let losses = testutil::losses(&mut agent, &data, 30);
            let nets = [&agent.actor.net, &agent.critic1.net, &agent.value.net];
            let params: Vec<_> = nets.into_iter().map(testutil::params).collect();
            (losses, params, agent.log_std.value.clone())
        };
        let normalised = run(true, 0.003);
        assert_eq!(normalised, run(false, 0.003 * 1000.0));
        assert_ne!(normalised, run(false, 0.003));
    }

    #[test]
    fn deterministic_and_resumable() {
        let other = crate::Td3Bc::new(crate::Td3BcConfig::default(), DIMS, 0).unwrap();
        for policy in [IqlPolicy::Gaussian, IqlPolicy::Deterministic] {
            let config = IqlConfig {
                policy,
                hidden: vec![32, 32],
                actor_lr_decay_steps: Some(80),
                ..IqlConfig::default()
            };
            testutil::check_determinism_and_checkpoints(
                |seed| Box::new(Iql::new(config.clone(), DIMS, seed).unwrap()),
                &other,
            );
        }
    }

    #[test]
    fn resumable_while_the_batch_grows() {
        // The return range is recounted after a restore: the same bits.
        let config = IqlConfig {
            hidden: vec![16, 16],
            batch_size: 32,
            ..IqlConfig::default()
        };
        testutil::check_resume_on_a_growing_batch(|seed| {
            Box::new(Iql::new(config.clone(), DIMS, seed).unwrap())
        });
    }

    #[test]
    fn defaults_are_the_papers() {
        let c = IqlConfig::default();
        assert_eq!((c.expectile, c.beta, c.max_weight), (0.7, 3.0, 100.0));
        assert_eq!(
            (c.policy, c.actor_lr_decay_steps),
            (IqlPolicy::Gaussian, None)
        );
        assert_eq!((c.actor_lr, c.critic_lr, c.value_lr), (3e-4, 3e-4, 3e-4));
        assert_eq!((c.gamma, c.tau, c.batch_size), (0.99, 0.005, 256));
        let e = Iql::new(
            IqlConfig {
                expectile: 1.0,
                ..c
            },
            DIMS,
            0,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("expectile"), "{e}");
    }
}
