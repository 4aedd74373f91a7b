//! How far `libm`'s functions, which the numeric crates call, are from the
//! C library's, which they called before, over the inputs the crates give
//! them: the records of what switching changed on one machine. Each test
//! prints how many results differ (`--nocapture`) and asserts only that
//! none differs by more than the bound both libraries' errors allow.
//!
//! On glibc 2.36 (AMD Zen 3, FMA variants) the two differ, by one ulp
//! unless noted, on: `tanhf` 17 054 876 of the 2³² inputs (up to 3 ulp),
//! `expf` 19 194 594 (15 169 444 in [−8, 30]); of 10 million draws, `exp`
//! 9.3–9.9% in [−745, 0], [−8, 0] and [−40, 40], `ln` 7.2% of uniform
//! (0, 1), `sin` and `cos` 3.1% in [−π, π] and [−100, 100], `tanh` 1.9% in
//! [−20, 20] (up to 3 ulp), `expm1` 0.09% in [−1, 40]; `pow` 3.5% of `βᵗ`
//! (β 0.9, 0.999, t ≤ 10⁶) and 7.7% of `n^−ω` (n ≤ 10⁶, five ω).

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

/// Compares `ours` with `std` on `inputs`; prints the count of differing
/// results with an example, and asserts that no finite pair is more than
/// `bound` ulps apart (`bits` places a finite result on the line of
/// floats, else `None`).
fn compare<I: Copy + std::fmt::Debug, T: Copy + std::fmt::Debug>(
    name: &str,
    inputs: impl Iterator<Item = I>,
    ours: impl Fn(I) -> T,
    std: impl Fn(I) -> T,
    bits: impl Fn(T) -> Option<i64>,
    bound: u64,
) {
    let (mut n, mut bad, mut worst) = (0u64, 0u64, 0);
    let mut example = None;
    for x in inputs {
        n += 1;
        let (a, b) = (ours(x), std(black_box(x)));
        let (Some(p), Some(q)) = (bits(a), bits(b)) else {
            continue;
        };
        if p != q {
            bad += 1;
            worst = worst.max(p.abs_diff(q));
            example.get_or_insert((x, a, b));
        }
    }
    eprintln!("{name}: {bad} of {n} differ (up to {worst} ulp), e.g. {example:?} (x, libm, std)");
    assert!(
        worst <= bound,
        "{name}: libm and the C library differ by {worst} ulp"
    );
}

/// A finite `f32`'s place among the floats (ulps from zero, signed).
fn bits32(x: f32) -> Option<i64> {
    let magnitude = i64::from(x.to_bits() & 0x7fff_ffff);
    x.is_finite().then_some(if x.is_sign_negative() {
        -magnitude
    } else {
        magnitude
    })
}

/// A finite `f64`'s place among the floats (ulps from zero, signed).
fn bits64(x: f64) -> Option<i64> {
    let magnitude = (x.to_bits() & 0x7fff_ffff_ffff_ffff) as i64;
    x.is_finite().then_some(if x.is_sign_negative() {
        -magnitude
    } else {
        magnitude
    })
}

/// Every `step`-th `f32` bit pattern.
fn every_f32(step: u32) -> impl Iterator<Item = f32> {
    (0..=u32::MAX / step).map(move |k| f32::from_bits(k * step))
}

/// 10 million uniform draws from `lo..hi`.
fn uniform(lo: f64, hi: f64) -> impl Iterator<Item = f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(20);
    (0..10_000_000).map(move |_| rng.random_range(lo..hi))
}

/// `nn`'s activations.
#[test]
fn tanhf() {
    compare("tanhf", every_f32(61), libm::tanhf, f32::tanh, bits32, 3);
}

/// `nn`'s VAE: `σ = exp(ln σ)`, `ln σ` clamped to [−4, 15], and its KL.
#[test]
fn expf() {
    compare("expf", every_f32(61), libm::expf, f32::exp, bits32, 1);
}

/// Every `f32` input (about five minutes):
/// `cargo test --release -p detmath every_f32_input -- --ignored --nocapture`.
#[test]
#[ignore]
fn every_f32_input() {
    compare("tanhf", every_f32(1), libm::tanhf, f32::tanh, bits32, 3);
    compare("expf", every_f32(1), libm::expf, f32::exp, bits32, 1);
    let in_range = || every_f32(1).filter(|x| (-8.0..=30.0).contains(x));
    compare("expf [-8, 30]", in_range(), libm::expf, f32::exp, bits32, 1);
}

/// The Gaussian kernel's weights (`exp` of non-positive log-weights), the
/// normal sampler's density, the synthetic results' curves and `f64`
/// networks.
#[test]
fn exp() {
    for (lo, hi) in [(-745.0, 0.0), (-8.0, 0.0), (-40.0, 40.0)] {
        let name = format!("exp [{lo}, {hi}]");
        compare(&name, uniform(lo, hi), libm::exp, f64::exp, bits64, 1);
    }
}

/// The normal sampler's tail: `ln` of uniform (0, 1) draws.
#[test]
fn ln() {
    compare(
        "ln (0, 1)",
        uniform(f64::MIN_POSITIVE, 1.0),
        libm::log,
        f64::ln,
        bits64,
        1,
    );
}

/// Pendulum's angle and Reacher's joint angles.
#[test]
fn sin_cos() {
    use std::f64::consts::PI;
    for (lo, hi) in [(-PI, PI), (-100.0, 100.0)] {
        let name = format!("sin [{lo:.3}, {hi:.3}]");
        compare(&name, uniform(lo, hi), libm::sin, f64::sin, bits64, 1);
        let name = format!("cos [{lo:.3}, {hi:.3}]");
        compare(&name, uniform(lo, hi), libm::cos, f64::cos, bits64, 1);
    }
}

/// `f64` networks' activations.
#[test]
fn tanh() {
    compare(
        "tanh [-20, 20]",
        uniform(-20.0, 20.0),
        libm::tanh,
        f64::tanh,
        bits64,
        3,
    );
}

/// The synthetic results' curves.
#[test]
fn expm1() {
    compare(
        "expm1 [-1, 40]",
        uniform(-1.0, 40.0),
        libm::expm1,
        f64::exp_m1,
        bits64,
        1,
    );
}

/// Adam's bias corrections `βᵗ` and the tabular learning rates `n^−ω`.
#[test]
fn pow() {
    let steps = || (1..=1_000_000u32).map(f64::from);
    let ours = |(x, y)| libm::pow(x, y);
    let std = |(x, y): (f64, f64)| x.powf(y);
    let beta = [0.9, 0.999]
        .into_iter()
        .flat_map(|b| steps().map(move |t| (b, t)));
    compare("pow beta^t", beta, ours, std, bits64, 1);
    let omega = [0.5, 0.6, 0.75, 0.8, 1.0];
    let visits = omega
        .into_iter()
        .flat_map(|w| steps().map(move |n| (n, -w)));
    compare("pow n^-omega", visits, ours, std, bits64, 1);
}
