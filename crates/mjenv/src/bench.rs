//! `batchrl bench env`: env steps per second of [`Env::step`] next to the raw
//! `mj_step` rate of the same model, measured in the same run.

use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::registry::{EnvError, make};

/// One task's throughput.
#[derive(Clone, Debug)]
pub struct EnvBench {
    /// Task name.
    pub name: &'static str,
    /// Env steps timed.
    pub steps: usize,
    /// Episodes those steps made up.
    pub episodes: usize,
    /// `Env::step` calls per second, resets included.
    pub env_steps_per_s: f64,
    /// Raw MuJoCo: `mj_step` calls per second over the same states and actions,
    /// divided by `frame_skip` (`None` for Pendulum-v0, which has no MuJoCo model).
    pub raw_steps_per_s: Option<f64>,
}

impl EnvBench {
    /// The wrapper's cost relative to raw MuJoCo, in percent of the env step time.
    pub fn overhead_percent(&self) -> Option<f64> {
        self.raw_steps_per_s
            .map(|raw| 100.0 * (raw / self.env_steps_per_s - 1.0))
    }
}

/// Measures `name` over `steps` env steps with uniform random actions (seeded),
/// resetting whenever an episode ends; then replays the very same episodes
/// (start states and actions) through bare `mj_step` calls. Both are timed
/// `repeats` times, alternating, and the best rate of each is kept, which
/// damps the noise of a shared machine.
///
/// # Errors
/// As [`make`].
pub fn run(name: &str, steps: usize, seed: u64, repeats: usize) -> Result<EnvBench, EnvError> {
    let mut best = measure(name, steps, seed)?;
    for _ in 1..repeats {
        let next = measure(name, steps, seed)?;
        best.env_steps_per_s = best.env_steps_per_s.max(next.env_steps_per_s);
        best.raw_steps_per_s = best
            .raw_steps_per_s
            .zip(next.raw_steps_per_s)
            .map(|(a, b)| a.max(b));
    }
    Ok(best)
}

fn measure(name: &str, steps: usize, seed: u64) -> Result<EnvBench, EnvError> {
    let mut env = make(name)?;
    let spec = env.spec().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let actions: Vec<f64> = (0..steps)
        .flat_map(|_| {
            (0..spec.act_dim)
                .map(|j| rng.random_range(spec.action_low[j]..spec.action_high[j]))
                .collect::<Vec<_>>()
        })
        .collect();

    // Episode starts as (index of first step, state) for the replay.
    let mut starts: Vec<(usize, Vec<f64>)> = Vec::new();
    let mut state = vec![0.0; env.state_size()];
    let record = spec.model.is_some();
    let started = Instant::now();
    env.reset(Some(seed));
    let mut episodes = 1;
    if record {
        env.write_state(&mut state);
        starts.push((0, state.clone()));
    }
    for (i, action) in actions.chunks_exact(spec.act_dim).enumerate() {
        if env.step(action).done() {
            env.reset(None);
            episodes += 1;
            if record {
                env.write_state(&mut state);
                starts.push((i + 1, state.clone()));
            }
        }
    }
    let env_secs = started.elapsed().as_secs_f64();

    let raw_steps_per_s = match spec.model {
        Some(file) => Some(raw_replay(file, &spec, &actions, &starts)?),
        None => None,
    };
    Ok(EnvBench {
        name: spec.name,
        steps,
        episodes,
        env_steps_per_s: steps as f64 / env_secs,
        raw_steps_per_s,
    })
}

/// Replays the episodes with nothing but the MuJoCo calls an env makes:
/// `mj_resetData`, `mj_setState` and `mj_forward` at each start (a reset), then
/// `frame_skip` × (`ctrl` ← action, `mj_step`) per env step. (Ant-v5's
/// `mj_rnePostConstraint` after the steps counts as its env's overhead.)
fn raw_replay(
    file: crate::ModelFile,
    spec: &crate::EnvSpec,
    actions: &[f64],
    starts: &[(usize, Vec<f64>)],
) -> Result<f64, EnvError> {
    let mut data = mujoco_rs::prelude::MjData::new(file.load()?);
    // A snapshot's physics state, without the values a task carries after it.
    let physics = data.model().state_size(crate::mujoco_env::SNAPSHOT_SPEC);
    let n = actions.len() / spec.act_dim;
    let started = Instant::now();
    let mut next = 0;
    for i in 0..n {
        if next < starts.len() && starts[next].0 == i {
            data.reset();
            data.set_state(&starts[next].1[..physics], crate::mujoco_env::SNAPSHOT_SPEC)
                .expect("a state of this model");
            data.forward();
            next += 1;
        }
        data.ctrl_mut()
            .copy_from_slice(&actions[i * spec.act_dim..(i + 1) * spec.act_dim]);
        for _ in 0..spec.frame_skip {
            data.step();
        }
    }
    Ok(n as f64 / started.elapsed().as_secs_f64())
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_task_benches_with_both_rates() {
        for name in crate::TASK_NAMES {
            let b = super::run(name, 60, 0, 1).unwrap();
            assert!(b.env_steps_per_s > 0.0, "{name}");
            assert_eq!(
                b.raw_steps_per_s.is_some(),
                *name != "Pendulum-v0",
                "{name}"
            );
        }
    }
}
