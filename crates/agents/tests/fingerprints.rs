//! The same numbers on every CPU: every agent, trained for a few iterations
//! at Hopper's sizes on every kernel path this CPU has, gives bit-identical
//! losses, weights (its checkpoint's bytes), actions and values, and these
//! match the fingerprints committed in `fingerprints.txt` (made once; a
//! change of one ulp anywhere fails). `BATCHRL_KERNELS` narrows the test to
//! the path it names (as `make test-next-path` and
//! `scripts/avx512-emulated.sh` do).
//!
//! After a change that is meant to change the numbers, write the file anew
//! with `BATCHRL_BLESS=1 cargo test --release -p agents --test fingerprints`
//! and say why in the commit.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;

use agents::bench::random_transitions;
use agents::{AGENT_NAMES, Agent, Dims, make_default};
use nn::{KernelPath, Matrix, with_kernel_path};
use sha2::{Digest, Sha256};

/// Hopper's dimensions: the paper's network widths over a real state size.
const DIMS: Dims = Dims {
    state_dim: 11,
    action_dim: 3,
    max_action: 1.0,
};

/// Training iterations per agent (enough for Adam's moments, the target
/// networks and the policy delay to move).
const ITERATIONS: usize = 3;

fn fingerprint_file() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fingerprints.txt")
}

/// A matrix of `rows × cols` values in `[-1, 1)`, a fixed function of the
/// position.
fn matrix(rows: usize, cols: usize, salt: usize) -> Matrix<f32> {
    let mut m = Matrix::zeros(rows, cols);
    for i in 0..rows {
        for j in 0..cols {
            let x = ((i * 7919 + j * 104_729 + salt) % 2003) as f32 / 1001.5 - 1.0;
            m.set(i, j, x);
        }
    }
    m
}

/// Hash of `name`'s losses over [`ITERATIONS`] iterations, its checkpoint
/// after them, and its actions (for 1, 13 and 100 rows, which the kernels
/// take in different ways) and values, on the current kernel path.
fn fingerprint(name: &str) -> String {
    let data = random_transitions(DIMS, 2000, 11);
    let mut agent: Box<dyn Agent> = make_default(name, DIMS, 5).unwrap();
    let mut h = Sha256::new();
    for _ in 0..ITERATIONS {
        for (key, v) in agent.train(&data).iter() {
            h.update(key.as_bytes());
            h.update(v.to_bits().to_le_bytes());
        }
    }
    h.update(agent.checkpoint().to_bytes().unwrap());
    for rows in [1, 13, 100] {
        let obs = matrix(rows, DIMS.state_dim, rows);
        let acts = agent.act(&obs).clone();
        for x in acts.as_slice() {
            h.update(x.to_bits().to_le_bytes());
        }
        if let Some(q) = agent.value(&obs, &acts) {
            for x in q.as_slice() {
                h.update(x.to_bits().to_le_bytes());
            }
        }
    }
    h.finalize().iter().fold(String::new(), |mut s, b| {
        let _ = write!(s, "{b:02x}");
        s
    })
}

/// The paths to compare: the one `BATCHRL_KERNELS` pins, else every path
/// this CPU has.
fn paths() -> Vec<KernelPath> {
    match std::env::var(nn::kernels::KERNELS_ENV) {
        Ok(v) if !v.trim().is_empty() => {
            vec![KernelPath::from_env().unwrap_or_else(|e| panic!("{e}"))]
        }
        _ => nn::kernels::available_paths(),
    }
}

fn committed() -> BTreeMap<String, String> {
    let text = std::fs::read_to_string(fingerprint_file()).unwrap_or_default();
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .filter_map(|l| l.split_once(' '))
        .map(|(a, h)| (a.to_string(), h.trim().to_string()))
        .collect()
}

#[test]
fn every_agent_gives_the_committed_bits_on_every_kernel_path() {
    let paths = paths();
    let mut got = BTreeMap::new();
    for &name in AGENT_NAMES {
        let by_path: Vec<(KernelPath, String)> = paths
            .iter()
            .map(|&p| (p, with_kernel_path(p, || fingerprint(name))))
            .collect();
        for (p, h) in &by_path {
            assert_eq!(
                h, &by_path[0].1,
                "{name}: the {p} path differs from the {} path",
                by_path[0].0
            );
        }
        got.insert(name.to_string(), by_path[0].1.clone());
    }
    if std::env::var_os("BATCHRL_BLESS").is_some() {
        let mut text = String::from(
            "# Fingerprints of every agent's numbers (tests/fingerprints.rs); the same on\n\
             # every CPU and kernel path. Regenerate: BATCHRL_BLESS=1 cargo test --release\n\
             # -p agents --test fingerprints\n",
        );
        for (name, h) in &got {
            let _ = writeln!(text, "{name} {h}");
        }
        std::fs::write(fingerprint_file(), text).unwrap();
        return;
    }
    let want = committed();
    for (name, h) in &got {
        assert_eq!(
            want.get(name),
            Some(h),
            "{name}: the numbers differ from the committed fingerprint (paths tried: {paths:?}); \
             if the change is meant, see this file's docs"
        );
    }
}
