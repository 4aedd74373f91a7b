//! TD3+BC (Fujimoto & Gu, "A Minimalist Approach to Offline Reinforcement
//! Learning", NeurIPS 2021): TD3 (Fujimoto et al. 2018) with a behavioural
//! cloning term in the actor's loss and states normalised by the batch's
//! statistics; nothing else of TD3 changes. The authors' code is
//! `sfujim/TD3_BC` (`TD3_BC.py`, `main.py`), whose defaults these are.

use detmath::StandardNormal;
use nn::{Activation, Checkpoint, Matrix};
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::agent::{
    Agent, AgentError, AgentRng, Dims, Losses, MiniBatch, Sampler, check_header, config_json,
    load_rng, require, rngs, save_header, save_rng,
};
use crate::bcq::common_checks;
use crate::nets::{Trained, check_hidden, check_lr, mlp};
use crate::state_norm::StateNorm;

const NAME: &str = "TD3+BC";

/// TD3+BC's hyperparameters; the defaults are the paper's (§5 and its
/// Table 5) and the authors' `main.py`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Td3BcConfig {
    /// α of eq. 3's λ = α / mean|Q(s, π(s))| (2.5; §5).
    pub alpha: f64,
    /// Normalise every state feature by the batch's mean and std + 1e-3 (true; §5).
    pub normalize_states: bool,
    /// σ of TD3's target policy smoothing, a fraction of max_action (0.2).
    pub policy_noise: f64,
    /// The smoothing noise is clipped to ±noise_clip·max_action (0.5).
    pub noise_clip: f64,
    /// d: the actor and every target are updated every d-th iteration (2).
    pub policy_freq: u64,
    /// γ: discount (0.99).
    pub gamma: f64,
    /// τ: Polyak rate of the target networks (0.005).
    pub tau: f64,
    /// Mini-batch size (256).
    pub batch_size: usize,
    /// Adam learning rate of the actor (3e-4).
    pub actor_lr: f64,
    /// Adam learning rate of both critics (3e-4).
    pub critic_lr: f64,
    /// Hidden widths of the actor and of each critic (`[256, 256]`).
    pub hidden: Vec<usize>,
}

impl Default for Td3BcConfig {
    fn default() -> Self {
        Td3BcConfig {
            alpha: 2.5,
            normalize_states: true,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_freq: 2,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 256,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            hidden: vec![256, 256],
        }
    }
}

impl Td3BcConfig {
    /// Checks every value.
    ///
    /// # Errors
    /// [`AgentError::Config`] naming the first impossible value.
    pub fn validate(&self) -> Result<(), AgentError> {
        require(
            self.alpha >= 0.0 && self.alpha.is_finite(),
            NAME,
            "alpha",
            self.alpha,
            "must be non-negative",
        )?;
        for (key, v) in [
            ("policy_noise", self.policy_noise),
            ("noise_clip", self.noise_clip),
        ] {
            require(
                v >= 0.0 && v.is_finite(),
                NAME,
                key,
                v,
                "must be non-negative",
            )?;
        }
        require(
            self.policy_freq >= 1,
            NAME,
            "policy_freq",
            self.policy_freq,
            "must be at least 1",
        )?;
        common_checks(NAME, self.gamma, self.tau, self.batch_size)?;
        check_lr(NAME, "actor_lr", self.actor_lr)?;
        check_lr(NAME, "critic_lr", self.critic_lr)?;
        check_hidden(NAME, &self.hidden)
    }
}

/// TD3+BC: an actor `s ↦ max_action·tanh(·)` and twin critics Q₁, Q₂ on
/// `[s, a]`, all with Polyak targets, over normalised states.
pub struct Td3Bc {
    config: Td3BcConfig,
    dims: Dims,
    seed: u64,
    actor: Trained,
    critic1: Trained,
    critic2: Trained,
    norm: Option<StateNorm>,
    rng: AgentRng,
    iterations: u64,
    actor_loss: f64,
    batch: MiniBatch,
    state: Matrix<f32>,
    next_state: Matrix<f32>,
    next_action: Matrix<f32>,
    q_next: Matrix<f32>,
    target: Matrix<f32>,
    policy_action: Matrix<f32>,
    grad: Matrix<f32>,
    dpi: Matrix<f32>,
    obs: Matrix<f32>,
    losses: Vec<(&'static str, f64)>,
}

impl Td3Bc {
    /// A freshly initialised TD3+BC for `dims`, every generator seeded from `seed`.
    ///
    /// # Errors
    /// If the configuration is invalid.
    pub fn new(config: Td3BcConfig, dims: Dims, seed: u64) -> Result<Self, AgentError> {
        config.validate()?;
        let (mut init, rng, _) = rngs(seed);
        let (s, a) = (dims.state_dim, dims.action_dim);
        let head = Activation::ScaledTanh(dims.max_action);
        let actor = mlp(NAME, &[(s, false)], &config.hidden, a, head, &mut init)?;
        let mut critic = || {
            let inputs = [(s, false), (a, true)];
            mlp(
                NAME,
                &inputs,
                &config.hidden,
                1,
                Activation::Identity,
                &mut init,
            )
        };
        let (critic1, critic2) = (critic()?, critic()?);
        Ok(Td3Bc {
            actor: Trained::new(actor, config.actor_lr, 0.0, true),
            critic1: Trained::new(critic1, config.critic_lr, 0.0, true),
            critic2: Trained::new(critic2, config.critic_lr, 0.0, true),
            norm: config.normalize_states.then(|| StateNorm::new(s)),
            config,
            dims,
            seed,
            rng,
            iterations: 0,
            actor_loss: 0.0,
            batch: MiniBatch::default(),
            state: Matrix::default(),
            next_state: Matrix::default(),
            next_action: Matrix::default(),
            q_next: Matrix::default(),
            target: Matrix::default(),
            policy_action: Matrix::default(),
            grad: Matrix::default(),
            dpi: Matrix::default(),
            obs: Matrix::default(),
            losses: Vec::with_capacity(2),
        })
    }

    /// `x` normalised (or copied, without normalisation) into `out`.
    fn normalise(norm: Option<&StateNorm>, x: &Matrix<f32>, out: &mut Matrix<f32>) {
        match norm {
            Some(norm) => norm.apply(x, out),
            None => out.copy_from(x),
        }
    }

    /// TD3's target (its eq. 15 with target policy smoothing, eq. 14):
    /// `y = r + not_done·γ·min_i Q'_i(s', clip(π'(s') + clip(ε, ±c), ±max))`,
    /// ε ~ N(0, σ²), σ and c scaled by max_action, drawn row by row from
    /// the training generator.
    fn critic_target(&mut self) {
        let max = self.dims.max_action;
        let (sigma, clip) = (self.config.policy_noise * max, self.config.noise_clip * max);
        let next = self.actor.target().forward(&[&self.next_state]);
        self.next_action.copy_from(next);
        for a in self.next_action.as_mut_slice() {
            let z: f64 = self.rng.sample(StandardNormal);
            let noise = (sigma * z).clamp(-clip, clip);
            *a = (f64::from(*a) + noise).clamp(-max, max) as f32;
        }
        let q1 = self
            .critic1
            .target()
            .forward(&[&self.next_state, &self.next_action]);
        self.q_next.copy_from(q1);
        let q2 = self
            .critic2
            .target()
            .forward(&[&self.next_state, &self.next_action]);
        let b = &self.batch;
        let gamma = self.config.gamma as f32;
        self.target.resize(b.len(), 1);
        for i in 0..b.len() {
            let q = self.q_next.get(i, 0).min(q2.get(i, 0));
            let y = b.reward.get(i, 0) + b.not_done.get(i, 0) * gamma * q;
            self.target.set(i, 0, y);
        }
    }

    /// The actor step of eq. 3: minimise `−λ·mean Q₁(s, π(s)) + mean (π(s) − a)²`
    /// with `λ = α / mean|Q₁(s, π(s))|` held constant (detached); returns the loss.
    fn actor_step(&mut self) -> f64 {
        let pi = self.actor.net.forward(&[&self.state]);
        self.policy_action.copy_from(pi);
        let q = self
            .critic1
            .net
            .forward(&[&self.state, &self.policy_action]);
        let lambda = lambda(self.config.alpha, q);
        let n = q.rows();
        let q_term = -lambda * q.as_slice().iter().map(|&v| f64::from(v)).sum::<f64>() / n as f64;
        self.grad.resize(n, 1);
        self.grad.fill((-lambda / n as f64) as f32);
        let dq_da = &self.critic1.net.backward_inputs(&self.grad)[1];
        // ∂/∂π of the BC term, F.mse_loss's 2(π − a)/(n·A), added to −λ ∂Q/∂a / n.
        self.dpi.copy_from(dq_da);
        let bc = nn::loss::mse(&self.policy_action, &self.batch.action);
        add_mse_grad(&self.policy_action, &self.batch.action, &mut self.dpi);
        self.actor.learn(&self.dpi);
        q_term + bc
    }
}

/// λ = α / mean|Q| (eq. 3), in f64; 0 for α = 0 (pure cloning, whatever Q is).
fn lambda(alpha: f64, q: &Matrix<f32>) -> f64 {
    if alpha == 0.0 {
        return 0.0;
    }
    let mean_abs = q
        .as_slice()
        .iter()
        .map(|&v| f64::from(v).abs())
        .sum::<f64>()
        / q.rows() as f64;
    alpha / mean_abs
}

/// `grad += 2(pred − target)/N`, N the number of elements: the gradient of
/// `mean((pred − target)²)`, with the same f32 operations as
/// [`nn::loss::mse_grad`].
fn add_mse_grad(pred: &Matrix<f32>, target: &Matrix<f32>, grad: &mut Matrix<f32>) {
    let scale = (2.0 / pred.as_slice().len().max(1) as f64) as f32;
    for ((g, &p), &t) in grad
        .as_mut_slice()
        .iter_mut()
        .zip(pred.as_slice())
        .zip(target.as_slice())
    {
        *g += scale * (p - t);
    }
}

impl Agent for Td3Bc {
    fn name(&self) -> &'static str {
        NAME
    }

    fn iterations(&self) -> u64 {
        self.iterations
    }

    fn train(&mut self, sampler: &dyn Sampler) -> &Losses {
        if let Some(norm) = &mut self.norm {
            norm.update(sampler);
        }
        sampler.sample(self.config.batch_size, &mut self.rng, &mut self.batch);
        Self::normalise(self.norm.as_ref(), &self.batch.state, &mut self.state);
        Self::normalise(
            self.norm.as_ref(),
            &self.batch.next_state,
            &mut self.next_state,
        );

        // Critics: both regress on the one clipped double-Q target.
        self.critic_target();
        let mut critic_loss = 0.0;
        for critic in [&mut self.critic1, &mut self.critic2] {
            let q = critic.net.forward(&[&self.state, &self.batch.action]);
            critic_loss += nn::loss::mse_grad(q, &self.target, &mut self.grad);
            critic.learn(&self.grad);
        }

        // Delayed policy updates: the actor and the targets every d-th iteration.
        self.iterations += 1;
        if self.iterations.is_multiple_of(self.config.policy_freq) {
            self.actor_loss = self.actor_step();
            let tau = self.config.tau;
            for trained in [&mut self.actor, &mut self.critic1, &mut self.critic2] {
                trained.soft_update(tau);
            }
        }
        self.losses.clear();
        // The actor's loss is that of its latest step, so that averages
        // over a window weigh every iteration alike.
        self.losses
            .extend([("critic", critic_loss), ("actor", self.actor_loss)]);
        &self.losses
    }

    fn act(&mut self, obs: &Matrix<f32>) -> &Matrix<f32> {
        Self::normalise(self.norm.as_ref(), obs, &mut self.obs);
        self.actor.net.forward(&[&self.obs])
    }

    fn value(&mut self, state: &Matrix<f32>, action: &Matrix<f32>) -> Option<&Matrix<f32>> {
        Self::normalise(self.norm.as_ref(), state, &mut self.obs);
        Some(self.critic1.net.forward(&[&self.obs, action]))
    }

    fn flops_per_iteration(&self) -> f64 {
        let b = self.config.batch_size;
        let (actor, critic) = (&self.actor.net, &self.critic1.net);
        // Target: π' and both Q' forward; both critics forward and backward;
        // every d-th iteration the actor step: π forward and backward, Q₁
        // forward and backward to its input.
        let every = actor.forward_flops(b)
            + 2.0 * critic.forward_flops(b)
            + 2.0 * (critic.forward_flops(b) + critic.backward_params_flops(b));
        let actor_step = actor.forward_flops(b)
            + actor.backward_params_flops(b)
            + critic.forward_flops(b)
            + critic.backward_inputs_flops(b);
        every + actor_step / self.config.policy_freq as f64
    }

    fn checkpoint(&self) -> Checkpoint {
        let mut ckpt = Checkpoint::new();
        save_header(&mut ckpt, self);
        self.actor.save(&mut ckpt, "actor");
        self.critic1.save(&mut ckpt, "critic1");
        self.critic2.save(&mut ckpt, "critic2");
        if let Some(norm) = &self.norm {
            norm.save(&mut ckpt, "state_norm");
        }
        ckpt.set_metadata("actor_loss", format!("{:016x}", self.actor_loss.to_bits()));
        save_rng(&mut ckpt, "rng", &self.rng);
        ckpt
    }

    fn restore(&mut self, ckpt: &Checkpoint) -> Result<(), AgentError> {
        let iterations = check_header(ckpt, self)?;
        let rng = load_rng(ckpt, "rng")?;
        let actor_loss = ckpt
            .metadata("actor_loss")
            .and_then(|h| u64::from_str_radix(h, 16).ok())
            .map(f64::from_bits)
            .ok_or_else(|| AgentError::Mismatch("actor loss missing or malformed".into()))?;
        self.actor.load(ckpt, "actor")?;
        self.critic1.load(ckpt, "critic1")?;
        self.critic2.load(ckpt, "critic2")?;
        if let Some(norm) = &mut self.norm {
            norm.load(ckpt, "state_norm")?;
        }
        (self.rng, self.iterations, self.actor_loss) = (rng, iterations, actor_loss);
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
    use crate::testutil::{self, DIMS, params};

    /// One state, terminal after one step, actions uniform on [−1, 1] and
    /// r(a) = scale·(1 − (a − 0.4)²); `n` iterations.
    fn bandit(config: Td3BcConfig, scale: f32, n: usize) -> (Td3Bc, Transitions) {
        let (dims, data) = testutil::one_state((0..201).map(|i| {
            let a = -1.0 + i as f32 / 100.0;
            (a, scale * (1.0 - (a - 0.4) * (a - 0.4)))
        }));
        let mut agent = Td3Bc::new(config, dims, 0).unwrap();
        for _ in 0..n {
            agent.train(&data);
        }
        (agent, data)
    }

    #[test]
    fn the_policy_settles_where_q_and_cloning_balance() {
        // With Q(a) = 1 − (a − 0.4)² learnt and the data's actions of mean 0,
        // eq. 3's loss −λQ(π) + mean (π − a)² is least where
        // 2λ(π − 0.4) + 2π = 0, π* = 0.4λ/(1 + λ), λ = α/|Q(π*)|. A missing
        // term or a wrong sign puts π at 0, 0.4 or beyond. With rewards ten
        // times larger λ is ten times smaller and π* the same; λ = α
        // instead would put it at 0.385.
        let alpha = 2.5;
        let small = Td3BcConfig {
            hidden: vec![64, 64],
            ..Td3BcConfig::default()
        };
        let mut want = 0.3;
        for _ in 0..50 {
            let lambda = alpha / (1.0 - (want - 0.4) * (want - 0.4));
            want = 0.4 * lambda / (1.0 + lambda);
        }
        let s = Matrix::from_vec(1, 2, vec![0.3, -0.2]).unwrap();
        let (mut ten, _) = bandit(small.clone(), 10.0, 4000);
        let pi = f64::from(ten.act(&s).get(0, 0));
        assert!(
            (pi - want).abs() < 0.01,
            "rewards × 10: π = {pi}, want {want:.3}"
        );
        let (mut agent, _) = bandit(small.clone(), 1.0, 4000);
        let pi = f64::from(agent.act(&s).get(0, 0));
        assert!((pi - want).abs() < 0.01, "π = {pi}, want {want:.3}");
        // The critic learnt r.
        let states = Matrix::from_fn(3, 2, |_, j| [0.3, -0.2][j]);
        let actions = Matrix::from_vec(3, 1, vec![-0.5, 0.0, 0.4]).unwrap();
        let q = agent.value(&states, &actions).unwrap().clone();
        for (i, a) in [-0.5f32, 0.0, 0.4].into_iter().enumerate() {
            let r = 1.0 - (a - 0.4) * (a - 0.4);
            assert!(
                (q.get(i, 0) - r).abs() < 0.05,
                "Q(s, {a}) = {}",
                q.get(i, 0)
            );
        }
        // α = 0 is behavioural cloning: π goes to the data's mean action, 0.
        let (mut bc, _) = bandit(
            Td3BcConfig {
                alpha: 0.0,
                ..small
            },
            1.0,
            2000,
        );
        let pi = bc
            .act(&Matrix::from_vec(1, 2, vec![0.3, -0.2]).unwrap())
            .get(0, 0);
        assert!(pi.abs() < 0.03, "α = 0: π = {pi}");
    }

    #[test]
    fn with_alpha_zero_the_actor_step_is_exactly_a_cloning_step_every_d_iterations() {
        let config = Td3BcConfig {
            alpha: 0.0,
            policy_freq: 3,
            ..Td3BcConfig::default()
        };
        let mut agent = Td3Bc::new(config, DIMS, 4).unwrap();
        let data = testutil::data();
        for it in 1..=6u64 {
            let mut actor = agent.actor.clone();
            let critic_target = params(agent.critic1.target());
            agent.train(&data);
            if it % 3 != 0 {
                assert_eq!(
                    params(&agent.actor.net),
                    params(&actor.net),
                    "iteration {it}"
                );
                assert_eq!(
                    params(agent.critic1.target()),
                    critic_target,
                    "iteration {it}"
                );
                continue;
            }
            // By hand: MSE(π(s), a) on the same normalised states, one Adam step.
            let pi = actor.net.forward(&[&agent.state]);
            let mut grad = Matrix::default();
            nn::loss::mse_grad(pi, &agent.batch.action, &mut grad);
            actor.learn(&grad);
            assert_eq!(
                params(&agent.actor.net),
                params(&actor.net),
                "iteration {it}"
            );
            assert_ne!(params(agent.critic1.target()), critic_target);
        }
    }

    #[test]
    fn the_target_smooths_clips_and_takes_the_min_of_twin_critics() {
        // Iteration 1 steps neither the actor nor a target, so the target
        // networks after it are those the target was computed with.
        let mut agent = Td3Bc::new(Td3BcConfig::default(), DIMS, 2).unwrap();
        let data = testutil::data();
        let mut rng = agent.rng.clone();
        agent.train(&data);
        let mut b = MiniBatch::default();
        data.sample(256, &mut rng, &mut b);
        assert_eq!(b.state.as_slice(), agent.batch.state.as_slice());
        let next = agent.actor.target().forward(&[&agent.next_state]).clone();
        let mut actions = next.clone();
        for a in actions.as_mut_slice() {
            let z: f64 = rng.sample(StandardNormal);
            *a = (f64::from(*a) + (0.2 * z).clamp(-0.5, 0.5)).clamp(-1.0, 1.0) as f32;
        }
        assert_eq!(actions.as_slice(), agent.next_action.as_slice());
        let moved = actions.as_slice().iter().zip(next.as_slice());
        assert!(moved.clone().all(|(a, p)| (a - p).abs() <= 0.5));
        assert!(moved.filter(|(a, p)| a != p).count() > 400);
        let inputs = [&agent.next_state, &actions];
        let q1 = agent.critic1.target().forward(&inputs).clone();
        let q2 = agent.critic2.target().forward(&inputs).clone();
        let mut took_each = [false, false];
        for i in 0..b.len() {
            let (q1, q2) = (q1.get(i, 0), q2.get(i, 0));
            took_each[usize::from(q2 < q1)] = true;
            let y = b.reward.get(i, 0) + b.not_done.get(i, 0) * 0.99 * q1.min(q2);
            assert_eq!(y.to_bits(), agent.target.get(i, 0).to_bits(), "row {i}");
        }
        assert_eq!(
            took_each,
            [true, true],
            "both critics are the min somewhere"
        );
    }

    #[test]
    fn deterministic_and_resumable() {
        let other = crate::Ddpg::new(crate::DdpgConfig::default(), DIMS, 0).unwrap();
        for normalize_states in [true, false] {
            let config = Td3BcConfig {
                normalize_states,
                hidden: vec![32, 32],
                ..Td3BcConfig::default()
            };
            testutil::check_determinism_and_checkpoints(
                |seed| Box::new(Td3Bc::new(config.clone(), DIMS, seed).unwrap()),
                &other,
            );
        }
    }

    #[test]
    fn resumable_while_the_batch_grows() {
        let config = Td3BcConfig {
            hidden: vec![16, 16],
            batch_size: 32,
            ..Td3BcConfig::default()
        };
        testutil::check_resume_on_a_growing_batch(|seed| {
            Box::new(Td3Bc::new(config.clone(), DIMS, seed).unwrap())
        });
    }

    #[test]
    fn defaults_are_the_papers() {
        let c = Td3BcConfig::default();
        assert_eq!((c.alpha, c.normalize_states), (2.5, true));
        assert_eq!((c.policy_noise, c.noise_clip, c.policy_freq), (0.2, 0.5, 2));
        assert_eq!((c.actor_lr, c.critic_lr, c.batch_size), (3e-4, 3e-4, 256));
        assert_eq!(
            (c.gamma, c.tau, c.hidden.as_slice()),
            (0.99, 0.005, &[256, 256][..])
        );
        let e = Td3Bc::new(Td3BcConfig { alpha: -1.0, ..c }, DIMS, 0)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("alpha"), "{e}");
    }
}
