//! The sample-based update both BCQL (eq. 2) and plain batch Q-learning
//! apply, `Q(s,a) ← (1 − α) Q(s,a) + α (r + γ V(s'))`, and the hyperparameters
//! they share; they differ only in the max that gives `V(s')`.

use rand::Rng;
use rand::seq::SliceRandom;

use super::mdp::{Batch, QTable, Transition};
use super::{TabularError, check_finite, check_gamma, check_tolerance};

/// The learning rate α of the update.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LearningRate {
    /// The same α for every update; exact for deterministic batches.
    Constant(f64),
    /// `α = n(s,a)^(−ω)` at the n-th update of `(s, a)`: the Robbins-Monro
    /// conditions of Theorems 1–4, needed when the batch MDP is stochastic.
    Visits {
        /// ω in (1/2, 1].
        exponent: f64,
    },
}

/// Hyperparameters of BCQL and of plain batch Q-learning (the paper gives
/// no values; each default is a **(decision)**).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TdConfig {
    /// Discount γ (default 0.99, SPEC.md §2).
    pub gamma: f64,
    /// Learning rate α (default constant 1: on a deterministic batch each
    /// update is then an exact Bellman backup).
    pub learning_rate: LearningRate,
    /// Initial value of every `Q(s, a)` (default 0); pairs outside the
    /// batch keep it forever.
    pub q_init: f64,
    /// Budget of sweeps; one sweep draws every transition of the batch once,
    /// in a fresh uniformly random order (default 100 000).
    pub max_sweeps: usize,
    /// Training stops after a sweep whose largest `|ΔQ|` is at most this
    /// (default 1e-12).
    pub tolerance: f64,
}

impl Default for TdConfig {
    fn default() -> Self {
        Self {
            gamma: 0.99,
            learning_rate: LearningRate::Constant(1.0),
            q_init: 0.0,
            max_sweeps: 100_000,
            tolerance: 1e-12,
        }
    }
}

impl TdConfig {
    /// Rejects γ outside [0, 1), α outside (0, 1], ω outside (1/2, 1], a
    /// non-finite `q_init`, zero sweeps and a negative tolerance.
    pub fn validate(&self) -> Result<(), TabularError> {
        check_gamma(self.gamma)?;
        match self.learning_rate {
            LearningRate::Constant(alpha) if !(alpha > 0.0 && alpha <= 1.0) => {
                return Err(TabularError::LearningRate(alpha));
            }
            LearningRate::Visits { exponent } if !(exponent > 0.5 && exponent <= 1.0) => {
                return Err(TabularError::LearningRateExponent(exponent));
            }
            _ => {}
        }
        check_finite("q_init", self.q_init)?;
        if self.max_sweeps == 0 {
            return Err(TabularError::ZeroIterations("max_sweeps"));
        }
        check_tolerance(self.tolerance)
    }
}

/// How training ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Convergence {
    /// Sweeps over the batch performed.
    pub sweeps: usize,
    /// Whether the last sweep's largest change was within the tolerance.
    pub converged: bool,
    /// The last sweep's largest `|ΔQ|`.
    pub last_change: f64,
}

/// The table, visit counts and sampling order of a sample-based learner.
#[derive(Clone, Debug)]
pub(crate) struct TdState {
    pub(crate) config: TdConfig,
    pub(crate) batch: Batch,
    pub(crate) q: QTable,
    visits: Vec<u64>,
    order: Vec<usize>,
}

impl TdState {
    pub(crate) fn new(config: TdConfig, batch: Batch) -> Result<Self, TabularError> {
        config.validate()?;
        let q = QTable::new(batch.n_states(), batch.n_actions(), config.q_init);
        let visits = vec![0; batch.n_states() * batch.n_actions()];
        let order = (0..batch.len()).collect();
        Ok(Self {
            config,
            batch,
            q,
            visits,
            order,
        })
    }

    /// One update of `(s, a)` toward `r + γ V(s')` (no bootstrap at a
    /// terminal `s'`); returns `|ΔQ(s, a)|`.
    pub(crate) fn update(&mut self, t: &Transition, value_next: f64) -> f64 {
        let i = t.state * self.batch.n_actions() + t.action;
        self.visits[i] += 1;
        let alpha = match self.config.learning_rate {
            LearningRate::Constant(alpha) => alpha,
            LearningRate::Visits { exponent } => libm::pow(self.visits[i] as f64, -exponent),
        };
        let target = t.reward
            + if t.terminal {
                0.0
            } else {
                self.config.gamma * value_next
            };
        let old = self.q.get(t.state, t.action);
        let new = (1.0 - alpha) * old + alpha * target;
        self.q.set(t.state, t.action, new);
        (new - old).abs()
    }

    /// Sweeps until the tolerance or the budget, `value(batch, Q, s')` giving `V(s')`.
    pub(crate) fn train<R: Rng + ?Sized>(
        &mut self,
        rng: &mut R,
        value: impl Fn(&Batch, &QTable, usize) -> f64,
    ) -> Convergence {
        let mut last_change = f64::INFINITY;
        for sweep in 1..=self.config.max_sweeps {
            self.order.shuffle(rng);
            last_change = 0.0;
            for k in 0..self.order.len() {
                let t = self.batch.transitions()[self.order[k]];
                let v = value(&self.batch, &self.q, t.next_state);
                last_change = last_change.max(self.update(&t, v));
            }
            if last_change <= self.config.tolerance {
                return Convergence {
                    sweeps: sweep,
                    converged: true,
                    last_change,
                };
            }
        }
        Convergence {
            sweeps: self.config.max_sweeps,
            converged: false,
            last_change,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validate_rejects_impossible_values() {
        let ok = TdConfig::default();
        assert_eq!(ok.validate(), Ok(()));
        let cases = [
            (TdConfig { gamma: 1.0, ..ok }, TabularError::Gamma(1.0)),
            (TdConfig { gamma: -0.1, ..ok }, TabularError::Gamma(-0.1)),
            (
                TdConfig {
                    learning_rate: LearningRate::Constant(0.0),
                    ..ok
                },
                TabularError::LearningRate(0.0),
            ),
            (
                TdConfig {
                    learning_rate: LearningRate::Constant(1.5),
                    ..ok
                },
                TabularError::LearningRate(1.5),
            ),
            (
                TdConfig {
                    learning_rate: LearningRate::Visits { exponent: 0.5 },
                    ..ok
                },
                TabularError::LearningRateExponent(0.5),
            ),
            (
                TdConfig {
                    max_sweeps: 0,
                    ..ok
                },
                TabularError::ZeroIterations("max_sweeps"),
            ),
            (
                TdConfig {
                    tolerance: -1.0,
                    ..ok
                },
                TabularError::Tolerance(-1.0),
            ),
        ];
        for (config, error) in cases {
            assert_eq!(config.validate(), Err(error));
        }
        assert!(
            TdConfig {
                q_init: f64::NAN,
                ..ok
            }
            .validate()
            .is_err()
        );
    }
}
