//! Checks every agent must pass, shared by the agents' unit tests.

use crate::agent::{Agent, Dims, Transitions};
use crate::bench::random_transitions;
use nn::Parameters;

/// Small Hopper-like dimensions for tests.
pub const DIMS: Dims = Dims {
    state_dim: 5,
    action_dim: 2,
    max_action: 1.0,
};

/// A one-state bandit: dims (2, 1), the state [0.3, −0.2], terminal after
/// one step, one transition per `(action, reward)` arm.
pub fn one_state(arms: impl IntoIterator<Item = (f32, f32)>) -> (Dims, Transitions) {
    let dims = Dims {
        state_dim: 2,
        action_dim: 1,
        max_action: 1.0,
    };
    let mut data = Transitions::new(2, 1);
    let s = [0.3, -0.2];
    for (a, r) in arms {
        data.push(&s, &[a], r, &s, false);
    }
    (dims, data)
}

/// The one-state bandit of the offline baselines' learning tests: half the
/// 100 actions −0.5 with reward 0, half 0.5 with reward 1.
pub fn two_armed() -> (Dims, Transitions) {
    one_state((0..100).map(|i| if i % 2 == 0 { (-0.5, 0.0) } else { (0.5, 1.0) }))
}

/// Every parameter tensor of `net`, for bit-exact comparisons.
pub fn params(net: &nn::Mlp<f32>) -> Vec<Vec<f32>> {
    (0..net.num_tensors())
        .map(|i| net.tensor(i).to_vec())
        .collect()
}

/// A batch of random transitions of [`DIMS`].
pub fn data() -> Transitions {
    random_transitions(DIMS, 500, 7)
}

/// Losses of `n` iterations, as bits.
pub fn losses(agent: &mut dyn Agent, data: &Transitions, n: usize) -> Vec<u64> {
    (0..n)
        .flat_map(|_| {
            agent
                .train(data)
                .iter()
                .map(|(_, v)| v.to_bits())
                .collect::<Vec<_>>()
        })
        .collect()
}

/// `n` transitions of [`DIMS`] in trajectories of 7 rows, each row's s'
/// the next row's s within one, ending alternately in a terminal and in a
/// cut (the next state jumps, as after a timeout); rewards and actions
/// vary. Row i depends on i alone, so `trajectories(m)` is a prefix of
/// `trajectories(n)` for m ≤ n: a batch as it grows.
pub fn trajectories(n: usize) -> Transitions {
    let state = |k: usize| -> Vec<f32> {
        (0..DIMS.state_dim)
            .map(|j| ((k * 31 + j * 7) as f32 * 0.13).sin())
            .collect()
    };
    let mut data = Transitions::new(DIMS.state_dim, DIMS.action_dim);
    let mut k = 0;
    for i in 0..n {
        let end = i % 7 == 6;
        let terminal = end && (i / 7) % 2 == 0;
        let a = [(i as f32 * 0.37).sin(), (i as f32 * 0.11).cos()];
        let r = (i * 13 % 17) as f32 * 0.1 - 0.5;
        data.push(&state(k), &a, r, &state(k + 1), !terminal);
        k += if end { 2 } else { 1 };
    }
    data
}

/// Training while its batch grows (five rows per iteration, as a concurrent
/// batch), checkpointed midway and restored into a fresh agent, gives the
/// bits of the uninterrupted run: what an agent keeps about its batch
/// (state statistics, return range) survives the restore.
pub fn check_resume_on_a_growing_batch(make: impl Fn(u64) -> Box<dyn Agent>) {
    let step = |agent: &mut dyn Agent, it: usize| -> Vec<u64> {
        let data = trajectories(40 + 5 * it);
        agent
            .train(&data)
            .iter()
            .map(|(_, v)| v.to_bits())
            .collect()
    };
    let mut whole = make(1);
    let uninterrupted: Vec<Vec<u64>> = (0..60).map(|it| step(whole.as_mut(), it)).collect();
    let mut first = make(1);
    for it in 0..30 {
        step(first.as_mut(), it);
    }
    let bytes = first.checkpoint().to_bytes().unwrap();
    let mut resumed = make(7);
    resumed
        .restore(&nn::Checkpoint::from_bytes(&bytes).unwrap())
        .unwrap();
    let rest: Vec<Vec<u64>> = (30..60).map(|it| step(resumed.as_mut(), it)).collect();
    assert_eq!(
        rest,
        uninterrupted[30..],
        "{}: resumed run differs",
        whole.name()
    );
    let obs = nn::Matrix::from_fn(3, DIMS.state_dim, |i, j| (i as f32 - j as f32) * 0.1);
    let acted = whole.act(&obs).as_slice().to_vec();
    assert_eq!(acted, resumed.act(&obs).as_slice());
}

/// Same seed → bit-identical losses over 50 iterations; a different seed
/// differs; checkpoint → restore into a fresh agent → the next 50 iterations
/// identical to going on; a checkpoint of `other` is refused.
pub fn check_determinism_and_checkpoints(make: impl Fn(u64) -> Box<dyn Agent>, other: &dyn Agent) {
    let data = data();
    let mut a = make(1);
    let first = losses(a.as_mut(), &data, 50);
    assert_eq!(
        first,
        losses(make(1).as_mut(), &data, 50),
        "{}: same seed, same losses",
        a.name()
    );
    assert_ne!(
        first,
        losses(make(2).as_mut(), &data, 50),
        "{}: seeds matter",
        a.name()
    );
    assert!(first.iter().all(|b| f64::from_bits(*b).is_finite()));

    let ckpt = a.checkpoint();
    let bytes = ckpt.to_bytes().unwrap();
    let going_on = losses(a.as_mut(), &data, 50);
    let mut resumed = make(99);
    resumed
        .restore(&nn::Checkpoint::from_bytes(&bytes).unwrap())
        .unwrap();
    assert_eq!(resumed.iterations(), 50);
    assert_eq!(
        losses(resumed.as_mut(), &data, 50),
        going_on,
        "{}: resumed run differs",
        a.name()
    );

    let obs = nn::Matrix::from_fn(3, DIMS.state_dim, |i, j| (i as f32 - j as f32) * 0.1);
    let name = a.name();
    let acted = a.act(&obs).as_slice().to_vec();
    assert_eq!(
        acted,
        resumed.act(&obs).as_slice(),
        "{name}: actions after restore"
    );

    let foreign = other.checkpoint();
    assert!(
        a.restore(&foreign).is_err(),
        "{}: accepted a {} checkpoint",
        a.name(),
        other.name()
    );
}
