//! Prints, as hex bits, every loss of 40 training iterations and a batch of
//! greedy actions of each agent at two sizes: a check that a change to the
//! kernels or the agents keeps every number (diff the output of two builds).
//!
//! `cargo run --release --example losses -p agents > after.txt`

use agents::Dims;
fn main() {
    let mut out = String::new();
    for name in agents::AGENT_NAMES {
        for dims in [
            Dims {
                state_dim: 11,
                action_dim: 3,
                max_action: 1.0,
            },
            Dims {
                state_dim: 17,
                action_dim: 6,
                max_action: 2.0,
            },
        ] {
            let mut agent = agents::make_default(name, dims, 7).unwrap();
            let data = agents::bench::random_transitions(dims, 2000, 3);
            for _ in 0..40 {
                for (k, v) in agent.train(&data).iter() {
                    out += &format!("{name} {k} {:x}\n", v.to_bits());
                }
            }
            let obs = nn::Matrix::from_fn(7, dims.state_dim, |i, j| {
                ((i * 13 + j * 7) % 11) as f32 / 11.0 - 0.5
            });
            let a = agent.act(&obs).clone();
            for v in a.as_slice() {
                out += &format!("{name} act {:x}\n", v.to_bits());
            }
        }
    }
    print!("{out}");
}
