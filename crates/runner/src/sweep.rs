//! The local scheduler: runs a spec's cells, dependencies first, up to
//! `jobs` at once (one thread each), skipping finished cells, resuming
//! unfinished runs from their checkpoints. Cells are claimed with lock files
//! created atomically, so several processes (Slurm array tasks) can share a
//! results dir without running a cell twice.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use eval::run::{Outcome, execute};

use crate::cells::{Cell, Layout, Work, failed_marker, is_done, kind};
use crate::progress::{Bars, GenProgress};

/// Which cells this process takes: those whose index ≡ `index` (mod `count`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// This shard, 0-based.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl Shard {
    /// Parses `I/N`.
    pub fn parse(text: &str) -> Result<Shard, String> {
        let (i, n) = text
            .split_once('/')
            .ok_or_else(|| format!("--shard {text}: expected I/N, e.g. 0/4"))?;
        let (index, count): (usize, usize) = (
            i.trim()
                .parse()
                .map_err(|_| format!("--shard {text}: I is not a number"))?,
            n.trim()
                .parse()
                .map_err(|_| format!("--shard {text}: N is not a number"))?,
        );
        if count == 0 || index >= count {
            return Err(format!("--shard {text}: need 0 ≤ I < N"));
        }
        Ok(Shard { index, count })
    }
}

/// Status of a cell as `plan` shows it.
pub fn status(cell: &Cell) -> &'static str {
    if is_done(cell) {
        "done"
    } else if failed_marker(cell).is_file() {
        "failed"
    } else if lock_holder(&cell.lock).is_some_and(|h| h.alive) {
        "running"
    } else {
        "pending"
    }
}

struct Holder {
    alive: bool,
}

fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "localhost".into())
}

/// Who holds a lock: `alive` unless it is this host's and the process is gone.
fn lock_holder(lock: &Path) -> Option<Holder> {
    let text = std::fs::read_to_string(lock).ok()?;
    let mut parts = text.split_whitespace();
    let (host, pid) = (parts.next()?, parts.next()?);
    let alive = host != hostname() || Path::new("/proc").join(pid).exists();
    Some(Holder { alive })
}

/// Creates `lock` if it does not exist, naming this host and process.
fn create_lock(lock: &Path) -> bool {
    match OpenOptions::new().write(true).create_new(true).open(lock) {
        Ok(mut f) => {
            let _ = writeln!(f, "{} {}", hostname(), std::process::id());
            true
        }
        Err(_) => false,
    }
}

/// Claims `lock` for this process: created atomically; a stale lock of a dead
/// process on this host is taken over. Taking over happens under an exclusive
/// file lock on a sibling `.guard` file, so two processes that find the same
/// stale lock cannot both remove it and both claim the cell.
fn claim(lock: &Path) -> bool {
    if let Some(dir) = lock.parent() {
        let _ = std::fs::create_dir_all(dir);
    }
    if create_lock(lock) {
        return true;
    }
    let guard_path = lock.with_extension("guard");
    let Ok(guard) = OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&guard_path)
    else {
        return false;
    };
    if guard.lock().is_err() {
        return false;
    }
    // Decided under the guard: a lock still held, or being written this
    // instant by its creator, is someone else's.
    let taken = match lock_holder(lock) {
        Some(Holder { alive: false }) => {
            let _ = std::fs::remove_file(lock);
            create_lock(lock)
        }
        _ => false,
    };
    let _ = guard.unlock();
    taken
}

/// Claims an unfinished cell. The cell is checked again once its lock is
/// held: another process may have finished it (done marker written, then lock
/// removed) between the caller's check and the claim.
fn claim_undone(cell: &Cell) -> bool {
    if !claim(&cell.lock) {
        return false;
    }
    if is_done(cell) {
        let _ = std::fs::remove_file(&cell.lock);
        return false;
    }
    true
}

/// What a sweep did.
#[derive(Debug, Default)]
pub struct Report {
    /// Cells this process ran to completion.
    pub ran: usize,
    /// Cells that failed, with their errors.
    pub failed: Vec<(String, String)>,
    /// Whether an interruption stopped it.
    pub interrupted: bool,
}

/// Runs the cells of `shard` (all when `None`) with up to `jobs` threads.
pub fn run(
    cells: &[Cell],
    layout: &Layout,
    shard: Option<Shard>,
    jobs: usize,
    stop: &AtomicBool,
    bars: &Bars,
) -> Report {
    let mine: Vec<usize> = (0..cells.len())
        .filter(|i| shard.is_none_or(|s| i % s.count == s.index))
        .collect();
    let overall = bars.task("cells", mine.len() as u64, "cells");
    overall.set(mine.iter().filter(|&&i| is_done(&cells[i])).count() as u64);
    let mut report = Report::default();
    let mut running: Vec<usize> = Vec::new();
    let (tx, rx) = mpsc::channel::<(usize, Result<bool, String>)>();
    std::thread::scope(|scope| {
        loop {
            let stopping = stop.load(Ordering::Relaxed);
            if !stopping {
                while running.len() < jobs.max(1) {
                    let next = mine.iter().copied().find(|&i| {
                        let c = &cells[i];
                        !running.contains(&i)
                            && !is_done(c)
                            && !failed_marker(c).is_file()
                            && c.deps.iter().all(|&d| is_done(&cells[d]))
                            && claim_undone(c)
                    });
                    let Some(i) = next else { break };
                    running.push(i);
                    let tx = tx.clone();
                    let cell = &cells[i];
                    scope.spawn(move || {
                        let result = run_cell(cell, layout, stop, bars);
                        let _ = tx.send((i, result));
                    });
                }
            }
            let remaining: Vec<usize> = mine
                .iter()
                .copied()
                .filter(|&i| !is_done(&cells[i]))
                .collect();
            let blocked = |i: usize| {
                let c = &cells[i];
                failed_marker(c).is_file()
                    || c.deps
                        .iter()
                        .any(|&d| failed_marker(&cells[d]).is_file() && !is_done(&cells[d]))
            };
            if running.is_empty() && (stopping || remaining.iter().all(|&i| blocked(i))) {
                break;
            }
            if let Ok((i, result)) = rx.recv_timeout(Duration::from_millis(500)) {
                running.retain(|&r| r != i);
                let cell = &cells[i];
                match result {
                    Ok(true) => {
                        report.ran += 1;
                        overall.advance(1);
                    }
                    Ok(false) => report.interrupted = true,
                    Err(message) => {
                        let _ = std::fs::write(failed_marker(cell), &message);
                        report.failed.push((cell.id.clone(), message));
                    }
                }
                let _ = std::fs::remove_file(&cell.lock);
            }
        }
    });
    report.interrupted |= stop.load(Ordering::Relaxed);
    overall.finish(&format!(
        "{} ran, {} failed",
        report.ran,
        report.failed.len()
    ));
    report
}

/// Runs one cell; `Ok(true)` when it completed, `Ok(false)` when interrupted.
fn run_cell(cell: &Cell, layout: &Layout, stop: &AtomicBool, bars: &Bars) -> Result<bool, String> {
    match &cell.work {
        Work::Behavioral(b) => {
            let progress = GenProgress::new(bars);
            layout
                .cache
                .behavioral(b, &progress)
                .map_err(|e| e.to_string())?;
            Ok(true)
        }
        Work::Batch(b) => {
            let progress = GenProgress::new(bars);
            layout
                .cache
                .generate(b, &progress)
                .map_err(|e| e.to_string())?;
            Ok(true)
        }
        Work::Run(config) => {
            let log = layout.log(&config.env, &config.batch_kind, &config.label, config.seed);
            let ckpt =
                layout.checkpoint(&config.env, &config.batch_kind, &config.label, config.seed);
            let name = format!(
                "{} {} {} s{}",
                config.env, config.batch_kind, config.label, config.seed
            );
            let task = bars.task(&name, 0, "it");
            let mut eval_share = 0.0;
            let outcome = execute(config, &log, &ckpt, stop, &mut |s| {
                eval_share = s.eval_seconds / s.wall_seconds.max(1e-9);
                if s.iteration == 1 || s.iteration % 100 == 0 || s.iteration == s.total {
                    task.set_length(s.total);
                    task.set(s.iteration);
                    if let Some(r) = s.last_return {
                        task.message(format!("return {r:.1}"));
                    }
                }
            })
            .map_err(|e| format!("{}: {e}", kind(cell)))?;
            match outcome {
                Outcome::Finished => {
                    if let Some(dir) = cell.done_marker.parent() {
                        std::fs::create_dir_all(dir).map_err(|e| e.to_string())?;
                    }
                    let record = crate::cells::done_record(config, &log, eval_share);
                    crate::cells::write_atomically(&cell.done_marker, record.as_bytes())
                        .map_err(|e| format!("{}: {e}", cell.done_marker.display()))?;
                    task.finish(&format!(
                        "done (evaluation {:.1}% of wall time)",
                        100.0 * eval_share
                    ));
                    Ok(true)
                }
                Outcome::Stopped => {
                    task.finish("interrupted (checkpointed)");
                    Ok(false)
                }
            }
        }
    }
}
