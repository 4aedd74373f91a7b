//! Walker2d-v1 (SPEC.md §1): a two-legged planar walker rewarded for forward speed.

use mujoco_rs::prelude::MjModel;
use rand_chacha::ChaCha8Rng;

use super::{MujocoTask, add_uniform, squared_norm, walker_observation};
use crate::mujoco_env::Data;

/// Walker2d-v1: obs `qpos[1:] ++ clip(qvel, ±10)` (17), reward
/// `Δx/dt + 1 − 1e-3·Σa²`, terminal unless `0.8 < z < 2` and `−1 < angle < 1`.
pub struct Walker2d;

impl MujocoTask for Walker2d {
    const NAME: &'static str = "Walker2d-v1";
    const MODEL: &'static str = "walker2d.xml";
    const FRAME_SKIP: usize = 4;
    const MAX_STEPS: usize = 1000;
    const OBS_DIM: usize = 17;

    fn new(_: &MjModel) -> Self {
        Walker2d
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
        let qpos = data.qpos();
        let reward = (qpos[0] - x_before) / dt + 1.0 - 1e-3 * squared_norm(action);
        let (z, angle) = (qpos[1], qpos[2]);
        let healthy = z > 0.8 && z < 2.0 && angle > -1.0 && angle < 1.0;
        (reward, !healthy)
    }

    fn observe(&self, data: &Data, obs: &mut [f64]) {
        walker_observation(data, obs);
    }
}
