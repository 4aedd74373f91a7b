//! The [`Env`] trait every task implements, and the values it exchanges.

/// What a task is: its dimensions, bounds and time constants.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvSpec {
    /// Registry name, e.g. `Hopper-v1`.
    pub name: &'static str,
    /// Length of an observation.
    pub obs_dim: usize,
    /// Length of an action.
    pub act_dim: usize,
    /// Lower action bound per dimension (the actuators' control range).
    pub action_low: Vec<f64>,
    /// Upper action bound per dimension.
    pub action_high: Vec<f64>,
    /// Physics timestep in seconds.
    pub timestep: f64,
    /// Physics steps per env step.
    pub frame_skip: usize,
    /// Seconds per env step: `timestep × frame_skip`.
    pub dt: f64,
    /// Env steps after which an episode is truncated.
    pub max_steps: usize,
    /// Number of generalised coordinates (length of `qpos`).
    pub nq: usize,
    /// Number of degrees of freedom (length of `qvel`).
    pub nv: usize,
    /// The MJCF file of a MuJoCo task (`None` for Pendulum-v0).
    pub model: Option<crate::ModelFile>,
}

impl EnvSpec {
    /// The largest absolute action bound, the `max_action` of the paper's networks.
    pub fn max_action(&self) -> f64 {
        self.action_low
            .iter()
            .chain(&self.action_high)
            .fold(0.0, |m, b| m.max(b.abs()))
    }
}

/// Why an episode was cut short by a numerical fault instead of the task's rules.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// The action held a NaN or an infinity; it was not applied.
    NonFiniteAction,
    /// The physics produced a NaN or an infinity (or MuJoCo reset a diverging
    /// simulation); the state after the step is not valid.
    NonFiniteState,
}

impl std::fmt::Display for Fault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Fault::NonFiniteAction => "non-finite action",
            Fault::NonFiniteState => "non-finite state",
        })
    }
}

/// The outcome of one env step.
///
/// `terminal` is a true end of the task (the bootstrap is zeroed in learning
/// targets); `truncated` is the time limit (it is not a terminal). A step with
/// a `fault` ends the episode (`terminal` is set, `reward` is 0) and its
/// transition must not be stored.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// Reward of this transition.
    pub reward: f64,
    /// The task ended (or a fault ended it).
    pub terminal: bool,
    /// The episode reached `max_steps` without a terminal.
    pub truncated: bool,
    /// A numerical fault that ended the episode, if any.
    pub fault: Option<Fault>,
}

impl Step {
    /// Whether the episode is over (terminal or truncated).
    pub fn done(&self) -> bool {
        self.terminal || self.truncated
    }

    pub(crate) fn faulted(fault: Fault) -> Step {
        Step {
            reward: 0.0,
            terminal: true,
            truncated: false,
            fault: Some(fault),
        }
    }
}

/// The exact state of an env at an instant: the integration state of the
/// physics and the step index within the episode. Restoring it and applying
/// the same actions reproduces the same observations and rewards bit for bit.
#[derive(Clone, Debug, PartialEq)]
pub struct Snapshot {
    /// Step index within the episode (0 right after a reset).
    pub t: usize,
    /// The task's physics state, [`Env::state_size`] values (for the MuJoCo
    /// tasks the integration state, then the derived values a task carries:
    /// see [`crate::MujocoTask::CARRIED`]).
    pub state: Vec<f64>,
}

/// One reinforcement-learning task.
///
/// Observations and actions are `f64` slices of [`EnvSpec::obs_dim`] and
/// [`EnvSpec::act_dim`] values. An episode starts with [`Env::reset`] and runs
/// until a step is terminal or truncated; stepping a finished episode is
/// allowed and continues the physics (callers normally reset).
pub trait Env: Send {
    /// Dimensions, bounds and time constants.
    fn spec(&self) -> &EnvSpec;

    /// Starts an episode: the model's initial state plus the task's reset noise.
    /// `Some(seed)` reseeds the env's noise generator first (as Gym's
    /// `reset(seed=...)`); `None` continues its stream.
    fn reset(&mut self, seed: Option<u64>) -> &[f64];

    /// Applies `action` for one env step (`frame_skip` physics steps).
    ///
    /// # Panics
    /// If `action.len()` differs from [`EnvSpec::act_dim`].
    fn step(&mut self, action: &[f64]) -> Step;

    /// The current observation.
    fn observation(&self) -> &[f64];

    /// Step index within the current episode (0 right after a reset).
    fn t(&self) -> usize;

    /// Generalised positions of the current state (Pendulum-v0: `[θ]`).
    fn qpos(&self) -> &[f64];

    /// Generalised velocities of the current state (Pendulum-v0: `[θ̇]`).
    fn qvel(&self) -> &[f64];

    /// Number of values in a snapshot's `state`.
    fn state_size(&self) -> usize;

    /// Writes the physics state into `out` (`state_size` values), without allocating.
    fn write_state(&self, out: &mut [f64]);

    /// Restores a physics state written by [`Env::write_state`] and the step index `t`.
    ///
    /// # Errors
    /// If `state` has the wrong length or holds a non-finite value.
    fn restore_state(&mut self, state: &[f64], t: usize) -> Result<(), crate::EnvError>;

    /// Episode length limit; a step that reaches it is truncated.
    fn max_steps(&self) -> usize {
        self.spec().max_steps
    }

    /// The full state as an owned [`Snapshot`].
    fn snapshot(&self) -> Snapshot {
        let mut state = vec![0.0; self.state_size()];
        self.write_state(&mut state);
        Snapshot { t: self.t(), state }
    }

    /// Restores a [`Snapshot`].
    ///
    /// # Errors
    /// As [`Env::restore_state`].
    fn restore(&mut self, snapshot: &Snapshot) -> Result<(), crate::EnvError> {
        self.restore_state(&snapshot.state, snapshot.t)
    }
}
