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
