//! The Gym v1 MuJoCo tasks (SPEC.md §1), one file each.

mod half_cheetah;
mod hopper;
mod inverted_pendulum;
mod reacher;
mod walker2d;

use mujoco_rs::prelude::MjModel;
use rand_chacha::ChaCha8Rng;

pub use half_cheetah::HalfCheetah;
pub use hopper::Hopper;
pub use inverted_pendulum::InvertedPendulum;
pub use reacher::Reacher;
pub use walker2d::Walker2d;

use crate::ModelFile;
use crate::mujoco_env::Data;

/// The rules of one MuJoCo task on top of [`crate::MujocoEnv`]'s step loop.
pub trait MujocoTask: Send + Sized + 'static {
    /// Registry name.
    const NAME: &'static str;
    /// File name in `models/`.
    const MODEL: &'static str;
    /// Physics steps per env step.
    const FRAME_SKIP: usize;
    /// Steps after which an episode is truncated.
    const MAX_STEPS: usize;
    /// Observation length.
    const OBS_DIM: usize;
    /// Whether observations read body positions (which then need a kinematics
    /// pass after the physics steps).
    const NEEDS_KINEMATICS: bool = false;

    /// Prepares the task for a compiled model (looks up bodies by name).
    fn new(model: &MjModel) -> Self;

    /// Adds the reset noise to the model's initial `qpos` (given) and zero `qvel`.
    fn reset_noise(&self, qpos: &mut [f64], qvel: &mut [f64], rng: &mut ChaCha8Rng);

    /// A quantity of the state before the physics steps that the reward needs
    /// (the torso's x for the runners, the whole reward for Reacher).
    fn before_step(&self, data: &Data, action: &[f64]) -> f64;

    /// Reward and terminal flag of the step, from `before` and the state after it.
    fn after_step(
        &self,
        before: f64,
        data: &Data,
        obs: &[f64],
        action: &[f64],
        dt: f64,
    ) -> (f64, bool);

    /// Writes the observation of the current state.
    fn observe(&self, data: &Data, obs: &mut [f64]);

    /// The task's built-in model file.
    fn model_file() -> ModelFile {
        crate::model_file(Self::MODEL).expect("every task names a built-in model file")
    }
}

/// Σ aᵢ² of the raw action.
pub(crate) fn squared_norm(action: &[f64]) -> f64 {
    action.iter().map(|a| a * a).sum()
}

/// Adds U(−scale, scale) noise to every value (Gym's `np_random.uniform`).
pub(crate) fn add_uniform(values: &mut [f64], scale: f64, rng: &mut ChaCha8Rng) {
    use rand::RngExt;
    for v in values {
        *v += rng.random_range(-scale..scale);
    }
}

/// `qpos[1:] ++ clip(qvel, ±10)`: the planar walkers' observation.
pub(crate) fn walker_observation(data: &Data, obs: &mut [f64]) {
    let qpos = &data.qpos()[1..];
    let (head, tail) = obs.split_at_mut(qpos.len());
    head.copy_from_slice(qpos);
    for (o, v) in tail.iter_mut().zip(data.qvel()) {
        *o = v.clamp(-10.0, 10.0);
    }
}
