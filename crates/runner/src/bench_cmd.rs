//! `batchrl bench env|nn|agent`: throughput tables.

use clap::Subcommand;
use mjenv::TASK_NAMES;

use crate::error::CliError;

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Env steps/s of `Env::step` with random actions (resets included) next to
    /// the raw `mj_step` rate of the same model divided by frame_skip.
    Env {
        /// Env steps timed per task.
        #[arg(long, default_value_t = 20_000)]
        steps: usize,
        /// Only these tasks (comma-separated); all by default.
        #[arg(long, value_delimiter = ',')]
        envs: Vec<String>,
        /// Timings per task; the best of each rate is reported.
        #[arg(long, default_value_t = 3)]
        repeats: usize,
    },
    /// Training iterations/s of each agent at Hopper (11, 3) and HalfCheetah
    /// (17, 6) sizes, single-threaded, with GFLOP/s against the single-core
    /// sgemm peak, measured in alternation with each row's iterations; for
    /// BCQ and DDPG also the share by the FLOP count of the authors' PyTorch
    /// code for the same iteration.
    Agent {
        /// Seconds of training timed per agent and size (about as many
        /// again go to the peak's products in between).
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// Only these agents (comma-separated); all by default.
        #[arg(long, value_delimiter = ',')]
        agents: Vec<String>,
    },
    /// GFLOP/s of the networks that dominate BCQ (forward, backward and
    /// inference), next to this machine's single-core sgemm peak measured in
    /// alternation with each case.
    Nn {
        /// Seconds of each case timed (about as many again go to the peak's
        /// products in between).
        #[arg(long, default_value_t = 1.5)]
        seconds: f64,
        /// State dimension of the networks (11 is Hopper, 17 HalfCheetah).
        #[arg(long, default_value_t = 11)]
        state_dim: usize,
        /// Action dimension of the networks (3 is Hopper, 6 HalfCheetah).
        #[arg(long, default_value_t = 3)]
        action_dim: usize,
    },
}

pub fn run(cmd: BenchCommand) -> Result<(), CliError> {
    match cmd {
        BenchCommand::Agent { seconds, agents } => {
            if !(seconds > 0.0 && seconds.is_finite()) {
                return Err(CliError::BadInput(
                    "bench agent: --seconds must be positive".into(),
                ));
            }
            let names: Vec<&str> = if agents.is_empty() {
                agents::AGENT_NAMES.to_vec()
            } else {
                agents.iter().map(String::as_str).collect()
            };
            let report = agents::bench::run(
                &names,
                std::time::Duration::from_secs_f64(seconds),
                agents::make_default,
            )
            .map_err(|e| CliError::BadInput(format!("bench agent: {e}")))?;
            print!("{report}");
            Ok(())
        }
        BenchCommand::Nn {
            seconds,
            state_dim,
            action_dim,
        } => {
            if !(seconds > 0.0 && seconds.is_finite()) || state_dim == 0 || action_dim == 0 {
                return Err(CliError::BadInput(
                    "bench nn: --seconds must be positive, --state-dim and --action-dim at least 1"
                        .into(),
                ));
            }
            let options = nn::bench::BenchOptions {
                time_per_case: std::time::Duration::from_secs_f64(seconds),
                state_dim,
                action_dim,
                ..Default::default()
            };
            print!("{}", nn::bench::run(&options));
            Ok(())
        }
        BenchCommand::Env {
            steps,
            envs,
            repeats,
        } => {
            let names: Vec<String> = if envs.is_empty() {
                TASK_NAMES.iter().map(|s| s.to_string()).collect()
            } else {
                envs
            };
            println!(
                "{:<22}{:>9}{:>10}{:>16}{:>22}{:>11}",
                "env", "steps", "episodes", "env steps/s", "raw mj_step/s ÷ skip", "overhead"
            );
            for name in &names {
                let b = mjenv::bench::run(name, steps, 0, repeats.max(1))?;
                let raw = b
                    .raw_steps_per_s
                    .map_or("-".to_string(), |r| format!("{r:.0}"));
                let overhead = b
                    .overhead_percent()
                    .map_or("-".to_string(), |o| format!("{o:.1}%"));
                println!(
                    "{:<22}{:>9}{:>10}{:>16.0}{:>22}{:>11}",
                    b.name, b.steps, b.episodes, b.env_steps_per_s, raw, overhead
                );
            }
            println!(
                "(single thread, best of {repeats}; raw = the same episodes through bare mj_resetData/mj_setState/mj_forward/mj_step; overhead = raw rate / env rate − 1)"
            );
            Ok(())
        }
    }
}
