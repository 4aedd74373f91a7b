//! `batchrl`: the command line of batchrl. Thin glue over the library crates:
//! it parses arguments, calls them, prints tables and maps errors to exit codes
//! (0 success, 1 run failure, 2 bad input).
//!
//! The top of batchrl's stack (`runner` → `eval` → `batch-gen` → `agents` →
//! `nn`, with `mjenv` beside). It owns the experiment spec and its scales
//! (`spec`), the expansion of a spec into behavioural, batch and run cells
//! with their files (`cells`), the local scheduler with lock files, shards
//! and the Slurm script (`sweep`, `run_cmd`), and the progress bars; the
//! numerics all live below it (see docs/ARCHITECTURE.md).

mod batch_cmd;
mod bench_cmd;
mod cells;
mod env_cmd;
mod error;
mod frontier;
mod lease;

use error::CliError;
mod progress;
mod run_cmd;
mod spec;
mod sweep;
mod toy_cmd;

use std::process::ExitCode;

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

/// Offline ("batch") reinforcement learning on MuJoCo: BCQ and its baselines.
#[derive(Parser)]
#[command(
    name = "batchrl",
    version,
    about,
    propagate_version = true,
    after_help = "Environment: BATCHRL_KERNELS=avx512|avx2|portable pins the f32 kernel path \
                  (default: the fastest this CPU has; every path gives the same numbers)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Runs an experiment spec: its batches, then its runs, resumably; ends
    /// with summary.md and the figures.
    Run(run_cmd::RunArgs),
    /// Lists a spec's cells, their dependencies and status (--slurm: an sbatch script).
    Plan(run_cmd::PlanArgs),
    /// Describes an .mcap run log, or tabulates a results dir (and writes its summary.md).
    Inspect {
        /// An .mcap file or a results dir (results/<spec>/<scale>).
        path: PathBuf,
        /// Also write every run's returns, value estimates and true values
        /// of the results dir as one long CSV table (env, batch, agent,
        /// seed, iteration, metric, value) to this file.
        #[arg(long, value_name = "OUT.csv")]
        csv: Option<PathBuf>,
    },
    /// Draws the paper-style figures of a results dir.
    Plot {
        /// The results dir (results/<spec>/<scale>).
        dir: PathBuf,
        /// The figure to write (.png or .svg; default: <dir>/figures/<spec>.png and .svg,
        /// or <spec>-normalized.png and .svg).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Returns as normalized scores, 100 · (R − lo)/(hi − lo), with the summary's lo
        /// and hi: a dataset's ref_min_score and ref_max_score, or the random policy's
        /// and the behavioural return.
        #[arg(long)]
        normalized: bool,
    },
    /// The simulated tasks: list them, describe one, or record a rollout.
    #[command(subcommand)]
    Env(env_cmd::EnvCommand),
    /// Generates (or reuses) a spec's batches; or describes or exports a batch file.
    Batch(BatchArgs),
    /// Throughput figures, printed as a table.
    #[command(subcommand)]
    Bench(bench_cmd::BenchCommand),
    /// The tabular experiments: KBRL, BCQL and Q-learning on the Figure 3 MDP,
    /// and BCQL against the batch-constrained optimum (Theorem 4) on random MDPs.
    Toy {
        /// Discount factor γ, in [0, 1) (default 0.99, or the spec's).
        #[arg(long, allow_negative_numbers = true)]
        gamma: Option<f64>,
        /// Seed of the random MDPs and batches (default 0, or the spec's).
        #[arg(long)]
        seed: Option<u64>,
        /// A toy spec (experiments/toy.toml) giving the settings.
        #[arg(long)]
        spec: Option<PathBuf>,
        /// The spec's scale.
        #[arg(long, default_value = "paper")]
        scale: String,
        /// Also write the report to this file.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// `batchrl batch SPEC.toml [--scale S]`, or `batch info FILE`, `batch export FILE --npz OUT`.
#[derive(Args)]
#[command(args_conflicts_with_subcommands = true)]
struct BatchArgs {
    #[command(subcommand)]
    command: Option<batch_cmd::BatchCommand>,
    /// The experiment spec whose batches to generate.
    spec: Option<PathBuf>,
    /// The scale.
    #[arg(long, default_value = "paper")]
    scale: String,
    /// The shared batch cache (default: results/.batches).
    #[arg(long)]
    cache: Option<PathBuf>,
    #[command(flatten)]
    lock: run_cmd::LockArgs,
}

/// A listing piped into `head` ends quietly when the pipe closes, as Unix
/// tools do (Rust ignores SIGPIPE, so `println!` would panic). Not for `run`
/// and `batch SPEC`, whose work must not die with a closed pipe.
fn quit_on_closed_pipe() {
    // SAFETY: resetting a signal to its default disposition, before any
    // other thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn"))
        .format_timestamp(None)
        .init();
    let cli = Cli::parse();
    // A kernel path pinned by `BATCHRL_KERNELS` that this CPU lacks (or no
    // path's name) is bad input, refused before any work.
    if let Err(e) = nn::KernelPath::from_env() {
        eprintln!("batchrl: {e}");
        return ExitCode::from(2);
    }
    // `batch info` and `batch export` are listings; `batch SPEC` generates.
    let works = matches!(
        cli.command,
        Command::Run(_) | Command::Batch(BatchArgs { command: None, .. })
    );
    if !works {
        quit_on_closed_pipe();
    }
    let result = match cli.command {
        Command::Env(cmd) => env_cmd::run(cmd),
        Command::Run(args) => run_cmd::run(args),
        Command::Plan(args) => run_cmd::plan(args),
        Command::Inspect { path, csv } => run_cmd::inspect(&path, csv.as_deref()),
        Command::Plot {
            dir,
            out,
            normalized,
        } => run_cmd::plot(&dir, out.as_deref(), normalized),
        Command::Batch(BatchArgs {
            command: Some(cmd), ..
        }) => batch_cmd::run(cmd),
        Command::Batch(BatchArgs {
            command: None,
            spec: Some(spec),
            scale,
            cache,
            lock,
        }) => run_cmd::batches(&run_cmd::Target {
            spec,
            scale,
            out: None,
            cache,
            lock,
        }),
        Command::Batch(BatchArgs {
            command: None,
            spec: None,
            ..
        }) => Err(CliError::BadInput(
            "batch: give a spec (batchrl batch SPEC.toml) or a subcommand (info, export)".into(),
        )),
        Command::Bench(cmd) => bench_cmd::run(cmd),
        Command::Toy {
            gamma,
            seed,
            spec,
            scale,
            out,
        } => toy_cmd::run(spec.as_deref(), &scale, gamma, seed, out.as_ref()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("batchrl: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
