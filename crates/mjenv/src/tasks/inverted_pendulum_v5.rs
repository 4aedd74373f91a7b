//! InvertedPendulum-v5 (SPEC.md §3c): Gymnasium 1.4.0's
//! `gymnasium/envs/mujoco/inverted_pendulum_v5.py` with its defaults, on the
//! same model as InvertedPendulum-v1.

use mujoco_rs::prelude::MjModel;
use rand_chacha::ChaCha8Rng;

use super::{MujocoTask, add_uniform};
use crate::mujoco_env::Data;

/// InvertedPendulum-v5: obs `qpos ++ qvel` (4); terminal when the observation
/// is not finite or `|qpos[1]| > 0.2`; reward `int(not terminated)`: 1 on every
/// step but the terminating one, which gets 0 (v1 gave 1 there too).
///
/// Defaults of `InvertedPendulumEnv.__init__`: `xml_file="inverted_pendulum.xml"`
/// (Gymnasium's asset, which `models/inverted_pendulum.xml` equals in every
/// physical parameter: see `scripts/gym_v5_reference.py`), `frame_skip=2`,
/// `reset_noise_scale=0.01`; `max_episode_steps=1000` (`gymnasium/envs/__init__.py`).
pub struct InvertedPendulumV5;

impl MujocoTask for InvertedPendulumV5 {
    const NAME: &'static str = "InvertedPendulum-v5";
    const MODEL: &'static str = "inverted_pendulum.xml";
    const FRAME_SKIP: usize = 2;
    const MAX_STEPS: usize = 1000;
    const OBS_DIM: usize = 4;

    fn new(_: &MjModel) -> Self {
        InvertedPendulumV5
    }

    /// `reset_model`: `init_qpos + U(±0.01)` and `init_qvel + U(±0.01)`.
    fn reset_noise(&self, qpos: &mut [f64], qvel: &mut [f64], rng: &mut ChaCha8Rng) {
        add_uniform(qpos, 0.01, rng);
        add_uniform(qvel, 0.01, rng);
    }

    fn before_step(&self, _: &Data, _: &[f64]) -> f64 {
        0.0
    }

    fn after_step(&self, _: f64, _: &Data, obs: &[f64], _: &[f64], _: f64) -> (f64, bool) {
        let terminated = !obs.iter().all(|o| o.is_finite()) || obs[1].abs() > 0.2;
        (if terminated { 0.0 } else { 1.0 }, terminated)
    }

    fn observe(&self, data: &Data, obs: &mut [f64]) {
        let (qpos, qvel) = (data.qpos(), data.qvel());
        obs[..qpos.len()].copy_from_slice(qpos);
        obs[qpos.len()..].copy_from_slice(qvel);
    }
}
