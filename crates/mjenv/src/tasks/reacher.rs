//! Reacher-v1 (SPEC.md §1): move a two-link arm's fingertip to a random target.

use mujoco_rs::prelude::{MjModel, MjtObjBase};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::{MujocoTask, add_uniform, squared_norm};
use crate::mujoco_env::Data;

/// Reacher-v1: obs `cos q0,q1 ++ sin q0,q1 ++ qpos[2:] ++ qvel[:2] ++
/// (fingertip − target)` (11); reward `−‖fingertip − target‖ − Σa²` computed
/// from the state BEFORE the physics step; never terminal; 50 steps.
///
/// Body positions are those of the current state (a kinematics pass after the
/// physics steps) **(decision)**: Gym read MuJoCo's body positions as `mj_step`
/// left them, one intermediate integration stage behind the state, which would
/// make the observation depend on more than the state a snapshot restores.
pub struct Reacher {
    fingertip: usize,
    target: usize,
}

impl Reacher {
    fn fingertip_to_target(&self, data: &Data) -> [f64; 3] {
        let xpos = data.xpos();
        let (f, t) = (xpos[self.fingertip], xpos[self.target]);
        [f[0] - t[0], f[1] - t[1], f[2] - t[2]]
    }
}

impl MujocoTask for Reacher {
    const NAME: &'static str = "Reacher-v1";
    const MODEL: &'static str = "reacher.xml";
    const FRAME_SKIP: usize = 2;
    const MAX_STEPS: usize = 50;
    const OBS_DIM: usize = 11;
    const NEEDS_KINEMATICS: bool = true;

    fn new(model: &MjModel) -> Self {
        let body = |name| {
            model
                .name_to_id(MjtObjBase::mjOBJ_BODY, name)
                .expect("reacher.xml has bodies 'fingertip' and 'target'")
        };
        Reacher {
            fingertip: body("fingertip"),
            target: body("target"),
        }
    }

    fn reset_noise(&self, qpos: &mut [f64], qvel: &mut [f64], rng: &mut ChaCha8Rng) {
        add_uniform(qpos, 0.1, rng);
        // v1: the goal is uniform in the square, with no rejection to a disc.
        let n = qpos.len();
        qpos[n - 2] = rng.random_range(-0.2..0.2);
        qpos[n - 1] = rng.random_range(-0.2..0.2);
        add_uniform(qvel, 0.005, rng);
        let n = qvel.len();
        qvel[n - 2..].fill(0.0);
    }

    fn before_step(&self, data: &Data, action: &[f64]) -> f64 {
        let d = self.fingertip_to_target(data);
        -(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() - squared_norm(action)
    }

    fn after_step(&self, reward: f64, _: &Data, _: &[f64], _: &[f64], _: f64) -> (f64, bool) {
        (reward, false)
    }

    fn observe(&self, data: &Data, obs: &mut [f64]) {
        let (qpos, qvel) = (data.qpos(), data.qvel());
        obs[0] = libm::cos(qpos[0]);
        obs[1] = libm::cos(qpos[1]);
        obs[2] = libm::sin(qpos[0]);
        obs[3] = libm::sin(qpos[1]);
        obs[4] = qpos[2];
        obs[5] = qpos[3];
        obs[6] = qvel[0];
        obs[7] = qvel[1];
        obs[8..11].copy_from_slice(&self.fingertip_to_target(data));
    }
}
