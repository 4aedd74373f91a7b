//! Reacher-v5 (SPEC.md §3c): Gymnasium 1.4.0's `gymnasium/envs/mujoco/reacher_v5.py`
//! with its defaults, on the same model as Reacher-v1.

use mujoco_rs::prelude::{MjModel, MjtObjBase};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::{MujocoTask, add_uniform, numpy_squared_norm};
use crate::mujoco_env::Data;

/// Reacher-v5: obs `cos q0,q1 ++ sin q0,q1 ++ qpos[2:] ++ qvel[:2] ++
/// (fingertip − target)[:2]` (10); reward `−‖fingertip − target‖ − Σa²` from
/// the state AFTER the physics steps (v1 used the state before); never
/// terminal; 50 steps.
///
/// Defaults of `ReacherEnv.__init__`: `xml_file="reacher.xml"` (Gymnasium's
/// asset, which `models/reacher.xml` equals in every physical parameter: see
/// `scripts/gym_v5_reference.py`), `frame_skip=2`, `reward_dist_weight=1`,
/// `reward_control_weight=1`; `max_episode_steps=50` (`gymnasium/envs/__init__.py`).
///
/// The body positions are read as Gymnasium reads them (`get_body_com`, i.e.
/// `data.xpos` as `mj_step` left it: RK4's last stage, not the new state), so
/// they are carried in snapshots ([`MujocoTask::CARRIED`]). The cosines and
/// sines are the C library's `cos` and `sin` (Rust's `f64::cos`), which NumPy's
/// float64 `np.cos`/`np.sin` call on x86-64 with AVX2 (NumPy built with SVML
/// may use Intel's on AVX-512 CPUs instead) **(decision)**: musl's (the `libm`
/// crate of the v1 tasks) differ from glibc's in the last bit for about 2% of
/// angles. MuJoCo's physics calls the same C library.
pub struct ReacherV5 {
    fingertip: usize,
    target: usize,
}

impl ReacherV5 {
    /// `get_body_com("fingertip") - get_body_com("target")`.
    fn fingertip_to_target(&self, data: &Data) -> [f64; 3] {
        let xpos = data.xpos();
        let (f, t) = (xpos[self.fingertip], xpos[self.target]);
        [f[0] - t[0], f[1] - t[1], f[2] - t[2]]
    }
}

impl MujocoTask for ReacherV5 {
    const NAME: &'static str = "Reacher-v5";
    const MODEL: &'static str = "reacher.xml";
    const FRAME_SKIP: usize = 2;
    const MAX_STEPS: usize = 50;
    const OBS_DIM: usize = 10;
    /// The fingertip's and the target's `xpos`.
    const CARRIED: usize = 6;

    fn new(model: &MjModel) -> Self {
        let body = |name| {
            model
                .name_to_id(MjtObjBase::mjOBJ_BODY, name)
                .expect("reacher.xml has bodies 'fingertip' and 'target'")
        };
        ReacherV5 {
            fingertip: body("fingertip"),
            target: body("target"),
        }
    }

    /// `reset_model`: `qpos = U(±0.1) + init_qpos`; the goal drawn from
    /// U(±0.2)² until `‖goal‖ < 0.2` (a uniform point of the disc) into
    /// `qpos[-2:]`; `qvel = init_qvel + U(±0.005)` with the target's `qvel[-2:] = 0`.
    fn reset_noise(&self, qpos: &mut [f64], qvel: &mut [f64], rng: &mut ChaCha8Rng) {
        add_uniform(qpos, 0.1, rng);
        let goal = loop {
            let goal: [f64; 2] = [rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2)];
            if (goal[0] * goal[0] + goal[1] * goal[1]).sqrt() < 0.2 {
                break goal;
            }
        };
        let n = qpos.len();
        qpos[n - 2..].copy_from_slice(&goal);
        add_uniform(qvel, 0.005, rng);
        let n = qvel.len();
        qvel[n - 2..].fill(0.0);
    }

    fn before_step(&self, _: &Data, _: &[f64]) -> f64 {
        0.0
    }

    /// `_get_rew`: `reward_dist = -np.linalg.norm(vec) * 1`,
    /// `reward_ctrl = -np.square(action).sum() * 1`, their sum.
    fn after_step(&self, _: f64, data: &Data, _: &[f64], action: &[f64], _: f64) -> (f64, bool) {
        let d = self.fingertip_to_target(data);
        let reward_dist = -(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() * 1.0;
        let reward_ctrl = -numpy_squared_norm(action) * 1.0;
        (reward_dist + reward_ctrl, false)
    }

    fn observe(&self, data: &Data, obs: &mut [f64]) {
        let (qpos, qvel) = (data.qpos(), data.qvel());
        obs[0] = qpos[0].cos();
        obs[1] = qpos[1].cos();
        obs[2] = qpos[0].sin();
        obs[3] = qpos[1].sin();
        obs[4] = qpos[2];
        obs[5] = qpos[3];
        obs[6] = qvel[0];
        obs[7] = qvel[1];
        obs[8..10].copy_from_slice(&self.fingertip_to_target(data)[..2]);
    }

    fn save_carried(&self, data: &Data, out: &mut [f64]) {
        let xpos = data.xpos();
        out[..3].copy_from_slice(&xpos[self.fingertip]);
        out[3..].copy_from_slice(&xpos[self.target]);
    }

    fn restore_carried(&self, data: &mut Data, values: &[f64]) {
        let xpos = data.xpos_mut();
        xpos[self.fingertip].copy_from_slice(&values[..3]);
        xpos[self.target].copy_from_slice(&values[3..]);
    }
}
