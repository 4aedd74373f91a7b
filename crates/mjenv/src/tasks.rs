//! The MuJoCo tasks, one file each: the Gym v1 tasks of the paper (SPEC.md §1)
//! and Gymnasium 1.4.0's v5 tasks (SPEC.md §3c, `*_v5.rs`).

mod ant_v5;
mod half_cheetah;
mod half_cheetah_v5;
mod hopper;
mod hopper_v5;
mod inverted_pendulum;
mod inverted_pendulum_v5;
mod reacher;
mod reacher_v5;
mod walker2d;
mod walker2d_v5;

use mujoco_rs::prelude::MjModel;
use rand_chacha::ChaCha8Rng;

pub use ant_v5::AntV5;
pub use half_cheetah::HalfCheetah;
pub use half_cheetah_v5::HalfCheetahV5;
pub use hopper::Hopper;
pub use hopper_v5::HopperV5;
pub use inverted_pendulum::InvertedPendulum;
pub use inverted_pendulum_v5::InvertedPendulumV5;
pub use reacher::Reacher;
pub use reacher_v5::ReacherV5;
pub use walker2d::Walker2d;
pub use walker2d_v5::Walker2dV5;

use crate::ModelFile;
use crate::mujoco_env::Data;

/// The rules of one MuJoCo task on top of [`crate::MujocoEnv`]'s step loop.
pub trait MujocoTask: Send + Sized + 'static {
    /// Registry name.
    const NAME: &'static str;
    /// File name in `models/`.
    const MODEL: &'static str;
    /// Physics steps per env step.
    const FRAME_SKIP: usize;
    /// Steps after which an episode is truncated.
    const MAX_STEPS: usize;
    /// Observation length.
    const OBS_DIM: usize;
    /// Whether observations read body positions (which then need a kinematics
    /// pass after the physics steps).
    const NEEDS_KINEMATICS: bool = false;
    /// Whether the task reads contact forces (`cfrc_ext`), which
    /// `mj_rnePostConstraint` computes after the physics steps, as Gymnasium's
    /// `MujocoEnv._step_mujoco_simulation` does after every step (it changes
    /// nothing the dynamics read, so only the tasks that need it pay for it).
    const CONTACT_FORCES: bool = false;
    /// How many values of MuJoCo's derived quantities, as `mj_step` left them,
    /// the task's observation and next reward read (0 for the tasks that read
    /// only `qpos`/`qvel` or refresh the kinematics first).
    ///
    /// Gymnasium v5 reads body positions and contact forces straight from the
    /// data after `mj_step`, where they belong to the last intermediate stage
    /// of the integrator rather than to the new state: no snapshot of the
    /// integration state can rebuild them. A snapshot therefore stores these
    /// values after the physics state ([`MujocoTask::save_carried`]) and
    /// restoring writes them back ([`MujocoTask::restore_carried`]), so that a
    /// restored env observes and rewards exactly as the original went on to.
    const CARRIED: usize = 0;

    /// Prepares the task for a compiled model (looks up bodies by name).
    fn new(model: &MjModel) -> Self;

    /// Adds the reset noise to the model's initial `qpos` (given) and zero `qvel`.
    fn reset_noise(&self, qpos: &mut [f64], qvel: &mut [f64], rng: &mut ChaCha8Rng);

    /// A quantity of the state before the physics steps that the reward needs
    /// (the torso's x for the runners, the whole reward for Reacher).
    fn before_step(&self, data: &Data, action: &[f64]) -> f64;

    /// Reward and terminal flag of the step, from `before` and the state after it.
    fn after_step(
        &self,
        before: f64,
        data: &Data,
        obs: &[f64],
        action: &[f64],
        dt: f64,
    ) -> (f64, bool);

    /// Writes the observation of the current state.
    fn observe(&self, data: &Data, obs: &mut [f64]);

    /// Copies the [`MujocoTask::CARRIED`] derived values out of the data.
    fn save_carried(&self, _data: &Data, _out: &mut [f64]) {}

    /// Writes values saved by [`MujocoTask::save_carried`] back into the data.
    fn restore_carried(&self, _data: &mut Data, _values: &[f64]) {}

    /// The task's built-in model file.
    fn model_file() -> ModelFile {
        crate::model_file(Self::MODEL).expect("every task names a built-in model file")
    }
}

/// Σ aᵢ² of the raw action.
pub(crate) fn squared_norm(action: &[f64]) -> f64 {
    action.iter().map(|a| a * a).sum()
}

/// NumPy's `np.sum` of `n` float64 values `x(0), …, x(n − 1)`, in NumPy's
/// order of additions (`pairwise_sum` of `numpy/_core/src/umath/loops_utils.h.src`:
/// below 8 values one running sum from 0; up to 128, eight interleaved
/// partial sums combined as a tree, then the rest one by one; above that,
/// halves at a multiple of 8, recursively). Gymnasium's costs are `np.sum`s,
/// so their bits depend on this order (Ant-v5's 8 actions and 84 contact
/// forces take the interleaved path, not a running sum).
pub(crate) fn numpy_sum(n: usize, x: impl Fn(usize) -> f64 + Copy) -> f64 {
    numpy_sum_from(0, n, x)
}

fn numpy_sum_from(start: usize, n: usize, x: impl Fn(usize) -> f64 + Copy) -> f64 {
    if n < 8 {
        (start..start + n).fold(0.0, |sum, i| sum + x(i))
    } else if n <= 128 {
        let mut r: [f64; 8] = std::array::from_fn(|j| x(start + j));
        let mut i = 8;
        while i < n - n % 8 {
            for (j, rj) in r.iter_mut().enumerate() {
                *rj += x(start + i + j);
            }
            i += 8;
        }
        let mut sum = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for k in i..n {
            sum += x(start + k);
        }
        sum
    } else {
        let half = n / 2 - (n / 2) % 8;
        numpy_sum_from(start, half, x) + numpy_sum_from(start + half, n - half, x)
    }
}

/// `np.sum(np.square(action))`, the v5 tasks' control cost before its weight.
pub(crate) fn numpy_squared_norm(action: &[f64]) -> f64 {
    numpy_sum(action.len(), |i| action[i] * action[i])
}

/// Adds U(−scale, scale) noise to every value (Gym's `np_random.uniform`).
pub(crate) fn add_uniform(values: &mut [f64], scale: f64, rng: &mut ChaCha8Rng) {
    use rand::RngExt;
    for v in values {
        *v += rng.random_range(-scale..scale);
    }
}

/// Adds `scale · N(0, 1)` noise to every value (Gymnasium's
/// `scale * np_random.standard_normal(n)`).
pub(crate) fn add_normal(values: &mut [f64], scale: f64, rng: &mut ChaCha8Rng) {
    use rand::RngExt;
    for v in values {
        *v += scale * rng.sample::<f64, _>(detmath::StandardNormal);
    }
}

/// `qpos[1:] ++ clip(qvel, ±10)`: the planar walkers' observation.
pub(crate) fn walker_observation(data: &Data, obs: &mut [f64]) {
    let qpos = &data.qpos()[1..];
    let (head, tail) = obs.split_at_mut(qpos.len());
    head.copy_from_slice(qpos);
    for (o, v) in tail.iter_mut().zip(data.qvel()) {
        *o = v.clamp(-10.0, 10.0);
    }
}

#[cfg(test)]
mod tests {
    use super::numpy_sum;

    #[test]
    fn numpy_sum_adds_in_numpys_order() {
        // `np.sum` of x_i = 1/(i+1) + ((37 i) mod 11)·1e-3 with NumPy 2.4.6: a
        // running sum gives other bits from 8 values on, and a single
        // interleaved block other bits above 128.
        let x = |i: usize| 1.0 / (i + 1) as f64 + ((i * 37) % 11) as f64 * 1e-3;
        for (n, numpy) in [
            (5, 0x40026921735ee403_u64),
            (8, 0x400605d9f7390d2a),
            (84, 0x4015b63e902c72d6),
            (300, 0x401f1e60354f090a),
        ] {
            assert_eq!(numpy_sum(n, x).to_bits(), numpy, "n = {n}");
        }
        let running: f64 = (0..84).map(x).sum();
        assert_ne!(running.to_bits(), 0x4015b63e902c72d6);
    }
}
