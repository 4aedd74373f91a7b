//! `batchrl batch SPEC`, `batch info` and `batch export` as a user runs them.

use std::path::PathBuf;

use e2e::{arg, batchrl, spec_path, temp_dir};

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

#[test]
fn batch_generates_describes_and_exports_a_specs_batches() {
    let dir = temp_dir("batch-cmd");
    let cache = dir.join("cache");
    let spec = spec_path("smoke.toml");
    let args = [
        "batch",
        arg(&spec),
        "--scale",
        "smoke",
        "--cache",
        arg(&cache),
    ];
    let o = batchrl(&args);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let listing = text(&o.stdout);
    // One line per batch cell: its id and the file.
    let mut batches: Vec<(String, PathBuf)> = listing
        .lines()
        .map(|l| {
            let (id, path) = l.split_once(' ').expect("id and path");
            (id.to_string(), PathBuf::from(path.trim()))
        })
        .collect();
    batches.sort();
    let ids: Vec<&str> = batches.iter().map(|(id, _)| id.as_str()).collect();
    assert_eq!(
        ids,
        [
            "batch/Pendulum-v0/random/seed0",
            "batch/Pendulum-v0/random/seed1",
            "batch/Reacher-v1/random/seed0",
            "batch/Reacher-v1/random/seed1",
        ],
        "{listing}"
    );
    for (id, path) in &batches {
        assert!(path.starts_with(&cache), "{id}: {}", path.display());
        assert!(path.is_file(), "{id}: {}", path.display());
    }
    let distinct: std::collections::BTreeSet<_> = batches.iter().map(|(_, p)| p).collect();
    assert_eq!(distinct.len(), 4, "one file per batch");

    // Again: the same files, reused.
    let modified = |p: &PathBuf| std::fs::metadata(p).unwrap().modified().unwrap();
    let before: Vec<_> = batches.iter().map(|(_, p)| modified(p)).collect();
    let o = batchrl(&args);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert_eq!(text(&o.stdout), listing);
    let after: Vec<_> = batches.iter().map(|(_, p)| modified(p)).collect();
    assert_eq!(before, after, "the cached batches are reused");

    // info on one batch.
    let (_, file) = &batches[2];
    let o = batchrl(&["batch", "info", arg(file)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let info = text(&o.stdout);
    for (key, value) in [
        ("env", "Reacher-v1"),
        ("kind", "random"),
        ("transitions", "300"),
    ] {
        let line = info
            .lines()
            .find(|l| l.split_whitespace().next() == Some(key))
            .unwrap_or_else(|| panic!("no {key} in:\n{info}"));
        assert!(line.ends_with(value), "{line}");
    }
    assert!(info.contains("obs 11, action 2"), "{info}");

    // export as npz: a zip archive of .npy arrays, one per field.
    let npz = dir.join("export").join("reacher.npz");
    std::fs::create_dir_all(npz.parent().unwrap()).unwrap();
    let o = batchrl(&["batch", "export", arg(file), "--npz", arg(&npz)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(text(&o.stderr).contains("300 transitions"));
    let bytes = std::fs::read(&npz).unwrap();
    assert!(bytes.starts_with(b"PK\x03\x04"), "a zip archive");
    for array in ["obs", "action", "reward", "next_obs", "not_done", "state"] {
        let entry = format!("{array}.npy");
        assert!(
            bytes.windows(entry.len()).any(|w| w == entry.as_bytes()),
            "{entry} in the archive"
        );
    }
    // 300 × 11 f32 observations alone take 13 kB.
    assert!(bytes.len() > 300 * 11 * 4, "{} bytes", bytes.len());

    // Errors: not a batch file, no spec.
    let junk = dir.join("junk.bin");
    std::fs::write(&junk, b"junk").unwrap();
    for args in [
        vec!["batch", "info", arg(&junk)],
        vec![
            "batch",
            "export",
            arg(&junk),
            "--npz",
            arg(&dir.join("x.npz")),
        ],
        vec!["batch"],
    ] {
        let o = batchrl(&args);
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.lines().count() <= 3 && !err.contains("panicked"),
            "{err}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
