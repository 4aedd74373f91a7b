//! Each task's rules, checked against values computed by hand from the MuJoCo
//! state: rewards, terminals, observation layout, reset noise, time limits.

use mjenv::{
    Env, Fault, HalfCheetah, Hopper, InvertedPendulum, MujocoEnv, MujocoTask, Pendulum, Reacher,
    TASK_NAMES, Walker2d, make,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_action(env: &dyn Env, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let s = env.spec();
    (0..s.act_dim)
        .map(|j| rng.random_range(s.action_low[j]..s.action_high[j]))
        .collect()
}

fn sq(a: &[f64]) -> f64 {
    a.iter().map(|x| x * x).sum()
}

/// Steps `env` with random actions (some beyond the control range, to check the
/// raw action enters the cost) and checks each step with `check(qpos_before,
/// qpos_after, qvel_after, obs, action, step)`.
fn each_step<T: MujocoTask>(
    steps: usize,
    mut check: impl FnMut(&[f64], &[f64], &[f64], &[f64], &[f64], &mjenv::Step),
) {
    let mut env = MujocoEnv::<T>::new().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    env.reset(Some(3));
    for i in 0..steps {
        let mut action = random_action(&env, &mut rng);
        if i % 5 == 0 {
            action.iter_mut().for_each(|a| *a *= 1.5);
        }
        let before = env.qpos().to_vec();
        let step = env.step(&action);
        assert_eq!(step.fault, None);
        check(
            &before,
            env.qpos(),
            env.qvel(),
            env.observation(),
            &action,
            &step,
        );
        if step.done() {
            env.reset(None);
        }
    }
}

fn walker_obs(qpos: &[f64], qvel: &[f64]) -> Vec<f64> {
    qpos[1..]
        .iter()
        .copied()
        .chain(qvel.iter().map(|v| v.clamp(-10.0, 10.0)))
        .collect()
}

#[test]
fn hopper_reward_terminal_and_observation() {
    let dt = 0.002 * 4.0;
    let mut terminals = 0;
    each_step::<Hopper>(3000, |before, qpos, qvel, obs, a, step| {
        let expected = (qpos[0] - before[0]) / dt + 1.0 - 1e-3 * sq(a);
        assert!(
            (step.reward - expected).abs() < 1e-12,
            "{} vs {expected}",
            step.reward
        );
        let state: Vec<f64> = qpos.iter().chain(qvel).copied().collect();
        let healthy = state.iter().all(|s| s.is_finite())
            && state[2..].iter().all(|s| s.abs() < 100.0)
            && qpos[1] > 0.7
            && qpos[2].abs() < 0.2;
        assert_eq!(step.terminal, !healthy);
        terminals += usize::from(step.terminal);
        assert_eq!(obs, walker_obs(qpos, qvel).as_slice());
    });
    assert!(
        terminals > 10,
        "random actions should topple the hopper often"
    );
}

#[test]
fn hopper_terminal_rules_one_by_one() {
    let mut env = MujocoEnv::<Hopper>::new().unwrap();
    let qpos0 = env.model().qpos0().to_vec();
    let zero = [0.0; 3];
    let mut case = |qpos: &[f64], qvel: &[f64]| {
        env.set_state(qpos, qvel);
        env.step(&zero).terminal
    };
    let still = [0.0; 6];
    assert!(!case(&qpos0, &still), "the standing pose is healthy");
    let mut low = qpos0.clone();
    low[1] = 0.6;
    assert!(case(&low, &still), "z below 0.7");
    let mut tilted = qpos0.clone();
    tilted[2] = 0.25;
    assert!(case(&tilted, &still), "|angle| above 0.2");
    let mut tilted_back = qpos0.clone();
    tilted_back[2] = -0.25;
    assert!(case(&tilted_back, &still), "angle below -0.2");
    let mut fast = still;
    fast[4] = 150.0;
    assert!(case(&qpos0, &fast), "|state[2:]| above 100");
    // x (state[0]) and z (state[1]) are outside the |state[2:]| < 100 rule.
    let mut far = qpos0.clone();
    far[0] = 500.0;
    assert!(!case(&far, &still), "x is not bounded");
}

#[test]
fn walker2d_reward_terminal_and_observation() {
    let dt = 0.002 * 4.0;
    let mut terminals = 0;
    each_step::<Walker2d>(3000, |before, qpos, qvel, obs, a, step| {
        let expected = (qpos[0] - before[0]) / dt + 1.0 - 1e-3 * sq(a);
        assert!((step.reward - expected).abs() < 1e-12);
        let (z, angle) = (qpos[1], qpos[2]);
        let healthy = z > 0.8 && z < 2.0 && angle > -1.0 && angle < 1.0;
        assert_eq!(step.terminal, !healthy);
        terminals += usize::from(step.terminal);
        assert_eq!(obs, walker_obs(qpos, qvel).as_slice());
    });
    assert!(terminals > 5);
}

#[test]
fn walker2d_terminal_rules_one_by_one() {
    let mut env = MujocoEnv::<Walker2d>::new().unwrap();
    let qpos0 = env.model().qpos0().to_vec();
    let still = [0.0; 9];
    let zero = [0.0; 6];
    let mut case = |i: usize, v: f64| {
        let mut q = qpos0.clone();
        q[i] = v;
        env.set_state(&q, &still);
        env.step(&zero).terminal
    };
    assert!(!case(2, 0.0));
    assert!(case(1, 0.75), "z below 0.8");
    assert!(case(1, 2.1), "z above 2");
    assert!(case(2, 1.05), "angle above 1");
    assert!(case(2, -1.05), "angle below -1");
    assert!(!case(2, 0.9), "angle within (-1, 1)");
}

#[test]
fn half_cheetah_reward_never_terminal_and_observation() {
    let dt = 0.01 * 5.0;
    each_step::<HalfCheetah>(2000, |before, qpos, qvel, obs, a, step| {
        let expected = (qpos[0] - before[0]) / dt - 0.1 * sq(a);
        assert!((step.reward - expected).abs() < 1e-12);
        assert!(!step.terminal);
        let o: Vec<f64> = qpos[1..].iter().chain(qvel).copied().collect();
        assert_eq!(obs, o.as_slice(), "qvel is not clipped in HalfCheetah-v1");
    });
    // Upside down is not terminal either.
    let mut env = MujocoEnv::<HalfCheetah>::new().unwrap();
    let mut q = env.model().qpos0().to_vec();
    q[2] = std::f64::consts::PI;
    env.set_state(&q, &[0.0; 9]);
    assert!(!env.step(&[0.0; 6]).terminal);
}

/// The fingertip of the two-link arm by hand: links of 0.1 and 0.11 from the
/// base at (0, 0, 0.01); the target's slide joints move it to (qpos[2], qpos[3], 0.01).
fn fingertip_minus_target(qpos: &[f64]) -> [f64; 3] {
    let (q0, q1) = (qpos[0], qpos[1]);
    let fx = 0.1 * q0.cos() + 0.11 * (q0 + q1).cos();
    let fy = 0.1 * q0.sin() + 0.11 * (q0 + q1).sin();
    [fx - qpos[2], fy - qpos[3], 0.0]
}

#[test]
fn reacher_reward_before_the_step_and_observation() {
    let mut count = 0;
    each_step::<Reacher>(1000, |before, qpos, qvel, obs, a, step| {
        let d = fingertip_minus_target(before);
        let expected = -(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() - sq(a);
        assert!(
            (step.reward - expected).abs() < 1e-12,
            "{} vs {expected}",
            step.reward
        );
        assert!(!step.terminal);
        let d = fingertip_minus_target(qpos);
        let o = [
            qpos[0].cos(),
            qpos[1].cos(),
            qpos[0].sin(),
            qpos[1].sin(),
            qpos[2],
            qpos[3],
            qvel[0],
            qvel[1],
            d[0],
            d[1],
            d[2],
        ];
        for (i, (x, y)) in obs.iter().zip(o).enumerate() {
            assert!((x - y).abs() < 1e-12, "obs[{i}] {x} vs {y}");
        }
        count += 1;
    });
    assert_eq!(count, 1000);
}

#[test]
fn inverted_pendulum_reward_and_terminal() {
    let mut terminals = 0;
    each_step::<InvertedPendulum>(2000, |_, qpos, qvel, obs, _, step| {
        assert_eq!(step.reward, 1.0);
        assert_eq!(step.terminal, qpos[1].abs() > 0.2);
        terminals += usize::from(step.terminal);
        let o: Vec<f64> = qpos.iter().chain(qvel).copied().collect();
        assert_eq!(obs, o.as_slice());
    });
    assert!(terminals > 10);
}

#[test]
fn pendulum_hand_worked_step() {
    let mut env = Pendulum::new();
    // θ = 1, θ̇ = 0.5, u = 1.5:
    // cost = 1² + 0.1·0.25 + 0.001·2.25 = 1.02725
    // θ̇' = 0.5 + (−15 sin(1 + π) + 3·1.5)·0.05 = 0.5 + (15 sin 1 + 4.5)·0.05
    //    = 0.5 + (12.622064772118446 + 4.5)·0.05 = 1.3561032386059223
    // θ' = 1 + 1.3561032386059223·0.05 = 1.0678051619302962
    env.restore_state(&[1.0, 0.5], 0).unwrap();
    let step = env.step(&[1.5]);
    assert!((step.reward + 1.02725).abs() < 1e-15);
    assert!((env.qvel()[0] - 1.3561032386059223).abs() < 1e-14);
    assert!((env.qpos()[0] - 1.0678051619302962).abs() < 1e-14);
    let th = 1.0678051619302962_f64;
    let obs = env.observation();
    assert!((obs[0] - th.cos()).abs() < 1e-14 && (obs[1] - th.sin()).abs() < 1e-14);

    // The torque is clipped to ±2 before both the cost and the dynamics:
    // θ = π (hanging), θ̇ = 0, u = 5 → cost = π² + 0.001·4, θ̇' = 6·0.05 = 0.3.
    env.restore_state(&[std::f64::consts::PI, 0.0], 0).unwrap();
    let step = env.step(&[5.0]);
    let pi = std::f64::consts::PI;
    assert!(
        (step.reward + (pi * pi + 0.004)).abs() < 1e-12,
        "{}",
        step.reward
    );
    assert!((env.qvel()[0] - 0.3).abs() < 1e-12);

    // The speed is clipped to ±8 after the position update.
    env.restore_state(&[0.0, 7.9], 0).unwrap();
    env.step(&[2.0]);
    assert_eq!(env.qvel()[0], 8.0);
    assert!((env.qpos()[0] - (7.9 + 6.0 * 0.05) * 0.05).abs() < 1e-12);

    // norm(θ) wraps: θ = 2π − 0.1 costs like −0.1.
    env.restore_state(&[2.0 * pi - 0.1, 0.0], 0).unwrap();
    let step = env.step(&[0.0]);
    assert!((step.reward + 0.01).abs() < 1e-12, "{}", step.reward);
}

#[test]
fn reset_noise_is_within_bounds_and_seeded() {
    // (task, qpos bound, qvel bound) of the uniform noise around qpos0 / zero.
    let cases = [
        ("Hopper-v1", 0.005, 0.005),
        ("Walker2d-v1", 0.005, 0.005),
        ("HalfCheetah-v1", 0.1, f64::INFINITY),
        ("InvertedPendulum-v1", 0.01, 0.01),
    ];
    for (name, qpos_bound, qvel_bound) in cases {
        let mut env = make(name).unwrap();
        // A fresh env, before any reset, is in the model's initial pose.
        let qpos0 = make(name).unwrap().qpos().to_vec();
        let mut max_qvel = 0.0_f64;
        for seed in 0..50 {
            env.reset(Some(seed));
            for (q, q0) in env.qpos().iter().zip(&qpos0) {
                assert!(
                    (q - q0).abs() <= qpos_bound,
                    "{name}: qpos noise {}",
                    q - q0
                );
            }
            for v in env.qvel() {
                assert!(v.abs() <= qvel_bound, "{name}: qvel noise {v}");
                max_qvel = max_qvel.max(v.abs());
            }
        }
        if name == "HalfCheetah-v1" {
            // 0.1·N(0,1) over 50×9 draws: the largest is well above 0.1.
            assert!(
                max_qvel > 0.15 && max_qvel < 0.6,
                "HalfCheetah qvel noise scale: {max_qvel}"
            );
        } else {
            assert!(max_qvel > 0.5 * qvel_bound, "{name}: noise spans its range");
        }
    }

    // Reacher: arm angles ±0.1, goal in [−0.2, 0.2]² (no disc rejection), arm
    // velocities ±0.005, target at rest.
    let mut env = make("Reacher-v1").unwrap();
    let mut corner = false;
    for seed in 0..200 {
        env.reset(Some(seed));
        let (q, v) = (env.qpos(), env.qvel());
        assert!(q[0].abs() <= 0.1 && q[1].abs() <= 0.1);
        assert!(q[2].abs() <= 0.2 && q[3].abs() <= 0.2);
        corner |= q[2].abs() > 0.15 && q[3].abs() > 0.15;
        assert!(v[0].abs() <= 0.005 && v[1].abs() <= 0.005);
        assert_eq!((v[2], v[3]), (0.0, 0.0));
    }
    assert!(corner, "goals reach the square's corners");

    // Pendulum-v0: θ ~ U(−π, π), θ̇ ~ U(−1, 1).
    let mut env = make("Pendulum-v0").unwrap();
    for seed in 0..100 {
        env.reset(Some(seed));
        assert!(env.qpos()[0].abs() <= std::f64::consts::PI && env.qvel()[0].abs() <= 1.0);
    }
}

fn trajectory(name: &str, seed: u64, steps: usize) -> Vec<u64> {
    let mut env = make(name).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out: Vec<u64> = env.reset(Some(seed)).iter().map(|x| x.to_bits()).collect();
    for _ in 0..steps {
        let a = random_action(env.as_ref(), &mut rng);
        let step = env.step(&a);
        out.push(step.reward.to_bits());
        out.extend(env.observation().iter().map(|x| x.to_bits()));
        if step.done() {
            out.extend(env.reset(None).iter().map(|x| x.to_bits()));
        }
    }
    out
}

#[test]
fn same_seed_same_trajectory_different_seeds_differ() {
    for name in TASK_NAMES {
        assert_eq!(trajectory(name, 1, 300), trajectory(name, 1, 300), "{name}");
        assert_ne!(trajectory(name, 1, 300), trajectory(name, 2, 300), "{name}");
    }
    // reset(None) continues the noise stream: consecutive episodes start apart.
    let mut env = make("Hopper-v1").unwrap();
    let a = env.reset(Some(5)).to_vec();
    let b = env.reset(None).to_vec();
    assert_ne!(a, b);
    assert_eq!(env.reset(Some(5)), a.as_slice());
}

#[test]
fn truncation_at_max_steps_is_not_a_terminal() {
    for (name, max_steps) in [
        ("HalfCheetah-v1", 1000),
        ("Reacher-v1", 50),
        ("Pendulum-v0", 200),
    ] {
        let mut env = make(name).unwrap();
        assert_eq!(env.max_steps(), max_steps);
        env.reset(Some(0));
        let zero = vec![0.0; env.spec().act_dim];
        for t in 1..=max_steps {
            let step = env.step(&zero);
            assert!(!step.terminal, "{name} step {t}");
            assert_eq!(step.truncated, t == max_steps, "{name} step {t}");
            assert_eq!(env.t(), t);
        }
    }
}

#[test]
fn non_finite_actions_end_the_episode_without_touching_the_state() {
    for name in TASK_NAMES {
        let mut env = make(name).unwrap();
        env.reset(Some(0));
        let before = env.snapshot();
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut a = vec![0.0; env.spec().act_dim];
            a[0] = bad;
            let step = env.step(&a);
            assert_eq!(step.fault, Some(Fault::NonFiniteAction), "{name}");
            assert!(step.terminal && !step.truncated && step.reward == 0.0);
            assert_eq!(env.snapshot(), before, "{name}: the state must not change");
        }
    }
}

#[test]
fn a_diverging_simulation_is_a_fault_not_a_panic() {
    // A velocity beyond MuJoCo's limit (1e10): MuJoCo warns and resets its data;
    // the env reports the step as a non-finite state.
    let mut env = MujocoEnv::<Hopper>::new().unwrap();
    let qpos0 = env.model().qpos0().to_vec();
    env.set_state(&qpos0, &[0.0, 0.0, 0.0, 1e12, 0.0, 0.0]);
    let step = env.step(&[0.0; 3]);
    assert_eq!(step.fault, Some(Fault::NonFiniteState));
    assert!(step.terminal && step.reward == 0.0);
    // A non-finite state given to restore is refused.
    let mut state = env.snapshot().state;
    state[1] = f64::NAN;
    assert!(env.restore_state(&state, 0).is_err());
    let mut p = Pendulum::new();
    assert!(p.restore_state(&[f64::INFINITY, 0.0], 0).is_err());
    assert!(p.restore_state(&[0.0], 0).is_err(), "wrong length");
}

#[test]
fn specs_match_the_paper_table() {
    let expect = [
        ("Hopper-v1", 11, 3, 0.008, 4, 1000, 1.0),
        ("Walker2d-v1", 17, 6, 0.008, 4, 1000, 1.0),
        ("HalfCheetah-v1", 17, 6, 0.05, 5, 1000, 1.0),
        ("Reacher-v1", 11, 2, 0.02, 2, 50, 1.0),
        ("InvertedPendulum-v1", 4, 1, 0.04, 2, 1000, 3.0),
        ("Pendulum-v0", 3, 1, 0.05, 1, 200, 2.0),
    ];
    for (name, obs, act, dt, skip, max_steps, max_action) in expect {
        let env = make(name).unwrap();
        let s = env.spec();
        assert_eq!(
            (s.obs_dim, s.act_dim, s.frame_skip, s.max_steps),
            (obs, act, skip, max_steps),
            "{name}"
        );
        assert!((s.dt - dt).abs() < 1e-15, "{name}");
        assert_eq!(s.max_action(), max_action, "{name}");
        assert_eq!(env.observation().len(), obs);
    }
    assert!(make("Hopper-v2").is_err_and(|e| e.to_string().contains("unknown env 'Hopper-v2'")));
}
