//! HalfCheetah-v1 (SPEC.md §1): a planar cheetah rewarded for forward speed.

use detmath::StandardNormal;
use mujoco_rs::prelude::MjModel;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::{MujocoTask, add_uniform, squared_norm};
use crate::mujoco_env::Data;

/// HalfCheetah-v1: obs `qpos[1:] ++ qvel` (17), reward `Δx/dt − 0.1·Σa²`, never terminal.
pub struct HalfCheetah;

impl MujocoTask for HalfCheetah {
    const NAME: &'static str = "HalfCheetah-v1";
    const MODEL: &'static str = "half_cheetah.xml";
    const FRAME_SKIP: usize = 5;
    const MAX_STEPS: usize = 1000;
    const OBS_DIM: usize = 17;

    fn new(_: &MjModel) -> Self {
        HalfCheetah
    }

    fn reset_noise(&self, qpos: &mut [f64], qvel: &mut [f64], rng: &mut ChaCha8Rng) {
        add_uniform(qpos, 0.1, rng);
        for v in qvel {
            *v += 0.1 * rng.sample::<f64, _>(StandardNormal);
        }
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
        let reward = (data.qpos()[0] - x_before) / dt - 0.1 * squared_norm(action);
        (reward, false)
    }

    fn observe(&self, data: &Data, obs: &mut [f64]) {
        let qpos = &data.qpos()[1..];
        obs[..qpos.len()].copy_from_slice(qpos);
        obs[qpos.len()..].copy_from_slice(data.qvel());
    }
}
