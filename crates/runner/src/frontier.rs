//! The scheduler's view of a sweep in memory: which cells are done, which
//! can run, which wait on whom, and which a failure blocks. Every update
//! touches only the cells it concerns, so a sweep of n cells is scheduled
//! in O(n log n) steps however long it runs; the file system is asked only
//! about the cells another process may be finishing (`watched`).

use std::collections::BTreeSet;

/// The state of a sweep's cells as this process knows it.
pub struct Frontier {
    deps: Vec<Vec<usize>>,
    dependents: Vec<Vec<usize>>,
    mine: Vec<bool>,
    done: Vec<bool>,
    blocked: Vec<bool>,
    /// Dependencies not yet done, per cell.
    unmet: Vec<usize>,
    /// This process's cells that can start now, lowest index first.
    ready: BTreeSet<usize>,
    /// Cells this process runs.
    running: BTreeSet<usize>,
    /// This process's ready cells whose lock another process holds.
    held: BTreeSet<usize>,
    /// Not-done cells of others that this process's cells need.
    needed: BTreeSet<usize>,
}

impl Frontier {
    /// The frontier of cells with dependencies `deps`, of which `mine` are
    /// this process's; `done` and `failed` say how each stands now.
    pub fn new(
        deps: Vec<Vec<usize>>,
        mine: impl Fn(usize) -> bool,
        done: impl Fn(usize) -> bool,
        failed: impl Fn(usize) -> bool,
    ) -> Self {
        let n = deps.len();
        let mut dependents = vec![Vec::new(); n];
        for (i, ds) in deps.iter().enumerate() {
            for &d in ds {
                dependents[d].push(i);
            }
        }
        let mine: Vec<bool> = (0..n).map(mine).collect();
        let done: Vec<bool> = (0..n).map(done).collect();
        let unmet: Vec<usize> = deps
            .iter()
            .map(|ds| ds.iter().filter(|&&d| !done[d]).count())
            .collect();
        let mut f = Frontier {
            deps,
            dependents,
            mine,
            done,
            blocked: vec![false; n],
            unmet,
            ready: BTreeSet::new(),
            running: BTreeSet::new(),
            held: BTreeSet::new(),
            needed: BTreeSet::new(),
        };
        for i in 0..n {
            if !f.done[i] && failed(i) {
                f.block(i);
            }
        }
        for i in 0..n {
            f.enqueue(i);
            if f.mine[i] && !f.done[i] {
                for k in 0..f.deps[i].len() {
                    let d = f.deps[i][k];
                    if !f.done[d] && !f.mine[d] {
                        f.needed.insert(d);
                    }
                }
            }
        }
        f
    }

    fn enqueue(&mut self, i: usize) {
        if self.mine[i]
            && !self.done[i]
            && !self.blocked[i]
            && self.unmet[i] == 0
            && !self.running.contains(&i)
            && !self.held.contains(&i)
        {
            self.ready.insert(i);
        }
    }

    /// Blocks `i` and every cell that needs it, at any depth.
    fn block(&mut self, i: usize) {
        let mut stack = vec![i];
        while let Some(c) = stack.pop() {
            if self.blocked[c] || self.done[c] {
                continue;
            }
            self.blocked[c] = true;
            self.ready.remove(&c);
            self.held.remove(&c);
            stack.extend(self.dependents[c].iter().copied());
        }
    }

    /// The lowest ready cell, now counted as running (the caller claims
    /// its lock, and calls [`Frontier::held_elsewhere`] if that fails).
    pub fn start_next(&mut self) -> Option<usize> {
        let i = self.ready.pop_first()?;
        self.running.insert(i);
        Some(i)
    }

    /// `i`, taken by [`Frontier::start_next`], is held by another process:
    /// it is watched until that one finishes it or lets it go.
    pub fn held_elsewhere(&mut self, i: usize) {
        self.running.remove(&i);
        self.held.insert(i);
    }

    /// `i` stopped here without finishing (interrupted, or its lease lost):
    /// watched like a cell another process holds.
    pub fn stopped(&mut self, i: usize) {
        self.held_elsewhere(i);
    }

    /// `i` is done (here or by another process).
    pub fn mark_done(&mut self, i: usize) {
        self.running.remove(&i);
        self.held.remove(&i);
        self.ready.remove(&i);
        self.needed.remove(&i);
        if std::mem::replace(&mut self.done[i], true) {
            return;
        }
        for k in 0..self.dependents[i].len() {
            let j = self.dependents[i][k];
            self.unmet[j] -= 1;
            self.enqueue(j);
        }
    }

    /// `i` failed: it and what needs it are blocked.
    pub fn mark_failed(&mut self, i: usize) {
        self.running.remove(&i);
        self.needed.remove(&i);
        self.block(i);
    }

    /// Cells held elsewhere become ready again (their lock may be free or
    /// stale by now); the caller first checks which of them are done.
    pub fn retry_held(&mut self) {
        for i in std::mem::take(&mut self.held) {
            self.enqueue(i);
        }
    }

    /// The cells whose state only the file system can tell: this process's
    /// cells another holds, and others' cells this process needs.
    pub fn watched(&self) -> Vec<usize> {
        self.held.iter().chain(&self.needed).copied().collect()
    }

    /// This process's cells that are neither done, blocked nor running.
    pub fn waiting(&self) -> Vec<usize> {
        (0..self.deps.len())
            .filter(|&i| {
                self.mine[i] && !self.done[i] && !self.blocked[i] && !self.running.contains(&i)
            })
            .collect()
    }

    /// Whether this process has nothing left to run or wait for: every one
    /// of its cells is done or blocked.
    pub fn finished(&self) -> bool {
        self.running.is_empty()
            && (0..self.deps.len()).all(|i| !self.mine[i] || self.done[i] || self.blocked[i])
    }

    /// Whether `i` is known to be done.
    pub fn is_done(&self, i: usize) -> bool {
        self.done[i]
    }

    /// Whether `i` failed or needs a cell that did.
    pub fn is_blocked(&self, i: usize) -> bool {
        self.blocked[i]
    }

    /// Whether a ready cell is waiting to start.
    pub fn has_ready(&self) -> bool {
        !self.ready.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 0 ← 2, 1 ← 2, 2 ← 3, 2 ← 4 (3 and 4 need 2, which needs 0 and 1).
    fn diamond() -> Vec<Vec<usize>> {
        vec![vec![], vec![], vec![0, 1], vec![2], vec![2]]
    }

    #[test]
    fn cells_start_in_index_order_once_their_dependencies_are_done() {
        let mut f = Frontier::new(diamond(), |_| true, |_| false, |_| false);
        assert_eq!(f.start_next(), Some(0));
        assert_eq!(f.start_next(), Some(1));
        assert_eq!(f.start_next(), None, "2 needs 0 and 1");
        f.mark_done(0);
        assert_eq!(f.start_next(), None);
        f.mark_done(1);
        assert_eq!(f.start_next(), Some(2));
        f.mark_done(2);
        assert_eq!((f.start_next(), f.start_next()), (Some(3), Some(4)));
        assert!(!f.finished());
        f.mark_done(3);
        f.mark_done(4);
        assert!(f.finished());
    }

    #[test]
    fn a_failure_blocks_what_needs_it_at_any_depth() {
        let mut f = Frontier::new(diamond(), |_| true, |_| false, |i| i == 1);
        assert_eq!(f.start_next(), Some(0));
        assert_eq!(f.start_next(), None);
        f.mark_done(0);
        assert!(f.is_blocked(2) && f.is_blocked(3) && f.is_blocked(4));
        assert!(f.finished(), "nothing left to run or wait for");
        // A failure found while running blocks alike.
        let mut f = Frontier::new(diamond(), |_| true, |_| false, |_| false);
        let (a, b) = (f.start_next().unwrap(), f.start_next().unwrap());
        f.mark_done(a);
        f.mark_failed(b);
        assert!(f.is_blocked(4) && f.finished());
    }

    #[test]
    fn a_shard_watches_what_others_hold_or_it_needs() {
        // This process runs 3 and 4 only; 0, 1 and 2 are another's.
        let mut f = Frontier::new(diamond(), |i| i >= 3, |i| i == 0, |_| false);
        assert_eq!(f.start_next(), None);
        assert_eq!(f.watched(), vec![2], "the not-done dependency of its cells");
        assert!(!f.finished());
        f.mark_done(1);
        f.mark_done(2);
        assert_eq!(f.watched(), Vec::<usize>::new());
        let i = f.start_next().unwrap();
        f.held_elsewhere(i);
        assert_eq!(f.watched(), vec![3]);
        assert_eq!(f.start_next(), Some(4));
        f.retry_held();
        assert_eq!(f.start_next(), Some(3));
        f.mark_done(3);
        f.mark_done(4);
        assert!(f.finished());
        assert_eq!(f.waiting(), Vec::<usize>::new());
    }

    #[test]
    fn a_hundred_thousand_cells_schedule_in_well_under_a_second() {
        // Not a timing assert: a quadratic scheduler would not finish at all
        // in the test's time, a linear one does it in milliseconds.
        let n = 100_000;
        let deps: Vec<Vec<usize>> = (0..n)
            .map(|i| if i < 100 { vec![] } else { vec![i % 100] })
            .collect();
        let mut f = Frontier::new(deps, |_| true, |_| false, |_| false);
        let mut ran = 0;
        while let Some(i) = f.start_next() {
            f.mark_done(i);
            ran += 1;
        }
        assert_eq!(ran, n);
        assert!(f.finished());
    }
}
