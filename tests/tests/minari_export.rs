//! `batchrl batch export FILE --minari DIR` read back by the real `minari`
//! (0.5.4, tests/requirements.txt): a small batch of each of our five types,
//! in both backends, opens in `minari.load_dataset` with every array equal
//! to the batch's; a Hopper-v5 dataset of minari's `DataCollector`, imported
//! and exported, gives its arrays back; our own export imports again with
//! its physics state; bad input is refused with exit code 2.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use e2e::{arg, assert_ok, batchrl, python, python_script, temp_dir, text};
use serde_json::Value;

/// `tests/python/<script> ARGS` with `MINARI_DATASETS_PATH=datasets`.
fn py(script: &str, datasets: &Path, args: &[&str]) -> Output {
    let o = Command::new(python())
        .arg(python_script(script))
        .args(args)
        .env("MINARI_DATASETS_PATH", datasets)
        .output()
        .expect("python runs");
    assert_ok(&o, &format!("{script} {}", args.join(" ")));
    o
}

fn check(datasets: &Path, args: &[&str]) -> Value {
    let o = py("minari_export_check.py", datasets, args);
    serde_json::from_slice(&o.stdout).expect("the check prints JSON")
}

fn export(batch: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["batch", "export", arg(batch)];
    args.extend(extra);
    batchrl(&args)
}

/// The batches of tests/specs/export.toml at the smoke scale, by type.
fn batches(cache: &Path) -> Vec<(String, PathBuf)> {
    let o = e2e::smoke_batches("export.toml", cache);
    assert_ok(&o, "batch export.toml");
    text(&o.stdout)
        .lines()
        .map(|l| {
            let (id, path) = l.split_once(' ').expect("id and path");
            let kind = id.split('/').nth(2).expect("batch/env/kind/seed");
            (kind.to_string(), PathBuf::from(path.trim()))
        })
        .collect()
}

#[test]
fn every_batch_type_opens_in_minari_with_its_arrays_in_both_backends() {
    let dir = temp_dir("minari-export");
    let datasets = dir.join("datasets");
    let all = batches(&dir.join("cache"));
    let kinds: Vec<&str> = all.iter().map(|(k, _)| k.as_str()).collect();
    assert_eq!(
        kinds,
        ["final", "concurrent", "imitation", "imperfect", "random"]
    );
    let (mut terminations, mut truncations) = (0, 0);
    for (kind, batch) in &all {
        let npz = dir.join(format!("{kind}.npz"));
        assert_ok(&export(batch, &["--npz", arg(&npz)]), "export --npz");
        for format in ["hdf5", "arrow"] {
            let id = format!("batchrl/hopper-v1/{kind}-{format}-v0");
            let out = datasets.join(&id);
            let o = export(
                batch,
                &["--minari", arg(&out), "--format", format, "--id", &id],
            );
            assert_ok(&o, &format!("export --minari {kind} {format}"));
            let said = text(&o.stderr);
            assert!(said.contains(&id) && said.contains("infos/qpos"), "{said}");
            let c = check(&datasets, &["batch", &id, arg(&npz), "Hopper-v1", "1"]);
            assert_eq!(c["data_format"], format, "{c}");
            assert_eq!(c["physics_state"], true, "{c}");
            // The references are those `batch info` names (the random
            // policy's return and the batch's mean episode return where that
            // is higher), none on a random batch: nothing is made up.
            let info = batchrl(&["batch", "info", arg(batch)]);
            let info = text(&info.stdout);
            let refs = info
                .lines()
                .find_map(|l| l.strip_prefix("reference returns"))
                .unwrap_or_else(|| panic!("{info}"))
                .trim();
            match (c["ref_min_score"].as_f64(), c["ref_max_score"].as_f64()) {
                (Some(lo), Some(hi)) => {
                    assert_eq!(refs, format!("{lo:.3} to {hi:.3}"), "{c}");
                    assert!(info.contains(&format!("mean episode return  {hi:.3}")));
                    assert!(hi > lo && kind != "random", "{c}");
                }
                _ => assert_eq!((refs, c["ref_scores"].as_bool()), ("none", Some(false))),
            }
            assert!(c["algorithm_name"].as_str().unwrap().contains("batchrl"));
            assert!(
                said.contains(&format!("{} transitions", c["steps"])),
                "{said}"
            );
            terminations += c["terminations"].as_u64().unwrap();
            truncations += c["truncations"].as_u64().unwrap();
        }
    }
    // Hopper falls (terminals) and buffers end mid-episode (truncations).
    assert!(
        terminations > 0 && truncations > 0,
        "{terminations} {truncations}"
    );

    // The default id, and our own export imported again: the same
    // transitions and the physics state back, from infos/qpos and infos/qvel.
    let (_, random) = all.iter().find(|(k, _)| k == "random").unwrap();
    let out = dir.join("default");
    let o = export(random, &["--minari", arg(&out)]);
    assert_ok(&o, "export with the default id");
    let meta: Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("data").join("metadata.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(meta["dataset_id"], "batchrl/hopper-v1/random-v0", "{meta}");
    let cache = dir.join("reimport");
    let o = batchrl(&["batch", "import", arg(&out), "--cache", arg(&cache)]);
    assert_ok(&o, "import of our export");
    assert!(
        text(&o.stderr).contains("from infos/qpos"),
        "{}",
        text(&o.stderr)
    );
    let again = PathBuf::from(text(&o.stdout).trim());
    let npz = dir.join("reimported.npz");
    assert_ok(&export(&again, &["--npz", arg(&npz)]), "export --npz");
    // Hopper-v1: time, then 6 qpos and 6 qvel.
    check(
        &datasets,
        &[
            "same",
            arg(&dir.join("random.npz")),
            arg(&npz),
            "1",
            "6",
            "6",
        ],
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A Hopper-v5 HDF5 dataset `id` of minari's DataCollector under
/// `datasets` (`physics`: `qpos` or `none`), imported into `cache`: the batch.
fn collected(datasets: &Path, id: &str, physics: &str, cache: &Path) -> PathBuf {
    let o = py(
        "minari_datasets.py",
        datasets,
        &["make", id, "hdf5", physics],
    );
    let source = PathBuf::from(text(&o.stdout).trim());
    let o = batchrl(&["batch", "import", arg(&source), "--cache", arg(cache)]);
    assert_ok(&o, "batch import");
    PathBuf::from(text(&o.stdout).trim())
}

#[test]
fn a_datacollector_dataset_imported_and_exported_gives_its_arrays_back() {
    let dir = temp_dir("minari-roundtrip");
    let originals = dir.join("originals");
    let cache = dir.join("cache");
    let batch = collected(&originals, "hopper-qpos-v0", "qpos", &cache);
    for format in ["hdf5", "arrow"] {
        let root = dir.join(format);
        // The default id of an imported dataset is its own.
        let o = export(
            &batch,
            &[
                "--minari",
                arg(&root.join("hopper-qpos-v0")),
                "--format",
                format,
            ],
        );
        assert_ok(&o, &format!("export --minari {format}"));
        let c = check(
            &originals,
            &[
                "roundtrip",
                &format!("{}:hopper-qpos-v0", arg(&originals)),
                &format!("{}:hopper-qpos-v0", arg(&root)),
            ],
        );
        assert_eq!(c["data_format"], format, "{c}");
        assert!(c["episodes"].as_u64().unwrap() >= 5, "{c}");
    }

    // Without a physics state in the source, the export has no infos.
    let batch = collected(&originals, "hopper-plain-v0", "none", &cache);
    let npz = dir.join("plain.npz");
    assert_ok(&export(&batch, &["--npz", arg(&npz)]), "export --npz");
    let root = dir.join("plain");
    let o = export(&batch, &["--minari", arg(&root.join("hopper-plain-v0"))]);
    assert_ok(&o, "export --minari");
    assert!(
        text(&o.stderr).contains("physics state: none"),
        "{}",
        text(&o.stderr)
    );
    let c = check(
        &root,
        &["batch", "hopper-plain-v0", arg(&npz), "Hopper-v5", "1"],
    );
    assert_eq!(c["physics_state"], false, "{c}");
    assert_eq!(
        c["ref_scores"], true,
        "the source's reference scores are kept: {c}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_exports_are_refused_with_one_message_and_exit_code_2() {
    let dir = temp_dir("minari-export-bad");
    let all = batches(&dir.join("cache"));
    let (_, random) = all.iter().find(|(k, _)| k == "random").unwrap();
    let full = dir.join("full");
    std::fs::create_dir_all(&full).unwrap();
    std::fs::write(full.join("keep.txt"), b"mine").unwrap();
    let junk = dir.join("junk.bin");
    std::fs::write(&junk, [b'j'; 100]).unwrap();
    let fresh = dir.join("fresh");
    // `batch export FILE ARGS`, and what the one message must name.
    let cases: [(&Path, Vec<&str>, Vec<&str>); 5] = [
        (
            random,
            vec!["--minari", arg(&full)],
            vec![arg(&full), "--minari", "not empty"],
        ),
        (
            random,
            vec!["--minari", arg(&fresh), "--id", "no version"],
            vec![arg(&fresh), "--id", "-v<version>"],
        ),
        (&junk, vec!["--minari", arg(&fresh)], vec![arg(&junk)]),
        (random, vec!["--format", "arrow"], vec!["--minari"]),
        (
            random,
            vec!["--minari", arg(&fresh), "--format", "zarr"],
            vec!["zarr"],
        ),
    ];
    for (file, args, says) in cases {
        let o = export(file, &args);
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(says.iter().all(|s| err.contains(s)), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    assert_eq!(
        std::fs::read(full.join("keep.txt")).unwrap(),
        b"mine",
        "a non-empty directory is never touched"
    );
    assert!(!fresh.exists(), "nothing is written from bad input");
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "no temporary directory is left");
    std::fs::remove_dir_all(&dir).unwrap();
}
