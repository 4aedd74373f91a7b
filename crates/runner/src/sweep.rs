//! The local scheduler: runs a spec's cells, dependencies first, up to
//! `jobs` at once (one thread each), skipping finished cells, resuming
//! unfinished runs from their checkpoints. Cells are claimed with lock files
//! held as leases (see `lease`), so several processes (Slurm array tasks) can
//! share a results dir without running a cell twice, and a cell whose holder
//! died, on any node, is taken over.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use eval::run::{Outcome, execute};

use crate::cells::{Cell, Layout, Work, failed_marker, is_done, kind};
use crate::frontier::Frontier;
use crate::lease::{self, Lease, Leases};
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

/// Status of a cell as `plan` shows it: `running` while its lock is held
/// and not stale by `timeout`.
pub fn status(cell: &Cell, timeout: Duration) -> &'static str {
    if is_done(cell) {
        "done"
    } else if failed_marker(cell).is_file() {
        "failed"
    } else if lease::inspect(&cell.lock).is_ok_and(|s| s.is_some_and(|s| !s.stale(timeout))) {
        "running"
    } else {
        "pending"
    }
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

/// How a cell this process ran ended.
enum End {
    Finished,
    /// Stopped by the sweep's stop (checkpointed).
    Stopped,
    /// Stopped because another process took its lease over.
    Lost,
}

/// How often a sweep with nothing of its own to run says what it waits for.
const WAITING_EVERY: Duration = Duration::from_secs(30);

/// How often the cells only the file system can tell about (those another
/// process holds or this one needs from another) are looked at again.
const POLL_EVERY: Duration = Duration::from_secs(1);

fn fail(cell: &Cell, message: &str, report: &mut Report) {
    let _ = std::fs::write(failed_marker(cell), message);
    report.failed.push((cell.id.clone(), message.to_string()));
}

/// Runs the cells of `shard` (all when `None`) with up to `jobs` threads,
/// holding each cell's lock as a lease that goes stale after `lock_timeout`.
/// What is done, ready, held elsewhere and blocked is kept in a
/// [`Frontier`]; the file system is asked again only about the cells that
/// other processes hold or that this one needs from them.
pub fn run(
    cells: &[Cell],
    layout: &Layout,
    shard: Option<Shard>,
    jobs: usize,
    lock_timeout: Duration,
    stop: &AtomicBool,
    bars: &Bars,
) -> Report {
    let in_shard = |i: usize| shard.is_none_or(|s| i % s.count == s.index);
    let mut frontier = Frontier::new(
        cells.iter().map(|c| c.deps.clone()).collect(),
        in_shard,
        |i| is_done(&cells[i]),
        |i| failed_marker(&cells[i]).is_file(),
    );
    let mine = (0..cells.len()).filter(|&i| in_shard(i)).count();
    let overall = bars.task("cells", mine as u64, "cells");
    overall.set(
        (0..cells.len())
            .filter(|&i| in_shard(i) && frontier.is_done(i))
            .count() as u64,
    );
    let mut report = Report::default();
    let mut running = 0usize;
    let mut last_waiting: Option<Instant> = None;
    let mut last_poll = Instant::now();
    let leases = Leases::new(lock_timeout);
    let (tx, rx) = mpsc::channel::<(usize, Result<End, String>)>();
    std::thread::scope(|scope| {
        scope.spawn(|| leases.keep(stop));
        loop {
            let stopping = stop.load(Ordering::Relaxed);
            while !stopping && running < jobs.max(1) {
                let Some(i) = frontier.start_next() else {
                    break;
                };
                let c = &cells[i];
                // Another process may have finished it meanwhile.
                if is_done(c) {
                    frontier.mark_done(i);
                    continue;
                }
                let lease = match leases.claim(&c.id, &c.lock) {
                    Ok(Some(lease)) => lease,
                    Ok(None) => {
                        frontier.held_elsewhere(i);
                        continue;
                    }
                    Err(message) => {
                        fail(c, &message, &mut report);
                        frontier.mark_failed(i);
                        continue;
                    }
                };
                // Finished (done marker written, then lock removed) between
                // the check above and the claim.
                if is_done(c) {
                    leases.release(&lease);
                    frontier.mark_done(i);
                    continue;
                }
                running += 1;
                let tx = tx.clone();
                let leases = &leases;
                scope.spawn(move || {
                    let result = run_cell(c, layout, &lease, leases.timeout(), bars);
                    leases.release(&lease);
                    let _ = tx.send((i, result));
                });
            }
            if running == 0 && (stopping || frontier.finished()) {
                break;
            }
            if last_poll.elapsed() >= POLL_EVERY {
                last_poll = Instant::now();
                for i in frontier.watched() {
                    if is_done(&cells[i]) {
                        frontier.mark_done(i);
                    } else if failed_marker(&cells[i]).is_file() {
                        frontier.mark_failed(i);
                    }
                }
                frontier.retry_held();
            }
            if running == 0 && !stopping && !frontier.has_ready() {
                if last_waiting.is_none_or(|t| t.elapsed() >= WAITING_EVERY) {
                    last_waiting = Some(Instant::now());
                    let blocked: Vec<bool> =
                        (0..cells.len()).map(|i| frontier.is_blocked(i)).collect();
                    say_waiting(cells, &frontier.waiting(), &blocked, lock_timeout);
                }
            } else if running > 0 {
                // Only work of its own ends a wait: a held cell that the
                // poll makes ready again, to be refused, does not.
                last_waiting = None;
            }
            if let Ok((i, result)) = rx.recv_timeout(Duration::from_millis(200)) {
                running -= 1;
                let cell = &cells[i];
                match result {
                    Ok(End::Finished) => {
                        report.ran += 1;
                        overall.advance(1);
                        frontier.mark_done(i);
                    }
                    Ok(End::Stopped) => {
                        report.interrupted = true;
                        frontier.stopped(i);
                    }
                    // Its new holder finishes it; this process waits for it
                    // like for any cell another process holds.
                    Ok(End::Lost) => frontier.stopped(i),
                    Err(message) => {
                        fail(cell, &message, &mut report);
                        frontier.mark_failed(i);
                    }
                }
            }
        }
        leases.close();
    });
    report.interrupted |= stop.load(Ordering::Relaxed);
    overall.finish(&format!(
        "{} ran, {} failed",
        report.ran,
        report.failed.len()
    ));
    report
}

fn say_waiting(cells: &[Cell], waiting: &[usize], blocked: &[bool], timeout: Duration) {
    // The cells needed (at any depth) by the waiting ones.
    let mut needed = vec![false; cells.len()];
    let mut needed_by: Vec<Option<usize>> = vec![None; cells.len()];
    for &i in waiting {
        needed[i] = true;
    }
    for i in (0..cells.len()).rev() {
        if needed[i] {
            for &d in &cells[i].deps {
                needed[d] = true;
                needed_by[d] = needed_by[d].or(needed_by[i]).or(Some(i));
            }
        }
    }
    let front: Vec<usize> = (0..cells.len())
        .filter(|&i| {
            needed[i]
                && !blocked[i]
                && !is_done(&cells[i])
                && cells[i].deps.iter().all(|&d| is_done(&cells[d]))
        })
        .collect();
    const SHOWN: usize = 5;
    for &i in front.iter().take(SHOWN) {
        let c = &cells[i];
        let who = match lease::inspect(&c.lock) {
            Ok(Some(seen)) if seen.stale(timeout) => {
                format!("{}; stale, taken over next", seen.describe())
            }
            Ok(Some(seen)) => format!(
                "{}; taken over if unrefreshed for {} s",
                seen.describe(),
                timeout.as_secs_f64()
            ),
            Ok(None) => "not started: another process or shard runs it".into(),
            Err(e) => e,
        };
        let needs = needed_by[i].map_or(String::new(), |n| format!(", needed by {}", cells[n].id));
        eprintln!("batchrl: waiting for {} ({who}{needs})", c.id);
    }
    if front.len() > SHOWN {
        eprintln!("batchrl: waiting for {} more cells", front.len() - SHOWN);
    }
}

/// Runs one cell under `lease`: stops when its flag is set, and records the
/// cell done only if the lease is still this process's.
fn run_cell(
    cell: &Cell,
    layout: &Layout,
    lease: &Lease,
    timeout: Duration,
    bars: &Bars,
) -> Result<End, String> {
    let stop = lease.stop_flag();
    match &cell.work {
        // Batches are written atomically under content-addressed names: a
        // process that lost the lease writes the same bytes, so it goes on.
        // An interrupted sweep stops them within a step; they restart.
        Work::Behavioral(b) => {
            let progress = GenProgress::stopping_with(bars, lease);
            match layout.cache.behavioral(b, &progress) {
                Ok(_) => Ok(End::Finished),
                Err(batch_gen::GenError::Stopped) => Ok(End::Stopped),
                Err(e) => Err(e.to_string()),
            }
        }
        Work::Batch(b) => {
            let progress = GenProgress::stopping_with(bars, lease);
            match layout.cache.generate(b, &progress) {
                Ok(_) => Ok(End::Finished),
                Err(batch_gen::GenError::Stopped) => Ok(End::Stopped),
                Err(e) => Err(e.to_string()),
            }
        }
        Work::Import(d) => {
            layout
                .cache
                .import(&d.source, &d.cell)
                .map_err(|e| e.to_string())?;
            Ok(End::Finished)
        }
        Work::Run(config) => {
            let log = layout.log(&config.env, &config.batch_kind, &config.label, config.seed);
            let ckpt =
                layout.checkpoint(&config.env, &config.batch_kind, &config.label, config.seed);
            // A log without a checkpoint is started afresh. Unlinked first,
            // so that a former holder stalled while writing it (its lease
            // taken over) writes into a file no one reads.
            if !ckpt.is_file() && log.is_file() {
                std::fs::remove_file(&log).map_err(|e| format!("{}: {e}", log.display()))?;
            }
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
                Outcome::Finished if lease.confirm(timeout) => {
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
                    Ok(End::Finished)
                }
                _ if lease.lost() => {
                    task.finish("stopped: its lock was taken over");
                    Ok(End::Lost)
                }
                _ => {
                    task.finish("interrupted (checkpointed)");
                    Ok(End::Stopped)
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use batch_gen::Cache;

    /// A cell whose lock cannot be created fails, and so is every cell that
    /// needs it, at any depth: the sweep ends instead of waiting for them.
    #[test]
    fn a_failed_cell_blocks_the_cells_that_need_it_at_any_depth() {
        let dir = std::env::temp_dir().join(format!("sweep-blocked-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("concurrent.toml");
        std::fs::write(
            &file,
            r#"name = "blocked"
envs = ["Pendulum-v0"]
batches = ["concurrent"]
seeds = [0]
iterations = 10

[[agents]]
name = "BC"

[batch.behavioral]
steps = 1_000
"#,
        )
        .unwrap();
        let spec = crate::spec::load(&file, "paper").unwrap();
        let layout = Layout {
            out: dir.join("out"),
            cache: Cache::new(dir.join("cache")),
        };
        let mut cells = crate::cells::expand(&spec, &layout).unwrap();
        let kinds: Vec<&str> = cells.iter().map(kind).collect();
        assert_eq!(kinds, ["behavioral", "batch", "run"]);
        cells[0].lock = dir.join(format!("{}.lock", "x".repeat(300)));
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let stop = AtomicBool::new(false);
            let report = run(
                &cells,
                &layout,
                None,
                1,
                Duration::from_secs(60),
                &stop,
                &Bars::new(),
            );
            let _ = tx.send(report);
        });
        let report = rx
            .recv_timeout(Duration::from_secs(60))
            .expect("the sweep ends instead of waiting for blocked cells");
        assert_eq!(report.ran, 0);
        assert_eq!(report.failed.len(), 1, "{:?}", report.failed);
        assert!(
            report.failed[0].1.contains("cannot create the lock file"),
            "{:?}",
            report.failed
        );
        assert!(!report.interrupted);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
