//! Our models and step loop against Gymnasium 1.4.0's models: the fixtures in
//! `data/` hold trajectories that `scripts/gym_reference.py` ran through
//! Gymnasium's MJCF files with MuJoCo 3.17.0 (the same library we link), from a
//! fixed start state under fixed actions. Replaying them through our env must
//! give the same qpos and qvel bit for bit.

use mjenv::{Env, HalfCheetah, Hopper, InvertedPendulum, MujocoEnv, MujocoTask, Reacher, Walker2d};

fn parse(line: &str) -> Vec<f64> {
    line.split_whitespace()
        .map(|x| x.parse().expect("a float"))
        .collect()
}

fn replay<T: MujocoTask>(fixture: &str) {
    let mut lines = fixture.lines().filter(|l| !l.starts_with('#'));
    let mut env = MujocoEnv::<T>::new().unwrap();
    let (nq, nv, nu) = (env.spec().nq, env.spec().nv, env.spec().act_dim);
    let start = parse(lines.next().unwrap());
    env.set_state(&start[..nq], &start[nq..]);
    let mut steps = 0;
    for (t, line) in lines.enumerate() {
        let row = parse(line);
        assert_eq!(row.len(), nu + nq + nv);
        let step = env.step(&row[..nu]);
        assert_eq!(step.fault, None);
        for (i, (ours, gym)) in env
            .qpos()
            .iter()
            .chain(env.qvel())
            .zip(&row[nu..])
            .enumerate()
        {
            assert_eq!(
                ours.to_bits(),
                gym.to_bits(),
                "{}: step {t}, state value {i}: ours {ours:e}, Gymnasium {gym:e}",
                T::NAME
            );
        }
        steps += 1;
    }
    assert_eq!(steps, 100);
}

#[test]
fn hopper_matches_gymnasium() {
    replay::<Hopper>(include_str!("data/hopper.traj"));
}

#[test]
fn walker2d_matches_gymnasium() {
    replay::<Walker2d>(include_str!("data/walker2d.traj"));
}

#[test]
fn half_cheetah_matches_gymnasium() {
    replay::<HalfCheetah>(include_str!("data/half_cheetah.traj"));
}

#[test]
fn reacher_matches_gymnasium() {
    replay::<Reacher>(include_str!("data/reacher.traj"));
}

#[test]
fn inverted_pendulum_matches_gymnasium() {
    replay::<InvertedPendulum>(include_str!("data/inverted_pendulum.traj"));
}
