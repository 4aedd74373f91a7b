//! Hopper-v1 (SPEC.md §1): a one-legged planar hopper rewarded for forward speed.

use mujoco_rs::prelude::MjModel;
use rand_chacha::ChaCha8Rng;

use super::{MujocoTask, add_uniform, squared_norm, walker_observation};
use crate::mujoco_env::Data;

/// Hopper-v1: obs `qpos[1:] ++ clip(qvel, ±10)` (11), reward
/// `Δx/dt + 1 − 1e-3·Σa²`, terminal unless the state is finite, `|state[2:]| < 100`,
/// `z > 0.7` and `|angle| < 0.2`, where state = qpos ++ qvel.
pub struct Hopper;

impl MujocoTask for Hopper {
    const NAME: &'static str = "Hopper-v1";
    const MODEL: &'static str = "hopper.xml";
    const FRAME_SKIP: usize = 4;
    const MAX_STEPS: usize = 1000;
    const OBS_DIM: usize = 11;

    fn new(_: &MjModel) -> Self {
        Hopper
    }

    fn reset_noise(&self, qpos: &mut [f64], qvel: &mut [f64], rng: &mut ChaCha8Rng) {
        add_uniform(qpos, 0.005, rng);
        add_uniform(qvel, 0.005, rng);
    }

    fn before_step(&self, data: &Data, _: &[f64]) -> f64 {
        data.qpos()[0]
    }

    fn after_step(
        &self,
        x_before: f64,
        data: &Data,
        _: &[f64],
        action: &[f64],
        dt: f64,
    ) -> (f64, bool) {
        let (qpos, qvel) = (data.qpos(), data.qvel());
        let reward = (qpos[0] - x_before) / dt + 1.0 - 1e-3 * squared_norm(action);
        let (z, angle) = (qpos[1], qpos[2]);
        let state = qpos.iter().chain(qvel);
        let healthy = state.clone().all(|s| s.is_finite())
            && state.skip(2).all(|s| s.abs() < 100.0)
            && z > 0.7
            && angle.abs() < 0.2;
        (reward, !healthy)
    }

    fn observe(&self, data: &Data, obs: &mut [f64]) {
        walker_observation(data, obs);
    }
}
