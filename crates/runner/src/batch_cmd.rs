//! `batchrl batch info FILE | batch export FILE --npz OUT | batch export FILE
//! --minari DIR | batch import PATH` (a Minari dataset directory or a D4RL
//! file).

use std::path::{Path, PathBuf};

use batch_gen::minari_export::Format;
use batch_gen::{BatchFile, Cache, DatasetSource};
use clap::{Subcommand, ValueEnum};

use crate::error::CliError;

#[derive(Subcommand)]
pub enum BatchCommand {
    /// Describes a batch file: counts, dims, mean episode return, config.
    Info {
        /// The batch file (`results/.batches/<hash>.bin`).
        file: PathBuf,
    },
    /// Writes a batch as a NumPy .npz archive (one array per field) or as a
    /// Minari dataset that `minari.load_dataset` (0.5) opens.
    ///
    /// --minari DIR writes DIR/data/metadata.json and the episodes (T + 1
    /// observations, T actions, rewards, terminations, truncations; the
    /// physics state as infos/qpos and infos/qvel). DIR must be new or empty;
    /// put it at $MINARI_DATASETS_PATH/<id> for `minari.load_dataset(id)`.
    #[command(group = clap::ArgGroup::new("to").required(true).args(["npz", "minari"]))]
    Export {
        /// The batch file.
        file: PathBuf,
        /// The .npz archive to write.
        #[arg(long)]
        npz: Option<PathBuf>,
        /// The Minari dataset directory to write.
        #[arg(long)]
        minari: Option<PathBuf>,
        /// Minari's storage backend.
        #[arg(long, value_enum, default_value_t = MinariFormat::Hdf5, requires = "minari")]
        format: MinariFormat,
        /// The dataset id in metadata.json (default: batchrl/<env>/<kind>-v0,
        /// or an imported dataset's own).
        #[arg(long, requires = "minari")]
        id: Option<String>,
    },
    /// Imports a Minari dataset (HDF5 or Arrow backend) or a D4RL HDF5 file into the
    /// batch cache: prints the batch file's path and a one-line summary.
    Import {
        /// The Minari dataset directory (holding data/metadata.json and the data
        /// beside it), or the D4RL file.
        path: PathBuf,
        /// The task to train and evaluate on (default: a Minari dataset's env_spec
        /// id; a D4RL file needs it); its observation and action sizes must match.
        #[arg(long)]
        env: Option<String>,
        /// The shared batch cache (default: results/.batches).
        #[arg(long)]
        cache: Option<PathBuf>,
    },
}

/// Minari's storage backends, as `--format` names them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum MinariFormat {
    /// main_data.hdf5, one group per episode.
    Hdf5,
    /// One directory of Arrow IPC files per episode.
    Arrow,
}

fn open(file: &Path) -> Result<BatchFile, CliError> {
    BatchFile::open(file).map_err(|e| CliError::BadInput(e.to_string()))
}

pub fn run(cmd: BatchCommand) -> Result<(), CliError> {
    match cmd {
        BatchCommand::Info { file } => {
            let batch = open(&file)?;
            let h = batch.header();
            let behavioral = h
                .behavioral_curve
                .last()
                .map_or("-".to_string(), |c| format!("{:.1} at step {}", c.1, c.0));
            println!("file                 {}", file.display());
            println!("hash                 {}", h.hash);
            println!("env                  {}", h.env);
            println!("kind                 {}", h.kind);
            println!("transitions          {}", h.transitions);
            println!(
                "episodes             {} ({} complete)",
                h.episodes, h.complete_episodes
            );
            println!("mean episode return  {:.3}", h.mean_episode_return);
            println!(
                "dims                 obs {}, action {}, physics state {}",
                h.dims.obs, h.dims.action, h.dims.state
            );
            println!(
                "terminals            {}",
                (0..batch.buffer().len())
                    .filter(|&i| !batch.buffer().not_done(i))
                    .count()
            );
            println!("schedule             {} episode ends", h.schedule.len());
            println!("behavioral policy    {behavioral}");
            // The normalized scores' 0 and 100 (docs/DATASETS.md).
            match batch_gen::minari_export::reference_scores(h) {
                Some((lo, hi)) => println!("reference returns    {lo:.3} to {hi:.3}"),
                None => println!("reference returns    none"),
            }
            println!(
                "memory (in RAM)      {:.1} MB",
                batch.buffer().memory_bytes() as f64 / 1e6
            );
            println!(
                "config\n{}",
                serde_json::to_string_pretty(&h.config).expect("JSON")
            );
            Ok(())
        }
        BatchCommand::Import { path, env, cache } => {
            if let Some(env) = &env
                && !mjenv::TASK_NAMES.contains(&env.as_str())
            {
                return Err(CliError::BadInput(format!(
                    "--env: unknown env '{env}' (known: {})",
                    mjenv::TASK_NAMES.join(", ")
                )));
            }
            let cache =
                Cache::new(cache.unwrap_or_else(|| PathBuf::from("results").join(".batches")));
            let source = DatasetSource::open(&path)?;
            let cell = source.cell(env.as_deref())?;
            let imported = cache.import(&source, &cell)?;
            let h = &imported.header;
            println!("{}", imported.path.display());
            eprintln!(
                "batchrl: {} {} dataset {}: {} episodes, {} transitions ({} terminals, {} \
                 truncations), mean episode return {:.3}, physics state: {}",
                if imported.reused {
                    "reused"
                } else {
                    "imported"
                },
                h.env,
                source.dataset_id().unwrap_or("(unnamed)"),
                h.episodes,
                h.transitions,
                imported.terminals,
                imported.truncations,
                h.mean_episode_return,
                if h.dims.state > 0 {
                    "from infos/qpos and infos/qvel"
                } else {
                    "none (Monte Carlo true values will be skipped)"
                }
            );
            Ok(())
        }
        BatchCommand::Export {
            file,
            minari: Some(dir),
            format,
            id,
            ..
        } => {
            let batch = open(&file)?;
            let format = match format {
                MinariFormat::Hdf5 => Format::Hdf5,
                MinariFormat::Arrow => Format::Arrow,
            };
            let done = batch_gen::minari_export::export(&batch, &dir, format, id.as_deref())?;
            eprintln!(
                "wrote {} transitions of {} to {} as Minari dataset {} ({}, {} episodes, \
                 physics state: {})",
                done.steps,
                file.display(),
                dir.display(),
                done.dataset_id,
                format.name(),
                done.episodes,
                if done.physics {
                    "infos/qpos and infos/qvel"
                } else {
                    "none"
                }
            );
            Ok(())
        }
        BatchCommand::Export { file, npz, .. } => {
            let npz = npz.expect("clap requires --npz or --minari");
            let batch = open(&file)?;
            batch_gen::npz::export(&batch, &npz)?;
            eprintln!(
                "wrote {} transitions of {} to {} (arrays: {})",
                batch.buffer().len(),
                file.display(),
                npz.display(),
                batch_gen::npz::ARRAYS.join(", ")
            );
            Ok(())
        }
    }
}
