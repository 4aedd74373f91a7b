//! `detmath::StandardNormal` takes the same RNG output as rand_distr's
//! `StandardNormal` and gives its bits, except that a draw from the tail
//! sampler (`|x| > R ≈ 3.654`, about 1 in 4000) is `R − ln(u)/R` with
//! libm's `ln` instead of the C library's, which can round it one unit in
//! the last place apart. Checked over 10 million draws for each of several
//! seeds, in `f64` and `f32`. On glibc 2.36 (AMD Zen 3) 19, 9, 8 and 16 of
//! the 10 million `f64` draws differ (of about 2500 tail draws each), and
//! no `f32` draw; `--nocapture` prints the counts.

use rand::distr::Distribution;
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const DRAWS: usize = 10_000_000;

/// `R`, where the tail sampler begins.
const R: f64 = 3.654_152_885_361_009;

/// A float type the samplers draw, with its bits as an integer.
trait Draw: Copy + Into<f64> {
    fn bits(self) -> i64;
}
impl Draw for f64 {
    fn bits(self) -> i64 {
        self.to_bits() as i64
    }
}
impl Draw for f32 {
    fn bits(self) -> i64 {
        i64::from(self.to_bits())
    }
}

/// Draws `DRAWS` values from both samplers on twin RNGs, asserting that
/// they agree except for tail draws at most one ulp apart and that the RNGs
/// end in the same state; returns (differing draws, draws beyond 3.44, tail
/// draws).
fn compare<T: Draw>(seed: u64) -> (usize, usize, usize)
where
    detmath::StandardNormal: Distribution<T>,
    rand_distr::StandardNormal: Distribution<T>,
{
    let mut ours = ChaCha8Rng::seed_from_u64(seed);
    let mut theirs = ChaCha8Rng::seed_from_u64(seed);
    let (mut bad, mut beyond, mut tail) = (0, 0, 0);
    for k in 0..DRAWS {
        let x: T = ours.sample(detmath::StandardNormal);
        let y: T = theirs.sample(rand_distr::StandardNormal);
        let a = y.into().abs();
        beyond += usize::from(a > 3.44);
        tail += usize::from(a > R);
        if x.bits() != y.bits() {
            bad += 1;
            assert!(
                a > R && (x.bits() - y.bits()).abs() == 1,
                "seed {seed}, draw {k}: {} against rand_distr's {}",
                x.into(),
                y.into()
            );
        }
    }
    assert_eq!(
        ours.next_u64(),
        theirs.next_u64(),
        "seed {seed}: the RNGs diverged"
    );
    assert!(tail > 1000, "seed {seed}: only {tail} tail draws");
    (bad, beyond, tail)
}

#[test]
fn f64_draws_are_rand_distrs() {
    for seed in [0, 1, 42, 0x5eed_0fba_7c40] {
        let (bad, beyond, tail) = compare::<f64>(seed);
        eprintln!("f64 seed {seed}: {bad} of {DRAWS} differ ({beyond} beyond 3.44, {tail} tail)");
    }
}

#[test]
fn f32_draws_are_rand_distrs() {
    for seed in [7, 2024] {
        let (bad, beyond, tail) = compare::<f32>(seed);
        eprintln!("f32 seed {seed}: {bad} of {DRAWS} differ ({beyond} beyond 3.44, {tail} tail)");
    }
}
