//! `batchrl`: the command line of batchrl. Thin glue over the library crates:
//! it parses arguments, calls them, prints tables and maps errors to exit codes
//! (0 success, 1 run failure, 2 bad input).

mod bench_cmd;
mod env_cmd;
mod error;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Offline ("batch") reinforcement learning on MuJoCo: BCQ and its baselines.
#[derive(Parser)]
#[command(name = "batchrl", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The simulated tasks: list them, describe one, or record a rollout.
    #[command(subcommand)]
    Env(env_cmd::EnvCommand),
    /// Throughput figures, printed as a table.
    #[command(subcommand)]
    Bench(bench_cmd::BenchCommand),
    /// The tabular experiments: KBRL, BCQL and Q-learning on the Figure 3 MDP,
    /// and BCQL against the batch-constrained optimum (Theorem 4) on random MDPs.
    Toy {
        /// Discount factor γ, in [0, 1).
        #[arg(long, default_value_t = 0.99)]
        gamma: f64,
        /// Seed of the random MDPs and batches.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

fn main() -> ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn"))
        .format_timestamp(None)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Env(cmd) => env_cmd::run(cmd),
        Command::Bench(cmd) => bench_cmd::run(cmd),
        Command::Toy { gamma, seed } => agents::tabular::toy_report(gamma, seed)
            .map(|report| print!("{report}"))
            .map_err(|e| error::CliError::BadInput(format!("toy: {e}"))),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("batchrl: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
