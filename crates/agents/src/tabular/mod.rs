//! Tabular batch reinforcement learning (supplementary §A and §C): the
//! batch-constrained Q-learning of Algorithm 1 ([`bcql`]), plain Q-learning
//! on a fixed batch ([`q_learning`]) and kernel-based RL ([`kbrl`]), on the
//! finite MDPs and batches of [`mdp`]; [`toy`] is the report `batchrl toy`
//! prints.
//!
//! ```
//! use agents::tabular::{bcql, Batch};
//! let batch = Batch::figure3();
//! let mut learner = bcql::Bcql::new(bcql::Config::default(), batch).unwrap();
//! let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
//! learner.train(&mut rng);
//! let gamma: f64 = 0.99;
//! assert!((learner.q().get(0, 1) - 1.0 / (1.0 - gamma * gamma)).abs() < 1e-6);
//! ```

pub mod bcql;
pub mod kbrl;
pub mod mdp;
pub mod q_learning;
pub mod td;
pub mod toy;

pub use mdp::{Batch, MaxOver, Mdp, QTable, RandomMdpConfig, Transition};
pub use td::{Convergence, LearningRate, TdConfig};
pub use toy::{ToyConfig, ToyReport, toy_report};

/// Why a tabular problem or learner could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TabularError {
    /// The discount lies outside [0, 1).
    #[error("discount γ = {0} must lie in [0, 1)")]
    Gamma(f64),
    /// A constant learning rate outside (0, 1].
    #[error("learning rate α = {0} must lie in (0, 1]")]
    LearningRate(f64),
    /// A visit-count learning-rate exponent outside (1/2, 1].
    #[error("learning-rate exponent ω = {0} must lie in (0.5, 1] (Robbins-Monro)")]
    LearningRateExponent(f64),
    /// A kernel bandwidth that is not positive and finite.
    #[error("kernel bandwidth τ = {0} must be positive and finite")]
    Bandwidth(f64),
    /// An iteration budget of zero.
    #[error("{0} must be at least 1")]
    ZeroIterations(&'static str),
    /// A convergence tolerance that is negative or not finite.
    #[error("tolerance {0} must be non-negative and finite")]
    Tolerance(f64),
    /// A value that must be finite is not.
    #[error("{what} = {value} must be finite")]
    NonFinite {
        /// Which value.
        what: &'static str,
        /// The value given.
        value: f64,
    },
    /// A value outside its allowed range.
    #[error("{what} = {value} must lie in {range}")]
    OutOfRange {
        /// Which value.
        what: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range, as text.
        range: &'static str,
    },
    /// A state index outside the MDP.
    #[error("state {state} out of range (there are {n_states} states)")]
    State {
        /// The index given.
        state: usize,
        /// Number of states.
        n_states: usize,
    },
    /// An action index outside the MDP.
    #[error("action {action} out of range (there are {n_actions} actions)")]
    Action {
        /// The index given.
        action: usize,
        /// Number of actions.
        n_actions: usize,
    },
    /// A transition distribution with negative entries or not summing to 1.
    #[error(
        "p(·|s{state}, a{action}) has sum {sum} or a negative entry; it must be a distribution"
    )]
    Probabilities {
        /// The state.
        state: usize,
        /// The action.
        action: usize,
        /// Sum of the probabilities given.
        sum: f64,
    },
    /// A table of the wrong length.
    #[error("{what}: expected {expected} entries, got {actual}")]
    Length {
        /// Which table.
        what: &'static str,
        /// Entries needed.
        expected: usize,
        /// Entries given.
        actual: usize,
    },
    /// State feature vectors of unequal dimension.
    #[error("feature vector of state {state} has dimension {actual}, expected {expected}")]
    FeatureDimension {
        /// The state.
        state: usize,
        /// Dimension of state 0's features.
        expected: usize,
        /// Dimension given.
        actual: usize,
    },
    /// An MDP without states or without actions.
    #[error("an MDP needs at least one state and one action")]
    EmptyMdp,
    /// A batch without transitions.
    #[error("the batch has no transitions")]
    EmptyBatch,
    /// A batch was to be collected from a terminal state.
    #[error("start state {0} is terminal")]
    TerminalStart(usize),
    /// Exact value iteration did not reach its tolerance.
    #[error("value iteration did not converge in {0} iterations")]
    NotConverged(usize),
}

/// Checks that the discount lies in [0, 1).
pub(crate) fn check_gamma(gamma: f64) -> Result<(), TabularError> {
    if (0.0..1.0).contains(&gamma) {
        Ok(())
    } else {
        Err(TabularError::Gamma(gamma))
    }
}

/// Checks that `value` is finite.
pub(crate) fn check_finite(what: &'static str, value: f64) -> Result<(), TabularError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(TabularError::NonFinite { what, value })
    }
}

/// Checks that a tolerance is non-negative and finite.
pub(crate) fn check_tolerance(tolerance: f64) -> Result<(), TabularError> {
    if tolerance.is_finite() && tolerance >= 0.0 {
        Ok(())
    } else {
        Err(TabularError::Tolerance(tolerance))
    }
}
