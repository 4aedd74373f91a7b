//! `batchrl inspect DIR --csv OUT`: every run's evaluation series as one
//! tidy long table, a row per logged value, that `pandas.read_csv` loads as
//! it is:
//!
//! ```text
//! env,batch,agent,seed,iteration,metric,value
//! Hopper-v1,final,BCQ,0,5000,/eval/return,1234.5
//! Hopper-v1,final,BCQ,0,5000,/value/estimate,98.7
//! Hopper-v1,final,BCQ,0,5000,/value/true,91.2
//! ```
//!
//! `metric` is the MCAP channel the value comes from: `/eval/return` (the
//! mean return of the evaluation episodes), `/value/estimate` (the mean
//! Q(s, a) over the sampled batch pairs), `/value/true` (their mean Monte
//! Carlo discounted return). Values are written with the fewest digits that
//! read back to the same f64; NaN and infinities as `NaN`, `inf`, `-inf`.
//! Rows follow the summary's order (cells, agents, seeds); within a run,
//! the three series one after another, each in log order. Logs that cannot be read are left out, as the
//! summary names them.

use std::io::{self, Write};

use crate::summary::Results;

/// The table's header line.
pub const CSV_HEADER: &str = "env,batch,agent,seed,iteration,metric,value";

/// A CSV field, quoted (RFC 4180) when it holds a comma, a quote or a line break.
fn field(s: &str) -> std::borrow::Cow<'_, str> {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\"")).into()
    } else {
        s.into()
    }
}

/// Writes the table of every readable run of `results` to `w`; returns the
/// number of rows below the header.
///
/// # Errors
/// If writing fails.
pub fn write_csv(results: &Results, w: &mut dyn Write) -> io::Result<usize> {
    writeln!(w, "{CSV_HEADER}")?;
    let mut rows = 0;
    for cell in &results.cells {
        for agent in &cell.agents {
            let key = format!(
                "{},{},{}",
                field(&cell.env),
                field(&cell.batch),
                field(&agent.agent)
            );
            for run in &agent.runs {
                let r = &run.record;
                let series = [
                    (
                        "/eval/return",
                        r.eval_return
                            .iter()
                            .map(|m| (m.iteration, m.mean))
                            .collect::<Vec<_>>(),
                    ),
                    (
                        "/value/estimate",
                        r.value_estimate
                            .iter()
                            .map(|m| (m.iteration, m.q_mean))
                            .collect(),
                    ),
                    (
                        "/value/true",
                        r.true_value
                            .iter()
                            .map(|m| (m.iteration, m.mc_mean))
                            .collect(),
                    ),
                ];
                for (metric, points) in series {
                    for (iteration, value) in points {
                        writeln!(w, "{key},{},{iteration},{metric},{value}", run.seed)?;
                        rows += 1;
                    }
                }
            }
        }
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_are_quoted_only_when_they_must_be() {
        assert_eq!(field("BCQ phi=0.5"), "BCQ phi=0.5");
        assert_eq!(field("a,b"), "\"a,b\"");
        assert_eq!(field("say \"hi\""), "\"say \"\"hi\"\"\"");
    }

    #[test]
    fn values_read_back_exactly() {
        for v in [0.1f64, -1234.56789, 1e-300, f64::NAN, f64::INFINITY] {
            let text = format!("{v}");
            let back: f64 = text.parse().unwrap();
            assert!(
                back.to_bits() == v.to_bits() || (v.is_nan() && back.is_nan()),
                "{text}"
            );
        }
    }
}
