//! Finite MDPs, batches of transitions `(s, a, r, s')`, Q tables, and the
//! exact values the learners are checked against: value iteration on the
//! true MDP and on the batch MDP `M_B` of Theorem 1.

use rand::{Rng, RngExt};

use super::{TabularError, check_finite, check_gamma};

/// Relative error value iteration aims for: it stops once a sweep changes
/// no value by more than this times `(1 − γ)(1 + max|Q|)`.
const VI_TOLERANCE: f64 = 1e-12;
/// Or once no value changes by more than this many ulps of `1 + max|Q|`,
/// the rounding noise of a sweep.
const VI_ULPS: f64 = 16.0;
/// Sweeps after which value iteration gives up.
const VI_MAX_ITERATIONS: usize = 10_000_000;

/// A finite MDP with rewards `r(s, a)`, transition distributions
/// `p(·|s, a)` and terminal states (reaching one ends the episode: no
/// bootstrap from it).
#[derive(Clone, Debug, PartialEq)]
pub struct Mdp {
    n_states: usize,
    n_actions: usize,
    reward: Vec<f64>,
    next: Vec<Vec<(usize, f64)>>,
    terminal: Vec<bool>,
}

impl Mdp {
    /// An MDP from `next[s·n_actions + a]`, the list of `(s', p(s'|s, a))`,
    /// `reward[s·n_actions + a]` and the terminal flag of each state.
    pub fn new(
        n_states: usize,
        n_actions: usize,
        next: Vec<Vec<(usize, f64)>>,
        reward: Vec<f64>,
        terminal: Vec<bool>,
    ) -> Result<Self, TabularError> {
        if n_states == 0 || n_actions == 0 {
            return Err(TabularError::EmptyMdp);
        }
        let pairs = n_states * n_actions;
        check_len("transition table", pairs, next.len())?;
        check_len("reward table", pairs, reward.len())?;
        check_len("terminal flags", n_states, terminal.len())?;
        for (i, dist) in next.iter().enumerate() {
            let (state, action) = (i / n_actions, i % n_actions);
            let mut sum = 0.0;
            for &(s_next, p) in dist {
                check_state(s_next, n_states)?;
                if p.is_nan() || p < 0.0 {
                    return Err(TabularError::Probabilities {
                        state,
                        action,
                        sum: p,
                    });
                }
                sum += p;
            }
            if (sum - 1.0).abs() > 1e-9 {
                return Err(TabularError::Probabilities { state, action, sum });
            }
        }
        for &r in &reward {
            check_finite("reward", r)?;
        }
        Ok(Self {
            n_states,
            n_actions,
            reward,
            next,
            terminal,
        })
    }

    /// A deterministic MDP: `s' = next[s·n_actions + a]`.
    pub fn deterministic(
        n_states: usize,
        n_actions: usize,
        next: Vec<usize>,
        reward: Vec<f64>,
        terminal: Vec<bool>,
    ) -> Result<Self, TabularError> {
        let next = next.into_iter().map(|s| vec![(s, 1.0)]).collect();
        Self::new(n_states, n_actions, next, reward, terminal)
    }

    /// The toy MDP of Figure 3: states s0, s1, actions a0, a1, reward 1 for
    /// a1 at s0 and 0 otherwise. a1 at s0 leads to s1 and a0 at s1 back to
    /// s0 (the batch's transitions); the figure's other two arrows are
    /// taken as self-loops, a0 at s0 stays in s0 and a1 at s1 stays in s1
    /// **(decision)**: the text does not give them, and they make
    /// "always a1" the degenerate policy the paper calls it (return 1 once,
    /// then 0 forever).
    pub fn figure3() -> Self {
        Self::deterministic(
            2,
            2,
            vec![0, 1, 0, 1],
            vec![0.0, 1.0, 0.0, 0.0],
            vec![false; 2],
        )
        .expect("the Figure 3 MDP is well formed")
    }

    /// A random deterministic MDP: every `s'` uniform over the states,
    /// every `r(s, a)` uniform in `[reward_low, reward_high)`, every state
    /// but 0 (the start) terminal with probability `terminal_prob`.
    pub fn random_deterministic<R: Rng + ?Sized>(
        config: &RandomMdpConfig,
        rng: &mut R,
    ) -> Result<Self, TabularError> {
        config.validate()?;
        let (n, m) = (config.n_states, config.n_actions);
        let next = (0..n * m).map(|_| rng.random_range(0..n)).collect();
        let reward = (0..n * m)
            .map(|_| {
                config.reward_low + (config.reward_high - config.reward_low) * rng.random::<f64>()
            })
            .collect();
        let terminal = (0..n)
            .map(|s| s != 0 && rng.random_bool(config.terminal_prob))
            .collect();
        Self::deterministic(n, m, next, reward, terminal)
    }

    /// Number of states.
    pub fn n_states(&self) -> usize {
        self.n_states
    }

    /// Number of actions.
    pub fn n_actions(&self) -> usize {
        self.n_actions
    }

    /// `r(s, a)`.
    pub fn reward(&self, state: usize, action: usize) -> f64 {
        self.reward[state * self.n_actions + action]
    }

    /// `p(·|s, a)` as `(s', probability)` entries.
    pub fn next(&self, state: usize, action: usize) -> &[(usize, f64)] {
        &self.next[state * self.n_actions + action]
    }

    /// Whether reaching `state` ends the episode.
    pub fn is_terminal(&self, state: usize) -> bool {
        self.terminal[state]
    }

    /// Whether every `p(·|s, a)` puts all its mass on one state.
    pub fn is_deterministic(&self) -> bool {
        self.next
            .iter()
            .all(|d| d.iter().filter(|&&(_, p)| p > 0.0).count() == 1)
    }

    /// One transition from `(s, a)`, `s'` drawn from `p(·|s, a)`.
    pub fn step<R: Rng + ?Sized>(&self, state: usize, action: usize, rng: &mut R) -> Transition {
        let dist = self.next(state, action);
        let mut u = rng.random::<f64>();
        let mut next_state = dist[dist.len() - 1].0;
        for &(s, p) in dist {
            if u < p {
                next_state = s;
                break;
            }
            u -= p;
        }
        Transition {
            state,
            action,
            reward: self.reward(state, action),
            next_state,
            terminal: self.terminal[next_state],
        }
    }

    /// The optimal `Q*` of the MDP, by value iteration.
    pub fn optimal_q(&self, gamma: f64) -> Result<QTable, TabularError> {
        self.iterate_q(gamma, QTable::max)
    }

    /// `Q^π` of the deterministic policy `policy[s]`.
    pub fn policy_q(&self, policy: &[usize], gamma: f64) -> Result<QTable, TabularError> {
        check_len("policy", self.n_states, policy.len())?;
        for &a in policy {
            check_action(a, self.n_actions)?;
        }
        self.iterate_q(gamma, |q, s| q.get(s, policy[s]))
    }

    /// Value iteration `Q(s,a) ← r(s,a) + γ Σ p(s'|s,a) V(s')` with
    /// `V(s') = value(Q, s')`, 0 at terminal states.
    fn iterate_q(
        &self,
        gamma: f64,
        value: impl Fn(&QTable, usize) -> f64,
    ) -> Result<QTable, TabularError> {
        check_gamma(gamma)?;
        let mut q = QTable::new(self.n_states, self.n_actions, 0.0);
        let mut v = vec![0.0; self.n_states];
        for iteration in 0..VI_MAX_ITERATIONS {
            for (s, vs) in v.iter_mut().enumerate() {
                *vs = if self.terminal[s] { 0.0 } else { value(&q, s) };
            }
            let mut change = 0.0_f64;
            for s in 0..self.n_states {
                for a in 0..self.n_actions {
                    let backup: f64 = self.next(s, a).iter().map(|&(s2, p)| p * v[s2]).sum();
                    let new = self.reward(s, a) + gamma * backup;
                    change = change.max((new - q.get(s, a)).abs());
                    q.set(s, a, new);
                }
            }
            if change <= vi_tolerance(gamma, &q) {
                log::trace!(
                    "MDP value iteration converged after {} sweeps",
                    iteration + 1
                );
                return Ok(q);
            }
        }
        Err(TabularError::NotConverged(VI_MAX_ITERATIONS))
    }
}

/// The change below which value iteration on `q` has converged.
fn vi_tolerance(gamma: f64, q: &QTable) -> f64 {
    (1.0 + q.max_abs()) * (VI_TOLERANCE * (1.0 - gamma)).max(VI_ULPS * f64::EPSILON)
}

/// How a random deterministic MDP and its coherent batch are drawn
/// (Theorem 4 experiments; every value a **(decision)**: the paper runs
/// none).
#[derive(Clone, Debug, PartialEq)]
pub struct RandomMdpConfig {
    /// Number of states (default 20).
    pub n_states: usize,
    /// Number of actions (default 4).
    pub n_actions: usize,
    /// Lower end of the uniform reward (default −1).
    pub reward_low: f64,
    /// Upper end of the uniform reward (default 1).
    pub reward_high: f64,
    /// Probability that a state other than the start is terminal (default 0.05).
    pub terminal_prob: f64,
    /// Probability that the batch holds a given action at a reached state;
    /// at least one is always kept (default 0.5).
    pub batch_action_prob: f64,
}

impl Default for RandomMdpConfig {
    fn default() -> Self {
        Self {
            n_states: 20,
            n_actions: 4,
            reward_low: -1.0,
            reward_high: 1.0,
            terminal_prob: 0.05,
            batch_action_prob: 0.5,
        }
    }
}

impl RandomMdpConfig {
    /// Rejects empty MDPs, non-finite or reversed reward ranges and
    /// probabilities outside [0, 1].
    pub fn validate(&self) -> Result<(), TabularError> {
        if self.n_states == 0 || self.n_actions == 0 {
            return Err(TabularError::EmptyMdp);
        }
        check_finite("reward_low", self.reward_low)?;
        check_finite("reward_high", self.reward_high)?;
        if self.reward_high < self.reward_low {
            return Err(TabularError::OutOfRange {
                what: "reward_high",
                value: self.reward_high,
                range: "[reward_low, ∞)",
            });
        }
        check_probability("terminal_prob", self.terminal_prob)?;
        check_probability("batch_action_prob", self.batch_action_prob)
    }

    /// The largest |reward| the MDP can have.
    pub fn max_abs_reward(&self) -> f64 {
        self.reward_low.abs().max(self.reward_high.abs())
    }
}

/// One observed transition `(s, a, r, s')`; `terminal` when `s'` ends the
/// episode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition {
    /// `s`.
    pub state: usize,
    /// `a`.
    pub action: usize,
    /// `r`.
    pub reward: f64,
    /// `s'`.
    pub next_state: usize,
    /// Whether `s'` is terminal (no bootstrap).
    pub terminal: bool,
}

/// Which actions the max in a bootstrap `max_a' Q(s', a')` ranges over.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MaxOver {
    /// Only `a'` with `(s', a')` in the batch (eq. 2; KBRL's `V` in §C).
    BatchActions,
    /// Every action, unseen pairs included (plain Q-learning).
    AllActions,
}

/// A fixed batch of transitions over a finite state and action space.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    n_states: usize,
    n_actions: usize,
    transitions: Vec<Transition>,
    /// Per state, the actions `a` with `(s, a)` in the batch, ascending.
    actions: Vec<Vec<usize>>,
}

impl Batch {
    /// A batch of `transitions` over `n_states` states and `n_actions`
    /// actions; duplicates are kept (they weight `p_B`).
    pub fn new(
        n_states: usize,
        n_actions: usize,
        transitions: Vec<Transition>,
    ) -> Result<Self, TabularError> {
        if n_states == 0 || n_actions == 0 {
            return Err(TabularError::EmptyMdp);
        }
        if transitions.is_empty() {
            return Err(TabularError::EmptyBatch);
        }
        let mut actions = vec![Vec::new(); n_states];
        for t in &transitions {
            check_state(t.state, n_states)?;
            check_state(t.next_state, n_states)?;
            check_action(t.action, n_actions)?;
            check_finite("reward", t.reward)?;
            let at: &mut Vec<usize> = &mut actions[t.state];
            if let Err(i) = at.binary_search(&t.action) {
                at.insert(i, t.action);
            }
        }
        Ok(Self {
            n_states,
            n_actions,
            transitions,
            actions,
        })
    }

    /// The Figure 3 batch `{(s0, a1, 1, s1), (s1, a0, 0, s0)}`.
    pub fn figure3() -> Self {
        let t = |state, action, reward, next_state| Transition {
            state,
            action,
            reward,
            next_state,
            terminal: false,
        };
        Self::new(2, 2, vec![t(0, 1, 1.0, 1), t(1, 0, 0.0, 0)])
            .expect("the Figure 3 batch is well formed")
    }

    /// A coherent batch (Definition 1) collected in `mdp` from `start`:
    /// every reached non-terminal state gets, for each action independently
    /// with probability `action_prob` (at least one action always), one
    /// transition with `s'` drawn from the MDP; every `s'` is then reached.
    pub fn coherent<R: Rng + ?Sized>(
        mdp: &Mdp,
        start: usize,
        action_prob: f64,
        rng: &mut R,
    ) -> Result<Self, TabularError> {
        check_state(start, mdp.n_states)?;
        check_probability("action_prob", action_prob)?;
        if mdp.is_terminal(start) {
            return Err(TabularError::TerminalStart(start));
        }
        let mut reached = vec![false; mdp.n_states];
        reached[start] = true;
        let mut frontier = vec![start];
        let mut transitions = Vec::new();
        while let Some(s) = frontier.pop() {
            let mut chosen: Vec<usize> = (0..mdp.n_actions)
                .filter(|_| rng.random_bool(action_prob))
                .collect();
            if chosen.is_empty() {
                chosen.push(rng.random_range(0..mdp.n_actions));
            }
            for a in chosen {
                let t = mdp.step(s, a, rng);
                if !t.terminal && !reached[t.next_state] {
                    reached[t.next_state] = true;
                    frontier.push(t.next_state);
                }
                transitions.push(t);
            }
        }
        Self::new(mdp.n_states, mdp.n_actions, transitions)
    }

    /// Number of states of the underlying MDP.
    pub fn n_states(&self) -> usize {
        self.n_states
    }

    /// Number of actions of the underlying MDP.
    pub fn n_actions(&self) -> usize {
        self.n_actions
    }

    /// The transitions, in batch order.
    pub fn transitions(&self) -> &[Transition] {
        &self.transitions
    }

    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.transitions.len()
    }

    /// Whether the batch has no transitions (never: [`Batch::new`] rejects that).
    pub fn is_empty(&self) -> bool {
        self.transitions.is_empty()
    }

    /// The actions `a` with `(s, a)` in the batch, ascending.
    pub fn actions_at(&self, state: usize) -> &[usize] {
        &self.actions[state]
    }

    /// Whether `(s, a)` is in the batch.
    pub fn contains(&self, state: usize, action: usize) -> bool {
        self.actions[state].binary_search(&action).is_ok()
    }

    /// Whether `s` is in the batch (some transition starts from it).
    pub fn has_state(&self, state: usize) -> bool {
        !self.actions[state].is_empty()
    }

    /// Every distinct `(s, a)` of the batch, ordered by state then action.
    pub fn pairs(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.actions
            .iter()
            .enumerate()
            .flat_map(|(s, at)| at.iter().map(move |&a| (s, a)))
    }

    /// Definition 1: every non-terminal `s'` of the batch is a state of the batch.
    pub fn is_coherent(&self) -> bool {
        self.transitions
            .iter()
            .all(|t| t.terminal || self.has_state(t.next_state))
    }

    /// The optimal value of the batch MDP `M_B` (Theorem 1): for `(s, a)`
    /// in the batch, `p_B(s'|s,a) = N(s,a,s') / N(s,a)` with the mean
    /// observed reward, bootstrapping `max_{a'} Q(s', a')` over `max_over`;
    /// pairs outside the batch keep `q_init` (they lead to `s_init`). With
    /// [`MaxOver::BatchActions`] this is `Q*_B` of Theorem 4; a state `s'`
    /// with no batch action (an incoherent batch) is worth `q_init`.
    pub fn optimal_q(
        &self,
        gamma: f64,
        max_over: MaxOver,
        q_init: f64,
    ) -> Result<QTable, TabularError> {
        check_gamma(gamma)?;
        check_finite("q_init", q_init)?;
        let mut q = QTable::new(self.n_states, self.n_actions, q_init);
        let pairs: Vec<(usize, usize)> = self.pairs().collect();
        let mut entries: Vec<Vec<&Transition>> = vec![Vec::new(); self.n_states * self.n_actions];
        for t in &self.transitions {
            entries[t.state * self.n_actions + t.action].push(t);
        }
        let mut v = vec![0.0; self.n_states];
        for iteration in 0..VI_MAX_ITERATIONS {
            for (s, vs) in v.iter_mut().enumerate() {
                *vs = self.bootstrap(&q, s, max_over, q_init);
            }
            let mut change = 0.0_f64;
            for &(s, a) in &pairs {
                let observed = &entries[s * self.n_actions + a];
                let sum: f64 = observed
                    .iter()
                    .map(|t| {
                        t.reward
                            + if t.terminal {
                                0.0
                            } else {
                                gamma * v[t.next_state]
                            }
                    })
                    .sum();
                let new = sum / observed.len() as f64;
                change = change.max((new - q.get(s, a)).abs());
                q.set(s, a, new);
            }
            if change <= vi_tolerance(gamma, &q) {
                log::trace!(
                    "batch-MDP value iteration converged after {} sweeps",
                    iteration + 1
                );
                return Ok(q);
            }
        }
        Err(TabularError::NotConverged(VI_MAX_ITERATIONS))
    }

    /// `max_{a'} Q(s', a')` over `max_over`; `q_init` if `s'` has no batch action
    /// and only batch actions count.
    pub(crate) fn bootstrap(
        &self,
        q: &QTable,
        state: usize,
        max_over: MaxOver,
        q_init: f64,
    ) -> f64 {
        match max_over {
            MaxOver::AllActions => q.max(state),
            MaxOver::BatchActions => self.actions[state]
                .iter()
                .map(|&a| q.get(state, a))
                .reduce(f64::max)
                .unwrap_or(q_init),
        }
    }

    /// The batch-constrained greedy policy `argmax_{a: (s,a) ∈ B} Q(s, a)`
    /// (lowest action on ties); `None` at states outside the batch.
    pub fn constrained_greedy(&self, q: &QTable) -> Vec<Option<usize>> {
        (0..self.n_states)
            .map(|s| argmax(self.actions[s].iter().map(|&a| (a, q.get(s, a)))))
            .collect()
    }

    /// The largest `|q1(s,a) − q2(s,a)|` over the batch's pairs.
    pub fn max_abs_diff(&self, q1: &QTable, q2: &QTable) -> f64 {
        self.pairs()
            .map(|(s, a)| (q1.get(s, a) - q2.get(s, a)).abs())
            .fold(0.0, f64::max)
    }
}

/// A table `Q(s, a)` over a finite state and action space.
#[derive(Clone, Debug, PartialEq)]
pub struct QTable {
    n_states: usize,
    n_actions: usize,
    values: Vec<f64>,
}

impl QTable {
    /// Every entry `init`.
    pub fn new(n_states: usize, n_actions: usize, init: f64) -> Self {
        Self {
            n_states,
            n_actions,
            values: vec![init; n_states * n_actions],
        }
    }

    /// Number of states.
    pub fn n_states(&self) -> usize {
        self.n_states
    }

    /// Number of actions.
    pub fn n_actions(&self) -> usize {
        self.n_actions
    }

    /// `Q(s, a)`.
    pub fn get(&self, state: usize, action: usize) -> f64 {
        self.values[state * self.n_actions + action]
    }

    /// Sets `Q(s, a)`.
    pub fn set(&mut self, state: usize, action: usize, value: f64) {
        self.values[state * self.n_actions + action] = value;
    }

    /// `Q(s, ·)`.
    pub fn row(&self, state: usize) -> &[f64] {
        &self.values[state * self.n_actions..(state + 1) * self.n_actions]
    }

    /// `max_a Q(s, a)`.
    pub fn max(&self, state: usize) -> f64 {
        self.row(state)
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// The largest `|Q(s, a)|`.
    pub fn max_abs(&self) -> f64 {
        self.values.iter().fold(0.0, |m, v| m.max(v.abs()))
    }

    /// The greedy policy `argmax_a Q(s, a)` over all actions (lowest action on ties).
    pub fn greedy(&self) -> Vec<usize> {
        (0..self.n_states)
            .map(|s| argmax(self.row(s).iter().copied().enumerate()).expect("at least one action"))
            .collect()
    }
}

/// The action of the largest value, the first one on ties; `None` if empty.
pub(crate) fn argmax(values: impl Iterator<Item = (usize, f64)>) -> Option<usize> {
    values
        .fold(None, |best: Option<(usize, f64)>, (a, v)| match best {
            Some((_, bv)) if bv >= v => best,
            _ => Some((a, v)),
        })
        .map(|(a, _)| a)
}

fn check_len(what: &'static str, expected: usize, actual: usize) -> Result<(), TabularError> {
    if expected == actual {
        Ok(())
    } else {
        Err(TabularError::Length {
            what,
            expected,
            actual,
        })
    }
}

pub(crate) fn check_state(state: usize, n_states: usize) -> Result<(), TabularError> {
    if state < n_states {
        Ok(())
    } else {
        Err(TabularError::State { state, n_states })
    }
}

pub(crate) fn check_action(action: usize, n_actions: usize) -> Result<(), TabularError> {
    if action < n_actions {
        Ok(())
    } else {
        Err(TabularError::Action { action, n_actions })
    }
}

fn check_probability(what: &'static str, value: f64) -> Result<(), TabularError> {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        Err(TabularError::OutOfRange {
            what,
            value,
            range: "[0, 1]",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    const GAMMA: f64 = 0.99;

    #[test]
    fn figure3_optimal_q_matches_closed_form() {
        let q = Mdp::figure3().optimal_q(GAMMA).unwrap();
        let d = 1.0 - GAMMA * GAMMA;
        assert!((q.get(0, 1) - 1.0 / d).abs() < 1e-9);
        assert!((q.get(1, 0) - GAMMA / d).abs() < 1e-9);
        assert!((q.get(0, 0) - GAMMA / d).abs() < 1e-9);
        assert!((q.get(1, 1) - GAMMA * GAMMA / d).abs() < 1e-9);
        assert_eq!(q.greedy(), vec![1, 0]);
        let always_a1 = Mdp::figure3().policy_q(&[1, 1], GAMMA).unwrap();
        assert!(
            (always_a1.get(0, 1) - 1.0).abs() < 1e-9,
            "one reward, then 0 forever"
        );
    }

    #[test]
    fn coherent_batches_are_coherent() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..50 {
            let mdp = Mdp::random_deterministic(&RandomMdpConfig::default(), &mut rng).unwrap();
            let batch = Batch::coherent(&mdp, 0, 0.5, &mut rng).unwrap();
            assert!(batch.is_coherent());
            assert!(batch.has_state(0));
            for t in batch.transitions() {
                assert_eq!(mdp.next(t.state, t.action), &[(t.next_state, 1.0)]);
                assert_eq!(t.reward, mdp.reward(t.state, t.action));
                assert_eq!(t.terminal, mdp.is_terminal(t.next_state));
            }
        }
        let incoherent = Batch::new(
            3,
            1,
            vec![Transition {
                state: 0,
                action: 0,
                reward: 0.0,
                next_state: 1,
                terminal: false,
            }],
        )
        .unwrap();
        assert!(!incoherent.is_coherent());
    }

    /// Definition 4 checked by brute force: `Q*_B` from value iteration on
    /// the batch MDP is, at every batch pair, the largest true `Q^π` over
    /// all batch-constrained deterministic policies.
    #[test]
    fn batch_value_iteration_is_best_batch_constrained_policy() {
        let config = RandomMdpConfig {
            n_states: 5,
            n_actions: 3,
            ..RandomMdpConfig::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..30 {
            let mdp = Mdp::random_deterministic(&config, &mut rng).unwrap();
            let batch = Batch::coherent(&mdp, 0, 0.5, &mut rng).unwrap();
            let q_b = batch.optimal_q(GAMMA, MaxOver::BatchActions, 0.0).unwrap();
            let choices: Vec<Vec<usize>> = (0..5)
                .map(|s| {
                    if batch.has_state(s) {
                        batch.actions_at(s).to_vec()
                    } else {
                        vec![0]
                    }
                })
                .collect();
            let mut best = QTable::new(5, 3, f64::NEG_INFINITY);
            let total: usize = choices.iter().map(Vec::len).product();
            for mut code in 0..total {
                let policy: Vec<usize> = choices
                    .iter()
                    .map(|c| {
                        let a = c[code % c.len()];
                        code /= c.len();
                        a
                    })
                    .collect();
                let q_pi = mdp.policy_q(&policy, GAMMA).unwrap();
                for (s, a) in batch.pairs() {
                    best.set(s, a, best.get(s, a).max(q_pi.get(s, a)));
                }
            }
            assert!(batch.max_abs_diff(&q_b, &best) < 1e-9);
        }
    }

    #[test]
    fn invalid_inputs_are_rejected() {
        assert!(matches!(
            Mdp::new(1, 1, vec![vec![(0, 0.5)]], vec![0.0], vec![false]),
            Err(TabularError::Probabilities { .. })
        ));
        assert!(matches!(
            Mdp::deterministic(1, 1, vec![1], vec![0.0], vec![false]),
            Err(TabularError::State { .. })
        ));
        assert_eq!(Batch::new(1, 1, vec![]), Err(TabularError::EmptyBatch));
        assert_eq!(Mdp::figure3().optimal_q(1.0), Err(TabularError::Gamma(1.0)));
        let bad = RandomMdpConfig {
            terminal_prob: 1.5,
            ..RandomMdpConfig::default()
        };
        assert!(bad.validate().is_err());
    }
}
