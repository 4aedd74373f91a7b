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
}

pub fn run(cmd: BenchCommand) -> Result<(), CliError> {
    match cmd {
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
                "(single thread; overhead = raw rate / env rate − 1, the wrapper's share over bare MuJoCo)"
            );
            Ok(())
        }
    }
}
