//! Progress display: indicatif bars on a terminal, plain periodic lines when
//! stderr is not one (logs, Slurm).

use std::io::IsTerminal;
use std::sync::Mutex;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

/// One bar per long task, under a shared [`MultiProgress`].
pub struct Bars {
    multi: MultiProgress,
    terminal: bool,
}

impl Bars {
    /// Bars on stderr (hidden, with plain lines instead, when it is not a terminal).
    pub fn new() -> Self {
        let terminal = std::io::stderr().is_terminal();
        let target = if terminal {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        };
        Bars {
            multi: MultiProgress::with_draw_target(target),
            terminal,
        }
    }

    /// A line above the bars (plain on stderr when it is not a terminal).
    pub fn note(&self, message: &str) {
        if self.terminal {
            let _ = self.multi.println(format!("batchrl: {message}"));
        } else {
            eprintln!("batchrl: {message}");
        }
    }

    /// A new task of `total` units.
    pub fn task(&self, what: &str, total: u64, unit: &str) -> Task {
        let bar = self.multi.add(ProgressBar::new(total));
        bar.set_style(
            ProgressStyle::with_template(&format!(
                "{{prefix:.bold}} [{{bar:30.cyan/blue}}] {{human_pos}}/{{human_len}} {unit} {{per_sec}} ETA {{eta}} {{msg}}"
            ))
            .expect("a valid template")
            .progress_chars("=> "),
        );
        bar.set_prefix(what.to_string());
        Task {
            bar,
            terminal: self.terminal,
            what: what.to_string(),
            last_line: Mutex::new(Instant::now()),
            started: Instant::now(),
        }
    }
}

/// One bar.
pub struct Task {
    bar: ProgressBar,
    terminal: bool,
    what: String,
    last_line: Mutex<Instant>,
    started: Instant,
}

impl Task {
    /// `n` more units done.
    pub fn advance(&self, n: u64) {
        self.bar.inc(n);
        self.plain_line(false);
    }

    /// Sets the total.
    pub fn set_length(&self, total: u64) {
        self.bar.set_length(total);
    }

    /// Sets the position.
    pub fn set(&self, pos: u64) {
        self.bar.set_position(pos);
        self.plain_line(false);
    }

    /// A short status shown after the bar (e.g. the last return).
    pub fn message(&self, msg: String) {
        self.bar.set_message(msg);
    }

    /// Ends the bar with a final message.
    pub fn finish(&self, msg: &str) {
        self.bar.finish_with_message(msg.to_string());
        if !self.terminal {
            eprintln!(
                "{}: done in {:.0?}: {msg}",
                self.what,
                self.started.elapsed()
            );
        }
    }

    fn plain_line(&self, force: bool) {
        if self.terminal {
            return;
        }
        let mut last = self.last_line.lock().expect("not poisoned");
        if force || last.elapsed() >= Duration::from_secs(30) {
            *last = Instant::now();
            let (pos, len) = (self.bar.position(), self.bar.length().unwrap_or(0));
            eprintln!("{}: {pos}/{len} {}", self.what, self.bar.message());
        }
    }
}

/// A [`batch_gen::Progress`] drawing one bar per generation phase.
pub struct GenProgress<'a> {
    bars: &'a Bars,
    current: Mutex<Option<Task>>,
    stop: Option<&'a crate::lease::Lease>,
}

impl<'a> GenProgress<'a> {
    /// Bars under `bars`.
    pub fn new(bars: &'a Bars) -> Self {
        GenProgress {
            bars,
            current: Mutex::new(None),
            stop: None,
        }
    }

    /// Bars under `bars`, for work that stops when the sweep holding
    /// `lease` stops (not when the lease is lost: the batch files are
    /// written atomically under content-addressed names, so a former
    /// holder writes the same bytes and may as well finish).
    pub fn stopping_with(bars: &'a Bars, lease: &'a crate::lease::Lease) -> Self {
        GenProgress {
            stop: Some(lease),
            ..GenProgress::new(bars)
        }
    }
}

impl batch_gen::Progress for GenProgress<'_> {
    fn start(&self, what: &str, total: u64) {
        *self.current.lock().expect("not poisoned") = Some(self.bars.task(what, total, "steps"));
    }

    fn advance(&self, n: u64) {
        if let Some(task) = &*self.current.lock().expect("not poisoned") {
            task.advance(n);
        }
    }

    fn finish(&self, message: &str) {
        if let Some(task) = self.current.lock().expect("not poisoned").take() {
            task.finish(message);
        }
    }

    fn note(&self, message: &str) {
        self.bars.note(message);
    }

    fn stopped(&self) -> bool {
        self.stop
            .is_some_and(|l| l.stop_flag().load(Ordering::Relaxed) && !l.lost())
    }
}
