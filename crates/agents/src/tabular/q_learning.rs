//! Plain Q-learning on a fixed batch: the update of Algorithm 1 with the
//! usual `max` over every action at `s'`. Pairs the batch never shows keep
//! their initial value and enter the bootstrap anyway, so the learned values
//! extrapolate from that initial value: the algorithm converges to the
//! optimum of the batch MDP `M_B` in which unseen pairs end in `s_init`
//! worth `q_init` (Theorem 1), not to `Q*_B`.

use rand::Rng;

use super::TabularError;
use super::mdp::{Batch, QTable, Transition};
use super::td::{Convergence, TdConfig, TdState};

/// Q-learning's hyperparameters (shared with BCQL).
pub type Config = TdConfig;

/// A plain Q-learning learner on one batch.
#[derive(Clone, Debug)]
pub struct QLearning {
    state: TdState,
}

impl QLearning {
    /// A learner with `Q ≡ config.q_init`, after validating `config`.
    pub fn new(config: Config, batch: Batch) -> Result<Self, TabularError> {
        Ok(Self {
            state: TdState::new(config, batch)?,
        })
    }

    /// `Q(s,a) ← (1 − α) Q(s,a) + α (r + γ max_{a'} Q(s',a'))`; returns `|ΔQ(s, a)|`.
    pub fn update(&mut self, t: &Transition) -> f64 {
        let v = value(&self.state.batch, &self.state.q, t.next_state);
        self.state.update(t, v)
    }

    /// Sweeps of uniformly drawn batch transitions until the largest change
    /// of a sweep is within the tolerance.
    pub fn train<R: Rng + ?Sized>(&mut self, rng: &mut R) -> Convergence {
        self.state.train(rng, value)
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

    /// The greedy policy `argmax_a Q(s, a)` over every action.
    pub fn policy(&self) -> Vec<Option<usize>> {
        self.state.q.greedy().into_iter().map(Some).collect()
    }
}

/// `max_{a'} Q(s', a')` over every action.
fn value(_batch: &Batch, q: &QTable, state: usize) -> f64 {
    q.max(state)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tabular::bcql::Bcql;
    use crate::tabular::mdp::{MaxOver, Mdp, RandomMdpConfig};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Figure 3: the unseen pairs stay at their initial value; from a low
    /// initial value the batch pairs reach the closed forms, from an
    /// optimistic one `c > 1/(1 − γ)` they extrapolate from it,
    /// `Q(s0,a1) = 1 + γc`, `Q(s1,a0) = γc`, and the greedy policy takes
    /// the unseen actions.
    #[test]
    fn figure3_extrapolates_from_initial_values() {
        for gamma in [0.5, 0.9, 0.99] {
            let d = 1.0 - gamma * gamma;
            let low = Config {
                gamma,
                q_init: 0.0,
                tolerance: 0.0,
                ..Config::default()
            };
            let mut q_low = QLearning::new(low, Batch::figure3()).unwrap();
            assert!(q_low.train(&mut ChaCha8Rng::seed_from_u64(0)).converged);
            assert!((q_low.q().get(0, 1) - 1.0 / d).abs() < 1e-9);
            assert!((q_low.q().get(1, 0) - gamma / d).abs() < 1e-9);
            assert_eq!((q_low.q().get(0, 0), q_low.q().get(1, 1)), (0.0, 0.0));
            assert_eq!(q_low.policy(), vec![Some(1), Some(0)]);

            let c = 2.0 / (1.0 - gamma);
            let high = Config { q_init: c, ..low };
            let mut q_high = QLearning::new(high, Batch::figure3()).unwrap();
            assert!(q_high.train(&mut ChaCha8Rng::seed_from_u64(0)).converged);
            assert!(
                (q_high.q().get(0, 1) - (1.0 + gamma * c)).abs() < 1e-9,
                "{:?}",
                q_high.q()
            );
            assert!((q_high.q().get(1, 0) - gamma * c).abs() < 1e-9);
            assert_eq!((q_high.q().get(0, 0), q_high.q().get(1, 1)), (c, c));
            assert_eq!(q_high.policy(), vec![Some(0), Some(1)]);
        }
    }

    /// Theorem 1: plain Q-learning converges to the optimum of `M_B` with
    /// unseen pairs worth `q_init`; from optimistic initial values that is
    /// far from `Q*_B`, where BCQL lands.
    #[test]
    fn converges_to_batch_mdp_but_not_to_batch_constrained_optimum() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mdp_config = RandomMdpConfig::default();
        let (gamma, optimistic) = (0.99, 200.0);
        let mut far = 0;
        for _ in 0..50 {
            let mdp = Mdp::random_deterministic(&mdp_config, &mut rng).unwrap();
            let batch = Batch::coherent(&mdp, 0, mdp_config.batch_action_prob, &mut rng).unwrap();
            let config = Config {
                gamma,
                q_init: optimistic,
                ..Config::default()
            };
            let mut q = QLearning::new(config, batch.clone()).unwrap();
            assert!(q.train(&mut rng).converged);
            let m_b = batch
                .optimal_q(gamma, MaxOver::AllActions, optimistic)
                .unwrap();
            assert!(batch.max_abs_diff(q.q(), &m_b) < 1e-6);
            let mut bcql = Bcql::new(config, batch.clone()).unwrap();
            bcql.train(&mut rng);
            let q_star_b = batch.optimal_q(gamma, MaxOver::BatchActions, 0.0).unwrap();
            assert!(batch.max_abs_diff(bcql.q(), &q_star_b) < 1e-6);
            let partial = (0..mdp.n_states())
                .any(|s| batch.has_state(s) && batch.actions_at(s).len() < mdp.n_actions());
            if partial && batch.max_abs_diff(q.q(), &q_star_b) > 1.0 {
                far += 1;
            }
        }
        assert!(
            far >= 45,
            "plain Q-learning far from Q*_B on only {far} of 50 MDPs"
        );
    }
}
