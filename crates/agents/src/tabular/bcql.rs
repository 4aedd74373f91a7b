//! Batch-Constrained Q-learning (BCQL, supplementary Algorithm 1): tabular
//! Q-learning on transitions drawn uniformly from a fixed batch, whose
//! bootstrap maximises only over actions the batch holds at `s'` (eq. 2).
//! On a deterministic MDP with a coherent batch it converges to `Q*_B`, the
//! value of the optimal batch-constrained policy (Theorem 4).

use rand::Rng;

use super::TabularError;
use super::mdp::{Batch, MaxOver, QTable, Transition};
use super::td::{Convergence, TdConfig, TdState};

/// BCQL's hyperparameters (shared with plain batch Q-learning).
pub type Config = TdConfig;

/// A BCQL learner on one batch.
#[derive(Clone, Debug)]
pub struct Bcql {
    state: TdState,
}

impl Bcql {
    /// A learner with `Q ≡ config.q_init`, after validating `config`.
    pub fn new(config: Config, batch: Batch) -> Result<Self, TabularError> {
        Ok(Self {
            state: TdState::new(config, batch)?,
        })
    }

    /// Eq. 2: `Q(s,a) ← (1 − α) Q(s,a) + α (r + γ max_{a' s.t. (s',a') ∈ B} Q(s',a'))`;
    /// returns `|ΔQ(s, a)|`.
    pub fn update(&mut self, t: &Transition) -> f64 {
        let v = value(
            &self.state.batch,
            &self.state.q,
            t.next_state,
            self.state.config.q_init,
        );
        self.state.update(t, v)
    }

    /// Algorithm 1: sweeps of uniformly drawn batch transitions until the
    /// largest change of a sweep is within the tolerance.
    pub fn train<R: Rng + ?Sized>(&mut self, rng: &mut R) -> Convergence {
        let q_init = self.state.config.q_init;
        self.state
            .train(rng, |batch, q, s| value(batch, q, s, q_init))
    }

    /// The learned table; pairs outside the batch hold `q_init`.
    pub fn q(&self) -> &QTable {
        &self.state.q
    }

    /// The batch.
    pub fn batch(&self) -> &Batch {
        &self.state.batch
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.state.config
    }

    /// The batch-constrained greedy policy `argmax_{a s.t. (s,a) ∈ B} Q(s, a)`;
    /// `None` at states outside the batch.
    pub fn policy(&self) -> Vec<Option<usize>> {
        self.state.batch.constrained_greedy(&self.state.q)
    }
}

/// `max_{a' s.t. (s',a') ∈ B} Q(s', a')`; a state without batch actions
/// (only in an incoherent batch) is worth `q_init`, as the `s_init` of the
/// batch MDP **(decision)**: eq. 2 leaves the empty max undefined.
fn value(batch: &Batch, q: &QTable, state: usize, q_init: f64) -> f64 {
    batch.bootstrap(q, state, MaxOver::BatchActions, q_init)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tabular::mdp::{Mdp, RandomMdpConfig};
    use crate::tabular::td::LearningRate;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn closed_forms(gamma: f64) -> (f64, f64) {
        (1.0 / (1.0 - gamma * gamma), gamma / (1.0 - gamma * gamma))
    }

    #[test]
    fn eq2_single_update_by_hand() {
        let config = Config {
            gamma: 0.9,
            learning_rate: LearningRate::Constant(0.5),
            q_init: 10.0,
            ..Config::default()
        };
        let mut bcql = Bcql::new(config, Batch::figure3()).unwrap();
        // (s0, a1, 1, s1): the only batch action at s1 is a0, Q(s1,a0) = 10;
        // the unseen Q(s1,a1) = 10 too, so make it differ first.
        bcql.state.q.set(1, 1, 100.0);
        let change = bcql.update(&Batch::figure3().transitions()[0]);
        let expected = 0.5 * 10.0 + 0.5 * (1.0 + 0.9 * 10.0);
        assert!((bcql.q().get(0, 1) - expected).abs() < 1e-12);
        assert!((change - (expected - 10.0).abs()).abs() < 1e-12);
    }

    /// Figure 3: BCQL's values at the batch pairs are the closed forms,
    /// whatever the (optimistic) initial value, and its policy stays in the batch.
    #[test]
    fn figure3_batch_pairs_match_closed_forms() {
        for gamma in [0.0, 0.5, 0.9, 0.99] {
            for q_init in [0.0, 2.0 / (1.0 - gamma), -50.0] {
                let config = Config {
                    gamma,
                    q_init,
                    tolerance: 0.0,
                    max_sweeps: 20_000,
                    ..Config::default()
                };
                let mut bcql = Bcql::new(config, Batch::figure3()).unwrap();
                let run = bcql.train(&mut ChaCha8Rng::seed_from_u64(1));
                assert!(run.converged, "{run:?}");
                let (v0, v1) = closed_forms(gamma);
                assert!(
                    (bcql.q().get(0, 1) - v0).abs() < 1e-9,
                    "γ {gamma} Q0 {q_init}: {:?}",
                    bcql.q()
                );
                assert!((bcql.q().get(1, 0) - v1).abs() < 1e-9);
                assert_eq!(bcql.q().get(0, 0), q_init, "unseen pairs are never updated");
                assert_eq!(bcql.q().get(1, 1), q_init);
                assert_eq!(bcql.policy(), vec![Some(1), Some(0)]);
            }
        }
    }

    /// Theorem 4: on random deterministic MDPs with coherent batches, BCQL
    /// converges to `Q*_B` from value iteration on the batch MDP, whatever
    /// the initial value; and (Theorem 2) its greedy policy's true values in
    /// the MDP are exactly what BCQL learned.
    #[test]
    fn theorem4_converges_to_batch_constrained_optimum() {
        let mdp_config = RandomMdpConfig::default();
        for seed in 0..100 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let gamma = [0.9, 0.99][seed as usize % 2];
            let mdp = Mdp::random_deterministic(&mdp_config, &mut rng).unwrap();
            let batch = Batch::coherent(&mdp, 0, mdp_config.batch_action_prob, &mut rng).unwrap();
            let q_star_b = batch.optimal_q(gamma, MaxOver::BatchActions, 0.0).unwrap();
            let alpha = [1.0, 0.5, 0.8][seed as usize % 3];
            let q_init = [0.0, 2.0 / (1.0 - gamma), -10.0][seed as usize / 3 % 3];
            let config = Config {
                gamma,
                learning_rate: LearningRate::Constant(alpha),
                q_init,
                ..Config::default()
            };
            let mut bcql = Bcql::new(config, batch.clone()).unwrap();
            assert!(bcql.train(&mut rng).converged);
            let error = batch.max_abs_diff(bcql.q(), &q_star_b);
            assert!(error < 1e-6, "seed {seed}: max |Q − Q*_B| = {error}");
            let policy = bcql.policy();
            let complete: Vec<usize> = policy.iter().map(|a| a.unwrap_or(0)).collect();
            let q_pi = mdp.policy_q(&complete, gamma).unwrap();
            for (s, a) in policy.iter().enumerate() {
                if let Some(a) = *a {
                    assert!(batch.contains(s, a));
                    assert!(
                        (q_pi.get(s, a) - bcql.q().get(s, a)).abs() < 1e-6,
                        "seed {seed}: ε_MDP ≠ 0"
                    );
                }
            }
        }
    }

    /// Theorem 1 on a stochastic batch: with Robbins-Monro rates BCQL
    /// approaches the optimum of the batch MDP with empirical `p_B`.
    #[test]
    fn stochastic_batch_with_decaying_rate() {
        let mdp = Mdp::new(
            2,
            2,
            vec![
                vec![(0, 0.5), (1, 0.5)],
                vec![(1, 1.0)],
                vec![(0, 1.0)],
                vec![(0, 0.3), (1, 0.7)],
            ],
            vec![1.0, 0.0, 0.5, 2.0],
            vec![false; 2],
        )
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut transitions = Vec::new();
        for _ in 0..20 {
            transitions.push(mdp.step(0, 0, &mut rng));
            transitions.push(mdp.step(1, 1, &mut rng));
        }
        let batch = Batch::new(2, 2, transitions).unwrap();
        let target = batch.optimal_q(0.5, MaxOver::BatchActions, 0.0).unwrap();
        let config = Config {
            gamma: 0.5,
            learning_rate: LearningRate::Visits { exponent: 0.6 },
            max_sweeps: 5_000,
            tolerance: 0.0,
            ..Config::default()
        };
        let mut bcql = Bcql::new(config, batch.clone()).unwrap();
        bcql.train(&mut rng);
        let error = batch.max_abs_diff(bcql.q(), &target);
        assert!(error < 0.05, "max |Q − Q*_B| = {error}");
    }
}
