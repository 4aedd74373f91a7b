//! `batchrl env list | info ENV | rollout ...`.

use std::io::Write;
use std::path::{Path, PathBuf};

use clap::{Subcommand, ValueEnum};
use mjenv::{Env, EnvSpec, TASK_NAMES, make};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use batch_gen::Output;

use crate::error::CliError;

#[derive(Subcommand)]
pub enum EnvCommand {
    /// Lists the tasks with their dimensions.
    List,
    /// Describes one task: dims, bounds, dt, frame_skip, max_steps, nq, nv, model file and its sha256.
    Info {
        /// Task name, e.g. Hopper-v1 (see `batchrl env list`).
        env: String,
    },
    /// Runs one episode and writes it as CSV, one row per step.
    ///
    /// Columns: t, qpos_0.., qvel_0.. (the state before the step), obs_0..
    /// (the observation before the step), action_0.., reward, terminal,
    /// truncated (0 or 1), all numbers at full f64 precision.
    Rollout {
        /// Task name.
        #[arg(long)]
        env: String,
        /// Seed of the reset noise and of the random policy.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Stop after this many steps even if the episode goes on.
        #[arg(long, default_value_t = 1000)]
        steps: usize,
        /// The policy: uniform random actions within the bounds, or all-zero actions.
        #[arg(long, value_enum, default_value_t = Policy::Random)]
        policy: Policy,
        /// CSV file to write.
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(Clone, Copy, ValueEnum)]
pub enum Policy {
    Random,
    Zero,
}

pub fn run(cmd: EnvCommand) -> Result<(), CliError> {
    match cmd {
        EnvCommand::List => {
            println!(
                "{:<22}{:>5}{:>5}{:>9}{:>11}  model",
                "env", "obs", "act", "dt", "max_steps"
            );
            for name in TASK_NAMES {
                let env = make(name)?;
                let s = env.spec();
                let model = s.model.map_or("(pure Rust)", |m| m.path);
                println!(
                    "{:<22}{:>5}{:>5}{:>9}{:>11}  {model}",
                    s.name, s.obs_dim, s.act_dim, s.dt, s.max_steps
                );
            }
            Ok(())
        }
        EnvCommand::Info { env } => {
            let env = make(&env)?;
            print!("{}", describe(env.spec()));
            Ok(())
        }
        EnvCommand::Rollout {
            env,
            seed,
            steps,
            policy,
            out,
        } => {
            let mut env = make(&env)?;
            let written = rollout(env.as_mut(), seed, steps, policy, &out)?;
            eprintln!(
                "wrote {written} steps of {} to {}",
                env.spec().name,
                out.display()
            );
            Ok(())
        }
    }
}

fn describe(s: &EnvSpec) -> String {
    let bounds = |v: &[f64]| {
        v.iter()
            .map(|b| b.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut text = format!(
        "name        {}\nobs_dim     {}\nact_dim     {}\naction_low  [{}]\naction_high [{}]\n\
         timestep    {}\nframe_skip  {}\ndt          {}\nmax_steps   {}\nnq          {}\nnv          {}\n",
        s.name,
        s.obs_dim,
        s.act_dim,
        bounds(&s.action_low),
        bounds(&s.action_high),
        s.timestep,
        s.frame_skip,
        s.dt,
        s.max_steps,
        s.nq,
        s.nv,
    );
    match s.model {
        Some(m) => text += &format!("model       {}\nsha256      {}\n", m.path, m.sha256()),
        None => text += "model       none (pure Rust dynamics)\n",
    }
    text
}

/// Writes one episode to `out` (through [`Output`]: a regular file is
/// replaced whole, a device or FIFO written through, a symlink's target
/// written) and returns the number of steps written.
fn rollout(
    env: &mut dyn Env,
    seed: u64,
    steps: usize,
    policy: Policy,
    out: &Path,
) -> Result<usize, CliError> {
    let spec = env.spec().clone();
    let mut w = Output::create(out)?;
    let io_err = |e: std::io::Error| {
        CliError::from(batch_gen::OutputError::Write {
            path: out.to_owned(),
            source: e,
        })
    };

    let mut header = vec!["t".to_string()];
    header.extend((0..spec.nq).map(|i| format!("qpos_{i}")));
    header.extend((0..spec.nv).map(|i| format!("qvel_{i}")));
    header.extend((0..spec.obs_dim).map(|i| format!("obs_{i}")));
    header.extend((0..spec.act_dim).map(|i| format!("action_{i}")));
    header.extend(["reward", "terminal", "truncated"].map(String::from));
    writeln!(w, "{}", header.join(",")).map_err(io_err)?;

    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut action = vec![0.0; spec.act_dim];
    let mut row = String::new();
    env.reset(Some(seed));
    let mut written = 0;
    while written < steps {
        if let Policy::Random = policy {
            for (j, a) in action.iter_mut().enumerate() {
                *a = rng.random_range(spec.action_low[j]..spec.action_high[j]);
            }
        }
        row.clear();
        row += &env.t().to_string();
        for x in env
            .qpos()
            .iter()
            .chain(env.qvel())
            .chain(env.observation())
            .chain(&action)
        {
            row += &format!(",{x}");
        }
        let step = env.step(&action);
        if let Some(fault) = step.fault {
            return Err(CliError::Failed(format!(
                "{}: {fault} at step {}",
                spec.name,
                env.t()
            )));
        }
        row += &format!(
            ",{},{},{}",
            step.reward,
            u8::from(step.terminal),
            u8::from(step.truncated)
        );
        writeln!(w, "{row}").map_err(io_err)?;
        written += 1;
        if step.done() {
            break;
        }
    }
    w.commit()?;
    Ok(written)
}
