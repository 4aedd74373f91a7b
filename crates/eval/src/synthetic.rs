//! A made-up but plausible results dir, for testing `inspect` and `plot`
//! without training anything.

use crate::mcap_log::{
    BatchInfo, EvalReturn, LogError, RunLog, RunMeta, TrainLoss, TrueValue, ValueEstimate,
};
use serde_json::json;
use std::collections::BTreeMap;
use std::path::Path;

/// What [`write_synthetic_results`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticResults {
    /// Environment names.
    pub envs: Vec<String>,
    /// Batch names, in the paper's order.
    pub batches: Vec<String>,
    /// Agent names, in the paper's order.
    pub agents: Vec<String>,
    /// Seeds of every run.
    pub seeds: Vec<u64>,
    /// The one run left unfinished, as (env, batch, agent, seed).
    pub unfinished: (String, String, String, u64),
    /// Last training iteration of the finished runs.
    pub iterations: u64,
}

/// Deterministic noise in [-1, 1] from a key (splitmix64).
fn noise(key: &str, i: u64) -> f64 {
    let mut h: u64 = 0x9E37_79B9_7F4A_7C15 ^ i.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    for b in key.bytes() {
        h = (h ^ u64::from(b)).wrapping_mul(0x94D0_49BB_1331_11EB);
    }
    h ^= h >> 31;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 29;
    (h >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
}

/// Writes `dir/runs/<env>/<batch>/<agent>/seed<k>.mcap` for 2 envs
/// (`HalfCheetah`, `Hopper`) × 2 batches (`final`, `imitation`) × 2 agents
/// (`bcq`, `ddpg`) × seeds 0–2, evaluated every 5000 iterations up to
/// 300 000 with value estimates every 2500. BCQ learns to about the
/// behavioural return with an accurate value estimate; DDPG learns poorly on
/// `final` and fails on `imitation`, where its value estimate diverges
/// exponentially (to ~1e6) while the true value stays small.
/// `HalfCheetah/final/ddpg/seed2.mcap` is left unfinished at iteration
/// 150 000, as a killed run would leave it.
pub fn write_synthetic_results(dir: &Path) -> Result<SyntheticResults, LogError> {
    let envs = ["HalfCheetah", "Hopper"];
    let batches = ["final", "imitation"];
    let agents = ["bcq", "ddpg"];
    let seeds = [0u64, 1, 2];
    let iterations = 300_000u64;
    let unfinished = ("HalfCheetah", "final", "ddpg", 2u64);
    for env in envs {
        for batch in batches {
            // Behavioural return of the batch and true value scale.
            let behavioral = match (env, batch) {
                ("Hopper", "final") => 1100.0,
                ("Hopper", _) => 3200.0,
                (_, "final") => 4200.0,
                _ => 5800.0,
            };
            let v_true = behavioral / 10.0;
            for agent in agents {
                for seed in seeds {
                    let key = format!("{env}/{batch}/{agent}/{seed}");
                    let path = dir
                        .join("runs")
                        .join(env)
                        .join(batch)
                        .join(agent)
                        .join(format!("seed{seed}.mcap"));
                    let meta = RunMeta {
                        config: json!({
                            "env": env, "batch": batch, "agent": agent, "seed": seed,
                            "iterations": iterations, "eval_every": 5000, "value_every": 2500,
                            "gamma": 0.99, "tau": 0.005,
                        }),
                        crate_version: env!("CARGO_PKG_VERSION").into(),
                        batch_hash: format!("synthetic-{env}-{batch}-{seed}"),
                        seed,
                        extra: BTreeMap::from([
                            ("env".to_string(), env.to_string()),
                            ("batch".to_string(), batch.to_string()),
                            ("agent".to_string(), agent.to_string()),
                        ]),
                    };
                    let mut log = RunLog::create(&path, &meta)?;
                    // The batch (and so its return) is shared by every agent of a seed.
                    let seed_b =
                        behavioral * (1.0 + 0.03 * noise(&format!("{env}/{batch}/{seed}"), 1));
                    log.log(&BatchInfo {
                        iteration: 0,
                        transitions: 1_000_000,
                        episodes: 1000
                            + (noise(&format!("{env}/{batch}/{seed}"), 2).abs() * 500.0) as u64,
                        mean_episode_return: seed_b,
                    })?;
                    let stop = if (env, batch, agent, seed) == unfinished {
                        iterations / 2
                    } else {
                        iterations
                    };
                    let skill = 1.0 + 0.08 * noise(&key, 3);
                    for it in (0..=stop).step_by(2500) {
                        let t = it as f64;
                        let learn = 1.0 - libm::exp(-t / 40_000.0);
                        let (q, v) = match (agent, batch) {
                            ("bcq", _) => (
                                v_true * learn * (1.05 + 0.05 * noise(&key, it + 7)),
                                v_true * learn * skill,
                            ),
                            (_, "final") => (
                                v_true * learn * (1.8 + 0.4 * noise(&key, 11)),
                                0.4 * v_true * learn * skill,
                            ),
                            _ => (
                                v_true * libm::expm1(t / (30_000.0 * skill)) * 0.5,
                                0.02 * v_true * (1.0 + noise(&key, it + 5)),
                            ),
                        };
                        log.log(&ValueEstimate {
                            iteration: it,
                            q_mean: q,
                        })?;
                        if it % 5000 != 0 {
                            continue;
                        }
                        let mean_ret = match (agent, batch) {
                            ("bcq", _) => seed_b * learn * skill * (1.0 + 0.04 * noise(&key, it)),
                            (_, "final") => {
                                seed_b * learn * 0.45 * skill * (1.0 + 0.25 * noise(&key, it))
                            }
                            _ => -50.0 + 150.0 * noise(&key, it),
                        };
                        let returns: Vec<f64> = (0..10)
                            .map(|e| mean_ret + 0.05 * mean_ret.abs() * noise(&key, it * 10 + e))
                            .collect();
                        let mean = returns.iter().sum::<f64>() / 10.0;
                        let std = (returns.iter().map(|r| (r - mean) * (r - mean)).sum::<f64>()
                            / 10.0)
                            .sqrt();
                        log.log(&EvalReturn {
                            iteration: it,
                            mean,
                            std,
                            returns,
                        })?;
                        log.log(&TrueValue {
                            iteration: it,
                            mc_mean: v,
                            mc_std: 0.1 * v.abs(),
                            n: 100,
                        })?;
                        log.log(&TrainLoss {
                            iteration: it,
                            losses: BTreeMap::from([
                                ("critic".to_string(), 10.0 / (1.0 + t / 1e4)),
                                ("actor".to_string(), -q),
                            ]),
                        })?;
                        log.flush()?;
                    }
                    if (env, batch, agent, seed) != unfinished {
                        log.finish()?;
                    }
                }
            }
        }
    }
    let strings = |xs: &[&str]| xs.iter().map(|s| s.to_string()).collect();
    Ok(SyntheticResults {
        envs: strings(&envs),
        batches: strings(&batches),
        agents: strings(&agents),
        seeds: seeds.to_vec(),
        unfinished: (
            unfinished.0.into(),
            unfinished.1.into(),
            unfinished.2.into(),
            unfinished.3,
        ),
        iterations,
    })
}
