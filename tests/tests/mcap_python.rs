//! Run logs through the official Python `mcap` package (pinned in
//! tests/requirements.txt; `make test` installs it and sets BATCHRL_PYTHON):
//! a killed run's log reads as docs/ARCHITECTURE.md says (the indexed
//! `make_reader` refuses it, the non-seeking reader reads up to the cut),
//! and once resumed and finished it is a complete, indexed MCAP file with
//! every message of an uninterrupted run exactly once.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use e2e::{arg, batchrl_path, python, python_script, spec_path, temp_dir};
use eval::RunLogReader;
use serde_json::Value;
use sha2::{Digest, Sha256};

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// `tests/python/mcap_check.py MODE LOG`'s JSON (it fails on any defect it finds).
fn mcap_check(python: &Path, mode: &str, log: &Path) -> Value {
    let o = Command::new(python)
        .arg(python_script("mcap_check.py"))
        .args([mode, arg(log)])
        .output()
        .unwrap_or_else(|e| panic!("{} does not run: {e}", python.display()));
    assert!(
        o.status.success(),
        "mcap_check.py {mode} {}: {}\n{}",
        log.display(),
        o.status,
        text(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("mcap_check.py prints JSON")
}

/// Per topic: count and the payload hash mcap_check.py computes, from our own reader.
fn rust_channels(log: &Path) -> BTreeMap<String, (u64, String)> {
    let r = RunLogReader::open(log).unwrap_or_else(|e| panic!("{}: {e}", log.display()));
    let mut hashes: BTreeMap<String, (u64, Sha256)> = BTreeMap::new();
    for (topic, _, _, data) in &r.raw {
        let (n, h) = hashes.entry(topic.clone()).or_default();
        *n += 1;
        h.update((data.len() as u64).to_le_bytes());
        h.update(data);
    }
    hashes
        .into_iter()
        .map(|(t, (n, h))| {
            let hex = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
            (t, (n, hex))
        })
        .collect()
}

/// The same per-topic view of mcap_check.py's output.
fn python_channels(v: &Value) -> BTreeMap<String, (u64, String)> {
    v["channels"]
        .as_object()
        .expect("channels")
        .iter()
        .map(|(t, c)| {
            (
                t.clone(),
                (
                    c["count"].as_u64().expect("count"),
                    c["sha256"].as_str().expect("sha256").to_string(),
                ),
            )
        })
        .collect()
}

fn run_args(spec: &Path, out: &Path, cache: &Path) -> Vec<String> {
    [
        "run",
        arg(spec),
        "--out",
        arg(out),
        "--cache",
        arg(cache),
        "--jobs",
        "2",
    ]
    .map(String::from)
    .to_vec()
}

#[test]
fn a_killed_then_resumed_log_is_a_complete_indexed_mcap_file_for_python() {
    let python = python();
    let dir = temp_dir("mcap-python");
    let cache = dir.join("cache");
    let spec = spec_path("resume.toml");
    let logs = |out: &Path| -> Vec<PathBuf> {
        ["random", "concurrent"]
            .map(|b| {
                out.join("runs")
                    .join("Pendulum-v0")
                    .join(b)
                    .join("BCQ")
                    .join("seed0.mcap")
            })
            .to_vec()
    };

    let reference = dir.join("reference");
    let o = Command::new(batchrl_path())
        .args(run_args(&spec, &reference, &cache))
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "uninterrupted run:\n{}",
        text(&o.stderr)
    );

    // SIGKILLed mid-training, once both runs have checkpointed.
    let out = dir.join("killed");
    let mut child = Command::new(batchrl_path())
        .args(run_args(&spec, &out, &cache))
        .stdout(Stdio::null())
        .stderr(File::create(dir.join("killed.stderr")).unwrap())
        .spawn()
        .unwrap();
    let ckpts: Vec<PathBuf> = ["random", "concurrent"]
        .map(|b| {
            out.join("checkpoints")
                .join("Pendulum-v0")
                .join(b)
                .join("BCQ")
                .join("seed0.ckpt")
        })
        .to_vec();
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
    child.kill().unwrap(); // SIGKILL on unix
    assert!(!child.wait().unwrap().success());

    for log in logs(&out) {
        let cut = mcap_check(&python, "cut", &log);
        let what = format!("{}: {cut}", log.display());
        // The indexed reader looks for a footer and finds none.
        let make_reader = cut["make_reader"].as_str().expect("make_reader");
        assert!(!make_reader.starts_with("read "), "{what}");
        // The non-seeking reader stops at the cut with an MCAP error, having
        // read exactly what our reader recovers: every complete chunk.
        let stopped = cut["stopped_by"].as_str().unwrap_or_default();
        assert!(
            ["EndOfFile", "RecordLengthLimitExceeded"].contains(&stopped),
            "{what}"
        );
        let channels = python_channels(&cut);
        assert_eq!(channels, rust_channels(&log), "{what}");
        assert!(channels["/eval/return"].0 >= 2, "{what}");
    }

    // The concurrent run's log as a crash that lost the page cache, or a copy
    // taken before its checkpoint, leaves it: only the iteration-0 evaluation.
    // Resuming it from the checkpoint would leave a gap; it must start again.
    let behind = &logs(&out)[1];
    let bytes = std::fs::read(behind).unwrap();
    let len = (1..=bytes.len())
        .rev()
        .find(|&n| {
            let r = RunLogReader::parse(behind, &bytes[..n]).unwrap();
            r.eval_return.iter().all(|m| m.iteration == 0)
        })
        .unwrap();
    std::fs::write(behind, &bytes[..len]).unwrap();
    assert_eq!(
        RunLogReader::parse(behind, &bytes[..len])
            .unwrap()
            .eval_return
            .len(),
        1,
        "the cut log holds the evaluation at iteration 0 only"
    );

    let o = Command::new(batchrl_path())
        .args(run_args(&spec, &out, &cache))
        .output()
        .unwrap();
    assert!(o.status.success(), "resume:\n{}", text(&o.stderr));

    for (expected, resumed) in logs(&reference).iter().zip(logs(&out)) {
        let a = mcap_check(&python, "finished", expected);
        let b = mcap_check(&python, "finished", &resumed);
        let what = format!("{} vs {}", expected.display(), resumed.display());
        // Per channel: counts, sequences 0..n and payloads equal.
        assert_eq!(a["channels"], b["channels"], "{what}");
        assert_eq!(a["message_count"], b["message_count"], "{what}");
        assert_eq!(a["metadata"], b["metadata"], "{what}");
        assert_eq!(python_channels(&b), rust_channels(&resumed), "{what}");
    }
    let err = text(&o.stderr);
    assert!(
        err.contains(&format!(
            "{}: holds no evaluation at iteration",
            behind.display()
        )) && err.contains("running it again from the start"),
        "the run behind its checkpoint is restarted, saying so:\n{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
