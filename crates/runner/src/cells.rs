//! A spec's cells: behavioural trainings, batches and runs, their
//! dependencies, their files, and whether they are done.

use std::path::PathBuf;

use batch_gen::{BatchCell, BatchKind, BehavioralCell, Cache};
use eval::run::RunConfig;

use crate::error::CliError;
use crate::spec::{DatasetSpec, Spec};

/// What a cell does.
#[derive(Clone, Debug)]
pub enum Work {
    /// Train a behavioural DDPG.
    Behavioral(BehavioralCell),
    /// Generate (or find) a batch.
    Batch(BatchCell),
    /// Import (or find) a dataset's batch.
    Import(Box<DatasetSpec>),
    /// Train and evaluate an agent on a batch.
    Run(Box<RunConfig>),
}

/// One unit of a sweep.
#[derive(Clone, Debug)]
pub struct Cell {
    /// Stable identifier, e.g. `run/Hopper-v1/imitation/BCQ/seed0`.
    pub id: String,
    /// What it does.
    pub work: Work,
    /// Indices of the cells it needs.
    pub deps: Vec<usize>,
    /// The file whose existence means it is done (for runs: a marker written
    /// after the log is finished).
    pub done_marker: PathBuf,
    /// Its lock file.
    pub lock: PathBuf,
}

/// A label as a file name: letters, digits, `-`, `_`, `.`, `=` kept, the rest `_`.
pub fn slug(label: &str) -> String {
    label
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.=".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Paths of one sweep's results.
#[derive(Clone, Debug)]
pub struct Layout {
    /// `results/<spec>/<scale>` (or `--out`).
    pub out: PathBuf,
    /// The batch cache, shared by every spec.
    pub cache: Cache,
}

impl Layout {
    /// The run log of a run cell.
    pub fn log(&self, env: &str, batch: &str, label: &str, seed: u64) -> PathBuf {
        self.out
            .join("runs")
            .join(env)
            .join(batch)
            .join(slug(label))
            .join(format!("seed{seed}.mcap"))
    }

    /// The checkpoint of a run cell.
    pub fn checkpoint(&self, env: &str, batch: &str, label: &str, seed: u64) -> PathBuf {
        self.out
            .join("checkpoints")
            .join(env)
            .join(batch)
            .join(slug(label))
            .join(format!("seed{seed}.ckpt"))
    }

    /// Status files (locks, done markers, failures) of the sweep's run cells.
    pub fn cells_dir(&self) -> PathBuf {
        self.out.join("cells")
    }

    fn cache_lock(&self, hash: &str) -> PathBuf {
        self.cache.dir().join("locks").join(format!("{hash}.lock"))
    }
}

fn gen_err(e: batch_gen::GenError) -> CliError {
    CliError::BadInput(e.to_string())
}

/// Expands `spec` into its cells: the behavioural trainings (each once, however
/// many batches need it), then the batches, then the runs.
///
/// # Errors
/// If a batch's settings are invalid.
pub fn expand(spec: &Spec, layout: &Layout) -> Result<Vec<Cell>, CliError> {
    let mut cells: Vec<Cell> = Vec::new();
    // Behavioural cells by id: many batches (every expert batch of every
    // seed) share them, and a scan would make expansion quadratic.
    let mut behavioral: std::collections::HashMap<String, usize> = Default::default();
    let mut batch_index = Vec::new();
    for env in &spec.envs {
        for kind in &spec.batches {
            for &seed in &spec.seeds {
                let cell = BatchCell {
                    env: env.clone(),
                    seed,
                    kind: kind.clone(),
                };
                cell.validate().map_err(gen_err)?;
                let mut deps = Vec::new();
                for b in cell.behavioral_needs() {
                    let hash = b.hash().map_err(gen_err)?;
                    let id = format!("behavioral/{env}/seed{}/{}", b.seed, &hash[..12]);
                    let index = match behavioral.get(&id) {
                        Some(&i) => i,
                        None => {
                            behavioral.insert(id.clone(), cells.len());
                            cells.push(Cell {
                                id,
                                done_marker: layout.cache.behavioral_paths(&b).map_err(gen_err)?.0,
                                lock: layout.cache_lock(&hash),
                                work: Work::Behavioral(b),
                                deps: Vec::new(),
                            });
                            cells.len() - 1
                        }
                    };
                    deps.push(index);
                }
                batch_index.push((env.clone(), kind.name(), seed, cell, deps));
            }
        }
    }
    let mut batch_cells = Vec::new();
    for (env, kind, seed, cell, deps) in batch_index {
        let hash = cell.hash().map_err(gen_err)?;
        cells.push(Cell {
            id: format!("batch/{env}/{kind}/seed{seed}"),
            done_marker: layout.cache.batch_path(&cell).map_err(gen_err)?,
            lock: layout.cache_lock(&format!("batch-{hash}")),
            work: Work::Batch(cell),
            deps,
        });
        batch_cells.push(cells.len() - 1);
    }
    let mut runs = Vec::new();
    for &b in &batch_cells {
        let Work::Batch(batch) = &cells[b].work else {
            unreachable!("a batch cell")
        };
        runs.push((
            b,
            batch.env.clone(),
            batch.kind.name().to_string(),
            batch.seed,
        ));
    }
    // A dataset is one batch, whatever the seed: every seed's runs train on it.
    for d in &spec.datasets {
        let hash = d.cell.hash().map_err(gen_err)?;
        cells.push(Cell {
            id: format!("batch/{}/{}", d.cell.env, d.label),
            done_marker: layout.cache.dataset_path(&d.cell).map_err(gen_err)?,
            lock: layout.cache_lock(&format!("batch-{hash}")),
            work: Work::Import(Box::new(d.clone())),
            deps: Vec::new(),
        });
        for &seed in &spec.seeds {
            runs.push((cells.len() - 1, d.cell.env.clone(), d.label.clone(), seed));
        }
    }
    for (b, env, batch_kind, seed) in runs {
        for agent in &spec.agents {
            let id = format!("run/{env}/{batch_kind}/{}/seed{seed}", slug(&agent.label));
            let run = RunConfig {
                env: env.clone(),
                batch_kind: batch_kind.clone(),
                // The batch cell's marker is its batch file.
                batch: cells[b].done_marker.clone(),
                label: agent.label.clone(),
                agent: agent.config.clone(),
                seed,
                iterations: spec.iterations,
                eval: spec.eval.clone(),
            };
            // Appended, not `with_extension`: a label may hold a dot
            // (`BCQ phi=0.05`), which would otherwise cut the name short
            // and give every seed of the agent the same marker.
            let status = |ext: &str| {
                layout
                    .cells_dir()
                    .join(format!("{}.{ext}", id.replace('/', "__")))
            };
            cells.push(Cell {
                done_marker: status("done"),
                lock: status("lock"),
                id,
                work: Work::Run(Box::new(run)),
                deps: vec![b],
            });
        }
    }
    Ok(cells)
}

/// Whether a cell is done.
pub fn is_done(cell: &Cell) -> bool {
    match &cell.work {
        Work::Behavioral(_) => {
            cell.done_marker.is_file() && cell.done_marker.with_extension("policy").is_file()
        }
        _ => cell.done_marker.is_file(),
    }
}

/// What a finished run is compared by: its resolved config, with the batch
/// named by its content hash (the file name) rather than by where the cache
/// lies, so that moving the cache does not make results stale.
fn run_identity(config: &RunConfig) -> serde_json::Value {
    let mut value = serde_json::to_value(config).expect("a run config serialises");
    value["batch"] = serde_json::Value::String(
        config
            .batch
            .file_name()
            .map(|f| f.to_string_lossy().into_owned())
            .unwrap_or_default(),
    );
    value
}

/// The done marker of a finished run: its log, its evaluation share, and the
/// resolved config it ran (JSON), which a rerun compares with the spec's.
pub fn done_record(config: &RunConfig, log: &std::path::Path, eval_share: f64) -> String {
    let record = serde_json::json!({
        "log": log.display().to_string(),
        "evaluation_share": eval_share,
        "config": run_identity(config),
    });
    serde_json::to_string_pretty(&record).expect("JSON") + "\n"
}

/// The resolved config a run cell ran: from its done marker, or for a
/// marker written before markers recorded it and for a begun run (no
/// marker yet), from its log's metadata.
fn recorded_config(cell: &Cell, config: &RunConfig, layout: &Layout) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(&cell.done_marker).unwrap_or_default();
    if let Ok(record) = serde_json::from_str::<serde_json::Value>(&text)
        && let Some(config) = record.get("config")
    {
        return Some(config.clone());
    }
    let log = layout.log(&config.env, &config.batch_kind, &config.label, config.seed);
    let meta = eval::RunLogReader::open(&log).ok()?.meta?;
    let mut run = meta.config.get("run")?.clone();
    let batch = std::path::Path::new(run.get("batch")?.as_str()?)
        .file_name()?
        .to_string_lossy()
        .into_owned();
    run["batch"] = serde_json::Value::String(batch);
    Some(run)
}

/// For a run cell, finished or begun (a checkpoint to resume from), whose
/// recorded config differs from the spec's now: the differing keys, as
/// `key: then → now`. `None` when it is neither or nothing differs; a
/// finished run whose config cannot be read at all is reported as such (a
/// begun one whose log cannot be read starts again, so it is not).
pub fn config_change(cell: &Cell, layout: &Layout) -> Option<Vec<String>> {
    let Work::Run(config) = &cell.work else {
        return None;
    };
    let now = run_identity(config);
    if !is_done(cell) {
        let ckpt = layout.checkpoint(&config.env, &config.batch_kind, &config.label, config.seed);
        if !ckpt.is_file() {
            return None;
        }
        let then = recorded_config(cell, config, layout)?;
        let mut changes = Vec::new();
        diff("", &then, &now, &mut changes);
        return (!changes.is_empty()).then_some(changes);
    }
    let Some(then) = recorded_config(cell, config, layout) else {
        return Some(vec![format!(
            "the config it ran is not recorded (neither in {} nor in its log)",
            cell.done_marker.display()
        )]);
    };
    let mut changes = Vec::new();
    diff("", &then, &now, &mut changes);
    (!changes.is_empty()).then_some(changes)
}

/// The leaves of two JSON values that differ, as `a.b: then → now`.
fn diff(key: &str, then: &serde_json::Value, now: &serde_json::Value, out: &mut Vec<String>) {
    use serde_json::Value;
    let join = |k: &str| {
        if key.is_empty() {
            k.to_string()
        } else {
            format!("{key}.{k}")
        }
    };
    match (then, now) {
        (Value::Object(a), Value::Object(b)) => {
            let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
            for k in keys {
                let missing = Value::String("(absent)".into());
                diff(
                    &join(k),
                    a.get(k).unwrap_or(&missing),
                    b.get(k).unwrap_or(&missing),
                    out,
                );
            }
        }
        (a, b) if a != b => out.push(format!("{key}: {a} → {b}")),
        _ => {}
    }
}

/// Writes `bytes` to `path` under a temporary name in the same directory,
/// then renames it into place: a reader sees the old file or the whole new
/// one. The temporary file is removed if anything fails.
pub fn write_atomically(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let result = std::fs::write(&tmp, bytes).and_then(|()| std::fs::rename(&tmp, path));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// The failure marker of a cell (next to its lock).
pub fn failed_marker(cell: &Cell) -> PathBuf {
    cell.lock.with_extension("failed")
}

/// What a cell's kind is called in plans.
pub fn kind(cell: &Cell) -> &'static str {
    match cell.work {
        Work::Behavioral(_) => "behavioral",
        Work::Batch(_) | Work::Import(_) => "batch",
        Work::Run(_) => "run",
    }
}

/// The batch type of a batch cell, for `final` batches noted as the paper does.
pub fn describe(cell: &Cell) -> String {
    match &cell.work {
        Work::Behavioral(b) => format!(
            "{} steps, noise {}",
            b.config.steps, b.config.exploration_noise
        ),
        Work::Batch(b) => match &b.kind {
            BatchKind::Random { transitions }
            | BatchKind::Imitation { transitions, .. }
            | BatchKind::Imperfect { transitions, .. } => {
                format!("{transitions} transitions")
            }
            BatchKind::Final { behavioral } | BatchKind::Concurrent { behavioral } => {
                format!("the behavioural buffer ({} steps)", behavioral.steps)
            }
        },
        Work::Import(d) => format!(
            "dataset {} ({})",
            d.source.data_path().display(),
            d.cell.format
        ),
        Work::Run(r) => format!(
            "{} on {}, {} iterations",
            r.label, r.batch_kind, r.iterations
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_run_cell_has_its_own_markers_even_with_dots_in_labels() {
        let dir = std::env::temp_dir().join(format!("cells-markers-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("dots.toml");
        std::fs::write(
            &file,
            r#"name = "dots"
envs = ["Pendulum-v0"]
batches = ["random"]
seeds = [0, 1, 2]
iterations = 10

[[agents]]
name = "BCQ phi=0.05"
algo = "BCQ"
config = { phi = 0.05 }

[[agents]]
name = "BCQ phi=2.0"
algo = "BCQ"
config = { phi = 2.0 }
"#,
        )
        .unwrap();
        let spec = crate::spec::load(&file, "paper").unwrap();
        let layout = Layout {
            out: dir.join("out"),
            cache: Cache::new(dir.join("cache")),
        };
        let cells = expand(&spec, &layout).unwrap();
        let runs: Vec<&Cell> = cells
            .iter()
            .filter(|c| matches!(c.work, Work::Run(_)))
            .collect();
        assert_eq!(runs.len(), 6);
        let markers: std::collections::BTreeSet<&PathBuf> =
            runs.iter().map(|c| &c.done_marker).collect();
        let locks: std::collections::BTreeSet<&PathBuf> = runs.iter().map(|c| &c.lock).collect();
        assert_eq!(markers.len(), 6, "{markers:?}");
        assert_eq!(locks.len(), 6, "{locks:?}");
        let failed: std::collections::BTreeSet<PathBuf> =
            runs.iter().map(|c| failed_marker(c)).collect();
        assert_eq!(failed.len(), 6, "{failed:?}");
        for c in runs {
            let name = c
                .done_marker
                .file_name()
                .unwrap()
                .to_string_lossy()
                .into_owned();
            assert!(
                name.ends_with("__seed0.done")
                    || name.ends_with("__seed1.done")
                    || name.ends_with("__seed2.done"),
                "{name}"
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
