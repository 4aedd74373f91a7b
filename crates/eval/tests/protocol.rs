//! The evaluation protocol and the run loop on real (smoke-scale) batches.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

use agents::{AgentConfig, BcConfig, Dims};
use batch_gen::{BatchCell, BatchFile, BatchKind, Cache, Silent};
use eval::mcap_log::RunLogReader;
use eval::protocol::{EvalConfig, Evaluator, PairSource};
use eval::run::{Outcome, RunConfig, execute};

/// Runs `config` to its end (no stop, no status), logging to `log` with
/// checkpoints at `ckpt`.
fn run_to_end(config: &RunConfig, log: &std::path::Path, ckpt: &std::path::Path) -> Outcome {
    execute(config, log, ckpt, &AtomicBool::new(false), &mut |_| {}).unwrap()
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("eval-protocol-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn random_batch(cache: &Cache, env: &str, n: u64) -> PathBuf {
    let cell = BatchCell {
        env: env.into(),
        seed: 0,
        kind: BatchKind::Random { transitions: n },
    };
    cache.generate(&cell, &Silent).unwrap()
}

/// InvertedPendulum pays +1 per step, so a rollout of T steps from a restored
/// pair is worth (1 − γ^T)/(1 − γ); here T is counted by replaying the
/// rollout by hand (restore, the batch action, then the policy).
#[test]
fn monte_carlo_value_is_the_discounted_sum_of_a_restored_rollout() {
    let dir = temp("mc");
    let cache = Cache::new(&dir);
    let batch = BatchFile::open(&random_batch(&cache, "InvertedPendulum-v1", 300)).unwrap();
    let gamma = 0.9;
    let config = EvalConfig {
        mc_samples: 1,
        gamma,
        ..EvalConfig::default()
    };
    let dims = Dims {
        state_dim: 4,
        action_dim: 1,
        max_action: 3.0,
    };
    let mut agent = AgentConfig::Bc(BcConfig::default()).build(dims, 0).unwrap();
    let b = batch.buffer();
    let mut lengths = Vec::new();
    for i in [0, 5, 17, 120, 299] {
        let mut evaluator = Evaluator::new("InvertedPendulum-v1", 0, &config).unwrap();
        let mc = evaluator
            .true_value_of(agent.as_mut(), &batch, &[i])
            .unwrap();
        let mut state = vec![0.0; batch.header().dims.state];
        batch.read_states(&[i], &mut state).unwrap();
        let mut env = mjenv::make("InvertedPendulum-v1").unwrap();
        env.restore_state(&state, b.t(i) as usize).unwrap();
        let mut step = env.step(&[f64::from(b.action(i)[0])]);
        let (mut t, mut by_hand, mut w) = (1, step.reward, gamma);
        while !step.done() {
            let obs =
                nn::Matrix::from_vec(1, 4, env.observation().iter().map(|&x| x as f32).collect())
                    .unwrap();
            let a = f64::from(agent.act(&obs).get(0, 0));
            step = env.step(&[a]);
            by_hand += w * step.reward;
            w *= gamma;
            t += 1;
        }
        let closed = (1.0 - gamma.powi(t)) / (1.0 - gamma);
        assert!((by_hand - closed).abs() < 1e-9);
        assert!(
            (mc.mean - closed).abs() < 1e-9,
            "pair {i}: MC {} vs (1-γ^T)/(1-γ) = {closed}, T = {t}",
            mc.mean
        );
        assert_eq!(mc.env_steps, t as usize);
        lengths.push(t);
    }
    assert!(
        lengths.iter().any(|&t| t > 1),
        "some rollout goes beyond the batch action: {lengths:?}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

fn smoke_eval() -> EvalConfig {
    EvalConfig {
        every: 200,
        episodes: 2,
        value_every: 100,
        value_samples: 20,
        mc_samples: 5,
        gamma: 0.99,
        loss_every: 100,
        ..EvalConfig::default()
    }
}

fn run_config(batch: PathBuf) -> RunConfig {
    RunConfig {
        env: "Pendulum-v0".into(),
        batch_kind: "random".into(),
        batch,
        label: "BC".into(),
        agent: AgentConfig::Bc(BcConfig::default()),
        seed: 3,
        iterations: 600,
        eval: smoke_eval(),
    }
}

#[test]
fn cadences_and_counts_are_as_configured() {
    let dir = temp("cadence");
    let cache = Cache::new(dir.join("batches"));
    let config = run_config(random_batch(&cache, "Pendulum-v0", 1000));
    let (log, ckpt) = (dir.join("run.mcap"), dir.join("run.ckpt"));
    let mut statuses = 0;
    let outcome = execute(&config, &log, &ckpt, &AtomicBool::new(false), &mut |_| {
        statuses += 1
    })
    .unwrap();
    assert_eq!(outcome, Outcome::Finished);
    assert_eq!(statuses, 600);
    assert!(!ckpt.exists(), "a finished run leaves no checkpoint");
    let r = RunLogReader::open(&log).unwrap();
    assert!(r.finished);
    let its = |v: Vec<u64>| v;
    assert_eq!(
        its(r.eval_return.iter().map(|e| e.iteration).collect()),
        vec![0, 200, 400, 600]
    );
    assert!(r.eval_return.iter().all(|e| e.returns.len() == 2));
    assert_eq!(
        its(r.true_value.iter().map(|e| e.iteration).collect()),
        vec![0, 200, 400, 600]
    );
    assert!(r.true_value.iter().all(|e| e.n == 5));
    assert_eq!(
        its(r.value_estimate.iter().map(|e| e.iteration).collect()),
        vec![0, 100, 200, 300, 400, 500, 600]
    );
    assert!(
        r.value_estimate.iter().all(|e| e.q_mean.is_nan()),
        "BC has no critic"
    );
    assert_eq!(
        its(r.train_loss.iter().map(|e| e.iteration).collect()),
        vec![100, 200, 300, 400, 500, 600]
    );
    assert!(r.train_loss.iter().all(|e| e.losses.contains_key("bc")));
    assert_eq!(r.batch_info.len(), 1);
    assert_eq!(r.batch_info[0].transitions, 1000);
    std::fs::remove_dir_all(&dir).unwrap();
}

fn payloads(path: &std::path::Path) -> String {
    let r = RunLogReader::open(path).unwrap();
    format!(
        "{:?}\n{:?}\n{:?}\n{:?}\n{:?}",
        r.eval_return, r.value_estimate, r.true_value, r.train_loss, r.batch_info
    )
}

#[test]
fn a_stopped_run_resumes_to_the_same_metrics() {
    let dir = temp("resume");
    let cache = Cache::new(dir.join("batches"));
    let mut config = run_config(random_batch(&cache, "Pendulum-v0", 1000));
    config.agent = AgentConfig::parse("DDPG", serde_json::json!({})).unwrap();
    let whole = dir.join("whole.mcap");
    run_to_end(&config, &whole, &dir.join("whole.ckpt"));

    let (log, ckpt) = (dir.join("part.mcap"), dir.join("part.ckpt"));
    let stop = AtomicBool::new(false);
    let outcome = execute(&config, &log, &ckpt, &stop, &mut |s| {
        if s.iteration == 333 {
            stop.store(true, Ordering::Relaxed);
        }
    })
    .unwrap();
    assert_eq!(outcome, Outcome::Stopped);
    assert!(ckpt.exists());
    assert!(!RunLogReader::open(&log).unwrap().finished);
    assert_eq!(run_to_end(&config, &log, &ckpt), Outcome::Finished);
    assert_eq!(
        payloads(&log),
        payloads(&whole),
        "a resumed run's metrics differ"
    );

    // A checkpoint cut short is moved aside and the run starts again from
    // iteration 0, to the same metrics.
    let stop = AtomicBool::new(false);
    let (log, ckpt) = (dir.join("cut.mcap"), dir.join("cut.ckpt"));
    execute(&config, &log, &ckpt, &stop, &mut |s| {
        if s.iteration == 333 {
            stop.store(true, Ordering::Relaxed);
        }
    })
    .unwrap();
    let len = std::fs::metadata(&ckpt).unwrap().len();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&ckpt)
        .unwrap()
        .set_len(len / 2)
        .unwrap();
    assert_eq!(run_to_end(&config, &log, &ckpt), Outcome::Finished);
    assert!(dir.join("cut.ckpt.corrupt").is_file());
    assert_eq!(
        payloads(&log),
        payloads(&whole),
        "a restarted run's metrics differ"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// On a concurrent batch an offline DDPG seeded like the behavioural agent
/// would be that agent, retrained on the same schedule: the paper's is a
/// second, independently initialised agent. Its first evaluation (before any
/// training) must not be the behavioural agent's.
#[test]
fn an_offline_ddpg_on_a_concurrent_batch_is_not_the_behavioural_agent() {
    use agents::DdpgConfig;
    use batch_gen::BehavioralConfig;
    let dir = temp("offline-ddpg");
    let cache = Cache::new(dir.join("batches"));
    let behavioral = BehavioralConfig {
        steps: 600,
        start_steps: Some(200),
        eval_every: 200,
        eval_episodes: 2,
        ..Default::default()
    };
    let seed = 1;
    let cell = BatchCell {
        env: "Pendulum-v0".into(),
        seed,
        kind: BatchKind::Concurrent { behavioral },
    };
    let batch = cache.generate(&cell, &Silent).unwrap();
    let config = RunConfig {
        batch_kind: "concurrent".into(),
        label: "DDPG".into(),
        agent: AgentConfig::Ddpg(DdpgConfig::default()),
        seed,
        eval: EvalConfig {
            every: 200,
            ..smoke_eval()
        },
        ..run_config(batch)
    };
    assert_ne!(eval::run::agent_seed(&config.agent, seed), seed);
    let log = dir.join("run.mcap");
    run_to_end(&config, &log, &dir.join("run.ckpt"));
    let r = RunLogReader::open(&log).unwrap();
    assert_eq!(r.behavioral_return[0].iteration, 0);
    assert_eq!(r.eval_return[0].iteration, 0);
    assert_ne!(
        r.eval_return[0].mean, r.behavioral_return[0].mean,
        "the offline agent starts as the behavioural agent"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A small concurrent Pendulum batch: 3 episodes of 200 steps.
fn concurrent_batch(cache: &Cache, seed: u64) -> PathBuf {
    let behavioral = batch_gen::BehavioralConfig {
        steps: 600,
        start_steps: Some(200),
        eval_every: 200,
        eval_episodes: 2,
        ..Default::default()
    };
    let cell = BatchCell {
        env: "Pendulum-v0".into(),
        seed,
        kind: BatchKind::Concurrent { behavioral },
    };
    cache.generate(&cell, &Silent).unwrap()
}

/// With `pairs = "seen"` the value estimate and the true value at iteration
/// 0 of a concurrent run are drawn from the first episode's transitions,
/// what the first iterations train on; by default from the whole buffer.
/// Both are replayed here by hand, in the run's order of draws.
#[test]
fn on_a_concurrent_batch_seen_pairs_come_from_the_trained_prefix() {
    use agents::DdpgConfig;
    let dir = temp("seen-pairs");
    let cache = Cache::new(dir.join("batches"));
    let path = concurrent_batch(&cache, 2);
    let batch = BatchFile::open(&path).unwrap();
    let first = batch.header().schedule[0].0 as usize;
    assert!(first > 0 && first < batch.buffer().len(), "{first}");
    let dims = Dims {
        state_dim: 3,
        action_dim: 1,
        max_action: 2.0,
    };
    for (pairs, len) in [
        (PairSource::Seen, first),
        (PairSource::Batch, batch.buffer().len()),
    ] {
        let config = RunConfig {
            batch_kind: "concurrent".into(),
            label: "DDPG".into(),
            agent: AgentConfig::Ddpg(DdpgConfig::default()),
            seed: 2,
            eval: EvalConfig {
                pairs,
                ..smoke_eval()
            },
            ..run_config(path.clone())
        };
        let log = dir.join(format!("{pairs:?}.mcap"));
        run_to_end(&config, &log, &dir.join("run.ckpt"));
        let r = RunLogReader::open(&log).unwrap();
        let seed = eval::run::agent_seed(&config.agent, config.seed);
        let mut agent = config.agent.build(dims, seed).unwrap();
        let mut evaluator = Evaluator::new("Pendulum-v0", config.seed, &config.eval).unwrap();
        evaluator.returns(agent.as_mut());
        let mc = evaluator.true_value(agent.as_mut(), &batch, len).unwrap();
        let q = evaluator
            .value_estimate(agent.as_mut(), &batch, len)
            .unwrap();
        assert_eq!(r.true_value[0].mc_mean, mc.mean, "{pairs:?}");
        assert_eq!(r.value_estimate[0].q_mean, q, "{pairs:?}");
        // The other source's pairs give other numbers: the check has power.
        let other = if len == first {
            batch.buffer().len()
        } else {
            first
        };
        let mut evaluator = Evaluator::new("Pendulum-v0", config.seed, &config.eval).unwrap();
        evaluator.returns(agent.as_mut());
        let mc_other = evaluator.true_value(agent.as_mut(), &batch, other).unwrap();
        assert_ne!(r.true_value[0].mc_mean, mc_other.mean, "{pairs:?}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
