//! The report of `batchrl toy`: the Figure 3 MDP under BCQL, plain batch
//! Q-learning and KBRL beside the closed forms of §C, and Theorem 4 checked
//! on random deterministic MDPs with coherent batches.

use std::fmt;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::bcql::Bcql;
use super::kbrl::{self, Kbrl, Kernel};
use super::mdp::{Batch, MaxOver, Mdp, QTable, RandomMdpConfig};
use super::q_learning::QLearning;
use super::td::TdConfig;
use super::{TabularError, check_gamma};

/// What the toy report runs.
#[derive(Clone, Debug, PartialEq)]
pub struct ToyConfig {
    /// Discount γ (default 0.99).
    pub gamma: f64,
    /// Seed of every random draw (default 0).
    pub seed: u64,
    /// Number of random MDPs of the Theorem 4 check (default 100).
    pub n_mdps: usize,
    /// How they are drawn.
    pub random_mdp: RandomMdpConfig,
}

impl Default for ToyConfig {
    fn default() -> Self {
        Self {
            gamma: 0.99,
            seed: 0,
            n_mdps: 100,
            random_mdp: RandomMdpConfig::default(),
        }
    }
}

impl ToyConfig {
    /// Rejects γ outside [0, 1), zero MDPs and an invalid random-MDP configuration.
    pub fn validate(&self) -> Result<(), TabularError> {
        check_gamma(self.gamma)?;
        if self.n_mdps == 0 {
            return Err(TabularError::ZeroIterations("n_mdps"));
        }
        self.random_mdp.validate()
    }

    /// The optimistic initial value, twice the largest possible return
    /// `2 r_max / (1 − γ)` **(decision)**, for rewards bounded by `r_max`.
    fn optimistic(&self, r_max: f64) -> f64 {
        2.0 * r_max / (1.0 - self.gamma)
    }
}

/// One method on the Figure 3 MDP.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure3Row {
    /// The method and its setting.
    pub method: String,
    /// `q[s][a]`; `None` where the method gives no value.
    pub q: [[Option<f64>; 2]; 2],
    /// The greedy action at s0 and s1.
    pub policy: [Option<usize>; 2],
    /// The true discounted return of the greedy policy from s0 in the full MDP.
    pub return_s0: Option<f64>,
}

/// One method over the random MDPs of the Theorem 4 check.
#[derive(Clone, Debug, PartialEq)]
pub struct Theorem4Row {
    /// The method and its setting.
    pub method: String,
    /// Mean over MDPs of `max |Q − Q*_B|` over the batch pairs.
    pub mean_error: f64,
    /// Largest over MDPs of `max |Q − Q*_B|` over the batch pairs.
    pub max_error: f64,
    /// Largest over MDPs of `max |Q − Q_MB|` over the batch pairs, `Q_MB`
    /// the optimum of the batch MDP with the method's own max (Theorem 1).
    pub max_error_own_fixed_point: f64,
    /// MDPs in which the greedy policy picks, at some batch state, an
    /// action the batch does not hold there.
    pub leaves_batch: usize,
    /// Mean number of sweeps to convergence.
    pub mean_sweeps: f64,
    /// Whether every run met its tolerance.
    pub all_converged: bool,
}

/// Everything `batchrl toy` prints.
#[derive(Clone, Debug, PartialEq)]
pub struct ToyReport {
    /// What was run.
    pub config: ToyConfig,
    /// `1/(1 − γ²)` and `γ/(1 − γ²)`.
    pub closed_forms: (f64, f64),
    /// The Figure 3 MDP, one row per method.
    pub figure3: Vec<Figure3Row>,
    /// Mean transitions per random batch.
    pub mean_batch_len: f64,
    /// Mean states per random batch.
    pub mean_batch_states: f64,
    /// Mean fraction of the batch states' actions missing from the batch.
    pub mean_unseen_fraction: f64,
    /// The Theorem 4 check, one row per method.
    pub theorem4: Vec<Theorem4Row>,
}

/// The report for discount `gamma` and `seed`, the rest at [`ToyConfig`]'s defaults.
pub fn toy_report(gamma: f64, seed: u64) -> Result<ToyReport, TabularError> {
    ToyReport::run(&ToyConfig {
        gamma,
        seed,
        ..ToyConfig::default()
    })
}

impl ToyReport {
    /// Runs every method; deterministic given the configuration.
    pub fn run(config: &ToyConfig) -> Result<Self, TabularError> {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let figure3 = figure3_rows(config, &mut rng)?;
        let gamma = config.gamma;
        let closed_forms = (1.0 / (1.0 - gamma * gamma), gamma / (1.0 - gamma * gamma));
        let optimistic = config.optimistic(config.random_mdp.max_abs_reward());
        // BCQL's max is over batch actions, plain Q-learning's over all.
        let learners = [
            (MaxOver::BatchActions, 0.0),
            (MaxOver::BatchActions, optimistic),
            (MaxOver::AllActions, 0.0),
            (MaxOver::AllActions, optimistic),
        ];
        let mut rows: Vec<Theorem4Row> = learners
            .iter()
            .map(|&(max_over, q_init)| Theorem4Row {
                method: format!("{} (Q0 = {})", learner_name(max_over), fmt_init(q_init)),
                mean_error: 0.0,
                max_error: 0.0,
                max_error_own_fixed_point: 0.0,
                leaves_batch: 0,
                mean_sweeps: 0.0,
                all_converged: true,
            })
            .collect();
        let (mut batch_len, mut batch_states, mut unseen) = (0.0, 0.0, 0.0);
        for _ in 0..config.n_mdps {
            let mdp = Mdp::random_deterministic(&config.random_mdp, &mut rng)?;
            let batch = Batch::coherent(&mdp, 0, config.random_mdp.batch_action_prob, &mut rng)?;
            let states: Vec<usize> = (0..mdp.n_states())
                .filter(|&s| batch.has_state(s))
                .collect();
            batch_len += batch.len() as f64;
            batch_states += states.len() as f64;
            unseen += states
                .iter()
                .map(|&s| 1.0 - batch.actions_at(s).len() as f64 / mdp.n_actions() as f64)
                .sum::<f64>()
                / states.len() as f64;
            let q_star_b = batch.optimal_q(gamma, MaxOver::BatchActions, 0.0)?;
            for (row, &(max_over, q_init)) in rows.iter_mut().zip(&learners) {
                let td = TdConfig {
                    gamma,
                    q_init,
                    ..TdConfig::default()
                };
                let (q, policy, run) = match max_over {
                    MaxOver::BatchActions => {
                        let mut learner = Bcql::new(td, batch.clone())?;
                        let run = learner.train(&mut rng);
                        (learner.q().clone(), learner.policy(), run)
                    }
                    MaxOver::AllActions => {
                        let mut learner = QLearning::new(td, batch.clone())?;
                        let run = learner.train(&mut rng);
                        (learner.q().clone(), learner.policy(), run)
                    }
                };
                let own = batch.optimal_q(gamma, max_over, q_init)?;
                let error = batch.max_abs_diff(&q, &q_star_b);
                row.mean_error += error / config.n_mdps as f64;
                row.max_error = row.max_error.max(error);
                row.max_error_own_fixed_point = row
                    .max_error_own_fixed_point
                    .max(batch.max_abs_diff(&q, &own));
                if states
                    .iter()
                    .any(|&s| policy[s].is_some_and(|a| !batch.contains(s, a)))
                {
                    row.leaves_batch += 1;
                }
                row.mean_sweeps += run.sweeps as f64 / config.n_mdps as f64;
                row.all_converged &= run.converged;
            }
        }
        let n = config.n_mdps as f64;
        Ok(Self {
            config: config.clone(),
            closed_forms,
            figure3,
            mean_batch_len: batch_len / n,
            mean_batch_states: batch_states / n,
            mean_unseen_fraction: unseen / n,
            theorem4: rows,
        })
    }
}

fn figure3_rows(config: &ToyConfig, rng: &mut ChaCha8Rng) -> Result<Vec<Figure3Row>, TabularError> {
    let gamma = config.gamma;
    let mdp = Mdp::figure3();
    let batch = Batch::figure3();
    let optimistic = config.optimistic(1.0);
    let table_row = |method: String,
                     q: &QTable,
                     policy: [Option<usize>; 2]|
     -> Result<Figure3Row, TabularError> {
        let cell = |s, a| Some(q.get(s, a));
        Ok(Figure3Row {
            method,
            q: [[cell(0, 0), cell(0, 1)], [cell(1, 0), cell(1, 1)]],
            policy,
            return_s0: true_return(&mdp, policy, gamma)?,
        })
    };
    let as_pair = |p: Vec<Option<usize>>| [p[0], p[1]];
    let mut rows = Vec::new();
    let q_star = mdp.optimal_q(gamma)?;
    let greedy = q_star.greedy();
    rows.push(table_row(
        "Q* of the full MDP".into(),
        &q_star,
        [Some(greedy[0]), Some(greedy[1])],
    )?);
    for q_init in [0.0, optimistic] {
        let td = TdConfig {
            gamma,
            q_init,
            ..TdConfig::default()
        };
        let mut bcql = Bcql::new(td, batch.clone())?;
        bcql.train(rng);
        rows.push(table_row(
            format!("BCQL (Q0 = {})", fmt_init(q_init)),
            bcql.q(),
            as_pair(bcql.policy()),
        )?);
    }
    for q_init in [0.0, optimistic] {
        let td = TdConfig {
            gamma,
            q_init,
            ..TdConfig::default()
        };
        let mut q = QLearning::new(td, batch.clone())?;
        q.train(rng);
        rows.push(table_row(
            format!("Q-learning (Q0 = {})", fmt_init(q_init)),
            q.q(),
            as_pair(q.policy()),
        )?);
    }
    let kernels = [
        (
            Kernel::Gaussian,
            1.0,
            MaxOver::BatchActions,
            "KBRL Gaussian τ = 1",
        ),
        (Kernel::Box, 1.0, MaxOver::BatchActions, "KBRL box τ = 1"),
        (Kernel::Box, 0.5, MaxOver::BatchActions, "KBRL box τ = 0.5"),
        (
            Kernel::Gaussian,
            1.0,
            MaxOver::AllActions,
            "KBRL Gaussian, V max over all a",
        ),
    ];
    for (kernel, bandwidth, max_over, name) in kernels {
        let kc = kbrl::Config {
            gamma,
            kernel,
            bandwidth,
            max_over,
            ..kbrl::Config::default()
        };
        let mut k = Kbrl::new(kc, batch.clone(), vec![vec![0.0], vec![1.0]])?;
        k.train();
        let cell = |s, a| k.q(s, a);
        let policy = as_pair(k.policy());
        rows.push(Figure3Row {
            method: name.into(),
            q: [[cell(0, 0)?, cell(0, 1)?], [cell(1, 0)?, cell(1, 1)?]],
            policy,
            return_s0: true_return(&mdp, policy, gamma)?,
        });
    }
    Ok(rows)
}

/// `V^π(s0)` in the full MDP, if the policy is defined at both states.
fn true_return(
    mdp: &Mdp,
    policy: [Option<usize>; 2],
    gamma: f64,
) -> Result<Option<f64>, TabularError> {
    let (Some(a0), Some(a1)) = (policy[0], policy[1]) else {
        return Ok(None);
    };
    Ok(Some(mdp.policy_q(&[a0, a1], gamma)?.get(0, a0)))
}

fn learner_name(max_over: MaxOver) -> &'static str {
    match max_over {
        MaxOver::BatchActions => "BCQL",
        MaxOver::AllActions => "Q-learning",
    }
}

/// `q_init` with at most four decimals, trailing zeros dropped.
fn fmt_init(q_init: f64) -> String {
    let text = format!("{q_init:.4}");
    text.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// An error magnitude: fixed point from 0.001 up, scientific below.
fn fmt_error(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else if x >= 1e-3 {
        format!("{x:.3}")
    } else {
        format!("{x:.1e}")
    }
}

impl fmt::Display for ToyReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let gamma = self.config.gamma;
        let (v0, v1) = self.closed_forms;
        writeln!(
            f,
            "Tabular batch RL (supplementary §A, §C); γ = {gamma}, seed {}",
            self.config.seed
        )?;
        writeln!(f)?;
        writeln!(
            f,
            "Figure 3 MDP: reward 1 for a1 at s0, else 0; a1: s0→s1, a0: s1→s0 (a0 at s0, a1 at s1: self-loops)"
        )?;
        writeln!(
            f,
            "batch {{(s0,a1,1,s1), (s1,a0,0,s0)}}; * marks pairs outside the batch, - no value"
        )?;
        writeln!(f, "closed forms: 1/(1−γ²) = {v0:.6}, γ/(1−γ²) = {v1:.6}")?;
        writeln!(
            f,
            "{:<32} {:>12} {:>12} {:>12} {:>12}  {:<8} {:>10}",
            "method", "Q(s0,a0)*", "Q(s0,a1)", "Q(s1,a0)", "Q(s1,a1)*", "π(s0,s1)", "true V(s0)"
        )?;
        for row in &self.figure3 {
            let cell = |s: usize, a: usize| {
                row.q[s][a].map_or_else(|| "-".to_string(), |v| format!("{v:.6}"))
            };
            let act = |a: Option<usize>| a.map_or_else(|| "-".to_string(), |a| format!("a{a}"));
            let ret = row
                .return_s0
                .map_or_else(|| "-".to_string(), |v| format!("{v:.4}"));
            writeln!(
                f,
                "{:<32} {:>12} {:>12} {:>12} {:>12}  {:<8} {:>10}",
                row.method,
                cell(0, 0),
                cell(0, 1),
                cell(1, 0),
                cell(1, 1),
                format!("{},{}", act(row.policy[0]), act(row.policy[1])),
                ret
            )?;
        }
        writeln!(f)?;
        let m = &self.config.random_mdp;
        writeln!(
            f,
            "Theorem 4: {} random deterministic MDPs ({} states, {} actions, r ~ U[{}, {}), terminal w.p. {}),",
            self.config.n_mdps,
            m.n_states,
            m.n_actions,
            m.reward_low,
            m.reward_high,
            m.terminal_prob
        )?;
        writeln!(
            f,
            "coherent batches from s0 keeping each action w.p. {}: {:.1} transitions over {:.1} states on average,",
            m.batch_action_prob, self.mean_batch_len, self.mean_batch_states
        )?;
        writeln!(
            f,
            "{:.0}% of the batch states' actions unseen. Q*_B: value iteration on the batch MDP.",
            100.0 * self.mean_unseen_fraction
        )?;
        writeln!(
            f,
            "{:<28} {:>17} {:>16} {:>20} {:>13} {:>7}",
            "method",
            "mean max|Q−Q*_B|",
            "max max|Q−Q*_B|",
            "max|Q−Q_MB| (Thm 1)",
            "leaves batch",
            "sweeps"
        )?;
        for row in &self.theorem4 {
            writeln!(
                f,
                "{:<28} {:>17} {:>16} {:>20} {:>13} {:>7.0}{}",
                row.method,
                fmt_error(row.mean_error),
                fmt_error(row.max_error),
                fmt_error(row.max_error_own_fixed_point),
                format!("{}/{}", row.leaves_batch, self.config.n_mdps),
                row.mean_sweeps,
                if row.all_converged {
                    ""
                } else {
                    "  (not all converged)"
                }
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_report() {
        let config = ToyConfig {
            n_mdps: 10,
            ..ToyConfig::default()
        };
        let a = ToyReport::run(&config).unwrap();
        let b = ToyReport::run(&config).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.to_string(), b.to_string());
        let other = ToyReport::run(&ToyConfig { seed: 1, ..config }).unwrap();
        assert_ne!(a.theorem4, other.theorem4);
    }

    #[test]
    fn report_shows_the_papers_claims() {
        let report = toy_report(0.99, 0).unwrap();
        let (v0, v1) = report.closed_forms;
        let row = |name: &str| report.figure3.iter().find(|r| r.method == name).unwrap();
        let bcql = row("BCQL (Q0 = 0)");
        assert!(
            (bcql.q[0][1].unwrap() - v0).abs() < 1e-9 && (bcql.q[1][0].unwrap() - v1).abs() < 1e-9
        );
        assert_eq!(bcql.policy, [Some(1), Some(0)]);
        let kbrl = row("KBRL Gaussian τ = 1");
        assert_eq!(kbrl.policy, [Some(1), Some(1)]);
        assert!(
            (kbrl.q[1][1].unwrap() - v0).abs() < 1e-9 && (kbrl.q[0][0].unwrap() - v1).abs() < 1e-9
        );
        assert!(
            (kbrl.return_s0.unwrap() - 1.0).abs() < 1e-9,
            "always a1: one reward, then nothing"
        );
        for r in &report.theorem4[..2] {
            assert!(
                r.max_error < 1e-6 && r.leaves_batch == 0 && r.all_converged,
                "{r:?}"
            );
        }
        assert!(
            report.theorem4[3].mean_error > 1.0,
            "optimistic Q-learning extrapolates"
        );
        assert!(
            report
                .theorem4
                .iter()
                .all(|r| r.max_error_own_fixed_point < 1e-6)
        );
    }

    #[test]
    fn invalid_config_is_rejected() {
        assert_eq!(toy_report(1.0, 0), Err(TabularError::Gamma(1.0)));
        let config = ToyConfig {
            n_mdps: 0,
            ..ToyConfig::default()
        };
        assert_eq!(
            ToyReport::run(&config),
            Err(TabularError::ZeroIterations("n_mdps"))
        );
    }
}
