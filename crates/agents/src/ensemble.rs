//! Uncertainty ensembles, supplementary §D.2 (eq. 9): N Q-networks trained
//! independently, and a policy that minimises their disagreement.
//!
//! Where the paper is silent **(decisions)**: the Q-targets bootstrap with the
//! current policy π at s' (no policy target network); σ is the unbiased
//! (N − 1) standard deviation, as `torch.std`, with a zero gradient where the
//! members agree exactly; the policy step uses a fresh mini-batch, drawn after
//! the N members' own; the Q-network targets are Polyak-updated after the
//! policy step; the reported critic loss is the members' mean MSE.

use nn::{Activation, Checkpoint, Float, Matrix};
use serde::{Deserialize, Serialize};

use crate::agent::{
    Agent, AgentError, AgentRng, Dims, Losses, MiniBatch, Sampler, check_header, config_json,
    load_rng, require, rngs, save_header, save_rng,
};
use crate::bcq::common_checks;
use crate::nets::{HIDDEN, Trained, check_hidden, check_lr, mlp};

const NAME: &str = "Ensemble";

/// The uncertainty ensemble's hyperparameters; the defaults are SPEC.md §2–3's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnsembleConfig {
    /// N: number of Q-networks (4; the paper's other variant uses 10).
    pub ensemble_size: usize,
    /// γ: discount (0.99).
    pub gamma: f64,
    /// τ: Polyak rate of every Q-network's target (0.005).
    pub tau: f64,
    /// Mini-batch size, of each Q-network's own batch and of the policy's (100).
    pub batch_size: usize,
    /// Adam learning rate of the policy π_φ (1e-3).
    pub actor_lr: f64,
    /// Adam learning rate of every Q-network (1e-3).
    pub critic_lr: f64,
    /// Hidden widths of the policy and every Q-network (`[400, 300]`, the
    /// default architecture).
    pub hidden: Vec<usize>,
}

impl Default for EnsembleConfig {
    fn default() -> Self {
        EnsembleConfig {
            ensemble_size: 4,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 100,
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            hidden: HIDDEN.to_vec(),
        }
    }
}

impl EnsembleConfig {
    /// Checks every value.
    ///
    /// # Errors
    /// [`AgentError::Config`] naming the first impossible value.
    pub fn validate(&self) -> Result<(), AgentError> {
        require(
            self.ensemble_size >= 2,
            NAME,
            "ensemble_size",
            self.ensemble_size,
            "must be at least 2 (a standard deviation needs two members)",
        )?;
        common_checks(NAME, self.gamma, self.tau, self.batch_size)?;
        check_lr(NAME, "actor_lr", self.actor_lr)?;
        check_lr(NAME, "critic_lr", self.critic_lr)?;
        check_hidden(NAME, &self.hidden)
    }
}

/// Eq. 9's objective: the mean over rows of the unbiased (N − 1) standard
/// deviation across the members' values `q[k]` (each `rows × 1`), as
/// `torch.std`. Writes its gradient with respect to every `q[k]` into
/// `grad[k]`: `∂σ/∂q_k = (q_k − q̄)/((N − 1) σ)`, divided by `rows`; where the
/// members agree exactly (σ = 0) the gradient is 0, a subgradient of σ there
/// (torch would give NaN).
pub(crate) fn ensemble_std_grad<T: Float>(q: &[Matrix<T>], grad: &mut [Matrix<T>]) -> f64 {
    let (n, rows) = (q.len(), q[0].rows());
    assert!(
        n >= 2 && grad.len() == n,
        "need two or more members and one gradient each"
    );
    grad.iter_mut().for_each(|g| g.resize(rows, 1));
    let mut total = 0.0;
    for r in 0..rows {
        let mean = q.iter().map(|q| q.get(r, 0).to_f64()).sum::<f64>() / n as f64;
        let var = q
            .iter()
            .map(|q| {
                let d = q.get(r, 0).to_f64() - mean;
                d * d
            })
            .sum::<f64>()
            / (n - 1) as f64;
        let sigma = var.sqrt();
        total += sigma;
        let scale = if sigma > 0.0 {
            1.0 / ((n - 1) as f64 * sigma * rows as f64)
        } else {
            0.0
        };
        for (g, q) in grad.iter_mut().zip(q) {
            g.set(r, 0, T::from_f64((q.get(r, 0).to_f64() - mean) * scale));
        }
    }
    total / rows as f64
}

/// The standard target-network Q target `y = r + not_done · γ · Q'(s', π(s'))`.
fn td_target(
    q_next: &Matrix<f32>,
    reward: &Matrix<f32>,
    not_done: &Matrix<f32>,
    gamma: f64,
    y: &mut Matrix<f32>,
) {
    let gamma = gamma as f32;
    y.resize(reward.rows(), 1);
    for r in 0..reward.rows() {
        y.set(
            r,
            0,
            reward.get(r, 0) + not_done.get(r, 0) * gamma * q_next.get(r, 0),
        );
    }
}

/// The uncertainty ensemble of §D.2: Q-networks Q_1 … Q_N on `[s, a]`, each
/// with its own target and optimiser, and a policy π_φ minimising their
/// standard deviation at its own action.
pub struct Ensemble {
    config: EnsembleConfig,
    dims: Dims,
    seed: u64,
    actor: Trained,
    critics: Vec<Trained>,
    rng: AgentRng,
    iterations: u64,
    // Buffers reused across iterations.
    batch: MiniBatch,
    next_action: Matrix<f32>,
    target: Matrix<f32>,
    grad: Matrix<f32>,
    pi: Matrix<f32>,
    q: Vec<Matrix<f32>>,
    q_grad: Vec<Matrix<f32>>,
    grad_a: Matrix<f32>,
    values: Matrix<f32>,
    losses: Vec<(&'static str, f64)>,
}

impl Ensemble {
    /// A freshly initialised ensemble for `dims` (the policy first, then the
    /// Q-networks in order), seeded from `seed`.
    ///
    /// # Errors
    /// If the configuration is invalid.
    pub fn new(config: EnsembleConfig, dims: Dims, seed: u64) -> Result<Self, AgentError> {
        config.validate()?;
        let (mut init, rng, _) = rngs(seed);
        let (s, a, n) = (dims.state_dim, dims.action_dim, config.ensemble_size);
        let head = Activation::ScaledTanh(dims.max_action);
        let actor = mlp(NAME, &[(s, false)], &config.hidden, a, head, &mut init)?;
        let critics = (0..n)
            .map(|_| {
                let net = mlp(
                    NAME,
                    &[(s, false), (a, true)],
                    &config.hidden,
                    1,
                    Activation::Identity,
                    &mut init,
                )?;
                Ok(Trained::new(net, config.critic_lr, 0.0, true))
            })
            .collect::<Result<Vec<_>, AgentError>>()?;
        Ok(Ensemble {
            actor: Trained::new(actor, config.actor_lr, 0.0, false),
            critics,
            config,
            dims,
            seed,
            rng,
            iterations: 0,
            batch: MiniBatch::default(),
            next_action: Matrix::default(),
            target: Matrix::default(),
            grad: Matrix::default(),
            pi: Matrix::default(),
            q: vec![Matrix::default(); n],
            q_grad: vec![Matrix::default(); n],
            grad_a: Matrix::default(),
            values: Matrix::default(),
            losses: Vec::with_capacity(2),
        })
    }

    /// The configuration.
    pub fn ensemble_config(&self) -> &EnsembleConfig {
        &self.config
    }

    /// One Q-network step of member `k` on `self.batch`; returns its MSE.
    fn critic_step(&mut self, k: usize) -> f64 {
        let b = &self.batch;
        // Bootstrap with the current policy's action at s' (§D.2; no policy target).
        self.next_action
            .copy_from(self.actor.net.forward(&[&b.next_state]));
        let critic = &mut self.critics[k];
        let q_next = critic.target().forward(&[&b.next_state, &self.next_action]);
        td_target(
            q_next,
            &b.reward,
            &b.not_done,
            self.config.gamma,
            &mut self.target,
        );
        let q = critic.net.forward(&[&b.state, &b.action]);
        let loss = nn::loss::mse_grad(q, &self.target, &mut self.grad);
        critic.learn(&self.grad);
        loss
    }

    /// One policy step of eq. 9 on the states of `self.batch`, the Q-networks
    /// held fixed; returns the mean standard deviation before the step.
    fn actor_step(&mut self) -> f64 {
        let s = &self.batch.state;
        self.pi.copy_from(self.actor.net.forward(&[s]));
        for (q, critic) in self.q.iter_mut().zip(&mut self.critics) {
            q.copy_from(critic.net.forward(&[s, &self.pi]));
        }
        let loss = ensemble_std_grad(&self.q, &mut self.q_grad);
        // ∂σ/∂a = Σ_k ∂σ/∂q_k · ∂Q_k/∂a, through each member's own last forward.
        for (k, (critic, g)) in self.critics.iter_mut().zip(&self.q_grad).enumerate() {
            let dq_da = &critic.net.backward_inputs(g)[1];
            if k == 0 {
                self.grad_a.copy_from(dq_da);
            } else {
                self.grad_a
                    .as_mut_slice()
                    .iter_mut()
                    .zip(dq_da.as_slice())
                    .for_each(|(a, &d)| *a += d);
            }
        }
        self.actor.learn(&self.grad_a);
        loss
    }
}

impl Agent for Ensemble {
    fn name(&self) -> &'static str {
        NAME
    }

    fn iterations(&self) -> u64 {
        self.iterations
    }

    /// Each Q-network in turn on its own mini-batch, then the policy on a
    /// fresh mini-batch **(decision: one the critics did not see, so that no
    /// member's training batch is favoured)**, then every Polyak update.
    fn train(&mut self, sampler: &dyn Sampler) -> &Losses {
        let (n, batch_size) = (self.config.ensemble_size, self.config.batch_size);
        let mut critic_loss = 0.0;
        for k in 0..n {
            sampler.sample(batch_size, &mut self.rng, &mut self.batch);
            critic_loss += self.critic_step(k);
        }
        sampler.sample(batch_size, &mut self.rng, &mut self.batch);
        // eq. 9: minimise the ensemble's standard deviation at (s, π(s)).
        let actor_loss = self.actor_step();
        for critic in &mut self.critics {
            critic.soft_update(self.config.tau);
        }
        self.iterations += 1;
        self.losses.clear();
        // The critic loss is the members' mean MSE, comparable across N.
        self.losses
            .extend([("critic", critic_loss / n as f64), ("actor", actor_loss)]);
        &self.losses
    }

    fn act(&mut self, obs: &Matrix<f32>) -> &Matrix<f32> {
        self.actor.net.forward(&[obs])
    }

    /// The ensemble mean `(1/N) Σ_k Q_k(s, a)`.
    fn value(&mut self, state: &Matrix<f32>, action: &Matrix<f32>) -> Option<&Matrix<f32>> {
        let inv_n = 1.0 / self.critics.len() as f32;
        self.values.resize(state.rows(), 1);
        self.values.fill(0.0);
        for critic in &mut self.critics {
            let q = critic.net.forward(&[state, action]);
            self.values
                .as_mut_slice()
                .iter_mut()
                .zip(q.as_slice())
                .for_each(|(v, &q)| *v += inv_n * q);
        }
        Some(&self.values)
    }

    fn flops_per_iteration(&self) -> f64 {
        let (b, n) = (self.config.batch_size, self.config.ensemble_size as f64);
        let (actor, critic) = (&self.actor.net, &self.critics[0].net);
        // Per member: π(s'), Q'_k(s', π(s')), Q_k forward and backward.
        n * (actor.forward_flops(b) + 2.0 * critic.forward_flops(b) + critic.backward_params_flops(b))
            // Policy step: π forward and backward, every Q_k forward and
            // backward to its input.
            + actor.forward_flops(b) + actor.backward_flops(b)
            + n * (critic.forward_flops(b) + critic.backward_inputs_flops(b))
    }

    fn checkpoint(&self) -> Checkpoint {
        let mut ckpt = Checkpoint::new();
        save_header(&mut ckpt, self);
        self.actor.save(&mut ckpt, "actor");
        for (k, critic) in self.critics.iter().enumerate() {
            critic.save(&mut ckpt, &format!("critic{k}"));
        }
        save_rng(&mut ckpt, "rng", &self.rng);
        ckpt
    }

    fn restore(&mut self, ckpt: &Checkpoint) -> Result<(), AgentError> {
        let iterations = check_header(ckpt, self)?;
        let rng = load_rng(ckpt, "rng")?;
        self.actor.load(ckpt, "actor")?;
        for (k, critic) in self.critics.iter_mut().enumerate() {
            critic.load(ckpt, &format!("critic{k}"))?;
        }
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
    use crate::bench::random_transitions;
    use crate::testutil::{self, DIMS};
    use nn::Parameters;
    use rand::{RngExt, SeedableRng};

    fn small() -> EnsembleConfig {
        EnsembleConfig {
            hidden: vec![16, 12],
            ..EnsembleConfig::default()
        }
    }

    fn column(values: &[f64]) -> Matrix<f64> {
        Matrix::from_vec(values.len(), 1, values.to_vec()).unwrap()
    }

    #[test]
    fn std_is_unbiased_and_its_gradient_matches_finite_differences() {
        // Row 0: q = 1, 2, 3, 4 → σ = √(5/3); row 1: all equal → σ = 0, gradient 0.
        let mut q = vec![
            column(&[1.0, 0.5, -0.3]),
            column(&[2.0, 0.5, 0.8]),
            column(&[3.0, 0.5, 0.1]),
            column(&[4.0, 0.5, 1.7]),
        ];
        let mut grad = vec![Matrix::default(); 4];
        let loss = ensemble_std_grad(&q, &mut grad);
        let row2 = [-0.3f64, 0.8, 0.1, 1.7];
        let mean2 = row2.iter().sum::<f64>() / 4.0;
        let sigma2 = (row2.iter().map(|x| (x - mean2).powi(2)).sum::<f64>() / 3.0).sqrt();
        assert!((loss - ((5.0f64 / 3.0).sqrt() + sigma2) / 3.0).abs() < 1e-12);
        assert!(grad.iter().all(|g| g.get(1, 0) == 0.0));
        let h = 1e-6;
        let mut scratch = vec![Matrix::default(); 4];
        for k in 0..4 {
            for r in [0, 2] {
                let x = q[k].get(r, 0);
                q[k].set(r, 0, x + h);
                let up = ensemble_std_grad(&q, &mut scratch);
                q[k].set(r, 0, x - h);
                let down = ensemble_std_grad(&q, &mut scratch);
                q[k].set(r, 0, x);
                let numeric = (up - down) / (2.0 * h);
                assert!(
                    (grad[k].get(r, 0) - numeric).abs() < 1e-7,
                    "member {k} row {r}"
                );
            }
        }
        // By hand for row 0: (q_k − 2.5)/(3 · √(5/3) · 3 rows).
        let expected = (1.0 - 2.5) / (3.0 * (5.0f64 / 3.0).sqrt() * 3.0);
        assert!((grad[0].get(0, 0) - expected).abs() < 1e-12);
    }

    /// The ensemble's mean standard deviation at (s, π(s)) on the current batch.
    fn policy_std(agent: &mut Ensemble) -> f64 {
        let s = &agent.batch.state;
        let pi = agent.actor.net.forward(&[s]).clone();
        let q: Vec<Matrix<f32>> = agent
            .critics
            .iter_mut()
            .map(|c| c.net.forward(&[s, &pi]).clone())
            .collect();
        ensemble_std_grad(&q, &mut vec![Matrix::default(); q.len()])
    }

    #[test]
    fn one_policy_step_with_frozen_critics_reduces_the_std() {
        let data = random_transitions(DIMS, 100, 4);
        let config = EnsembleConfig {
            actor_lr: 1e-4,
            ..small()
        };
        let mut agent = Ensemble::new(config, DIMS, 6).unwrap();
        data.gather(0..100, &mut agent.batch);
        let critics: Vec<_> = agent.critics.iter().map(|c| c.net.clone()).collect();
        let before = policy_std(&mut agent);
        let reported = agent.actor_step();
        let after = policy_std(&mut agent);
        assert_eq!(reported.to_bits(), before.to_bits());
        assert!(after < before, "{after} ≥ {before}");
        for (critic, frozen) in agent.critics.iter().zip(&critics) {
            for t in 0..frozen.num_tensors() {
                assert_eq!(
                    critic.net.tensor(t),
                    frozen.tensor(t),
                    "the Q-networks moved"
                );
            }
        }
    }

    #[test]
    fn the_policy_moves_to_where_the_ensemble_agrees() {
        // Every batch action is near a* = 0.6, rewards 1 and terminal: the
        // members learn Q ≈ 1 there and keep their own extrapolations elsewhere.
        let a_star = 0.6f32;
        let mut rng = AgentRng::seed_from_u64(3);
        let mut data = Transitions::new(2, 1);
        for _ in 0..500 {
            let s: Vec<f32> = (0..2).map(|_| rng.random_range(-1.0f32..1.0)).collect();
            let a = a_star + rng.random_range(-0.05f32..0.05);
            data.push(&s, &[a], 1.0, &s, false);
        }
        let dims = Dims {
            state_dim: 2,
            action_dim: 1,
            max_action: 1.0,
        };
        let config = EnsembleConfig {
            hidden: vec![32, 32],
            ..EnsembleConfig::default()
        };
        let mut agent = Ensemble::new(config, dims, 8).unwrap();
        let obs = Matrix::from_fn(100, 2, |i, j| ((i * 2 + j) as f32 * 0.83).sin());
        let distance = |agent: &mut Ensemble| {
            agent
                .act(&obs)
                .as_slice()
                .iter()
                .map(|&a| (a - a_star).abs())
                .sum::<f32>()
                / 100.0
        };
        let before = distance(&mut agent);
        let mut first_std = None;
        let mut last_std = 0.0;
        for _ in 0..1500 {
            let losses = agent.train(&data);
            last_std = losses[1].1;
            first_std.get_or_insert(last_std);
        }
        let after = distance(&mut agent);
        assert!(
            before > 0.3,
            "the untrained policy already acts near a*: {before}"
        );
        assert!(
            after < 0.1,
            "mean |π(s) − a*| = {after} (untrained {before})"
        );
        assert!(
            last_std < first_std.unwrap(),
            "std {last_std} (first {first_std:?})"
        );
    }

    #[test]
    fn value_is_the_ensemble_mean() {
        let mut agent = Ensemble::new(small(), DIMS, 2).unwrap();
        let s = Matrix::from_fn(5, DIMS.state_dim, |i, j| (i * j) as f32 * 0.1 - 0.2);
        let a = Matrix::from_fn(5, 2, |i, j| (i + j) as f32 * 0.15 - 0.4);
        let v = agent.value(&s, &a).unwrap().clone();
        let qs: Vec<Matrix<f32>> = agent
            .critics
            .iter_mut()
            .map(|c| c.net.forward(&[&s, &a]).clone())
            .collect();
        for r in 0..5 {
            let mean = qs.iter().map(|q| q.get(r, 0)).sum::<f32>() / 4.0;
            assert!((v.get(r, 0) - mean).abs() < 1e-6);
        }
    }

    #[test]
    fn reproducible_and_resumable() {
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
            |seed| Box::new(Ensemble::new(small(), DIMS, seed).unwrap()),
            &other,
        );
        let ten = || EnsembleConfig {
            ensemble_size: 10,
            ..small()
        };
        testutil::check_determinism_and_checkpoints(
            |seed| Box::new(Ensemble::new(ten(), DIMS, seed).unwrap()),
            &other,
        );
        let err = Ensemble::new(small(), DIMS, 0)
            .unwrap()
            .restore(&Ensemble::new(ten(), DIMS, 0).unwrap().checkpoint())
            .unwrap_err();
        assert!(matches!(err, AgentError::Mismatch(_)), "{err}");
    }

    #[test]
    fn defaults_are_the_papers() {
        let c = EnsembleConfig::default();
        assert_eq!(
            (c.ensemble_size, c.gamma, c.tau, c.batch_size),
            (4, 0.99, 0.005, 100)
        );
        assert_eq!((c.actor_lr, c.critic_lr), (1e-3, 1e-3));
        const HOPPER: Dims = Dims {
            state_dim: 11,
            action_dim: 3,
            max_action: 1.0,
        };
        let ens = Ensemble::new(c, HOPPER, 0).unwrap();
        assert_eq!(ens.critics.len(), 4);
        for critic in &ens.critics {
            assert_eq!(
                critic
                    .net
                    .layers()
                    .iter()
                    .map(|l| (l.in_features(), l.out_features()))
                    .collect::<Vec<_>>(),
                vec![(14, 400), (400, 300), (300, 1)]
            );
        }
        assert_ne!(
            ens.critics[0].net.tensor(0),
            ens.critics[1].net.tensor(0),
            "independent initialisations"
        );
        assert_eq!(
            ens.actor
                .net
                .layers()
                .iter()
                .map(|l| (l.in_features(), l.out_features()))
                .collect::<Vec<_>>(),
            vec![(11, 400), (400, 300), (300, 3)]
        );
        assert!(ens.actor.target.is_none(), "no policy target");
    }

    #[test]
    fn invalid_configs_are_rejected() {
        for bad in [
            EnsembleConfig {
                ensemble_size: 1,
                ..small()
            },
            EnsembleConfig {
                tau: 0.0,
                ..small()
            },
            EnsembleConfig {
                batch_size: 0,
                ..small()
            },
            EnsembleConfig {
                actor_lr: 0.0,
                ..small()
            },
            EnsembleConfig {
                critic_lr: f64::INFINITY,
                ..small()
            },
        ] {
            assert!(matches!(
                Ensemble::new(bad, DIMS, 0),
                Err(AgentError::Config { .. })
            ));
        }
    }
}
