//! Stopping under a scheduler: SIGTERM (scancel, preemption, a time limit)
//! and SIGHUP (a closed terminal) stop `batchrl run` as Ctrl-C does: the
//! running cells checkpoint and close their logs, the process exits 1 within
//! seconds, and running the same command again resumes to the numbers of an
//! uninterrupted run.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use e2e::{
    arg, assert_ok, assert_same_logs, batchrl_path, files_with_ext, send_signal, spec_path,
    temp_dir, wait_for,
};
use eval::RunLogReader;

#[test]
fn sigterm_and_sighup_stop_a_sweep_cleanly_and_a_rerun_resumes_it() {
    let dir = temp_dir("signals");
    let cache = dir.join("cache");
    let spec = spec_path("resume.toml");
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
    let reference = dir.join("reference");
    let o = Command::new(batchrl_path())
        .args(args(&reference))
        .output()
        .unwrap();
    assert_ok(&o, "uninterrupted run");
    let rel = |batch: &str| PathBuf::from("Pendulum-v0").join(batch).join("BCQ");

    for signal in ["TERM", "HUP"] {
        let out = dir.join(signal);
        let err_file = dir.join(format!("{signal}.stderr"));
        let mut child = Command::new(batchrl_path())
            .args(args(&out))
            .stdout(Stdio::null())
            .stderr(File::create(&err_file).unwrap())
            .spawn()
            .unwrap();
        // Both runs under way: each has written a checkpoint.
        let ckpts: Vec<PathBuf> = ["random", "concurrent"]
            .iter()
            .map(|b| out.join("checkpoints").join(rel(b)).join("seed0.ckpt"))
            .collect();
        let deadline = Instant::now() + Duration::from_secs(120);
        while !ckpts.iter().all(|c| c.is_file()) {
            if let Some(status) = child.try_wait().unwrap() {
                panic!(
                    "SIG{signal}: the run ended ({status}) before both checkpoints:\n{}",
                    std::fs::read_to_string(&err_file).unwrap_or_default()
                );
            }
            assert!(Instant::now() < deadline, "no checkpoints after 120 s");
            std::thread::sleep(Duration::from_millis(20));
        }
        send_signal(child.id(), signal);
        let sent = Instant::now();
        let status = wait_for(&mut child, Duration::from_secs(60), &err_file);
        let took = sent.elapsed();
        let err = std::fs::read_to_string(&err_file).unwrap();
        assert_eq!(status.code(), Some(1), "SIG{signal}: {status}\n{err}");
        assert!(
            took < Duration::from_secs(10),
            "SIG{signal}: {took:?}\n{err}"
        );
        for expected in [
            "batchrl: stopping: running cells checkpoint and close their logs",
            "interrupted (checkpointed)",
            "run the same command again to resume",
        ] {
            assert!(
                err.contains(expected),
                "SIG{signal}: {expected:?} in:\n{err}"
            );
        }
        // Stopped, not finished: no done marker, logs closed but unfinished,
        // locks released.
        assert_eq!(files_with_ext(&out, "done"), Vec::<PathBuf>::new(), "{err}");
        assert_eq!(files_with_ext(&out, "lock"), Vec::<PathBuf>::new(), "{err}");
        for b in ["random", "concurrent"] {
            let log = out.join("runs").join(rel(b)).join("seed0.mcap");
            let r = RunLogReader::open(&log).expect("a stopped run's log is readable");
            assert!(!r.finished, "SIG{signal}: {b} finished before the signal");
        }

        let o = Command::new(batchrl_path())
            .args(args(&out))
            .output()
            .unwrap();
        assert_ok(&o, &format!("the rerun after SIG{signal}"));
        assert_same_logs(&reference, &out);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A behavioural training has no checkpoint, but it must stop within
/// seconds too (Slurm gives 60 s before it kills): it is abandoned, leaving
/// nothing in the cache, and restarts on the next run.
#[test]
fn sigterm_stops_a_behavioural_training_within_seconds() {
    let dir = temp_dir("signals-behavioral");
    let spec = dir.join("long.toml");
    std::fs::write(
        &spec,
        "name = \"long\"\nenvs = [\"Pendulum-v0\"]\nbatches = [\"final\"]\nseeds = [0]\n\
         iterations = 100\n[[agents]]\nname = \"BC\"\n\
         [batch.behavioral]\nsteps = 1_000_000\n",
    )
    .unwrap();
    let cache = dir.join("cache");
    let err_file = dir.join("stderr");
    let mut child = Command::new(batchrl_path())
        .args([
            "run",
            arg(&spec),
            "--out",
            arg(&dir.join("out")),
            "--cache",
            arg(&cache),
        ])
        .stdout(Stdio::null())
        .stderr(File::create(&err_file).unwrap())
        .spawn()
        .unwrap();
    // Training: the recorder's spill file exists.
    let deadline = Instant::now() + Duration::from_secs(60);
    while files_with_ext(&cache, "tmp").is_empty() {
        assert!(child.try_wait().unwrap().is_none(), "ended early");
        assert!(Instant::now() < deadline, "no training after 60 s");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(500));
    send_signal(child.id(), "TERM");
    let sent = Instant::now();
    let status = wait_for(&mut child, Duration::from_secs(60), &err_file);
    let took = sent.elapsed();
    let err = std::fs::read_to_string(&err_file).unwrap();
    assert_eq!(status.code(), Some(1), "{status}\n{err}");
    assert!(took < Duration::from_secs(10), "{took:?}\n{err}");
    assert!(
        err.contains("run the same command again to resume"),
        "{err}"
    );
    for ext in ["tmp", "bin", "policy", "lock"] {
        assert_eq!(
            files_with_ext(&dir, ext),
            Vec::<PathBuf>::new(),
            "{ext}: {err}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
