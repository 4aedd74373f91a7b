//! Hopper-v5 (SPEC.md §3c): Gymnasium 1.4.0's `gymnasium/envs/mujoco/hopper_v5.py`
//! with its defaults, on the same model as Hopper-v1.

use mujoco_rs::prelude::MjModel;
use rand_chacha::ChaCha8Rng;

use super::{MujocoTask, add_uniform, numpy_squared_norm, walker_observation};
use crate::mujoco_env::Data;

/// Hopper-v5: obs `qpos[1:] ++ clip(qvel, ±10)` (11); reward
/// `Δx/dt + healthy_reward − 1e-3·Σa²` where `healthy_reward` is 1 only while
/// healthy (v5's fix of v1's bonus on every step); terminal when unhealthy.
///
/// Defaults of `HopperEnv.__init__`: `xml_file="hopper.xml"` (Gymnasium's asset,
/// which `models/hopper.xml` equals in every physical parameter: see
/// `scripts/gym_v5_reference.py`), `frame_skip=4`, `forward_reward_weight=1`,
/// `ctrl_cost_weight=1e-3`, `healthy_reward=1`, `terminate_when_unhealthy=True`,
/// `healthy_state_range=(-100, 100)`, `healthy_z_range=(0.7, inf)`,
/// `healthy_angle_range=(-0.2, 0.2)`, `reset_noise_scale=5e-3`,
/// `exclude_current_positions_from_observation=True`; `max_episode_steps=1000`
/// (`gymnasium/envs/__init__.py`).
pub struct HopperV5;

impl HopperV5 {
    /// `HopperEnv.is_healthy`: every value of `state_vector()[2:]` in the open
    /// interval (−100, 100), `0.7 < z < inf`, `−0.2 < angle < 0.2` (a NaN fails
    /// every comparison, so a non-finite state is unhealthy too).
    fn is_healthy(data: &Data) -> bool {
        let (qpos, qvel) = (data.qpos(), data.qvel());
        let (z, angle) = (qpos[1], qpos[2]);
        qpos.iter()
            .chain(qvel)
            .skip(2)
            .all(|&s| -100.0 < s && s < 100.0)
            && 0.7 < z
            && z < f64::INFINITY
            && -0.2 < angle
            && angle < 0.2
    }
}

impl MujocoTask for HopperV5 {
    const NAME: &'static str = "Hopper-v5";
    const MODEL: &'static str = "hopper.xml";
    const FRAME_SKIP: usize = 4;
    const MAX_STEPS: usize = 1000;
    const OBS_DIM: usize = 11;

    fn new(_: &MjModel) -> Self {
        HopperV5
    }

    /// `reset_model`: `init_qpos + U(±5e-3)` and `init_qvel + U(±5e-3)`.
    fn reset_noise(&self, qpos: &mut [f64], qvel: &mut [f64], rng: &mut ChaCha8Rng) {
        add_uniform(qpos, 5e-3, rng);
        add_uniform(qvel, 5e-3, rng);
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
        let healthy = Self::is_healthy(data);
        let forward_reward = 1.0 * x_velocity;
        let healthy_reward = if healthy { 1.0 } else { 0.0 };
        let ctrl_cost = 1e-3 * numpy_squared_norm(action);
        ((forward_reward + healthy_reward) - ctrl_cost, !healthy)
    }

    fn observe(&self, data: &Data, obs: &mut [f64]) {
        walker_observation(data, obs);
    }
}

#[cfg(test)]
mod tests {
    use mujoco_rs::prelude::MjData;

    use super::*;

    #[test]
    fn the_health_ranges_are_open() {
        let mut data = MjData::new(HopperV5::model_file().load().unwrap());
        let qpos0 = data.qpos().to_vec();
        let mut healthy = |i: usize, v: f64, qvel: bool| {
            data.qpos_mut().copy_from_slice(&qpos0);
            data.qvel_mut().fill(0.0);
            if qvel {
                data.qvel_mut()[i] = v;
            } else {
                data.qpos_mut()[i] = v;
            }
            HopperV5::is_healthy(&data)
        };
        assert!(healthy(1, 0.700_001, false) && !healthy(1, 0.7, false), "z");
        assert!(
            healthy(2, 0.199_999, false) && !healthy(2, 0.2, false),
            "angle"
        );
        assert!(!healthy(2, -0.2, false), "angle");
        assert!(
            healthy(3, 99.9, false) && !healthy(3, 100.0, false),
            "state[3]"
        );
        assert!(!healthy(0, -100.0, true), "qvel[0] is state[6]");
        assert!(healthy(0, 500.0, false), "x (state[0]) is not bounded");
        assert!(healthy(1, 150.0, false), "nor is z (state[1]) from above");
    }
}
