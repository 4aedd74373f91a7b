//! How much memory an agent's settings ask for, before anything is built:
//! the sizes a spec may set (widths, bins, ensemble members, sampled
//! actions) multiply into networks and products, and one too large must be
//! refused with a message, not abort a run when an allocation fails.
//!
//! The estimate is a rough upper bound: every parameter with its gradient,
//! Adam's two moments, a target copy and a packed copy (6 floats), and the
//! largest product's rows through every layer of each network forward and
//! backward (4 floats per row and unit).

use crate::agent::Dims;
use crate::nets::HIDDEN;
use crate::registry::AgentConfig;

/// The most states an evaluation acts on at once: the Monte Carlo rollouts
/// of SPEC.md §5's 100 pairs, side by side.
const EVAL_STATES: usize = 100;

/// The bytes of a network `inputs → hidden… → outputs` whose largest
/// product has `rows` rows.
fn net(inputs: usize, hidden: &[usize], outputs: usize, rows: f64) -> f64 {
    let w: Vec<f64> = std::iter::once(inputs)
        .chain(hidden.iter().copied())
        .chain(std::iter::once(outputs))
        .map(|w| w as f64)
        .collect();
    let params: f64 = w.windows(2).map(|p| (p[0] + 1.0) * p[1]).sum();
    let units: f64 = w.iter().sum();
    let float = std::mem::size_of::<f32>() as f64;
    float * (6.0 * params + 4.0 * rows * units)
}

impl AgentConfig {
    /// A rough upper bound of the bytes this agent needs on a task of
    /// `dims`, before it is built.
    pub fn memory_estimate(&self, dims: Dims) -> f64 {
        let (s, a) = (dims.state_dim, dims.action_dim);
        let f = |n: usize| n as f64;
        let vae = |hidden: usize, latent: usize, rows: f64| {
            let h = [hidden, hidden];
            net(s + a, &h, latent.saturating_mul(2), rows)
                + net(s.saturating_add(latent), &h, a, rows)
        };
        let paper = &HIDDEN[..];
        match self {
            AgentConfig::Bcq(c) => {
                let rows = (f(c.batch_size) * f(c.n_target)).max(f(EVAL_STATES) * f(c.n_act));
                vae(c.vae_hidden, c.latent_dim, rows)
                    + net(s + a, paper, a, rows)
                    + 2.0 * net(s + a, paper, 1, rows)
            }
            AgentConfig::Ddpg(c) => {
                let rows = f(c.batch_size.max(EVAL_STATES));
                net(s, paper, a, rows) + net(s + a, paper, 1, rows)
            }
            AgentConfig::Dqn(c) => {
                let rows = f(c.batch_size.max(EVAL_STATES));
                net(s, &c.hidden, a.saturating_mul(c.bins), rows)
            }
            AgentConfig::Bc(c) => net(s, &c.hidden, a, f(c.batch_size.max(EVAL_STATES))),
            AgentConfig::VaeBc(c) => {
                vae(c.vae_hidden, c.latent_dim, f(c.batch_size.max(EVAL_STATES)))
            }
            AgentConfig::Ensemble(c) => {
                let rows = f(c.batch_size.max(EVAL_STATES));
                net(s, paper, a, rows) + c.ensemble_size as f64 * net(s + a, &c.hidden, 1, rows)
            }
            AgentConfig::Td3Bc(c) => {
                let rows = f(c.batch_size.max(EVAL_STATES));
                net(s, &c.hidden, a, rows) + 2.0 * net(s + a, &c.hidden, 1, rows)
            }
            AgentConfig::Iql(c) => {
                let rows = f(c.batch_size.max(EVAL_STATES));
                net(s, &c.hidden, a, rows)
                    + net(s, &c.hidden, 1, rows)
                    + 2.0 * net(s + a, &c.hidden, 1, rows)
            }
            AgentConfig::Cql(c) => {
                let rows = (1.0 + 3.0 * f(c.n_actions)) * f(c.batch_size);
                net(s, &c.hidden, 2 * a, rows) + 2.0 * net(s + a, &c.hidden, 1, rows)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::DIMS;
    use crate::{AGENT_NAMES, BcConfig};

    #[test]
    fn a_net_counts_parameters_and_rows_by_hand() {
        // 3 → 4 → 2: (3+1)·4 + (4+1)·2 = 26 parameters; 9 units, 10 rows.
        assert_eq!(net(3, &[4], 2, 10.0), 4.0 * (6.0 * 26.0 + 4.0 * 10.0 * 9.0));
    }

    #[test]
    fn defaults_are_small_and_wide_settings_are_not() {
        // Every default agent on a Hopper-sized task: well under 1 GiB.
        for name in AGENT_NAMES {
            let c = AgentConfig::parse(name, serde_json::json!({})).unwrap();
            let bytes = c.memory_estimate(DIMS);
            assert!(bytes > 0.0 && bytes < 1e9, "{name}: {bytes}");
        }
        // A million-wide hidden layer squares into terabytes.
        let wide = AgentConfig::Bc(BcConfig {
            hidden: vec![1_000_000, 1_000_000],
            ..BcConfig::default()
        });
        assert!(wide.memory_estimate(DIMS) > 1e13);
        let bcq = |key: &str, v: u64| {
            AgentConfig::parse("BCQ", serde_json::json!({ key: v }))
                .unwrap()
                .memory_estimate(DIMS)
        };
        for key in ["vae_hidden", "latent_dim", "n_act", "n_target"] {
            assert!(bcq(key, 100_000_000) > 1e11, "{key}");
        }
    }
}
