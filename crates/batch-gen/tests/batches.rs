//! The batch types at smoke scale: what they contain, reproducibility, the
//! file format's defences, the concurrent schedule, the NumPy export.

use std::path::PathBuf;

use agents::{Agent, Bcq, BcqConfig, Dims};
use batch_gen::{
    BatchCell, BatchError, BatchFile, BatchKind, BehavioralCell, BehavioralConfig, Cache,
    ExpertConfig, Silent, npz, open_cached, rank_experts, replay_concurrent, set_aside_if_bad,
    train_behavioral,
};

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("batchgen-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn smoke_behavioral() -> BehavioralConfig {
    BehavioralConfig {
        steps: 600,
        start_steps: Some(300),
        eval_every: 300,
        eval_episodes: 2,
        ..Default::default()
    }
}

fn smoke_expert() -> ExpertConfig {
    ExpertConfig {
        behavioral: smoke_behavioral(),
        candidates: 3,
        experts: 2,
    }
}

fn random_cell(env: &str, seed: u64, transitions: u64) -> BatchCell {
    BatchCell {
        env: env.into(),
        seed,
        kind: BatchKind::Random { transitions },
    }
}

#[test]
fn time_limits_are_not_terminals() {
    let cache = Cache::new(temp("limits"));
    // Pendulum and Reacher never terminate: every transition bootstraps, and
    // the time limit cuts the episodes at 200 and 50 steps.
    for (env, max_steps) in [("Pendulum-v0", 200), ("Reacher-v1", 50)] {
        let path = cache.generate(&random_cell(env, 0, 1000), &Silent).unwrap();
        let file = BatchFile::open(&path).unwrap();
        let b = file.buffer();
        assert_eq!(b.len(), 1000);
        assert!(
            (0..b.len()).all(|i| b.not_done(i)),
            "{env}: a time limit marked terminal"
        );
        assert_eq!(file.header().episodes, 1000 / max_steps);
        assert!((0..b.len()).all(|i| b.t(i) < max_steps as u32 && b.episode(i) == (i as u64 / max_steps) as u32));
    }
    // Hopper under random actions falls: its terminals cut the bootstrap, and
    // only at an episode's last transition.
    let path = cache
        .generate(&random_cell("Hopper-v1", 0, 2000), &Silent)
        .unwrap();
    let file = BatchFile::open(&path).unwrap();
    let b = file.buffer();
    let terminals: Vec<usize> = (0..b.len()).filter(|&i| !b.not_done(i)).collect();
    assert!(terminals.len() > 20);
    for &i in &terminals {
        assert!(
            i + 1 == b.len() || b.episode(i + 1) == b.episode(i) + 1,
            "terminal inside an episode"
        );
        assert!(b.t(i) < 999);
    }
    // The batch's behavioural line: mean return of its complete episodes.
    let mut sums = vec![0.0f64; b.episode(b.len() - 1) as usize + 1];
    for i in 0..b.len() {
        sums[b.episode(i) as usize] += f64::from(b.reward(i));
    }
    let complete = &sums[..terminals.len()];
    let mean = complete.iter().sum::<f64>() / complete.len() as f64;
    assert!(
        (file.header().mean_episode_return - mean).abs() < 1e-3,
        "{} vs {mean}",
        file.header().mean_episode_return
    );
    std::fs::remove_dir_all(cache.dir()).unwrap();
}

#[test]
fn same_config_gives_a_byte_identical_file_and_is_reused() {
    let (a, b) = (Cache::new(temp("same-a")), Cache::new(temp("same-b")));
    let cell = random_cell("Hopper-v1", 3, 1500);
    let pa = a.generate(&cell, &Silent).unwrap();
    let pb = b.generate(&cell, &Silent).unwrap();
    assert_eq!(
        pa.file_name(),
        pb.file_name(),
        "the name is the content hash"
    );
    assert_eq!(std::fs::read(&pa).unwrap(), std::fs::read(&pb).unwrap());
    // A different seed is a different batch.
    let other = a
        .generate(&random_cell("Hopper-v1", 4, 1500), &Silent)
        .unwrap();
    assert_ne!(other, pa);
    // Reuse: generating again returns the cached file without touching it.
    let modified = std::fs::metadata(&pa).unwrap().modified().unwrap();
    assert_eq!(a.generate(&cell, &Silent).unwrap(), pa);
    assert_eq!(
        std::fs::metadata(&pa).unwrap().modified().unwrap(),
        modified
    );
    // The behavioural runs are reproducible too.
    let run = BehavioralCell::new("Pendulum-v0", 1, &smoke_behavioral());
    let (ra, rb) = (
        a.behavioral(&run, &Silent).unwrap(),
        b.behavioral(&run, &Silent).unwrap(),
    );
    assert_eq!(
        std::fs::read(&ra.batch).unwrap(),
        std::fs::read(&rb.batch).unwrap()
    );
    assert_eq!(
        std::fs::read(&ra.policy).unwrap(),
        std::fs::read(&rb.policy).unwrap()
    );
    for dir in [a.dir(), b.dir()] {
        std::fs::remove_dir_all(dir).unwrap();
    }
}

#[test]
fn corrupt_truncated_and_foreign_files_are_rejected() {
    let cache = Cache::new(temp("corrupt"));
    let path = cache
        .generate(&random_cell("Reacher-v1", 0, 300), &Silent)
        .unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let write = |name: &str, b: &[u8]| {
        let p = cache.dir().join(name);
        std::fs::write(&p, b).unwrap();
        p
    };
    let mut flipped = bytes.clone();
    let mid = bytes.len() / 2;
    flipped[mid] ^= 0x40;
    let err = BatchFile::open(&write("flipped.bin", &flipped)).unwrap_err();
    assert!(matches!(err, BatchError::Corrupt { .. }), "{err}");
    assert!(err.to_string().contains("flipped.bin"));
    for cut in [10, 100, bytes.len() / 3, bytes.len() - 1] {
        let err = BatchFile::open(&write("cut.bin", &bytes[..cut])).unwrap_err();
        assert!(
            matches!(
                err,
                BatchError::Truncated { .. } | BatchError::Header { .. }
            ),
            "cut at {cut}: {err}"
        );
    }
    let err = BatchFile::open(&write(
        "foreign.bin",
        b"PK\x03\x04 this is a zip file, not a batch, at all",
    ))
    .unwrap_err();
    assert!(matches!(err, BatchError::NotABatch { .. }), "{err}");
    let mut future = bytes.clone();
    future[8] = 9;
    let err = BatchFile::open(&write("future.bin", &future)).unwrap_err();
    assert!(matches!(err, BatchError::Version { found: 9, .. }), "{err}");
    assert!(matches!(
        BatchFile::open(&cache.dir().join("missing.bin")).unwrap_err(),
        BatchError::Io { .. }
    ));
    // A killed writer leaves only a temporary name, which is not the batch.
    assert!(
        !std::fs::read_dir(cache.dir()).unwrap().any(|e| e
            .unwrap()
            .path()
            .to_string_lossy()
            .ends_with(".tmp"))
    );
    std::fs::remove_dir_all(cache.dir()).unwrap();
}

/// Rewrites a batch file's trailer so that its checksum holds again, as a
/// forger would.
fn rechecksum(bytes: &mut [u8]) {
    use sha2::{Digest, Sha256};
    let n = bytes.len() - 32;
    let digest = Sha256::digest(&bytes[..n]);
    bytes[n..].copy_from_slice(&digest);
}

#[test]
fn a_cached_batch_must_be_the_one_its_name_says_and_finite() {
    let cache = Cache::new(temp("identity"));
    let cell0 = random_cell("Reacher-v1", 0, 300);
    let p0 = cache.generate(&cell0, &Silent).unwrap();
    let p1 = cache
        .generate(&random_cell("Reacher-v1", 1, 300), &Silent)
        .unwrap();
    let good = std::fs::read(&p0).unwrap();
    open_cached(&p0).unwrap();

    // Seed 1's valid batch copied over seed 0's name: refused, then set aside
    // and generated again, byte for byte as before.
    std::fs::copy(&p1, &p0).unwrap();
    let err = open_cached(&p0).unwrap_err().to_string();
    assert!(err.contains("not ") && err.contains("replaced"), "{err}");
    let message = set_aside_if_bad(&p0).unwrap().expect("set aside");
    assert!(message.contains(".corrupt"), "{message}");
    let aside = PathBuf::from(format!("{}.corrupt", p0.display()));
    assert_eq!(std::fs::read(&aside).unwrap(), std::fs::read(&p1).unwrap());
    assert!(!p0.exists());
    assert_eq!(cache.generate(&cell0, &Silent).unwrap(), p0);
    assert_eq!(std::fs::read(&p0).unwrap(), good);

    // A header whose config was edited (seed 0 → 5) and re-checksummed.
    let text = String::from_utf8_lossy(&good).into_owned();
    let at = text
        .find("\"seed\":0")
        .expect("the cell's seed in the header");
    let mut forged = good.clone();
    forged[at + 7] = b'5';
    rechecksum(&mut forged);
    std::fs::write(&p0, &forged).unwrap();
    assert!(BatchFile::open(&p0).is_ok(), "a well-formed file");
    let err = open_cached(&p0).unwrap_err().to_string();
    assert!(err.contains("header was edited"), "{err}");

    // NaN in the rewards, checksum recomputed: refused by every reader.
    let file = {
        std::fs::write(&p0, &good).unwrap();
        BatchFile::open(&p0).unwrap()
    };
    let reward = file
        .header()
        .columns
        .iter()
        .find(|c| c.name == "reward")
        .unwrap()
        .clone();
    let mut nan = good.clone();
    let at = reward.offset as usize + 4 * 17;
    nan[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    rechecksum(&mut nan);
    std::fs::write(&p0, &nan).unwrap();
    let err = BatchFile::open(&p0).unwrap_err();
    assert!(
        matches!(
            err,
            BatchError::NonFinite {
                column: "reward",
                index: 17,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("non-finite"), "{err}");
    // And regenerated when met in the cache.
    assert_eq!(cache.generate(&cell0, &Silent).unwrap(), p0);
    assert_eq!(std::fs::read(&p0).unwrap(), good);
    std::fs::remove_dir_all(cache.dir()).unwrap();
}

#[test]
fn states_restore_the_recorded_transitions() {
    let cache = Cache::new(temp("states"));
    let path = cache
        .generate(&random_cell("Hopper-v1", 1, 500), &Silent)
        .unwrap();
    let file = BatchFile::open(&path).unwrap();
    let b = file.buffer();
    let mut env = mjenv::make("Hopper-v1").unwrap();
    let d = file.header().dims.state;
    let indices: Vec<usize> = (0..b.len()).step_by(37).collect();
    let mut states = vec![0.0; indices.len() * d];
    file.read_states(&indices, &mut states).unwrap();
    for (k, &i) in indices.iter().enumerate() {
        env.restore_state(&states[k * d..(k + 1) * d], b.t(i) as usize)
            .unwrap();
        let obs: Vec<f32> = env.observation().iter().map(|&x| x as f32).collect();
        assert_eq!(
            obs,
            b.obs(i),
            "transition {i}: restored state ≠ recorded observation"
        );
        let a: Vec<f64> = b.action(i).iter().map(|&x| f64::from(x)).collect();
        let step = env.step(&a);
        let next: Vec<f32> = env.observation().iter().map(|&x| x as f32).collect();
        assert_eq!(
            next,
            b.next_obs(i),
            "transition {i}: replay ≠ recorded next observation"
        );
        assert_eq!(step.reward as f32, b.reward(i));
    }
    std::fs::remove_dir_all(cache.dir()).unwrap();
}

#[test]
fn npz_export_round_trips() {
    let cache = Cache::new(temp("npz"));
    let path = cache
        .generate(&random_cell("Walker2d-v1", 0, 400), &Silent)
        .unwrap();
    let file = BatchFile::open(&path).unwrap();
    let out = cache.dir().join("walker.npz");
    npz::export(&file, &out).unwrap();
    let back = npz::read(&out).unwrap();
    let b = file.buffer();
    assert_eq!(back.obs.dim(), (400, 17));
    assert_eq!(back.action.dim(), (400, 6));
    assert_eq!(back.state.dim(), (400, file.header().dims.state));
    for i in [0, 199, 399] {
        assert_eq!(back.obs.row(i).to_vec(), b.obs(i));
        assert_eq!(back.action.row(i).to_vec(), b.action(i));
        assert_eq!(back.next_obs.row(i).to_vec(), b.next_obs(i));
        assert_eq!(back.reward[i], b.reward(i));
        assert_eq!(back.not_done[i] == 1, b.not_done(i));
        assert_eq!((back.episode[i], back.t[i]), (b.episode(i), b.t(i)));
    }
    assert_eq!(
        back.state.as_slice().unwrap(),
        file.all_states().unwrap().as_slice()
    );
    std::fs::remove_dir_all(cache.dir()).unwrap();
}

#[test]
fn expert_ranking_picks_the_best_final_returns() {
    let finals = [
        (0, 10.0),
        (1, 50.0),
        (2, -3.0),
        (3, 50.0),
        (4, 20.0),
        (5, 49.0),
    ];
    assert_eq!(
        rank_experts(&finals),
        vec![1, 3, 5, 4, 0, 2],
        "best first, ties to the lower seed"
    );
}

#[test]
fn imitation_and_imperfect_batches_use_the_ranked_experts() {
    let cache = Cache::new(temp("experts"));
    let expert = smoke_expert();
    let imitation = |seed| BatchCell {
        env: "Pendulum-v0".into(),
        seed,
        kind: BatchKind::Imitation {
            expert: expert.clone(),
            transitions: 600,
        },
    };
    let imperfect = BatchCell {
        env: "Pendulum-v0".into(),
        seed: 1,
        kind: BatchKind::Imperfect {
            expert: expert.clone(),
            transitions: 3000,
            random_prob: 0.3,
            noise: 0.3,
        },
    };
    let finals: Vec<(u64, f64)> = imitation(0)
        .behavioral_needs()
        .iter()
        .map(|c| (c.seed, cache.behavioral(c, &Silent).unwrap().final_return))
        .collect();
    assert_eq!(finals.len(), 3, "one behavioural run per candidate");
    let ranked = rank_experts(&finals);
    for k in 0..2 {
        let file = BatchFile::open(&cache.generate(&imitation(k), &Silent).unwrap()).unwrap();
        assert_eq!(
            file.header().config["expert_seed"],
            ranked[k as usize],
            "expert {k}"
        );
        assert_eq!(file.header().kind, "imitation");
        assert_eq!(file.buffer().len(), 600);
    }
    // The imperfect batch shares the trainings and takes ≈30% random actions.
    let file = BatchFile::open(&cache.generate(&imperfect, &Silent).unwrap()).unwrap();
    assert_eq!(file.header().config["expert_seed"], ranked[1]);
    let randoms = file.header().config["random_actions"].as_u64().unwrap() as f64;
    let share = randoms / 3000.0;
    assert!((share - 0.3).abs() < 0.03, "random share {share}");
    let behavioral_runs = std::fs::read_dir(cache.dir().join("behavioral"))
        .unwrap()
        .count();
    assert_eq!(
        behavioral_runs,
        2 * 3,
        "a buffer and a policy per candidate, shared by both types"
    );
    // Expert k must exist.
    let bad = BatchCell {
        seed: 2,
        ..imitation(0)
    };
    assert!(
        cache
            .generate(&bad, &Silent)
            .unwrap_err()
            .to_string()
            .contains("seed")
    );
    std::fs::remove_dir_all(cache.dir()).unwrap();
}

/// The concurrent offline agent replays, at every iteration, exactly the
/// prefix a live concurrent agent would have sampled from.
#[test]
fn concurrent_schedule_replay_equals_live_training() {
    let dir = temp("concurrent");
    let cell = BehavioralCell::new("Pendulum-v0", 2, &smoke_behavioral());
    let dims = Dims {
        state_dim: 3,
        action_dim: 1,
        max_action: 2.0,
    };
    let config = BcqConfig {
        vae_hidden: 32,
        ..BcqConfig::default()
    };
    let mut live = Bcq::new(config.clone(), dims, 5).unwrap();
    let mut live_losses: Vec<Vec<u64>> = Vec::new();
    let mut live_prefixes = Vec::new();
    train_behavioral(
        &cell,
        &dir.join("b.bin"),
        &dir.join("b.policy"),
        &Silent,
        &mut |buffer, len| {
            live_prefixes.push((buffer.len() as u64, len));
            for _ in 0..len {
                live_losses.push(
                    live.train(buffer)
                        .iter()
                        .map(|(_, v)| v.to_bits())
                        .collect(),
                );
            }
        },
    )
    .unwrap();
    let file = BatchFile::open(&dir.join("b.bin")).unwrap();
    assert_eq!(
        file.header().schedule,
        live_prefixes,
        "the recorded schedule is what the live agent saw"
    );
    assert_eq!(
        file.header().schedule.iter().map(|s| s.1).sum::<u64>(),
        600,
        "200-step episodes"
    );

    let mut replayed = Bcq::new(config.clone(), dims, 5).unwrap();
    let mut replay_losses = Vec::new();
    replay_concurrent(
        &file.header().schedule,
        file.buffer(),
        &mut replayed,
        0,
        &mut |_, losses| {
            replay_losses.push(losses.iter().map(|(_, v)| v.to_bits()).collect::<Vec<_>>());
        },
    );
    assert_eq!(
        replay_losses, live_losses,
        "replayed losses differ from live ones"
    );

    // Resuming the replay from a checkpoint continues identically.
    let mut first = Bcq::new(config.clone(), dims, 5).unwrap();
    replay_concurrent(
        &file.header().schedule[..1],
        file.buffer(),
        &mut first,
        0,
        &mut |_, _| {},
    );
    let mut resumed = Bcq::new(config, dims, 9).unwrap();
    resumed.restore(&first.checkpoint()).unwrap();
    let mut tail = Vec::new();
    replay_concurrent(
        &file.header().schedule,
        file.buffer(),
        &mut resumed,
        first.iterations(),
        &mut |_, losses| {
            tail.push(losses.iter().map(|(_, v)| v.to_bits()).collect::<Vec<_>>());
        },
    );
    assert_eq!(tail, live_losses[first.iterations() as usize..]);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn impossible_settings_are_errors() {
    let cache = Cache::new(temp("bad"));
    let cases = [
        (random_cell("Hopper-v1", 0, 0), "transitions"),
        (random_cell("Hopper-v7", 0, 10), "unknown env"),
        (
            BatchCell {
                env: "Hopper-v1".into(),
                seed: 0,
                kind: BatchKind::Imperfect {
                    expert: smoke_expert(),
                    transitions: 10,
                    random_prob: 1.5,
                    noise: 0.3,
                },
            },
            "random_prob",
        ),
        (
            BatchCell {
                env: "Hopper-v1".into(),
                seed: 0,
                kind: BatchKind::Final {
                    behavioral: BehavioralConfig {
                        eval_every: 0,
                        ..smoke_behavioral()
                    },
                },
            },
            "eval_every",
        ),
    ];
    for (cell, needle) in cases {
        let err = cache.generate(&cell, &Silent).unwrap_err().to_string();
        assert!(err.contains(needle), "{err}");
    }
    let _ = std::fs::remove_dir_all(cache.dir());
}
