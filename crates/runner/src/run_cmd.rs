//! `batchrl run`, `plan`, `batch SPEC`, `inspect`, `plot`.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use batch_gen::Cache;
use clap::Args;

use crate::cells::{self, Cell, Layout, Work};
use crate::error::CliError;
use crate::lease;
use crate::progress::Bars;
use crate::spec::{self, Spec};
use crate::sweep::{self, Shard};

/// Where and how a spec runs.
#[derive(Args, Clone)]
pub struct Target {
    /// The experiment spec (TOML).
    pub spec: PathBuf,
    /// The scale: `paper` (the spec's own values) or one the spec defines (e.g. smoke, quick).
    #[arg(long, default_value = "paper")]
    pub scale: String,
    /// Results directory (default: results/<spec name>/<scale>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The shared batch cache (default: results/.batches).
    #[arg(long)]
    pub cache: Option<PathBuf>,
    #[command(flatten)]
    pub lock: LockArgs,
}

/// The lease timeout of cell locks.
#[derive(Args, Clone, Copy)]
pub struct LockArgs {
    /// A cell lock its holder has not refreshed for this long is stale and
    /// taken over, whichever host holds it (holders refresh every few seconds).
    #[arg(
        long = "lock-timeout",
        value_name = "SECONDS",
        default_value_t = lease::DEFAULT_TIMEOUT_SECS,
        value_parser = parse_seconds
    )]
    pub seconds: f64,
}

impl LockArgs {
    /// The timeout.
    pub fn timeout(&self) -> Duration {
        Duration::from_secs_f64(self.seconds)
    }
}

fn parse_seconds(text: &str) -> Result<f64, String> {
    lease::parse_timeout(text).map(|d| d.as_secs_f64())
}

/// `batchrl run` options.
#[derive(Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub target: Target,
    /// Cells to run at once, one thread each (default: the number of cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Only these seeds (comma-separated), e.g. --seeds 0,1.
    #[arg(long, value_delimiter = ',')]
    pub seeds: Vec<u64>,
    /// Only the cells whose index ≡ I (mod N): --shard I/N (for Slurm arrays).
    #[arg(long)]
    pub shard: Option<String>,
}

/// `batchrl plan` options.
#[derive(Args)]
pub struct PlanArgs {
    #[command(flatten)]
    pub target: Target,
    /// Print an sbatch array script that runs the sweep over N shards instead.
    #[arg(long)]
    pub slurm: bool,
    /// Array tasks of the --slurm script.
    #[arg(long, default_value_t = 8)]
    pub shards: usize,
}

/// Creates `dir` and checks that a file can be created in it, so that an
/// unusable results or cache dir fails at once, naming it.
fn usable_dir(dir: &Path, what: &str) -> Result<(), CliError> {
    let bad = |e: std::io::Error| CliError::BadInput(format!("{what} {}: {e}", dir.display()));
    std::fs::create_dir_all(dir).map_err(bad)?;
    // Unique among processes of every host that share the dir.
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let probe = dir.join(format!(".batchrl-probe-{}-{nanos:x}", std::process::id()));
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
        .map_err(bad)?;
    std::fs::remove_file(&probe).map_err(bad)
}

/// The dirs a sweep writes into: results dir, its cell status dir, the cache's locks.
fn usable_dirs(layout: &Layout) -> Result<(), CliError> {
    usable_dir(&layout.out, "results dir")?;
    usable_dir(&layout.cells_dir(), "results dir")?;
    usable_dir(&layout.cache.dir().join("locks"), "batch cache")
}

fn resolve(target: &Target, seeds: &[u64]) -> Result<(Spec, Layout), CliError> {
    let mut spec = spec::load(&target.spec, &target.scale)?;
    if !seeds.is_empty() {
        if let Some(bad) = seeds.iter().find(|s| !spec.seeds.contains(s)) {
            return Err(CliError::BadInput(format!(
                "--seeds: seed {bad} is not one of the spec's seeds at scale {} ({:?})",
                spec.scale, spec.seeds
            )));
        }
        spec.seeds.retain(|s| seeds.contains(s));
    }
    let out = target
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("results").join(&spec.name).join(&spec.scale));
    let cache = target
        .cache
        .clone()
        .unwrap_or_else(|| PathBuf::from("results").join(".batches"));
    for (flag, dir) in [("--out", &out), ("--cache", &cache)] {
        if dir.exists() && !dir.is_dir() {
            return Err(CliError::BadInput(format!(
                "{flag} {}: exists and is not a directory",
                dir.display()
            )));
        }
    }
    let cache = Cache::new(cache);
    Ok((spec, Layout { out, cache }))
}

/// Writes `plan.json`: every cell with its kind, dependencies and status (atomically).
pub(crate) fn write_plan(
    spec: &Spec,
    layout: &Layout,
    cells: &[Cell],
    timeout: Duration,
) -> Result<(), CliError> {
    let list: Vec<serde_json::Value> = cells
        .iter()
        .enumerate()
        .map(|(i, c)| {
            serde_json::json!({
                "index": i,
                "id": c.id,
                "kind": cells::kind(c),
                "deps": c.deps.iter().map(|&d| cells[d].id.clone()).collect::<Vec<_>>(),
                "status": status(c, layout, timeout),
                "what": cells::describe(c),
            })
        })
        .collect();
    let plan = serde_json::json!({
        "spec": spec.name,
        "scale": spec.scale,
        "spec_file": spec.path.display().to_string(),
        "description": spec.description,
        "cells": list,
    });
    let io = |e: std::io::Error| CliError::Failed(format!("{}: {e}", layout.out.display()));
    std::fs::create_dir_all(&layout.out).map_err(io)?;
    let path = layout.out.join("plan.json");
    let json = serde_json::to_string_pretty(&plan).expect("JSON");
    cells::write_atomically(&path, json.as_bytes())
        .map_err(|e| CliError::Failed(format!("{}: {e}", path.display())))
}

/// A cell's status in plans: `changed` for a finished run whose config
/// differs from the spec's now (`run` refuses those), else the sweep's.
fn status(cell: &Cell, layout: &Layout, timeout: Duration) -> &'static str {
    if cells::config_change(cell, layout).is_some() {
        "changed"
    } else {
        sweep::status(cell, timeout)
    }
}

/// Refuses to present results of another config as the spec's: every
/// finished run cell of this shard must have run the config the spec
/// resolves to now.
fn refuse_stale(cells: &[Cell], layout: &Layout, shard: Option<Shard>) -> Result<(), CliError> {
    let stale: Vec<String> = cells
        .iter()
        .enumerate()
        .filter(|(i, _)| shard.is_none_or(|s| i % s.count == s.index))
        .filter_map(|(_, c)| {
            cells::config_change(c, layout).map(|changes| {
                let shown: Vec<&str> = changes.iter().take(6).map(String::as_str).collect();
                let more = changes.len().saturating_sub(shown.len());
                format!(
                    "  {}: {}{}",
                    c.id,
                    shown.join("; "),
                    if more > 0 {
                        format!("; and {more} more")
                    } else {
                        String::new()
                    }
                )
            })
        })
        .collect();
    if stale.is_empty() {
        return Ok(());
    }
    let shown = stale.len().min(20);
    Err(CliError::BadInput(format!(
        "{}: {} finished or begun cells ran another config than the spec gives now (then → now):\n{}{}\n\
         Run the changed spec into another results dir (--out), or delete these cells' \
         results (cells/<id>.done, their runs/ logs and checkpoints/) to run them again.",
        layout.out.display(),
        stale.len(),
        stale[..shown].join("\n"),
        if stale.len() > shown {
            format!("\n  … and {} more", stale.len() - shown)
        } else {
            String::new()
        }
    )))
}

fn stop_flag() -> Arc<AtomicBool> {
    static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        let handler_flag = flag.clone();
        let _ = ctrlc::set_handler(move || {
            if handler_flag.swap(true, Ordering::SeqCst) {
                eprintln!("\nbatchrl: interrupted again, exiting now (the last checkpoints resume the runs)");
                std::process::exit(1);
            }
            eprintln!("\nbatchrl: stopping: running cells checkpoint and close their logs (Ctrl-C or the signal again to quit at once)");
        });
        flag
    })
    .clone()
}

/// `batchrl run`.
pub fn run(args: RunArgs) -> Result<(), CliError> {
    let (spec, layout) = resolve(&args.target, &args.seeds)?;
    let shard = args
        .shard
        .as_deref()
        .map(Shard::parse)
        .transpose()
        .map_err(CliError::BadInput)?;
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if jobs == 0 {
        return Err(CliError::BadInput("--jobs must be at least 1".into()));
    }
    let cells = cells::expand(&spec, &layout)?;
    usable_dirs(&layout)?;
    let timeout = args.target.lock.timeout();
    // A new run retries what failed before.
    for (i, c) in cells.iter().enumerate() {
        if shard.is_none_or(|s| i % s.count == s.index) {
            let _ = std::fs::remove_file(cells::failed_marker(c));
        }
    }
    refuse_stale(&cells, &layout, shard)?;
    rerun_lost_logs(&cells, &layout, shard)?;
    check_datasets(&cells, &layout)?;
    set_aside_bad_batches(&cells, shard)?;
    write_plan(&spec, &layout, &cells, timeout)?;
    let todo = cells.iter().filter(|c| !cells::is_done(c)).count();
    eprintln!(
        "batchrl: {} at scale {}: {} cells ({} to do) into {}{}",
        spec.name,
        spec.scale,
        cells.len(),
        todo,
        layout.out.display(),
        shard.map_or(String::new(), |s| format!(
            ", shard {}/{}",
            s.index, s.count
        ))
    );
    let stop = stop_flag();
    let bars = Bars::new();
    let report = sweep::run(&cells, &layout, shard, jobs, timeout, &stop, &bars);
    // The cells' own failures first: a full disk that failed them fails
    // the plan's update too, and the user needs both.
    let plan = write_plan(&spec, &layout, &cells, timeout);
    let also = |plan: Result<(), CliError>| match plan {
        Ok(()) => String::new(),
        Err(e) => format!("\nand the plan could not be updated: {e}"),
    };
    if report.interrupted {
        return Err(CliError::Failed(format!(
            "interrupted: {} cells finished; run the same command again to resume{}",
            report.ran,
            also(plan)
        )));
    }
    if !report.failed.is_empty() {
        let list: Vec<String> = report
            .failed
            .iter()
            .map(|(id, e)| format!("  {id}: {e}"))
            .collect();
        return Err(CliError::Failed(format!(
            "{} cells failed:\n{}{}",
            report.failed.len(),
            list.join("\n"),
            also(plan)
        )));
    }
    plan?;
    if cells.iter().all(cells::is_done) {
        finish(&layout)?;
    } else {
        eprintln!("batchrl: this shard is done; the figures and summary follow when every cell is");
    }
    Ok(())
}

/// Reads the spec's datasets that are not imported yet before any work,
/// writing nothing (the import cells, under their locks, write them): one
/// whose contents are bad (NaN, a wrong shape deep in a file) is bad input,
/// refused with exit 2 before anything is written, as `batch import`
/// refuses it.
fn check_datasets(cells: &[Cell], layout: &Layout) -> Result<(), CliError> {
    for c in cells {
        let Work::Import(d) = &c.work else { continue };
        if cells::is_done(c) {
            continue;
        }
        layout.cache.check_import(&d.source, &d.cell).map_err(|e| {
            if e.is_bad_input() {
                CliError::BadInput(e.to_string())
            } else {
                CliError::Failed(e.to_string())
            }
        })?;
    }
    Ok(())
}

/// A finished run whose log is gone (deleted, lost with a disk) is run
/// again: its done marker is removed, and the user told.
fn rerun_lost_logs(cells: &[Cell], layout: &Layout, shard: Option<Shard>) -> Result<(), CliError> {
    for (i, c) in cells.iter().enumerate() {
        let Work::Run(run) = &c.work else { continue };
        if !cells::is_done(c) || shard.is_some_and(|s| i % s.count != s.index) {
            continue;
        }
        let log = layout.log(&run.env, &run.batch_kind, &run.label, run.seed);
        if !log.exists() {
            std::fs::remove_file(&c.done_marker)
                .map_err(|e| CliError::Failed(format!("{}: {e}", c.done_marker.display())))?;
            eprintln!(
                "batchrl: {}: its log {} is gone; running it again",
                c.id,
                log.display()
            );
        }
    }
    Ok(())
}

/// Checks the cached batches that this shard's unfinished runs will train
/// on; a damaged or misnamed one is moved aside (`*.corrupt`) so that its
/// batch cell generates it again, and the user is told.
fn set_aside_bad_batches(cells: &[Cell], shard: Option<Shard>) -> Result<(), CliError> {
    let mut seen = std::collections::BTreeSet::new();
    for (i, c) in cells.iter().enumerate() {
        let Work::Run(run) = &c.work else { continue };
        if cells::is_done(c) || shard.is_some_and(|s| i % s.count != s.index) {
            continue;
        }
        if seen.insert(run.batch.clone())
            && let Some(message) = batch_gen::set_aside_if_bad(&run.batch)
                .map_err(|e| CliError::Failed(e.to_string()))?
        {
            eprintln!("batchrl: {message}");
        }
    }
    Ok(())
}

/// The sweep's summary and figures.
fn finish(layout: &Layout) -> Result<(), CliError> {
    let summary = eval::write_summary(&layout.out).map_err(|e| CliError::Failed(e.to_string()))?;
    let figures =
        eval::plot_results_default(&layout.out).map_err(|e| CliError::Failed(e.to_string()))?;
    println!("{summary}");
    for f in figures {
        eprintln!("batchrl: figure {}", f.display());
    }
    eprintln!(
        "batchrl: summary {}",
        layout.out.join("summary.md").display()
    );
    Ok(())
}

/// `plan`'s listing: a header, one line per cell, and a footer.
pub(crate) fn listing(spec: &Spec, layout: &Layout, cells: &[Cell], timeout: Duration) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} at scale {}: {}",
        spec.name, spec.scale, spec.description
    );
    let _ = writeln!(
        s,
        "{:<6}{:<11}{:<9}{:<60}needs",
        "cell", "kind", "status", "id"
    );
    let mut done = 0;
    let mut changed = 0;
    for (i, c) in cells.iter().enumerate() {
        let status = status(c, layout, timeout);
        done += usize::from(status == "done" || status == "changed");
        changed += usize::from(status == "changed");
        let deps: Vec<String> = c.deps.iter().map(|d| d.to_string()).collect();
        let _ = writeln!(
            s,
            "{:<6}{:<11}{:<9}{:<60}{}",
            i,
            cells::kind(c),
            status,
            c.id,
            deps.join(",")
        );
    }
    let _ = writeln!(
        s,
        "{} cells, {done} done; results in {}",
        cells.len(),
        layout.out.display()
    );
    if changed > 0 {
        let _ = writeln!(
            s,
            "{changed} finished or begun cells ran another config than the spec gives now: \
             `batchrl run` refuses them (it names the keys); use another --out"
        );
    }
    s
}

/// `batchrl plan`.
pub fn plan(args: PlanArgs) -> Result<(), CliError> {
    let (spec, layout) = resolve(&args.target, &[])?;
    let cells = cells::expand(&spec, &layout)?;
    if args.slurm {
        if args.shards == 0 {
            return Err(CliError::BadInput("--shards must be at least 1".into()));
        }
        print!(
            "{}",
            slurm_script(&spec, &layout, &args.target, args.shards)?
        );
        return Ok(());
    }
    print!(
        "{}",
        listing(&spec, &layout, &cells, args.target.lock.timeout())
    );
    Ok(())
}

fn absolute(path: &Path) -> PathBuf {
    std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf())
}

fn slurm_script(
    spec: &Spec,
    layout: &Layout,
    target: &Target,
    shards: usize,
) -> Result<String, CliError> {
    let exe = std::env::current_exe()
        .map_err(|e| CliError::Failed(format!("the batchrl binary's path: {e}")))?;
    let out = absolute(&layout.out);
    // `#SBATCH --output` is read by Slurm, not a shell: no quoting there,
    // and `%` starts a filename pattern.
    if !out
        .to_str()
        .is_some_and(|o| o.chars().all(|c| plain(c) && c != '%'))
    {
        return Err(CliError::BadInput(format!(
            "--out {}: the Slurm script's #SBATCH --output needs a results dir whose path \
             holds only letters, digits and / . _ - + = , : @ (no spaces, quotes or %)",
            out.display()
        )));
    }
    // Slurm opens the tasks' log files before they start: the directory must exist.
    std::fs::create_dir_all(out.join("slurm"))
        .map_err(|e| CliError::BadInput(format!("{}: {e}", out.join("slurm").display())))?;
    let spec_file = absolute(&target.spec);
    let cache = absolute(layout.cache.dir());
    Ok(format!(
        "#!/bin/bash\n\
         # batchrl: {name} at scale {scale}, spread over {shards} array tasks sharing one results dir.\n\
         # Each task runs the cells whose index ≡ its task id (mod {shards}), one at a time, waiting for\n\
         # the batches they need; lock files keep two tasks from running one cell, and a lock its\n\
         # holder stopped refreshing (a dead node) is taken over after {timeout} s. Submit with: sbatch <this file>\n\
         # (batchrl plan --slurm created {out}/slurm for the tasks' logs.)\n\
         # Stopping: scancel, a preemption or the time limit sends SIGTERM (--signal: 60 s before the\n\
         # limit); batchrl then checkpoints its running cell, closes its log and exits 1 (its log says\n\
         # \"interrupted\"). A preempted task is requeued (--requeue) and resumes on its own; after a\n\
         # scancel or a time limit, submit this file again: finished cells are skipped, unfinished runs\n\
         # resume from their checkpoints with the numbers of an uninterrupted run.\n\
         #SBATCH --job-name=batchrl-{name}-{scale}\n\
         #SBATCH --array=0-{last}\n\
         #SBATCH --cpus-per-task=1\n\
         #SBATCH --output={out}/slurm/%A_%a.log\n\
         #SBATCH --signal=B:TERM@60\n\
         #SBATCH --requeue\n\
         set -euo pipefail\n\
         mkdir -p {out}/slurm\n\
         # exec: batchrl becomes the batch shell, which B: above signals.\n\
         exec {exe} run {spec_file} --scale {scale} --out {out} --cache {cache} --jobs 1 --lock-timeout {timeout} --shard \"$SLURM_ARRAY_TASK_ID/{shards}\"\n",
        name = spec.name,
        scale = spec.scale,
        last = shards - 1,
        out = out.display(),
        exe = shell_quoted(&exe, "the batchrl binary's path")?,
        spec_file = shell_quoted(&spec_file, "the spec's path")?,
        cache = shell_quoted(&cache, "--cache")?,
        timeout = target.lock.seconds,
    ))
}

/// A character no shell reads specially.
fn plain(c: char) -> bool {
    c.is_ascii_alphanumeric() || "/._-+=,:@%".contains(c)
}

/// `path` as one bash word: as it is if it holds only characters no shell
/// reads specially, else in single quotes (`'` as `'\''`).
fn shell_quoted(path: &Path, what: &str) -> Result<String, CliError> {
    let text = path.to_str().ok_or_else(|| {
        CliError::BadInput(format!(
            "{what} {}: not UTF-8, which a Slurm script cannot hold",
            path.display()
        ))
    })?;
    Ok(if !text.is_empty() && text.chars().all(plain) {
        text.to_string()
    } else {
        format!("'{}'", text.replace('\'', r"'\''"))
    })
}

/// `batchrl batch SPEC.toml`: the batches only.
pub fn batches(target: &Target) -> Result<(), CliError> {
    let (spec, layout) = resolve(target, &[])?;
    let cells: Vec<Cell> = cells::expand(&spec, &layout)?;
    let mut keep: Vec<Cell> = Vec::new();
    let mut map = std::collections::HashMap::new();
    for (i, c) in cells.iter().enumerate() {
        if !matches!(c.work, Work::Run(_)) {
            map.insert(i, keep.len());
            let mut c = c.clone();
            c.deps = c.deps.iter().map(|d| map[d]).collect();
            keep.push(c);
        }
    }
    let stop = stop_flag();
    let bars = Bars::new();
    let jobs = std::thread::available_parallelism().map_or(1, |n| n.get());
    usable_dir(&layout.cache.dir().join("locks"), "batch cache")?;
    let report = sweep::run(
        &keep,
        &layout,
        None,
        jobs,
        target.lock.timeout(),
        &stop,
        &bars,
    );
    if report.interrupted {
        return Err(CliError::Failed(
            "interrupted; run the same command again to go on".into(),
        ));
    }
    if !report.failed.is_empty() {
        let list: Vec<String> = report
            .failed
            .iter()
            .map(|(id, e)| format!("  {id}: {e}"))
            .collect();
        return Err(CliError::Failed(format!(
            "{} cells failed:\n{}",
            report.failed.len(),
            list.join("\n")
        )));
    }
    for c in keep
        .iter()
        .filter(|c| matches!(c.work, Work::Batch(_) | Work::Import(_)))
    {
        println!("{:<40} {}", c.id, c.done_marker.display());
    }
    Ok(())
}

/// `batchrl inspect PATH`.
pub fn inspect(path: &Path, csv: Option<&Path>) -> Result<(), CliError> {
    if csv.is_some() && !path.is_dir() {
        return Err(CliError::BadInput(format!(
            "{}: --csv needs a results dir (results/<spec>/<scale>), not a file",
            path.display()
        )));
    }
    if let Some(out) = csv {
        refuse_results_file(path, out)?;
    }
    let text = eval::inspect(path).map_err(|e| CliError::BadInput(e.to_string()))?;
    if path.is_dir() {
        // Reading results must work where they cannot be written (an
        // archive, a read-only share): then summary.md is left as it is.
        match eval::write_summary(path) {
            Ok(_) => {}
            Err(eval::SummaryError::Write(e)) => {
                eprintln!("batchrl: warning: {e}; summary.md not updated");
            }
            Err(e) => return Err(CliError::BadInput(e.to_string())),
        }
    }
    if let Some(out) = csv {
        let results = eval::load_results(path).map_err(|e| CliError::BadInput(e.to_string()))?;
        let mut w = batch_gen::Output::create(out)?;
        let rows = eval::write_csv(&results, &mut w).map_err(|source| {
            CliError::from(batch_gen::OutputError::Write {
                path: out.to_owned(),
                source,
            })
        })?;
        w.commit()?;
        eprintln!("batchrl: {rows} rows written to {}", out.display());
    }
    print!("{text}");
    Ok(())
}

/// Refuses an output file that is one of the results dir's own: its logs,
/// checkpoints, cell markers, plan or summary.
fn refuse_results_file(dir: &Path, out: &Path) -> Result<(), CliError> {
    let (Ok(dir), Some(name)) = (std::fs::canonicalize(dir), out.file_name()) else {
        return Ok(());
    };
    let parent = match out.parent().filter(|p| !p.as_os_str().is_empty()) {
        Some(p) => std::fs::canonicalize(p),
        None => std::env::current_dir(),
    };
    let Ok(parent) = parent else { return Ok(()) };
    let inside = ["runs", "checkpoints", "cells", "figures"]
        .iter()
        .any(|d| parent.starts_with(dir.join(d)));
    let own = parent == dir && (name == "plan.json" || name == "summary.md");
    if inside || own {
        return Err(CliError::BadInput(format!(
            "--csv {}: that is one of the results' own files; write the table elsewhere",
            out.display()
        )));
    }
    Ok(())
}

/// `batchrl plot DIR [--out F] [--normalized]`. Logs that cannot be read
/// are left out of the figure and named on stderr, as `inspect` lists them;
/// with `--normalized`, so are runs without a score range.
pub fn plot(dir: &Path, out: Option<&Path>, normalized: bool) -> Result<(), CliError> {
    let bad = |e: &dyn std::fmt::Display| CliError::BadInput(e.to_string());
    let mut results = eval::load_results(dir).map_err(|e| bad(&e))?;
    if normalized {
        let left_out = results.normalize(&|env| batch_gen::random_policy_return(env).ok());
        for (env, batch, agent, seed) in left_out {
            eprintln!(
                "batchrl: warning: left out of the figure: {env} {batch} {agent} seed {seed} \
                 has no score range (a random batch, or a behavioural return at or below \
                 the random policy's)"
            );
        }
    }
    if let Some(parent) = out.and_then(Path::parent)
        && !parent.as_os_str().is_empty()
        && !parent.is_dir()
    {
        return Err(CliError::BadInput(format!(
            "--out {}: {} is not a directory",
            out.unwrap_or(parent).display(),
            parent.display()
        )));
    }
    let written = match out {
        Some(out) => vec![out.to_path_buf()],
        None if normalized => eval::default_figure_paths(&results)
            .iter()
            .map(|p| {
                let stem = p.file_stem().unwrap_or_default().to_string_lossy();
                let ext = p.extension().unwrap_or_default().to_string_lossy();
                p.with_file_name(format!("{stem}-normalized.{ext}"))
            })
            .collect(),
        None => eval::default_figure_paths(&results).to_vec(),
    };
    for f in &written {
        eval::render(&results, f).map_err(|e| bad(&e))?;
    }
    for cell in &results.cells {
        for agent in &cell.agents {
            for (_, _, e) in &agent.unreadable {
                eprintln!("batchrl: warning: left out of the figure: {e}");
            }
        }
    }
    for f in written {
        println!("{}", f.display());
    }
    Ok(())
}
