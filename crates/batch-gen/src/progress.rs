//! How long generations report their progress (the runner draws bars).

/// Receives the progress of a long generation.
pub trait Progress: Sync {
    /// A new phase of `total` units (env steps) called `what` begins.
    fn start(&self, what: &str, total: u64);
    /// `n` more units are done.
    fn advance(&self, n: u64);
    /// The current phase is finished, with a one-line result.
    fn finish(&self, message: &str);
    /// A message outside any phase, e.g. that a damaged cached file was set aside.
    fn note(&self, message: &str);
    /// Whether the work must stop now (an interrupted sweep): the long loops
    /// ask at every step and return [`GenError::Stopped`](crate::GenError::Stopped),
    /// leaving nothing behind (a behavioural training or a batch restarts).
    fn stopped(&self) -> bool {
        false
    }
}

/// Reports nothing.
pub struct Silent;

impl Progress for Silent {
    fn start(&self, _: &str, _: u64) {}
    fn advance(&self, _: u64) {}
    fn finish(&self, _: &str) {}
    fn note(&self, _: &str) {}
}
