//! Each task's rules, checked against values computed by hand from the MuJoCo
//! state: rewards, terminals, observation layout, reset noise, time limits.

use mjenv::{
    AntV5, Env, Fault, HalfCheetah, Hopper, HopperV5, InvertedPendulum, InvertedPendulumV5,
    MujocoEnv, MujocoTask, Pendulum, Reacher, ReacherV5, TASK_NAMES, Walker2d, Walker2dV5, make,
};
use mujoco_rs::prelude::MjtObjBase;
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
        ("HalfCheetah-v5", 1000),
        ("Reacher-v5", 50),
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
        // Gymnasium 1.4.0's v5 defaults (SPEC.md §3c).
        ("Hopper-v5", 11, 3, 0.008, 4, 1000, 1.0),
        ("Walker2d-v5", 17, 6, 0.008, 4, 1000, 1.0),
        ("HalfCheetah-v5", 17, 6, 0.05, 5, 1000, 1.0),
        ("Ant-v5", 105, 8, 0.05, 5, 1000, 1.0),
        ("Reacher-v5", 10, 2, 0.02, 2, 50, 1.0),
        ("InvertedPendulum-v5", 4, 1, 0.04, 2, 1000, 3.0),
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
    assert!(make("Ant-v1").is_err(), "there is no Ant-v1");
}

// Gymnasium v5 tasks (SPEC.md §3c). Their bits are pinned against Gymnasium's
// own `env.step` by `gym_v5_reference.rs`; here their rules are checked by hand.

#[test]
fn hopper_v5_healthy_reward_only_while_healthy() {
    let dt = 0.002 * 4.0;
    let (mut terminals, mut healthy_steps) = (0, 0);
    each_step::<HopperV5>(3000, |before, qpos, qvel, obs, a, step| {
        let state: Vec<f64> = qpos.iter().chain(qvel).copied().collect();
        let healthy =
            state[2..].iter().all(|s| s.abs() < 100.0) && qpos[1] > 0.7 && qpos[2].abs() < 0.2;
        let bonus = if healthy { 1.0 } else { 0.0 };
        let expected = (qpos[0] - before[0]) / dt + bonus - 1e-3 * sq(a);
        assert!(
            (step.reward - expected).abs() < 1e-12,
            "{} vs {expected}",
            step.reward
        );
        assert_eq!(step.terminal, !healthy);
        terminals += usize::from(step.terminal);
        healthy_steps += usize::from(healthy);
        assert_eq!(obs, walker_obs(qpos, qvel).as_slice());
    });
    assert!(terminals > 10 && healthy_steps > 1000);
}

#[test]
fn hopper_v5_terminal_rules_one_by_one() {
    let mut env = MujocoEnv::<HopperV5>::new().unwrap();
    let qpos0 = env.model().qpos0().to_vec();
    let mut case = |qpos: &[f64], qvel: &[f64]| {
        env.set_state(qpos, qvel);
        let x = env.qpos()[0];
        let step = env.step(&[0.0; 3]);
        // Zero action: the reward is Δx/dt plus the bonus, if any.
        let bonus = step.reward - (env.qpos()[0] - x) / 0.008;
        assert!(bonus.abs() < 1e-9 || (bonus - 1.0).abs() < 1e-9, "{bonus}");
        assert_eq!(
            step.terminal,
            bonus < 0.5,
            "no bonus exactly when unhealthy"
        );
        step.terminal
    };
    let still = [0.0; 6];
    assert!(!case(&qpos0, &still), "the standing pose is healthy");
    let mut low = qpos0.clone();
    low[1] = 0.6;
    assert!(case(&low, &still), "z below 0.7");
    for angle in [0.25, -0.25] {
        let mut tilted = qpos0.clone();
        tilted[2] = angle;
        assert!(case(&tilted, &still), "|angle| above 0.2");
    }
    let mut fast = still;
    fast[4] = 150.0;
    assert!(case(&qpos0, &fast), "|state[2:]| above 100");
    let mut far = qpos0.clone();
    far[0] = 500.0;
    assert!(!case(&far, &still), "x is not bounded");
}

#[test]
fn walker2d_v5_runs_on_the_v5_model_and_rewards_health_only_while_healthy() {
    let env = MujocoEnv::<Walker2dV5>::new().unwrap();
    let model = env.model();
    for foot in ["foot_geom", "foot_left_geom"] {
        let id = model.name_to_id(MjtObjBase::mjOBJ_GEOM, foot).unwrap();
        assert_eq!(model.geom_friction()[id][0], 1.9, "walker2d_v5.xml: {foot}");
    }
    let v1 = MujocoEnv::<Walker2d>::new().unwrap();
    let id = v1
        .model()
        .name_to_id(MjtObjBase::mjOBJ_GEOM, "foot_geom")
        .unwrap();
    assert_eq!(
        v1.model().geom_friction()[id][0],
        0.9,
        "v1 keeps walker2d.xml"
    );

    let dt = 0.002 * 4.0;
    let mut terminals = 0;
    each_step::<Walker2dV5>(3000, |before, qpos, qvel, obs, a, step| {
        let (z, angle) = (qpos[1], qpos[2]);
        let healthy = z > 0.8 && z < 2.0 && angle > -1.0 && angle < 1.0;
        let bonus = if healthy { 1.0 } else { 0.0 };
        let expected = (qpos[0] - before[0]) / dt + bonus - 1e-3 * sq(a);
        assert!((step.reward - expected).abs() < 1e-12);
        assert_eq!(step.terminal, !healthy);
        terminals += usize::from(step.terminal);
        assert_eq!(obs, walker_obs(qpos, qvel).as_slice());
    });
    assert!(terminals > 5);
}

#[test]
fn half_cheetah_v5_is_half_cheetah_v1_under_its_new_name() {
    // Same model, frame skip, reward, observation, reset noise and time limit:
    // from the same seed the two give the same bits.
    for seed in [1, 2] {
        let v1 = trajectory("HalfCheetah-v1", seed, 1200);
        assert_eq!(trajectory("HalfCheetah-v5", seed, 1200), v1);
    }
}

#[test]
fn ant_v5_reward_terminal_and_observation_with_contact_forces() {
    let mut env = MujocoEnv::<AntV5>::new().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let dt = 0.01 * 5.0;
    let obs = env.reset(Some(3));
    assert!(
        obs[27..].iter().all(|f| *f == 0.0),
        "no contact forces after a reset (mj_forward does not compute them)"
    );
    let (mut touching, mut clipped, mut terminals) = (0, 0, 0);
    for _ in 0..2000 {
        let action = random_action(&env, &mut rng);
        let x_before = env.data().xpos()[1][0];
        let step = env.step(&action);
        assert_eq!(step.fault, None);
        let (qpos, qvel, data) = (env.qpos(), env.qvel(), env.data());
        let forces: Vec<f64> = data
            .cfrc_ext()
            .as_flattened()
            .iter()
            .map(|f| f.clamp(-1.0, 1.0))
            .collect();
        assert!(forces[..6].iter().all(|f| *f == 0.0), "the world's row");
        let healthy =
            qpos.iter().chain(qvel).all(|s| s.is_finite()) && (0.2..=1.0).contains(&qpos[2]);
        let bonus = if healthy { 1.0 } else { 0.0 };
        let expected =
            (data.xpos()[1][0] - x_before) / dt + bonus - 0.5 * sq(&action) - 5e-4 * sq(&forces);
        assert!(
            (step.reward - expected).abs() < 1e-12,
            "{} vs {expected}",
            step.reward
        );
        assert_eq!(step.terminal, !healthy);
        let o: Vec<f64> = qpos[2..]
            .iter()
            .chain(qvel)
            .chain(&forces[6..])
            .copied()
            .collect();
        assert_eq!(env.observation(), o.as_slice());
        touching += usize::from(forces.iter().any(|f| *f != 0.0));
        clipped += forces.iter().filter(|f| f.abs() == 1.0).count();
        terminals += usize::from(step.terminal);
        if step.done() {
            env.reset(None);
        }
    }
    assert!(touching > 300, "the feet touch the floor: {touching}");
    assert!(
        clipped > 1000,
        "contact forces reach the clip range: {clipped}"
    );
    assert!(
        terminals > 0,
        "random actions make the ant jump or flip now and then"
    );
}

#[test]
fn ant_v5_leaving_the_health_band_ends_the_episode() {
    let mut env = MujocoEnv::<AntV5>::new().unwrap();
    let qpos0 = env.model().qpos0().to_vec();
    let mut case = |z: f64| {
        let mut q = qpos0.clone();
        q[2] = z;
        env.set_state(&q, &[0.0; 14]);
        let step = env.step(&[0.0; 8]);
        (step.terminal, env.qpos()[2])
    };
    let (terminal, z) = case(0.9);
    assert!(!terminal && z < 1.0, "z {z} within [0.2, 1]");
    let (terminal, z) = case(1.5);
    assert!(terminal && z > 1.0, "z {z} above 1");
}

#[test]
fn reacher_v5_reward_after_the_step_and_observation() {
    // Gymnasium reads the body positions as `mj_step` left them (RK4's last
    // stage: near the new state, not the old one) after the physics steps.
    let mut env = MujocoEnv::<ReacherV5>::new().unwrap();
    let model = env.model();
    let body = |name| model.name_to_id(MjtObjBase::mjOBJ_BODY, name).unwrap();
    let (fingertip, target) = (body("fingertip"), body("target"));
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    env.reset(Some(3));
    let (mut nearer_after, mut steps) = (0, 0);
    while steps < 1000 {
        let mut action = random_action(&env, &mut rng);
        if steps % 5 == 0 {
            action.iter_mut().for_each(|a| *a *= 1.5);
        }
        let before = env.qpos().to_vec();
        let step = env.step(&action);
        let (qpos, qvel, xpos) = (env.qpos(), env.qvel(), env.data().xpos());
        let d: Vec<f64> = (0..3)
            .map(|k| xpos[fingertip][k] - xpos[target][k])
            .collect();
        let distance = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        assert!((step.reward - (-distance - sq(&action))).abs() < 1e-12);
        assert!(!step.terminal);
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
        ];
        assert_eq!(env.observation(), o.as_slice());
        let by_hand = |q: &[f64]| {
            fingertip_minus_target(q)
                .iter()
                .zip(&d)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        };
        // Up to ~1e-3 off the new state's at the arm's top speeds (30 rad/s).
        assert!(by_hand(qpos) < 5e-3, "{} at qvel {qvel:?}", by_hand(qpos));
        nearer_after += usize::from(by_hand(qpos) < by_hand(&before));
        steps += 1;
        if step.done() {
            env.reset(None);
        }
    }
    assert!(nearer_after > 950, "{nearer_after}");
}

#[test]
fn inverted_pendulum_v5_terminating_step_is_rewarded_zero() {
    let mut terminals = 0;
    each_step::<InvertedPendulumV5>(2000, |_, qpos, qvel, obs, _, step| {
        assert_eq!(step.terminal, qpos[1].abs() > 0.2);
        assert_eq!(step.reward, if step.terminal { 0.0 } else { 1.0 });
        terminals += usize::from(step.terminal);
        let o: Vec<f64> = qpos.iter().chain(qvel).copied().collect();
        assert_eq!(obs, o.as_slice());
    });
    assert!(terminals > 10);
}

/// Gymnasium's reset noise, one distribution per part of the state.
#[derive(Clone, Copy, Debug)]
enum Noise {
    /// `np_random.uniform(-s, s)`.
    Uniform(f64),
    /// `s * np_random.standard_normal()`.
    Normal(f64),
}

/// Checks that `samples` come from `noise`: the bounds, the variance (s²/3 or
/// s²) and the kurtosis (1.8 for a uniform, 3 for a normal) tell the scale and
/// the kind of distribution apart.
fn assert_distribution(what: &str, samples: &[f64], noise: Noise) {
    let n = samples.len() as f64;
    let mean = samples.iter().sum::<f64>() / n;
    let var = samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    let kurtosis = samples.iter().map(|x| (x - mean).powi(4)).sum::<f64>() / n / (var * var);
    let max = samples.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
    let (scale, expected_var) = match noise {
        Noise::Uniform(s) => (s, s * s / 3.0),
        Noise::Normal(s) => (s, s * s),
    };
    assert!(
        (var / expected_var - 1.0).abs() < 0.06,
        "{what}: variance {var:e} for {noise:?}"
    );
    assert!(mean.abs() < 0.05 * scale, "{what}: mean {mean:e}");
    match noise {
        Noise::Uniform(s) => {
            assert!(max <= s && max > 0.99 * s, "{what}: max |noise| {max:e}");
            assert!(
                (kurtosis - 1.8).abs() < 0.1,
                "{what}: kurtosis {kurtosis} (a uniform has 1.8)"
            );
        }
        Noise::Normal(s) => {
            assert!(max > 3.0 * s, "{what}: max |noise| {max:e}");
            assert!(
                (kurtosis - 3.0).abs() < 0.25,
                "{what}: kurtosis {kurtosis} (a normal has 3)"
            );
        }
    }
}

/// The reset noise of `name` over `resets` seeds: per reset, qpos − qpos0 and qvel.
fn reset_noise(name: &str, resets: u64) -> Vec<(Vec<f64>, Vec<f64>)> {
    let mut env = make(name).unwrap();
    let qpos0 = make(name).unwrap().qpos().to_vec();
    (0..resets)
        .map(|seed| {
            env.reset(Some(seed));
            let dq = env.qpos().iter().zip(&qpos0).map(|(q, q0)| q - q0);
            (dq.collect(), env.qvel().to_vec())
        })
        .collect()
}

/// Gymnasium's RNG is NumPy's (PCG64 under `np_random`), ours ChaCha8: the
/// draws differ, so the fixtures start from Gymnasium's reset states. What
/// must match, and is checked here, is each v5 task's `reset_model`: which
/// coordinates get noise, its distribution (uniform or normal) and its scale.
#[test]
fn v5_reset_noise_has_gymnasiums_distributions_and_scales() {
    let cases = [
        // hopper_v5.py, walker2d_v5.py: reset_noise_scale 5e-3, uniform on both.
        ("Hopper-v5", Noise::Uniform(5e-3), Noise::Uniform(5e-3)),
        ("Walker2d-v5", Noise::Uniform(5e-3), Noise::Uniform(5e-3)),
        // half_cheetah_v5.py, ant_v5.py: 0.1, uniform qpos, standard-normal qvel.
        ("HalfCheetah-v5", Noise::Uniform(0.1), Noise::Normal(0.1)),
        ("Ant-v5", Noise::Uniform(0.1), Noise::Normal(0.1)),
        // inverted_pendulum_v5.py: 0.01, uniform on both.
        (
            "InvertedPendulum-v5",
            Noise::Uniform(0.01),
            Noise::Uniform(0.01),
        ),
    ];
    for (name, qpos_noise, qvel_noise) in cases {
        let draws = reset_noise(name, 5000);
        let dq: Vec<f64> = draws.iter().flat_map(|(q, _)| q.clone()).collect();
        let dv: Vec<f64> = draws.iter().flat_map(|(_, v)| v.clone()).collect();
        assert_distribution(&format!("{name} qpos"), &dq, qpos_noise);
        assert_distribution(&format!("{name} qvel"), &dv, qvel_noise);
        // Every coordinate gets noise (Ant's quaternion too).
        for i in 0..draws[0].0.len() {
            assert!(draws.iter().any(|(q, _)| q[i] != 0.0), "{name} qpos[{i}]");
        }
    }

    // reacher_v5.py: arm angles U(±0.1); the goal drawn from U(±0.2)² until
    // inside the disc of radius 0.2 (v1 kept the square); arm velocities
    // U(±0.005); the target at rest.
    let draws = reset_noise("Reacher-v5", 5000);
    let arm: Vec<f64> = draws.iter().flat_map(|(q, _)| q[..2].to_vec()).collect();
    assert_distribution("Reacher-v5 arm qpos", &arm, Noise::Uniform(0.1));
    let arm_v: Vec<f64> = draws.iter().flat_map(|(_, v)| v[..2].to_vec()).collect();
    assert_distribution("Reacher-v5 arm qvel", &arm_v, Noise::Uniform(0.005));
    // The goal is the target's qpos itself (its qpos0 is the joints' `ref`).
    let qpos0 = make("Reacher-v5").unwrap().qpos().to_vec();
    let radii: Vec<f64> = draws
        .iter()
        .map(|(dq, v)| {
            assert_eq!((v[2], v[3]), (0.0, 0.0), "the target does not move");
            (dq[2] + qpos0[2]).hypot(dq[3] + qpos0[3])
        })
        .collect();
    assert!(radii.iter().all(|r| *r < 0.2), "goals inside the disc");
    assert!(radii.iter().any(|r| *r > 0.198), "goals reach the rim");
    // Uniform over the disc: a quarter of the goals within half the radius.
    let inner = radii.iter().filter(|r| **r < 0.1).count() as f64 / radii.len() as f64;
    assert!((inner - 0.25).abs() < 0.03, "{inner}");
}
