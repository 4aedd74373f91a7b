//! `batchrl batch import` of D4RL's flat HDF5 layout, files written with
//! h5py from Gymnasium's Hopper-v5 (`tests/python/d4rl_files.py`): the
//! transitions equal `d4rl.qlearning_dataset`'s without
//! `next_observations` and every row's own with them, the physics state
//! comes from `infos/qpos` and `infos/qvel`, bad files are refused naming
//! the file and key, and a spec trains on a file end to end.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use e2e::{
    arg, assert_ok, assert_refused, batchrl, finished_log, python, python_script, temp_dir, text,
};
use serde_json::Value;

/// `tests/python/d4rl_files.py ARGS`.
fn d4rl(args: &[&str]) -> Output {
    let o = Command::new(python())
        .arg(python_script("d4rl_files.py"))
        .args(args)
        .output()
        .expect("python runs");
    assert_ok(&o, &format!("d4rl_files.py {}", args.join(" ")));
    o
}

/// The task the files are imported on: Hopper-v5 where this build has it.
fn env() -> &'static str {
    let o = batchrl(&["env", "list"]);
    assert_ok(&o, "env list");
    if text(&o.stdout).contains("Hopper-v5") {
        "Hopper-v5"
    } else {
        "Hopper-v1"
    }
}

fn import(file: &Path, cache: &Path) -> (PathBuf, String) {
    let o = batchrl(&[
        "batch",
        "import",
        arg(file),
        "--env",
        env(),
        "--cache",
        arg(cache),
    ]);
    assert_ok(&o, "batch import");
    (
        PathBuf::from(text(&o.stdout).trim()),
        text(&o.stderr).trim().to_string(),
    )
}

/// The batch against the file, read as D4RL reads it.
fn check(file: &Path, batch: &Path) -> Value {
    let npz = file.with_extension("npz");
    assert_ok(
        &batchrl(&["batch", "export", arg(batch), "--npz", arg(&npz)]),
        "batch export",
    );
    let o = d4rl(&["check", arg(file), arg(&npz)]);
    serde_json::from_slice(&o.stdout).expect("check prints JSON")
}

#[test]
fn d4rl_files_import_with_d4rls_transitions() {
    let dir = temp_dir("d4rl-import");
    let cache = dir.join("cache");
    let file = dir.join("hopper-random.hdf5");
    let made = d4rl(&["make", arg(&file), "none", "qpos"]);
    let made: Value = serde_json::from_slice(&made.stdout).unwrap();
    let rows = made["rows"].as_u64().unwrap();
    assert!(made["terminal"].as_u64().unwrap() >= 2, "{made}");
    assert!(made["timeout"].as_u64().unwrap() >= 2, "{made}");

    // The flat layout names no task.
    let o = batchrl(&["batch", "import", arg(&file), "--cache", arg(&cache)]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(
        err.contains(&file.display().to_string()) && err.contains("--env"),
        "{err}"
    );

    let (batch, summary) = import(&file, &cache);
    let c = check(&file, &batch);
    assert_eq!(c["physics_state"], true, "{c}");
    // Timed-out rows and the last row have no next observation: dropped.
    let kept = c["transitions"].as_u64().unwrap();
    assert_eq!(kept, rows - made["timeout"].as_u64().unwrap() - 1, "{c}");
    assert!(
        summary.contains(&format!("{kept} transitions")),
        "{summary}"
    );
    assert!(summary.contains("infos/qpos"), "{summary}");
    let (again, summary) = import(&file, &cache);
    assert_eq!(again, batch, "named by the file's bytes");
    assert!(summary.contains("reused"), "{summary}");

    // With next_observations every row is kept, timed-out rows bootstrapped.
    let next = dir.join("hopper-next.hdf5");
    d4rl(&["make", arg(&next), "next", "none"]);
    let (next_batch, summary) = import(&next, &cache);
    let c = check(&next, &next_batch);
    assert_eq!(c["transitions"].as_u64(), Some(rows), "{c}");
    assert_eq!(c["physics_state"], false, "{c}");
    assert!(summary.contains("physics state: none"), "{summary}");

    // 0/1 floats are flags, as older files keep them.
    let floats = dir.join("float-flags.hdf5");
    d4rl(&["corrupt", arg(&file), arg(&floats), "ok-float-flags"]);
    let (float_batch, _) = import(&floats, &cache);
    assert_eq!(
        check(&floats, &float_batch)["transitions"].as_u64(),
        Some(kept)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_d4rl_files_are_refused_naming_the_file_and_key() {
    let dir = temp_dir("d4rl-bad");
    let cache = dir.join("cache");
    let good = dir.join("good.hdf5");
    d4rl(&["make", arg(&good), "none", "qpos"]);
    let not_hdf5 = dir.join("text.hdf5");
    std::fs::write(&not_hdf5, "observations\n").unwrap();
    let mut cases = vec![(not_hdf5, "text.hdf5", "not a readable HDF5 file")];
    for (defect, key, says) in [
        ("nan", "observations", "NaN at row 4"),
        ("ragged", "rewards", "shape [355]"),
        ("no-actions", "actions", "missing"),
        ("float-terminals", "terminals", "0.5 at row 3"),
    ] {
        let bad = dir.join(format!("{defect}.hdf5"));
        d4rl(&["corrupt", arg(&good), arg(&bad), defect]);
        cases.push((bad, key, says));
    }
    for (file, key, says) in cases {
        let o = batchrl(&[
            "batch",
            "import",
            arg(&file),
            "--env",
            env(),
            "--cache",
            arg(&cache),
        ]);
        let named = format!("{}: {key}: ", file.display());
        assert_refused(&o, key, &[&named, says]);
    }
    e2e::assert_no_batches(&cache);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_spec_trains_on_a_d4rl_file_with_true_values() {
    let dir = temp_dir("d4rl-run");
    let file = dir.join("hopper-random.hdf5");
    d4rl(&["make", arg(&file), "none", "qpos"]);
    let env = env();
    let entry = format!(r#"{{ dataset = "{}", env = "{env}" }}"#, arg(&file));
    let out = e2e::run_dataset_spec(&dir, "d4rl", &[entry], 1, 20);
    // The batch's label is the file's stem.
    let log = finished_log(
        &out.join("runs")
            .join(env)
            .join("hopper-random")
            .join("BCQ")
            .join("seed0.mcap"),
    );
    assert_eq!(log.true_value.len(), 3, "iterations 0, 20, 40");
    assert!(
        log.true_value
            .iter()
            .all(|v| v.n == 4 && v.mc_mean.is_finite())
    );
    assert_eq!(log.eval_return.len(), 3);
    std::fs::remove_dir_all(&dir).unwrap();
}
