//! The range of trajectory returns in a batch, by which IQL's authors scale
//! D4RL locomotion rewards: `r · 1000 / (max R − min R)` over the batch's
//! trajectories (`ikostrikov/implicit_q_learning`, `train_offline.py`,
//! `normalize`). A trajectory ends at a terminal, or where the next row's
//! state is not this row's next state (`dataset_utils.py`, `D4RLDataset`:
//! `‖s_{i+1} − s'_i‖ > 1e-6`), and the batch's last rows form one more
//! (`dones_float[-1] = 1`), so a timed-out episode and one cut short by the
//! end of the batch count as the authors count them.
//!
//! The sums are kept in f64 and taken row by row in index order, so they are
//! the same bits whether the rows came at once or a few at a time while a
//! concurrent batch grows; a restored agent recomputes them from its sampler.

use crate::agent::Sampler;

/// The authors' `1000` in `1000 / (max R − min R)`.
pub const RETURN_RANGE_TARGET: f64 = 1000.0;

/// The authors' threshold on `‖s_{i+1} − s'_i‖` beyond which row `i` ends
/// a trajectory.
const CONTINUITY_EPS: f64 = 1e-6;

/// Running returns of the trajectories in the rows seen so far.
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct ReturnRange {
    /// Rows taken in.
    count: usize,
    /// min and max return over the trajectories that have ended.
    closed: Option<(f64, f64)>,
    /// Return so far of the trajectory the last row belongs to, if that row
    /// did not end it with a terminal.
    open: Option<f64>,
}

impl ReturnRange {
    /// Takes in the rows of `sampler` not yet counted (all of them if it
    /// holds fewer rows than were counted: another batch).
    pub fn update(&mut self, sampler: &dyn Sampler) {
        let len = sampler.len();
        if len < self.count {
            *self = ReturnRange::default();
        }
        for i in self.count..len {
            if i > 0 && self.open.is_some() && !continues(sampler, i) {
                self.close();
            }
            *self.open.get_or_insert(0.0) += f64::from(sampler.reward(i));
            if !sampler.not_done(i) {
                self.close();
            }
        }
        self.count = len;
    }

    fn close(&mut self) {
        if let Some(r) = self.open.take() {
            self.closed = Some(match self.closed {
                Some((lo, hi)) => (lo.min(r), hi.max(r)),
                None => (r, r),
            });
        }
    }

    /// `(min R, max R)` over every trajectory, the unfinished last one
    /// included; `None` before any row.
    pub fn range(&self) -> Option<(f64, f64)> {
        match (self.closed, self.open) {
            (Some((lo, hi)), Some(r)) => Some((lo.min(r), hi.max(r))),
            (Some(range), None) => Some(range),
            (None, Some(r)) => Some((r, r)),
            (None, None) => None,
        }
    }

    /// `1000 / (max R − min R)`, or 1 while the returns have no spread (no
    /// row yet, a single trajectory, or all returns equal), where the
    /// authors' formula divides by zero.
    pub fn scale(&self) -> f64 {
        match self.range() {
            Some((lo, hi)) if hi > lo => RETURN_RANGE_TARGET / (hi - lo),
            _ => 1.0,
        }
    }
}

/// Whether row `i` continues the trajectory of row `i − 1`.
fn continues(sampler: &dyn Sampler, i: usize) -> bool {
    let gap: f64 = sampler
        .state(i)
        .iter()
        .zip(sampler.next_state(i - 1))
        .map(|(&a, &b)| (f64::from(a) - f64::from(b)).powi(2))
        .sum();
    gap.sqrt() <= CONTINUITY_EPS
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::Transitions;

    /// Rows `(state, reward, next state, not_done)` of a 1-d batch.
    fn rows(rows: &[(f32, f32, f32, bool)]) -> Transitions {
        let mut t = Transitions::new(1, 1);
        for &(s, r, s2, not_done) in rows {
            t.push(&[s], &[0.0], r, &[s2], not_done);
        }
        t
    }

    /// Three trajectories: one ended by a terminal (return 3), one ended by
    /// a jump in the states (a timeout; return 10), and the batch's last,
    /// unfinished (return −2).
    fn three() -> Transitions {
        rows(&[
            (0.0, 1.0, 1.0, true),
            (1.0, 2.0, 2.0, false),
            (0.0, 4.0, 1.0, true),
            (1.0, 6.0, 2.0, true),
            (0.5, -1.0, 1.5, true),
            (1.5, -1.0, 2.5, true),
        ])
    }

    #[test]
    fn trajectories_end_at_terminals_jumps_and_the_batch_end() {
        let mut range = ReturnRange::default();
        range.update(&three());
        assert_eq!(range.range(), Some((-2.0, 10.0)));
        assert_eq!(range.scale(), 1000.0 / 12.0);
    }

    #[test]
    fn a_single_trajectory_or_no_spread_leaves_rewards_unscaled() {
        let mut range = ReturnRange::default();
        assert_eq!(range.scale(), 1.0);
        range.update(&rows(&[(0.0, 5.0, 1.0, true), (1.0, 5.0, 2.0, true)]));
        assert_eq!(range.range(), Some((10.0, 10.0)));
        assert_eq!(range.scale(), 1.0);
        let mut equal = ReturnRange::default();
        equal.update(&rows(&[(0.0, 5.0, 1.0, false), (7.0, 5.0, 8.0, true)]));
        assert_eq!(equal.range(), Some((5.0, 5.0)));
        assert_eq!(equal.scale(), 1.0);
    }

    #[test]
    fn growing_batches_give_the_bits_of_one_pass() {
        let all = three();
        let mut once = ReturnRange::default();
        once.update(&all);
        for split in 0..=all.len() {
            let mut growing = ReturnRange::default();
            let mut first = Transitions::new(1, 1);
            for i in 0..split {
                let (s, r, s2) = (all.state(i), all.reward(i), all.next_state(i));
                first.push(s, &[0.0], r, s2, all.not_done(i));
            }
            growing.update(&first);
            growing.update(&all);
            assert_eq!(growing, once, "split at {split}");
        }
        // A smaller sampler is another batch: counted afresh.
        let mut other = once.clone();
        let small = rows(&[(0.0, 3.0, 1.0, false)]);
        other.update(&small);
        assert_eq!(other.range(), Some((3.0, 3.0)));
    }
}
