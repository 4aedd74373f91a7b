//! Losses and their gradients: mean squared error and the Gaussian KL of the VAE.

use crate::{Float, Matrix};

/// Mean squared error over every element: `mean((pred − target)²)`.
///
/// # Panics
/// If the shapes differ.
pub fn mse<T: Float>(pred: &Matrix<T>, target: &Matrix<T>) -> f64 {
    assert_eq!(
        pred.shape(),
        target.shape(),
        "prediction and target differ in shape"
    );
    let n = pred.as_slice().len().max(1) as f64;
    let sum: f64 = pred
        .as_slice()
        .iter()
        .zip(target.as_slice())
        .map(|(&p, &t)| {
            let d = (p - t).to_f64();
            d * d
        })
        .sum();
    sum / n
}

/// [`mse`] and its gradient `2(pred − target)/N` with respect to `pred`,
/// written into `grad` (resized).
///
/// # Panics
/// If the shapes of `pred` and `target` differ.
pub fn mse_grad<T: Float>(pred: &Matrix<T>, target: &Matrix<T>, grad: &mut Matrix<T>) -> f64 {
    let loss = mse(pred, target);
    grad.resize(pred.rows(), pred.cols());
    let scale = T::from_f64(2.0 / pred.as_slice().len().max(1) as f64);
    for ((g, &p), &t) in grad
        .as_mut_slice()
        .iter_mut()
        .zip(pred.as_slice())
        .zip(target.as_slice())
    {
        *g = scale * (p - t);
    }
    loss
}

/// KL(N(μ, σ²) ‖ N(0, 1)) averaged over every element, with `log_sigma = log σ`:
/// `mean(−½(1 + log σ² − μ² − σ²))`. Writes its gradients with respect to
/// `mu` and `log_sigma` into `grad_mu` and `grad_log_sigma` (resized).
///
/// # Panics
/// If `mu` and `log_sigma` differ in shape.
pub fn gaussian_kl<T: Float>(
    mu: &Matrix<T>,
    log_sigma: &Matrix<T>,
    grad_mu: &mut Matrix<T>,
    grad_log_sigma: &mut Matrix<T>,
) -> f64 {
    assert_eq!(
        mu.shape(),
        log_sigma.shape(),
        "mean and log-std differ in shape"
    );
    let (rows, cols) = mu.shape();
    let n = (rows * cols).max(1) as f64;
    grad_mu.resize(rows, cols);
    grad_log_sigma.resize(rows, cols);
    let inv_n = T::from_f64(1.0 / n);
    let two = T::from_f64(2.0);
    let mut sum = 0.0;
    for (((&m, &ls), gm), gls) in mu
        .as_slice()
        .iter()
        .zip(log_sigma.as_slice())
        .zip(grad_mu.as_mut_slice())
        .zip(grad_log_sigma.as_mut_slice())
    {
        let var = (two * ls).exp();
        sum += -0.5 * (1.0 + 2.0 * ls.to_f64() - m.to_f64() * m.to_f64() - var.to_f64());
        *gm = m * inv_n;
        *gls = (var - T::ONE) * inv_n;
    }
    sum / n
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{assert_grad_close, random_matrix, rng};

    #[test]
    fn mse_value_and_gradient() {
        let p = Matrix::from_vec(2, 2, vec![1.0, 2.0, 3.0, 4.0]).unwrap();
        let t = Matrix::from_vec(2, 2, vec![0.0, 2.0, 5.0, 4.0]).unwrap();
        let mut g = Matrix::zeros(0, 0);
        assert_eq!(mse_grad(&p, &t, &mut g), 1.25);
        assert_eq!(g.as_slice(), &[0.5, 0.0, -1.0, 0.0]);
    }

    #[test]
    fn kl_is_zero_at_the_prior_and_gradients_match() {
        let zero = Matrix::<f64>::zeros(3, 2);
        let (mut gm, mut gs) = (Matrix::zeros(0, 0), Matrix::zeros(0, 0));
        assert_eq!(gaussian_kl(&zero, &zero, &mut gm, &mut gs), 0.0);
        let mut g = rng(5);
        let mut mu = random_matrix(3, 2, &mut g);
        let mut ls = random_matrix(3, 2, &mut g);
        gaussian_kl(&mu, &ls, &mut gm, &mut gs);
        let h = 1e-6;
        let (mut a, mut b) = (Matrix::zeros(0, 0), Matrix::zeros(0, 0));
        for j in 0..6 {
            mu.as_mut_slice()[j] += h;
            let up = gaussian_kl(&mu, &ls, &mut a, &mut b);
            mu.as_mut_slice()[j] -= 2.0 * h;
            let down = gaussian_kl(&mu, &ls, &mut a, &mut b);
            mu.as_mut_slice()[j] += h;
            assert_grad_close(gm.as_slice()[j], (up - down) / (2.0 * h), "mu");
            ls.as_mut_slice()[j] += h;
            let up = gaussian_kl(&mu, &ls, &mut a, &mut b);
            ls.as_mut_slice()[j] -= 2.0 * h;
            let down = gaussian_kl(&mu, &ls, &mut a, &mut b);
            ls.as_mut_slice()[j] += h;
            assert_grad_close(gs.as_slice()[j], (up - down) / (2.0 * h), "log_sigma");
        }
    }
}
