//! InvertedPendulum-v1 (SPEC.md §1): balance a pole on a cart.

use mujoco_rs::prelude::MjModel;
use rand_chacha::ChaCha8Rng;

use super::{MujocoTask, add_uniform};
use crate::mujoco_env::Data;

/// InvertedPendulum-v1: obs `qpos ++ qvel` (4), reward +1 every step, terminal
/// when `|qpos[1]| > 0.2` or the observation is not finite.
pub struct InvertedPendulum;

impl MujocoTask for InvertedPendulum {
    const NAME: &'static str = "InvertedPendulum-v1";
    const MODEL: &'static str = "inverted_pendulum.xml";
    const FRAME_SKIP: usize = 2;
    const MAX_STEPS: usize = 1000;
    const OBS_DIM: usize = 4;

    fn new(_: &MjModel) -> Self {
        InvertedPendulum
    }

    fn reset_noise(&self, qpos: &mut [f64], qvel: &mut [f64], rng: &mut ChaCha8Rng) {
        add_uniform(qpos, 0.01, rng);
        add_uniform(qvel, 0.01, rng);
    }

    fn before_step(&self, _: &Data, _: &[f64]) -> f64 {
        0.0
    }

    fn after_step(&self, _: f64, _: &Data, obs: &[f64], _: &[f64], _: f64) -> (f64, bool) {
        let alive = obs.iter().all(|o| o.is_finite()) && obs[1].abs() <= 0.2;
        (1.0, !alive)
    }

    fn observe(&self, data: &Data, obs: &mut [f64]) {
        let (qpos, qvel) = (data.qpos(), data.qvel());
        obs[..qpos.len()].copy_from_slice(qpos);
        obs[qpos.len()..].copy_from_slice(qvel);
    }
}
