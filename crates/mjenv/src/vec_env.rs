//! [`VecEnv`]: many instances of one task stepped side by side, so a policy
//! can act for all of them with one batched forward pass.

use crate::env::{Env, EnvSpec, Step};
use crate::registry::{EnvError, make_many};

/// N instances of one task with their observations in one row-major
/// `N × obs_dim` buffer. An instance is *active* from its reset (or restore)
/// until a step ends its episode; [`VecEnv::step`] only steps active ones.
pub struct VecEnv {
    envs: Vec<Box<dyn Env>>,
    spec: EnvSpec,
    obs: Vec<f64>,
    active: Vec<bool>,
    steps: Vec<Option<Step>>,
}

impl VecEnv {
    /// `n` instances of the task `name`, sharing one compiled model; all inactive.
    ///
    /// # Errors
    /// As [`crate::make`].
    pub fn new(name: &str, n: usize) -> Result<Self, EnvError> {
        let envs = make_many(name, n)?;
        let spec = match envs.first() {
            Some(env) => env.spec().clone(),
            None => crate::make(name)?.spec().clone(),
        };
        let obs = vec![0.0; n * spec.obs_dim];
        Ok(VecEnv {
            envs,
            spec,
            obs,
            active: vec![false; n],
            steps: vec![None; n],
        })
    }

    /// Number of instances.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Whether there are no instances.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// The task's spec.
    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// Instance `i`.
    pub fn env(&self, i: usize) -> &dyn Env {
        self.envs[i].as_ref()
    }

    /// Resets instance `i` (see [`Env::reset`]) and marks it active.
    pub fn reset(&mut self, i: usize, seed: Option<u64>) {
        self.envs[i].reset(seed);
        self.activate(i);
    }

    /// Restores instance `i` to a stored state and marks it active.
    ///
    /// # Errors
    /// As [`Env::restore_state`]; the instance then stays inactive.
    pub fn restore(&mut self, i: usize, state: &[f64], t: usize) -> Result<(), EnvError> {
        self.active[i] = false;
        self.envs[i].restore_state(state, t)?;
        self.activate(i);
        Ok(())
    }

    fn activate(&mut self, i: usize) {
        let d = self.spec.obs_dim;
        self.obs[i * d..(i + 1) * d].copy_from_slice(self.envs[i].observation());
        self.active[i] = true;
        self.steps[i] = None;
    }

    /// All observations, `len() × obs_dim` row-major (rows of inactive
    /// instances hold their last observation).
    pub fn observations(&self) -> &[f64] {
        &self.obs
    }

    /// Which instances are active.
    pub fn active(&self) -> &[bool] {
        &self.active
    }

    /// Whether any instance is active.
    pub fn any_active(&self) -> bool {
        self.active.iter().any(|a| *a)
    }

    /// Steps every active instance with its row of `actions` (`len() × act_dim`,
    /// rows of inactive instances are ignored). Returns each instance's step,
    /// `None` for those that were inactive; an instance whose episode ends
    /// becomes inactive.
    ///
    /// # Panics
    /// If `actions` has the wrong length.
    pub fn step(&mut self, actions: &[f64]) -> &[Option<Step>] {
        let (a, d) = (self.spec.act_dim, self.spec.obs_dim);
        assert_eq!(
            actions.len(),
            self.len() * a,
            "VecEnv::step: actions of wrong length"
        );
        for (i, env) in self.envs.iter_mut().enumerate() {
            if !self.active[i] {
                self.steps[i] = None;
                continue;
            }
            let step = env.step(&actions[i * a..(i + 1) * a]);
            self.obs[i * d..(i + 1) * d].copy_from_slice(env.observation());
            self.active[i] = !step.done();
            self.steps[i] = Some(step);
        }
        &self.steps
    }
}
