//! Output files a user names (`env rollout --out`, `batch export --npz`)
//! onto what is not a plain new path: a device node stays a device and is
//! written through, a symlink stays a link and its target gets the data, a
//! full device fails with exit 1 naming the path, a directory is refused
//! with exit 2 (README "The command line").
//!
//! Devices are first a private node of the same device (made with mknod)
//! so that a regression fails there before it could replace the system's
//! `/dev/null`; then the real `/dev/null` and `/dev/full`.

use std::os::unix::fs::{FileTypeExt, symlink};
use std::path::{Path, PathBuf};
use std::process::Output;

use e2e::{arg, batchrl, temp_dir};

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn is_char_device(path: &Path) -> bool {
    std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_char_device())
}

/// A character device node `name` in `dir` for `major:minor`, if this
/// process may make and open one (root, and a file system without nodev).
fn private_node(dir: &Path, name: &str, device: &str) -> Option<PathBuf> {
    let path = dir.join(name);
    let (major, minor) = device.split_once(':').unwrap();
    let made = std::process::Command::new("mknod")
        .arg(&path)
        .args(["c", major, minor])
        .status()
        .is_ok_and(|s| s.success());
    (made && std::fs::OpenOptions::new().write(true).open(&path).is_ok()).then_some(path)
}

/// `/dev/null` and `/dev/full`: private nodes where possible, then the real ones.
fn devices(dir: &Path) -> (Vec<PathBuf>, Vec<PathBuf>) {
    let mut null: Vec<PathBuf> = private_node(dir, "null", "1:3").into_iter().collect();
    let mut full: Vec<PathBuf> = private_node(dir, "full", "1:7").into_iter().collect();
    null.push("/dev/null".into());
    full.push("/dev/full".into());
    (null, full)
}

/// Checks every case for one command; `write(out)` runs it onto `out`,
/// `plain` is the same output written to a new regular file.
fn check_outputs(dir: &Path, what: &str, ext: &str, write: &dyn Fn(&Path) -> Output) {
    let plain = dir.join(format!("plain.{ext}"));
    let o = write(&plain);
    assert!(
        o.status.success(),
        "{what} onto a new file: {}",
        text(&o.stderr)
    );
    let expected = std::fs::read(&plain).unwrap();
    assert!(!expected.is_empty());

    let (null, full) = devices(dir);
    for node in &null {
        let o = write(node);
        assert!(
            o.status.success(),
            "{what} onto {}: {}",
            node.display(),
            text(&o.stderr)
        );
        assert!(
            is_char_device(node),
            "{what} replaced {} with a regular file",
            node.display()
        );
    }

    // A symlink (relative, into another directory) onto an existing file.
    let real = dir.join("real");
    std::fs::create_dir_all(&real).unwrap();
    let target = real.join(format!("target.{ext}"));
    std::fs::write(&target, b"old").unwrap();
    let link = dir.join(format!("link.{ext}"));
    symlink(Path::new("real").join(format!("target.{ext}")), &link).unwrap();
    let o = write(&link);
    assert!(
        o.status.success(),
        "{what} onto a symlink: {}",
        text(&o.stderr)
    );
    assert!(
        std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink(),
        "{what} replaced the symlink"
    );
    assert_eq!(
        std::fs::read(&target).unwrap(),
        expected,
        "{what}: the target"
    );
    let left: Vec<String> = std::fs::read_dir(&real)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        left,
        [format!("target.{ext}")],
        "{what}: no temporary file left"
    );

    for node in &full {
        let o = write(node);
        let err = text(&o.stderr);
        assert_eq!(
            o.status.code(),
            Some(1),
            "{what} onto {}: {err}",
            node.display()
        );
        assert!(
            err.contains(arg(node)) && err.to_lowercase().contains("no space left on device"),
            "{what} onto {}: {err}",
            node.display()
        );
        assert_eq!(err.trim().lines().count(), 1, "one message: {err}");
        assert!(is_char_device(node), "{what} replaced {}", node.display());
    }

    let o = write(&real);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{what} onto a directory: {err}");
    assert!(
        err.contains(arg(&real)) && err.contains("directory"),
        "{err}"
    );
    assert!(real.is_dir());
}

#[test]
fn env_rollout_writes_through_devices_and_symlinks() {
    let dir = temp_dir("rollout-outputs");
    check_outputs(&dir, "env rollout", "csv", &|out| {
        batchrl(&[
            "env",
            "rollout",
            "--env",
            "Pendulum-v0",
            "--seed",
            "3",
            "--steps",
            "40",
            "--out",
            arg(out),
        ])
    });
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn batch_export_writes_through_devices_and_symlinks() {
    let dir = temp_dir("export-outputs");
    let cache = dir.join("cache");
    let o = e2e::smoke_batches("smoke.toml", &cache);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let listing = text(&o.stdout);
    let batch = listing
        .lines()
        .find(|l| l.starts_with("batch/Pendulum-v0/random/seed0 "))
        .and_then(|l| l.split_once(' '))
        .map(|(_, p)| PathBuf::from(p.trim()))
        .unwrap_or_else(|| panic!("no Pendulum batch in:\n{listing}"));
    check_outputs(&dir, "batch export", "npz", &|out| {
        batchrl(&["batch", "export", arg(&batch), "--npz", arg(out)])
    });
    let _ = std::fs::remove_dir_all(&dir);
}
