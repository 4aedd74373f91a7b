//! BCQ's conditional VAE (SPEC.md §3): encoder `[s,a] → (μ, log σ)`,
//! reparameterised latent, decoder `[s,z] → max_action·tanh(·)`.

use detmath::StandardNormal;
use rand::{Rng, RngExt};

use crate::loss::{gaussian_kl, mse_grad};
use crate::mlp::ArchitectureError;
use crate::{Activation, Adam, Float, Matrix, Mlp, MlpBuilder, Parameters};

/// Lower clamp of the encoder's log σ.
pub const LOG_SIGMA_MIN: f64 = -4.0;
/// Upper clamp of the encoder's log σ.
pub const LOG_SIGMA_MAX: f64 = 15.0;
/// Bound of the latent samples drawn when decoding without an encoder.
pub const LATENT_CLIP: f64 = 0.5;

/// Shape of a [`Vae`].
#[derive(Clone, Debug, PartialEq)]
pub struct VaeConfig {
    /// State dimension.
    pub state_dim: usize,
    /// Action dimension.
    pub action_dim: usize,
    /// Latent dimension J (the paper: 2 · action_dim).
    pub latent_dim: usize,
    /// Hidden widths of both encoder and decoder (the paper: `[750, 750]`).
    pub hidden: Vec<usize>,
    /// Bound of the decoded actions.
    pub max_action: f64,
}

impl VaeConfig {
    /// The paper's VAE: hidden `[750, 750]`, latent `2 · action_dim`.
    pub fn paper(state_dim: usize, action_dim: usize, max_action: f64) -> Self {
        Self {
            state_dim,
            action_dim,
            latent_dim: 2 * action_dim,
            hidden: vec![750, 750],
            max_action,
        }
    }

    /// `[s, x] → hidden…` with ReLUs; `x` needs an input gradient when
    /// `x_grad` (the decoder's latent).
    fn trunk(&self, second_input: usize, x_grad: bool) -> MlpBuilder {
        let b = MlpBuilder::new().input_no_grad(self.state_dim);
        let b = if x_grad {
            b.input(second_input)
        } else {
            b.input_no_grad(second_input)
        };
        self.hidden
            .iter()
            .fold(b, |b, &w| b.layer(w, Activation::Relu))
    }
}

/// The three terms of the VAE loss of one mini-batch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VaeLoss {
    /// `recon + 0.5 · kl`, the minimised objective.
    pub total: f64,
    /// Reconstruction MSE, averaged over batch and action dimensions.
    pub recon: f64,
    /// Gaussian KL to N(0, I), averaged over batch and latent dimensions.
    pub kl: f64,
}

/// The generative model G_ω of BCQ, with buffers for its training step.
#[derive(Clone, Debug, PartialEq)]
pub struct Vae<T = f32> {
    encoder: Mlp<T>,
    decoder: Mlp<T>,
    latent_dim: usize,
    noise: Matrix<T>,
    mu: Matrix<T>,
    log_sigma: Matrix<T>,
    z: Matrix<T>,
    grad_recon: Matrix<T>,
    grad_mu: Matrix<T>,
    grad_log_sigma: Matrix<T>,
    grad_encoder: Matrix<T>,
}

impl<T: Float> Vae<T> {
    /// A VAE initialised PyTorch-style from `rng` (encoder first, then decoder).
    pub fn new<R: Rng + ?Sized>(
        config: &VaeConfig,
        rng: &mut R,
    ) -> Result<Self, ArchitectureError> {
        if config.latent_dim == 0 {
            return Err(ArchitectureError::ZeroWidth);
        }
        let encoder = config
            .trunk(config.action_dim, false)
            .layer(2 * config.latent_dim, Activation::Identity)
            .build(rng)?;
        let decoder = config
            .trunk(config.latent_dim, true)
            .layer(config.action_dim, Activation::ScaledTanh(config.max_action))
            .build(rng)?;
        Ok(Self {
            encoder,
            decoder,
            latent_dim: config.latent_dim,
            noise: Matrix::zeros(0, 0),
            mu: Matrix::zeros(0, 0),
            log_sigma: Matrix::zeros(0, 0),
            z: Matrix::zeros(0, 0),
            grad_recon: Matrix::zeros(0, 0),
            grad_mu: Matrix::zeros(0, 0),
            grad_log_sigma: Matrix::zeros(0, 0),
            grad_encoder: Matrix::zeros(0, 0),
        })
    }

    /// Latent dimension J.
    pub fn latent_dim(&self) -> usize {
        self.latent_dim
    }

    /// The encoder `[s, a] → [μ | log σ (unclamped)]`.
    pub fn encoder(&self) -> &Mlp<T> {
        &self.encoder
    }

    /// The decoder `[s, z] → a`.
    pub fn decoder(&self) -> &Mlp<T> {
        &self.decoder
    }

    /// The encoder, mutably.
    pub fn encoder_mut(&mut self) -> &mut Mlp<T> {
        &mut self.encoder
    }

    /// The decoder, mutably.
    pub fn decoder_mut(&mut self) -> &mut Mlp<T> {
        &mut self.decoder
    }

    /// Loss of the mini-batch `(s, a)` with fresh noise ε ~ N(0, I) from
    /// `rng`; leaves the gradients of every parameter for an optimiser step.
    pub fn train_loss<R: Rng + ?Sized>(
        &mut self,
        s: &Matrix<T>,
        a: &Matrix<T>,
        rng: &mut R,
    ) -> VaeLoss {
        self.train_with_fresh_noise(s, a, rng, None)
    }

    /// [`Vae::train_loss`] with the reparameterisation noise ε given
    /// (`rows × latent_dim`).
    ///
    /// # Panics
    /// If the shapes do not match the VAE.
    pub fn train_loss_with_noise(
        &mut self,
        s: &Matrix<T>,
        a: &Matrix<T>,
        noise: &Matrix<T>,
    ) -> VaeLoss {
        self.train_with_noise(s, a, noise, None)
    }

    /// [`Vae::train_loss`] and a step of `opt` (created for this VAE), each
    /// tensor updated as soon as its gradient is complete: the same bits as
    /// `train_loss` followed by [`Adam::step`](crate::Adam::step).
    pub fn train_step<R: Rng + ?Sized>(
        &mut self,
        s: &Matrix<T>,
        a: &Matrix<T>,
        rng: &mut R,
        opt: &mut Adam<T>,
    ) -> VaeLoss {
        self.train_with_fresh_noise(s, a, rng, Some(opt))
    }

    /// Draws ε ~ N(0, I) from `rng` into the reused buffer, then trains.
    fn train_with_fresh_noise<R: Rng + ?Sized>(
        &mut self,
        s: &Matrix<T>,
        a: &Matrix<T>,
        rng: &mut R,
        opt: Option<&mut Adam<T>>,
    ) -> VaeLoss {
        let mut noise = std::mem::take(&mut self.noise);
        fill_normal(&mut noise, s.rows(), self.latent_dim, rng);
        let loss = self.train_with_noise(s, a, &noise, opt);
        self.noise = noise;
        loss
    }

    fn train_with_noise(
        &mut self,
        s: &Matrix<T>,
        a: &Matrix<T>,
        noise: &Matrix<T>,
        opt: Option<&mut Adam<T>>,
    ) -> VaeLoss {
        let tensors = self.num_tensors();
        let encoder_tensors = self.encoder.num_tensors();
        let mut step = opt.map(|o| o.begin_step(tensors));
        let (rows, j) = (s.rows(), self.latent_dim);
        assert_eq!(noise.shape(), (rows, j), "noise has the wrong shape");
        let (lo, hi) = (T::from_f64(LOG_SIGMA_MIN), T::from_f64(LOG_SIGMA_MAX));
        let enc = self.encoder.forward(&[s, a]);
        self.mu.resize(rows, j);
        self.log_sigma.resize(rows, j);
        self.z.resize(rows, j);
        for r in 0..rows {
            let (mu, raw) = enc.row(r).split_at(j);
            self.mu.row_mut(r).copy_from_slice(mu);
            let ls = self.log_sigma.row_mut(r);
            for (l, &x) in ls.iter_mut().zip(raw) {
                *l = x.max(lo).min(hi);
            }
            for (((z, &m), &l), &e) in self
                .z
                .row_mut(r)
                .iter_mut()
                .zip(mu)
                .zip(&*ls)
                .zip(noise.row(r))
            {
                *z = m + l.exp() * e;
            }
        }
        let recon_out = self.decoder.forward(&[s, &self.z]);
        let recon = mse_grad(recon_out, a, &mut self.grad_recon);
        let kl = gaussian_kl(
            &self.mu,
            &self.log_sigma,
            &mut self.grad_mu,
            &mut self.grad_log_sigma,
        );
        self.decoder.backward_pass(
            &self.grad_recon,
            true,
            step.as_mut().map(|st| (st, encoder_tensors)),
        );
        let grad_z = &self.decoder.input_grads()[1];
        let half = T::from_f64(0.5);
        self.grad_encoder.resize(rows, 2 * j);
        let raw_out = self.encoder.output();
        for r in 0..rows {
            let (gmu, gls) = self.grad_encoder.row_mut(r).split_at_mut(j);
            let raw = &raw_out.row(r)[j..];
            for c in 0..j {
                let dz = grad_z.get(r, c);
                gmu[c] = dz + half * self.grad_mu.get(r, c);
                let inside = raw[c] >= lo && raw[c] <= hi;
                gls[c] = if inside {
                    dz * noise.get(r, c) * self.log_sigma.get(r, c).exp()
                        + half * self.grad_log_sigma.get(r, c)
                } else {
                    T::ZERO
                };
            }
        }
        self.encoder
            .backward_pass(&self.grad_encoder, true, step.as_mut().map(|st| (st, 0)));
        VaeLoss {
            total: recon + 0.5 * kl,
            recon,
            kl,
        }
    }

    /// Samples actions for the states `s`: z ~ N(0, I) clipped to ±0.5,
    /// decoded without gradients ([`Mlp::predict`]).
    pub fn decode<R: Rng + ?Sized>(&mut self, s: &Matrix<T>, rng: &mut R) -> &Matrix<T> {
        let mut z = std::mem::take(&mut self.z);
        fill_normal(&mut z, s.rows(), self.latent_dim, rng);
        let clip = T::from_f64(LATENT_CLIP);
        z.as_mut_slice()
            .iter_mut()
            .for_each(|v| *v = v.max(-clip).min(clip));
        self.decoder.predict(&[s, &z]);
        self.z = z;
        self.decoder.predicted()
    }

    /// Decodes the given latents `z` (`rows × latent_dim`) for the states `s`.
    pub fn decode_latent(&mut self, s: &Matrix<T>, z: &Matrix<T>) -> &Matrix<T> {
        self.decoder.forward(&[s, z])
    }
}

/// Resizes `m` to `rows × cols` and fills it with N(0, 1) draws from `rng`.
pub fn fill_normal<T: Float, R: Rng + ?Sized>(
    m: &mut Matrix<T>,
    rows: usize,
    cols: usize,
    rng: &mut R,
) {
    m.resize(rows, cols);
    for v in m.as_mut_slice() {
        *v = T::from_f64(rng.sample::<f64, _>(StandardNormal));
    }
}

impl<T: Float> Parameters<T> for Vae<T> {
    fn num_tensors(&self) -> usize {
        self.encoder.num_tensors() + self.decoder.num_tensors()
    }

    fn tensor_name(&self, i: usize) -> String {
        let n = self.encoder.num_tensors();
        if i < n {
            format!("encoder.{}", self.encoder.tensor_name(i))
        } else {
            format!("decoder.{}", self.decoder.tensor_name(i - n))
        }
    }

    fn tensor_shape(&self, i: usize) -> Vec<usize> {
        let n = self.encoder.num_tensors();
        if i < n {
            self.encoder.tensor_shape(i)
        } else {
            self.decoder.tensor_shape(i - n)
        }
    }

    fn tensor(&self, i: usize) -> &[T] {
        let n = self.encoder.num_tensors();
        if i < n {
            self.encoder.tensor(i)
        } else {
            self.decoder.tensor(i - n)
        }
    }

    fn tensor_mut(&mut self, i: usize) -> (&mut [T], &[T]) {
        let n = self.encoder.num_tensors();
        if i < n {
            self.encoder.tensor_mut(i)
        } else {
            self.decoder.tensor_mut(i - n)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{assert_grad_close, random_matrix, rng};

    #[test]
    fn train_step_is_train_loss_then_an_adam_step() {
        let mut g = rng(4);
        let mut fused = Vae::<f32>::new(&VaeConfig::paper(5, 2, 1.0), &mut g).unwrap();
        let mut apart = fused.clone();
        let config = crate::AdamConfig::with_lr(1e-3).weight_decay(1e-2);
        let (mut opt_fused, mut opt_apart) = (Adam::new(&fused, config), Adam::new(&apart, config));
        let (mut rng_fused, mut rng_apart) = (rng(9), rng(9));
        for _ in 0..3 {
            let s = random_matrix(50, 5, &mut g).cast::<f32>();
            let a = random_matrix(50, 2, &mut g).cast::<f32>();
            let lf = fused.train_step(&s, &a, &mut rng_fused, &mut opt_fused);
            let la = apart.train_loss(&s, &a, &mut rng_apart);
            opt_apart.step(&mut apart);
            assert_eq!(lf, la);
            for t in 0..fused.num_tensors() {
                let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(
                    bits(fused.tensor(t)),
                    bits(apart.tensor(t)),
                    "{}",
                    fused.tensor_name(t)
                );
            }
        }
        assert_eq!(opt_fused, opt_apart);
    }

    fn small() -> VaeConfig {
        VaeConfig {
            state_dim: 3,
            action_dim: 2,
            latent_dim: 4,
            hidden: vec![6, 5],
            max_action: 1.5,
        }
    }

    fn check_loss_gradient(
        vae: &mut Vae<f64>,
        s: &Matrix<f64>,
        a: &Matrix<f64>,
        eps: &Matrix<f64>,
    ) {
        vae.train_loss_with_noise(s, a, eps);
        let mut probe = vae.clone();
        let h = 1e-6;
        for t in 0..vae.num_tensors() {
            for k in 0..vae.tensor(t).len() {
                probe.tensor_mut(t).0[k] += h;
                let up = probe.train_loss_with_noise(s, a, eps).total;
                probe.tensor_mut(t).0[k] -= 2.0 * h;
                let down = probe.train_loss_with_noise(s, a, eps).total;
                probe.tensor_mut(t).0[k] += h;
                let analytic = vae.tensor_mut(t).1[k];
                assert_grad_close(analytic, (up - down) / (2.0 * h), &vae.tensor_name(t));
            }
        }
    }

    #[test]
    fn loss_gradient_matches_finite_differences() {
        let mut g = rng(21);
        let mut vae = Vae::<f64>::new(&small(), &mut g).unwrap();
        let s = random_matrix(5, 3, &mut g);
        let a = random_matrix(5, 2, &mut g);
        let eps = random_matrix(5, 4, &mut g);
        check_loss_gradient(&mut vae, &s, &a, &eps);
    }

    #[test]
    fn clamped_log_sigma_passes_no_gradient() {
        let mut g = rng(22);
        let mut vae = Vae::<f64>::new(&small(), &mut g).unwrap();
        let s = random_matrix(5, 3, &mut g);
        let a = random_matrix(5, 2, &mut g);
        let eps = random_matrix(5, 4, &mut g);
        // Push log σ of latent 0 below −4 for every sample: the whole
        // gradient, clamp included, still matches finite differences.
        vae.encoder_mut().layers_mut()[2].bias_mut()[4] = -30.0;
        check_loss_gradient(&mut vae, &s, &a, &eps);
        assert_eq!(vae.encoder().layers()[2].grad_bias()[4], 0.0);
        assert_ne!(vae.encoder().layers()[2].grad_bias()[6], 0.0);
        // Above 15 the loss is too large (σ² ≥ e³⁰) for finite differences
        // elsewhere, but the clamped coordinate itself must be flat.
        vae.encoder_mut().layers_mut()[2].bias_mut()[5] = 40.0;
        let before = vae.train_loss_with_noise(&s, &a, &eps).total;
        assert_eq!(vae.encoder().layers()[2].grad_bias()[5], 0.0);
        vae.encoder_mut().layers_mut()[2].bias_mut()[5] = 41.0;
        assert_eq!(vae.train_loss_with_noise(&s, &a, &eps).total, before);
    }

    #[test]
    fn decoded_actions_are_bounded_and_latents_clipped() {
        let mut g = rng(23);
        let mut vae = Vae::<f32>::new(&small(), &mut g).unwrap();
        let s = Matrix::from_fn(50, 3, |i, j| (i * 3 + j) as f32 * 0.1);
        let out = vae.decode(&s, &mut g);
        assert_eq!(out.shape(), (50, 2));
        assert!(out.as_slice().iter().all(|x| x.abs() <= 1.5));
        assert!(vae.z.as_slice().iter().all(|z| z.abs() <= 0.5));
        assert!(vae.z.as_slice().iter().any(|z| z.abs() == 0.5));
    }
}
