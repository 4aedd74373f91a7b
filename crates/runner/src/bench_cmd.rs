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
    /// Seconds `plan` takes on a generated spec of about N cells (Pendulum
    /// random and imitation batches over many seeds and agents): reading
    /// the spec, expanding it, every cell's status, the listing and plan.json.
    Plan {
        /// Cells of the generated spec (250 to 1 000 000).
        #[arg(long, default_value_t = 100_000)]
        cells: usize,
    },
    /// GFLOP/s of the networks that dominate BCQ (forward, backward and
    /// inference), next to this machine's single-core sgemm peak measured in
    /// alternation with each case.
    Nn {
        /// Seconds of each case timed (about as many again go to the peak's
        /// products in between).
        #[arg(long, default_value_t = 1.5)]
        seconds: f64,
        /// State dimension of the networks (11 is Hopper, 17 HalfCheetah; at most 4096).
        #[arg(long, default_value_t = 11)]
        state_dim: usize,
        /// Action dimension of the networks (3 is Hopper, 6 HalfCheetah; at most 4096).
        #[arg(long, default_value_t = 3)]
        action_dim: usize,
    },
}

/// The largest state or action dimension `bench nn` takes.
const MAX_BENCH_DIM: usize = 4096;
/// The generated spec of `bench plan` has at least 50 seeds of three cells
/// and one agent's two runs per seed.
const MIN_PLAN_CELLS: usize = 250;
const MAX_PLAN_CELLS: usize = 1_000_000;
/// The most steps `bench env` times per task.
const MAX_ENV_STEPS: usize = 100_000_000;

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
        BenchCommand::Plan { cells } => {
            if !(MIN_PLAN_CELLS..=MAX_PLAN_CELLS).contains(&cells) {
                return Err(CliError::BadInput(format!(
                    "bench plan: --cells must lie in [{MIN_PLAN_CELLS}, {MAX_PLAN_CELLS}]"
                )));
            }
            bench_plan(cells)
        }
        BenchCommand::Nn {
            seconds,
            state_dim,
            action_dim,
        } => {
            let dim = 1..=MAX_BENCH_DIM;
            let ok = seconds > 0.0
                && seconds.is_finite()
                && dim.contains(&state_dim)
                && dim.contains(&action_dim);
            if !ok {
                return Err(CliError::BadInput(format!(
                    "bench nn: --seconds must be positive, --state-dim and --action-dim \
                     in [1, {MAX_BENCH_DIM}]"
                )));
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
            if !(1..=MAX_ENV_STEPS).contains(&steps) || !(1..=100).contains(&repeats) {
                return Err(CliError::BadInput(format!(
                    "bench env: --steps must lie in [1, {MAX_ENV_STEPS}], --repeats in [1, 100]"
                )));
            }
            let names: Vec<String> = if envs.is_empty() {
                TASK_NAMES.iter().map(|s| s.to_string()).collect()
            } else {
                envs
            };
            // Every name checked before the table starts.
            for name in &names {
                mjenv::make(name)?;
            }
            println!(
                "{:<22}{:>9}{:>10}{:>16}{:>22}{:>11}",
                "env", "steps", "episodes", "env steps/s", "raw mj_step/s ÷ skip", "overhead"
            );
            for name in &names {
                let b = mjenv::bench::run(name, steps, 0, repeats)?;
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

/// A spec of about `cells` cells: `s` seeds of a random and an imitation
/// batch (each imitation batch needing all `s` expert candidates) and as
/// many agents as make up the rest.
fn generated_spec(cells: usize) -> String {
    let seeds = 50usize;
    let agents = (cells.saturating_sub(3 * seeds) / (2 * seeds)).max(1);
    let mut text = format!(
        "name = \"plan-bench\"\nenvs = [\"Pendulum-v0\"]\nbatches = [\"random\", \"imitation\"]\n\
         seeds = {:?}\niterations = 1000\n\n[batch.expert]\ncandidates = {seeds}\nexperts = {seeds}\n\
         [batch.behavioral]\nsteps = 1000\n[batch.random]\ntransitions = 1000\n\
         [batch.imitation]\ntransitions = 1000\n",
        (0..seeds).collect::<Vec<_>>()
    );
    for a in 0..agents {
        text.push_str(&format!(
            "\n[[agents]]\nname = \"BC lr={a}\"\nalgo = \"BC\"\nconfig = {{ lr = {} }}\n",
            1e-4 * (1.0 + a as f64)
        ));
    }
    text
}

fn bench_plan(cells: usize) -> Result<(), CliError> {
    use std::time::Instant;
    let dir = std::env::temp_dir().join(format!("batchrl-plan-bench-{}", std::process::id()));
    let io = |e: std::io::Error| CliError::Failed(format!("{}: {e}", dir.display()));
    std::fs::create_dir_all(&dir).map_err(io)?;
    let spec_path = dir.join("plan-bench.toml");
    std::fs::write(&spec_path, generated_spec(cells)).map_err(io)?;
    let layout = crate::cells::Layout {
        out: dir.join("out"),
        cache: batch_gen::Cache::new(dir.join("cache")),
    };
    let start = Instant::now();
    let spec = crate::spec::load(&spec_path, "paper")?;
    let loaded = start.elapsed();
    let expanded_cells = crate::cells::expand(&spec, &layout)?;
    let expanded = start.elapsed();
    let timeout = std::time::Duration::from_secs(300);
    let listing = crate::run_cmd::listing(&spec, &layout, &expanded_cells, timeout);
    let listed = start.elapsed();
    crate::run_cmd::write_plan(&spec, &layout, &expanded_cells, timeout)?;
    let total = start.elapsed();
    let _ = std::fs::remove_dir_all(&dir);
    println!(
        "plan of {} cells ({} agents): {:.2} s (spec {:.2} s, expansion {:.2} s, statuses and \
         listing of {} bytes {:.2} s, plan.json {:.2} s)",
        expanded_cells.len(),
        spec.agents.len(),
        total.as_secs_f64(),
        loaded.as_secs_f64(),
        (expanded - loaded).as_secs_f64(),
        listing.len(),
        (listed - expanded).as_secs_f64(),
        (total - listed).as_secs_f64(),
    );
    Ok(())
}
