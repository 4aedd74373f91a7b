//! Kernel-based reinforcement learning (Ormoneit & Sen, 2002) as the
//! supplementary §C writes it (eq. 6–7): the value of `(s, a)` is a
//! kernel-weighted average, over the batch transitions with action `a`, of
//! `r + γ V(s'_B)`, the weights normalised over those transitions:
//!
//! `Q(s,a) = Σ κ^a_τ(s, s^a_B) [r + γ V(s'_B)]`,
//! `κ^a_τ(s, s^a_B) = k_τ(s, s^a_B) / Σ k_τ(s, s̃^a_B)`, `k_τ(s, s') = φ(‖s − s'‖/τ)`,
//!
//! with `V(s'_B) = max_{a s.t. (s'_B, a) ∈ B} Q(s'_B, a)`. States live in a
//! feature space (one vector per state, Euclidean norm), so `Q(s, a)` is
//! defined at every state, seen or not: that is where KBRL extrapolates.

use super::mdp::{Batch, MaxOver, argmax, check_action, check_state};
use super::{TabularError, check_finite, check_gamma, check_tolerance};

/// The density φ of eq. 7.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// `φ(x) = exp(−x²/2)`: positive everywhere.
    Gaussian,
    /// `φ(x) = 1` for `x ≤ 1`, else 0: only samples within `τ` count.
    Box,
}

impl Kernel {
    /// `φ(x)`.
    pub fn phi(self, x: f64) -> f64 {
        libm::exp(self.log_phi(x))
    }

    /// `ln φ(x)` (−∞ outside the box), so that normalised Gaussian weights
    /// survive distances whose `φ` underflows.
    fn log_phi(self, x: f64) -> f64 {
        match self {
            Self::Gaussian => -0.5 * x * x,
            Self::Box if x <= 1.0 => 0.0,
            Self::Box => f64::NEG_INFINITY,
        }
    }
}

/// KBRL's hyperparameters (the paper gives no values; each default is a
/// **(decision)**).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// Discount γ (default 0.99, SPEC.md §2).
    pub gamma: f64,
    /// The density φ (default Gaussian).
    pub kernel: Kernel,
    /// Bandwidth τ of eq. 7 (default 1).
    pub bandwidth: f64,
    /// Which actions `V(s'_B)` maximises over (default
    /// [`MaxOver::BatchActions`], §C's definition, which gives the paper's
    /// Figure 3 values; [`MaxOver::AllActions`] is Ormoneit & Sen's
    /// original `max_a`, kernel estimates of unseen pairs included).
    pub max_over: MaxOver,
    /// Initial `V` of every state, and the value of a next state at which
    /// no action can be evaluated (default 0).
    pub v_init: f64,
    /// Budget of iterations (default 1 000 000).
    pub max_iterations: usize,
    /// Iteration stops once the largest `|ΔV|` is at most this (default 1e-12).
    pub tolerance: f64,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            gamma: 0.99,
            kernel: Kernel::Gaussian,
            bandwidth: 1.0,
            max_over: MaxOver::BatchActions,
            v_init: 0.0,
            max_iterations: 1_000_000,
            tolerance: 1e-12,
        }
    }
}

impl Config {
    /// Rejects γ outside [0, 1), a bandwidth that is not positive and
    /// finite, a non-finite `v_init`, zero iterations and a negative tolerance.
    pub fn validate(&self) -> Result<(), TabularError> {
        check_gamma(self.gamma)?;
        if !(self.bandwidth > 0.0 && self.bandwidth.is_finite()) {
            return Err(TabularError::Bandwidth(self.bandwidth));
        }
        check_finite("v_init", self.v_init)?;
        if self.max_iterations == 0 {
            return Err(TabularError::ZeroIterations("max_iterations"));
        }
        check_tolerance(self.tolerance)
    }
}

/// How the iteration ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KbrlConvergence {
    /// Iterations performed.
    pub iterations: usize,
    /// Whether the last iteration's largest `|ΔV|` was within the tolerance.
    pub converged: bool,
    /// The last iteration's largest `|ΔV|`.
    pub last_change: f64,
}

/// Normalised kernel weights `κ^a_τ(s, ·)` over the batch transitions of one action.
type Weights = Vec<(usize, f64)>;

/// A KBRL learner on one batch.
#[derive(Clone, Debug)]
pub struct Kbrl {
    config: Config,
    batch: Batch,
    features: Vec<Vec<f64>>,
    /// `V(s)` for every state; only batch next states are ever read.
    v: Vec<f64>,
}

impl Kbrl {
    /// A learner with `V ≡ config.v_init`; `features[s]` places state `s`
    /// in the space the kernel measures.
    pub fn new(
        config: Config,
        batch: Batch,
        features: Vec<Vec<f64>>,
    ) -> Result<Self, TabularError> {
        config.validate()?;
        if features.len() != batch.n_states() {
            return Err(TabularError::Length {
                what: "state features",
                expected: batch.n_states(),
                actual: features.len(),
            });
        }
        let dim = features[0].len();
        for (state, f) in features.iter().enumerate() {
            if f.len() != dim {
                return Err(TabularError::FeatureDimension {
                    state,
                    expected: dim,
                    actual: f.len(),
                });
            }
            for &x in f {
                check_finite("state feature", x)?;
            }
        }
        let v = vec![config.v_init; batch.n_states()];
        Ok(Self {
            config,
            batch,
            features,
            v,
        })
    }

    /// Eq. 7: the normalised weights of the batch transitions with action
    /// `a` at the point `x`; `None` if no such transition has positive weight.
    fn weights(&self, x: &[f64], action: usize) -> Option<Weights> {
        let log_k: Vec<(usize, f64)> = self
            .batch
            .transitions()
            .iter()
            .enumerate()
            .filter(|(_, t)| t.action == action)
            .map(|(j, t)| {
                (
                    j,
                    self.config
                        .kernel
                        .log_phi(distance(x, &self.features[t.state]) / self.config.bandwidth),
                )
            })
            .collect();
        let max = log_k
            .iter()
            .map(|&(_, l)| l)
            .fold(f64::NEG_INFINITY, f64::max);
        if max == f64::NEG_INFINITY {
            return None;
        }
        let mut w: Weights = log_k
            .into_iter()
            .map(|(j, l)| (j, libm::exp(l - max)))
            .filter(|&(_, k)| k > 0.0)
            .collect();
        let total: f64 = w.iter().map(|&(_, k)| k).sum();
        w.iter_mut().for_each(|(_, k)| *k /= total);
        Some(w)
    }

    /// Eq. 6 with the current `V`.
    fn backup(&self, weights: &Weights) -> f64 {
        weights
            .iter()
            .map(|&(j, kappa)| {
                let t = &self.batch.transitions()[j];
                kappa
                    * (t.reward
                        + if t.terminal {
                            0.0
                        } else {
                            self.config.gamma * self.v[t.next_state]
                        })
            })
            .sum()
    }

    /// Iterates §C's scheme until `V` stops changing: evaluate `Q(s'_B, a)`
    /// by eq. 6 at every batch next state `s'_B` for the actions `max_over`
    /// allows, then set `V(s'_B)` to their max.
    pub fn train(&mut self) -> KbrlConvergence {
        let mut next_states: Vec<usize> = self
            .batch
            .transitions()
            .iter()
            .filter(|t| !t.terminal)
            .map(|t| t.next_state)
            .collect();
        next_states.sort_unstable();
        next_states.dedup();
        let queries: Vec<(usize, Vec<Weights>)> = next_states
            .into_iter()
            .map(|s| {
                let candidates: Vec<usize> = match self.config.max_over {
                    MaxOver::BatchActions => self.batch.actions_at(s).to_vec(),
                    MaxOver::AllActions => (0..self.batch.n_actions()).collect(),
                };
                let weights = candidates
                    .into_iter()
                    .filter_map(|a| self.weights(&self.features[s], a))
                    .collect();
                (s, weights)
            })
            .collect();
        let mut v_new = self.v.clone();
        let mut last_change = f64::INFINITY;
        for iteration in 1..=self.config.max_iterations {
            last_change = 0.0;
            for (s, weights) in &queries {
                // eq. 6 for every allowed action at s'_B, then V(s'_B) = max.
                let value = weights
                    .iter()
                    .map(|w| self.backup(w))
                    .reduce(f64::max)
                    .unwrap_or(self.config.v_init);
                last_change = last_change.max((value - self.v[*s]).abs());
                v_new[*s] = value;
            }
            self.v.copy_from_slice(&v_new);
            if last_change <= self.config.tolerance {
                return KbrlConvergence {
                    iterations: iteration,
                    converged: true,
                    last_change,
                };
            }
        }
        KbrlConvergence {
            iterations: self.config.max_iterations,
            converged: false,
            last_change,
        }
    }

    /// Eq. 6 at an arbitrary point `x` of the feature space; `None` where no
    /// batch transition with action `a` has positive kernel weight.
    pub fn q_at(&self, x: &[f64], action: usize) -> Option<f64> {
        self.weights(x, action).map(|w| self.backup(&w))
    }

    /// Eq. 6 at state `s`, seen or unseen; `None` where no batch transition
    /// with action `a` has positive kernel weight.
    pub fn q(&self, state: usize, action: usize) -> Result<Option<f64>, TabularError> {
        check_state(state, self.batch.n_states())?;
        check_action(action, self.batch.n_actions())?;
        Ok(self.q_at(&self.features[state], action))
    }

    /// The greedy policy `argmax_a Q(s, a)` over the actions with a
    /// defined value (lowest action on ties); `None` where there is none.
    pub fn policy(&self) -> Vec<Option<usize>> {
        (0..self.batch.n_states())
            .map(|s| {
                argmax(
                    (0..self.batch.n_actions())
                        .filter_map(|a| self.q_at(&self.features[s], a).map(|q| (a, q))),
                )
            })
            .collect()
    }

    /// The batch.
    pub fn batch(&self) -> &Batch {
        &self.batch
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }
}

fn distance(x: &[f64], y: &[f64]) -> f64 {
    x.iter()
        .zip(y)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        .sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tabular::mdp::Transition;

    fn figure3(config: Config) -> Kbrl {
        let mut kbrl = Kbrl::new(config, Batch::figure3(), vec![vec![0.0], vec![1.0]]).unwrap();
        assert!(kbrl.train().converged);
        kbrl
    }

    fn q(kbrl: &Kbrl, s: usize, a: usize) -> Option<f64> {
        kbrl.q(s, a).unwrap()
    }

    /// §C, eq. 8: KBRL converges to the closed forms at the batch pairs and
    /// extrapolates `Q(·, a1) = 1/(1−γ²)`, `Q(·, a0) = γ/(1−γ²)` to the
    /// unseen ones: the degenerate policy "always a1".
    #[test]
    fn figure3_extrapolates_to_degenerate_policy() {
        for gamma in [0.5, 0.9, 0.99] {
            let d = 1.0 - gamma * gamma;
            for (kernel, bandwidth) in [
                (Kernel::Gaussian, 0.01),
                (Kernel::Gaussian, 1.0),
                (Kernel::Box, 1.0),
            ] {
                let kbrl = figure3(Config {
                    gamma,
                    kernel,
                    bandwidth,
                    ..Config::default()
                });
                for s in 0..2 {
                    assert!(
                        (q(&kbrl, s, 1).unwrap() - 1.0 / d).abs() < 1e-9,
                        "{kernel:?} τ {bandwidth}"
                    );
                    assert!((q(&kbrl, s, 0).unwrap() - gamma / d).abs() < 1e-9);
                }
                assert_eq!(kbrl.policy(), vec![Some(1), Some(1)]);
            }
        }
    }

    /// A box narrower than the distance between s0 and s1 cannot reach the
    /// unseen pairs: they have no value and the policy stays in the batch.
    #[test]
    fn narrow_box_does_not_extrapolate() {
        let gamma = 0.9;
        let kbrl = figure3(Config {
            gamma,
            kernel: Kernel::Box,
            bandwidth: 0.5,
            ..Config::default()
        });
        let d = 1.0 - gamma * gamma;
        assert!((q(&kbrl, 0, 1).unwrap() - 1.0 / d).abs() < 1e-9);
        assert!((q(&kbrl, 1, 0).unwrap() - gamma / d).abs() < 1e-9);
        assert_eq!((q(&kbrl, 0, 0), q(&kbrl, 1, 1)), (None, None));
        assert_eq!(kbrl.policy(), vec![Some(1), Some(0)]);
    }

    /// With Ormoneit & Sen's max over every action, the extrapolated
    /// `Q(s1, a1)` enters the bootstrap: `Q(·, a1) = 1/(1−γ)`, `Q(·, a0) = γ/(1−γ)`.
    #[test]
    fn max_over_all_actions_bootstraps_from_extrapolation() {
        let gamma = 0.9;
        let kbrl = figure3(Config {
            gamma,
            max_over: MaxOver::AllActions,
            ..Config::default()
        });
        for s in 0..2 {
            assert!((q(&kbrl, s, 1).unwrap() - 1.0 / (1.0 - gamma)).abs() < 1e-9);
            assert!((q(&kbrl, s, 0).unwrap() - gamma / (1.0 - gamma)).abs() < 1e-9);
        }
    }

    /// Eq. 7 by hand: two samples of a0 at x = 0 and x = 2 with rewards 1
    /// and 3, γ = 0 so Q is the weighted mean reward.
    #[test]
    fn eq7_weights_by_hand() {
        let t = |state, reward| Transition {
            state,
            action: 0,
            reward,
            next_state: state,
            terminal: true,
        };
        let batch = Batch::new(3, 1, vec![t(0, 1.0), t(2, 3.0)]).unwrap();
        let features = vec![vec![0.0], vec![1.0], vec![2.0]];
        let tau = 1.5;
        let config = Config {
            gamma: 0.0,
            bandwidth: tau,
            ..Config::default()
        };
        let mut kbrl = Kbrl::new(config, batch.clone(), features.clone()).unwrap();
        kbrl.train();
        assert!(
            (q(&kbrl, 1, 0).unwrap() - 2.0).abs() < 1e-12,
            "equidistant: equal weights"
        );
        let k = libm::exp(-0.5 * (2.0 / tau) * (2.0 / tau));
        let expected = (1.0 * 1.0 + 3.0 * k) / (1.0 + k);
        assert!((q(&kbrl, 0, 0).unwrap() - expected).abs() < 1e-12);
        let boxed = Kbrl::new(
            Config {
                kernel: Kernel::Box,
                ..config
            },
            batch,
            features,
        )
        .unwrap();
        assert_eq!(
            q(&boxed, 0, 0),
            Some(1.0),
            "the sample at distance 2 > τ is outside the box"
        );
        assert_eq!(boxed.q_at(&[10.0], 0), None);
    }

    #[test]
    fn validate_rejects_impossible_values() {
        let ok = Config::default();
        assert_eq!(ok.validate(), Ok(()));
        assert_eq!(
            Config {
                bandwidth: 0.0,
                ..ok
            }
            .validate(),
            Err(TabularError::Bandwidth(0.0))
        );
        assert_eq!(
            Config {
                bandwidth: -1.0,
                ..ok
            }
            .validate(),
            Err(TabularError::Bandwidth(-1.0))
        );
        assert_eq!(
            Config { gamma: 1.0, ..ok }.validate(),
            Err(TabularError::Gamma(1.0))
        );
        assert_eq!(
            Config {
                max_iterations: 0,
                ..ok
            }
            .validate(),
            Err(TabularError::ZeroIterations("max_iterations"))
        );
        assert!(Kbrl::new(ok, Batch::figure3(), vec![vec![0.0]]).is_err());
        assert!(Kbrl::new(ok, Batch::figure3(), vec![vec![0.0], vec![0.0, 1.0]]).is_err());
    }
}
