//! `detmath`: the numerics the numeric crates share that must give the same
//! bits on every x86-64 CPU and C library. It holds [`StandardNormal`], the
//! N(0, 1) sampler of `nn`, `mjenv`, `agents` and `batch-gen`, and nothing
//! that knows of reinforcement learning.
//!
//! [`StandardNormal`] is rand_distr 0.6's `StandardNormal` (the ZIGNOR
//! ziggurat of Doornik 2005, with its tables) line for line, except that
//! its `exp` and `ln` are the pure-Rust `libm` crate's instead of the C
//! library's, whose variants glibc picks at run time and whose
//! implementations change between versions. It takes the same numbers from
//! the RNG as rand_distr's, in the same order.
//!
//! ```
//! use rand::{RngExt, SeedableRng};
//!
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let x: f64 = rng.sample(detmath::StandardNormal);
//! assert!(x.is_finite());
//! ```

mod ziggurat_tables;

use rand::distr::{Distribution, Open01};
use rand::{Rng, RngExt};
use ziggurat_tables::{ZIG_NORM_F, ZIG_NORM_R, ZIG_NORM_X};

/// The standard normal distribution `N(0, 1)`, drawing rand_distr 0.6's
/// `StandardNormal` values from the same RNG output, with `libm`'s `exp`
/// and `ln`.
#[derive(Clone, Copy, Debug)]
pub struct StandardNormal;

impl Distribution<f64> for StandardNormal {
    fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> f64 {
        // rand_distr 0.6.0 `utils::ziggurat` (symmetric), with its
        // `StandardNormal` pdf and tail sampler inlined.
        loop {
            // 8 bits pick the box; the top 52 are a float in [-1, 1).
            let bits = rng.next_u64();
            let i = bits as usize & 0xff;
            let u = f64::from_bits((bits >> 12) | (1024 << 52)) - 3.0;
            let x = u * ZIG_NORM_X[i];
            if x.abs() < ZIG_NORM_X[i + 1] {
                return x;
            }
            if i == 0 {
                return tail(rng, u);
            }
            let f = ZIG_NORM_F[i + 1] + (ZIG_NORM_F[i] - ZIG_NORM_F[i + 1]) * rng.random::<f64>();
            if f < libm::exp(-x * x / 2.0) {
                return x;
            }
        }
    }
}

impl Distribution<f32> for StandardNormal {
    /// The `f64` draw, rounded (as rand_distr does).
    fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> f32 {
        let x: f64 = self.sample(rng);
        x as f32
    }
}

/// A draw beyond the base strip (`|x| > R`), on the side of `u`'s sign
/// (Marsaglia's tail method, as rand_distr's `zero_case`).
fn tail<R: Rng + ?Sized>(rng: &mut R, u: f64) -> f64 {
    let mut x = 1.0f64;
    let mut y = 0.0f64;
    while -2.0 * y < x * x {
        let x_: f64 = rng.sample(Open01);
        let y_: f64 = rng.sample(Open01);
        x = libm::log(x_) / ZIG_NORM_R;
        y = libm::log(y_);
    }
    if u < 0.0 {
        x - ZIG_NORM_R
    } else {
        ZIG_NORM_R - x
    }
}
