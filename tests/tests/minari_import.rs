//! `batchrl batch import` of Minari datasets made by the real `minari`
//! (0.5.4, pinned in tests/requirements.txt) with its `DataCollector`
//! around `gymnasium.make("Hopper-v5")`, HDF5 and Arrow backends: every
//! array equals minari's own
//! loader's, terminations and truncations included; bad datasets are
//! refused naming the file and key; and a spec trains on imported datasets
//! end to end, skipping Monte Carlo true values where a dataset has no
//! physics state.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use e2e::{
    arg, assert_ok, assert_refused, batchrl, finished_log, python, python_script, temp_dir, text,
};
use serde_json::Value;

/// `tests/python/minari_datasets.py ARGS` with its datasets under `datasets`.
fn minari(datasets: &Path, args: &[&str]) -> Output {
    let o = Command::new(python())
        .arg(python_script("minari_datasets.py"))
        .args(args)
        .env("MINARI_DATASETS_PATH", datasets)
        .output()
        .expect("python runs");
    assert_ok(&o, &format!("minari_datasets.py {}", args.join(" ")));
    o
}

/// A Hopper-v5 dataset made by minari's DataCollector; returns its directory.
fn make(datasets: &Path, id: &str, format: &str, physics: &str) -> PathBuf {
    let o = minari(datasets, &["make", id, format, physics]);
    PathBuf::from(text(&o.stdout).trim())
}

/// Whether this build has Gymnasium's Hopper-v5 (mjenv's v5 tasks).
fn has_hopper_v5() -> bool {
    let o = batchrl(&["env", "list"]);
    assert_ok(&o, "env list");
    text(&o.stdout).contains("Hopper-v5")
}

/// `batch import DIR` on the dataset's own env when batchrl has it, else on
/// Hopper-v1 (same sizes) after checking that the unknown id is named.
fn import(dir: &Path, cache: &Path) -> (PathBuf, String) {
    let mut args = vec!["batch", "import", arg(dir), "--cache", arg(cache)];
    if !has_hopper_v5() {
        let o = batchrl(&args);
        assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
        let err = text(&o.stderr);
        assert!(
            err.contains("'Hopper-v5'") && err.contains("metadata.json") && err.contains("--env"),
            "{err}"
        );
        args.extend(["--env", "Hopper-v1"]);
    }
    let o = batchrl(&args);
    assert_ok(&o, "batch import");
    (
        PathBuf::from(text(&o.stdout).trim()),
        text(&o.stderr).trim().to_string(),
    )
}

fn check(datasets: &Path, id: &str, batch: &Path, dir: &Path) -> Value {
    let npz = dir.join(format!("{id}.npz"));
    assert_ok(
        &batchrl(&["batch", "export", arg(batch), "--npz", arg(&npz)]),
        "batch export",
    );
    let o = minari(datasets, &["check", id, arg(&npz)]);
    serde_json::from_slice(&o.stdout).expect("check prints JSON")
}

#[test]
fn datasets_of_both_backends_import_with_every_array_equal_to_minaris() {
    let dir = temp_dir("minari-import");
    let datasets = dir.join("datasets");
    let cache = dir.join("cache");

    let with_state = make(&datasets, "hopper-qpos-v0", "hdf5", "qpos");
    let (batch, summary) = import(&with_state, &cache);
    assert!(batch.starts_with(&cache), "{}", batch.display());
    assert!(
        summary.contains("imported") && summary.contains("infos/qpos"),
        "{summary}"
    );
    let c = check(&datasets, "hopper-qpos-v0", &batch, &dir);
    let qpos_check = c.clone();
    assert_eq!(c["physics_state"], true, "{c}");
    // The script's episodes end both ways, and a termination is a terminal.
    assert!(c["terminations"].as_u64().unwrap() >= 2, "{c}");
    assert!(c["truncations"].as_u64().unwrap() >= 2, "{c}");
    assert!(c["terminals"].as_u64().unwrap() >= 2, "{c}");
    assert!(
        summary.contains(&format!("{} transitions", c["steps"])),
        "{summary}"
    );

    // The name is the content hash: the same bytes import to the same file.
    let (again, summary) = import(&with_state, &cache);
    assert_eq!(again, batch);
    assert!(summary.contains("reused"), "{summary}");
    let info = batchrl(&["batch", "info", arg(&batch)]);
    assert_ok(&info, "batch info");
    assert!(
        text(&info.stdout).contains("dataset"),
        "{}",
        text(&info.stdout)
    );

    // The Arrow backend: the same seeded episodes, so the same transitions
    // and states, under another name (other bytes).
    let arrow = make(&datasets, "hopper-arrow-v0", "arrow", "qpos");
    let (arrow_batch, summary) = import(&arrow, &cache);
    assert_ne!(arrow_batch, batch);
    assert!(summary.contains("infos/qpos"), "{summary}");
    let arrow_check = check(&datasets, "hopper-arrow-v0", &arrow_batch, &dir);
    assert_eq!(arrow_check, qpos_check, "the same episodes");

    let plain = make(&datasets, "hopper-plain-v0", "hdf5", "none");
    let (plain_batch, summary) = import(&plain, &cache);
    assert_ne!(plain_batch, batch);
    assert!(summary.contains("physics state: none"), "{summary}");
    let c = check(&datasets, "hopper-plain-v0", &plain_batch, &dir);
    assert_eq!(c["physics_state"], false, "{c}");

    // --env is checked against the dataset's sizes.
    let o = batchrl(&[
        "batch",
        "import",
        arg(&plain),
        "--env",
        "Walker2d-v1",
        "--cache",
        arg(&cache),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(
        err.contains("metadata.json") && err.contains("observation_space") && err.contains("17"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_datasets_are_refused_naming_the_file_and_key() {
    let dir = temp_dir("minari-bad");
    let datasets = dir.join("datasets");
    let cache = dir.join("cache");
    let good = make(&datasets, "hopper-good-v0", "hdf5", "qpos");
    let import = |bad: &Path| {
        let args = [
            "batch",
            "import",
            arg(bad),
            "--env",
            "Hopper-v1",
            "--cache",
            arg(&cache),
        ];
        batchrl(&args)
    };
    for (defect, file, key, says) in [
        ("no-metadata", "metadata.json", "metadata.json", "missing"),
        (
            "obs-rows",
            "main_data.hdf5",
            "episode_1/observations",
            "one row more",
        ),
        ("nan", "main_data.hdf5", "episode_1/rewards", "NaN at row 2"),
        (
            "int-actions",
            "main_data.hdf5",
            "episode_1/actions",
            "float",
        ),
        (
            "ragged",
            "main_data.hdf5",
            "episode_1/terminations",
            "one per action",
        ),
    ] {
        let bad = dir.join(defect);
        minari(&datasets, &["corrupt", arg(&good), arg(&bad), defect]);
        let named = bad.join("data").join(file).display().to_string();
        assert_refused(&import(&bad), defect, &[&named, key, says]);
    }
    let arrow = make(&datasets, "hopper-arrow-bad-v0", "arrow", "qpos");
    let bad = dir.join("arrow-no-episode");
    minari(
        &datasets,
        &["corrupt", arg(&arrow), arg(&bad), "arrow-no-episode"],
    );
    let named = format!("{}: 1: missing", bad.join("data").join("1").display());
    assert_refused(&import(&bad), "arrow-no-episode", &[&named]);
    // A spec that trains on a dataset whose contents are bad is refused
    // the same way, before anything is written.
    let spec = dir.join("nan-spec.toml");
    std::fs::write(
        &spec,
        format!(
            "name = \"nan\"\nbatches = [{{ dataset = \"{}\", env = \"Hopper-v1\" }}]\n\
             seeds = [0]\niterations = 10\n[[agents]]\nname = \"BC\"\n",
            arg(&dir.join("nan"))
        ),
    )
    .unwrap();
    let out = dir.join("nan-out");
    let o = batchrl(&[
        "run",
        arg(&spec),
        "--out",
        arg(&out),
        "--cache",
        arg(&cache),
    ]);
    assert_refused(
        &o,
        "a spec on the NaN dataset",
        &["episode_1/rewards", "NaN at row 2"],
    );
    assert!(!out.join("plan.json").exists(), "nothing started");
    e2e::assert_no_batches(&cache);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_spec_trains_on_imported_datasets_and_skips_true_values_without_states() {
    let dir = temp_dir("minari-run");
    let datasets = dir.join("datasets");
    let with_state = make(&datasets, "hopper-qpos-v0", "hdf5", "qpos");
    let plain = make(&datasets, "hopper-plain-v0", "hdf5", "none");
    let env = if has_hopper_v5() {
        "Hopper-v5"
    } else {
        "Hopper-v1"
    };
    let entries = [
        format!(r#"{{ dataset = "{}", env = "{env}" }}"#, arg(&with_state)),
        format!(
            r#"{{ dataset = "{}", env = "{env}", name = "plain" }}"#,
            arg(&plain)
        ),
    ];
    let out = e2e::run_dataset_spec(&dir, "datasets", &entries, 2, 30);
    for seed in [0, 1] {
        let log = |batch: &str| {
            finished_log(
                &out.join("runs")
                    .join(env)
                    .join(batch)
                    .join("BCQ")
                    .join(format!("seed{seed}.mcap")),
            )
        };
        let states = log("hopper-qpos-v0");
        assert_eq!(states.true_value.len(), 3, "iterations 0, 30, 60");
        assert!(
            states
                .true_value
                .iter()
                .all(|v| v.n == 4 && v.mc_mean.is_finite())
        );
        assert!(
            !states
                .meta
                .as_ref()
                .unwrap()
                .extra
                .contains_key("true_value")
        );
        let none = log("plain");
        assert!(none.true_value.is_empty(), "no true value is made up");
        assert_eq!(none.eval_return.len(), 3);
        assert_eq!(none.value_estimate.len(), 3);
        let said = &none.meta.as_ref().unwrap().extra["true_value"];
        assert!(
            said.starts_with("skipped") && said.contains("physics state"),
            "{said}"
        );
        assert_eq!(
            none.batch_info[0].transitions,
            states.batch_info[0].transitions
        );
    }
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    let row = |batch: &str| {
        let at = summary
            .find(&format!("{env} — {batch}"))
            .unwrap_or_else(|| panic!("no table for {batch}:\n{summary}"));
        summary[at..]
            .lines()
            .find(|l| l.starts_with("| BCQ"))
            .unwrap()
            .to_string()
    };
    // Columns: agent, seeds, iterations, final, best, value estimate, true value, ...
    let cell = |line: &str, i: usize| line.split('|').nth(i + 1).unwrap().trim().to_string();
    assert_eq!(cell(&row("plain"), 6), "—", "{summary}");
    assert_ne!(cell(&row("hopper-qpos-v0"), 6), "—", "{summary}");
    // Normalized by the dataset's own ref_min_score 0 and ref_max_score 1000.
    let mean = |text: String| -> f64 { text.split(' ').next().unwrap().parse().unwrap() };
    let line = row("plain");
    let (raw, scaled) = (mean(cell(&line, 3)), mean(cell(&line, 9)));
    assert!(
        (scaled - raw / 10.0).abs() <= 0.06,
        "{raw} → {scaled}: {summary}"
    );
    assert!(!e2e::files_with_ext(&out.join("figures"), "png").is_empty());
    let o = batchrl(&["plot", arg(&out), "--normalized"]);
    assert_ok(&o, "plot --normalized");
    assert!(!text(&o.stderr).contains("left out"), "{}", text(&o.stderr));
    let png = out.join("figures").join("datasets-normalized.png");
    assert!(
        std::fs::metadata(&png).unwrap().len() > 10_000,
        "{}",
        png.display()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
