//! `nn`: fixed multilayer perceptrons with hand-written forward and backward
//! passes over mini-batches, Adam, the VAE, Polyak target updates and
//! checkpoints. It knows nothing of reinforcement learning.
//!
//! Networks are values with an explicit `forward`/`backward` pair over
//! row-major `rows × features` matrices; they own and reuse their buffers, so
//! a training step allocates nothing once the batch size has been seen.
//! Everything is generic over [`Float`] (`f32` for training, `f64` for
//! gradient checks) and initialised from an explicitly seeded RNG.
//!
//! The bottom of batchrl's stack (`runner` → `eval` → `batch-gen` →
//! `agents` → `nn`): it depends on no other crate of the workspace. It also
//! owns the one f32 matrix product everything is built on, with its kernel
//! paths (AVX-512, AVX2 + FMA, portable Rust; `BATCHRL_KERNELS` pins one),
//! which all give the same bits, and the `bench nn` figures ([`bench`]).
//! docs/PERFORMANCE.md describes the kernels and how they are measured.
//!
//! One critic step of DDPG (`Q(s,a)` with the action entering at the second
//! layer, MSE to a target `y`):
//!
//! ```
//! use nn::{Activation, Adam, AdamConfig, Matrix, MlpBuilder, loss, polyak_update};
//! use rand::SeedableRng;
//!
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let (state_dim, action_dim) = (11, 3);
//! let arch = MlpBuilder::new()
//!     .input(state_dim)
//!     .layer(400, Activation::Relu)
//!     .input(action_dim)
//!     .layer(300, Activation::Relu)
//!     .layer(1, Activation::Identity);
//! let mut critic = arch.build::<f32, _>(&mut rng)?;
//! let mut critic_target = critic.clone();
//! let mut opt = Adam::new(&critic, AdamConfig::with_lr(1e-3).weight_decay(1e-2));
//!
//! let s = Matrix::zeros(100, state_dim);
//! let a = Matrix::zeros(100, action_dim);
//! let y = Matrix::zeros(100, 1);
//! let mut grad = Matrix::zeros(0, 0);
//!
//! let q = critic.forward(&[&s, &a]);
//! let critic_loss = loss::mse_grad(q, &y, &mut grad);
//! let dq_da = &critic.backward(&grad)[1]; // ∂loss/∂a, e.g. for DPG
//! assert_eq!(dq_da.shape(), (100, action_dim));
//! opt.step(&mut critic);
//! polyak_update(&mut critic_target, &critic, 0.005);
//! # let _ = critic_loss;
//! # Ok::<(), nn::ArchitectureError>(())
//! ```

#![deny(missing_docs)]

mod activation;
mod adam;
pub mod bench;
mod checkpoint;
mod denormal;
mod ensemble;
mod error;
mod float;
mod gaussian;
pub mod kernels;
mod linear;
pub mod loss;
mod matmul;
mod matrix;
mod mlp;
mod params;
mod tanh;
#[cfg(test)]
mod testutil;
mod vae;

pub use activation::Activation;
pub use adam::{Adam, AdamConfig};
pub use checkpoint::{Checkpoint, FORMAT, FORMAT_KEY};
pub use ensemble::Ensemble;
pub use error::{CheckpointError, ShapeError};
pub use float::Float;
pub use gaussian::{ATANH_EPS, LOG_STD_MAX, LOG_STD_MIN, SquashedGaussian, log_likelihood};
pub use kernels::{KernelPath, KernelPathError, cpu_model, kernel_path, with_kernel_path};
pub use linear::Linear;
pub use matrix::Matrix;
pub use mlp::{ArchitectureError, Mlp, MlpBuilder};
pub use params::{Parameters, copy_params, polyak_update};
pub use vae::{LATENT_CLIP, LOG_SIGMA_MAX, LOG_SIGMA_MIN, Vae, VaeConfig, VaeLoss, fill_normal};
