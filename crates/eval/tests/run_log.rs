//! The MCAP run log: round trip, recovery of cut-short files, resumption.

use eval::mcap_log::channel_specs;
use eval::{
    BatchInfo, BehavioralReturn, EvalReturn, LogError, Payload, RunLog, RunLogReader, RunMeta,
    RunRecord, TrainLoss, TrueValue, ValueEstimate,
};
use serde_json::json;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn temp_dir(name: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    let dir = std::env::temp_dir().join(format!("eval-test-{name}-{}-{nanos}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn meta() -> RunMeta {
    RunMeta {
        config: json!({"agent": {"name": "bcq", "phi": 0.05, "lambda": 0.75},
                       "env": "Hopper-v1", "iterations": 30000}),
        crate_version: "0.1.0".into(),
        batch_hash: "ab12cd34".into(),
        seed: 3,
        extra: BTreeMap::from([("env".to_string(), "Hopper-v1".to_string())]),
    }
}

/// The messages of one evaluation at `it` (every channel but /batch/info).
struct Eval {
    ret: EvalReturn,
    q: [ValueEstimate; 2],
    truth: TrueValue,
    loss: TrainLoss,
    behavioral: BehavioralReturn,
}

fn eval_at(it: u64) -> Eval {
    let x = it as f64 / 1000.0;
    Eval {
        ret: EvalReturn {
            iteration: it,
            mean: 100.0 + x,
            std: 5.0,
            returns: (0..10).map(|k| 95.0 + x + k as f64).collect(),
        },
        q: [
            ValueEstimate {
                iteration: it,
                q_mean: 10.0 + x,
            },
            ValueEstimate {
                iteration: it + 2500,
                q_mean: 10.5 + x,
            },
        ],
        truth: TrueValue {
            iteration: it,
            mc_mean: 9.0 + x,
            mc_std: 1.5,
            n: 100,
        },
        loss: TrainLoss {
            iteration: it,
            losses: BTreeMap::from([
                ("critic".to_string(), 1.0 / (1.0 + x)),
                ("actor".to_string(), -x),
                ("vae".to_string(), 0.25),
            ]),
        },
        behavioral: BehavioralReturn {
            iteration: it,
            mean: 200.0 + x,
        },
    }
}

const BATCH: BatchInfo = BatchInfo {
    iteration: 0,
    transitions: 100_000,
    episodes: 120,
    mean_episode_return: 3123.5,
};

fn log_eval(log: &mut RunLog, e: &Eval) {
    log.log(&e.ret).unwrap();
    log.log(&e.q[0]).unwrap();
    log.log(&e.q[1]).unwrap();
    log.log(&e.truth).unwrap();
    log.log(&e.loss).unwrap();
    log.log(&e.behavioral).unwrap();
}

/// Writes the batch info and `n` evaluations, flushing after each; returns
/// the file size after each flush (index 0: after creation).
fn write_log(path: &Path, n: u64, finish: bool) -> Vec<u64> {
    let mut sizes = Vec::new();
    let mut log = RunLog::create(path, &meta()).unwrap();
    sizes.push(std::fs::metadata(path).unwrap().len());
    log.log(&BATCH).unwrap();
    for k in 0..n {
        log_eval(&mut log, &eval_at(k * 5000));
        log.flush().unwrap();
        sizes.push(std::fs::metadata(path).unwrap().len());
    }
    if finish {
        log.finish().unwrap();
    }
    sizes
}

fn assert_prefix(r: &RunRecord, evals: usize) {
    let expect: Vec<Eval> = (0..evals as u64).map(|k| eval_at(k * 5000)).collect();
    assert_eq!(
        r.eval_return,
        expect.iter().map(|e| e.ret.clone()).collect::<Vec<_>>()
    );
    assert_eq!(
        r.value_estimate,
        expect.iter().flat_map(|e| e.q.clone()).collect::<Vec<_>>()
    );
    assert_eq!(
        r.true_value,
        expect.iter().map(|e| e.truth.clone()).collect::<Vec<_>>()
    );
    assert_eq!(
        r.train_loss,
        expect.iter().map(|e| e.loss.clone()).collect::<Vec<_>>()
    );
    assert_eq!(
        r.behavioral_return,
        expect
            .iter()
            .map(|e| e.behavioral.clone())
            .collect::<Vec<_>>()
    );
    if evals > 0 {
        assert_eq!(r.batch_info, vec![BATCH]);
    }
}

#[test]
fn round_trip_keeps_every_message_schema_and_the_run_metadata() {
    let dir = temp_dir("roundtrip");
    let path = dir.join("nested/seed3.mcap");
    write_log(&path, 4, true);
    let r = RunLogReader::open(&path).unwrap();
    assert!(r.finished, "stopped at {:?}", r.stopped_at);
    assert_eq!(r.meta, Some(meta()));
    assert_prefix(&r, 4);

    let specs = channel_specs();
    assert_eq!(r.channels.len(), specs.len());
    let counts = [4, 8, 4, 4, 1, 4];
    for ((c, (topic, schema_name, schema)), count) in r.channels.iter().zip(specs).zip(counts) {
        assert_eq!(c.topic, topic);
        assert_eq!(c.schema_name, schema_name);
        assert_eq!(c.schema_encoding, "jsonschema");
        assert_eq!(c.message_encoding, "json");
        let stored: serde_json::Value = serde_json::from_str(&c.schema).unwrap();
        assert_eq!(stored, schema);
        assert_eq!(c.count, count, "{topic}");
        assert_eq!(
            c.sequences,
            (0..count as u32).collect::<Vec<_>>(),
            "{topic}"
        );
        let (t0, t1) = c.log_time_span.unwrap();
        assert!(
            t0 <= t1 && t0 > 1_600_000_000_000_000_000,
            "log_time in ns since epoch"
        );
    }
    assert_eq!(r.iteration_span(), Some((0, 17_500)));
    // Every payload carries its iteration.
    for (topic, _, _, data) in &r.raw {
        let v: serde_json::Value = serde_json::from_slice(data).unwrap();
        assert!(v["iteration"].is_u64(), "{topic}: {v}");
    }
    let trunk: serde_json::Value = serde_json::from_slice(&r.raw[1].3).unwrap();
    assert_eq!(
        trunk,
        json!({"iteration": 0, "mean": 100.0, "std": 5.0,
               "returns": [95.0, 96.0, 97.0, 98.0, 99.0, 100.0, 101.0, 102.0, 103.0, 104.0]})
    );
    assert_eq!(
        serde_json::from_slice::<serde_json::Value>(&r.raw[5].3).unwrap(),
        json!({"iteration": 0, "critic": 1.0, "actor": -0.0, "vae": 0.25})
    );

    // The MCAP library's own strict reader and summary agree.
    let bytes = std::fs::read(&path).unwrap();
    let messages: Vec<mcap::Message> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    let n = messages.len();
    assert_eq!(n, counts.iter().sum::<usize>());
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert_eq!(summary.stats.unwrap().message_count, n as u64);
    assert_eq!(summary.metadata_indexes[0].name, "run");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn non_finite_numbers_read_back_as_nan() {
    let dir = temp_dir("nan");
    let path = dir.join("seed0.mcap");
    let mut log = RunLog::create(&path, &meta()).unwrap();
    log.log(&ValueEstimate {
        iteration: 5,
        q_mean: f64::INFINITY,
    })
    .unwrap();
    log.log(&EvalReturn {
        iteration: 5,
        mean: f64::NAN,
        std: 0.0,
        returns: vec![1.0, f64::NAN],
    })
    .unwrap();
    log.finish().unwrap();
    let r = RunLogReader::open(&path).unwrap();
    assert!(r.value_estimate[0].q_mean.is_nan());
    assert!(r.eval_return[0].mean.is_nan());
    assert_eq!(r.eval_return[0].returns[0], 1.0);
    assert!(r.eval_return[0].returns[1].is_nan());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_file_cut_short_anywhere_reads_up_to_its_last_complete_chunk() {
    let dir = temp_dir("truncate");
    let path = dir.join("seed0.mcap");
    let evals = 6;
    let sizes = write_log(&path, evals, true);
    let full = std::fs::read(&path).unwrap();
    let cut_path = dir.join("cut.mcap");
    // sizes[k]: the file after k evaluations were flushed.
    let flushed_before = |c: u64| sizes.iter().rposition(|&s| s <= c);
    let mut mid_chunk_cuts = 0;
    for c in (0..full.len() as u64)
        .step_by(13)
        .chain(sizes.iter().copied())
    {
        if c >= full.len() as u64 {
            continue;
        }
        std::fs::write(&cut_path, &full[..c as usize]).unwrap();
        let r = RunLogReader::open(&cut_path);
        if c < mcap::MAGIC.len() as u64 {
            assert!(matches!(r, Err(LogError::NotMcap { .. })), "cut at {c}");
            continue;
        }
        let r = r.unwrap_or_else(|e| panic!("cut at {c}: {e}"));
        assert!(!r.finished, "cut at {c}");
        assert!(r.stopped_at.is_some());
        let got = r.eval_return.len();
        match flushed_before(c) {
            None => assert_eq!(got, 0, "cut at {c}"),
            Some(k) => {
                assert_eq!(r.meta, Some(meta()), "cut at {c}");
                // Everything flushed is there; the chunk being cut is not,
                // unless only its trailing message indexes were lost.
                assert!(
                    got == k || got == k + 1,
                    "cut at {c}: {got} evals, {k} flushed"
                );
                let next = sizes.get(k + 1).copied().unwrap_or(full.len() as u64);
                if c < (sizes[k] + next) / 2 {
                    mid_chunk_cuts += 1;
                    assert_eq!(got, k, "cut at {c} (mid-chunk)");
                }
                assert_prefix(&r, got);
            }
        }
    }
    assert!(mid_chunk_cuts > 20);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_log_dropped_without_finish_is_unfinished_with_everything_flushed() {
    let dir = temp_dir("dropped");
    let path = dir.join("seed0.mcap");
    write_log(&path, 3, false);
    let r = RunLogReader::open(&path).unwrap();
    assert!(!r.finished);
    assert_eq!(r.meta, Some(meta()));
    assert_prefix(&r, 3);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn resume_keeps_the_prefix_through_the_checkpoint_and_continues_sequences() {
    let dir = temp_dir("resume");
    let path = dir.join("seed0.mcap");
    write_log(&path, 4, false); // evaluations at 0, 5000, 10000, 15000
    let mut log = RunLog::resume(&path, &meta(), 5000).unwrap();
    log_eval(&mut log, &eval_at(10_000));
    log.finish().unwrap();
    let r = RunLogReader::open(&path).unwrap();
    assert!(r.finished);
    // Evaluation 5000's second value estimate is at 7500, past the checkpoint.
    let iters: Vec<u64> = r.value_estimate.iter().map(|v| v.iteration).collect();
    assert_eq!(iters, [0, 2500, 5000, 10_000, 12_500]);
    let returns: Vec<EvalReturn> = (0..3).map(|k| eval_at(k * 5000).ret).collect();
    assert_eq!(r.eval_return, returns);
    assert_eq!(r.batch_info, vec![BATCH]);
    let q = r
        .channels
        .iter()
        .find(|c| c.topic == ValueEstimate::TOPIC)
        .unwrap();
    assert_eq!(q.sequences, [0, 1, 2, 3, 4]);
    assert!(!dir.join("seed0.mcap.resume").exists());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn resume_refuses_a_log_that_lacks_its_checkpoints_evaluation() {
    let dir = temp_dir("behind");
    let path = dir.join("seed0.mcap");
    write_log(&path, 2, false); // evaluations at 0 and 5000
    let before = std::fs::read(&path).unwrap();
    let e = RunLog::resume(&path, &meta(), 10_000)
        .err()
        .expect("refused");
    assert!(
        matches!(
            e,
            LogError::BehindCheckpoint {
                checkpoint: 10_000,
                reached: Some(5000),
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("seed0.mcap"), "{e}");
    assert_eq!(
        std::fs::read(&path).unwrap(),
        before,
        "the log is left as it was"
    );
    std::fs::write(&path, b"").unwrap();
    let e = RunLog::resume(&path, &meta(), 5000).err().expect("refused");
    assert!(
        matches!(e, LogError::BehindCheckpoint { reached: None, .. }),
        "{e}"
    );
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn errors_name_the_file() {
    let dir = temp_dir("errors");
    let missing = dir.join("missing.mcap");
    let e = RunLogReader::open(&missing).unwrap_err();
    assert!(matches!(e, LogError::Io { .. }));
    assert!(e.to_string().contains("missing.mcap"), "{e}");
    let text = dir.join("notes.mcap");
    std::fs::write(&text, "not a log").unwrap();
    let e = RunLogReader::open(&text).unwrap_err();
    assert!(matches!(e, LogError::NotMcap { .. }));
    assert!(e.to_string().contains("notes.mcap"), "{e}");
    std::fs::remove_dir_all(dir).unwrap();
}
