//! `mjenv`: the simulated tasks of the BCQ paper, exactly as Gym "v1" defined
//! them, on MuJoCo 3.17.0 (Hopper-v1, Walker2d-v1, HalfCheetah-v1, Reacher-v1,
//! InvertedPendulum-v1), plus Pendulum-v0 in pure Rust; and Gymnasium 1.4.0's
//! v5 tasks, exactly as `gymnasium.make(ID)` runs them (Hopper-v5, Walker2d-v5,
//! HalfCheetah-v5, Ant-v5, Reacher-v5, InvertedPendulum-v5), for datasets
//! recorded on them.
//!
//! Every task implements [`Env`]: seeded resets, steps that tell a true
//! terminal from a time-limit truncation, and exact snapshots of the
//! integration state, so that a trajectory restored from any stored state
//! replays bit for bit. [`VecEnv`] steps many instances side by side for
//! batched evaluation. The crate knows nothing of learning.
//!
//! In batchrl's stack (`runner` → `eval` → `batch-gen` → `agents` → `nn`)
//! it stands beside the learning crates: `batch-gen` steps it to collect
//! batches and `eval` to evaluate agents. It owns the `Env` trait, the tasks
//! over `models/*.xml` (MuJoCo through mujoco-rs), Pendulum-v0, `VecEnv` and
//! `bench env`. A new task is a [`MujocoTask`] under `tasks/`, its name in
//! [`TASK_NAMES`] and a branch of [`make_many`] (see docs/ARCHITECTURE.md).
//!
//! ```no_run
//! use mjenv::{make, Env};
//! let mut env = make("Hopper-v1").unwrap();
//! env.reset(Some(0));
//! let action = vec![0.0; env.spec().act_dim];
//! let step = env.step(&action);
//! println!("reward {} terminal {}", step.reward, step.terminal);
//! ```

pub mod bench;
mod env;
mod model;
mod mujoco_env;
mod pendulum;
mod registry;
mod tasks;
mod vec_env;

pub use env::{Env, EnvSpec, Fault, Snapshot, Step};
pub use model::{ModelError, ModelFile, load_file, model_file};
pub use mujoco_env::MujocoEnv;
pub use pendulum::Pendulum;
pub use registry::{EnvError, TASK_NAMES, make, make_many, model_of};
pub use tasks::{
    AntV5, HalfCheetah, HalfCheetahV5, Hopper, HopperV5, InvertedPendulum, InvertedPendulumV5,
    MujocoTask, Reacher, ReacherV5, Walker2d, Walker2dV5,
};
pub use vec_env::VecEnv;
