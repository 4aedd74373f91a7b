//! Cell locks as leases, as users and a hostile file system meet them: a
//! holder stopped (SIGSTOP) past the lock timeout is taken over by another
//! process and, woken, leaves the results alone; empty, unparsable, foreign
//! and dead-node locks are taken over once stale; a lock or a dir that
//! cannot be created fails with a message instead of a silent wait. Every
//! process runs under a time limit, so a regression fails instead of hanging.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant, SystemTime};

use e2e::{
    arg, assert_ok, assert_same_logs, batchrl, batchrl_path, files_with_ext, finished_log,
    send_signal, spec_path, temp_dir, text, wait_for,
};

/// Starts `batchrl` with `args`, its stderr into `stderr`.
fn spawn(args: &[String], stderr: &Path) -> Child {
    Command::new(batchrl_path())
        .args(args)
        .stdout(Stdio::null())
        .stderr(File::create(stderr).unwrap())
        .spawn()
        .unwrap()
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

/// A process that is resumed (SIGCONT) and killed when dropped, so that a
/// failing test leaves no stopped process behind.
struct Reaped(Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = Command::new("kill")
                .args(["-s", "CONT", &self.0.id().to_string()])
                .status();
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// Bytes and modification time of each file.
fn snapshot(files: &[PathBuf]) -> Vec<(PathBuf, SystemTime, Vec<u8>)> {
    files
        .iter()
        .map(|f| {
            let modified = std::fs::metadata(f).unwrap().modified().unwrap();
            (f.clone(), modified, std::fs::read(f).unwrap())
        })
        .collect()
}

#[test]
fn a_holder_stopped_past_the_timeout_is_taken_over_and_woken_leaves_the_results_alone() {
    let dir = temp_dir("stopped-holder");
    let cache = dir.join("cache");
    let spec = spec_path("resume.toml");
    let args = |out: &Path, jobs: &str| -> Vec<String> {
        [
            "run",
            arg(&spec),
            "--out",
            arg(out),
            "--cache",
            arg(&cache),
            "--jobs",
            jobs,
            "--lock-timeout",
            "2",
        ]
        .map(String::from)
        .to_vec()
    };

    // Uninterrupted (this also fills the shared batch cache).
    let reference = dir.join("reference");
    let o = Command::new(batchrl_path())
        .args(args(&reference, "2"))
        .output()
        .unwrap();
    assert_ok(&o, "uninterrupted run");

    // A runs one cell; once it has checkpointed, it is stopped.
    let out = dir.join("shared");
    let a_err = dir.join("a.stderr");
    let mut a = Reaped(spawn(&args(&out, "1"), &a_err));
    let pid = a.0.id().to_string();
    let deadline = Instant::now() + Duration::from_secs(120);
    while files_with_ext(&out.join("checkpoints"), "ckpt").is_empty() {
        if let Some(status) = a.0.try_wait().unwrap() {
            panic!("A ended ({status}) before a checkpoint:\n{}", read(&a_err));
        }
        assert!(Instant::now() < deadline, "no checkpoint after 120 s");
        std::thread::sleep(Duration::from_millis(20));
    }
    send_signal(a.0.id(), "STOP");
    let held: Vec<PathBuf> = files_with_ext(&out.join("cells"), "lock")
        .into_iter()
        .filter(|l| read(l).split_whitespace().nth(1) == Some(pid.as_str()))
        .collect();
    assert_eq!(held.len(), 1, "A holds one run cell's lock: {held:?}");
    let stem = held[0].file_stem().unwrap().to_string_lossy().into_owned();
    let id = stem.replace("__", "/");

    // B, sharing only the results dir, takes A's cell over once its lock
    // is 2 s old, and finishes the sweep.
    let b_err = dir.join("b.stderr");
    let mut b = spawn(&args(&out, "2"), &b_err);
    let status = wait_for(&mut b, Duration::from_secs(300), &b_err);
    assert!(status.success(), "B: {status}\n{}", read(&b_err));
    let took = format!(
        "batchrl: taking over {id} (locked by {}:{pid}, refreshed ",
        hostname()
    );
    assert!(
        read(&b_err).contains(&took),
        "{took:?} in:\n{}",
        read(&b_err)
    );
    assert!(out.join(format!("cells/{stem}.done")).is_file());
    let mut results = files_with_ext(&out.join("runs"), "mcap");
    results.extend(files_with_ext(&out.join("cells"), "done"));
    assert_eq!(results.len(), 4, "{results:?}");
    let before = snapshot(&results);

    // A, woken, finds its lease gone: it stops that cell without a done
    // marker and without touching B's log, and ends with the sweep done.
    send_signal(a.0.id(), "CONT");
    let status = wait_for(&mut a.0, Duration::from_secs(120), &a_err);
    let a_text = read(&a_err);
    assert!(status.success(), "A: {status}\n{a_text}");
    assert!(
        a_text.contains(&format!("batchrl: lost the lock of {id} (")),
        "A says it lost {id}:\n{a_text}"
    );
    assert!(
        before == snapshot(&results),
        "the woken holder changed a log or a done marker:\nA:\n{a_text}"
    );
    assert_same_logs(&reference, &out);
    assert_eq!(files_with_ext(&out, "lock"), Vec::<PathBuf>::new());
    let _ = std::fs::remove_dir_all(&dir);
}

fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .unwrap()
        .trim()
        .to_string()
}

/// The lock of `locks.toml`'s run cell of `seed`.
fn run_lock(out: &Path, seed: u64) -> PathBuf {
    out.join("cells")
        .join(format!("run__Pendulum-v0__random__BC__seed{seed}.lock"))
}

#[test]
fn empty_unparsable_foreign_and_dead_node_locks_are_taken_over_once_stale() {
    let dir = temp_dir("bad-locks");
    let (out, cache) = (dir.join("out"), dir.join("cache"));
    let spec = spec_path("locks.toml");
    // The batches first, so that the run reaches the locks at once.
    let o = batchrl(&["batch", arg(&spec), "--cache", arg(&cache)]);
    assert_ok(&o, "batch");

    // A live process of this host that is no batchrl, and a node that died.
    let sleeper = Reaped(Command::new("sleep").arg("600").spawn().unwrap());
    let host = hostname();
    let locks = [
        String::new(),
        "\u{1}garbage ### not a lock\n".to_string(),
        format!("{host} {}\n", sleeper.0.id()),
        "a-node-that-died 4242 18c2a0f3b5e9d1a7-0\n".to_string(),
    ];
    std::fs::create_dir_all(out.join("cells")).unwrap();
    for (seed, text) in locks.iter().enumerate() {
        std::fs::write(run_lock(&out, seed as u64), text).unwrap();
    }
    let plan = |timeout: &str| {
        let o = batchrl(&[
            "plan",
            arg(&spec),
            "--out",
            arg(&out),
            "--cache",
            arg(&cache),
            "--lock-timeout",
            timeout,
        ]);
        assert_ok(&o, "plan");
        text(&o.stdout)
    };
    // Fresh, each lock is someone's; stale by a short timeout, none is.
    let fresh = plan("600");
    assert_eq!(fresh.matches(" running ").count(), 4, "{fresh}");
    std::thread::sleep(Duration::from_millis(1100));
    let stale = plan("1");
    assert_eq!(stale.matches(" pending ").count(), 4, "{stale}");

    let started = Instant::now();
    let err_file = dir.join("run.stderr");
    let mut run = spawn(
        &[
            "run",
            arg(&spec),
            "--out",
            arg(&out),
            "--cache",
            arg(&cache),
            "--jobs",
            "2",
            "--lock-timeout",
            "5",
        ]
        .map(String::from),
        &err_file,
    );
    let status = wait_for(&mut run, Duration::from_secs(240), &err_file);
    let err = read(&err_file);
    assert!(status.success(), "{status}\n{err}");
    // It waited, saying on whom, and took every lock over after the timeout.
    assert!(started.elapsed() >= Duration::from_secs(3), "{err}");
    for (seed, who) in [
        "locked by an empty lock file, modified ".to_string(),
        "locked by an unparsable lock file, modified ".to_string(),
        format!("locked by {host}:{}, refreshed ", sleeper.0.id()),
        "locked by a-node-that-died:4242, refreshed ".to_string(),
    ]
    .iter()
    .enumerate()
    {
        let id = format!("run/Pendulum-v0/random/BC/seed{seed}");
        for line in [
            format!("batchrl: waiting for {id} ({who}"),
            format!("batchrl: taking over {id} ({who}"),
        ] {
            assert!(err.contains(&line), "{line:?} in:\n{err}");
        }
        // Said once in the 5 s it waited: every 30 s, not at every poll.
        let said = err.matches(&format!("batchrl: waiting for {id} (")).count();
        assert_eq!(said, 1, "{err}");
        let log = out.join(format!("runs/Pendulum-v0/random/BC/seed{seed}.mcap"));
        assert_eq!(finished_log(&log).eval_return.len(), 3);
        assert!(!run_lock(&out, seed as u64).exists());
    }
    assert!(err.contains("taken over if unrefreshed for 5 s"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs `args` under a time limit: its exit status and stderr.
fn run_limited(args: &[String], dir: &Path, name: &str) -> (ExitStatus, String) {
    let err_file = dir.join(format!("{name}.stderr"));
    let mut child = spawn(args, &err_file);
    let status = wait_for(&mut child, Duration::from_secs(180), &err_file);
    (status, read(&err_file))
}

#[test]
fn a_lock_or_a_dir_that_cannot_be_created_fails_with_a_message_naming_it() {
    let dir = temp_dir("uncreatable");
    let cache = dir.join("cache");
    let run_args = |spec: &Path, out: &Path, cache: &Path| -> Vec<String> {
        [
            "run",
            arg(spec),
            "--out",
            arg(out),
            "--cache",
            arg(cache),
            "--lock-timeout",
            "600",
        ]
        .map(String::from)
        .to_vec()
    };

    // An agent label so long that its cells' lock names would be too long
    // for the file system is refused by the spec, before any lock (a lock
    // that cannot be created for another reason fails its cell, as below and
    // in `lease`'s unit tests).
    let label = format!("BC_{}", "x".repeat(250));
    let spec = dir.join("long.toml");
    let base = std::fs::read_to_string(spec_path("locks.toml")).unwrap();
    std::fs::write(
        &spec,
        base.replace("seeds = [0, 1, 2, 3]", "seeds = [0]").replace(
            "name = \"BC\"",
            &format!("name = \"{label}\"\nalgo = \"BC\"\n\n[[agents]]\nname = \"BC\""),
        ),
    )
    .unwrap();
    let out = dir.join("long");
    let (status, err) = run_limited(&run_args(&spec, &out, &cache), &dir, "long");
    assert_eq!(status.code(), Some(2), "{err}");
    assert!(
        err.contains("253 characters") && err.contains("at most 100"),
        "{err}"
    );
    assert!(!out.join("cells").exists(), "nothing was started");

    // A results dir whose `cells` is a regular file, a cache under a regular file.
    let out = dir.join("cells-is-a-file");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("cells"), "not a dir").unwrap();
    let (status, err) = run_limited(
        &run_args(&spec_path("locks.toml"), &out, &cache),
        &dir,
        "cells-file",
    );
    assert_eq!(status.code(), Some(2), "{err}");
    assert!(
        err.contains(&out.join("cells").display().to_string()),
        "{err}"
    );

    let file = dir.join("a-file");
    std::fs::write(&file, "not a dir").unwrap();
    let bad_cache = file.join("cache");
    let (status, err) = run_limited(
        &run_args(&spec_path("locks.toml"), &dir.join("out"), &bad_cache),
        &dir,
        "cache-file",
    );
    assert_eq!(status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!(
            "batch cache {}",
            bad_cache.join("locks").display()
        )),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
