//! Conservative Q-Learning (CQL; Kumar, Zhou, Tucker & Levine, NeurIPS
//! 2020), the SAC-based CQL(H) for continuous actions as the authors'
//! code (`aviralkumar2907/CQL`, `d4rl/rlkit/torch/sac/cql.py`, `min_q_version
//! 3`) and CORL's `cql.py` run it: SAC (Haarnoja et al. 2018) with a
//! tanh-squashed Gaussian policy and a learnt entropy temperature, whose
//! twin critics also minimise
//!
//! ```text
//! α · E_s [ log Σ_a exp Q(s, a) − E_{a ~ batch} Q(s, a) ]        (eq. 4, CQL(H))
//! ```
//!
//! with the log-sum-exp over actions estimated by importance sampling
//! (Appendix F): n actions from the uniform distribution, n from π(·|s)
//! and n from π(·|s'), each Q divided by its proposal's density.
//!
//! Every loss of an iteration is computed from the networks as they were
//! at its start, as CORL does: the temperature, the policy, then the
//! critics are stepped. By default the policy climbs Q from the first
//! step, as CORL's; `bc_steps` gives the authors' warm-up, which first
//! clones the batch's actions.

use detmath::StandardNormal;
use nn::{Activation, Adam, AdamConfig, Checkpoint, Matrix, SquashedGaussian};
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::agent::{
    Agent, AgentError, AgentRng, Dims, Losses, MiniBatch, Sampler, check_header, config_json,
    load_rng, repeat_rows, require, rngs, save_header, save_rng, stack_rows,
};
use crate::bcq::common_checks;
use crate::nets::{ParamVector, Trained, check_hidden, check_lr, mlp, twin_min};

const NAME: &str = "CQL";

/// CQL's hyperparameters. The penalty's are the authors' for the Gym
/// locomotion tasks (their README's `min_q_weight=5.0`,
/// `policy_lr=1e-4`, `lagrange_thresh=-1`; `cql_mujoco_new.py`); the
/// schedule is CORL's (no warm-up, every loss from the networks at the
/// iteration's start; `bc_steps` gives the authors' warm-up), and the
/// networks start from PyTorch's default initialisation, as every agent's
/// (the authors use rlkit's fan-in one, CORL orthogonal critics).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CqlConfig {
    /// α of eq. 4, the weight of the conservative penalty (5.0, `min_q_weight`).
    pub cql_alpha: f64,
    /// The Lagrange variant (§3.2's CQL with a threshold τ): with a value
    /// τ, the penalty's weight is α′·α with α′ ≥ 0 tuned by dual gradient
    /// ascent on `α′·α·(penalty − τ)`, as CORL's `cql.py` does it (the
    /// authors' `cql.py` ascends `α′·(α·penalty − τ)`, so their τ is α
    /// times ours; their AntMaze runs use τ = 5 with α = 5); unset (the
    /// default), α alone.
    pub lagrange_threshold: Option<f64>,
    /// n: actions per state from each proposal in the log-sum-exp (10, `num_random`).
    pub n_actions: usize,
    /// Temperature of the log-sum-exp (1.0, `temp`).
    pub temperature: f64,
    /// SAC's entropy temperature: unset (the default) it is learnt from 1
    /// towards the target entropy −dim(A) (`use_automatic_entropy_tuning`);
    /// a value fixes it.
    pub entropy_alpha: Option<f64>,
    /// Subtract `α log π(a′|s′)` in the critics' target (false: the
    /// authors' `deterministic_backup=True`, CORL's `backup_entropy=False`).
    pub backup_entropy: bool,
    /// The max backup (the authors' `max_q_backup`, CORL's
    /// `cql_max_target_backup`): each target critic's largest value over
    /// n fresh actions from π(·|s′), then the smaller of the two, the
    /// authors' order (false, as theirs: one action). It takes no entropy
    /// term, as theirs, so it excludes `backup_entropy`.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub max_backup: bool,
    /// γ: discount (0.99).
    pub gamma: f64,
    /// τ: Polyak rate of the target critics (0.005).
    pub tau: f64,
    /// Mini-batch size (256).
    pub batch_size: usize,
    /// Adam learning rate of the policy and the entropy temperature (1e-4;
    /// CORL uses 3e-5).
    pub policy_lr: f64,
    /// Adam learning rate of both critics and of α′ (3e-4).
    pub critic_lr: f64,
    /// Hidden widths of the policy and of each critic (`[256, 256, 256]`).
    pub hidden: Vec<usize>,
    /// For its first this many steps the policy clones the batch's
    /// actions, `mean(α log π(ã|s) − log π(a|s))`, instead of climbing Q
    /// (the authors' `policy_eval_start`, 40 000 in their code); unset (the
    /// default), it climbs Q from the first step, as CORL's `bc_steps = 0`.
    /// The authors count from 1, so their 40 000 is `bc_steps = 39999`;
    /// their policy also clamps log σ at −5 (ours, CORL's, at −20) and
    /// their likelihood the mean at ±9 (ours not), which matters only
    /// where σ falls below e⁻⁵, as when cloning a near-deterministic batch.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bc_steps: Option<u64>,
}

impl Default for CqlConfig {
    fn default() -> Self {
        CqlConfig {
            cql_alpha: 5.0,
            lagrange_threshold: None,
            n_actions: 10,
            temperature: 1.0,
            entropy_alpha: None,
            backup_entropy: false,
            max_backup: false,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 256,
            policy_lr: 1e-4,
            critic_lr: 3e-4,
            hidden: vec![256, 256, 256],
            bc_steps: None,
        }
    }
}

impl CqlConfig {
    /// Checks every value.
    ///
    /// # Errors
    /// [`AgentError::Config`] naming the first impossible value.
    pub fn validate(&self) -> Result<(), AgentError> {
        require(
            self.cql_alpha >= 0.0 && self.cql_alpha.is_finite(),
            NAME,
            "cql_alpha",
            self.cql_alpha,
            "must be non-negative",
        )?;
        if let Some(t) = self.lagrange_threshold {
            require(
                t.is_finite(),
                NAME,
                "lagrange_threshold",
                t,
                "must be finite",
            )?;
        }
        require(
            (1..=1000).contains(&self.n_actions),
            NAME,
            "n_actions",
            self.n_actions,
            "must lie in [1, 1000]",
        )?;
        require(
            self.temperature > 0.0 && self.temperature.is_finite(),
            NAME,
            "temperature",
            self.temperature,
            "must be positive",
        )?;
        if let Some(a) = self.entropy_alpha {
            require(
                a >= 0.0 && a.is_finite(),
                NAME,
                "entropy_alpha",
                a,
                "must be non-negative",
            )?;
        }
        require(
            !(self.max_backup && self.backup_entropy),
            NAME,
            "max_backup",
            self.max_backup,
            "excludes backup_entropy (a max backup takes no entropy term)",
        )?;
        common_checks(NAME, self.gamma, self.tau, self.batch_size)?;
        check_lr(NAME, "policy_lr", self.policy_lr)?;
        check_lr(NAME, "critic_lr", self.critic_lr)?;
        check_hidden(NAME, &self.hidden)
    }
}

/// CQL(H)'s penalty of one critic over `b` states (eq. 4, importance
/// sampled): `mean_i [T·log Σ_k exp((Q(s_i, a_ik) − log ρ(a_ik))/T) − Q(s_i, a_i)]`.
///
/// `q` holds the critic's values in the stacked order [`Cql`] evaluates
/// them in: rows `0..b` the batch's pairs, then `n` rows per state from
/// each proposal (uniform, π(·|s), π(·|s′)), state `i`'s at
/// `b + p·n·b + i·n + k` for proposal `p`; `log_density` the log-density
/// of each of those `3·n·b` actions under its proposal. Writes ∂/∂q into
/// `grad` (resized): `softmax / b` on the sampled rows, `−1/b` on the pairs.
pub(crate) fn conservative_penalty(
    q: &[f32],
    log_density: &[f64],
    b: usize,
    n: usize,
    temperature: f64,
    grad: &mut Vec<f64>,
) -> f64 {
    assert_eq!(q.len(), b * (1 + 3 * n), "one value per stacked row");
    assert_eq!(log_density.len(), 3 * n * b, "one density per sampled row");
    grad.clear();
    grad.resize(q.len(), 0.0);
    let mut x = vec![0.0f64; 3 * n];
    let mut total = 0.0;
    let rows = |i: usize| (0..3).flat_map(move |p| (0..n).map(move |k| p * n * b + i * n + k));
    for i in 0..b {
        for (x, r) in x.iter_mut().zip(rows(i)) {
            *x = (f64::from(q[b + r]) - log_density[r]) / temperature;
        }
        let max = x.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let sum: f64 = x.iter().map(|&v| libm::exp(v - max)).sum();
        let lse = temperature * (max + libm::log(sum));
        total += lse - f64::from(q[i]);
        for (&v, r) in x.iter().zip(rows(i)) {
            grad[b + r] = libm::exp(v - max) / sum / b as f64;
        }
        grad[i] = -1.0 / b as f64;
    }
    total / b as f64
}

/// A tanh-Gaussian policy's sample for every row of an input. Its
/// log-densities are those of tanh(u) = a/m, on the policy's [−1, 1]
/// scale, where the authors' code (rlkit's policy acts in [−1, 1], its
/// `NormalizedBoxEnv` rescales) and CORL's take them: the entropy target
/// −dim(A), the penalty and the backup then do not depend on the bound m.
#[derive(Clone, Debug, Default)]
struct Draw {
    mu: Matrix<f32>,
    log_std: Matrix<f32>,
    noise: Matrix<f32>,
    head: SquashedGaussian<f32>,
}

impl Draw {
    /// Splits the policy's output `[μ | log σ]` (rows × 2A) and samples
    /// with standard-normal noise from `rng`, row by row.
    fn sample(&mut self, out: &Matrix<f32>, max_action: f64, rng: &mut AgentRng) {
        let (rows, a) = (out.rows(), out.cols() / 2);
        self.mu.resize(rows, a);
        self.log_std.resize(rows, a);
        for i in 0..rows {
            let (mu, ls) = out.row(i).split_at(a);
            self.mu.row_mut(i).copy_from_slice(mu);
            self.log_std.row_mut(i).copy_from_slice(ls);
        }
        self.noise.resize(rows, a);
        for e in self.noise.as_mut_slice() {
            *e = rng.sample::<f64, _>(StandardNormal) as f32;
        }
        self.head = SquashedGaussian::sample(&self.mu, &self.log_std, &self.noise, max_action);
        let to_unit_scale = log_volume(a, max_action);
        for lp in &mut self.head.log_prob {
            *lp += to_unit_scale;
        }
    }
}

/// The max backup's value per state: `min_i max_k Q′_i(s′, a′_k)` over
/// the `n` rows per state of `q1` and `q2`, each state's consecutive.
fn max_backup_values(q1: &[f32], q2: &[f32], n: usize, out: &mut Vec<f64>) {
    let max = |q: &[f32]| q.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    out.clear();
    let rows = q1.chunks_exact(n).zip(q2.chunks_exact(n));
    out.extend(rows.map(|(a, b)| f64::from(max(a).min(max(b)))));
}

/// `A·log m`: what turns a log-density over actions in [−m, m]^A into one
/// over the policy's [−1, 1]^A (0 for m = 1).
fn log_volume(action_dim: usize, max_action: f64) -> f64 {
    action_dim as f64 * libm::log(max_action)
}

/// CQL: a tanh-Gaussian policy `s ↦ [μ, log σ]`, twin critics Q₁, Q₂ on
/// `[s, a]` with Polyak targets, SAC's temperature α_H and (Lagrange
/// variant) the penalty's multiplier α′.
pub struct Cql {
    config: CqlConfig,
    dims: Dims,
    seed: u64,
    actor: Trained,
    critic1: Trained,
    critic2: Trained,
    log_alpha: ParamVector,
    log_alpha_opt: Adam<f32>,
    log_alpha_prime: ParamVector,
    log_alpha_prime_opt: Adam<f32>,
    rng: AgentRng,
    iterations: u64,
    batch: MiniBatch,
    /// π(·|s′) for the target; π(·|s) and π(·|s′) n times per state for the
    /// penalty; π(·|s′) n times per state for the max backup; π(·|s) for
    /// the policy's step.
    next: Draw,
    current_n: Draw,
    next_n: Draw,
    backup: Draw,
    policy: Draw,
    state_n: Matrix<f32>,
    next_state_n: Matrix<f32>,
    backup_value: Vec<f64>,
    /// The policy's outputs `[μ | log σ]` on s and s′, each row n times.
    current_out_n: Matrix<f32>,
    next_out_n: Matrix<f32>,
    uniform: Matrix<f32>,
    stacked_state: Matrix<f32>,
    stacked_action: Matrix<f32>,
    log_density: Vec<f64>,
    penalty_grad: Vec<f64>,
    q1: Matrix<f32>,
    target: Matrix<f32>,
    grad: Matrix<f32>,
    grad2: Matrix<f32>,
    dq_da: Matrix<f32>,
    grad_mu: Matrix<f32>,
    grad_log_std: Matrix<f32>,
    clone_mu: Matrix<f32>,
    clone_log_std: Matrix<f32>,
    actor_grad: Matrix<f32>,
    obs_out: Matrix<f32>,
    losses: Vec<(&'static str, f64)>,
}

impl Cql {
    /// A freshly initialised CQL for `dims`, every generator seeded from `seed`.
    ///
    /// # Errors
    /// If the configuration is invalid.
    pub fn new(config: CqlConfig, dims: Dims, seed: u64) -> Result<Self, AgentError> {
        config.validate()?;
        let (mut init, rng, _) = rngs(seed);
        let (s, a, hidden) = (dims.state_dim, dims.action_dim, &config.hidden);
        let actor = mlp(
            NAME,
            &[(s, false)],
            hidden,
            2 * a,
            Activation::Identity,
            &mut init,
        )?;
        let mut critic = || {
            let inputs = [(s, false), (a, true)];
            mlp(NAME, &inputs, hidden, 1, Activation::Identity, &mut init)
        };
        let (critic1, critic2) = (critic()?, critic()?);
        // log α_H and log α′ start at 0 (the authors' `ptu.zeros(1)`).
        let log_alpha = ParamVector::new("log_alpha", 1, 0.0);
        let log_alpha_prime = ParamVector::new("log_alpha_prime", 1, 0.0);
        Ok(Cql {
            log_alpha_opt: Adam::new(&log_alpha, AdamConfig::with_lr(config.policy_lr)),
            log_alpha,
            log_alpha_prime_opt: Adam::new(&log_alpha_prime, AdamConfig::with_lr(config.critic_lr)),
            log_alpha_prime,
            actor: Trained::new(actor, config.policy_lr, 0.0, false),
            critic1: Trained::new(critic1, config.critic_lr, 0.0, true),
            critic2: Trained::new(critic2, config.critic_lr, 0.0, true),
            config,
            dims,
            seed,
            rng,
            iterations: 0,
            batch: MiniBatch::default(),
            next: Draw::default(),
            current_n: Draw::default(),
            next_n: Draw::default(),
            backup: Draw::default(),
            policy: Draw::default(),
            state_n: Matrix::default(),
            next_state_n: Matrix::default(),
            backup_value: Vec::new(),
            current_out_n: Matrix::default(),
            next_out_n: Matrix::default(),
            uniform: Matrix::default(),
            stacked_state: Matrix::default(),
            stacked_action: Matrix::default(),
            log_density: Vec::new(),
            penalty_grad: Vec::new(),
            q1: Matrix::default(),
            target: Matrix::default(),
            grad: Matrix::default(),
            grad2: Matrix::default(),
            dq_da: Matrix::default(),
            grad_mu: Matrix::default(),
            grad_log_std: Matrix::default(),
            clone_mu: Matrix::default(),
            clone_log_std: Matrix::default(),
            actor_grad: Matrix::default(),
            obs_out: Matrix::default(),
            losses: Vec::with_capacity(4),
        })
    }

    /// SAC's entropy temperature α_H now.
    fn entropy_alpha(&self) -> f64 {
        self.config
            .entropy_alpha
            .unwrap_or_else(|| libm::exp(f64::from(self.log_alpha.value[0])))
    }

    /// The penalty's multiplier α′ now (1 without the Lagrange variant),
    /// clamped to [0, 10⁶] as the authors do.
    fn alpha_prime(&self) -> f64 {
        if self.config.lagrange_threshold.is_some() {
            libm::exp(f64::from(self.log_alpha_prime.value[0])).clamp(0.0, 1e6)
        } else {
            1.0
        }
    }

    /// The critics' target `y = r + not_done·γ·(min_i Q′_i(s′, a′) [− α_H log π(a′|s′)])`,
    /// a′ ~ π(·|s′); with the max backup, `y = r + not_done·γ·min_i max_k Q′_i(s′, a′_k)`.
    fn critic_target(&mut self, alpha: f64) {
        let b = &self.batch;
        if self.config.max_backup {
            let (n, max) = (self.config.n_actions, self.dims.max_action);
            self.backup.sample(&self.next_out_n, max, &mut self.rng);
            repeat_rows(&b.next_state, n, &mut self.next_state_n);
            let inputs = [&self.next_state_n, &self.backup.head.action];
            let q1 = self.critic1.target().forward(&inputs);
            self.q1.copy_from(q1);
            let q2 = self.critic2.target().forward(&inputs);
            let (q1, q2) = (self.q1.as_slice(), q2.as_slice());
            max_backup_values(q1, q2, n, &mut self.backup_value);
        } else {
            let inputs = [&b.next_state, &self.next.head.action];
            let q1 = self.critic1.target().forward(&inputs);
            self.q1.copy_from(q1);
            let q2 = self.critic2.target().forward(&inputs);
            self.backup_value.clear();
            for (i, (&q1, &q2)) in self.q1.as_slice().iter().zip(q2.as_slice()).enumerate() {
                let mut v = f64::from(q1.min(q2));
                if self.config.backup_entropy {
                    v -= alpha * self.next.head.log_prob[i];
                }
                self.backup_value.push(v);
            }
        }
        let (b, gamma) = (&self.batch, self.config.gamma);
        self.target.resize(b.len(), 1);
        for (i, &v) in self.backup_value.iter().enumerate() {
            let y = f64::from(b.reward.get(i, 0)) + f64::from(b.not_done.get(i, 0)) * gamma * v;
            self.target.set(i, 0, y as f32);
        }
    }

    /// The temperature's step on `−mean(log α_H · (log π + H̄))`, H̄ = −dim(A)
    /// (SAC eq. 18); returns its loss.
    fn temperature_step(&mut self) -> f64 {
        let target_entropy = -(self.dims.action_dim as f64);
        let lp = &self.policy.head.log_prob;
        let mean = lp.iter().map(|&l| l + target_entropy).sum::<f64>() / lp.len() as f64;
        let log_alpha = f64::from(self.log_alpha.value[0]);
        if self.config.entropy_alpha.is_none() {
            self.log_alpha.grad[0] = -mean as f32;
            self.log_alpha_opt.step(&mut self.log_alpha);
        }
        -log_alpha * mean
    }

    /// SAC's policy step on `mean(α_H log π(ã|s) − min_i Q_i(s, ã))`, ã ~ π(·|s)
    /// reparameterised; returns its loss.
    fn policy_step(&mut self, alpha: f64) -> f64 {
        let b = self.batch.len();
        let a = &self.policy.head.action;
        let q1 = self.critic1.net.forward(&[&self.batch.state, a]);
        self.q1.copy_from(q1);
        let q2 = self.critic2.net.forward(&[&self.batch.state, a]);
        // −1/b on each row's smaller critic, 0 on the other.
        self.grad.resize(b, 1);
        self.grad2.resize(b, 1);
        let mut loss = 0.0;
        for i in 0..b {
            let (v1, v2) = (self.q1.get(i, 0), q2.get(i, 0));
            let first = v1 <= v2;
            let g = -1.0 / b as f32;
            self.grad.set(i, 0, if first { g } else { 0.0 });
            self.grad2.set(i, 0, if first { 0.0 } else { g });
            loss += alpha * self.policy.head.log_prob[i] - f64::from(v1.min(v2));
        }
        let d1 = &self.critic1.net.backward_inputs(&self.grad)[1];
        self.dq_da.copy_from(d1);
        let d2 = &self.critic2.net.backward_inputs(&self.grad2)[1];
        for (d, &e) in self.dq_da.as_mut_slice().iter_mut().zip(d2.as_slice()) {
            *d += e;
        }
        let grad_log_prob = vec![alpha / b as f64; b];
        self.policy.head.backward(
            &self.dq_da,
            &grad_log_prob,
            &mut self.grad_mu,
            &mut self.grad_log_std,
        );
        self.learn_policy();
        loss / b as f64
    }

    /// The authors' warm-up (`policy_eval_start`): one step on
    /// `mean(α log π(ã|s) − log π(a|s))`, a the batch's actions; returns
    /// the loss.
    fn cloning_step(&mut self, alpha: f64) -> f64 {
        let b = self.batch.len();
        self.dq_da.resize(b, self.dims.action_dim);
        self.dq_da.as_mut_slice().fill(0.0);
        let grad_log_prob = vec![alpha / b as f64; b];
        let head = &self.policy.head;
        head.backward(
            &self.dq_da,
            &grad_log_prob,
            &mut self.grad_mu,
            &mut self.grad_log_std,
        );
        let log_likelihood = nn::log_likelihood(
            &self.policy.mu,
            &self.policy.log_std,
            &self.batch.action,
            self.dims.max_action,
            &mut self.clone_mu,
            &mut self.clone_log_std,
        );
        for (g, &d) in [
            (&mut self.grad_mu, &self.clone_mu),
            (&mut self.grad_log_std, &self.clone_log_std),
        ]
        .into_iter()
        .flat_map(|(g, d)| g.as_mut_slice().iter_mut().zip(d.as_slice()))
        {
            *g -= d / b as f32;
        }
        let to_unit_scale = log_volume(self.dims.action_dim, self.dims.max_action);
        let loss: f64 = head
            .log_prob
            .iter()
            .zip(&log_likelihood)
            .map(|(lp, ll)| alpha * lp - (ll + to_unit_scale))
            .sum();
        self.learn_policy();
        loss / b as f64
    }

    /// Steps the policy on the gradients in `grad_mu` and `grad_log_std`.
    fn learn_policy(&mut self) {
        let (b, dims) = (self.grad_mu.rows(), self.dims.action_dim);
        self.actor_grad.resize(b, 2 * dims);
        for i in 0..b {
            let row = self.actor_grad.row_mut(i);
            row[..dims].copy_from_slice(self.grad_mu.row(i));
            row[dims..].copy_from_slice(self.grad_log_std.row(i));
        }
        // The policy's forward on s was the actor's last one.
        self.actor.learn(&self.actor_grad);
    }

    /// Both critics' steps on `MSE(Q(s, a), y) + α′α·penalty` over the
    /// stacked pairs; returns the sum of their losses and of their penalties.
    fn critic_steps(&mut self, weight: f64) -> (f64, [f64; 2]) {
        let (b, n) = (self.batch.len(), self.config.n_actions);
        let mut loss = 0.0;
        let mut penalties = [0.0; 2];
        for (c, critic) in [&mut self.critic1, &mut self.critic2]
            .into_iter()
            .enumerate()
        {
            let q = critic
                .net
                .forward(&[&self.stacked_state, &self.stacked_action]);
            let penalty = conservative_penalty(
                q.as_slice(),
                &self.log_density,
                b,
                n,
                self.config.temperature,
                &mut self.penalty_grad,
            );
            let mut mse = 0.0;
            self.grad.resize(q.rows(), 1);
            for (r, (g, &p)) in self
                .grad
                .as_mut_slice()
                .iter_mut()
                .zip(&self.penalty_grad)
                .enumerate()
            {
                let mut v = weight * p;
                if r < b {
                    let d = f64::from(q.get(r, 0) - self.target.get(r, 0));
                    mse += d * d;
                    v += 2.0 * d / b as f64;
                }
                *g = v as f32;
            }
            critic.learn(&self.grad);
            penalties[c] = penalty;
            loss += mse / b as f64 + weight * penalty;
        }
        (loss, penalties)
    }

    /// The Lagrange variant's step of α′ on `−½ α′α Σ_i (penalty_i − τ)`.
    fn multiplier_step(&mut self, penalties: [f64; 2]) {
        let Some(threshold) = self.config.lagrange_threshold else {
            return;
        };
        let alpha_prime = self.alpha_prime();
        let gap: f64 = penalties.iter().map(|p| p - threshold).sum();
        let clamped = !(0.0..1e6).contains(&alpha_prime);
        self.log_alpha_prime.grad[0] = if clamped {
            0.0
        } else {
            (-0.5 * alpha_prime * self.config.cql_alpha * gap) as f32
        };
        self.log_alpha_prime_opt.step(&mut self.log_alpha_prime);
    }

    /// The stacked inputs of the critics' step: states `[s; s×n; s×n; s×n]`,
    /// actions `[a; uniform; π(·|s); π(·|s′)]`, and each sample's log-density.
    fn stack_pairs(&mut self) {
        let (b, n) = (self.batch.len(), self.config.n_actions);
        let (a, max) = (self.dims.action_dim, self.dims.max_action);
        self.uniform.resize(n * b, a);
        for u in self.uniform.as_mut_slice() {
            *u = (max * (2.0 * self.rng.random::<f64>() - 1.0)) as f32;
        }
        let s_n = &self.state_n;
        stack_rows(&[&self.batch.state, s_n, s_n, s_n], &mut self.stacked_state);
        let parts = [
            &self.batch.action,
            &self.uniform,
            &self.current_n.head.action,
            &self.next_n.head.action,
        ];
        stack_rows(&parts, &mut self.stacked_action);
        // The uniform density on [−m, m]^A, on the [−1, 1] scale: 2^−A.
        let uniform = -(a as f64) * libm::log(2.0 * max) + log_volume(a, max);
        self.log_density.clear();
        self.log_density.resize(n * b, uniform);
        self.log_density
            .extend_from_slice(&self.current_n.head.log_prob);
        self.log_density
            .extend_from_slice(&self.next_n.head.log_prob);
    }
}

impl Agent for Cql {
    fn name(&self) -> &'static str {
        NAME
    }

    fn iterations(&self) -> u64 {
        self.iterations
    }

    fn train(&mut self, sampler: &dyn Sampler) -> &Losses {
        sampler.sample(self.config.batch_size, &mut self.rng, &mut self.batch);
        let (n, max) = (self.config.n_actions, self.dims.max_action);
        let alpha = self.entropy_alpha();
        let weight = self.alpha_prime() * self.config.cql_alpha;

        // Samples of the policy as it stands, held fixed (detached): a′ for
        // the target, n actions per s and per s′ for the penalty.
        // The policy's output on a row depends on that row alone, so it is
        // computed once per state and repeated n times, not recomputed.
        let out = self.actor.net.forward(&[&self.batch.next_state]);
        self.next.sample(out, max, &mut self.rng);
        repeat_rows(out, n, &mut self.next_out_n);
        let out = self.actor.net.forward(&[&self.batch.state]);
        repeat_rows(out, n, &mut self.current_out_n);
        self.current_n
            .sample(&self.current_out_n, max, &mut self.rng);
        self.next_n.sample(&self.next_out_n, max, &mut self.rng);
        repeat_rows(&self.batch.state, n, &mut self.state_n);
        self.critic_target(alpha);
        self.stack_pairs();

        // SAC's temperature and policy steps, from π(·|s) reparameterised.
        let out = self.actor.net.forward(&[&self.batch.state]);
        self.policy.sample(out, max, &mut self.rng);
        let alpha_loss = self.temperature_step();
        let policy_loss = if self.iterations < self.config.bc_steps.unwrap_or(0) {
            self.cloning_step(alpha)
        } else {
            self.policy_step(alpha)
        };

        // The critics: TD error and the conservative penalty.
        let (critic_loss, penalties) = self.critic_steps(weight);
        self.multiplier_step(penalties);
        let tau = self.config.tau;
        self.critic1.soft_update(tau);
        self.critic2.soft_update(tau);
        self.iterations += 1;
        self.losses.clear();
        self.losses.extend([
            ("critic", critic_loss),
            ("actor", policy_loss),
            ("alpha", alpha_loss),
            ("penalty", 0.5 * (penalties[0] + penalties[1])),
        ]);
        &self.losses
    }

    fn act(&mut self, obs: &Matrix<f32>) -> &Matrix<f32> {
        // The deterministic action m·tanh(μ(s)).
        let out = self.actor.net.forward(&[obs]);
        let (rows, a) = (out.rows(), out.cols() / 2);
        let m = self.dims.max_action as f32;
        self.obs_out.resize(rows, a);
        for i in 0..rows {
            for (o, &mu) in self.obs_out.row_mut(i).iter_mut().zip(&out.row(i)[..a]) {
                *o = m * nn::Float::tanh(mu);
            }
        }
        &self.obs_out
    }

    /// min(Q₁, Q₂)(s, a): the Q the policy is improved against.
    fn value(&mut self, state: &Matrix<f32>, action: &Matrix<f32>) -> Option<&Matrix<f32>> {
        let (c1, c2) = (&mut self.critic1.net, &mut self.critic2.net);
        Some(twin_min(c1, c2, state, action, &mut self.q1))
    }

    fn flops_per_iteration(&self) -> f64 {
        let (b, n) = (self.config.batch_size, self.config.n_actions);
        let (actor, critic) = (&self.actor.net, &self.critic1.net);
        // The policy on s′ and s (twice); both target critics on
        // (s′, a′); the policy step: both critics forward and back to a,
        // the policy back; each critic forward and backward over the
        // (1 + 3n)·b stacked pairs.
        // (1 + 3n)·b stacked pairs. The max backup evaluates the target
        // critics on n actions per s′ instead of one.
        let stacked = (1 + 3 * n) * b;
        let backup = if self.config.max_backup { n * b } else { b };
        actor.forward_flops(3 * b)
            + 2.0 * critic.forward_flops(backup)
            + 2.0 * (critic.forward_flops(b) + critic.backward_inputs_flops(b))
            + actor.backward_params_flops(b)
            + 2.0 * (critic.forward_flops(stacked) + critic.backward_params_flops(stacked))
    }

    fn checkpoint(&self) -> Checkpoint {
        let mut ckpt = Checkpoint::new();
        save_header(&mut ckpt, self);
        self.actor.save(&mut ckpt, "actor");
        self.critic1.save(&mut ckpt, "critic1");
        self.critic2.save(&mut ckpt, "critic2");
        ckpt.insert_params("log_alpha", &self.log_alpha);
        ckpt.insert_adam("log_alpha.adam", &self.log_alpha_opt, &self.log_alpha);
        ckpt.insert_params("log_alpha_prime", &self.log_alpha_prime);
        ckpt.insert_adam(
            "log_alpha_prime.adam",
            &self.log_alpha_prime_opt,
            &self.log_alpha_prime,
        );
        save_rng(&mut ckpt, "rng", &self.rng);
        ckpt
    }

    fn restore(&mut self, ckpt: &Checkpoint) -> Result<(), AgentError> {
        let iterations = check_header(ckpt, self)?;
        let rng = load_rng(ckpt, "rng")?;
        self.actor.load(ckpt, "actor")?;
        self.critic1.load(ckpt, "critic1")?;
        self.critic2.load(ckpt, "critic2")?;
        ckpt.restore_params("log_alpha", &mut self.log_alpha)?;
        ckpt.restore_adam("log_alpha.adam", &mut self.log_alpha_opt, &self.log_alpha)?;
        ckpt.restore_params("log_alpha_prime", &mut self.log_alpha_prime)?;
        ckpt.restore_adam(
            "log_alpha_prime.adam",
            &mut self.log_alpha_prime_opt,
            &self.log_alpha_prime,
        )?;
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
    use crate::testutil::{self, DIMS, params};

    #[test]
    fn the_penalty_and_its_gradient_against_hand_values_and_finite_differences() {
        // b = 1, n = 1: three sampled values and the pair's.
        // q = [pair 0.5 | uniform 1.0 | π(s) 2.0 | π(s') −1.0], log ρ = [−0.7, 0.3, −1.2].
        let q = [0.5f32, 1.0, 2.0, -1.0];
        let ld = [-0.7, 0.3, -1.2];
        let mut grad = Vec::new();
        let p = conservative_penalty(&q, &ld, 1, 1, 1.0, &mut grad);
        let x = [1.7f64, 1.7, 0.2];
        let lse = x.iter().map(|v| v.exp()).sum::<f64>().ln();
        assert!((p - (lse - 0.5)).abs() < 1e-12, "{p}");
        // Finite differences over random stacks, b = 3, n = 2, T = 0.5.
        let (b, n, t) = (3, 2, 0.5);
        let q: Vec<f32> = (0..b * (1 + 3 * n))
            .map(|i| ((i as f32) * 0.77).sin() * 2.0)
            .collect();
        let ld: Vec<f64> = (0..3 * n * b)
            .map(|i| -1.0 - (i as f64 * 0.3).cos())
            .collect();
        let p0 = conservative_penalty(&q, &ld, b, n, t, &mut grad);
        let g = grad.clone();
        assert!(
            (g.iter().sum::<f64>()).abs() < 1e-12,
            "softmaxes sum to 1, pairs −1"
        );
        for r in 0..q.len() {
            let h = 1e-2f32;
            let (mut up, mut down) = (q.clone(), q.clone());
            up[r] += h;
            down[r] -= h;
            let fd = (conservative_penalty(&up, &ld, b, n, t, &mut grad)
                - conservative_penalty(&down, &ld, b, n, t, &mut grad))
                / (2.0 * f64::from(h));
            assert!((fd - g[r]).abs() < 1e-4, "row {r}: {fd} vs {}", g[r]);
        }
        // Larger values of Q off the batch raise the penalty; T → 0 tends to the max.
        let cold = conservative_penalty(&q, &ld, b, n, 1e-3, &mut grad);
        assert!(p0.is_finite() && cold.is_finite());
    }

    #[test]
    fn with_alpha_zero_the_critic_step_is_exactly_sacs() {
        // α = 0: the sampled rows get zero gradients, and the step is the
        // MSE step on the batch's pairs alone, bit for bit.
        let config = CqlConfig {
            cql_alpha: 0.0,
            hidden: vec![32, 32],
            ..CqlConfig::default()
        };
        let mut agent = Cql::new(config, DIMS, 3).unwrap();
        let data = testutil::data();
        agent.train(&data);
        let mut critic = agent.critic1.clone();
        agent.train(&data);
        let q = critic
            .net
            .forward(&[&agent.batch.state, &agent.batch.action]);
        let mut grad = Matrix::default();
        nn::loss::mse_grad(q, &agent.target, &mut grad);
        critic.learn(&grad);
        assert_eq!(params(&critic.net), params(&agent.critic1.net));
    }

    /// [`testutil::two_armed`], `n` iterations.
    fn two_armed(cql_alpha: f64, n: usize) -> Cql {
        let (dims, data) = testutil::two_armed();
        let config = CqlConfig {
            cql_alpha,
            hidden: vec![64, 64],
            batch_size: 64,
            policy_lr: 1e-3,
            critic_lr: 1e-3,
            ..CqlConfig::default()
        };
        let mut agent = Cql::new(config, dims, 0).unwrap();
        for _ in 0..n {
            agent.train(&data);
        }
        agent
    }

    #[test]
    fn on_a_two_armed_bandit_the_critic_is_conservative_off_the_batch() {
        // Off the batch's two actions CQL's critic is far below its values
        // on them, and its policy acts at one of them; SAC's critic (α = 0)
        // on the same data is not pushed down off the batch.
        let s = Matrix::from_vec(1, 2, vec![0.3, -0.2]).unwrap();
        let grid: Vec<f32> = (0..21).map(|i| -1.0 + 0.1 * i as f32).collect();
        let states = Matrix::from_fn(grid.len(), 2, |_, j| s.get(0, j));
        let actions = Matrix::from_vec(grid.len(), 1, grid.clone()).unwrap();
        let off = |a: f32| (a - 0.5).abs() > 0.25 && (a + 0.5).abs() > 0.25;
        let mut cql = two_armed(5.0, 1500);
        let q = cql.value(&states, &actions).unwrap().clone();
        let mut sac = two_armed(0.0, 1500);
        let q_sac = sac.value(&states, &actions).unwrap().clone();
        let on_batch = q.get(5, 0).min(q.get(15, 0));
        for (i, &a) in grid.iter().enumerate().filter(|(_, a)| off(**a)) {
            let (v, v_sac) = (q.get(i, 0), q_sac.get(i, 0));
            assert!(
                v < on_batch - 1.0,
                "CQL: Q({a}) = {v}, on the batch ≥ {on_batch}"
            );
            assert!(v < v_sac - 1.0, "Q({a}): CQL {v}, SAC {v_sac}");
        }
        let pi = cql.act(&s).get(0, 0);
        assert!((pi.abs() - 0.5).abs() < 0.15, "π = {pi}");
    }

    #[test]
    fn the_warm_up_clones_the_batch_by_maximum_likelihood() {
        // With α_H = 0 the warm-up maximises the likelihood of the bandit's
        // actions ±0.5 alone. In u = atanh(a) they are ±atanh(0.5), equally
        // often: the Gaussian's maximum-likelihood μ is 0 and σ atanh(0.5).
        let (dims, data) = testutil::two_armed();
        let config = CqlConfig {
            entropy_alpha: Some(0.0),
            bc_steps: Some(2000),
            // The critics do not enter the warm-up: as small as they go.
            n_actions: 1,
            hidden: vec![32, 32],
            policy_lr: 1e-3,
            ..CqlConfig::default()
        };
        let mut agent = Cql::new(config, dims, 0).unwrap();
        for _ in 0..2000 {
            agent.train(&data);
        }
        let s = Matrix::from_vec(1, 2, vec![0.3, -0.2]).unwrap();
        let out = agent.actor.net.forward(&[&s]);
        let (mu, sigma) = (out.get(0, 0), out.get(0, 1).exp());
        assert!(mu.abs() < 0.03, "μ = {mu}");
        let want = 0.5f32.atanh();
        assert!((sigma - want).abs() < 0.03, "σ = {sigma}, want {want}");
    }

    #[test]
    fn the_temperature_follows_the_entropy_target() {
        // A policy with more entropy than −dim(A) lowers α_H, one with less raises it.
        let mut agent = Cql::new(
            CqlConfig {
                hidden: vec![32, 32],
                ..CqlConfig::default()
            },
            DIMS,
            1,
        )
        .unwrap();
        let data = testutil::data();
        agent.train(&data);
        let lp: f64 = agent.policy.head.log_prob.iter().sum::<f64>() / 256.0;
        let moved = agent.log_alpha.value[0];
        // log π + H̄ < 0 (a wide initial policy): the gradient −mean is
        // positive and Adam's first step is −lr.
        assert!(lp - 2.0 < 0.0, "mean log π = {lp}");
        assert!((moved + 1e-4).abs() < 1e-8, "log α_H = {moved}");
    }

    #[test]
    fn the_max_backup_takes_each_critics_max_then_the_smaller() {
        // Two states, n = 3: max Q′₁ = [2, 5], max Q′₂ = [4, 1].
        let q1 = [1.0f32, 2.0, -3.0, 5.0, 0.0, 4.0];
        let q2 = [4.0f32, -1.0, 3.5, 0.5, 1.0, -2.0];
        let mut v = Vec::new();
        max_backup_values(&q1, &q2, 3, &mut v);
        assert_eq!(v, [2.0, 1.0]);
        // In the agent: with τ = 0 the target critics stay as they were,
        // and the target is r + not_done·γ·v from the backup's draws.
        let config = CqlConfig {
            max_backup: true,
            n_actions: 4,
            hidden: vec![32, 32],
            batch_size: 16,
            ..CqlConfig::default()
        };
        let mut agent = Cql::new(config, DIMS, 5).unwrap();
        agent.config.tau = 0.0;
        let data = testutil::data();
        for _ in 0..3 {
            agent.train(&data);
        }
        let b = agent.batch.clone();
        let mut s_n = Matrix::default();
        repeat_rows(&b.next_state, 4, &mut s_n);
        let inputs = [&s_n, &agent.backup.head.action];
        let q1 = agent.critic1.target().forward(&inputs).clone();
        let q2 = agent.critic2.target().forward(&inputs).clone();
        max_backup_values(q1.as_slice(), q2.as_slice(), 4, &mut v);
        for (i, v) in v.iter().enumerate() {
            let y = f64::from(b.reward.get(i, 0)) + f64::from(b.not_done.get(i, 0)) * 0.99 * v;
            assert_eq!(agent.target.get(i, 0), y as f32, "row {i}");
        }
        let both = CqlConfig {
            max_backup: true,
            backup_entropy: true,
            ..CqlConfig::default()
        };
        assert!(both.validate().is_err());
    }

    #[test]
    fn log_densities_are_on_the_unit_scale_whatever_the_bound() {
        // The same draws with bounds 1 and 3: the actions scale, the
        // log-densities (of a/m) are the same bits.
        let out = Matrix::from_fn(5, 4, |i, j| ((i * 4 + j) as f32 * 0.61).sin());
        let mut draws = [Draw::default(), Draw::default()];
        for (draw, m) in draws.iter_mut().zip([1.0, 3.0]) {
            let mut rng = rngs(7).0;
            draw.sample(&out, m, &mut rng);
        }
        let [one, three] = &draws;
        assert_eq!(one.head.log_prob, three.head.log_prob);
        for (a1, a3) in one
            .head
            .action
            .as_slice()
            .iter()
            .zip(three.head.action.as_slice())
        {
            assert!((3.0 * a1 - a3).abs() < 1e-6, "{a1} vs {a3}");
        }
    }

    #[test]
    fn deterministic_and_resumable() {
        let other = crate::Iql::new(crate::IqlConfig::default(), DIMS, 0).unwrap();
        // The warm-up ends after the checkpoint: the restored iteration
        // count decides when.
        let runs = [(None, None, false), (Some(1.0), Some(70), true)];
        for (lagrange_threshold, bc_steps, max_backup) in runs {
            let config = CqlConfig {
                lagrange_threshold,
                bc_steps,
                max_backup,
                hidden: vec![32, 32],
                batch_size: 32,
                ..CqlConfig::default()
            };
            testutil::check_determinism_and_checkpoints(
                |seed| Box::new(Cql::new(config.clone(), DIMS, seed).unwrap()),
                &other,
            );
        }
    }

    #[test]
    fn defaults_are_the_authors() {
        let c = CqlConfig::default();
        assert_eq!(
            (c.cql_alpha, c.lagrange_threshold, c.n_actions),
            (5.0, None, 10)
        );
        assert_eq!(
            (c.temperature, c.entropy_alpha, c.backup_entropy),
            (1.0, None, false)
        );
        assert_eq!((c.policy_lr, c.critic_lr, c.batch_size), (1e-4, 3e-4, 256));
        assert_eq!(
            (c.gamma, c.tau, c.hidden.as_slice()),
            (0.99, 0.005, &[256, 256, 256][..])
        );
        // No warm-up, and none written out: the configs of runs made before
        // the setting existed are still the default's.
        assert_eq!((c.bc_steps, c.max_backup), (None, false));
        let json = serde_json::to_value(&c).unwrap();
        assert!(json.get("bc_steps").is_none(), "{json}");
        assert!(json.get("max_backup").is_none(), "{json}");
        let e = Cql::new(CqlConfig { n_actions: 0, ..c }, DIMS, 0)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("n_actions"), "{e}");
    }
}
