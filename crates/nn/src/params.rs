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
        for (d, &s) in dst.iter_mut().zip(source.tensor(i)) {
            *d = tau_t * s + keep * *d;
        }
    }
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
