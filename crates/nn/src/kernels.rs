//! Which implementation of the f32 kernels runs: AVX-512, AVX2 + FMA, or
//! portable Rust.
//!
//! Every path computes the same bits (see [`crate::matmul`] for the
//! summation orders they share): the choice changes speed, never a result.
//! By default the fastest path the CPU has runs; `BATCHRL_KERNELS=avx512`,
//! `avx2` or `portable` pins one (a path the CPU lacks is refused, see
//! [`KernelPath::from_env`]), and [`with_kernel_path`] pins one for a
//! closure on the current thread (tests run every path side by side).

use std::cell::Cell;
use std::fmt;
use std::sync::OnceLock;

/// The environment variable that pins the kernel path.
pub const KERNELS_ENV: &str = "BATCHRL_KERNELS";

/// An implementation of the f32 kernels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum KernelPath {
    /// 512-bit vectors (AVX-512F): 12 × 32 broadcast micro-kernel.
    Avx512,
    /// 256-bit vectors with fused multiply-add (AVX2 and FMA): 6 × 16
    /// broadcast micro-kernel.
    Avx2,
    /// Plain Rust (`f32::mul_add`), for every CPU; the reference the others
    /// are tested against.
    Portable,
}

impl KernelPath {
    /// Every path, fastest first.
    pub const ALL: [KernelPath; 3] = [KernelPath::Avx512, KernelPath::Avx2, KernelPath::Portable];

    /// The name `BATCHRL_KERNELS` takes and reports print.
    pub fn name(self) -> &'static str {
        match self {
            KernelPath::Avx512 => "avx512",
            KernelPath::Avx2 => "avx2",
            KernelPath::Portable => "portable",
        }
    }

    /// The path named `name` (as [`KernelPath::name`] spells it).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// Whether this CPU can run the path.
    pub fn available(self) -> bool {
        match self {
            KernelPath::Portable => true,
            #[cfg(target_arch = "x86_64")]
            KernelPath::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(target_arch = "x86_64")]
            KernelPath::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The fastest path this CPU has.
    pub fn best() -> Self {
        Self::ALL
            .into_iter()
            .find(|p| p.available())
            .unwrap_or(KernelPath::Portable)
    }

    /// The path `BATCHRL_KERNELS` asks for, or the fastest this CPU has when
    /// it is unset or empty.
    ///
    /// # Errors
    /// When the variable names no path, or one this CPU cannot run.
    pub fn from_env() -> Result<Self, KernelPathError> {
        match std::env::var(KERNELS_ENV) {
            Err(std::env::VarError::NotPresent) => Ok(Self::best()),
            Err(std::env::VarError::NotUnicode(v)) => {
                Err(KernelPathError::Unknown(v.to_string_lossy().into_owned()))
            }
            Ok(v) if v.trim().is_empty() => Ok(Self::best()),
            Ok(v) => {
                let path =
                    Self::from_name(v.trim()).ok_or_else(|| KernelPathError::Unknown(v.clone()))?;
                if path.available() {
                    Ok(path)
                } else {
                    Err(KernelPathError::Unavailable {
                        path,
                        cpu: cpu_model(),
                    })
                }
            }
        }
    }
}

impl fmt::Display for KernelPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why `BATCHRL_KERNELS` was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum KernelPathError {
    /// Not a path's name.
    #[error("{KERNELS_ENV}={0:?} names no kernel path (avx512, avx2 or portable)")]
    Unknown(String),
    /// A path this CPU cannot run.
    #[error(
        "{KERNELS_ENV}={path}: this CPU ({cpu}) cannot run the {path} kernels; \
         it can run: {}",
        available_names()
    )]
    Unavailable {
        /// The path asked for.
        path: KernelPath,
        /// The CPU's model name.
        cpu: String,
    },
}

fn available_names() -> String {
    KernelPath::ALL
        .into_iter()
        .filter(|p| p.available())
        .map(KernelPath::name)
        .collect::<Vec<_>>()
        .join(", ")
}

/// The process's path: `BATCHRL_KERNELS`'s, read once.
///
/// # Panics
/// When `BATCHRL_KERNELS` is refused ([`KernelPath::from_env`]); the
/// `batchrl` binary checks it at start-up and exits with its message
/// instead.
fn process_path() -> KernelPath {
    static PATH: OnceLock<KernelPath> = OnceLock::new();
    *PATH.get_or_init(|| KernelPath::from_env().unwrap_or_else(|e| panic!("{e}")))
}

thread_local! {
    static PINNED: Cell<Option<KernelPath>> = const { Cell::new(None) };
}

/// The path the current thread's kernels run on: the one pinned by
/// [`with_kernel_path`], else the process's.
#[inline]
pub fn kernel_path() -> KernelPath {
    PINNED.get().unwrap_or_else(process_path)
}

/// Runs `f` with the current thread's kernels pinned to `path`.
///
/// # Panics
/// If this CPU cannot run `path`.
pub fn with_kernel_path<R>(path: KernelPath, f: impl FnOnce() -> R) -> R {
    assert!(path.available(), "this CPU cannot run the {path} kernels");
    struct Restore(Option<KernelPath>);
    impl Drop for Restore {
        fn drop(&mut self) {
            PINNED.set(self.0);
        }
    }
    let _restore = Restore(PINNED.replace(Some(path)));
    f()
}

/// Every path this CPU can run, fastest first.
pub fn available_paths() -> Vec<KernelPath> {
    KernelPath::ALL
        .into_iter()
        .filter(|p| p.available())
        .collect()
}

/// The CPU's model name (`/proc/cpuinfo`'s "model name", else the
/// architecture), for reports and run metadata.
pub fn cpu_model() -> String {
    static MODEL: OnceLock<String> = OnceLock::new();
    MODEL
        .get_or_init(|| {
            std::fs::read_to_string("/proc/cpuinfo")
                .ok()
                .and_then(|s| {
                    s.lines()
                        .find(|l| l.starts_with("model name"))
                        .and_then(|l| l.split_once(':'))
                        .map(|(_, v)| v.trim().to_string())
                })
                .filter(|s| !s.is_empty())
                .unwrap_or_else(|| std::env::consts::ARCH.to_string())
        })
        .clone()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_portable_is_always_there() {
        for p in KernelPath::ALL {
            assert_eq!(KernelPath::from_name(p.name()), Some(p));
        }
        assert_eq!(KernelPath::from_name("sse"), None);
        assert!(KernelPath::Portable.available());
        assert!(available_paths().contains(&KernelPath::best()));
        assert_eq!(available_paths()[0], KernelPath::best());
    }

    #[test]
    fn pinning_is_per_thread_and_restored() {
        let before = kernel_path();
        with_kernel_path(KernelPath::Portable, || {
            assert_eq!(kernel_path(), KernelPath::Portable);
            std::thread::spawn(move || assert_eq!(kernel_path(), before))
                .join()
                .unwrap();
        });
        assert_eq!(kernel_path(), before);
    }

    #[test]
    fn an_unavailable_path_is_refused_with_the_cpu_named() {
        for p in KernelPath::ALL.into_iter().filter(|p| !p.available()) {
            let e = KernelPathError::Unavailable {
                path: p,
                cpu: cpu_model(),
            };
            let msg = e.to_string();
            assert!(
                msg.contains(p.name()) && msg.contains(&cpu_model()),
                "{msg}"
            );
            assert!(msg.contains("portable"), "{msg}");
        }
    }
}
