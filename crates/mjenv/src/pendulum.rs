//! Pendulum-v0 (SPEC.md §1) in pure Rust: swing a pendulum up and keep it upright.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::env::{Env, EnvSpec, Fault, Step};
use crate::registry::EnvError;

const G: f64 = 10.0;
const M: f64 = 1.0;
const L: f64 = 1.0;
const DT: f64 = 0.05;
const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f64 = 2.0;

/// Gym's Pendulum-v0: θ = 0 upright, obs `[cos θ, sin θ, θ̇]`, torque in [−2, 2],
/// reward `−(norm(θ)² + 0.1 θ̇² + 0.001 u²)` from the state before the update,
/// never terminal, 200 steps.
pub struct Pendulum {
    spec: EnvSpec,
    theta: [f64; 1],
    theta_dot: [f64; 1],
    obs: [f64; 3],
    rng: ChaCha8Rng,
    t: usize,
}

/// `((x + π) mod 2π) − π`, Gym's `angle_normalize`.
pub(crate) fn angle_normalize(x: f64) -> f64 {
    use std::f64::consts::PI;
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Pendulum {
    /// A pendulum hanging still (call [`Env::reset`] before stepping).
    pub fn new() -> Self {
        let mut env = Pendulum {
            spec: EnvSpec {
                name: "Pendulum-v0",
                obs_dim: 3,
                act_dim: 1,
                action_low: vec![-MAX_TORQUE],
                action_high: vec![MAX_TORQUE],
                timestep: DT,
                frame_skip: 1,
                dt: DT,
                max_steps: 200,
                nq: 1,
                nv: 1,
                model: None,
            },
            theta: [std::f64::consts::PI],
            theta_dot: [0.0],
            obs: [0.0; 3],
            rng: ChaCha8Rng::seed_from_u64(0),
            t: 0,
        };
        env.observe();
        env
    }

    fn observe(&mut self) {
        let th = self.theta[0];
        self.obs = [libm::cos(th), libm::sin(th), self.theta_dot[0]];
    }
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

impl Env for Pendulum {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        use std::f64::consts::PI;
        if let Some(seed) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(seed);
        }
        self.theta = [self.rng.random_range(-PI..PI)];
        self.theta_dot = [self.rng.random_range(-1.0..1.0)];
        self.t = 0;
        self.observe();
        &self.obs
    }

    fn step(&mut self, action: &[f64]) -> Step {
        assert_eq!(
            action.len(),
            1,
            "Pendulum-v0: action of length {}",
            action.len()
        );
        if !action[0].is_finite() {
            log::warn!(
                "Pendulum-v0: non-finite action {} at step {}; episode ended",
                action[0],
                self.t
            );
            return Step::faulted(Fault::NonFiniteAction);
        }
        let (th, thdot) = (self.theta[0], self.theta_dot[0]);
        let u = action[0].clamp(-MAX_TORQUE, MAX_TORQUE);
        let norm = angle_normalize(th);
        let cost = norm * norm + 0.1 * thdot * thdot + 0.001 * u * u;
        let new_thdot = thdot
            + (-3.0 * G / (2.0 * L) * libm::sin(th + std::f64::consts::PI) + 3.0 / (M * L * L) * u)
                * DT;
        self.theta = [th + new_thdot * DT];
        self.theta_dot = [new_thdot.clamp(-MAX_SPEED, MAX_SPEED)];
        self.t += 1;
        self.observe();
        Step {
            reward: -cost,
            terminal: false,
            truncated: self.t >= self.spec.max_steps,
            fault: None,
        }
    }

    fn observation(&self) -> &[f64] {
        &self.obs
    }

    fn t(&self) -> usize {
        self.t
    }

    fn qpos(&self) -> &[f64] {
        &self.theta
    }

    fn qvel(&self) -> &[f64] {
        &self.theta_dot
    }

    fn state_size(&self) -> usize {
        2
    }

    fn write_state(&self, out: &mut [f64]) {
        out.copy_from_slice(&[self.theta[0], self.theta_dot[0]]);
    }

    fn restore_state(&mut self, state: &[f64], t: usize) -> Result<(), EnvError> {
        if state.len() != 2 {
            return Err(EnvError::StateSize {
                env: "Pendulum-v0",
                expected: 2,
                got: state.len(),
            });
        }
        if state.iter().any(|x| !x.is_finite()) {
            return Err(EnvError::NonFiniteState { env: "Pendulum-v0" });
        }
        self.theta = [state[0]];
        self.theta_dot = [state[1]];
        self.t = t;
        self.observe();
        Ok(())
    }
}
