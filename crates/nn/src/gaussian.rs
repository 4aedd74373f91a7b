//! The tanh-squashed Gaussian policy head of SAC (Haarnoja et al., 2018,
//! Appendix C) that CQL builds on (Kumar et al., 2020; the authors' and
//! CORL's code): a network's outputs are a mean μ and a log standard
//! deviation log σ per action dimension; an action is sampled by the
//! reparameterisation u = μ + σ·ε, ε ~ N(0, 1), and squashed,
//! a = m·tanh(u), with m the action bound. Its log-density is
//!
//! ```text
//! log π(a|s) = Σ_j [ log N(u_j; μ_j, σ_j) − log(1 − tanh²(u_j)) ] − A·log m      (SAC eq. 21)
//!            = Σ_j [ −½ε_j² − log σ_j − ½ log 2π − 2(log 2 − u_j − softplus(−2u_j)) ] − A·log m
//! ```
//!
//! (the second form is the one that stays finite where tanh saturates).
//! [`SquashedGaussian::backward`] gives the gradients of any loss of the
//! actions and log-densities with respect to μ and log σ, with ε held
//! fixed, as the reparameterisation trick prescribes.

use crate::{Float, Matrix};

/// log σ is clamped to this range before use, as in SAC's code and CORL's
/// CQL (`LOG_STD_MIN = −20`, `LOG_STD_MAX = 2`; the CQL authors' rlkit
/// clamps at −5 below); a clamped entry passes no gradient.
pub const LOG_STD_MIN: f64 = -20.0;
/// See [`LOG_STD_MIN`].
pub const LOG_STD_MAX: f64 = 2.0;

/// `log(1 − tanh²(u))`, finite for every finite u.
fn log_one_minus_tanh2(u: f64) -> f64 {
    2.0 * (std::f64::consts::LN_2 - u - softplus(-2.0 * u))
}

/// `log(1 + eˣ)` without overflow.
fn softplus(x: f64) -> f64 {
    if x > 0.0 {
        x + libm::log1p(libm::exp(-x))
    } else {
        libm::log1p(libm::exp(x))
    }
}

/// One forward pass of the head over a batch: what [`SquashedGaussian::backward`] needs.
#[derive(Clone, Debug, Default)]
pub struct SquashedGaussian<T: Float> {
    /// Pre-squash samples u = μ + σ·ε (rows × actions).
    pub u: Matrix<T>,
    /// Actions a = m·tanh(u).
    pub action: Matrix<T>,
    /// log π(a|s) per row.
    pub log_prob: Vec<f64>,
    sigma: Matrix<T>,
    noise: Matrix<T>,
    clamped: Vec<bool>,
    max_action: f64,
}

impl<T: Float> SquashedGaussian<T> {
    /// Samples actions for means `mu`, log standard deviations `log_std`
    /// (clamped to [`LOG_STD_MIN`], [`LOG_STD_MAX`]) and standard-normal
    /// draws `noise`, all rows × actions, with bound `max_action`.
    ///
    /// # Panics
    /// If the three shapes differ or `max_action` is not positive.
    pub fn sample(mu: &Matrix<T>, log_std: &Matrix<T>, noise: &Matrix<T>, max_action: f64) -> Self {
        assert_eq!(
            mu.shape(),
            log_std.shape(),
            "mean and log-std differ in shape"
        );
        assert_eq!(mu.shape(), noise.shape(), "mean and noise differ in shape");
        assert!(max_action > 0.0, "the action bound must be positive");
        let (rows, cols) = mu.shape();
        let mut head = SquashedGaussian {
            u: Matrix::zeros(rows, cols),
            action: Matrix::zeros(rows, cols),
            log_prob: vec![0.0; rows],
            sigma: Matrix::zeros(rows, cols),
            noise: noise.clone(),
            clamped: vec![false; rows * cols],
            max_action,
        };
        // libm's, as every transcendental function feeding a logged number:
        // the same bits on every CPU.
        let constant = -0.5 * libm::log(2.0 * std::f64::consts::PI) - libm::log(max_action);
        for i in 0..rows {
            let mut lp = 0.0;
            for j in 0..cols {
                let k = i * cols + j;
                let raw = log_std.as_slice()[k].to_f64();
                let ls = raw.clamp(LOG_STD_MIN, LOG_STD_MAX);
                head.clamped[k] = ls != raw;
                let sigma = T::from_f64(ls).exp();
                let eps = noise.as_slice()[k];
                let u = mu.as_slice()[k] + sigma * eps;
                head.sigma.as_mut_slice()[k] = sigma;
                head.u.as_mut_slice()[k] = u;
                head.action.as_mut_slice()[k] = T::from_f64(max_action) * u.tanh();
                let (e, u) = (eps.to_f64(), u.to_f64());
                lp += -0.5 * e * e - ls + constant - log_one_minus_tanh2(u);
            }
            head.log_prob[i] = lp;
        }
        head
    }

    /// Gradients with respect to μ and log σ (resized, rows × actions) of a
    /// loss whose gradients with respect to the actions are `grad_action`
    /// (rows × actions) and with respect to the log-densities `grad_log_prob`
    /// (one per row), the noise held fixed.
    ///
    /// # Panics
    /// If the shapes do not match the sample's.
    pub fn backward(
        &self,
        grad_action: &Matrix<T>,
        grad_log_prob: &[f64],
        grad_mu: &mut Matrix<T>,
        grad_log_std: &mut Matrix<T>,
    ) {
        let (rows, cols) = self.u.shape();
        assert_eq!(grad_action.shape(), (rows, cols), "action gradient shape");
        assert_eq!(
            grad_log_prob.len(),
            rows,
            "one log-density gradient per row"
        );
        grad_mu.resize(rows, cols);
        grad_log_std.resize(rows, cols);
        for (i, &glp) in grad_log_prob.iter().enumerate() {
            for j in 0..cols {
                let k = i * cols + j;
                let t = libm::tanh(self.u.as_slice()[k].to_f64());
                // ∂a/∂u = m(1 − tanh²u); ∂log π/∂u = 2 tanh u (from −log(1 − tanh²u)).
                let gu = grad_action.as_slice()[k].to_f64() * self.max_action * (1.0 - t * t)
                    + glp * 2.0 * t;
                grad_mu.as_mut_slice()[k] = T::from_f64(gu);
                // u = μ + e^{log σ} ε, and log π holds −log σ directly.
                let gls = if self.clamped[k] {
                    0.0
                } else {
                    gu * self.sigma.as_slice()[k].to_f64() * self.noise.as_slice()[k].to_f64() - glp
                };
                grad_log_std.as_mut_slice()[k] = T::from_f64(gls);
            }
        }
    }
}

/// `1 ± x` is held at least this far from 0 in [`log_likelihood`]'s
/// atanh (rlkit's `atanh`, which the CQL authors' `log_prob` of batch
/// actions uses).
pub const ATANH_EPS: f64 = 1e-6;

/// log π(a|s) of given actions `action` (rows × actions, in [−m, m]) under
/// the squashed Gaussians of means `mu` and log standard deviations
/// `log_std` (clamped as in [`SquashedGaussian::sample`]), per row, and its
/// gradients with respect to μ and log σ (resized; the actions are data,
/// held fixed): u = atanh(a/m), with `1 ± a/m` at least [`ATANH_EPS`], and
/// log π = Σ_j [log N(u_j; μ_j, σ_j) − log(1 − tanh²(u_j))] − A·log m, so
/// ∂/∂μ = (u − μ)/σ² and ∂/∂log σ = (u − μ)²/σ² − 1 (0 where clamped).
/// This is the likelihood of behavioural cloning with the policy head.
///
/// # Panics
/// If the three shapes differ or `max_action` is not positive.
pub fn log_likelihood<T: Float>(
    mu: &Matrix<T>,
    log_std: &Matrix<T>,
    action: &Matrix<T>,
    max_action: f64,
    grad_mu: &mut Matrix<T>,
    grad_log_std: &mut Matrix<T>,
) -> Vec<f64> {
    assert_eq!(
        mu.shape(),
        log_std.shape(),
        "mean and log-std differ in shape"
    );
    assert_eq!(
        mu.shape(),
        action.shape(),
        "mean and action differ in shape"
    );
    assert!(max_action > 0.0, "the action bound must be positive");
    let (rows, cols) = mu.shape();
    grad_mu.resize(rows, cols);
    grad_log_std.resize(rows, cols);
    let constant = -0.5 * libm::log(2.0 * std::f64::consts::PI) - libm::log(max_action);
    let mut log_prob = vec![0.0; rows];
    for (i, lp) in log_prob.iter_mut().enumerate() {
        for j in 0..cols {
            let k = i * cols + j;
            let x = action.as_slice()[k].to_f64() / max_action;
            let u = 0.5 * libm::log((1.0 + x).max(ATANH_EPS) / (1.0 - x).max(ATANH_EPS));
            let raw = log_std.as_slice()[k].to_f64();
            let ls = raw.clamp(LOG_STD_MIN, LOG_STD_MAX);
            let z = (u - mu.as_slice()[k].to_f64()) / libm::exp(ls);
            *lp += -0.5 * z * z - ls + constant - log_one_minus_tanh2(u);
            let sigma = libm::exp(ls);
            grad_mu.as_mut_slice()[k] = T::from_f64(z / sigma);
            let gls = if ls == raw { z * z - 1.0 } else { 0.0 };
            grad_log_std.as_mut_slice()[k] = T::from_f64(gls);
        }
    }
    log_prob
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{assert_grad_close, random_matrix, rng};

    /// L = Σ w_a·a + Σ w_p·log π, for fixed weights.
    fn loss(h: &SquashedGaussian<f64>, wa: &Matrix<f64>, wp: &[f64]) -> f64 {
        let actions: f64 = h
            .action
            .as_slice()
            .iter()
            .zip(wa.as_slice())
            .map(|(a, w)| a * w)
            .sum();
        actions + h.log_prob.iter().zip(wp).map(|(l, w)| l * w).sum::<f64>()
    }

    #[test]
    fn gradients_match_finite_differences() {
        let mut g = rng(31);
        let (rows, cols, m) = (4, 3, 1.7);
        let mu = random_matrix(rows, cols, &mut g);
        let mut log_std = random_matrix(rows, cols, &mut g);
        // One entry below the clamp: it passes no gradient, and the finite
        // difference agrees (the loss is flat there).
        log_std.set(1, 2, -25.0);
        let noise = Matrix::from_fn(rows, cols, |i, j| 1.5 * ((i * cols + j) as f64 * 0.7).sin());
        let wa = random_matrix(rows, cols, &mut g);
        let wp: Vec<f64> = (0..rows).map(|i| 0.3 - 0.2 * i as f64).collect();
        let head = SquashedGaussian::sample(&mu, &log_std, &noise, m);
        let (mut gmu, mut gls) = (Matrix::zeros(0, 0), Matrix::zeros(0, 0));
        head.backward(&wa, &wp, &mut gmu, &mut gls);
        let h = 1e-6;
        for k in 0..rows * cols {
            for (which, grad) in [("mu", &gmu), ("log_std", &gls)] {
                let mut up = if which == "mu" {
                    mu.clone()
                } else {
                    log_std.clone()
                };
                let mut down = up.clone();
                up.as_mut_slice()[k] += h;
                down.as_mut_slice()[k] -= h;
                let f = |p: &Matrix<f64>| {
                    let s = if which == "mu" {
                        SquashedGaussian::sample(p, &log_std, &noise, m)
                    } else {
                        SquashedGaussian::sample(&mu, p, &noise, m)
                    };
                    loss(&s, &wa, &wp)
                };
                let numeric = (f(&up) - f(&down)) / (2.0 * h);
                assert_grad_close(grad.as_slice()[k], numeric, &format!("{which}[{k}]"));
            }
        }
        assert_eq!(gls.get(1, 2), 0.0);
    }

    #[test]
    fn log_density_is_the_change_of_variables_and_finite_when_saturated() {
        // Against the textbook form log N(u; μ, σ) − log(m(1 − tanh²u)),
        // where that is accurate.
        let (mu, ls, m) = (0.3, -0.4, 2.0);
        for eps in [-2.0, -0.5, 0.0, 0.8, 1.9] {
            let head = SquashedGaussian::sample(
                &Matrix::from_fn(1, 1, |_, _| mu),
                &Matrix::from_fn(1, 1, |_, _| ls),
                &Matrix::from_fn(1, 1, |_, _| eps),
                m,
            );
            let sigma = f64::exp(ls);
            let u = mu + sigma * eps;
            let normal = -0.5 * eps * eps - ls - 0.5 * (2.0 * std::f64::consts::PI).ln();
            let textbook = normal - (m * (1.0 - u.tanh().powi(2))).ln();
            assert!((head.log_prob[0] - textbook).abs() < 1e-12, "{eps}");
            assert!((head.action.get(0, 0) - m * u.tanh()).abs() < 1e-15);
        }
        // Where tanh saturates the textbook form is −∞ − ∞; this one is not.
        let head = SquashedGaussian::sample(
            &Matrix::from_fn(1, 1, |_, _| 40.0),
            &Matrix::from_fn(1, 1, |_, _| 0.0),
            &Matrix::from_fn(1, 1, |_, _| 0.0),
            1.0,
        );
        assert!(head.log_prob[0].is_finite() && head.log_prob[0] > 70.0);
        assert_eq!(head.action.get(0, 0), 1.0);
    }

    #[test]
    fn the_likelihood_of_given_actions_is_the_samples_and_its_gradients_match() {
        let mut g = rng(33);
        let (rows, cols, m) = (4, 3, 1.7);
        let mu = random_matrix(rows, cols, &mut g);
        let mut log_std = random_matrix(rows, cols, &mut g);
        // Above the clamp: σ = e², and no gradient.
        log_std.set(2, 0, 3.0);
        let noise = Matrix::from_fn(rows, cols, |i, j| 1.2 * ((i * cols + j) as f64 * 0.9).cos());
        // The density of a sample is the one it was drawn with.
        let head = SquashedGaussian::sample(&mu, &log_std, &noise, m);
        let (mut gmu, mut gls) = (Matrix::zeros(0, 0), Matrix::zeros(0, 0));
        let lp = log_likelihood(&mu, &log_std, &head.action, m, &mut gmu, &mut gls);
        for (i, (a, b)) in lp.iter().zip(&head.log_prob).enumerate() {
            assert!(
                (a - b).abs() < 1e-7 * (1.0 + b.abs()),
                "row {i}: {a} vs {b}"
            );
        }
        // Finite differences in μ and log σ, the actions fixed.
        let actions = Matrix::from_fn(rows, cols, |i, j| m * (0.9 * ((i + 2 * j) as f64).sin()));
        log_likelihood(&mu, &log_std, &actions, m, &mut gmu, &mut gls);
        let total = |mu: &Matrix<f64>, ls: &Matrix<f64>| {
            let (mut a, mut b) = (Matrix::zeros(0, 0), Matrix::zeros(0, 0));
            log_likelihood(mu, ls, &actions, m, &mut a, &mut b)
                .iter()
                .sum::<f64>()
        };
        let h = 1e-6;
        for k in 0..rows * cols {
            for (which, grad) in [("mu", &gmu), ("log_std", &gls)] {
                let bump = |d: f64| {
                    let (mut mu, mut ls) = (mu.clone(), log_std.clone());
                    let p = if which == "mu" { &mut mu } else { &mut ls };
                    p.as_mut_slice()[k] += d;
                    total(&mu, &ls)
                };
                let numeric = (bump(h) - bump(-h)) / (2.0 * h);
                assert_grad_close(grad.as_slice()[k], numeric, &format!("{which}[{k}]"));
            }
        }
        assert_eq!(gls.get(2, 0), 0.0);
        // At the bound the atanh is held finite, as rlkit's.
        let edge = Matrix::from_fn(1, 1, |_, _| m);
        let zero = Matrix::zeros(1, 1);
        let lp = log_likelihood(&zero, &zero, &edge, m, &mut gmu, &mut gls);
        assert!(lp[0].is_finite());
    }

    #[test]
    fn samples_follow_the_squashed_normal() {
        // The fraction of samples below a = m·tanh(c) is Φ((c − μ)/σ).
        let mut g = rng(32);
        let n = 20_000;
        let (mu, ls, m) = (0.2, -0.3, 1.0);
        let mut noise = Matrix::zeros(n, 1);
        crate::fill_normal(&mut noise, n, 1, &mut g);
        let head = SquashedGaussian::sample(
            &Matrix::from_fn(n, 1, |_, _| mu),
            &Matrix::from_fn(n, 1, |_, _| ls),
            &noise,
            m,
        );
        let c = 0.5;
        let below = head
            .action
            .as_slice()
            .iter()
            .filter(|&&a| a < m * f64::tanh(c))
            .count();
        let z = (c - mu) / f64::exp(ls);
        let phi = 0.5 * (1.0 + libm::erf(z / std::f64::consts::SQRT_2));
        let frac = below as f64 / n as f64;
        assert!((frac - phi).abs() < 0.01, "{frac} vs {phi}");
    }
}
