//! Cell locks as leases. A lock file names its holder with a token
//! (`host pid nonce`); the holder refreshes the file's modification time
//! every few seconds. A lock not refreshed for longer than the timeout is
//! stale on any host (its holder died, its node died, or it is stopped), and
//! so is one of a process of this host that is gone; a stale lock is taken
//! over. An empty or unparsable lock (a holder killed between creating and
//! writing it) is judged by its age alone.
//!
//! Creating a lock is atomic (`create_new`). Taking one over, refreshing
//! and releasing it happen under an exclusive `flock` of a sibling `.guard`
//! file (removed with the lock it guards; a process that locked a guard
//! removed meanwhile notices and opens it afresh), so a taker's "stale, remove it, create mine"
//! and a holder's "still mine, touch it" never interleave: two takers can
//! never both win, and a holder that was taken over learns it at its next
//! refresh.

use std::fs::{File, OpenOptions};
use std::io::{ErrorKind, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// The default lease timeout (`--lock-timeout`): long enough that a holder
/// on a busy node, a shared file system stalling for a minute or clocks a
/// minute apart between nodes never lose a lease they still hold; short
/// enough that a dead node's cells are picked up within minutes, small next
/// to cells that run for tens of minutes to hours.
pub const DEFAULT_TIMEOUT_SECS: f64 = 300.0;

/// How often a holder refreshes its leases: a twentieth of the timeout, at
/// most every 5 s and at least every 50 ms.
pub fn refresh_every(timeout: Duration) -> Duration {
    (timeout / 20).clamp(Duration::from_millis(50), Duration::from_secs(5))
}

/// Parses `--lock-timeout SECONDS` (a positive number, fractions allowed).
pub fn parse_timeout(text: &str) -> Result<Duration, String> {
    let secs: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("{text}: not a number of seconds"))?;
    if !(secs.is_finite() && secs > 0.0) {
        return Err(format!("{text}: must be a positive number of seconds"));
    }
    Duration::try_from_secs_f64(secs).map_err(|e| format!("{text}: {e}"))
}

fn hostname() -> &'static str {
    static HOST: OnceLock<String> = OnceLock::new();
    HOST.get_or_init(|| {
        std::fs::read_to_string("/proc/sys/kernel/hostname")
            .map(|h| h.trim().to_string())
            .ok()
            .filter(|h| !h.is_empty() && !h.contains(char::is_whitespace))
            .unwrap_or_else(|| "localhost".into())
    })
}

/// This process's part of every token it writes: the time it first took a
/// lock, in ns. With a per-lock counter it tells this process's locks from
/// a dead one's that had the same pid.
fn process_nonce() -> &'static str {
    static NONCE: OnceLock<String> = OnceLock::new();
    NONCE.get_or_init(|| {
        let ns = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        format!("{ns:x}")
    })
}

/// A fresh token of this process: `host pid nonce`.
fn new_token() -> String {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    format!(
        "{} {} {}-{n}",
        hostname(),
        std::process::id(),
        process_nonce()
    )
}

/// Who a lock file names: `host pid [nonce]`.
#[derive(Clone, Debug, PartialEq, Eq)]
struct Holder {
    host: String,
    pid: u32,
    nonce: String,
}

fn parse_holder(text: &str) -> Option<Holder> {
    let mut parts = text.split_whitespace();
    let host = parts.next()?.to_string();
    let pid = parts.next()?.parse().ok()?;
    let nonce = parts.next().unwrap_or("").to_string();
    if parts.next().is_some() {
        return None;
    }
    Some(Holder { host, pid, nonce })
}

impl Holder {
    /// A holder on this host that cannot be running: its process is gone,
    /// or it claims this process's pid with a nonce this process never wrote.
    fn gone(&self) -> bool {
        if self.host != hostname() {
            return false;
        }
        if self.pid == std::process::id() {
            return !self.nonce.starts_with(&format!("{}-", process_nonce()));
        }
        !Path::new("/proc").join(self.pid.to_string()).exists()
    }
}

/// What a lock file says, and how long ago it was last refreshed.
#[derive(Clone, Debug)]
pub struct Seen {
    /// Its holder; `None` when the file is empty or unparsable.
    holder: Option<Holder>,
    /// `empty` or `unparsable` when there is no holder.
    problem: &'static str,
    /// Time since its modification time (zero if that is in the future).
    age: Duration,
}

impl Seen {
    /// Whether it may be taken over.
    pub fn stale(&self, timeout: Duration) -> bool {
        self.staleness(timeout).is_some()
    }

    /// Why it may be taken over, if it may.
    fn staleness(&self, timeout: Duration) -> Option<&'static str> {
        if self.holder.as_ref().is_some_and(Holder::gone) {
            Some("its process is gone")
        } else if self.age > timeout {
            Some("older than the lock timeout")
        } else {
            None
        }
    }

    /// Who holds it, for messages: `host:pid, refreshed 12 s ago`.
    pub fn describe(&self) -> String {
        let age = self.age.as_secs();
        match &self.holder {
            Some(h) => format!("locked by {}:{}, refreshed {age} s ago", h.host, h.pid),
            None => format!(
                "locked by an {} lock file, modified {age} s ago",
                self.problem
            ),
        }
    }
}

fn io_message(what: &str, path: &Path, e: &std::io::Error) -> String {
    format!("{what} {}: {e}", path.display())
}

/// Reads `lock`: `Ok(None)` when there is none.
///
/// # Errors
/// If it exists but cannot be read (a directory, an I/O error), with a
/// message naming it.
pub fn inspect(lock: &Path) -> Result<Option<Seen>, String> {
    let read = |e: std::io::Error| io_message("cannot read the lock file", lock, &e);
    let mut file = match File::open(lock) {
        Ok(f) => f,
        Err(e) if e.kind() == ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(read(e)),
    };
    let modified = file.metadata().and_then(|m| m.modified()).map_err(read)?;
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(&mut file, &mut bytes).map_err(read)?;
    let text = String::from_utf8_lossy(&bytes);
    let parsed = parse_holder(&text);
    let problem = if text.trim().is_empty() {
        "empty"
    } else {
        "unparsable"
    };
    Ok(Some(Seen {
        holder: parsed,
        problem,
        age: SystemTime::now()
            .duration_since(modified)
            .unwrap_or(Duration::ZERO),
    }))
}

/// Creates `lock` holding `token`; `Ok(false)` if it already exists.
fn create(lock: &Path, token: &str) -> Result<bool, String> {
    let mut file = match OpenOptions::new().write(true).create_new(true).open(lock) {
        Ok(f) => f,
        Err(e) if e.kind() == ErrorKind::AlreadyExists => return Ok(false),
        Err(e) => return Err(io_message("cannot create the lock file", lock, &e)),
    };
    if let Err(e) = file.write_all(format!("{token}\n").as_bytes()) {
        let _ = std::fs::remove_file(lock);
        return Err(io_message("cannot write the lock file", lock, &e));
    }
    Ok(true)
}

/// The guard of `lock`, locked exclusively; `Ok(None)` if another process
/// holds it for longer than `wait`.
///
/// The guard file is removed when its lock is released (see [`release`]),
/// so that a finished sweep leaves none behind. That is safe because a
/// process that wins the `flock` checks that the file it locked is still
/// the one at the guard's path: one that was unlinked (or replaced) while
/// it waited is dropped and the guard opened afresh.
fn guard(lock: &Path, wait: Duration) -> Result<Option<File>, String> {
    use std::os::unix::fs::MetadataExt;
    let path = lock.with_extension("guard");
    let deadline = Instant::now() + wait;
    loop {
        let file = OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .map_err(|e| io_message("cannot open the lock guard", &path, &e))?;
        loop {
            match file.try_lock() {
                Ok(()) => break,
                Err(std::fs::TryLockError::WouldBlock) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(std::fs::TryLockError::WouldBlock) => return Ok(None),
                Err(std::fs::TryLockError::Error(e)) => {
                    return Err(io_message("cannot lock the lock guard", &path, &e));
                }
            }
        }
        let locked = file
            .metadata()
            .map_err(|e| io_message("cannot read the lock guard", &path, &e))?;
        match std::fs::metadata(&path) {
            Ok(now) if now.dev() == locked.dev() && now.ino() == locked.ino() => {
                return Ok(Some(file));
            }
            // Released and removed while this process waited: try again.
            Ok(_) => {}
            Err(e) if e.kind() == ErrorKind::NotFound => {}
            Err(e) => return Err(io_message("cannot read the lock guard", &path, &e)),
        }
        if Instant::now() >= deadline {
            return Ok(None);
        }
    }
}

/// The outcome of [`claim`].
pub enum Claim {
    /// This process holds the lock now, under this token; `replaced` says
    /// whose stale lock it took over, and why.
    Won {
        /// The token in the lock file.
        token: String,
        /// What the stale lock said, when there was one.
        replaced: Option<String>,
    },
    /// Someone else does.
    Busy,
}

/// Claims `lock` (creating its directory): created atomically if absent,
/// taken over if stale.
///
/// # Errors
/// If the lock cannot be created or inspected for any reason but "it
/// exists" (an unwritable or missing directory, a name too long, ...): a
/// message naming the path and the OS error.
pub fn claim(lock: &Path, timeout: Duration) -> Result<Claim, String> {
    if let Some(dir) = lock.parent() {
        std::fs::create_dir_all(dir)
            .map_err(|e| io_message("cannot create the lock directory", dir, &e))?;
    }
    let token = new_token();
    if create(lock, &token)? {
        return Ok(Claim::Won {
            token,
            replaced: None,
        });
    }
    // Judged again under the guard: a taker that removed the stale lock and
    // created its own is seen as a live holder.
    let Some(_guard) = guard(lock, Duration::from_millis(200))? else {
        return Ok(Claim::Busy);
    };
    let replaced = match inspect(lock)? {
        Some(seen) => {
            let Some(why) = seen.staleness(timeout) else {
                return Ok(Claim::Busy);
            };
            match std::fs::remove_file(lock) {
                Ok(()) => {}
                Err(e) if e.kind() == ErrorKind::NotFound => {}
                Err(e) => return Err(io_message("cannot remove the stale lock", lock, &e)),
            }
            Some(format!("{}: {why}", seen.describe()))
        }
        None => None,
    };
    Ok(if create(lock, &token)? {
        Claim::Won { token, replaced }
    } else {
        Claim::Busy
    })
}

/// The outcome of [`refresh`].
enum Refresh {
    /// Still ours, refreshed now.
    Kept,
    /// Someone else's now, or gone: who holds it.
    Lost(String),
    /// Not decided (the guard busy, an I/O error): try again.
    Unknown(String),
}

/// Touches `lock` if it still holds `token`.
fn refresh(lock: &Path, token: &str, wait: Duration) -> Refresh {
    let guard = match guard(lock, wait) {
        Ok(Some(g)) => g,
        Ok(None) => return Refresh::Unknown("its guard is held by another process".into()),
        Err(e) => return Refresh::Unknown(e),
    };
    let text = match std::fs::read_to_string(lock) {
        Ok(t) => t,
        Err(e) if e.kind() == ErrorKind::NotFound => {
            return Refresh::Lost("its lock file was removed".into());
        }
        Err(e) => return Refresh::Unknown(io_message("cannot read", lock, &e)),
    };
    if text.trim() != token {
        let who = match parse_holder(&text) {
            Some(h) => format!("it is now held by {}:{}", h.host, h.pid),
            None => "its lock file was replaced".into(),
        };
        return Refresh::Lost(who);
    }
    let touched = OpenOptions::new()
        .write(true)
        .open(lock)
        .and_then(|f| f.set_modified(SystemTime::now()));
    drop(guard);
    match touched {
        Ok(()) => Refresh::Kept,
        Err(e) => Refresh::Unknown(io_message("cannot refresh", lock, &e)),
    }
}

/// Removes `lock` if it still holds `token` (a lock taken over is left to
/// its new holder).
fn release(lock: &Path, token: &str) {
    if let Ok(Some(_guard)) = guard(lock, Duration::from_secs(2))
        && std::fs::read_to_string(lock).is_ok_and(|t| t.trim() == token)
    {
        let _ = std::fs::remove_file(lock);
        // Removed while locked: a process waiting for it finds it gone
        // once it wins the flock, and opens a new one (see `guard`).
        let _ = std::fs::remove_file(lock.with_extension("guard"));
    }
}

/// A lock this process holds.
pub struct Lease {
    /// The cell's id, for messages.
    id: String,
    lock: PathBuf,
    token: String,
    /// Set when the cell must stop: the sweep stops, or the lease was lost.
    stop: AtomicBool,
    lost: AtomicBool,
    last_refresh: Mutex<Instant>,
}

impl Lease {
    /// The flag a running cell watches: set on a sweep's stop and on a lost lease.
    pub fn stop_flag(&self) -> &AtomicBool {
        &self.stop
    }

    /// Whether another process took this lease over.
    pub fn lost(&self) -> bool {
        self.lost.load(Ordering::SeqCst)
    }

    fn lose(&self, why: &str) {
        if !self.lost.swap(true, Ordering::SeqCst) {
            self.stop.store(true, Ordering::SeqCst);
            eprintln!(
                "batchrl: lost the lock of {} ({why}): stopping it without marking it done; \
                 whoever holds it now finishes it from its last checkpoint",
                self.id
            );
        }
    }

    /// Refreshes the lease now, waiting for its guard if need be: whether
    /// it is still this process's (then no one can take it over for a
    /// timeout). Called before a cell records that it is done.
    pub fn confirm(&self, timeout: Duration) -> bool {
        if self.lost() {
            return false;
        }
        match refresh(&self.lock, &self.token, timeout / 2) {
            Refresh::Kept => {
                *self.last_refresh.lock().expect("not poisoned") = Instant::now();
                true
            }
            Refresh::Lost(why) => {
                self.lose(&why);
                false
            }
            Refresh::Unknown(why) => {
                self.lose(&format!("could not refresh it: {why}"));
                false
            }
        }
    }
}

/// The leases of one sweep, refreshed by [`Leases::keep`] on a thread of its own.
pub struct Leases {
    timeout: Duration,
    held: Mutex<Vec<Arc<Lease>>>,
    done: AtomicBool,
}

impl Leases {
    /// No leases yet, for locks that go stale after `timeout`.
    pub fn new(timeout: Duration) -> Self {
        Leases {
            timeout,
            held: Mutex::new(Vec::new()),
            done: AtomicBool::new(false),
        }
    }

    /// The timeout.
    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    /// Claims `lock` for the cell `id` (see [`claim`]); `Ok(None)` if busy.
    ///
    /// # Errors
    /// As [`claim`].
    pub fn claim(&self, id: &str, lock: &Path) -> Result<Option<Arc<Lease>>, String> {
        let Claim::Won { token, replaced } = claim(lock, self.timeout)? else {
            return Ok(None);
        };
        if let Some(what) = replaced {
            eprintln!("batchrl: taking over {id} ({what})");
        }
        let lease = Arc::new(Lease {
            id: id.to_string(),
            lock: lock.to_path_buf(),
            token,
            stop: AtomicBool::new(false),
            lost: AtomicBool::new(false),
            last_refresh: Mutex::new(Instant::now()),
        });
        self.held.lock().expect("not poisoned").push(lease.clone());
        Ok(Some(lease))
    }

    /// Stops refreshing `lease` and removes its lock if it is still ours.
    pub fn release(&self, lease: &Lease) {
        self.held
            .lock()
            .expect("not poisoned")
            .retain(|l| !std::ptr::eq(l.as_ref(), lease));
        if !lease.lost() {
            release(&lease.lock, &lease.token);
        }
    }

    /// Ends [`Leases::keep`].
    pub fn close(&self) {
        self.done.store(true, Ordering::SeqCst);
    }

    /// Until [`Leases::close`]: refreshes every lease when due, passes `stop`
    /// on to every lease's flag, and marks a lease lost when its lock names
    /// another holder or could not be refreshed for a timeout.
    pub fn keep(&self, stop: &AtomicBool) {
        let every = refresh_every(self.timeout);
        let tick = every.min(Duration::from_millis(50));
        while !self.done.load(Ordering::SeqCst) {
            std::thread::sleep(tick);
            let held: Vec<Arc<Lease>> = self.held.lock().expect("not poisoned").clone();
            for lease in held {
                if stop.load(Ordering::SeqCst) {
                    lease.stop.store(true, Ordering::SeqCst);
                }
                let since = lease.last_refresh.lock().expect("not poisoned").elapsed();
                if lease.lost() || since < every {
                    continue;
                }
                match refresh(&lease.lock, &lease.token, Duration::ZERO) {
                    Refresh::Kept => {
                        *lease.last_refresh.lock().expect("not poisoned") = Instant::now();
                    }
                    Refresh::Lost(why) => lease.lose(&why),
                    Refresh::Unknown(why) if since > self.timeout => {
                        lease.lose(&format!("not refreshed for {} s: {why}", since.as_secs()))
                    }
                    Refresh::Unknown(_) => {}
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("lease-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn age(lock: &Path, secs: u64) {
        let f = OpenOptions::new().write(true).open(lock).unwrap();
        f.set_modified(SystemTime::now() - Duration::from_secs(secs))
            .unwrap();
    }

    const T: Duration = Duration::from_secs(60);

    #[test]
    fn a_fresh_lock_is_busy_and_one_older_than_the_timeout_is_taken_over_on_any_host() {
        let dir = temp("remote");
        let lock = dir.join("a.lock");
        std::fs::write(&lock, "some-other-node 4242 abc-0\n").unwrap();
        assert!(matches!(claim(&lock, T).unwrap(), Claim::Busy));
        let seen = inspect(&lock).unwrap().unwrap();
        assert_eq!(
            seen.describe(),
            "locked by some-other-node:4242, refreshed 0 s ago"
        );
        age(&lock, 61);
        let Claim::Won { token, replaced } = claim(&lock, T).unwrap() else {
            panic!("a lock unrefreshed for 61 s with a 60 s timeout is stale")
        };
        assert_eq!(
            replaced.as_deref(),
            Some("locked by some-other-node:4242, refreshed 61 s ago: older than the lock timeout")
        );
        assert_eq!(
            std::fs::read_to_string(&lock).unwrap(),
            format!("{token}\n")
        );
        assert!(token.starts_with(&format!("{} {} ", hostname(), std::process::id())));
    }

    #[test]
    fn empty_and_unparsable_locks_are_stale_only_once_older_than_the_timeout() {
        let dir = temp("garbage");
        for (name, text, problem) in [
            ("empty", "", "empty"),
            ("junk", "\u{1}\u{2} not a lock at all ###", "unparsable"),
            ("binary", "\u{0}\u{0}\u{0}", "unparsable"),
        ] {
            let lock = dir.join(format!("{name}.lock"));
            std::fs::write(&lock, text).unwrap();
            assert!(matches!(claim(&lock, T).unwrap(), Claim::Busy), "{name}");
            let seen = inspect(&lock).unwrap().unwrap();
            assert!(seen.describe().contains(problem), "{}", seen.describe());
            age(&lock, 61);
            assert!(
                matches!(claim(&lock, T).unwrap(), Claim::Won { .. }),
                "{name}"
            );
        }
        std::fs::write(dir.join("bad.lock"), [0xff, 0xfe, 0x00]).unwrap();
        let seen = inspect(&dir.join("bad.lock")).unwrap().unwrap();
        assert!(seen.describe().contains("unparsable"), "{seen:?}");
    }

    #[test]
    fn a_dead_process_of_this_host_is_taken_over_at_once_a_live_one_after_the_timeout() {
        let dir = temp("local");
        let lock = dir.join("a.lock");
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        std::fs::write(&lock, format!("{} {dead} x-0\n", hostname())).unwrap();
        let Claim::Won { replaced, .. } = claim(&lock, T).unwrap() else {
            panic!("a dead process's lock is stale at once")
        };
        assert!(replaced.unwrap().ends_with(": its process is gone"));

        // A live process that is not a batchrl holding it (pid 1) or a lock
        // naming this process that it never wrote.
        std::fs::write(&lock, format!("{} 1\n", hostname())).unwrap();
        assert!(matches!(claim(&lock, T).unwrap(), Claim::Busy));
        age(&lock, 61);
        assert!(matches!(claim(&lock, T).unwrap(), Claim::Won { .. }));
        std::fs::write(
            &lock,
            format!("{} {} 0-0\n", hostname(), std::process::id()),
        )
        .unwrap();
        assert!(matches!(claim(&lock, T).unwrap(), Claim::Won { .. }));
    }

    #[test]
    fn a_lock_that_cannot_be_created_is_an_error_naming_it() {
        let dir = temp("uncreatable");
        std::fs::write(dir.join("file"), "a regular file").unwrap();
        let under_file = dir.join("file").join("cells").join("a.lock");
        let e = claim(&under_file, T).err().expect("an error, not a wait");
        assert!(e.contains(&dir.join("file").display().to_string()), "{e}");
        let long = dir.join(format!("{}.lock", "x".repeat(300)));
        let e = claim(&long, T).err().expect("an error, not a wait");
        assert!(e.contains("cannot create the lock file"), "{e}");
        assert!(e.contains("name too long"), "{e}");
        // A directory where the lock should be: stale by age, but it cannot be removed.
        let dir_lock = dir.join("d.lock");
        std::fs::create_dir(&dir_lock).unwrap();
        assert!(claim(&dir_lock, T).is_err());
    }

    #[test]
    fn a_holder_learns_that_it_was_taken_over_and_leaves_the_new_lock_alone() {
        let dir = temp("lost");
        let lock = dir.join("a.lock");
        let leases = Leases::new(Duration::from_secs(1));
        let mine = leases.claim("cell", &lock).unwrap().expect("free");
        assert!(mine.confirm(leases.timeout()));
        assert!(leases.claim("cell", &lock).unwrap().is_none());
        // Stalled past the timeout: another process takes it over.
        age(&lock, 2);
        let Claim::Won { token: theirs, .. } = claim(&lock, Duration::from_secs(1)).unwrap() else {
            panic!("stale")
        };
        assert!(!mine.confirm(leases.timeout()));
        assert!(mine.lost() && mine.stop_flag().load(Ordering::SeqCst));
        leases.release(&mine);
        assert_eq!(
            std::fs::read_to_string(&lock).unwrap(),
            format!("{theirs}\n")
        );
    }

    #[test]
    fn the_keeper_refreshes_held_leases_and_passes_a_stop_on() {
        let dir = temp("keeper");
        let lock = dir.join("a.lock");
        let leases = Leases::new(Duration::from_secs(1));
        let stop = AtomicBool::new(false);
        let lease = leases.claim("cell", &lock).unwrap().expect("free");
        age(&lock, 10);
        std::thread::scope(|s| {
            s.spawn(|| leases.keep(&stop));
            std::thread::sleep(Duration::from_millis(400));
            let seen = inspect(&lock).unwrap().unwrap();
            assert!(!seen.stale(leases.timeout()), "refreshed: {seen:?}");
            assert!(!lease.stop_flag().load(Ordering::SeqCst));
            stop.store(true, Ordering::SeqCst);
            std::thread::sleep(Duration::from_millis(200));
            assert!(lease.stop_flag().load(Ordering::SeqCst));
            assert!(!lease.lost());
            leases.close();
        });
        leases.release(&lease);
        assert!(!lock.exists());
    }

    #[test]
    fn two_takers_of_one_stale_lock_never_both_win() {
        let dir = temp("race");
        for round in 0..20 {
            let lock = dir.join(format!("r{round}.lock"));
            std::fs::write(&lock, "gone-node 1 z-0\n").unwrap();
            age(&lock, 120);
            let wins: usize = std::thread::scope(|s| {
                let handles: Vec<_> = (0..4)
                    .map(|_| s.spawn(|| matches!(claim(&lock, T), Ok(Claim::Won { .. }))))
                    .collect();
                handles
                    .into_iter()
                    .map(|h| usize::from(h.join().unwrap()))
                    .sum()
            });
            assert_eq!(wins, 1, "round {round}");
        }
    }

    #[test]
    fn lock_timeouts_parse_as_positive_seconds() {
        assert_eq!(parse_timeout("300"), Ok(Duration::from_secs(300)));
        assert_eq!(parse_timeout("1.5"), Ok(Duration::from_millis(1500)));
        for bad in ["0", "-3", "nan", "inf", "soon", ""] {
            assert!(parse_timeout(bad).is_err(), "{bad}");
        }
        assert_eq!(
            refresh_every(Duration::from_secs(300)),
            Duration::from_secs(5)
        );
        assert_eq!(
            refresh_every(Duration::from_secs(2)),
            Duration::from_millis(100)
        );
    }
}
