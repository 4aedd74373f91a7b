//! Helpers of the end-to-end tests in `tests/tests/`: they drive the built
//! `batchrl` binary as a user would.

use std::path::PathBuf;
use std::process::{Command, Output};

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
