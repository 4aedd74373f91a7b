//! The uniform view of a network's parameter tensors that optimisers, target
//! updates and checkpoints work through.

use crate::Float;

/// A network whose parameters are a fixed, ordered list of tensors, each
/// with a gradient of the same length.
pub trait Parameters<T: Float> {
    /// Number of parameter tensors.
    fn num_tensors(&self) -> usize;
    /// Name of tensor `i` (PyTorch style, e.g. `"0.weight"`), unique within the network.
    fn tensor_name(&self, i: usize) -> String;
    /// Shape of tensor `i` (`[out, in]` for weights, `[out]` for biases).
    fn tensor_shape(&self, i: usize) -> Vec<usize>;
    /// Values of tensor `i`, row-major.
    fn tensor(&self, i: usize) -> &[T];
    /// Values of tensor `i`, mutably, with its gradient from the last backward pass.
    fn tensor_mut(&mut self, i: usize) -> (&mut [T], &[T]);

    /// Total number of scalar parameters.
    fn num_params(&self) -> usize {
        (0..self.num_tensors()).map(|i| self.tensor(i).len()).sum()
    }
}

fn assert_same_layout<T: Float>(a: &impl Parameters<T>, b: &impl Parameters<T>) {
    assert_eq!(
        a.num_tensors(),
        b.num_tensors(),
        "networks differ in tensor count"
    );
    for i in 0..a.num_tensors() {
        assert_eq!(
            a.tensor(i).len(),
            b.tensor(i).len(),
            "networks differ in tensor {i}"
        );
    }
}

/// Polyak (soft) target update: `target = tau · source + (1 − tau) · target`
/// for every parameter, as the authors' PyTorch code computes it.
///
/// # Panics
/// If the two networks do not have the same tensor layout.
pub fn polyak_update<T: Float>(
    target: &mut impl Parameters<T>,
    source: &impl Parameters<T>,
    tau: f64,
) {
    let _flush = crate::denormal::FlushSubnormals::new();
    assert_same_layout(target, source);
    let tau_t = T::from_f64(tau);
    let keep = T::from_f64(1.0 - tau);
    for i in 0..source.num_tensors() {
        let (dst, _) = target.tensor_mut(i);
        match crate::kernels::kernel_path() {
            // SAFETY: the path's CPU features are present (`kernel_path`
            // only returns available paths).
            #[cfg(target_arch = "x86_64")]
            crate::KernelPath::Avx512 => unsafe {
                blend_avx512(dst, source.tensor(i), tau_t, keep)
            },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            crate::KernelPath::Avx2 => unsafe { blend_avx2(dst, source.tensor(i), tau_t, keep) },
            _ => blend(dst, source.tensor(i), tau_t, keep),
        }
    }
}

/// `d = tau · s + keep · d`, element by element (a multiply, a multiply and
/// an add: the same bits at every vector width).
#[inline(always)]
fn blend<T: Float>(dst: &mut [T], src: &[T], tau: T, keep: T) {
    for (d, &s) in dst.iter_mut().zip(src) {
        *d = tau * s + keep * *d;
    }
}

/// [`blend`] compiled for AVX-512 (16 lanes instead of SSE's 4).
///
/// # Safety
/// The CPU must support AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn blend_avx512<T: Float>(dst: &mut [T], src: &[T], tau: T, keep: T) {
    blend(dst, src, tau, keep);
}

/// [`blend`] compiled for AVX2 (8 lanes).
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn blend_avx2<T: Float>(dst: &mut [T], src: &[T], tau: T, keep: T) {
    blend(dst, src, tau, keep);
}

/// Copies every parameter of `source` into `target`.
///
/// # Panics
/// If the two networks do not have the same tensor layout.
pub fn copy_params<T: Float>(target: &mut impl Parameters<T>, source: &impl Parameters<T>) {
    assert_same_layout(target, source);
    for i in 0..source.num_tensors() {
        target.tensor_mut(i).0.copy_from_slice(source.tensor(i));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::rng;
    use crate::{Activation, MlpBuilder};

    #[test]
    fn polyak_is_the_exact_blend_of_every_parameter() {
        // θ' ← τθ + (1 − τ)θ' with f32 operations, on a network whose
        // tensors are long enough for the AVX-512 path and its remainder.
        let arch = MlpBuilder::paper_default(&[5, 2], 3, Activation::Tanh);
        let source: crate::Mlp<f32> = arch.build(&mut rng(1)).unwrap();
        let mut target: crate::Mlp<f32> = arch.build(&mut rng(2)).unwrap();
        let before: Vec<Vec<f32>> = (0..target.num_tensors())
            .map(|i| target.tensor(i).to_vec())
            .collect();
        polyak_update(&mut target, &source, 0.005);
        let (tau, keep) = (0.005f32, (1.0 - 0.005f64) as f32);
        for (i, old) in before.iter().enumerate() {
            for ((&t, &s), &o) in target.tensor(i).iter().zip(source.tensor(i)).zip(old) {
                assert_eq!(t.to_bits(), (tau * s + keep * o).to_bits(), "tensor {i}");
            }
        }
        // τ = 1 copies.
        polyak_update(&mut target, &source, 1.0);
        for i in 0..target.num_tensors() {
            assert_eq!(target.tensor(i), source.tensor(i));
        }
    }
}
