//! HalfCheetah-v5 (SPEC.md §3c): Gymnasium 1.4.0's
//! `gymnasium/envs/mujoco/half_cheetah_v5.py` with its defaults, on the same
//! model as HalfCheetah-v1.

use mujoco_rs::prelude::MjModel;
use rand_chacha::ChaCha8Rng;

use super::{MujocoTask, add_normal, add_uniform, numpy_squared_norm};
use crate::mujoco_env::Data;

/// HalfCheetah-v5: obs `qpos[1:] ++ qvel` (17), reward `Δx/dt − 0.1·Σa²`,
/// never terminal.
///
/// Defaults of `HalfCheetahEnv.__init__`: `xml_file="half_cheetah.xml"`
/// (Gymnasium's asset, which `models/half_cheetah.xml` equals in every physical
/// parameter, with its `settotalmass` written out as masses: see
/// `scripts/gym_v5_reference.py`), `frame_skip=5`, `forward_reward_weight=1`,
/// `ctrl_cost_weight=0.1`, `reset_noise_scale=0.1`,
/// `exclude_current_positions_from_observation=True`; `max_episode_steps=1000`
/// (`gymnasium/envs/__init__.py`).
pub struct HalfCheetahV5;

impl MujocoTask for HalfCheetahV5 {
    const NAME: &'static str = "HalfCheetah-v5";
    const MODEL: &'static str = "half_cheetah.xml";
    const FRAME_SKIP: usize = 5;
    const MAX_STEPS: usize = 1000;
    const OBS_DIM: usize = 17;

    fn new(_: &MjModel) -> Self {
        HalfCheetahV5
    }

    /// `reset_model`: `init_qpos + U(±0.1)` and `init_qvel + 0.1·N(0, 1)`.
    fn reset_noise(&self, qpos: &mut [f64], qvel: &mut [f64], rng: &mut ChaCha8Rng) {
        add_uniform(qpos, 0.1, rng);
        add_normal(qvel, 0.1, rng);
    }

    fn before_step(&self, data: &Data, _: &[f64]) -> f64 {
        data.qpos()[0]
    }

    /// `step` and `_get_rew`, in their order of operations.
    fn after_step(
        &self,
        x_before: f64,
        data: &Data,
        _: &[f64],
        action: &[f64],
        dt: f64,
    ) -> (f64, bool) {
        let x_velocity = (data.qpos()[0] - x_before) / dt;
        let forward_reward = 1.0 * x_velocity;
        let ctrl_cost = 0.1 * numpy_squared_norm(action);
        (forward_reward - ctrl_cost, false)
    }

    fn observe(&self, data: &Data, obs: &mut [f64]) {
        let qpos = &data.qpos()[1..];
        obs[..qpos.len()].copy_from_slice(qpos);
        obs[qpos.len()..].copy_from_slice(data.qvel());
    }
}
