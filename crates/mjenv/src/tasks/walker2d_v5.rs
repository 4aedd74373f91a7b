//! Walker2d-v5 (SPEC.md §3c): Gymnasium 1.4.0's `gymnasium/envs/mujoco/walker2d_v5.py`
//! with its defaults, on `walker2d_v5.xml` (both feet friction 1.9).

use mujoco_rs::prelude::MjModel;
use rand_chacha::ChaCha8Rng;

use super::{MujocoTask, add_uniform, numpy_squared_norm, walker_observation};
use crate::mujoco_env::Data;

/// Walker2d-v5: obs `qpos[1:] ++ clip(qvel, ±10)` (17); reward
/// `Δx/dt + healthy_reward − 1e-3·Σa²` where `healthy_reward` is 1 only while
/// healthy; terminal unless `0.8 < z < 2` and `−1 < angle < 1`.
///
/// Defaults of `Walker2dEnv.__init__`: `xml_file="walker2d_v5.xml"` (copied to
/// `models/walker2d_v5.xml`; v1's `walker2d.xml` has right-foot friction 0.9),
/// `frame_skip=4`, `forward_reward_weight=1`, `ctrl_cost_weight=1e-3`,
/// `healthy_reward=1`, `terminate_when_unhealthy=True`,
/// `healthy_z_range=(0.8, 2.0)`, `healthy_angle_range=(-1, 1)`,
/// `reset_noise_scale=5e-3`, `exclude_current_positions_from_observation=True`;
/// `max_episode_steps=1000` (`gymnasium/envs/__init__.py`).
pub struct Walker2dV5;

impl MujocoTask for Walker2dV5 {
    const NAME: &'static str = "Walker2d-v5";
    const MODEL: &'static str = "walker2d_v5.xml";
    const FRAME_SKIP: usize = 4;
    const MAX_STEPS: usize = 1000;
    const OBS_DIM: usize = 17;

    fn new(_: &MjModel) -> Self {
        Walker2dV5
    }

    /// `reset_model`: `init_qpos + U(±5e-3)` and `init_qvel + U(±5e-3)`.
    fn reset_noise(&self, qpos: &mut [f64], qvel: &mut [f64], rng: &mut ChaCha8Rng) {
        add_uniform(qpos, 5e-3, rng);
        add_uniform(qvel, 5e-3, rng);
    }

    fn before_step(&self, data: &Data, _: &[f64]) -> f64 {
        data.qpos()[0]
    }

    /// `step`, `is_healthy` and `_get_rew`, in their order of operations.
    fn after_step(
        &self,
        x_before: f64,
        data: &Data,
        _: &[f64],
        action: &[f64],
        dt: f64,
    ) -> (f64, bool) {
        let qpos = data.qpos();
        let x_velocity = (qpos[0] - x_before) / dt;
        let (z, angle) = (qpos[1], qpos[2]);
        let healthy = 0.8 < z && z < 2.0 && -1.0 < angle && angle < 1.0;
        let forward_reward = 1.0 * x_velocity;
        let healthy_reward = if healthy { 1.0 } else { 0.0 };
        let ctrl_cost = 1e-3 * numpy_squared_norm(action);
        ((forward_reward + healthy_reward) - ctrl_cost, !healthy)
    }

    fn observe(&self, data: &Data, obs: &mut [f64]) {
        walker_observation(data, obs);
    }
}
