//! Ant-v5 (SPEC.md §3c): Gymnasium 1.4.0's `gymnasium/envs/mujoco/ant_v5.py`
//! with its defaults, on Gymnasium's `ant.xml`.

use mujoco_rs::prelude::MjModel;
use rand_chacha::ChaCha8Rng;

use super::{MujocoTask, add_normal, add_uniform, numpy_squared_norm, numpy_sum};
use crate::mujoco_env::Data;

/// Bodies of `ant.xml`, the world included: `cfrc_ext` has one 6-vector each.
const NBODY: usize = 14;
/// `main_body=1`: the torso, whose x velocity is rewarded.
const TORSO: usize = 1;
/// `contact_force_range=(-1.0, 1.0)`: the contact forces are clipped to it.
const CONTACT_FORCE_RANGE: (f64, f64) = (-1.0, 1.0);

/// Ant-v5: obs `qpos[2:] ++ qvel ++ clip(cfrc_ext[1:], ±1)` (13 + 14 + 78 =
/// 105); reward `Δx_torso/dt + healthy_reward − 0.5·Σa² − 5e-4·Σ clip(cfrc_ext, ±1)²`
/// where `healthy_reward` is 1 only while healthy; terminal unless the state
/// is finite and `0.2 ≤ z ≤ 1`.
///
/// Defaults of `AntEnv.__init__`: `xml_file="ant.xml"` (copied to
/// `models/ant.xml`), `frame_skip=5`, `forward_reward_weight=1`,
/// `ctrl_cost_weight=0.5`, `contact_cost_weight=5e-4`, `healthy_reward=1`,
/// `main_body=1`, `terminate_when_unhealthy=True`, `healthy_z_range=(0.2, 1.0)`,
/// `contact_force_range=(-1.0, 1.0)`, `reset_noise_scale=0.1`,
/// `exclude_current_positions_from_observation=True`,
/// `include_cfrc_ext_in_observation=True`; `max_episode_steps=1000`
/// (`gymnasium/envs/__init__.py`).
///
/// The torso position and the contact forces are read as Gymnasium reads them:
/// `data.xpos` as `mj_step` left it (RK4's last stage, not the new state) and
/// `data.cfrc_ext` from `mj_rnePostConstraint` on that data; so both are
/// carried in snapshots ([`MujocoTask::CARRIED`]). After a reset the contact
/// forces are zero (Gymnasium's `set_state` runs `mj_forward`, which does not
/// compute them).
pub struct AntV5;

impl AntV5 {
    /// `AntEnv.is_healthy`: `np.isfinite(state_vector()).all()` and
    /// `0.2 <= z <= 1.0` (closed, unlike the planar walkers' ranges).
    fn is_healthy(data: &Data) -> bool {
        let (qpos, qvel) = (data.qpos(), data.qvel());
        let z = qpos[2];
        qpos.iter().chain(qvel).all(|s| s.is_finite()) && (0.2..=1.0).contains(&z)
    }

    fn contact_force(data: &Data, i: usize) -> f64 {
        let (min, max) = CONTACT_FORCE_RANGE;
        data.cfrc_ext()[i / 6][i % 6].clamp(min, max)
    }
}

impl MujocoTask for AntV5 {
    const NAME: &'static str = "Ant-v5";
    const MODEL: &'static str = "ant.xml";
    const FRAME_SKIP: usize = 5;
    const MAX_STEPS: usize = 1000;
    const OBS_DIM: usize = 105;
    const CONTACT_FORCES: bool = true;
    /// The torso's `xpos` and every body's `cfrc_ext`.
    const CARRIED: usize = 3 + 6 * NBODY;

    fn new(model: &MjModel) -> Self {
        assert_eq!(model.ffi().nbody as usize, NBODY, "ant.xml has 14 bodies");
        AntV5
    }

    /// `reset_model`: `init_qpos + U(±0.1)` (the torso's quaternion included,
    /// not renormalised) and `init_qvel + 0.1·N(0, 1)`.
    fn reset_noise(&self, qpos: &mut [f64], qvel: &mut [f64], rng: &mut ChaCha8Rng) {
        add_uniform(qpos, 0.1, rng);
        add_normal(qvel, 0.1, rng);
    }

    fn before_step(&self, data: &Data, _: &[f64]) -> f64 {
        data.xpos()[TORSO][0]
    }

    /// `step`, `_get_rew`, `control_cost` and `contact_cost`, in their order of operations.
    fn after_step(
        &self,
        x_before: f64,
        data: &Data,
        _: &[f64],
        action: &[f64],
        dt: f64,
    ) -> (f64, bool) {
        let x_velocity = (data.xpos()[TORSO][0] - x_before) / dt;
        let healthy = Self::is_healthy(data);
        let forward_reward = x_velocity * 1.0;
        let healthy_reward = if healthy { 1.0 } else { 0.0 };
        let ctrl_cost = 0.5 * numpy_squared_norm(action);
        let contact_cost = 5e-4
            * numpy_sum(6 * NBODY, |i| {
                let f = Self::contact_force(data, i);
                f * f
            });
        let reward = (forward_reward + healthy_reward) - (ctrl_cost + contact_cost);
        (reward, !healthy)
    }

    fn observe(&self, data: &Data, obs: &mut [f64]) {
        let (qpos, qvel) = (&data.qpos()[2..], data.qvel());
        let (q, rest) = obs.split_at_mut(qpos.len());
        q.copy_from_slice(qpos);
        let (v, forces) = rest.split_at_mut(qvel.len());
        v.copy_from_slice(qvel);
        for (k, f) in forces.iter_mut().enumerate() {
            *f = Self::contact_force(data, 6 + k);
        }
    }

    fn save_carried(&self, data: &Data, out: &mut [f64]) {
        out[..3].copy_from_slice(&data.xpos()[TORSO]);
        for (o, f) in out[3..].iter_mut().zip(data.cfrc_ext().as_flattened()) {
            *o = *f;
        }
    }

    fn restore_carried(&self, data: &mut Data, values: &[f64]) {
        data.xpos_mut()[TORSO].copy_from_slice(&values[..3]);
        data.cfrc_ext_mut()
            .as_flattened_mut()
            .copy_from_slice(&values[3..]);
    }
}

#[cfg(test)]
mod tests {
    use mujoco_rs::prelude::MjData;

    use super::*;

    #[test]
    fn the_health_band_is_closed_and_needs_a_finite_state() {
        let mut data = MjData::new(AntV5::model_file().load().unwrap());
        for (z, healthy) in [
            (0.2, true),
            (1.0, true),
            (0.55, true),
            (0.199_999, false),
            (1.000_001, false),
        ] {
            data.qpos_mut()[2] = z;
            assert_eq!(AntV5::is_healthy(&data), healthy, "z = {z}");
        }
        data.qpos_mut()[2] = 0.55;
        data.qvel_mut()[13] = f64::INFINITY;
        assert!(!AntV5::is_healthy(&data));
    }
}
