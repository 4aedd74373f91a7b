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
}

fn main() -> ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn"))
        .format_timestamp(None)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Env(cmd) => env_cmd::run(cmd),
        Command::Bench(cmd) => bench_cmd::run(cmd),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("batchrl: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
