//! D4RL's flat HDF5 layout (Fu et al. 2020, `d4rl/offline_env.py`), read
//! through [`crate::minari_hdf5`]'s checked arrays: `observations` (N ×
//! obs), `actions` (N × act), `rewards` (N), `terminals` (N), and, where the
//! file has them, `timeouts` (N), `next_observations` (N × obs) and
//! `infos/qpos`, `infos/qvel` (N rows: the physics state before each
//! step). The flags are booleans, or floats that are 0 or 1. Every row is one step; an episode ends after a row that is
//! terminal or timed out.
//!
//! Which rows become transitions is `d4rl.qlearning_dataset`'s rule, so a
//! file gives the transitions its users train on: without
//! `next_observations`, row i's next observation is row i + 1's, so a
//! timed-out row (whose next observation is not recorded) and the last
//! row are dropped, and a terminal row keeps row i + 1 as its (masked)
//! next observation. With `next_observations` every row is kept, with its
//! own next observation. A terminal row ends in a termination unless it
//! also timed out (our batches' rule, [`crate::dataset`]); every other
//! episode end, the file's cut tail included, is a truncation.

use std::path::Path;

use crate::dataset::{Episode, Physics};
use crate::minari::{ImportError, Shape, bad, check_ends};
use crate::minari_hdf5::Hdf5;

/// The rows of one episode that become its transitions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Span {
    /// The first row.
    pub(crate) start: usize,
    /// Rows kept, from `start` on.
    pub(crate) steps: usize,
    /// Whether the last kept row is a true terminal.
    pub(crate) terminated: bool,
}

/// The episodes of a file with `terminals` and `timeouts` per row, as
/// `d4rl.qlearning_dataset` keeps their rows (see the module's text);
/// episodes left with no row are skipped.
pub(crate) fn spans(terminals: &[bool], timeouts: &[bool], next_observations: bool) -> Vec<Span> {
    let n = terminals.len();
    let mut spans = Vec::new();
    let mut start = 0;
    for end in 0..n {
        let last = end + 1 == n;
        if !(terminals[end] || timeouts[end] || last) {
            continue;
        }
        // Without next observations a timed-out row and the file's last
        // row have none, and are dropped.
        let keeps_end = next_observations || !(timeouts[end] || last);
        let steps = end + usize::from(keeps_end) - start;
        if steps > 0 {
            spans.push(Span {
                start,
                steps,
                terminated: keeps_end && terminals[end] && !timeouts[end],
            });
        }
        start = end + 1;
    }
    spans
}

/// A D4RL file, its row count and sizes read, and its flags.
pub(crate) struct D4rl {
    h5: Hdf5,
    path: std::path::PathBuf,
    rows: usize,
    /// Observation and action lengths.
    pub(crate) obs: usize,
    pub(crate) action: usize,
    /// Whether the file has `next_observations`, `timeouts` and
    /// `infos/qpos` with `infos/qvel`.
    pub(crate) next_observations: bool,
    pub(crate) timeouts: bool,
    pub(crate) physics: bool,
    /// The episodes as their rows are kept.
    pub(crate) spans: Vec<Span>,
}

impl D4rl {
    /// Whether the HDF5 file at `path` has D4RL's root `observations`
    /// array (not Minari's episode groups).
    pub(crate) fn is_d4rl(path: &Path) -> Result<bool, ImportError> {
        Ok(Hdf5::open(path)?.has_array("observations"))
    }

    /// Opens the file and reads its shapes and flags.
    ///
    /// # Errors
    /// [`ImportError::Bad`] naming the key of a missing or malformed array.
    pub(crate) fn open(path: &Path) -> Result<D4rl, ImportError> {
        let h5 = Hdf5::open(path)?;
        let (obs, rows) = h5.matrix_shape("observations")?;
        if rows == 0 {
            return Err(bad(path, "observations", "no rows"));
        }
        let (action, _) = h5.matrix_shape("actions")?;
        let terminals = h5.flags_or_floats("terminals", rows)?;
        let timeouts = h5.has_array("timeouts");
        let timeout_flags = if timeouts {
            h5.flags_or_floats("timeouts", rows)?
        } else {
            vec![false; rows]
        };
        let next_observations = h5.has_array("next_observations");
        let physics = h5.has_array("infos/qpos") && h5.has_array("infos/qvel");
        let spans = spans(&terminals, &timeout_flags, next_observations);
        if spans.is_empty() {
            return Err(bad(
                path,
                "observations",
                "no transitions: every row is the last of an episode and has no next observation",
            ));
        }
        Ok(D4rl {
            h5,
            path: path.to_path_buf(),
            rows,
            obs,
            action,
            next_observations,
            timeouts,
            physics,
            spans,
        })
    }

    /// Transitions in all.
    pub(crate) fn steps(&self) -> usize {
        self.spans.iter().map(|s| s.steps).sum()
    }

    /// Reads the arrays, checked against `shape` (finite numbers, one row
    /// per step), and hands each episode to `f` with its index.
    ///
    /// # Errors
    /// [`ImportError::Bad`] naming the key of the first defect, or what `f`
    /// returns.
    pub(crate) fn read_episodes(
        &self,
        shape: Shape,
        f: &mut dyn FnMut(usize, Episode) -> Result<(), ImportError>,
    ) -> Result<(), ImportError> {
        let (o, a, n) = (shape.obs, shape.action, self.rows);
        let observations = self.h5.floats("observations", Some(n), o)?.0;
        let actions = self.h5.floats("actions", Some(n), a)?.0;
        let rewards = self.h5.floats("rewards", Some(n), 0)?.0;
        let next = if self.next_observations {
            Some(self.h5.floats("next_observations", Some(n), o)?.0)
        } else {
            None
        };
        let physics = match shape.physics {
            Some((nq, nv)) => Some((
                self.h5.floats("infos/qpos", Some(n), nq)?.0,
                self.h5.floats("infos/qvel", Some(n), nv)?.0,
            )),
            None => None,
        };
        for (i, span) in self.spans.iter().enumerate() {
            let rows = span.start..span.start + span.steps;
            let last = rows.end - 1;
            let mut obs = observations[rows.start * o..rows.end * o].to_vec();
            // The episode's final observation: the last kept row's next one.
            match &next {
                Some(next) => obs.extend_from_slice(&next[last * o..rows.end * o]),
                None => obs.extend_from_slice(&observations[rows.end * o..(rows.end + 1) * o]),
            }
            let mut terminations = vec![false; span.steps];
            let mut truncations = vec![false; span.steps];
            terminations[span.steps - 1] = span.terminated;
            truncations[span.steps - 1] = !span.terminated;
            check_ends(
                &self.path,
                &format!("rows {}..{}", rows.start, rows.end),
                &terminations,
                &truncations,
            )?;
            let episode = Episode {
                observations: obs,
                next_observations: next
                    .as_ref()
                    .map(|next| next[rows.start * o..rows.end * o].to_vec()),
                actions: actions[rows.start * a..rows.end * a].to_vec(),
                rewards: rewards[rows.clone()].to_vec(),
                terminations,
                truncations,
                physics: physics
                    .as_ref()
                    .zip(shape.physics)
                    .map(|((qpos, qvel), (nq, nv))| Physics {
                        qpos: qpos[rows.start * nq..rows.end * nq].to_vec(),
                        qvel: qvel[rows.start * nv..rows.end * nv].to_vec(),
                    }),
            };
            f(i, episode)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn span(start: usize, steps: usize, terminated: bool) -> Span {
        Span {
            start,
            steps,
            terminated,
        }
    }

    const T: bool = true;
    const F: bool = false;

    #[test]
    fn timed_out_and_last_rows_are_dropped_unless_next_observations_are_recorded() {
        // Rows: 0 1 [2 terminal] 3 [4 timeout] 5 [6 terminal+timeout] 7 8 (last).
        let terminals = [F, F, T, F, F, F, T, F, F];
        let timeouts = [F, F, F, F, T, F, T, F, F];
        let without = [(0, 3, true), (3, 1, false), (5, 1, false), (7, 1, false)];
        let with = [(0, 3, true), (3, 2, false), (5, 2, false), (7, 2, false)];
        for (next, want) in [(false, without), (true, with)] {
            let want: Vec<Span> = want.iter().map(|&(a, n, t)| span(a, n, t)).collect();
            assert_eq!(spans(&terminals, &timeouts, next), want, "next: {next}");
        }
    }

    #[test]
    fn an_episode_left_without_rows_is_skipped() {
        // A one-row timed-out episode, then a terminal last row.
        let terminals = [F, F, T];
        let timeouts = [T, F, F];
        assert_eq!(spans(&terminals, &timeouts, false), [span(1, 1, false)]);
        assert_eq!(
            spans(&terminals, &timeouts, true),
            [span(0, 1, false), span(1, 2, true)]
        );
        assert!(spans(&[T], &[F], false).is_empty());
    }
}
