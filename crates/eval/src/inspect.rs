//! `batchrl inspect`: a report on one run log, or the summary table of a
//! results dir (also written as `<dir>/summary.md`).
//!
//! Table columns, per env × batch and agent: seeds done (finished logs / all
//! logs), the last evaluation iteration (a range when seeds differ), the
//! final return (each seed's last evaluation, mean ± population std over
//! seeds), the best return (the single best evaluation of any seed after
//! iteration 0: the max over seeds of each seed's best), the final value
//! estimate and MC true value (each seed's last, mean over seeds), the
//! behavioural reference (`summary::behavioral_reference`, mean over seeds),
//! the late spread (`summary::late_spread`, mean over seeds) and the final
//! return normalized (`summary::score_range`, mean ± std over seeds).

use crate::mcap_log::{LogError, RunLogReader, RunRecord};
use crate::summary::{AgentSummary, SummaryError, load_results};
use batch_gen::RANDOM_RETURN_EPISODES;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Errors of `inspect`.
#[derive(Debug, thiserror::Error)]
pub enum InspectError {
    /// The file could not be read as a run log.
    #[error(transparent)]
    Log(#[from] LogError),
    /// The directory is not a usable results dir.
    #[error(transparent)]
    Summary(#[from] SummaryError),
    /// The path does not exist.
    #[error("{path}: no such file or directory")]
    Missing {
        /// The path given.
        path: PathBuf,
    },
}

/// The report for `path`: [`inspect_file`] for a file, [`summary_markdown`]
/// for a directory.
pub fn inspect(path: &Path) -> Result<String, InspectError> {
    if path.is_dir() {
        Ok(summary_markdown(path)?)
    } else if path.exists() {
        Ok(inspect_file(path)?)
    } else {
        Err(InspectError::Missing {
            path: path.to_owned(),
        })
    }
}

/// Formats nanoseconds since the UNIX epoch as `YYYY-MM-DD HH:MM:SS.mmm UTC`.
pub fn format_utc(ns: u64) -> String {
    let secs = ns / 1_000_000_000;
    let millis = (ns / 1_000_000) % 1000;
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02}:{:02}.{millis:03} UTC",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

fn format_duration(ns: u64) -> String {
    let s = ns / 1_000_000_000;
    if s >= 3600 {
        format!("{}h {:02}m {:02}s", s / 3600, (s / 60) % 60, s % 60)
    } else if s >= 60 {
        format!("{}m {:02}s", s / 60, s % 60)
    } else {
        format!("{:.3}s", ns as f64 / 1e9)
    }
}

/// A number for a table: 1 decimal, or scientific notation when huge or tiny.
pub fn fmt_num(x: f64) -> String {
    if !x.is_finite() {
        return format!("{x}");
    }
    let a = x.abs();
    if a != 0.0 && !(1e-2..1e6).contains(&a) {
        format!("{x:.3e}")
    } else {
        format!("{x:.1}")
    }
}

/// The report on one run log: status, channels with message counts, time
/// and iteration span, the run config, last and best return (the best
/// after iteration 0, as in `summary.md`), last value estimate vs last true
/// value.
pub fn inspect_file(path: &Path) -> Result<String, LogError> {
    Ok(describe_record(&RunLogReader::open(path)?))
}

/// [`inspect_file`] of a record already read.
pub fn describe_record(r: &RunRecord) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "file: {}", r.path.display());
    if r.finished {
        let _ = writeln!(s, "status: finished");
    } else if r.damaged {
        let _ = writeln!(
            s,
            "status: damaged (the run finished, but part of its log does not read back: {}; \
             messages recovered up to there)",
            r.stopped_at.as_deref().unwrap_or_default()
        );
    } else {
        let _ = writeln!(
            s,
            "status: unfinished (no footer: the run was killed or failed; \
             messages recovered up to its last flush{})",
            r.stopped_at
                .as_deref()
                .map(|e| format!("; reading stopped at: {e}"))
                .unwrap_or_default()
        );
    }
    match r.log_time_span() {
        Some((a, b)) => {
            let _ = writeln!(
                s,
                "time span: {} .. {} ({})",
                format_utc(a),
                format_utc(b),
                format_duration(b - a)
            );
        }
        None => {
            let _ = writeln!(s, "time span: no messages");
        }
    }
    if let Some((a, b)) = r.iteration_span() {
        let _ = writeln!(s, "iterations: {a} .. {b}");
    }
    let _ = writeln!(s, "\nchannels:");
    let width = r.channels.iter().map(|c| c.topic.len()).max().unwrap_or(0);
    for c in &r.channels {
        let iters = c
            .iteration_span
            .map(|(a, b)| format!("  iterations {a} .. {b}"))
            .unwrap_or_default();
        let _ = writeln!(
            s,
            "  {:width$}  {:>6} messages  ({} / {}){iters}",
            c.topic, c.count, c.message_encoding, c.schema_name
        );
    }
    if let Some(meta) = &r.meta {
        let _ = writeln!(s, "\nrun:");
        let _ = writeln!(s, "  crate version: {}", meta.crate_version);
        let _ = writeln!(s, "  batch hash:    {}", meta.batch_hash);
        let _ = writeln!(s, "  seed:          {}", meta.seed);
        for (k, v) in &meta.extra {
            let _ = writeln!(s, "  {k}: {v}");
        }
        let pretty = serde_json::to_string_pretty(&meta.config).unwrap_or_default();
        let _ = writeln!(s, "  config:");
        for line in pretty.lines() {
            let _ = writeln!(s, "    {line}");
        }
    } else {
        let _ = writeln!(s, "\nrun: no `run` metadata record");
    }
    let _ = writeln!(s);
    if let Some(b) = r.batch() {
        let _ = writeln!(
            s,
            "batch: {} transitions, {} episodes, mean episode return {}",
            b.transitions,
            b.episodes,
            fmt_num(b.mean_episode_return)
        );
    }
    match r.eval_return.last() {
        Some(e) => {
            let _ = writeln!(
                s,
                "last return: {} ± {} at iteration {} ({} episodes)",
                fmt_num(e.mean),
                fmt_num(e.std),
                e.iteration,
                e.returns.len()
            );
        }
        None => {
            let _ = writeln!(s, "last return: none");
        }
    }
    // As in summary.md: the untrained policy (iteration 0) is the same
    // whatever the batch, so it is not a candidate.
    let best = r
        .eval_return
        .iter()
        .filter(|e| e.iteration > 0 && e.mean.is_finite())
        .max_by(|a, b| a.mean.total_cmp(&b.mean));
    match best {
        Some(e) => {
            let _ = writeln!(
                s,
                "best return (after iteration 0): {} at iteration {}",
                fmt_num(e.mean),
                e.iteration
            );
        }
        None => {
            let _ = writeln!(s, "best return (after iteration 0): none");
        }
    }
    match (r.value_estimate.last(), r.true_value.last()) {
        (None, None) => {
            let _ = writeln!(s, "value estimate: none");
        }
        (q, t) => {
            let q = q
                .map(|q| format!("{} (iteration {})", fmt_num(q.q_mean), q.iteration))
                .unwrap_or_else(|| "none".into());
            let t = t
                .map(|t| {
                    format!(
                        "{} ± {} over {} pairs (iteration {})",
                        fmt_num(t.mc_mean),
                        fmt_num(t.mc_std),
                        t.n,
                        t.iteration
                    )
                })
                .unwrap_or_else(|| "none".into());
            let _ = writeln!(s, "last value estimate: {q}\nlast true value:     {t}");
        }
    }
    if let Some(l) = r.train_loss.last() {
        let losses: Vec<String> = l
            .losses
            .iter()
            .map(|(k, v)| format!("{k} {}", fmt_num(*v)))
            .collect();
        let _ = writeln!(
            s,
            "last losses (iteration {}): {}",
            l.iteration,
            losses.join(", ")
        );
    }
    s
}

fn opt(x: Option<f64>) -> String {
    x.map(fmt_num).unwrap_or_else(|| "—".into())
}

fn row(a: &AgentSummary) -> String {
    let iters = match a.last_iteration {
        Some((lo, hi)) if lo == hi => lo.to_string(),
        Some((lo, hi)) => format!("{lo}–{hi}"),
        None => "—".into(),
    };
    let pm = |x: Option<(f64, f64)>| {
        x.map(|(m, s)| format!("{} ± {}", fmt_num(m), fmt_num(s)))
            .unwrap_or_else(|| "—".into())
    };
    format!(
        "| {} | {}/{} | {} | {} | {} | {} | {} | {} | {} | {} |",
        a.agent,
        a.seeds_finished,
        a.seeds_total,
        iters,
        pm(a.final_return),
        opt(a.best_return),
        opt(a.value_estimate),
        opt(a.true_value),
        opt(a.behavioral),
        opt(a.late_spread),
        pm(a.normalized_return)
    )
}

/// The Markdown summary of a results dir: one table per env × batch (see
/// the module docs for the columns), then any unreadable logs.
pub fn summary_markdown(dir: &Path) -> Result<String, SummaryError> {
    let results = load_results(dir)?;
    let mut s = String::new();
    let _ = writeln!(s, "# {} / {}\n", results.spec, results.scale);
    let _ = writeln!(
        s,
        "Final return: each seed's last evaluation, mean ± std over seeds. \
         Best: the best evaluation of any seed after iteration 0. Value estimate and true value: \
         each seed's last, mean over seeds. Behavioral: the batch's mean episode return, or \
         for concurrent batches the behavioural agent's last evaluation (the figure's line). \
         Late spread: the std of a seed's evaluation returns over the second half of \
         its training, mean over seeds (lower is more stable). Normalized: the final return \
         as 100 · (R − lo) / (hi − lo), where lo and hi are a dataset's own reference \
         returns (Minari's ref_min_score and ref_max_score) if it has them, otherwise the \
         uniform random policy's mean return over {RANDOM_RETURN_EPISODES} episodes (below) \
         and the behavioral column; none on random batches.\n"
    );
    let mut random = BTreeMap::new();
    for env in results.envs() {
        let r = batch_gen::random_policy_return(&env).ok();
        let _ = writeln!(s, "Random policy's return on {env}: {}", opt(r));
        random.insert(env, r);
    }
    let _ = writeln!(s);
    let mut unreadable = Vec::new();
    for cell in &results.cells {
        let _ = writeln!(s, "## {}\n", cell.title());
        let _ = writeln!(
            s,
            "| agent | seeds done | iteration | final return | best return | value estimate | true value | behavioral | late spread | normalized |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|");
        let random = random.get(&cell.env).copied().flatten();
        for agent in &cell.agents {
            let _ = writeln!(s, "{}", row(&agent.summary(random)));
            unreadable.extend(agent.unreadable.iter().cloned());
        }
        let _ = writeln!(s);
    }
    if !unreadable.is_empty() {
        let _ = writeln!(s, "Unreadable logs:\n");
        for (_, _, e) in unreadable {
            let _ = writeln!(s, "- {e}");
        }
    }
    Ok(s)
}

/// Writes [`summary_markdown`] of `dir` to `<dir>/summary.md`; returns the
/// Markdown.
pub fn write_summary(dir: &Path) -> Result<String, SummaryError> {
    let md = summary_markdown(dir)?;
    // Replaced atomically: never half a summary.
    let mut out = batch_gen::Output::create(&dir.join("summary.md"))?;
    std::io::Write::write_all(&mut out, md.as_bytes()).map_err(|e| out.write_error(e))?;
    out.commit()?;
    Ok(md)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_dates() {
        assert_eq!(format_utc(0), "1970-01-01 00:00:00.000 UTC");
        // 2024-02-29 12:34:56.789 UTC (a leap day).
        assert_eq!(
            format_utc(1_709_210_096_789_000_000),
            "2024-02-29 12:34:56.789 UTC"
        );
    }

    #[test]
    fn a_files_best_return_leaves_out_the_untrained_policy() {
        let eval = |iteration, mean| crate::mcap_log::EvalReturn {
            iteration,
            mean,
            std: 0.0,
            returns: vec![mean],
        };
        let mut r = RunRecord {
            eval_return: vec![eval(0, 1000.5), eval(5000, 80.0), eval(10_000, 60.0)],
            ..RunRecord::default()
        };
        let report = describe_record(&r);
        assert!(
            report.contains("best return (after iteration 0): 80.0 at iteration 5000"),
            "{report}"
        );
        r.eval_return.truncate(1);
        let report = describe_record(&r);
        assert!(
            report.contains("best return (after iteration 0): none"),
            "{report}"
        );
    }

    #[test]
    fn numbers_in_tables() {
        assert_eq!(fmt_num(3412.06), "3412.1");
        assert_eq!(fmt_num(-0.04), "-0.0");
        assert_eq!(fmt_num(4.8e6), "4.800e6");
        assert_eq!(fmt_num(f64::NAN), "NaN");
    }
}
