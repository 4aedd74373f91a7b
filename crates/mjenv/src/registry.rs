//! Task names and their constructors.

use crate::env::Env;
use crate::model::ModelError;
use crate::mujoco_env::MujocoEnv;
use crate::pendulum::Pendulum;
use crate::tasks::{
    AntV5, HalfCheetah, HalfCheetahV5, Hopper, HopperV5, InvertedPendulum, InvertedPendulumV5,
    Reacher, ReacherV5, Walker2d, Walker2dV5,
};

/// Every task the registry knows: the paper's Gym v1 tasks and Pendulum-v0 in
/// the paper's order, then Gymnasium 1.4.0's v5 tasks.
pub const TASK_NAMES: &[&str] = &[
    "Hopper-v1",
    "Walker2d-v1",
    "HalfCheetah-v1",
    "Reacher-v1",
    "InvertedPendulum-v1",
    "Pendulum-v0",
    "Hopper-v5",
    "Walker2d-v5",
    "HalfCheetah-v5",
    "Ant-v5",
    "Reacher-v5",
    "InvertedPendulum-v5",
];

/// Errors of creating or restoring an env.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// No task has this name.
    #[error("unknown env '{name}' (known: {})", TASK_NAMES.join(", "))]
    Unknown {
        /// The name asked for.
        name: String,
    },
    /// The task's model could not be loaded.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A state to restore has the wrong length.
    #[error("{env}: a state of {got} values cannot be restored (expected {expected})")]
    StateSize {
        /// The task.
        env: &'static str,
        /// Values the task's state has.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// A state to restore holds a NaN or an infinity.
    #[error("{env}: refusing to restore a state with a non-finite value")]
    NonFiniteState {
        /// The task.
        env: &'static str,
    },
    /// MuJoCo refused the state.
    #[error("{env}: MuJoCo could not restore the state: {message}")]
    Restore {
        /// The task.
        env: &'static str,
        /// MuJoCo's message.
        message: String,
    },
}

/// Creates the task called `name` (one of [`TASK_NAMES`]).
///
/// # Errors
/// [`EnvError::Unknown`] for an unknown name, [`EnvError::Model`] if its model fails to load.
pub fn make(name: &str) -> Result<Box<dyn Env>, EnvError> {
    let mut envs = make_many(name, 1)?;
    Ok(envs.remove(0))
}

/// The model file of the task `name` (`None` for Pendulum-v0, which has
/// none), without compiling it: what content hashes need, cheaply.
///
/// # Errors
/// [`EnvError::Unknown`] for a name that is no task.
pub fn model_of(name: &str) -> Result<Option<crate::ModelFile>, EnvError> {
    use crate::MujocoTask;
    match name {
        "Hopper-v1" => Ok(Some(Hopper::model_file())),
        "Walker2d-v1" => Ok(Some(Walker2d::model_file())),
        "HalfCheetah-v1" => Ok(Some(HalfCheetah::model_file())),
        "Reacher-v1" => Ok(Some(Reacher::model_file())),
        "InvertedPendulum-v1" => Ok(Some(InvertedPendulum::model_file())),
        "Hopper-v5" => Ok(Some(HopperV5::model_file())),
        "Walker2d-v5" => Ok(Some(Walker2dV5::model_file())),
        "HalfCheetah-v5" => Ok(Some(HalfCheetahV5::model_file())),
        "Ant-v5" => Ok(Some(AntV5::model_file())),
        "Reacher-v5" => Ok(Some(ReacherV5::model_file())),
        "InvertedPendulum-v5" => Ok(Some(InvertedPendulumV5::model_file())),
        "Pendulum-v0" => Ok(None),
        _ => Err(EnvError::Unknown {
            name: name.to_string(),
        }),
    }
}

/// `n` instances of the task `name`; MuJoCo tasks share one compiled model.
///
/// # Errors
/// As [`make`].
pub fn make_many(name: &str, n: usize) -> Result<Vec<Box<dyn Env>>, EnvError> {
    fn shared<T: crate::MujocoTask>(n: usize) -> Result<Vec<Box<dyn Env>>, EnvError> {
        let model = T::model_file().load()?;
        Ok((0..n)
            .map(|_| Box::new(MujocoEnv::<T>::with_model(model.clone())) as Box<dyn Env>)
            .collect())
    }
    match name {
        "Hopper-v1" => shared::<Hopper>(n),
        "Walker2d-v1" => shared::<Walker2d>(n),
        "HalfCheetah-v1" => shared::<HalfCheetah>(n),
        "Reacher-v1" => shared::<Reacher>(n),
        "InvertedPendulum-v1" => shared::<InvertedPendulum>(n),
        "Hopper-v5" => shared::<HopperV5>(n),
        "Walker2d-v5" => shared::<Walker2dV5>(n),
        "HalfCheetah-v5" => shared::<HalfCheetahV5>(n),
        "Ant-v5" => shared::<AntV5>(n),
        "Reacher-v5" => shared::<ReacherV5>(n),
        "InvertedPendulum-v5" => shared::<InvertedPendulumV5>(n),
        "Pendulum-v0" => Ok((0..n)
            .map(|_| Box::new(Pendulum::new()) as Box<dyn Env>)
            .collect()),
        _ => Err(EnvError::Unknown {
            name: name.to_string(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_of_names_the_model_each_task_compiles() {
        for name in TASK_NAMES {
            let made = make(name).unwrap().spec().model.map(|m| m.sha256());
            let named = model_of(name).unwrap().map(|m| m.sha256());
            assert_eq!(made, named, "{name}");
        }
        assert!(matches!(
            model_of("Hopper-v9"),
            Err(EnvError::Unknown { .. })
        ));
    }
}
