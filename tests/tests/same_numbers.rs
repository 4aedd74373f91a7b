//! The same numbers on every CPU, end to end: the smoke sweep of
//! `specs/smoke.toml`, run by the binary once per kernel path this CPU has
//! (`BATCHRL_KERNELS`), writes MCAP logs whose every payload is identical
//! across the paths and hashes to the fingerprint committed in
//! `fingerprints/smoke.txt`. A path this CPU lacks is refused (exit 2).
//! `BATCHRL_KERNELS` narrows the test to the path it names.
//!
//! After a change meant to change the numbers:
//! `BATCHRL_BLESS=1 cargo test --release -p e2e --test same_numbers`.

use std::path::{Path, PathBuf};
use std::process::Command;

use e2e::{arg, batchrl_path, spec_path, temp_dir};
use eval::RunLogReader;
use sha2::{Digest, Sha256};

const PATHS: [&str; 3] = ["avx512", "avx2", "portable"];

fn fingerprint_file() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fingerprints/smoke.txt")
}

/// Every `.mcap` file under `dir`, sorted.
fn logs(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "mcap") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// Runs the smoke sweep on `path`; the sha256 of every log's payloads (its
/// path under `runs/`, then each message's topic, sequence and JSON, not
/// its log time), in order.
fn sweep_fingerprint(path: &str, dir: &Path) -> String {
    let out = dir.join(path);
    let cache = dir.join(format!("{path}-cache"));
    let o = Command::new(batchrl_path())
        .args([
            "run",
            arg(&spec_path("smoke.toml")),
            "--scale",
            "smoke",
            "--out",
            arg(&out),
            "--cache",
            arg(&cache),
        ])
        .env("BATCHRL_KERNELS", path)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{path}: {:?}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    let logs = logs(&out.join("runs"));
    assert_eq!(logs.len(), 12, "{path}: every run cell's log");
    let mut h = Sha256::new();
    for log in logs {
        let r = RunLogReader::open(&log).unwrap();
        assert!(r.finished, "{}", log.display());
        let meta = r.meta.as_ref().expect("run metadata");
        assert_eq!(
            meta.extra.get("kernel_path").map(String::as_str),
            Some(path)
        );
        h.update(log.strip_prefix(&out).unwrap().to_string_lossy().as_bytes());
        for (topic, seq, _, data) in &r.raw {
            h.update(topic.as_bytes());
            h.update(seq.to_le_bytes());
            h.update(data);
        }
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// Whether this CPU runs `path` (the binary refuses the others).
fn available(path: &str, dir: &Path) -> bool {
    let o = Command::new(batchrl_path())
        .args(["env", "list"])
        .env("BATCHRL_KERNELS", path)
        .current_dir(dir)
        .output()
        .unwrap();
    match o.status.code() {
        Some(0) => true,
        Some(2) => {
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(
                err.contains("BATCHRL_KERNELS") && err.contains("cannot run"),
                "{err}"
            );
            false
        }
        c => panic!("env list with {path}: {c:?}"),
    }
}

#[test]
fn the_smoke_sweep_gives_the_committed_payloads_on_every_kernel_path() {
    let dir = temp_dir("same-numbers");
    let paths: Vec<&str> = match std::env::var("BATCHRL_KERNELS") {
        // A pinned path alone (e.g. on an emulated CPU).
        Ok(v) if !v.trim().is_empty() => {
            let p = PATHS
                .into_iter()
                .find(|&p| p == v.trim())
                .expect("a path's name");
            assert!(available(p, &dir), "this CPU cannot run {p}");
            vec![p]
        }
        _ => {
            let paths: Vec<&str> = PATHS.into_iter().filter(|p| available(p, &dir)).collect();
            assert!(paths.contains(&"portable"));
            paths
        }
    };
    let prints: Vec<(&str, String)> = paths
        .iter()
        .map(|&p| (p, sweep_fingerprint(p, &dir)))
        .collect();
    for (p, h) in &prints {
        assert_eq!(h, &prints[0].1, "{p} differs from {}", prints[0].0);
    }
    let got = &prints[0].1;
    if std::env::var_os("BATCHRL_BLESS").is_some() {
        std::fs::create_dir_all(fingerprint_file().parent().unwrap()).unwrap();
        std::fs::write(
            fingerprint_file(),
            format!(
                "# sha256 of the smoke sweep's MCAP payloads (tests/tests/same_numbers.rs)\n{got}\n"
            ),
        )
        .unwrap();
    } else {
        let text = std::fs::read_to_string(fingerprint_file()).unwrap();
        let want = text.lines().find(|l| !l.starts_with('#')).unwrap_or("");
        assert_eq!(
            got,
            want.trim(),
            "the smoke sweep's numbers differ from the committed fingerprint (paths {paths:?})"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_unknown_kernel_path_is_refused_with_exit_2() {
    let o = Command::new(batchrl_path())
        .args(["env", "list"])
        .env("BATCHRL_KERNELS", "sse9")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("\"sse9\"") && err.contains("portable"),
        "{err}"
    );
}
