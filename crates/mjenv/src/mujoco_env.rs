//! [`MujocoEnv`]: the Gym `MujocoEnv` step loop over a [`MujocoTask`].

use std::sync::Arc;

use mujoco_rs::mujoco_c::{mjtState, mjtWarning};
use mujoco_rs::prelude::{MjData, MjModel};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::env::{Env, EnvSpec, Fault, Step};
use crate::model::ModelError;
use crate::registry::EnvError;
use crate::tasks::MujocoTask;

/// The physics data of a task: shares its compiled model with every other instance.
pub type Data = MjData<Arc<MjModel>>;

/// What a snapshot stores of the physics: time, qpos, qvel, actuator
/// activations and the solver's warm start (`qacc_warmstart`). The other
/// components of MuJoCo's `mjSTATE_INTEGRATION` are constant in these tasks (no
/// applied forces, mocap bodies, equality constraints, plugins or user data) or
/// overwritten before the next step (`ctrl`), so this subset restores the
/// simulation bit for bit; the tests check that against the full integration
/// state. The task's [`MujocoTask::CARRIED`] values follow it in a snapshot.
pub(crate) const SNAPSHOT_SPEC: u32 = mjtState::mjSTATE_TIME as u32
    | mjtState::mjSTATE_QPOS as u32
    | mjtState::mjSTATE_QVEL as u32
    | mjtState::mjSTATE_ACT as u32
    | mjtState::mjSTATE_WARMSTART as u32;

/// The warnings MuJoCo raises when it meets a diverging simulation (it then
/// resets the data, so the state after the step is not the physics' result).
const DIVERGENCE_WARNINGS: [mjtWarning; 3] = [
    mjtWarning::mjWARN_BADQPOS,
    mjtWarning::mjWARN_BADQVEL,
    mjtWarning::mjWARN_BADQACC,
];

/// A MuJoCo task: `frame_skip` `mj_step` calls per env step with the action as
/// `ctrl` (then `mj_rnePostConstraint` where the task reads contact forces), the
/// task's reward, termination, observation and reset noise.
pub struct MujocoEnv<T: MujocoTask> {
    task: T,
    spec: EnvSpec,
    data: Data,
    rng: ChaCha8Rng,
    obs: Vec<f64>,
    t: usize,
    /// Scratch buffers for the reset state.
    qpos0: Vec<f64>,
    qvel0: Vec<f64>,
}

impl<T: MujocoTask> MujocoEnv<T> {
    /// Compiles the task's built-in model and creates an env in the model's
    /// initial state (call [`Env::reset`] before stepping).
    ///
    /// # Errors
    /// If MuJoCo cannot load the model file.
    pub fn new() -> Result<Self, ModelError> {
        let file = T::model_file();
        Ok(Self::with_model(file.load()?))
    }

    /// Creates an env over an already compiled model of this task (instances
    /// may share one model).
    pub fn with_model(model: Arc<MjModel>) -> Self {
        let task = T::new(&model);
        let ctrlrange = model.actuator_ctrlrange();
        let timestep = model.opt().timestep;
        let spec = EnvSpec {
            name: T::NAME,
            obs_dim: T::OBS_DIM,
            act_dim: ctrlrange.len(),
            action_low: ctrlrange.iter().map(|r| r[0]).collect(),
            action_high: ctrlrange.iter().map(|r| r[1]).collect(),
            timestep,
            frame_skip: T::FRAME_SKIP,
            dt: timestep * T::FRAME_SKIP as f64,
            max_steps: T::MAX_STEPS,
            nq: model.ffi().nq as usize,
            nv: model.ffi().nv as usize,
            model: Some(T::model_file()),
        };
        let (nq, nv) = (spec.nq, spec.nv);
        let mut data = MjData::new(model);
        data.forward();
        let mut env = MujocoEnv {
            task,
            spec,
            data,
            rng: ChaCha8Rng::seed_from_u64(0),
            obs: vec![0.0; T::OBS_DIM],
            t: 0,
            qpos0: vec![0.0; nq],
            qvel0: vec![0.0; nv],
        };
        env.observe();
        env
    }

    /// Sets the positions and velocities (Gym's `set_state`: the rest of the
    /// data as a reset leaves it, then `mj_forward`); the step index is kept.
    ///
    /// # Panics
    /// If the slices do not have `nq` and `nv` values.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.reset();
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
        self.observe();
    }

    /// The MuJoCo data (for tests and tools that read physics quantities).
    pub fn data(&self) -> &Data {
        &self.data
    }

    /// The compiled model.
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    fn observe(&mut self) {
        if T::NEEDS_KINEMATICS {
            // Positions of bodies for the current state (mj_step leaves them at
            // its last intermediate stage).
            self.data.kinematics();
        }
        self.task.observe(&self.data, &mut self.obs);
    }

    fn divergence_warnings(&self) -> i32 {
        let warnings = self.data.warning();
        DIVERGENCE_WARNINGS
            .iter()
            .map(|w| warnings[*w as usize].number)
            .sum()
    }
}

impl<T: MujocoTask> Env for MujocoEnv<T> {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        if let Some(seed) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(seed);
        }
        let (mut qpos, mut qvel) = (
            std::mem::take(&mut self.qpos0),
            std::mem::take(&mut self.qvel0),
        );
        qpos.copy_from_slice(self.model().qpos0());
        qvel.fill(0.0);
        self.task.reset_noise(&mut qpos, &mut qvel, &mut self.rng);
        self.set_state(&qpos, &qvel);
        (self.qpos0, self.qvel0) = (qpos, qvel);
        self.t = 0;
        &self.obs
    }

    fn step(&mut self, action: &[f64]) -> Step {
        assert_eq!(
            action.len(),
            self.spec.act_dim,
            "{}: action of length {} (expected {})",
            T::NAME,
            action.len(),
            self.spec.act_dim
        );
        if action.iter().any(|a| !a.is_finite()) {
            log::warn!(
                "{}: non-finite action {action:?} at step {}; episode ended",
                T::NAME,
                self.t
            );
            return Step::faulted(Fault::NonFiniteAction);
        }
        let before = self.task.before_step(&self.data, action);
        let warnings = self.divergence_warnings();
        // MuJoCo clamps ctrl to the control range; the task's control cost sees the raw action.
        self.data.ctrl_mut().copy_from_slice(action);
        for _ in 0..T::FRAME_SKIP {
            self.data.step();
        }
        if T::CONTACT_FORCES {
            self.data.rne_post_constraint();
        }
        self.t += 1;
        let finite = self.data.qpos().iter().all(|x| x.is_finite())
            && self.data.qvel().iter().all(|x| x.is_finite());
        if !finite || self.divergence_warnings() != warnings {
            log::warn!(
                "{}: the simulation diverged at step {}; episode ended",
                T::NAME,
                self.t
            );
            return Step::faulted(Fault::NonFiniteState);
        }
        self.observe();
        let (reward, terminal) =
            self.task
                .after_step(before, &self.data, &self.obs, action, self.spec.dt);
        Step {
            reward,
            terminal,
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
        self.data.qpos()
    }

    fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }

    fn state_size(&self) -> usize {
        self.model().state_size(SNAPSHOT_SPEC) + T::CARRIED
    }

    fn write_state(&self, out: &mut [f64]) {
        assert_eq!(
            out.len(),
            self.state_size(),
            "{}: state buffer of wrong length",
            T::NAME
        );
        let (physics, carried) = out.split_at_mut(out.len() - T::CARRIED);
        self.data.read_state_into(SNAPSHOT_SPEC, physics);
        self.task.save_carried(&self.data, carried);
    }

    fn restore_state(&mut self, state: &[f64], t: usize) -> Result<(), EnvError> {
        let expected = self.state_size();
        if state.len() != expected {
            return Err(EnvError::StateSize {
                env: T::NAME,
                expected,
                got: state.len(),
            });
        }
        if state.iter().any(|x| !x.is_finite()) {
            return Err(EnvError::NonFiniteState { env: T::NAME });
        }
        let (physics, carried) = state.split_at(state.len() - T::CARRIED);
        self.data
            .set_state(physics, SNAPSHOT_SPEC)
            .map_err(|e| EnvError::Restore {
                env: T::NAME,
                message: e.to_string(),
            })?;
        self.data.forward();
        self.task.restore_carried(&mut self.data, carried);
        self.t = t;
        self.observe();
        Ok(())
    }
}
