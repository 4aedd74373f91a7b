//! Snapshots: restoring a stored state and replaying the same actions gives
//! bit-identical observations and rewards, in the same env and in a fresh one;
//! and the stored subset of MuJoCo's state is all the physics needs.

use mjenv::{Env, TASK_NAMES, VecEnv, make};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn actions(env: &dyn Env, n: usize, seed: u64) -> Vec<Vec<f64>> {
    let s = env.spec();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            (0..s.act_dim)
                .map(|j| rng.random_range(s.action_low[j]..s.action_high[j]))
                .collect()
        })
        .collect()
}

/// Panics with the first differing position, not the whole trajectory.
fn assert_same(replay: &[u64], original: &[u64], what: &str) {
    assert_eq!(replay.len(), original.len(), "{what}: lengths");
    if let Some(i) = replay.iter().zip(original).position(|(a, b)| a != b) {
        panic!(
            "{what}: replay differs from the original at value {i} of {}",
            original.len()
        );
    }
}

/// Observations and rewards (as bits) and step flags of a run of `actions`.
fn run(env: &mut dyn Env, actions: &[Vec<f64>]) -> Vec<u64> {
    let mut out = Vec::new();
    for a in actions {
        let step = env.step(a);
        assert_eq!(step.fault, None);
        out.push(step.reward.to_bits());
        out.push(u64::from(step.terminal) | u64::from(step.truncated) << 1);
        out.push(env.t() as u64);
        out.extend(env.observation().iter().map(|x| x.to_bits()));
    }
    out
}

#[test]
fn snapshot_run_300_restore_run_again_is_bit_identical() {
    for name in TASK_NAMES {
        let mut env = make(name).unwrap();
        env.reset(Some(11));
        let warmup = actions(env.as_ref(), 40, 1);
        run(env.as_mut(), &warmup);
        let snapshot = env.snapshot();
        assert_eq!(snapshot.t, 40);
        assert_eq!(snapshot.state.len(), env.state_size());

        // Past terminals and time limits the physics simply goes on, which is
        // what a replay must reproduce too.
        let acts = actions(env.as_ref(), 300, 2);
        let first = run(env.as_mut(), &acts);

        env.restore(&snapshot).unwrap();
        assert_eq!(env.t(), 40);
        assert_same(
            &run(env.as_mut(), &acts),
            &first,
            &format!("{name}: same env"),
        );

        let mut fresh = make(name).unwrap();
        fresh.restore(&snapshot).unwrap();
        assert_same(
            &run(fresh.as_mut(), &acts),
            &first,
            &format!("{name}: fresh env"),
        );
    }
}

#[test]
fn restored_observation_equals_the_original() {
    for name in TASK_NAMES {
        let mut env = make(name).unwrap();
        env.reset(Some(4));
        let acts = actions(env.as_ref(), 17, 9);
        run(env.as_mut(), &acts);
        let (snapshot, obs) = (env.snapshot(), env.observation().to_vec());
        let mut fresh = make(name).unwrap();
        fresh.restore(&snapshot).unwrap();
        assert_eq!(fresh.observation(), obs.as_slice(), "{name}");
        assert_eq!(fresh.qpos(), env.qpos());
        assert_eq!(fresh.qvel(), env.qvel());
    }
}

#[test]
fn vec_env_steps_each_instance_as_alone() {
    let name = "Hopper-v1";
    let n = 4;
    let mut venv = VecEnv::new(name, n).unwrap();
    let mut singles: Vec<_> = (0..n).map(|_| make(name).unwrap()).collect();
    for (i, single) in singles.iter_mut().enumerate() {
        venv.reset(i, Some(i as u64));
        single.reset(Some(i as u64));
    }
    let (a, d) = (venv.spec().act_dim, venv.spec().obs_dim);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut finished = 0;
    while venv.any_active() {
        let acts: Vec<f64> = (0..n * a).map(|_| rng.random_range(-1.0..1.0)).collect();
        let active = venv.active().to_vec();
        let steps = venv.step(&acts).to_vec();
        for i in 0..n {
            match (active[i], steps[i]) {
                (true, Some(step)) => {
                    let alone = singles[i].step(&acts[i * a..(i + 1) * a]);
                    assert_eq!(step, alone);
                    assert_eq!(
                        &venv.observations()[i * d..(i + 1) * d],
                        singles[i].observation()
                    );
                    finished += usize::from(step.done());
                    assert_eq!(venv.active()[i], !step.done());
                }
                (false, None) => {}
                other => panic!("instance {i}: {other:?}"),
            }
        }
    }
    assert_eq!(finished, n);
    // Restoring activates an instance at the stored state.
    let snap = singles[0].snapshot();
    venv.restore(2, &snap.state, snap.t).unwrap();
    assert_eq!(venv.active(), &[false, false, true, false]);
    assert_eq!(&venv.observations()[2 * d..3 * d], singles[0].observation());
    assert!(venv.restore(1, &[0.0; 3], 0).is_err());
    assert!(!venv.active()[1]);
}

#[test]
fn a_state_captured_right_after_reset_replays_bit_identically() {
    for name in TASK_NAMES {
        let mut env = make(name).unwrap();
        env.reset(Some(3));
        let snapshot = env.snapshot();
        let acts = actions(env.as_ref(), 20, 4);
        let first = run(env.as_mut(), &acts);
        let mut fresh = make(name).unwrap();
        fresh.restore(&snapshot).unwrap();
        assert_same(
            &run(fresh.as_mut(), &acts),
            &first,
            &format!("{name}: fresh env after reset"),
        );
    }
}
