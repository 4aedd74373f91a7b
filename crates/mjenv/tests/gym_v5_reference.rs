//! Our v5 tasks against Gymnasium's own `env.step`: the fixtures in `data/`
//! (`*_v5.traj`) hold episodes that `scripts/gym_v5_reference.py` ran through
//! `gymnasium.make(ID)` of Gymnasium 1.4.0, every default kept, on MuJoCo 3.17.0
//! (the library we link): from `env.reset(seed=...)` under fixed pseudo-random
//! float64 actions, with `env.reset()` after each terminated or truncated step.
//! Replaying them from each recorded start state must give every observation
//! value, reward, terminated and truncated flag and qpos/qvel value bit for bit.
//!
//! Reset noise is not replayed (Gymnasium draws it from NumPy's PCG64, we from
//! ChaCha8): `tasks.rs` checks its scales and distributions instead.

use mjenv::{
    AntV5, Env, HalfCheetahV5, HopperV5, InvertedPendulumV5, MujocoEnv, MujocoTask, ReacherV5,
    Walker2dV5,
};

fn parse(values: &str) -> Vec<f64> {
    values
        .split_whitespace()
        .map(|x| x.parse().expect("a float"))
        .collect()
}

fn assert_bits(what: &str, ours: &[f64], gym: &[f64]) {
    assert_eq!(ours.len(), gym.len(), "{what}: lengths");
    for (i, (o, g)) in ours.iter().zip(gym).enumerate() {
        assert_eq!(
            o.to_bits(),
            g.to_bits(),
            "{what}, value {i}: ours {o:e}, Gymnasium {g:e}"
        );
    }
}

/// Steps, terminated steps and truncated steps of a replayed fixture.
#[derive(Debug, PartialEq)]
struct Counts {
    steps: usize,
    terminated: usize,
    truncated: usize,
}

fn replay<T: MujocoTask>(fixture: &str) -> Counts {
    let mut env = MujocoEnv::<T>::new().unwrap();
    let s = env.spec().clone();
    let (nu, nq, nv, no) = (s.act_dim, s.nq, s.nv, s.obs_dim);
    let mut counts = Counts {
        steps: 0,
        terminated: 0,
        truncated: 0,
    };
    let mut episode_over = true;
    for (line_no, line) in fixture.lines().enumerate() {
        let at = |what: &str| format!("{} line {}: {what}", T::NAME, line_no + 1);
        if let Some(values) = line.strip_prefix("reset ") {
            assert!(episode_over, "{}", at("a reset mid-episode"));
            let row = parse(values);
            assert_eq!(row.len(), nq + nv + no, "{}", at("row length"));
            let (qpos, rest) = row.split_at(nq);
            let (qvel, obs) = rest.split_at(nv);
            // A reset starts the step count at 0; the recorded state replaces ours.
            env.reset(None);
            env.set_state(qpos, qvel);
            assert_eq!(env.t(), 0);
            assert_bits(&at("reset observation"), env.observation(), obs);
            episode_over = false;
        } else if let Some(values) = line.strip_prefix("step ") {
            assert!(!episode_over, "{}", at("a step before a reset"));
            let row = parse(values);
            assert_eq!(row.len(), nu + no + 3 + nq + nv, "{}", at("row length"));
            let (action, rest) = row.split_at(nu);
            let (obs, rest) = rest.split_at(no);
            let (flags, state) = rest.split_at(3);
            let step = env.step(action);
            assert_eq!(step.fault, None, "{}", at("fault"));
            assert_bits(&at("observation"), env.observation(), obs);
            assert_bits(&at("reward"), &[step.reward], &flags[..1]);
            assert_eq!(step.terminal, flags[1] == 1.0, "{}", at("terminated"));
            assert_eq!(step.truncated, flags[2] == 1.0, "{}", at("truncated"));
            let ours: Vec<f64> = env.qpos().iter().chain(env.qvel()).copied().collect();
            assert_bits(&at("qpos, qvel"), &ours, state);
            counts.steps += 1;
            counts.terminated += usize::from(step.terminal);
            counts.truncated += usize::from(step.truncated);
            episode_over = step.done();
        } else {
            assert!(line.starts_with('#'), "{}", at("unknown row"));
        }
    }
    counts
}

fn counts(steps: usize, terminated: usize, truncated: usize) -> Counts {
    Counts {
        steps,
        terminated,
        truncated,
    }
}

#[test]
fn hopper_v5_matches_gymnasium_step() {
    // Nine falls: the terminating steps carry no healthy reward.
    let got = replay::<HopperV5>(include_str!("data/hopper_v5.traj"));
    assert_eq!(got, counts(150, 9, 0));
}

#[test]
fn walker2d_v5_matches_gymnasium_step() {
    let got = replay::<Walker2dV5>(include_str!("data/walker2d_v5.traj"));
    assert_eq!(got, counts(150, 7, 0));
}

#[test]
fn half_cheetah_v5_matches_gymnasium_step() {
    let got = replay::<HalfCheetahV5>(include_str!("data/half_cheetah_v5.traj"));
    assert_eq!(got, counts(120, 0, 0));
}

#[test]
fn ant_v5_matches_gymnasium_step() {
    // The 105-value observation holds the clipped contact forces; one fall.
    let got = replay::<AntV5>(include_str!("data/ant_v5.traj"));
    assert_eq!(got, counts(100, 1, 0));
}

#[test]
fn reacher_v5_matches_gymnasium_step() {
    // Three 50-step episodes, each cut by the time limit.
    let got = replay::<ReacherV5>(include_str!("data/reacher_v5.traj"));
    assert_eq!(got, counts(150, 0, 3));
}

#[test]
fn inverted_pendulum_v5_matches_gymnasium_step() {
    // 27 falls, each rewarded 0.
    let got = replay::<InvertedPendulumV5>(include_str!("data/inverted_pendulum_v5.traj"));
    assert_eq!(got, counts(150, 27, 0));
}
