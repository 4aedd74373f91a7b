//! `batchrl run` and `plan` on smoke-scale specs, as a user runs them: a full
//! sweep and a second run that does nothing; a run killed with SIGKILL and
//! restarted; concurrent processes sharing one results dir.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use e2e::{
    arg, assert_ok, assert_same_metrics, batchrl, batchrl_path, files_with_ext, finished_log,
    spec_path, temp_dir, text,
};
use eval::RunLogReader;

/// The smoke spec's cells at scale smoke.
const ENVS: [&str; 2] = ["Pendulum-v0", "Reacher-v1"];
const AGENTS: [&str; 3] = ["BCQ", "DDPG", "BC"];
const SEEDS: [u64; 2] = [0, 1];
/// 2 envs × 2 seeds batches, and 2 envs × 3 agents × 2 seeds runs.
const SMOKE_CELLS: usize = 16;

/// `run SPEC --scale smoke --out OUT --cache CACHE` plus `extra`.
fn smoke_args<'a>(
    command: &'a str,
    spec: &'a Path,
    out: &'a Path,
    cache: &'a Path,
    extra: &[&'a str],
) -> Vec<&'a str> {
    let mut args = vec![
        command,
        arg(spec),
        "--scale",
        "smoke",
        "--out",
        arg(out),
        "--cache",
        arg(cache),
    ];
    args.extend_from_slice(extra);
    args
}

/// Every run log the smoke spec's sweep writes.
fn smoke_logs(out: &Path) -> Vec<PathBuf> {
    let mut logs = Vec::new();
    for env in ENVS {
        for agent in AGENTS {
            for seed in SEEDS {
                logs.push(
                    out.join("runs")
                        .join(env)
                        .join("random")
                        .join(agent)
                        .join(format!("seed{seed}.mcap")),
                );
            }
        }
    }
    logs
}

/// The names of the smoke spec's cells as their "done" lines on stderr name them.
fn smoke_cell_names() -> Vec<String> {
    let mut names = Vec::new();
    for env in ENVS {
        for seed in SEEDS {
            names.push(format!("{env} random seed {seed}"));
            for agent in AGENTS {
                names.push(format!("{env} random {agent} s{seed}"));
            }
        }
    }
    names.sort();
    names
}

/// The cells a process's stderr reports finished (`<cell>: done in <t>: <what>`).
fn cells_done(stderr: &str) -> Vec<String> {
    stderr
        .lines()
        .filter_map(|l| l.split_once(": done in ").map(|(name, _)| name.to_string()))
        .filter(|name| name != "cells")
        .collect()
}

/// The count of the final `cells: done in <t>: N ran, M failed` line.
fn cells_ran(stderr: &str) -> usize {
    let line = stderr
        .lines()
        .rfind(|l| l.starts_with("cells: done in "))
        .unwrap_or_else(|| panic!("no overall line in:\n{stderr}"));
    let (_, tail) = line.rsplit_once(": ").unwrap();
    assert!(tail.ends_with(" ran, 0 failed"), "{line}");
    tail.split_whitespace().next().unwrap().parse().unwrap()
}

fn plan_json(out: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(out.join("plan.json")).expect("plan.json");
    serde_json::from_str(&text).expect("plan.json is JSON")
}

/// Modification time and bytes of each file.
fn snapshot(files: &[PathBuf]) -> BTreeMap<PathBuf, (SystemTime, Vec<u8>)> {
    files
        .iter()
        .map(|f| {
            let modified = std::fs::metadata(f).unwrap().modified().unwrap();
            (f.clone(), (modified, std::fs::read(f).unwrap()))
        })
        .collect()
}

fn assert_nonempty(path: &Path) -> Vec<u8> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(bytes.len() > 1000, "{} is nearly empty", path.display());
    bytes
}

/// Every smoke log is finished and holds the protocol's messages at the smoke
/// cadence (200 iterations, returns every 100, values every 50, losses every 50).
fn check_smoke_logs(out: &Path) {
    for log in smoke_logs(out) {
        let r = finished_log(&log);
        assert_eq!(
            r.eval_return
                .iter()
                .map(|m| m.iteration)
                .collect::<Vec<u64>>(),
            [0, 100, 200],
            "{}",
            log.display()
        );
        assert!(r.eval_return.iter().all(|m| m.returns.len() == 2));
        assert_eq!(
            r.true_value
                .iter()
                .map(|m| m.iteration)
                .collect::<Vec<u64>>(),
            [0, 100, 200]
        );
        assert!(r.true_value.iter().all(|m| m.n == 4));
        assert_eq!(
            r.value_estimate
                .iter()
                .map(|m| m.iteration)
                .collect::<Vec<u64>>(),
            [0, 50, 100, 150, 200]
        );
        assert_eq!(
            r.train_loss
                .iter()
                .map(|m| m.iteration)
                .collect::<Vec<u64>>(),
            [50, 100, 150, 200]
        );
        assert_eq!(r.batch_info.len(), 1);
        assert_eq!(r.batch_info[0].transitions, 300);
        assert!(r.meta.is_some(), "{} has its run metadata", log.display());
    }
}

#[test]
fn a_smoke_sweep_writes_every_file_and_a_second_run_does_nothing() {
    let dir = temp_dir("smoke-sweep");
    let (out, cache) = (dir.join("out"), dir.join("cache"));
    let spec = spec_path("smoke.toml");

    // The plan before anything ran: every cell pending, runs after their batch.
    let o = batchrl(&smoke_args("plan", &spec, &out, &cache, &[]));
    assert_ok(&o, "plan");
    let plan = text(&o.stdout);
    assert!(
        plan.contains(&format!("{SMOKE_CELLS} cells, 0 done")),
        "{plan}"
    );
    assert_eq!(plan.matches(" pending ").count(), SMOKE_CELLS, "{plan}");
    let o = batchrl(&[
        "plan",
        arg(&spec),
        "--scale",
        "smoke",
        "--slurm",
        "--shards",
        "3",
        "--out",
        arg(&out),
        "--cache",
        arg(&cache),
    ]);
    assert_ok(&o, "plan --slurm");
    let script = text(&o.stdout);
    assert!(script.starts_with("#!/bin/bash"), "{script}");
    assert!(script.contains("#SBATCH --array=0-2"), "{script}");
    assert!(
        script.contains("--shard \"$SLURM_ARRAY_TASK_ID/3\""),
        "{script}"
    );
    // Stopped by SIGTERM ahead of the time limit, requeued on preemption;
    // `exec` makes batchrl the batch shell that `B:` signals.
    for line in [
        "#SBATCH --signal=B:TERM@60\n",
        "#SBATCH --requeue\n",
        "\nexec ",
        " --lock-timeout 300 ",
    ] {
        assert!(script.contains(line), "{line:?} in:\n{script}");
    }

    let o = batchrl(&smoke_args("run", &spec, &out, &cache, &["--jobs", "2"]));
    assert_ok(&o, "run");
    let err = text(&o.stderr);
    assert!(
        err.contains(&format!("{SMOKE_CELLS} cells ({SMOKE_CELLS} to do)")),
        "{err}"
    );
    assert_eq!(cells_ran(&err), SMOKE_CELLS, "{err}");
    let mut done = cells_done(&err);
    done.sort();
    assert_eq!(done, smoke_cell_names(), "each cell ran once:\n{err}");

    check_smoke_logs(&out);
    // Nothing else was logged: no stray run, no leftover lock or checkpoint.
    assert_eq!(files_with_ext(&out.join("runs"), "mcap"), {
        let mut l = smoke_logs(&out);
        l.sort();
        l
    });
    assert_eq!(files_with_ext(&out, "lock"), Vec::<PathBuf>::new());
    assert_eq!(files_with_ext(&out, "ckpt"), Vec::<PathBuf>::new());
    assert_eq!(files_with_ext(&out, "tmp"), Vec::<PathBuf>::new());

    // The summary (also on stdout) and the figures, named after the spec.
    let summary = std::fs::read_to_string(out.join("summary.md")).expect("summary.md");
    assert!(summary.starts_with("# e2e-smoke / smoke"), "{summary}");
    for env in ENVS {
        assert!(summary.contains(&format!("## {env} — random")), "{summary}");
    }
    for agent in AGENTS {
        assert_eq!(
            summary.matches(&format!("| {agent} | 2/2 | 200 |")).count(),
            2,
            "{summary}"
        );
    }
    assert!(
        text(&o.stdout).contains(summary.trim()),
        "stdout has the summary"
    );
    let png = assert_nonempty(&out.join("figures/e2e-smoke.png"));
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"));
    let svg = String::from_utf8(assert_nonempty(&out.join("figures/e2e-smoke.svg"))).unwrap();
    assert!(svg.contains("<svg") && svg.trim_end().ends_with("</svg>"));

    // plan.json: every cell, done, runs depending on their batch.
    let plan = plan_json(&out);
    assert_eq!(plan["spec"], "e2e-smoke");
    assert_eq!(plan["scale"], "smoke");
    let cells = plan["cells"].as_array().unwrap();
    assert_eq!(cells.len(), SMOKE_CELLS);
    assert!(
        cells.iter().all(|c| c["status"] == "done"),
        "{}",
        serde_json::to_string_pretty(cells).unwrap()
    );
    let runs: Vec<_> = cells.iter().filter(|c| c["kind"] == "run").collect();
    assert_eq!(runs.len(), 12);
    for r in runs {
        let deps = r["deps"].as_array().unwrap();
        assert_eq!(deps.len(), 1, "{r}");
        assert!(deps[0].as_str().unwrap().starts_with("batch/"), "{r}");
    }
    assert_eq!(cells.iter().filter(|c| c["kind"] == "batch").count(), 4);

    // A second run finds everything done and touches no cell.
    let mut watched = smoke_logs(&out);
    watched.extend(files_with_ext(&out.join("cells"), "done"));
    watched.extend(files_with_ext(&cache, "bin"));
    let before = snapshot(&watched);
    let o = batchrl(&smoke_args("run", &spec, &out, &cache, &["--jobs", "2"]));
    assert_ok(&o, "second run");
    let err = text(&o.stderr);
    assert!(
        err.contains(&format!("{SMOKE_CELLS} cells (0 to do)")),
        "{err}"
    );
    assert_eq!(cells_ran(&err), 0, "{err}");
    assert_eq!(cells_done(&err), Vec::<String>::new(), "{err}");
    assert!(
        before == snapshot(&watched),
        "a second run changed a cell's files"
    );
    assert!(out.join("summary.md").is_file());

    let o = batchrl(&smoke_args("plan", &spec, &out, &cache, &[]));
    assert_ok(&o, "plan after");
    let plan = text(&o.stdout);
    assert!(
        plan.contains(&format!("{SMOKE_CELLS} cells, {SMOKE_CELLS} done")),
        "{plan}"
    );

    // `inspect` on the sweep's dir tabulates every agent.
    let o = batchrl(&["inspect", arg(&out)]);
    assert_ok(&o, "inspect");
    let table = text(&o.stdout);
    for agent in AGENTS {
        assert!(table.contains(&format!("| {agent} | 2/2 |")), "{table}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

#[test]
fn a_killed_run_restarts_from_its_checkpoints_to_identical_metrics() {
    let dir = temp_dir("kill-resume");
    let cache = dir.join("cache");
    let spec = spec_path("resume.toml");
    let batches = ["random", "concurrent"];
    let rel = |batch: &str| PathBuf::from("Pendulum-v0").join(batch).join("BCQ");
    let args = |out: &Path| -> Vec<String> {
        [
            "run",
            arg(&spec),
            "--out",
            arg(out),
            "--cache",
            arg(&cache),
            "--jobs",
            "2",
        ]
        .map(String::from)
        .to_vec()
    };

    // Uninterrupted (this also fills the shared batch cache).
    let reference = dir.join("reference");
    let o = Command::new(batchrl_path())
        .args(args(&reference))
        .output()
        .unwrap();
    assert_ok(&o, "uninterrupted run");

    // Started, then SIGKILLed once both runs have written a checkpoint.
    let out = dir.join("killed");
    let mut child = Command::new(batchrl_path())
        .args(args(&out))
        .stdout(Stdio::null())
        .stderr(File::create(dir.join("killed.stderr")).unwrap())
        .spawn()
        .unwrap();
    let ckpts: Vec<PathBuf> = batches
        .iter()
        .map(|b| out.join("checkpoints").join(rel(b)).join("seed0.ckpt"))
        .collect();
    let deadline = Instant::now() + Duration::from_secs(120);
    while !ckpts.iter().all(|c| c.is_file()) {
        if let Some(status) = child.try_wait().unwrap() {
            panic!(
                "the run ended ({status}) before both checkpoints:\n{}",
                std::fs::read_to_string(dir.join("killed.stderr")).unwrap_or_default()
            );
        }
        assert!(Instant::now() < deadline, "no checkpoints after 120 s");
        std::thread::sleep(Duration::from_millis(20));
    }
    let pid = child.id();
    child.kill().unwrap(); // SIGKILL on unix
    let status = child.wait().unwrap();
    assert!(!status.success());

    // What the killed process left: unfinished logs, its locks (naming a
    // process that is gone), and no done markers.
    let cells = out.join("cells");
    for b in batches {
        let id = format!("run__Pendulum-v0__{b}__BCQ__seed0");
        assert!(
            !cells.join(format!("{id}.done")).exists(),
            "{b} finished before the kill: make its run longer"
        );
        let lock = std::fs::read_to_string(cells.join(format!("{id}.lock")))
            .unwrap_or_else(|e| panic!("{b}: the killed run's lock: {e}"));
        assert_eq!(
            lock.split_whitespace().nth(1),
            Some(pid.to_string().as_str()),
            "{lock}"
        );
        let log = out.join("runs").join(rel(b)).join("seed0.mcap");
        let r = RunLogReader::open(&log).expect("a killed run's log is readable");
        assert!(!r.finished);
        assert!(
            r.eval_return.iter().any(|m| m.iteration == 250),
            "the log holds the evaluation at the checkpoint"
        );
    }
    let o = batchrl(&[
        "plan",
        arg(&spec),
        "--out",
        arg(&out),
        "--cache",
        arg(&cache),
    ]);
    assert_ok(&o, "plan of the killed run");
    assert_eq!(
        text(&o.stdout).matches(" pending ").count(),
        2,
        "dead locks show as pending:\n{}",
        text(&o.stdout)
    );

    // Restarted to completion: the stale locks are taken over, both runs resume.
    let restarted_at = now_ns();
    let o = Command::new(batchrl_path())
        .args(args(&out))
        .output()
        .unwrap();
    assert_ok(&o, "restart");
    let err = text(&o.stderr);
    assert!(err.contains("(2 to do)"), "{err}");
    assert_eq!(cells_ran(&err), 2, "{err}");
    assert_eq!(files_with_ext(&out, "lock"), Vec::<PathBuf>::new());
    assert_eq!(files_with_ext(&out, "ckpt"), Vec::<PathBuf>::new());
    assert_eq!(files_with_ext(&out, "resume"), Vec::<PathBuf>::new());

    for b in batches {
        let expected = finished_log(&reference.join("runs").join(rel(b)).join("seed0.mcap"));
        let resumed = finished_log(&out.join("runs").join(rel(b)).join("seed0.mcap"));
        // Resumed, not restarted: the messages before the kill kept their times.
        let first = resumed.raw.first().expect("messages").2;
        assert!(
            first < restarted_at,
            "{b}: the log was rewritten from the start, not resumed"
        );
        assert!(resumed.raw.iter().any(|m| m.2 >= restarted_at));
        assert_same_metrics(&expected, &resumed);
        let its: Vec<u64> = resumed.eval_return.iter().map(|m| m.iteration).collect();
        let total = if b == "random" { 1500 } else { 1000 };
        assert_eq!(its, (0..=total).step_by(250).collect::<Vec<u64>>(), "{b}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs `count` `batchrl run` processes at once, the i-th with `extra(i)`.
fn concurrently(
    spec: &Path,
    out: &Path,
    cache: &Path,
    count: usize,
    extra: impl Fn(usize) -> Vec<String>,
) -> Vec<Output> {
    let children: Vec<_> = (0..count)
        .map(|i| {
            Command::new(batchrl_path())
                .args(smoke_args("run", spec, out, cache, &[]))
                .args(extra(i))
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    children
        .into_iter()
        .map(|c| c.wait_with_output().unwrap())
        .collect()
}

/// The sweep completed between the processes, each cell run by exactly one.
fn check_shared_sweep(out: &Path, outputs: &[Output]) {
    let mut total = 0;
    let mut done = Vec::new();
    for (i, o) in outputs.iter().enumerate() {
        assert_ok(o, &format!("process {i}"));
        let err = text(&o.stderr);
        total += cells_ran(&err);
        done.extend(cells_done(&err));
    }
    done.sort();
    let all: Vec<String> = outputs.iter().map(|o| text(&o.stderr)).collect();
    assert_eq!(
        done,
        smoke_cell_names(),
        "each cell ran exactly once:\n{}",
        all.join("\n----\n")
    );
    assert_eq!(total, SMOKE_CELLS, "{}", all.join("\n----\n"));
    check_smoke_logs(out);
    let plan = plan_json(out);
    let cells = plan["cells"].as_array().unwrap();
    assert_eq!(cells.len(), SMOKE_CELLS);
    assert!(cells.iter().all(|c| c["status"] == "done"), "{plan}");
    assert_eq!(files_with_ext(out, "lock"), Vec::<PathBuf>::new());
    // The process that finished last drew the figures and wrote the summary.
    assert!(out.join("summary.md").is_file());
    assert_nonempty(&out.join("figures/e2e-smoke.png"));
}

#[test]
fn two_shards_complete_the_sweep_between_them() {
    let dir = temp_dir("shards");
    let (out, cache) = (dir.join("out"), dir.join("cache"));
    let spec = spec_path("smoke.toml");
    let outputs = concurrently(&spec, &out, &cache, 2, |i| {
        vec![
            "--shard".into(),
            format!("{i}/2"),
            "--jobs".into(),
            "1".into(),
        ]
    });
    check_shared_sweep(&out, &outputs);
    // Each shard ran its own half: cells 0, 2, 4, … and 1, 3, 5, ….
    for (i, o) in outputs.iter().enumerate() {
        let err = text(&o.stderr);
        assert!(err.contains(&format!("shard {i}/2")), "{err}");
        assert_eq!(cells_ran(&err), SMOKE_CELLS / 2, "shard {i}:\n{err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn two_unsharded_processes_share_the_sweep_through_their_locks() {
    let dir = temp_dir("shared");
    let (out, cache) = (dir.join("out"), dir.join("cache"));
    let spec = spec_path("smoke.toml");
    // Both processes want every cell: only the lock files keep them apart.
    let outputs = concurrently(&spec, &out, &cache, 2, |_| {
        vec!["--jobs".into(), "1".into()]
    });
    check_shared_sweep(&out, &outputs);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_listing_piped_into_head_ends_quietly() {
    let dir = temp_dir("closed-pipe");
    // A pipe whose reading end is already closed, as after `| head -1`.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let o = Command::new(batchrl_path())
        .args(["plan", arg(&spec_path("smoke.toml")), "--scale", "smoke"])
        .args([
            "--out",
            arg(&dir.join("out")),
            "--cache",
            arg(&dir.join("cache")),
        ])
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let stderr = text(&o.stderr);
    assert!(
        !stderr.contains("panicked") && !stderr.contains("Broken pipe"),
        "{stderr}"
    );
}

#[test]
fn a_spec_on_gymnasium_v5_tasks_runs_end_to_end() {
    let dir = temp_dir("v5-sweep");
    let (out, cache) = (dir.join("out"), dir.join("cache"));
    let spec = spec_path("v5.toml");
    let o = batchrl(&smoke_args("run", &spec, &out, &cache, &[]));
    assert_ok(&o, "run v5.toml");
    // Per env a batch and a BCQ run.
    assert_eq!(cells_ran(&text(&o.stderr)), 4);
    for env in ["Hopper-v5", "Ant-v5"] {
        let log = out.join(format!("runs/{env}/random/BCQ/seed0.mcap"));
        let r = finished_log(&log);
        let iterations: Vec<u64> = r.eval_return.iter().map(|m| m.iteration).collect();
        assert_eq!(iterations, [0, 100, 200], "{env}");
        assert!(r.eval_return.iter().all(|m| m.returns.len() == 2));
        // Monte Carlo true values restart from the batch's stored states.
        assert_eq!(r.true_value.len(), 3, "{env}");
        assert!(r.true_value.iter().all(|m| m.n == 4), "{env}");
        assert_eq!(r.batch_info.len(), 1);
        assert_eq!(r.batch_info[0].transitions, 300);
    }
    assert!(out.join("summary.md").is_file());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The Slurm script's paths reach batchrl as one argument each, whatever
/// they hold; a results dir that `#SBATCH --output` cannot take is refused.
#[test]
fn the_slurm_script_quotes_its_paths() {
    let dir = temp_dir("slurm-quoting");
    let odd = dir.join("a dir with 'quotes' and $HOME");
    std::fs::create_dir_all(&odd).unwrap();
    let spec = odd.join("my spec.toml");
    std::fs::copy(spec_path("smoke.toml"), &spec).unwrap();
    let cache = odd.join("the cache");
    let out = dir.join("out");
    let o = batchrl(&[
        "plan",
        arg(&spec),
        "--slurm",
        "--out",
        arg(&out),
        "--cache",
        arg(&cache),
    ]);
    assert_ok(&o, "plan --slurm");
    let script = text(&o.stdout);
    let exec = script
        .lines()
        .find(|l| l.starts_with("exec "))
        .expect("an exec line");
    let exe = batchrl_path();
    let line = exec.replacen(&format!("exec {} ", exe.display()), "printf '[%s]\\n' ", 1);
    let o = Command::new("bash")
        .args(["-c", &line])
        .env("SLURM_ARRAY_TASK_ID", "0")
        .output()
        .unwrap();
    let words = text(&o.stdout);
    for path in [&spec, &cache] {
        assert!(
            words.contains(&format!("[{}]\n", path.display())),
            "{path:?} as one word in:\n{words}\nfrom: {exec}"
        );
    }
    let o = batchrl(&[
        "plan",
        arg(&spec),
        "--slurm",
        "--out",
        arg(&odd.join("results")),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    assert!(text(&o.stderr).contains("#SBATCH --output"));
    let _ = std::fs::remove_dir_all(&dir);
}
