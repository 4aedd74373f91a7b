//! Batch-Constrained deep Q-learning (BCQ), paper §4 and supplementary §G.

use nn::{Activation, Checkpoint, Matrix, Vae, VaeConfig};
use serde::{Deserialize, Serialize};

use crate::agent::{
    Agent, AgentError, AgentRng, Dims, Losses, MiniBatch, Sampler, check_batch_size, check_header,
    config_json, load_rng, repeat_rows, require, rngs, save_header, save_rng, split_rows,
    stack_rows,
};
use crate::nets::{Trained, default_mlp, negative_mean_grad, perturb};

const NAME: &str = "BCQ";

/// BCQ's hyperparameters; the defaults are SPEC.md §3's (the paper's).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BcqConfig {
    /// Φ: the perturbation ξ lies in `[−Φ·max_action, Φ·max_action]` (0.05).
    pub phi: f64,
    /// λ: weight of the min of the twin target critics in eq. 14 (0.75).
    pub lambda: f64,
    /// n: actions sampled from the VAE per next state in the target (10).
    pub n_target: usize,
    /// Actions sampled from the VAE per state when acting (10; the authors'
    /// later code uses 100).
    pub n_act: usize,
    /// γ: discount (0.99).
    pub gamma: f64,
    /// τ: Polyak rate of the target networks (0.005).
    pub tau: f64,
    /// Mini-batch size (100).
    pub batch_size: usize,
    /// Adam learning rate of the perturbation model ξ (1e-3).
    pub actor_lr: f64,
    /// Adam learning rate of the twin critics (1e-3).
    pub critic_lr: f64,
    /// Adam learning rate of the VAE (1e-3).
    pub vae_lr: f64,
    /// L2 weight decay of the VAE (0; 1e-3 in the small-scale runs of §D.3).
    pub vae_weight_decay: f64,
    /// Width of the VAE's two hidden layers (750).
    pub vae_hidden: usize,
    /// Latent dimension J of the VAE; 0 means 2 × action_dim (the paper's choice).
    pub latent_dim: usize,
}

impl Default for BcqConfig {
    fn default() -> Self {
        BcqConfig {
            phi: 0.05,
            lambda: 0.75,
            n_target: 10,
            n_act: 10,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 100,
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            vae_lr: 1e-3,
            vae_weight_decay: 0.0,
            vae_hidden: 750,
            latent_dim: 0,
        }
    }
}

impl BcqConfig {
    /// Checks every value.
    ///
    /// # Errors
    /// [`AgentError::Config`] naming the first impossible value.
    pub fn validate(&self) -> Result<(), AgentError> {
        require(
            self.phi > 0.0 && self.phi.is_finite(),
            NAME,
            "phi",
            self.phi,
            "must be positive",
        )?;
        require(
            (0.0..=1.0).contains(&self.lambda),
            NAME,
            "lambda",
            self.lambda,
            "must lie in [0, 1]",
        )?;
        require(
            self.n_target >= 1,
            NAME,
            "n_target",
            self.n_target,
            "must be at least 1",
        )?;
        require(
            self.n_act >= 1,
            NAME,
            "n_act",
            self.n_act,
            "must be at least 1",
        )?;
        common_checks(NAME, self.gamma, self.tau, self.batch_size)?;
        for (key, lr) in [
            ("actor_lr", self.actor_lr),
            ("critic_lr", self.critic_lr),
            ("vae_lr", self.vae_lr),
        ] {
            require(
                lr > 0.0 && lr.is_finite(),
                NAME,
                key,
                lr,
                "must be positive",
            )?;
        }
        require(
            self.vae_weight_decay >= 0.0 && self.vae_weight_decay.is_finite(),
            NAME,
            "vae_weight_decay",
            self.vae_weight_decay,
            "must be non-negative",
        )?;
        require(
            self.vae_hidden >= 1,
            NAME,
            "vae_hidden",
            self.vae_hidden,
            "must be at least 1",
        )
    }
}

/// γ ∈ [0, 1], τ ∈ (0, 1], batch in [1, 65536]: the checks every deep agent shares.
pub(crate) fn common_checks(
    agent: &'static str,
    gamma: f64,
    tau: f64,
    batch_size: usize,
) -> Result<(), AgentError> {
    require(
        (0.0..=1.0).contains(&gamma),
        agent,
        "gamma",
        gamma,
        "must lie in [0, 1]",
    )?;
    require(
        tau > 0.0 && tau <= 1.0,
        agent,
        "tau",
        tau,
        "must lie in (0, 1]",
    )?;
    check_batch_size(agent, batch_size)
}

/// BCQ: a perturbation model ξ_φ, twin critics Q_θ1, Q_θ2 with targets, and a VAE G_ω.
pub struct Bcq {
    config: BcqConfig,
    dims: Dims,
    seed: u64,
    actor: Trained,
    critic1: Trained,
    critic2: Trained,
    vae: Vae<f32>,
    vae_opt: nn::Adam<f32>,
    rng: AgentRng,
    act_rng: AgentRng,
    iterations: u64,
    // Buffers reused across iterations.
    batch: MiniBatch,
    next_rep: Matrix<f32>,
    states: Matrix<f32>,
    sampled_next: Matrix<f32>,
    perturbed: Matrix<f32>,
    next_q1: Matrix<f32>,
    target: Matrix<f32>,
    sampled: Matrix<f32>,
    mask: Matrix<f32>,
    grad: Matrix<f32>,
    grad_xi: Matrix<f32>,
    obs_rep: Matrix<f32>,
    actions: Matrix<f32>,
    losses: Vec<(&'static str, f64)>,
}

impl Bcq {
    /// A freshly initialised BCQ for `dims`, every generator seeded from `seed`.
    ///
    /// # Errors
    /// If the configuration is invalid.
    pub fn new(config: BcqConfig, dims: Dims, seed: u64) -> Result<Self, AgentError> {
        config.validate()?;
        let (mut init, rng, act_rng) = rngs(seed);
        let (s, a, max) = (dims.state_dim, dims.action_dim, dims.max_action);
        let xi_head = Activation::ScaledTanh(config.phi * max);
        let actor = default_mlp(NAME, &[(s, false), (a, false)], a, xi_head, &mut init)?;
        let critic1 = default_mlp(
            NAME,
            &[(s, false), (a, true)],
            1,
            Activation::Identity,
            &mut init,
        )?;
        let critic2 = default_mlp(
            NAME,
            &[(s, false), (a, true)],
            1,
            Activation::Identity,
            &mut init,
        )?;
        let latent_dim = if config.latent_dim == 0 {
            2 * a
        } else {
            config.latent_dim
        };
        let vae_config = VaeConfig {
            hidden: vec![config.vae_hidden; 2],
            latent_dim,
            ..VaeConfig::paper(s, a, max)
        };
        let vae = Vae::new(&vae_config, &mut init).map_err(|source| AgentError::Architecture {
            agent: NAME,
            source,
        })?;
        let vae_opt = nn::Adam::new(
            &vae,
            nn::AdamConfig::with_lr(config.vae_lr).weight_decay(config.vae_weight_decay),
        );
        Ok(Bcq {
            actor: Trained::new(actor, config.actor_lr, 0.0, true),
            critic1: Trained::new(critic1, config.critic_lr, 0.0, true),
            critic2: Trained::new(critic2, config.critic_lr, 0.0, true),
            vae,
            vae_opt,
            config,
            dims,
            seed,
            rng,
            act_rng,
            iterations: 0,
            batch: MiniBatch::default(),
            next_rep: Matrix::zeros(0, 0),
            states: Matrix::zeros(0, 0),
            sampled_next: Matrix::zeros(0, 0),
            perturbed: Matrix::zeros(0, 0),
            next_q1: Matrix::zeros(0, 0),
            target: Matrix::zeros(0, 0),
            sampled: Matrix::zeros(0, 0),
            mask: Matrix::zeros(0, 0),
            grad: Matrix::zeros(0, 0),
            grad_xi: Matrix::zeros(0, 0),
            obs_rep: Matrix::zeros(0, 0),
            actions: Matrix::zeros(0, 0),
            losses: Vec::with_capacity(4),
        })
    }

    /// The configuration.
    pub fn bcq_config(&self) -> &BcqConfig {
        &self.config
    }

    /// The VAE G_ω (for tests and diagnostics).
    pub fn vae_mut(&mut self) -> &mut Vae<f32> {
        &mut self.vae
    }

    /// The perturbed actions `clip(a + ξ_φ(s, a), ±max_action)` of the current
    /// perturbation model, for tests and diagnostics.
    pub fn perturb_actions(&mut self, s: &Matrix<f32>, a: &Matrix<f32>) -> &Matrix<f32> {
        let xi = self.actor.net.forward(&[s, a]);
        perturb(
            a,
            xi,
            self.dims.max_action as f32,
            &mut self.perturbed,
            None,
        );
        &self.perturbed
    }

    /// The actions G_ω samples for the `n` repetitions of each next state
    /// (eq. 14's target, into `self.sampled_next`) and for each state (the
    /// actor step, into `self.sampled`), decoded in one pass: the VAE does
    /// not change between the two uses (only the critics are stepped in
    /// between, and they draw no noise), and the latents are drawn in the
    /// order of the rows, next states first, so the generator yields exactly
    /// what two separate samplings at the two steps would.
    fn sample_actions(&mut self) {
        repeat_rows(
            &self.batch.next_state,
            self.config.n_target,
            &mut self.next_rep,
        );
        stack_rows(&[&self.next_rep, &self.batch.state], &mut self.states);
        let sampled = self.vae.decode(&self.states, &mut self.rng);
        split_rows(
            sampled,
            self.next_rep.rows(),
            &mut self.sampled_next,
            &mut self.sampled,
        );
    }

    /// Eq. 14's target for the current mini-batch into `self.target`:
    /// `y = r + not_done · γ · max_i [λ min_j Q'_j(s', ã_i) + (1 − λ) max_j Q'_j(s', ã_i)]`
    /// with `ã_i = clip(a_i + ξ'(s', a_i))`, `a_i ~ G_ω(s')` (`self.sampled_next`).
    fn critic_target(&mut self) {
        let c = &self.config;
        let (n, max) = (c.n_target, self.dims.max_action as f32);
        let sampled = &self.sampled_next;
        let xi = self.actor.target().predict(&[&self.next_rep, sampled]);
        perturb(sampled, xi, max, &mut self.perturbed, None);
        let q1 = self
            .critic1
            .target()
            .predict(&[&self.next_rep, &self.perturbed]);
        self.next_q1.copy_from(q1);
        let q2 = self
            .critic2
            .target()
            .predict(&[&self.next_rep, &self.perturbed]);
        soft_clipped_double_q_target(
            &self.next_q1,
            q2,
            &self.batch.reward,
            &self.batch.not_done,
            (n, c.lambda, c.gamma),
            &mut self.target,
        );
    }
}

/// Eq. 14 from the target critics' values at the `n` perturbed samples of
/// each next state (rows `i·n .. i·n + n` belong to transition `i`):
/// `y_i = r_i + not_done_i · γ · max_k [λ min(q1, q2) + (1 − λ) max(q1, q2)]`.
pub(crate) fn soft_clipped_double_q_target(
    q1: &Matrix<f32>,
    q2: &Matrix<f32>,
    reward: &Matrix<f32>,
    not_done: &Matrix<f32>,
    (n, lambda, gamma): (usize, f64, f64),
    y: &mut Matrix<f32>,
) {
    let (lambda, gamma) = (lambda as f32, gamma as f32);
    let rows = reward.rows();
    y.resize(rows, 1);
    for i in 0..rows {
        let soft_min = (i * n..(i + 1) * n)
            .map(|r| {
                let (a, b) = (q1.get(r, 0), q2.get(r, 0));
                lambda * a.min(b) + (1.0 - lambda) * a.max(b)
            })
            .fold(f32::NEG_INFINITY, f32::max);
        y.set(
            i,
            0,
            reward.get(i, 0) + not_done.get(i, 0) * gamma * soft_min,
        );
    }
}

impl Agent for Bcq {
    fn name(&self) -> &'static str {
        NAME
    }

    fn iterations(&self) -> u64 {
        self.iterations
    }

    fn train(&mut self, sampler: &dyn Sampler) -> &Losses {
        sampler.sample(self.config.batch_size, &mut self.rng, &mut self.batch);
        let max = self.dims.max_action as f32;

        // 1. VAE step, eq. 15–18.
        let vae_loss = self.vae.train_step(
            &self.batch.state,
            &self.batch.action,
            &mut self.rng,
            &mut self.vae_opt,
        );

        // 2. Critic step, eq. 14: both critics regress on the same target.
        self.sample_actions();
        self.critic_target();
        let mut critic_loss = 0.0;
        for critic in [&mut self.critic1, &mut self.critic2] {
            let q = critic.net.forward(&[&self.batch.state, &self.batch.action]);
            critic_loss += nn::loss::mse_grad(q, &self.target, &mut self.grad);
            critic.learn(&self.grad);
        }

        // 3. Actor step, eq. 13: maximise Q1(s, a + ξ(s, a)), a ~ G_ω(s)
        // detached (`self.sampled`, drawn with the target's samples).
        let xi = self.actor.net.forward(&[&self.batch.state, &self.sampled]);
        perturb(
            &self.sampled,
            xi,
            max,
            &mut self.perturbed,
            Some(&mut self.mask),
        );
        let q = self
            .critic1
            .net
            .forward(&[&self.batch.state, &self.perturbed]);
        let actor_loss = negative_mean_grad(q, &mut self.grad);
        let dq_da = &self.critic1.net.backward_inputs(&self.grad)[1];
        self.grad_xi.resize(dq_da.rows(), dq_da.cols());
        for ((g, &d), &m) in self
            .grad_xi
            .as_mut_slice()
            .iter_mut()
            .zip(dq_da.as_slice())
            .zip(self.mask.as_slice())
        {
            *g = d * m;
        }
        self.actor.learn(&self.grad_xi);

        // 4. Polyak updates of ξ', Q1', Q2'.
        let tau = self.config.tau;
        for trained in [&mut self.actor, &mut self.critic1, &mut self.critic2] {
            trained.soft_update(tau);
        }

        self.iterations += 1;
        self.losses.clear();
        self.losses.extend([
            ("vae", vae_loss.total),
            ("vae_recon", vae_loss.recon),
            ("critic", critic_loss),
            ("actor", actor_loss),
        ]);
        &self.losses
    }

    /// Samples `n_act` actions per state from G_ω, perturbs them with ξ_φ and
    /// takes the one of highest Q1.
    fn act(&mut self, obs: &Matrix<f32>) -> &Matrix<f32> {
        let (n, max) = (self.config.n_act, self.dims.max_action as f32);
        repeat_rows(obs, n, &mut self.obs_rep);
        let sampled = self.vae.decode(&self.obs_rep, &mut self.act_rng);
        let xi = self.actor.net.forward(&[&self.obs_rep, sampled]);
        perturb(sampled, xi, max, &mut self.perturbed, None);
        let q = self.critic1.net.forward(&[&self.obs_rep, &self.perturbed]);
        self.actions.resize(obs.rows(), self.dims.action_dim);
        for i in 0..obs.rows() {
            let best = (0..n)
                .max_by(|&x, &y| q.get(i * n + x, 0).total_cmp(&q.get(i * n + y, 0)))
                .unwrap_or(0);
            self.actions
                .row_mut(i)
                .copy_from_slice(self.perturbed.row(i * n + best));
        }
        &self.actions
    }

    fn value(&mut self, state: &Matrix<f32>, action: &Matrix<f32>) -> Option<&Matrix<f32>> {
        Some(self.critic1.net.forward(&[state, action]))
    }

    fn flops_per_iteration(&self) -> f64 {
        let (b, n) = (self.config.batch_size, self.config.n_target);
        let (enc, dec) = (self.vae.encoder(), self.vae.decoder());
        let (actor, critic) = (&self.actor.net, &self.critic1.net);
        // VAE step: encoder and decoder forward and backward.
        enc.forward_flops(b) + enc.backward_flops(b) + dec.forward_flops(b) + dec.backward_flops(b)
            // Target: decode n·b rows, ξ' and both Q' on them.
            + dec.forward_flops(n * b) + actor.forward_flops(n * b) + 2.0 * critic.forward_flops(n * b)
            // Critic step: both critics forward and backward (no input gradients).
            + 2.0 * (critic.forward_flops(b) + critic.backward_params_flops(b))
            // Actor step: decode, ξ forward and backward, Q1 forward and
            // backward to its input (∂Q/∂a; Q1's own gradients are not needed).
            + dec.forward_flops(b) + actor.forward_flops(b) + actor.backward_flops(b)
            + critic.forward_flops(b) + critic.backward_inputs_flops(b)
    }

    fn reference_flops_per_iteration(&self) -> Option<f64> {
        let (b, n) = (self.config.batch_size, self.config.n_target);
        let (enc, dec) = (self.vae.encoder(), self.vae.decoder());
        let (actor, critic) = (&self.actor.net, &self.critic1.net);
        // `BCQ.py`'s `train`, product by product. Its VAE step also takes
        // the decoder's input gradient over `[s, z]` whole; the target is
        // the same; each critic's backward takes its hidden input gradients.
        // Its actor step backpropagates into the decoder too (the sampled
        // actions are not detached) and takes Q1's weight gradients, and
        // the input gradients of ξ and Q1 over `[s, a]` whole.
        let vae = enc.forward_flops(b)
            + dec.forward_flops(b)
            + enc.autograd_backward_flops(b, false)
            + dec.autograd_backward_flops(b, true);
        let target = dec.forward_flops(n * b)
            + actor.forward_flops(n * b)
            + 2.0 * critic.forward_flops(n * b);
        let critics = 2.0 * (critic.forward_flops(b) + critic.autograd_backward_flops(b, false));
        let actor_step = dec.forward_flops(b)
            + actor.forward_flops(b)
            + critic.forward_flops(b)
            + critic.autograd_backward_flops(b, true)
            + actor.autograd_backward_flops(b, true)
            + dec.autograd_backward_flops(b, false);
        Some(vae + target + critics + actor_step)
    }

    fn checkpoint(&self) -> Checkpoint {
        let mut ckpt = Checkpoint::new();
        save_header(&mut ckpt, self);
        self.actor.save(&mut ckpt, "actor");
        self.critic1.save(&mut ckpt, "critic1");
        self.critic2.save(&mut ckpt, "critic2");
        ckpt.insert_params("vae", &self.vae);
        ckpt.insert_adam("vae.adam", &self.vae_opt, &self.vae);
        save_rng(&mut ckpt, "rng", &self.rng);
        save_rng(&mut ckpt, "act_rng", &self.act_rng);
        ckpt
    }

    fn restore(&mut self, ckpt: &Checkpoint) -> Result<(), AgentError> {
        let iterations = check_header(ckpt, self)?;
        let (rng, act_rng) = (load_rng(ckpt, "rng")?, load_rng(ckpt, "act_rng")?);
        self.actor.load(ckpt, "actor")?;
        self.critic1.load(ckpt, "critic1")?;
        self.critic2.load(ckpt, "critic2")?;
        ckpt.restore_params("vae", &mut self.vae)?;
        ckpt.restore_adam("vae.adam", &mut self.vae_opt, &self.vae)?;
        (self.rng, self.act_rng, self.iterations) = (rng, act_rng, iterations);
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

    fn small() -> BcqConfig {
        BcqConfig {
            vae_hidden: 64,
            ..BcqConfig::default()
        }
    }

    fn column(values: &[f32]) -> Matrix<f32> {
        Matrix::from_vec(values.len(), 1, values.to_vec()).unwrap()
    }

    #[test]
    fn eq14_target_by_hand() {
        // Two transitions, n = 2 samples each; λ = 0.75, γ = 0.9.
        let q1 = column(&[1.0, 5.0, 2.0, -1.0]);
        let q2 = column(&[3.0, 4.0, 2.0, 0.0]);
        let reward = column(&[1.0, 0.5]);
        let mut y = Matrix::zeros(0, 0);
        // Transition 0: samples give 0.75·1 + 0.25·3 = 1.5 and 0.75·4 + 0.25·5 = 4.25;
        // the max is 4.25, y = 1 + 0.9·4.25 = 4.825.
        // Transition 1, not done: 0.75·2 + 0.25·2 = 2 and 0.75·(−1) + 0.25·0 = −0.75;
        // y = 0.5 + 0.9·2 = 2.3. Terminal: y = r = 0.5.
        soft_clipped_double_q_target(
            &q1,
            &q2,
            &reward,
            &column(&[1.0, 1.0]),
            (2, 0.75, 0.9),
            &mut y,
        );
        assert!(
            (y.get(0, 0) - 4.825).abs() < 1e-5 && (y.get(1, 0) - 2.3).abs() < 1e-5,
            "{y:?}"
        );
        soft_clipped_double_q_target(
            &q1,
            &q2,
            &reward,
            &column(&[1.0, 0.0]),
            (2, 0.75, 0.9),
            &mut y,
        );
        assert!(
            (y.get(1, 0) - 0.5).abs() < 1e-6,
            "not_done masks the bootstrap"
        );
        // λ = 1 is the clipped double-Q minimum, λ = 0 the maximum.
        soft_clipped_double_q_target(
            &q1,
            &q2,
            &reward,
            &column(&[1.0, 1.0]),
            (2, 1.0, 1.0),
            &mut y,
        );
        assert!(
            (y.get(0, 0) - 5.0).abs() < 1e-6,
            "max_k min_j = max(1, 4) = 4, y = 1 + 4"
        );
        soft_clipped_double_q_target(
            &q1,
            &q2,
            &reward,
            &column(&[1.0, 1.0]),
            (2, 0.0, 1.0),
            &mut y,
        );
        assert!(
            (y.get(0, 0) - 6.0).abs() < 1e-6,
            "max_k max_j = 5, y = 1 + 5"
        );
    }

    #[test]
    fn perturbation_stays_within_phi_max_action() {
        let dims = Dims {
            max_action: 2.0,
            ..DIMS
        };
        let config = BcqConfig {
            phi: 0.05,
            ..small()
        };
        let mut bcq = Bcq::new(config, dims, 0).unwrap();
        let data = crate::bench::random_transitions(dims, 500, 1);
        for _ in 0..30 {
            bcq.train(&data);
        }
        let mut rng = AgentRng::seed_from_u64(3);
        let s = Matrix::from_fn(200, dims.state_dim, |_, _| rng.random_range(-3.0..3.0));
        let a = Matrix::from_fn(200, dims.action_dim, |_, _| rng.random_range(-2.0..2.0));
        let p = bcq.perturb_actions(&s, &a).clone();
        let mut moved = 0.0_f32;
        for (x, y) in a.as_slice().iter().zip(p.as_slice()) {
            assert!(
                (y - x).abs() <= 0.05 * 2.0 + 1e-6,
                "ξ = {} exceeds Φ·max_action",
                y - x
            );
            assert!(y.abs() <= 2.0);
            moved = moved.max((y - x).abs());
        }
        assert!(moved > 0.0, "the perturbation is not identically zero");
        let acted = bcq.act(&s);
        assert!(acted.as_slice().iter().all(|v| v.abs() <= 2.0));
    }

    #[test]
    fn one_decoding_pass_samples_what_two_would() {
        // `sample_actions` decodes the next states and the states together;
        // that must be what decoding them one after the other gives.
        let mut bcq = Bcq::new(BcqConfig::default(), DIMS, 0).unwrap();
        let mut rng = AgentRng::seed_from_u64(4);
        let mut states =
            |rows| Matrix::from_fn(rows, DIMS.state_dim, |_, _| rng.random_range(-1.0..1.0));
        let (next, now) = (states(1000), states(100));
        let (mut both, mut head, mut tail) = (
            Matrix::zeros(0, 0),
            Matrix::zeros(0, 0),
            Matrix::zeros(0, 0),
        );
        stack_rows(&[&next, &now], &mut both);
        let vae = bcq.vae_mut();
        let one = vae.decode(&both, &mut AgentRng::seed_from_u64(9)).clone();
        split_rows(&one, 1000, &mut head, &mut tail);
        let mut apart = AgentRng::seed_from_u64(9);
        assert_eq!(&head, vae.decode(&next, &mut apart));
        assert_eq!(&tail, vae.decode(&now, &mut apart));
    }

    #[test]
    fn vae_samples_stay_near_a_narrow_batch() {
        let mut rng = AgentRng::seed_from_u64(5);
        let mut data = Transitions::new(DIMS.state_dim, DIMS.action_dim);
        for _ in 0..1000 {
            let s: Vec<f32> = (0..DIMS.state_dim)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let a: Vec<f32> = vec![
                0.5 + rng.random_range(-0.02..0.02),
                -0.3 + rng.random_range(-0.02..0.02),
            ];
            data.push(&s, &a, 0.0, &s, true);
        }
        let mut bcq = Bcq::new(small(), DIMS, 0).unwrap();
        for _ in 0..400 {
            bcq.train(&data);
        }
        let s = Matrix::from_fn(500, DIMS.state_dim, |_, _| rng.random_range(-1.0..1.0));
        let mut act_rng = AgentRng::seed_from_u64(8);
        let sampled = bcq.vae_mut().decode(&s, &mut act_rng);
        for r in 0..sampled.rows() {
            let (x, y) = (sampled.get(r, 0), sampled.get(r, 1));
            assert!(
                (x - 0.5).abs() < 0.15 && (y + 0.3).abs() < 0.15,
                "sample ({x}, {y}) far from the batch"
            );
        }
    }

    #[test]
    fn acting_does_not_disturb_training() {
        let data = testutil::data();
        let mut a = Bcq::new(small(), DIMS, 4).unwrap();
        let mut b = Bcq::new(small(), DIMS, 4).unwrap();
        let obs = Matrix::from_fn(7, DIMS.state_dim, |i, j| (i * j) as f32 * 0.01);
        testutil::losses(&mut a, &data, 5);
        a.act(&obs);
        testutil::losses(&mut b, &data, 5);
        assert_eq!(
            testutil::losses(&mut a, &data, 5),
            testutil::losses(&mut b, &data, 5)
        );
    }

    #[test]
    fn deterministic_and_resumable() {
        let other = crate::Ddpg::new(crate::DdpgConfig::default(), DIMS, 0).unwrap();
        testutil::check_determinism_and_checkpoints(
            |seed| Box::new(Bcq::new(small(), DIMS, seed).unwrap()),
            &other,
        );
        // A checkpoint of another configuration is refused too.
        let bcq = Bcq::new(small(), DIMS, 0).unwrap();
        let mut wider = Bcq::new(
            BcqConfig {
                phi: 0.1,
                ..small()
            },
            DIMS,
            0,
        )
        .unwrap();
        assert!(wider.restore(&bcq.checkpoint()).is_err());
    }

    #[test]
    fn impossible_settings_are_named() {
        for (config, key) in [
            (
                BcqConfig {
                    phi: 0.0,
                    ..small()
                },
                "phi",
            ),
            (
                BcqConfig {
                    lambda: 1.5,
                    ..small()
                },
                "lambda",
            ),
            (
                BcqConfig {
                    n_target: 0,
                    ..small()
                },
                "n_target",
            ),
            (
                BcqConfig {
                    gamma: -0.1,
                    ..small()
                },
                "gamma",
            ),
            (
                BcqConfig {
                    tau: 0.0,
                    ..small()
                },
                "tau",
            ),
            (
                BcqConfig {
                    batch_size: 0,
                    ..small()
                },
                "batch_size",
            ),
            (
                BcqConfig {
                    vae_lr: f64::NAN,
                    ..small()
                },
                "vae_lr",
            ),
        ] {
            let err = Bcq::new(config, DIMS, 0)
                .err()
                .expect("rejected")
                .to_string();
            assert!(err.contains(key), "{err}");
        }
    }

    #[test]
    fn defaults_are_the_papers() {
        let c = BcqConfig::default();
        assert_eq!((c.phi, c.lambda, c.n_target, c.n_act), (0.05, 0.75, 10, 10));
        assert_eq!((c.gamma, c.tau, c.batch_size), (0.99, 0.005, 100));
        assert_eq!(
            (c.actor_lr, c.critic_lr, c.vae_lr, c.vae_hidden),
            (1e-3, 1e-3, 1e-3, 750)
        );
        let bcq = Bcq::new(
            c,
            Dims {
                state_dim: 11,
                action_dim: 3,
                max_action: 1.0,
            },
            0,
        )
        .unwrap();
        assert_eq!(bcq.vae.latent_dim(), 6, "J = 2 × action_dim");
    }
}
