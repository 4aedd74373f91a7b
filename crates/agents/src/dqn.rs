//! Discretised DQN, supplementary §G (eq. 19–20): every action dimension
//! split independently into bins, one Q-value per (dimension, bin).
//!
//! Where the paper is silent **(decisions)**: bin centres are a linspace over
//! `[−max_action, max_action]` end points included; a batch action goes to
//! the nearest centre (ties to the upper bin); acting takes the first
//! highest bin; the value estimate averages Q over dimensions, as eq. 19 does.

use nn::{Activation, Checkpoint, Matrix};
use serde::{Deserialize, Serialize};

use crate::agent::{
    Agent, AgentError, AgentRng, Dims, Losses, MiniBatch, Sampler, check_header, config_json,
    load_rng, require, rngs, save_header, save_rng,
};
use crate::bcq::common_checks;
use crate::nets::{HIDDEN, Trained, check_hidden, check_lr, mlp};

const NAME: &str = "DQN";

/// Discretised DQN's hyperparameters; the defaults are SPEC.md §3's (the paper's).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DqnConfig {
    /// Bins per action dimension, their centres evenly spaced over
    /// `[−max_action, max_action]` end points included (10).
    pub bins: usize,
    /// γ: discount (0.99).
    pub gamma: f64,
    /// τ: Polyak rate of the target network (0.005).
    pub tau: f64,
    /// Mini-batch size (100).
    pub batch_size: usize,
    /// Adam learning rate of the Q-network (1e-3).
    pub lr: f64,
    /// Hidden widths of the Q-network (`[400, 300]`, the default architecture).
    pub hidden: Vec<usize>,
}

impl Default for DqnConfig {
    fn default() -> Self {
        DqnConfig {
            bins: 10,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 100,
            lr: 1e-3,
            hidden: HIDDEN.to_vec(),
        }
    }
}

impl DqnConfig {
    /// Checks every value.
    ///
    /// # Errors
    /// [`AgentError::Config`] naming the first impossible value.
    pub fn validate(&self) -> Result<(), AgentError> {
        require(
            self.bins >= 2,
            NAME,
            "bins",
            self.bins,
            "must be at least 2",
        )?;
        common_checks(NAME, self.gamma, self.tau, self.batch_size)?;
        check_lr(NAME, "lr", self.lr)?;
        check_hidden(NAME, &self.hidden)
    }
}

/// The discretisation of one action dimension: `bins` centres
/// `c_i = −max + i · 2·max/(bins − 1)` (a linspace over `[−max, max]`).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Bins {
    max_action: f64,
    centres: Vec<f32>,
}

impl Bins {
    /// `bins ≥ 2` centres over `[−max_action, max_action]`.
    pub(crate) fn new(bins: usize, max_action: f64) -> Self {
        let step = 2.0 * max_action / (bins - 1) as f64;
        let centres = (0..bins)
            .map(|i| (-max_action + i as f64 * step) as f32)
            .collect();
        Bins {
            max_action,
            centres,
        }
    }

    /// Number of bins.
    pub(crate) fn len(&self) -> usize {
        self.centres.len()
    }

    /// The bin of every element of `action` (`n × J`) into `out`, row-major.
    pub(crate) fn discretise(&self, action: &Matrix<f32>, out: &mut Vec<usize>) {
        out.clear();
        out.extend(action.as_slice().iter().map(|&a| self.index(a)));
    }

    /// Centre of bin `i`.
    pub(crate) fn centre(&self, i: usize) -> f32 {
        self.centres[i]
    }

    /// The bin whose centre is nearest to `a` (actions outside the range go
    /// to the end bins; a tie between two centres goes to the upper one).
    pub(crate) fn index(&self, a: f32) -> usize {
        let step = 2.0 * self.max_action / (self.len() - 1) as f64;
        let x = ((f64::from(a) + self.max_action) / step).round();
        x.clamp(0.0, (self.len() - 1) as f64) as usize
    }
}

/// Eq. 19: `y = r + not_done · γ · (1/J) Σ_j max_i Q'(s', a'_ij)` from the
/// target network's outputs `q_next` (`n × bins·J`, column `j·bins + i`).
pub(crate) fn dqn_target(
    q_next: &Matrix<f32>,
    reward: &Matrix<f32>,
    not_done: &Matrix<f32>,
    bins: usize,
    gamma: f64,
    y: &mut Matrix<f32>,
) {
    let dims = q_next.cols() / bins;
    let (gamma, inv_j) = (gamma as f32, 1.0 / dims as f32);
    y.resize(reward.rows(), 1);
    for r in 0..reward.rows() {
        let sum: f32 = q_next
            .row(r)
            .chunks_exact(bins)
            .map(|q| q.iter().copied().fold(f32::NEG_INFINITY, f32::max))
            .sum();
        y.set(
            r,
            0,
            reward.get(r, 0) + not_done.get(r, 0) * gamma * inv_j * sum,
        );
    }
}

/// Eq. 20 averaged over the batch: `(1/B) Σ_b Σ_j (y_b − Q(s_b, a_bj))²`, with
/// `bin[b·J + j]` the bin of the batch action in dimension j; writes its
/// gradient with respect to every output of `q` (`−2(y − Q)/B` at the chosen
/// bins, 0 elsewhere) into `grad`.
pub(crate) fn dqn_loss_grad(
    q: &Matrix<f32>,
    y: &Matrix<f32>,
    bin: &[usize],
    bins: usize,
    grad: &mut Matrix<f32>,
) -> f64 {
    let (rows, dims) = (q.rows(), q.cols() / bins);
    grad.resize(rows, q.cols());
    grad.fill(0.0);
    let scale = 2.0 / rows as f32;
    let mut loss = 0.0;
    for r in 0..rows {
        for j in 0..dims {
            let col = j * bins + bin[r * dims + j];
            let diff = y.get(r, 0) - q.get(r, col);
            loss += f64::from(diff) * f64::from(diff);
            grad.set(r, col, -scale * diff);
        }
    }
    loss / rows as f64
}

/// Discretised DQN: a Q-network `s ↦ Q(s, a_ij)` for every dimension j and
/// bin i, with a Polyak target.
pub struct Dqn {
    config: DqnConfig,
    dims: Dims,
    seed: u64,
    bins: Bins,
    q: Trained,
    rng: AgentRng,
    iterations: u64,
    // Buffers reused across iterations.
    batch: MiniBatch,
    bin: Vec<usize>,
    target: Matrix<f32>,
    grad: Matrix<f32>,
    actions: Matrix<f32>,
    values: Matrix<f32>,
    losses: Vec<(&'static str, f64)>,
}

impl Dqn {
    /// A freshly initialised discretised DQN for `dims`, seeded from `seed`.
    ///
    /// # Errors
    /// If the configuration is invalid.
    pub fn new(config: DqnConfig, dims: Dims, seed: u64) -> Result<Self, AgentError> {
        config.validate()?;
        let (mut init, rng, _) = rngs(seed);
        let out = config.bins * dims.action_dim;
        let net = mlp(
            NAME,
            &[(dims.state_dim, false)],
            &config.hidden,
            out,
            Activation::Identity,
            &mut init,
        )?;
        Ok(Dqn {
            bins: Bins::new(config.bins, dims.max_action),
            q: Trained::new(net, config.lr, 0.0, true),
            config,
            dims,
            seed,
            rng,
            iterations: 0,
            batch: MiniBatch::default(),
            bin: Vec::new(),
            target: Matrix::default(),
            grad: Matrix::default(),
            actions: Matrix::default(),
            values: Matrix::default(),
            losses: Vec::with_capacity(1),
        })
    }

    /// The configuration.
    pub fn dqn_config(&self) -> &DqnConfig {
        &self.config
    }

    /// Eq. 19's target for the current mini-batch into `self.target`.
    fn critic_target(&mut self) {
        let q_next = self.q.target().forward(&[&self.batch.next_state]);
        dqn_target(
            q_next,
            &self.batch.reward,
            &self.batch.not_done,
            self.config.bins,
            self.config.gamma,
            &mut self.target,
        );
    }
}

impl Agent for Dqn {
    fn name(&self) -> &'static str {
        NAME
    }

    fn iterations(&self) -> u64 {
        self.iterations
    }

    fn train(&mut self, sampler: &dyn Sampler) -> &Losses {
        sampler.sample(self.config.batch_size, &mut self.rng, &mut self.batch);
        self.bins.discretise(&self.batch.action, &mut self.bin);

        // eq. 19: target from the target network, averaged over dimensions.
        self.critic_target();
        // eq. 20: squared error at the batch action's bin in every dimension.
        let q = self.q.net.forward(&[&self.batch.state]);
        let loss = dqn_loss_grad(q, &self.target, &self.bin, self.config.bins, &mut self.grad);
        self.q.learn(&self.grad);
        self.q.soft_update(self.config.tau);

        self.iterations += 1;
        self.losses.clear();
        self.losses.push(("critic", loss));
        &self.losses
    }

    /// In every dimension, the centre of the bin of highest Q (the first on ties).
    fn act(&mut self, obs: &Matrix<f32>) -> &Matrix<f32> {
        let bins = self.config.bins;
        let q = self.q.net.forward(&[obs]);
        self.actions.resize(obs.rows(), self.dims.action_dim);
        for r in 0..obs.rows() {
            for (j, qj) in q.row(r).chunks_exact(bins).enumerate() {
                let best = (0..bins).fold(0, |b, i| if qj[i] > qj[b] { i } else { b });
                self.actions.set(r, j, self.bins.centre(best));
            }
        }
        &self.actions
    }

    /// The mean over dimensions j of `Q(s, a_ij)` at the bin nearest to the
    /// given action in each dimension **(decision)**: eq. 19 values a next
    /// state by the same average, so this is the quantity the network regresses.
    fn value(&mut self, state: &Matrix<f32>, action: &Matrix<f32>) -> Option<&Matrix<f32>> {
        self.bins.discretise(action, &mut self.bin);
        let (bins, dims) = (self.config.bins, self.dims.action_dim);
        let q = self.q.net.forward(&[state]);
        self.values.resize(state.rows(), 1);
        for r in 0..state.rows() {
            let sum: f32 = (0..dims)
                .map(|j| q.get(r, j * bins + self.bin[r * dims + j]))
                .sum();
            self.values.set(r, 0, sum / dims as f32);
        }
        Some(&self.values)
    }

    fn flops_per_iteration(&self) -> f64 {
        let b = self.config.batch_size;
        let net = &self.q.net;
        // Target network forward on s', Q-network forward and backward on s.
        2.0 * net.forward_flops(b) + net.backward_flops(b)
    }

    fn checkpoint(&self) -> Checkpoint {
        let mut ckpt = Checkpoint::new();
        save_header(&mut ckpt, self);
        self.q.save(&mut ckpt, "q");
        save_rng(&mut ckpt, "rng", &self.rng);
        ckpt
    }

    fn restore(&mut self, ckpt: &Checkpoint) -> Result<(), AgentError> {
        let iterations = check_header(ckpt, self)?;
        let rng = load_rng(ckpt, "rng")?;
        self.q.load(ckpt, "q")?;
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
    use crate::bench::random_transitions;
    use crate::testutil::{self, DIMS};

    fn small() -> DqnConfig {
        DqnConfig {
            hidden: vec![16, 12],
            ..DqnConfig::default()
        }
    }

    #[test]
    fn bins_are_a_linspace_and_actions_go_to_the_nearest() {
        let bins = Bins::new(10, 1.0);
        let expected = [
            -1.0,
            -0.777_777_8,
            -0.555_555_6,
            -0.333_333_3,
            -0.111_111_1,
            0.111_111_1,
            0.333_333_3,
            0.555_555_6,
            0.777_777_8,
            1.0,
        ];
        for (i, &c) in expected.iter().enumerate() {
            assert!(
                (bins.centre(i) - c).abs() < 1e-6,
                "centre {i}: {}",
                bins.centre(i)
            );
        }
        assert_eq!(bins.index(0.05), 5);
        assert!((bins.centre(bins.index(0.05)) - 0.111_111_1).abs() < 1e-6);
        assert_eq!(bins.index(-0.05), 4);
        assert_eq!(bins.index(-1.0), 0);
        assert_eq!(bins.index(1.0), 9);
        assert_eq!(bins.index(-0.9), 0);
        assert_eq!(bins.index(-0.88), 1);
        assert_eq!(bins.index(0.7), 8);
        assert_eq!(bins.index(3.0), 9);
        assert_eq!(bins.index(-3.0), 0);
        // Other ranges scale: max_action 2, 5 bins → centres −2, −1, 0, 1, 2.
        let wide = Bins::new(5, 2.0);
        assert_eq!(
            (0..5).map(|i| wide.centre(i)).collect::<Vec<_>>(),
            vec![-2.0, -1.0, 0.0, 1.0, 2.0]
        );
        assert_eq!(wide.index(0.4), 2);
        assert_eq!(wide.index(0.6), 3);
        assert_eq!(wide.index(-1.6), 0);
    }

    #[test]
    fn target_is_eq_19_from_the_target_network() {
        let data = random_transitions(DIMS, 200, 1);
        let mut agent = Dqn::new(small(), DIMS, 3).unwrap();
        // Train a little so that the target network differs from the online one.
        for _ in 0..20 {
            agent.train(&data);
        }
        let b = 4;
        agent.batch.resize(b, DIMS.state_dim, 2);
        agent.batch.next_state =
            Matrix::from_fn(b, DIMS.state_dim, |i, j| (i as f32 - j as f32) * 0.3);
        agent.batch.reward = Matrix::from_vec(b, 1, vec![0.5, -1.0, 2.0, 0.0]).unwrap();
        agent.batch.not_done = Matrix::from_vec(b, 1, vec![1.0, 0.0, 1.0, 1.0]).unwrap();
        agent.critic_target();
        let q_next = agent.q.target().forward(&[&agent.batch.next_state]).clone();
        let q_online = agent.q.net.forward(&[&agent.batch.next_state]).clone();
        assert_ne!(q_next, q_online);
        let gamma = 0.99f32;
        for i in 0..b {
            let row = q_next.row(i);
            let max0 = row[..10].iter().copied().fold(f32::MIN, f32::max);
            let max1 = row[10..].iter().copied().fold(f32::MIN, f32::max);
            let nd = agent.batch.not_done.get(i, 0);
            let y = agent.batch.reward.get(i, 0) + nd * gamma * 0.5 * (max0 + max1);
            assert!(
                (agent.target.get(i, 0) - y).abs() < 1e-6,
                "row {i}: {} vs {y}",
                agent.target.get(i, 0)
            );
        }
        // The terminal row is exactly its reward.
        assert_eq!(agent.target.get(1, 0), -1.0);
    }

    #[test]
    fn loss_gradient_matches_finite_differences() {
        let (rows, bins, dims) = (3, 4, 2);
        let mut q = Matrix::from_fn(rows, bins * dims, |i, j| ((i * 7 + j) as f32 * 0.9).sin());
        let y = Matrix::from_vec(rows, 1, vec![0.3, -0.2, 1.1]).unwrap();
        let bin = [0, 3, 2, 2, 1, 0];
        let mut grad = Matrix::default();
        let loss = dqn_loss_grad(&q, &y, &bin, bins, &mut grad);
        let by_hand: f64 = (0..rows)
            .map(|r| {
                (0..dims)
                    .map(|j| {
                        f64::from(y.get(r, 0) - q.get(r, j * bins + bin[r * dims + j])).powi(2)
                    })
                    .sum::<f64>()
            })
            .sum::<f64>()
            / rows as f64;
        assert!((loss - by_hand).abs() < 1e-9);
        let h = 1e-3;
        let mut scratch = Matrix::default();
        for k in 0..q.as_slice().len() {
            q.as_mut_slice()[k] += h;
            let up = dqn_loss_grad(&q, &y, &bin, bins, &mut scratch);
            q.as_mut_slice()[k] -= 2.0 * h;
            let down = dqn_loss_grad(&q, &y, &bin, bins, &mut scratch);
            q.as_mut_slice()[k] += h;
            let numeric = (up - down) / (2.0 * f64::from(h));
            assert!(
                (f64::from(grad.as_slice()[k]) - numeric).abs() < 1e-3,
                "element {k}"
            );
        }
        assert_eq!(
            grad.as_slice().iter().filter(|&&g| g != 0.0).count(),
            rows * dims
        );
    }

    #[test]
    fn one_step_reduces_the_loss_on_a_fixed_batch() {
        let data = random_transitions(DIMS, 100, 2);
        let mut agent = Dqn::new(
            DqnConfig {
                lr: 1e-4,
                ..small()
            },
            DIMS,
            4,
        )
        .unwrap();
        data.gather(0..100, &mut agent.batch);
        agent.bins.discretise(&agent.batch.action, &mut agent.bin);
        agent.critic_target();
        let q = agent.q.net.forward(&[&agent.batch.state]);
        let before = dqn_loss_grad(q, &agent.target, &agent.bin, 10, &mut agent.grad);
        agent.q.net.backward(&agent.grad);
        agent.q.opt.step(&mut agent.q.net);
        let q = agent.q.net.forward(&[&agent.batch.state]);
        let after = dqn_loss_grad(q, &agent.target, &agent.bin, 10, &mut agent.grad);
        assert!(after < before, "{after} ≥ {before}");
    }

    #[test]
    fn acts_with_bin_centres_and_values_the_discretised_action() {
        let mut agent = Dqn::new(small(), DIMS, 5).unwrap();
        let obs = Matrix::from_fn(6, DIMS.state_dim, |i, j| (i + j) as f32 * 0.2 - 0.5);
        let actions = agent.act(&obs).clone();
        let q = agent.q.net.forward(&[&obs]).clone();
        for r in 0..6 {
            for j in 0..2 {
                let i = agent.bins.index(actions.get(r, j));
                assert_eq!(agent.bins.centre(i), actions.get(r, j));
                let chosen = q.get(r, j * 10 + i);
                assert!(q.row(r)[j * 10..(j + 1) * 10].iter().all(|&v| v <= chosen));
            }
        }
        let a = Matrix::from_fn(6, 2, |i, j| {
            (i as f32 * 0.3 - 0.8) * if j == 0 { 1.0 } else { -1.0 }
        });
        let v = agent.value(&obs, &a).unwrap().clone();
        for r in 0..6 {
            let (i0, i1) = (agent.bins.index(a.get(r, 0)), agent.bins.index(a.get(r, 1)));
            let expected = 0.5 * (q.get(r, i0) + q.get(r, 10 + i1));
            assert!((v.get(r, 0) - expected).abs() < 1e-6);
        }
    }

    #[test]
    fn reproducible_and_resumable() {
        let other = crate::Bc::new(
            crate::BcConfig {
                hidden: vec![8],
                ..Default::default()
            },
            DIMS,
            0,
        )
        .unwrap();
        testutil::check_determinism_and_checkpoints(
            |seed| Box::new(Dqn::new(small(), DIMS, seed).unwrap()),
            &other,
        );
        let five_bins = Dqn::new(DqnConfig { bins: 5, ..small() }, DIMS, 0).unwrap();
        let err = Dqn::new(small(), DIMS, 0)
            .unwrap()
            .restore(&five_bins.checkpoint())
            .unwrap_err();
        assert!(matches!(err, AgentError::Mismatch(_)), "{err}");
    }

    #[test]
    fn defaults_are_the_papers() {
        let c = DqnConfig::default();
        assert_eq!(
            (c.bins, c.gamma, c.tau, c.batch_size, c.lr),
            (10, 0.99, 0.005, 100, 1e-3)
        );
        const HOPPER: Dims = Dims {
            state_dim: 11,
            action_dim: 3,
            max_action: 1.0,
        };
        let dqn = Dqn::new(c, HOPPER, 0).unwrap();
        assert_eq!(
            dqn.q
                .net
                .layers()
                .iter()
                .map(|l| (l.in_features(), l.out_features()))
                .collect::<Vec<_>>(),
            vec![(11, 400), (400, 300), (300, 30)],
            "(s,400) (400,300) (300,10·J)"
        );
    }

    #[test]
    fn invalid_configs_are_rejected() {
        for bad in [
            DqnConfig { bins: 1, ..small() },
            DqnConfig {
                gamma: 1.5,
                ..small()
            },
            DqnConfig { lr: 0.0, ..small() },
            DqnConfig {
                hidden: vec![],
                ..small()
            },
            DqnConfig {
                hidden: vec![4, 0],
                ..small()
            },
        ] {
            assert!(matches!(
                Dqn::new(bad, DIMS, 0),
                Err(AgentError::Config { .. })
            ));
        }
        let parsed: DqnConfig = serde_json::from_str(r#"{"bins": 7}"#).unwrap();
        assert_eq!(
            parsed,
            DqnConfig {
                bins: 7,
                ..DqnConfig::default()
            }
        );
        assert!(serde_json::from_str::<DqnConfig>(r#"{"bin": 7}"#).is_err());
    }
}
