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
