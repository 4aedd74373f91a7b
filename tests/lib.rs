//! Helpers of the end-to-end tests in `tests/tests/`: they drive the built
//! `batchrl` binary as a user would.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use eval::{RunLogReader, RunRecord};

/// The `batchrl` binary of the profile these tests were built with
/// (`target/<profile>/batchrl`, next to this test's `deps/` directory).
pub fn batchrl_path() -> PathBuf {
    let exe = std::env::current_exe().expect("the test executable's path");
    let profile_dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("test executables live in target/<profile>/deps");
    let bin = profile_dir.join("batchrl");
    assert!(
        bin.is_file(),
        "{} is missing: build it first with `cargo build --release -p runner` (`make test` does)",
        bin.display()
    );
    bin
}

/// Runs `batchrl` with `args` and returns its output.
pub fn batchrl(args: &[&str]) -> Output {
    Command::new(batchrl_path())
        .args(args)
        .output()
        .expect("batchrl runs")
}

/// A fresh temporary directory for one test.
pub fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("batchrl-e2e-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("a temp dir");
    dir
}

/// A spec fixture of `tests/specs/`.
pub fn spec_path(name: &str) -> PathBuf {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("specs")
        .join(name);
    assert!(path.is_file(), "{} is missing", path.display());
    path
}

/// A path as an argument.
pub fn arg(path: &std::path::Path) -> &str {
    path.to_str().expect("a UTF-8 path")
}

/// `batchrl batch tests/specs/SPEC --scale smoke --cache CACHE`: a fixture's
/// batches, one line per batch cell (its id and file).
pub fn smoke_batches(spec: &str, cache: &Path) -> Output {
    batchrl(&[
        "batch",
        arg(&spec_path(spec)),
        "--scale",
        "smoke",
        "--cache",
        arg(cache),
    ])
}

/// The Python interpreter of the tests' pinned packages (tests/requirements.txt):
/// `$BATCHRL_PYTHON`, which `make test` sets to the `.venv/` it installs.
///
/// # Panics
/// When the variable is unset: a test that needs Python fails, saying how
/// to run it, rather than passing without having run.
pub fn python() -> PathBuf {
    match std::env::var_os("BATCHRL_PYTHON") {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => panic!(
            "BATCHRL_PYTHON is not set: this test runs the Python packages pinned in \
             tests/requirements.txt. Run `make test` (it installs them into .venv/ and sets \
             BATCHRL_PYTHON), or set BATCHRL_PYTHON=$PWD/.venv/bin/python after \
             `scripts/setup-python.sh`."
        ),
    }
}

/// A script of `tests/python/`.
pub fn python_script(name: &str) -> PathBuf {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("python")
        .join(name);
    assert!(path.is_file(), "{} is missing", path.display());
    path
}

/// Bytes as text, for messages.
pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Panics with the process's output unless it succeeded.
pub fn assert_ok(o: &Output, what: &str) {
    assert!(
        o.status.success(),
        "{what}: {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        text(&o.stdout),
        text(&o.stderr)
    );
}

/// Panics unless `o` refused bad input: exit 2, one line on stderr that
/// holds every one of `needles`, no panic. Returns the message.
pub fn assert_refused(o: &Output, what: &str, needles: &[&str]) -> String {
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{what}: {err}");
    assert_eq!(err.trim().lines().count(), 1, "{what}: one message: {err}");
    assert!(!err.contains("panicked"), "{what}: {err}");
    for needle in needles {
        assert!(err.contains(needle), "{what}: no '{needle}' in: {err}");
    }
    err
}

/// Panics if the batch cache `cache` holds a batch: bad input writes none.
pub fn assert_no_batches(cache: &Path) {
    let written = files_with_ext(cache, "bin");
    assert!(written.is_empty(), "a batch from bad input: {written:?}");
}

/// Writes `<dir>/<name>.toml`, a small BCQ spec over the dataset `batches`
/// (TOML entries) with `seeds` seeds, evaluating every `every` of
/// `2 · every` iterations, runs it into `<dir>/out` (cache `<dir>/cache`)
/// and returns that results dir.
pub fn run_dataset_spec(
    dir: &Path,
    name: &str,
    batches: &[String],
    seeds: u64,
    every: u64,
) -> PathBuf {
    let spec = dir.join(format!("{name}.toml"));
    let seeds: Vec<String> = (0..seeds).map(|s| s.to_string()).collect();
    std::fs::write(
        &spec,
        format!(
            r#"name = "{name}"
batches = [{}]
seeds = [{}]
iterations = {}

[[agents]]
name = "BCQ"
config = {{ vae_hidden = 32, batch_size = 32 }}

[eval]
every = {every}
value_every = {every}
loss_every = {every}
episodes = 2
mc_samples = 4
value_samples = 8
"#,
            batches.join(", "),
            seeds.join(", "),
            2 * every
        ),
    )
    .unwrap();
    let out = dir.join("out");
    let cache = dir.join("cache");
    let o = batchrl(&[
        "run",
        arg(&spec),
        "--out",
        arg(&out),
        "--cache",
        arg(&cache),
        "--jobs",
        "2",
    ]);
    assert_ok(&o, &format!("run {}", spec.display()));
    out
}

/// Reads a finished run log.
pub fn finished_log(path: &Path) -> RunRecord {
    let r = RunLogReader::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(r.finished, "{} is not finished", path.display());
    r
}

/// Files (recursively) under `dir` with the given extension.
pub fn files_with_ext(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return found;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            found.extend(files_with_ext(&p, ext));
        } else if p.extension().is_some_and(|x| x == ext) {
            found.push(p);
        }
    }
    found.sort();
    found
}

/// Messages of a log as (topic, sequence, payload), without their log times.
pub fn payloads(r: &RunRecord) -> Vec<(String, u32, String)> {
    r.raw
        .iter()
        .map(|(topic, seq, _, data)| (topic.clone(), *seq, text(data)))
        .collect()
}

/// Every payload and the metadata of `a` and `b` are identical.
pub fn assert_same_metrics(a: &RunRecord, b: &RunRecord) {
    let what = format!("{} vs {}", a.path.display(), b.path.display());
    assert_eq!(a.meta, b.meta, "{what}: metadata");
    // Debug prints every f64 exactly (and NaN as NaN).
    let dbg = |r: &RunRecord| {
        [
            format!("{:?}", r.eval_return),
            format!("{:?}", r.value_estimate),
            format!("{:?}", r.true_value),
            format!("{:?}", r.train_loss),
            format!("{:?}", r.batch_info),
            format!("{:?}", r.behavioral_return),
        ]
    };
    for (x, y) in dbg(a).iter().zip(dbg(b).iter()) {
        assert_eq!(x, y, "{what}");
    }
    let (pa, pb) = (payloads(a), payloads(b));
    assert_eq!(pa.len(), pb.len(), "{what}: message counts");
    for (x, y) in pa.iter().zip(&pb) {
        assert_eq!(x, y, "{what}");
    }
}

/// Every run log under `reference/runs` has a twin under `other/runs` with
/// the same payloads and metadata, and `other` has no other log.
pub fn assert_same_logs(reference: &Path, other: &Path) {
    let logs = files_with_ext(&reference.join("runs"), "mcap");
    assert!(!logs.is_empty(), "no logs under {}", reference.display());
    let twins: Vec<PathBuf> = logs
        .iter()
        .map(|l| other.join(l.strip_prefix(reference).expect("under reference")))
        .collect();
    assert_eq!(files_with_ext(&other.join("runs"), "mcap"), twins);
    for (a, b) in logs.iter().zip(&twins) {
        assert_same_metrics(&finished_log(a), &finished_log(b));
    }
}

/// Waits up to `limit` for `child` to exit, then kills it and panics with
/// what it wrote to `stderr_file`: a test of something that must not hang
/// fails instead of hanging.
pub fn wait_for(
    child: &mut std::process::Child,
    limit: std::time::Duration,
    stderr_file: &Path,
) -> std::process::ExitStatus {
    let deadline = std::time::Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().expect("waiting for batchrl") {
            return status;
        }
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "batchrl did not exit within {limit:?}; its stderr:\n{}",
                std::fs::read_to_string(stderr_file).unwrap_or_default()
            );
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// Sends `signal` (a name such as `TERM`) to process `pid` with kill(1).
pub fn send_signal(pid: u32, signal: &str) {
    let status = Command::new("kill")
        .args(["-s", signal, &pid.to_string()])
        .status()
        .expect("kill(1) runs");
    assert!(status.success(), "kill -s {signal} {pid}: {status}");
}
