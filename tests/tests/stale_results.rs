//! Results that cannot be stale or misplaced: a finished cell records the
//! config it ran and a rerun with another config is refused, naming the
//! cell and the keys; a cached batch that is not the one its name says is
//! set aside and generated again.

use std::path::Path;
use std::process::Output;

use e2e::{arg, batchrl, temp_dir};
use eval::RunLogReader;

/// Two seeds of a BC run on a tiny random Pendulum batch: seconds.
const SPEC: &str = r#"name = "stale"
envs = ["Pendulum-v0"]
batches = ["random"]
seeds = [0, 1]
iterations = 40

[[agents]]
name = "BC"
config = { lr = 0.001, hidden = [16] }

[eval]
every = 20
episodes = 1
value_every = 20
value_samples = 4
mc_samples = 2
loss_every = 20

[batch.random]
transitions = 200
"#;

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn run(spec: &Path, out: &Path, cache: &Path) -> Output {
    batchrl(&[
        "run",
        arg(spec),
        "--out",
        arg(out),
        "--cache",
        arg(cache),
        "--jobs",
        "2",
    ])
}

fn plan(spec: &Path, out: &Path, cache: &Path) -> String {
    let o = batchrl(&["plan", arg(spec), "--out", arg(out), "--cache", arg(cache)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    text(&o.stdout)
}

/// Every file under `dir`.
fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut files = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            files.extend(walk(&p));
        } else {
            files.push(p);
        }
    }
    files
}

fn assert_ok(o: &Output) -> String {
    let err = text(&o.stderr);
    assert!(o.status.success(), "{:?}\n{err}", o.status);
    err
}

#[test]
fn a_rerun_with_another_config_is_refused_naming_the_cell_and_keys() {
    let dir = temp_dir("stale");
    let (spec, out, cache) = (dir.join("stale.toml"), dir.join("out"), dir.join("cache"));
    std::fs::write(&spec, SPEC).unwrap();
    assert_ok(&run(&spec, &out, &cache));
    // A finished sweep leaves no lock, guard or temporary file behind.
    let leftovers: Vec<_> = walk(&dir)
        .into_iter()
        .filter(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            name.ends_with(".guard") || name.ends_with(".tmp") || name.ends_with(".lock")
        })
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    // The same spec again: nothing to do, nothing refused.
    let err = assert_ok(&run(&spec, &out, &cache));
    assert!(err.contains("(0 to do)"), "{err}");

    for (change, keys) in [
        (
            SPEC.replace("iterations = 40", "iterations = 60"),
            &["iterations: 40 → 60"][..],
        ),
        (
            SPEC.replace("lr = 0.001", "lr = 0.002"),
            &["agent.", "lr: 0.001 → 0.002"][..],
        ),
        (
            SPEC.replace("mc_samples = 2", "mc_samples = 3"),
            &["eval.mc_samples: 2 → 3"][..],
        ),
    ] {
        std::fs::write(&spec, &change).unwrap();
        let o = run(&spec, &out, &cache);
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        for cell in [
            "run/Pendulum-v0/random/BC/seed0",
            "run/Pendulum-v0/random/BC/seed1",
        ] {
            assert!(err.contains(cell), "names {cell}: {err}");
        }
        for key in keys {
            assert!(err.contains(key), "names {key}: {err}");
        }
        assert!(err.contains("--out"), "says what to do: {err}");
        let listing = plan(&spec, &out, &cache);
        assert!(listing.contains("changed"), "{listing}");
        // The finished results are untouched.
        assert!(
            out.join("cells/run__Pendulum-v0__random__BC__seed0.done")
                .is_file()
        );
    }

    // A marker written before markers recorded the config: the log's
    // metadata decides.
    std::fs::write(&spec, SPEC).unwrap();
    let marker = out.join("cells/run__Pendulum-v0__random__BC__seed0.done");
    let log = out.join("runs/Pendulum-v0/random/BC/seed0.mcap");
    std::fs::write(
        &marker,
        format!("{}\nevaluation share of wall time: 0.1\n", log.display()),
    )
    .unwrap();
    let err = assert_ok(&run(&spec, &out, &cache));
    assert!(err.contains("(0 to do)"), "{err}");
    std::fs::write(&spec, SPEC.replace("iterations = 40", "iterations = 60")).unwrap();
    let o = run(&spec, &out, &cache);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    assert!(text(&o.stderr).contains("iterations: 40 → 60"));

    // A begun cell (a checkpoint, no done marker) is refused as well: its
    // checkpoint could not resume under another config.
    std::fs::remove_file(&marker).unwrap();
    let ckpt = out.join("checkpoints/Pendulum-v0/random/BC/seed0.ckpt");
    std::fs::create_dir_all(ckpt.parent().unwrap()).unwrap();
    std::fs::write(&ckpt, b"not a checkpoint").unwrap();
    std::fs::write(&spec, SPEC.replace("lr = 0.001", "lr = 0.002")).unwrap();
    let o = run(&spec, &out, &cache);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("BC/seed0: ") && err.contains("lr: 0.001 → 0.002"),
        "{err}"
    );
    // Under its own config it resumes; a checkpoint that is none is moved
    // aside and the run starts again.
    std::fs::write(&spec, SPEC).unwrap();
    let err = assert_ok(&run(&spec, &out, &cache));
    assert!(
        err.contains("(1 to do)") && err.contains("moved aside"),
        "{err}"
    );
    assert!(
        out.join("checkpoints/Pendulum-v0/random/BC/seed0.ckpt.corrupt")
            .is_file()
    );
    assert!(marker.is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_cached_batch_swapped_for_another_is_set_aside_and_generated_again() {
    let dir = temp_dir("swapped-batch");
    let (spec, cache) = (dir.join("stale.toml"), dir.join("cache"));
    std::fs::write(&spec, SPEC).unwrap();
    assert_ok(&run(&spec, &dir.join("a"), &cache));
    let batches: Vec<_> = std::fs::read_dir(&cache)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "bin"))
        .collect();
    assert_eq!(batches.len(), 2, "{batches:?}");
    let originals: Vec<Vec<u8>> = batches.iter().map(|p| std::fs::read(p).unwrap()).collect();
    // Seed 1's valid batch copied over seed 0's name (whichever it is).
    std::fs::copy(&batches[1], &batches[0]).unwrap();
    let err = assert_ok(&run(&spec, &dir.join("b"), &cache));
    assert!(
        err.contains("kept as") && err.contains(".corrupt") && err.contains("generating it again"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&batches[0]).unwrap(),
        originals[0],
        "regenerated"
    );
    assert_eq!(
        std::fs::read(format!("{}.corrupt", batches[0].display())).unwrap(),
        originals[1]
    );
    // Every run trained on the batch it asked for: its log's batch hash is
    // the name of the file.
    for seed in [0, 1] {
        for out in ["a", "b"] {
            let log = dir.join(format!("{out}/runs/Pendulum-v0/random/BC/seed{seed}.mcap"));
            let meta = RunLogReader::open(&log).unwrap().meta.unwrap();
            assert!(
                batches
                    .iter()
                    .any(|b| b.file_stem().unwrap().to_string_lossy() == meta.batch_hash),
                "{}",
                meta.batch_hash
            );
        }
    }
    let a0 = RunLogReader::open(&dir.join("a/runs/Pendulum-v0/random/BC/seed0.mcap")).unwrap();
    let b0 = RunLogReader::open(&dir.join("b/runs/Pendulum-v0/random/BC/seed0.mcap")).unwrap();
    assert_eq!(a0.meta.unwrap().batch_hash, b0.meta.unwrap().batch_hash);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Flips a byte in the middle of the first chunk's records of an MCAP file.
fn damage_first_chunk(log: &Path) {
    let mut bytes = std::fs::read(log).unwrap();
    let mut at = 8; // the magic
    loop {
        let opcode = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        if opcode == 0x06 {
            let middle = at + 9 + len - len / 4;
            bytes[middle] ^= 0xff;
            break;
        }
        at += 9 + len;
    }
    std::fs::write(log, bytes).unwrap();
}

#[test]
fn a_lost_log_is_run_again_and_a_damaged_one_is_named() {
    let dir = temp_dir("lost-logs");
    let (spec, out, cache) = (dir.join("stale.toml"), dir.join("out"), dir.join("cache"));
    std::fs::write(&spec, SPEC).unwrap();
    assert_ok(&run(&spec, &out, &cache));
    let log = |seed: u64| out.join(format!("runs/Pendulum-v0/random/BC/seed{seed}.mcap"));
    let payloads = |path: &Path| {
        let r = RunLogReader::open(path).unwrap();
        format!(
            "{:?}{:?}{:?}",
            r.eval_return, r.value_estimate, r.train_loss
        )
    };
    let before = payloads(&log(0));

    // A deleted log: the cell is run again, to the same numbers.
    std::fs::remove_file(log(0)).unwrap();
    let err = assert_ok(&run(&spec, &out, &cache));
    assert!(
        err.contains("BC/seed0: its log") && err.contains("is gone; running it again"),
        "{err}"
    );
    assert_eq!(payloads(&log(0)), before);

    // A finished log whose bytes changed: named by inspect, as damaged,
    // not counted as a seed's result.
    damage_first_chunk(&log(1));
    let o = batchrl(&["inspect", arg(&log(1))]);
    assert!(
        text(&o.stdout).contains("status: damaged"),
        "{}",
        text(&o.stdout)
    );
    let o = batchrl(&["inspect", arg(&out)]);
    let table = text(&o.stdout);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        table.contains("Unreadable logs") && table.contains("seed1.mcap: damaged"),
        "{table}"
    );
    assert!(table.contains("| BC | 1/2 |"), "{table}");
    let _ = std::fs::remove_dir_all(&dir);
}
