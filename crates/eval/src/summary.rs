//! Finding and loading the run logs of a results dir
//! (`<dir>/runs/<env>/<batch>/<agent>/seed<k>.mcap`, DESIGN.md "Cells,
//! scales and results") and the per-agent numbers that `inspect` and `plot`
//! show.
//!
//! Statistics over seeds use the population standard deviation (NumPy's
//! `np.std`, as the authors' plots do). Curves are averaged per iteration
//! over the seeds that reached it, so an unfinished seed shortens nothing.

use crate::mcap_log::{RunLogReader, RunRecord};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Errors of discovering a results dir; each names the path.
#[derive(Debug, thiserror::Error)]
pub enum SummaryError {
    /// The directory has no `runs/` subdirectory.
    #[error("{dir}: not a results dir (no runs/ inside)")]
    NotResultsDir {
        /// The directory given.
        dir: PathBuf,
    },
    /// `runs/` holds no `seed<k>.mcap` file.
    #[error("{dir}: no run logs under runs/<env>/<batch>/<agent>/seed<k>.mcap")]
    NoRuns {
        /// The directory given.
        dir: PathBuf,
    },
    /// A directory could not be listed or a file read.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// `summary.md` could not be written.
    #[error(transparent)]
    Write(#[from] batch_gen::OutputError),
}

/// One run log found in a results dir.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct RunFile {
    /// Environment directory name.
    pub env: String,
    /// Batch type directory name.
    pub batch: String,
    /// Agent (variant) directory name.
    pub agent: String,
    /// The `k` of `seed<k>.mcap`.
    pub seed: u64,
    /// The file.
    pub path: PathBuf,
}

fn list_dirs(dir: &Path) -> Result<Vec<(String, PathBuf)>, SummaryError> {
    let io = |source| SummaryError::Io {
        path: dir.to_owned(),
        source,
    };
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let entry = entry.map_err(io)?;
        let path = entry.path();
        if path.is_dir() {
            out.push((entry.file_name().to_string_lossy().into_owned(), path));
        }
    }
    out.sort();
    Ok(out)
}

/// Every `runs/<env>/<batch>/<agent>/seed<k>.mcap` under `dir`, sorted.
pub fn discover_runs(dir: &Path) -> Result<Vec<RunFile>, SummaryError> {
    let runs = dir.join("runs");
    if !runs.is_dir() {
        return Err(SummaryError::NotResultsDir {
            dir: dir.to_owned(),
        });
    }
    let mut out = Vec::new();
    for (env, env_dir) in list_dirs(&runs)? {
        for (batch, batch_dir) in list_dirs(&env_dir)? {
            for (agent, agent_dir) in list_dirs(&batch_dir)? {
                let io = |source| SummaryError::Io {
                    path: agent_dir.clone(),
                    source,
                };
                for entry in std::fs::read_dir(&agent_dir).map_err(io)? {
                    let path = entry.map_err(io)?.path();
                    let seed = path
                        .file_name()
                        .and_then(|n| n.to_str())
                        .and_then(|n| n.strip_prefix("seed"))
                        .and_then(|n| n.strip_suffix(".mcap"))
                        .and_then(|k| k.parse().ok());
                    if let Some(seed) = seed.filter(|_| path.is_file()) {
                        out.push(RunFile {
                            env: env.clone(),
                            batch: batch.clone(),
                            agent: agent.clone(),
                            seed,
                            path,
                        });
                    }
                }
            }
        }
    }
    out.sort();
    Ok(out)
}

/// The paper's order of batch types; others follow alphabetically.
const BATCH_ORDER: [&str; 5] = ["final", "concurrent", "imitation", "imperfect", "random"];
/// The paper's order of agents; others (variants) follow alphabetically.
const AGENT_ORDER: [&str; 8] = [
    "bcq",
    "ddpg",
    "dqn",
    "bc",
    "vae-bc",
    "vae_bc",
    "vaebc",
    "behavioral",
];

fn order_key<'a>(order: &[&str], name: &'a str) -> (usize, &'a str) {
    let lower = name.to_ascii_lowercase();
    let rank = order
        .iter()
        .position(|o| *o == lower)
        .unwrap_or(order.len());
    (rank, name)
}

/// Sorts agent names in the paper's order (BCQ, DDPG, DQN, BC, VAE-BC, then
/// the rest alphabetically).
pub fn sort_agents(agents: &mut [String]) {
    agents.sort_by(|a, b| order_key(&AGENT_ORDER, a).cmp(&order_key(&AGENT_ORDER, b)));
}

/// How an agent is named in figures: the paper's spelling for the paper's
/// agents (`bcq` → `BCQ`, `vae_bc` → `VAE-BC`), other names unchanged.
pub fn display_name(agent: &str) -> String {
    match agent.to_ascii_lowercase().as_str() {
        "bcq" => "BCQ".into(),
        "ddpg" => "DDPG".into(),
        "dqn" => "DQN".into(),
        "bc" => "BC".into(),
        "vae-bc" | "vae_bc" | "vaebc" => "VAE-BC".into(),
        "behavioral" => "Behavioral".into(),
        _ => agent.into(),
    }
}

/// One seed's run log, loaded.
#[derive(Debug, Clone)]
pub struct SeedRun {
    /// The seed.
    pub seed: u64,
    /// What its log holds.
    pub record: RunRecord,
}

/// The runs of one agent in one env × batch cell.
#[derive(Debug, Clone)]
pub struct AgentRuns {
    /// Agent (variant) name.
    pub agent: String,
    /// Readable logs, by seed.
    pub runs: Vec<SeedRun>,
    /// Logs that could not be read at all, with the reason.
    pub unreadable: Vec<(u64, PathBuf, String)>,
}

/// The runs of one env × batch cell.
#[derive(Debug, Clone)]
pub struct CellRuns {
    /// Environment.
    pub env: String,
    /// Batch type.
    pub batch: String,
    /// Agents in the paper's order.
    pub agents: Vec<AgentRuns>,
}

impl CellRuns {
    /// `"<env> — <batch>"`, the cell's title in tables and figures.
    pub fn title(&self) -> String {
        format!("{} — {}", self.env, self.batch)
    }
}

/// Every run log of a results dir, grouped by cell.
#[derive(Debug, Clone)]
pub struct Results {
    /// The results dir.
    pub dir: PathBuf,
    /// Spec name (from the dir's `plan.json`, else the name of the dir's
    /// parent, `results/<spec>/<scale>`).
    pub spec: String,
    /// Scale name (from `plan.json`, else the dir's own name).
    pub scale: String,
    /// Cells, envs alphabetically, batches in the paper's order.
    pub cells: Vec<CellRuns>,
    /// Whether the returns are on the normalized scale ([`Results::normalize`]).
    pub normalized: bool,
}

impl Results {
    /// Puts every run's evaluation returns and behavioural reference on the
    /// normalized scale of [`score_range`] (the behavioural reference of our
    /// batches becomes 100), the random policy's returns from
    /// `random_return` per env; runs without a range are left out, and
    /// returned as `(env, batch, agent, seed)`.
    pub fn normalize(
        &mut self,
        random_return: &dyn Fn(&str) -> Option<f64>,
    ) -> Vec<(String, String, String, u64)> {
        let mut left_out = Vec::new();
        for cell in &mut self.cells {
            let random = random_return(&cell.env);
            for agent in &mut cell.agents {
                agent.runs.retain_mut(|run| {
                    let r = &mut run.record;
                    let Some(range) = score_range(r, random) else {
                        left_out.push((
                            cell.env.clone(),
                            cell.batch.clone(),
                            agent.agent.clone(),
                            run.seed,
                        ));
                        return false;
                    };
                    for e in &mut r.eval_return {
                        e.mean = normalized(e.mean, range);
                        e.std *= 100.0 / (range.1 - range.0);
                        e.returns
                            .iter_mut()
                            .for_each(|x| *x = normalized(*x, range));
                    }
                    for b in &mut r.behavioral_return {
                        b.mean = normalized(b.mean, range);
                    }
                    for b in &mut r.batch_info {
                        b.mean_episode_return = normalized(b.mean_episode_return, range);
                    }
                    true
                });
            }
        }
        self.normalized = true;
        left_out
    }

    /// Every agent of the dir in the paper's order (fixes colours across panels).
    pub fn agents(&self) -> Vec<String> {
        let set: BTreeSet<String> = self
            .cells
            .iter()
            .flat_map(|c| c.agents.iter().map(|a| a.agent.clone()))
            .collect();
        let mut agents: Vec<String> = set.into_iter().collect();
        sort_agents(&mut agents);
        agents
    }

    /// Environments, alphabetically.
    pub fn envs(&self) -> Vec<String> {
        let set: BTreeSet<&str> = self.cells.iter().map(|c| c.env.as_str()).collect();
        set.into_iter().map(String::from).collect()
    }

    /// Batch types in the paper's order.
    pub fn batches(&self) -> Vec<String> {
        let set: BTreeSet<&str> = self.cells.iter().map(|c| c.batch.as_str()).collect();
        let mut v: Vec<String> = set.into_iter().map(String::from).collect();
        v.sort_by(|a, b| order_key(&BATCH_ORDER, a).cmp(&order_key(&BATCH_ORDER, b)));
        v
    }
}

fn dir_name(p: Option<&Path>) -> String {
    p.and_then(|p| p.file_name())
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Loads every run log under `dir` (unreadable ones are kept as such).
pub fn load_results(dir: &Path) -> Result<Results, SummaryError> {
    let files = discover_runs(dir)?;
    if files.is_empty() {
        return Err(SummaryError::NoRuns {
            dir: dir.to_owned(),
        });
    }
    let abs = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_owned());
    let mut cells: BTreeMap<(String, String), BTreeMap<String, AgentRuns>> = BTreeMap::new();
    for f in files {
        let agent = cells
            .entry((f.env.clone(), f.batch.clone()))
            .or_default()
            .entry(f.agent.clone())
            .or_insert_with(|| AgentRuns {
                agent: f.agent.clone(),
                runs: Vec::new(),
                unreadable: Vec::new(),
            });
        match RunLogReader::open(&f.path) {
            // A finished log that no longer reads back whole: its numbers
            // cannot be trusted, and it is named rather than counted.
            Ok(record) if record.damaged => agent.unreadable.push((
                f.seed,
                f.path.clone(),
                format!(
                    "{}: damaged after the run finished ({}); delete it, and `run` \
                     runs it again",
                    f.path.display(),
                    record.stopped_at.as_deref().unwrap_or_default()
                ),
            )),
            Ok(record) => agent.runs.push(SeedRun {
                seed: f.seed,
                record,
            }),
            Err(e) => agent.unreadable.push((f.seed, f.path, e.to_string())),
        }
    }
    let mut cells: Vec<CellRuns> = cells
        .into_iter()
        .map(|((env, batch), agents)| {
            let mut names: Vec<String> = agents.keys().cloned().collect();
            sort_agents(&mut names);
            let mut agents = agents;
            let agents = names
                .iter()
                .filter_map(|n| agents.remove(n))
                .map(|mut a| {
                    // The dir name is a file-safe slug of the spec's label
                    // (`Ensemble_N=4`); the logs hold the label itself.
                    if let Some(label) = a
                        .runs
                        .iter()
                        .find_map(|r| r.record.meta.as_ref()?.extra.get("agent").cloned())
                    {
                        a.agent = label;
                    }
                    a
                })
                .collect();
            CellRuns { env, batch, agents }
        })
        .collect();
    cells.sort_by(|a, b| {
        (a.env.as_str(), order_key(&BATCH_ORDER, &a.batch))
            .cmp(&(b.env.as_str(), order_key(&BATCH_ORDER, &b.batch)))
    });
    // A sweep's dir names its spec and scale in `plan.json` (the dir itself
    // may be any `--out`); otherwise the layout `results/<spec>/<scale>` does.
    let plan: Option<serde_json::Value> = std::fs::read(dir.join("plan.json"))
        .ok()
        .and_then(|bytes| serde_json::from_slice(&bytes).ok());
    let planned = |key: &str| {
        plan.as_ref()
            .and_then(|p| p.get(key)?.as_str().map(String::from))
            .filter(|v| !v.is_empty())
    };
    Ok(Results {
        spec: planned("spec").unwrap_or_else(|| dir_name(abs.parent())),
        scale: planned("scale").unwrap_or_else(|| dir_name(Some(&abs))),
        dir: dir.to_owned(),
        cells,
        normalized: false,
    })
}

/// Mean and population standard deviation; `None` for no values.
pub fn mean_std(xs: &[f64]) -> Option<(f64, f64)> {
    if xs.is_empty() {
        return None;
    }
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
    Some((mean, var.sqrt()))
}

/// Mean over seeds at each iteration any seed reached: (iteration, mean,
/// std, seeds). Non-finite values are left out.
///
/// Concurrent runs end where their behavioural schedule ends, a few
/// iterations apart from seed to seed and off the evaluation cadence
/// (149 740, 149 815, …). A seed's last point is therefore counted at the
/// next multiple of the cadence (the greatest common divisor of every
/// other iteration logged), where the other seeds' last points fall too,
/// so that the curve ends with one mean over the seeds rather than a
/// column of single seeds. Seeds that all end at one iteration are left
/// as they are.
pub fn curve_over_seeds<'a>(
    seeds: impl IntoIterator<Item = &'a [(u64, f64)]>,
) -> Vec<(u64, f64, f64, usize)> {
    let seeds: Vec<&[(u64, f64)]> = seeds.into_iter().collect();
    let gcd = |mut a: u64, mut b: u64| {
        while b != 0 {
            (a, b) = (b, a % b);
        }
        a
    };
    let ends: BTreeSet<u64> = seeds.iter().filter_map(|s| s.last().map(|p| p.0)).collect();
    let cadence = if ends.len() > 1 {
        seeds
            .iter()
            .flat_map(|s| s.iter().rev().skip(1).map(|&(i, _)| i))
            .fold(0, gcd)
    } else {
        0
    };
    let mut at: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    for seed in seeds {
        for (k, &(i, y)) in seed.iter().enumerate() {
            let i = if k + 1 == seed.len() && cadence > 0 {
                i.div_ceil(cadence) * cadence
            } else {
                i
            };
            if y.is_finite() {
                at.entry(i).or_default().push(y);
            }
        }
    }
    at.into_iter()
        .filter_map(|(i, ys)| mean_std(&ys).map(|(m, s)| (i, m, s, ys.len())))
        .collect()
}

/// The numbers `inspect` shows for one agent of a cell.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentSummary {
    /// Agent name.
    pub agent: String,
    /// Seeds whose log is finished.
    pub seeds_finished: usize,
    /// Seeds with a log (finished, unfinished or unreadable).
    pub seeds_total: usize,
    /// Smallest and largest last evaluation iteration over seeds.
    pub last_iteration: Option<(u64, u64)>,
    /// Mean ± std over seeds of each seed's last evaluation return.
    pub final_return: Option<(f64, f64)>,
    /// The best evaluation return of any seed after training began (max over
    /// seeds of each seed's best, iteration 0 excluded).
    pub best_return: Option<f64>,
    /// Mean over seeds of each seed's last value estimate.
    pub value_estimate: Option<f64>,
    /// Mean over seeds of each seed's last Monte Carlo true value.
    pub true_value: Option<f64>,
    /// Mean over seeds of the behavioural reference ([`behavioral_reference`]).
    pub behavioral: Option<f64>,
    /// Stability: mean over seeds of the std of each seed's evaluation
    /// returns over the second half of its training ([`late_spread`]).
    pub late_spread: Option<f64>,
    /// Mean ± std over seeds of each seed's last evaluation return on the
    /// normalized scale ([`score_range`]), where every seed has a range.
    pub normalized_return: Option<(f64, f64)>,
}

/// What a run is compared with, as its figure draws it: the behavioural
/// agent's last evaluation for runs that log its curve (concurrent batches,
/// where the batch's episodes are mostly from the early, poor agent),
/// otherwise the batch's mean episode return (`/batch/info`).
pub fn behavioral_reference(record: &RunRecord) -> Option<f64> {
    match record.behavioral_return.last() {
        Some(b) => finite(b.mean),
        None => record.batch().and_then(|b| finite(b.mean_episode_return)),
    }
}

/// The std of a run's evaluation returns after half its last evaluated
/// iteration (the first evaluation, at iteration 0, never counts): how much
/// its performance still swings once it has had time to learn.
pub fn late_spread(evals: &[crate::mcap_log::EvalReturn]) -> Option<f64> {
    let last = evals.last()?.iteration;
    let late: Vec<f64> = evals
        .iter()
        .filter(|e| e.iteration > 0 && 2 * e.iteration > last)
        .filter_map(|e| finite(e.mean))
        .collect();
    mean_std(&late).map(|(_, sd)| sd)
}

/// The returns that score 0 and 100 on a run's normalized scale: a
/// dataset's own reference returns where its log has them (Minari's
/// `ref_min_score`, `ref_max_score`), otherwise `random` (the uniform
/// random policy's return on the env, [`batch_gen::random_policy_return`])
/// and the behavioural reference, as D4RL scores against a random and an
/// expert policy **(decision)**. `None` where the range is empty or
/// unknown, as on a random batch, whose behavioural policy is the random one.
pub fn score_range(record: &RunRecord, random: Option<f64>) -> Option<(f64, f64)> {
    let logged = |key: &str| {
        record
            .meta
            .as_ref()?
            .extra
            .get(key)?
            .parse::<f64>()
            .ok()
            .and_then(finite)
    };
    let (lo, hi) = match (logged("ref_min_score"), logged("ref_max_score")) {
        (Some(lo), Some(hi)) => (lo, hi),
        _ if record.meta.as_ref().and_then(|m| m.extra.get("batch"))
            == Some(&"random".to_string()) =>
        {
            return None;
        }
        _ => (random?, behavioral_reference(record)?),
    };
    (hi > lo).then_some((lo, hi))
}

/// `100 · (r − lo) / (hi − lo)`.
pub fn normalized(r: f64, (lo, hi): (f64, f64)) -> f64 {
    100.0 * (r - lo) / (hi - lo)
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

impl AgentRuns {
    /// The agent's row of the summary table; `random` is the uniform random
    /// policy's return on the cell's env, for [`score_range`].
    pub fn summary(&self, random: Option<f64>) -> AgentSummary {
        let records = || self.runs.iter().map(|r| &r.record);
        let last_evals: Vec<_> = records().filter_map(|r| r.eval_return.last()).collect();
        let mean_of = |xs: Vec<f64>| mean_std(&xs).map(|(m, _)| m);
        AgentSummary {
            agent: self.agent.clone(),
            seeds_finished: records().filter(|r| r.finished).count(),
            seeds_total: self.runs.len() + self.unreadable.len(),
            last_iteration: last_evals
                .iter()
                .map(|e| (e.iteration, e.iteration))
                .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1))),
            final_return: mean_std(
                &last_evals
                    .iter()
                    .filter_map(|e| finite(e.mean))
                    .collect::<Vec<_>>(),
            ),
            // The untrained policy (iteration 0) is the same whatever the
            // batch, so it is not a candidate.
            best_return: records()
                .flat_map(|r| {
                    r.eval_return
                        .iter()
                        .filter(|e| e.iteration > 0)
                        .filter_map(|e| finite(e.mean))
                })
                .reduce(f64::max),
            value_estimate: mean_of(
                records()
                    .filter_map(|r| r.value_estimate.last().and_then(|v| finite(v.q_mean)))
                    .collect(),
            ),
            true_value: mean_of(
                records()
                    .filter_map(|r| r.true_value.last().and_then(|v| finite(v.mc_mean)))
                    .collect(),
            ),
            behavioral: mean_of(records().filter_map(behavioral_reference).collect()),
            late_spread: mean_of(
                records()
                    .filter_map(|r| late_spread(&r.eval_return))
                    .collect(),
            ),
            normalized_return: records()
                .map(|r| {
                    let last = finite(r.eval_return.last()?.mean)?;
                    Some(normalized(last, score_range(r, random)?))
                })
                .collect::<Option<Vec<f64>>>()
                .and_then(|xs| mean_std(&xs)),
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn seeds_ending_apart_end_the_curve_together() {
        use super::curve_over_seeds;
        // Concurrent runs: evaluations every 5000, each seed's last at its
        // schedule's end. The last points meet at 15 000.
        let a = [(0, 1.0), (5000, 2.0), (10_000, 3.0), (14_740, 4.0)];
        let b = [(0, 3.0), (5000, 4.0), (10_000, 5.0), (14_815, 6.0)];
        let curve = curve_over_seeds([&a[..], &b[..]]);
        let points: Vec<(u64, f64, usize)> = curve.iter().map(|&(i, m, _, n)| (i, m, n)).collect();
        assert_eq!(
            points,
            [
                (0, 2.0, 2),
                (5000, 3.0, 2),
                (10_000, 4.0, 2),
                (15_000, 5.0, 2)
            ]
        );
        // Seeds that end together keep their last iteration, on the cadence or not.
        let c = [(0, 1.0), (300, 2.0), (600, 3.0), (700, 4.0)];
        let d = [(0, 1.0), (300, 2.0), (600, 3.0), (700, 6.0)];
        let curve = curve_over_seeds([&c[..], &d[..]]);
        assert_eq!(curve.last().map(|p| (p.0, p.1)), Some((700, 5.0)));
    }

    use super::*;
    use crate::mcap_log::{BatchInfo, BehavioralReturn, EvalReturn};

    fn eval(iteration: u64, mean: f64) -> EvalReturn {
        EvalReturn {
            iteration,
            mean,
            std: 0.0,
            returns: vec![mean],
        }
    }

    fn record(batch_return: f64, behavioral: &[(u64, f64)], returns: &[(u64, f64)]) -> RunRecord {
        RunRecord {
            batch_info: vec![BatchInfo {
                iteration: 0,
                transitions: 1000,
                episodes: 10,
                mean_episode_return: batch_return,
            }],
            behavioral_return: behavioral
                .iter()
                .map(|&(iteration, mean)| BehavioralReturn { iteration, mean })
                .collect(),
            eval_return: returns.iter().map(|&(i, m)| eval(i, m)).collect(),
            ..RunRecord::default()
        }
    }

    fn with_extra(mut r: RunRecord, extra: &[(&str, &str)]) -> RunRecord {
        r.meta = Some(crate::mcap_log::RunMeta {
            config: serde_json::Value::Null,
            crate_version: String::new(),
            batch_hash: String::new(),
            seed: 0,
            extra: extra
                .iter()
                .map(|&(k, v)| (k.to_string(), v.to_string()))
                .collect(),
        });
        r
    }

    #[test]
    fn scores_are_normalized_by_a_datasets_references_else_random_and_behavioral() {
        // Our batch: 0 is the random policy's return, 100 the behavioural one's.
        let ours = with_extra(
            record(150.0, &[], &[(0, 1.0), (100, 90.0)]),
            &[("batch", "final")],
        );
        assert_eq!(score_range(&ours, Some(30.0)), Some((30.0, 150.0)));
        assert_eq!(normalized(90.0, (30.0, 150.0)), 50.0);
        assert_eq!(score_range(&ours, None), None, "no random return, no range");
        // A dataset's own references win.
        let refs = [
            ("batch", "d"),
            ("ref_min_score", "-10"),
            ("ref_max_score", "10"),
        ];
        let dataset = with_extra(record(150.0, &[], &[(0, 1.0)]), &refs);
        assert_eq!(score_range(&dataset, Some(30.0)), Some((-10.0, 10.0)));
        // A random batch's behavioural policy is the random one; an empty or
        // inverted range scores nothing.
        let random = with_extra(record(31.0, &[], &[(0, 1.0)]), &[("batch", "random")]);
        assert_eq!(score_range(&random, Some(30.0)), None);
        let poor = with_extra(record(20.0, &[], &[(0, 1.0)]), &[("batch", "imitation")]);
        assert_eq!(score_range(&poor, Some(30.0)), None);
        // The row: mean ± std over seeds of each seed's own normalized return.
        let other = with_extra(
            record(130.0, &[], &[(0, 1.0), (100, 130.0)]),
            &[("batch", "final")],
        );
        let runs = AgentRuns {
            agent: "BCQ".into(),
            runs: [ours, other]
                .into_iter()
                .enumerate()
                .map(|(seed, record)| SeedRun {
                    seed: seed as u64,
                    record,
                })
                .collect(),
            unreadable: vec![],
        };
        assert_eq!(
            runs.summary(Some(30.0)).normalized_return,
            Some((75.0, 25.0))
        );
        assert_eq!(runs.summary(None).normalized_return, None);
    }

    #[test]
    fn normalizing_results_rescales_returns_and_leaves_out_runs_without_a_range() {
        let run = |seed, batch: &str, batch_return| SeedRun {
            seed,
            record: with_extra(
                record(batch_return, &[], &[(0, 10.0), (100, 70.0)]),
                &[("batch", batch)],
            ),
        };
        let cell = |batch: &str, batch_return| CellRuns {
            env: "Hopper-v1".into(),
            batch: batch.into(),
            agents: vec![AgentRuns {
                agent: "BCQ".into(),
                runs: vec![run(0, batch, batch_return), run(1, batch, batch_return)],
                unreadable: vec![],
            }],
        };
        let mut results = Results {
            dir: PathBuf::new(),
            spec: "s".into(),
            scale: "quick".into(),
            cells: vec![cell("final", 130.0), cell("random", 12.0)],
            normalized: false,
        };
        let left_out = results.normalize(&|env| (env == "Hopper-v1").then_some(10.0));
        assert!(results.normalized);
        let r = &results.cells[0].agents[0].runs[0].record;
        let means: Vec<f64> = r.eval_return.iter().map(|e| e.mean).collect();
        assert_eq!(means, [0.0, 50.0]);
        assert_eq!(r.eval_return[1].returns, [50.0]);
        assert_eq!(r.batch_info[0].mean_episode_return, 100.0);
        assert!(results.cells[1].agents[0].runs.is_empty());
        assert_eq!(
            left_out,
            [0, 1].map(|seed| ("Hopper-v1".into(), "random".into(), "BCQ".into(), seed))
        );
    }

    #[test]
    fn behavioral_reference_is_the_agents_last_evaluation_when_logged() {
        let fixed = record(150.0, &[], &[(0, 1.0)]);
        assert_eq!(behavioral_reference(&fixed), Some(150.0));
        let concurrent = record(100.0, &[(0, 20.0), (1000, 250.0)], &[(0, 1.0)]);
        assert_eq!(behavioral_reference(&concurrent), Some(250.0));
        let runs = AgentRuns {
            agent: "BCQ".into(),
            runs: vec![
                SeedRun {
                    seed: 0,
                    record: concurrent,
                },
                SeedRun {
                    seed: 1,
                    record: record(90.0, &[(1000, 150.0)], &[(0, 1.0)]),
                },
            ],
            unreadable: vec![],
        };
        assert_eq!(runs.summary(None).behavioral, Some(200.0));
    }

    #[test]
    fn best_return_leaves_out_the_untrained_policy() {
        let runs = AgentRuns {
            agent: "BCQ".into(),
            runs: vec![SeedRun {
                seed: 0,
                record: record(1.0, &[], &[(0, 600.0), (1000, 50.0), (2000, 80.0)]),
            }],
            unreadable: vec![],
        };
        assert_eq!(runs.summary(None).best_return, Some(80.0));
    }

    #[test]
    fn late_spread_is_the_std_over_the_second_half() {
        // Iteration 0 and the first half (≤ 2000 of 4000) do not count.
        let evals: Vec<EvalReturn> = [
            (0, 0.0),
            (1000, 5.0),
            (2000, 900.0),
            (3000, 10.0),
            (4000, 20.0),
        ]
        .iter()
        .map(|&(i, m)| eval(i, m))
        .collect();
        assert_eq!(late_spread(&evals), Some(5.0));
        assert_eq!(late_spread(&[]), None);
    }
}
