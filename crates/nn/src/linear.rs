//! The affine layer `y = b + Σ_k x_k · W_kᵀ`, whose input may arrive as
//! several blocks (`[s, a]`) that are never concatenated in memory.

use std::ops::Range;

use rand::{Rng, RngExt};

use crate::matmul::{Epilogue, PackedB, View, ViewMut, matmul, matmul_fused, matmul_packed};
use crate::{Activation, Float, KernelPath, Matrix, Parameters};

/// A fully connected layer with PyTorch's `nn.Linear` parameter layout
/// (`weight: [out, in]`, `bias: [out]`) and its gradients.
///
/// The input is a list of column blocks whose widths sum to `in`; block `k`
/// multiplies the weight columns `W[:, off_k .. off_k + width_k]`, so `[s, a]`
/// is fed as two matrices without copying them together.
#[derive(Clone, Debug, PartialEq)]
pub struct Linear<T = f32> {
    in_features: usize,
    out_features: usize,
    blocks: Vec<usize>,
    offsets: Vec<usize>,
    weight: Vec<T>,
    bias: Vec<T>,
    grad_weight: Vec<T>,
    grad_bias: Vec<T>,
}

impl<T: Float> Linear<T> {
    /// A layer taking input blocks of the given widths to `out_features`,
    /// initialised as PyTorch does: every weight, then every bias, drawn
    /// U(−1/√in, 1/√in) from `rng`, in row-major order.
    ///
    /// # Panics
    /// If there are no input blocks.
    pub fn new<R: Rng + ?Sized>(blocks: &[usize], out_features: usize, rng: &mut R) -> Self {
        assert!(
            !blocks.is_empty(),
            "a linear layer needs at least one input block"
        );
        let in_features: usize = blocks.iter().sum();
        let bound = 1.0 / (in_features.max(1) as f64).sqrt();
        let mut draw = || T::from_f64(rng.random_range(-bound..bound));
        let weight: Vec<T> = (0..in_features * out_features).map(|_| draw()).collect();
        let bias: Vec<T> = (0..out_features).map(|_| draw()).collect();
        let offsets = blocks
            .iter()
            .scan(0, |acc, &w| {
                let off = *acc;
                *acc += w;
                Some(off)
            })
            .collect();
        Self {
            in_features,
            out_features,
            blocks: blocks.to_vec(),
            offsets,
            grad_weight: vec![T::ZERO; weight.len()],
            grad_bias: vec![T::ZERO; bias.len()],
            weight,
            bias,
        }
    }

    /// Total input width.
    pub fn in_features(&self) -> usize {
        self.in_features
    }

    /// Output width.
    pub fn out_features(&self) -> usize {
        self.out_features
    }

    /// Widths of the input blocks.
    pub fn blocks(&self) -> &[usize] {
        &self.blocks
    }

    /// Weight `[out, in]`, row-major.
    pub fn weight(&self) -> &[T] {
        &self.weight
    }

    /// Weight `[out, in]`, row-major, mutably.
    pub fn weight_mut(&mut self) -> &mut [T] {
        &mut self.weight
    }

    /// Bias `[out]`.
    pub fn bias(&self) -> &[T] {
        &self.bias
    }

    /// Bias `[out]`, mutably.
    pub fn bias_mut(&mut self) -> &mut [T] {
        &mut self.bias
    }

    /// Gradient of the weight from the last backward pass.
    pub fn grad_weight(&self) -> &[T] {
        &self.grad_weight
    }

    /// Gradient of the bias from the last backward pass.
    pub fn grad_bias(&self) -> &[T] {
        &self.grad_bias
    }

    /// `y = b + Σ_k inputs[k] · W_kᵀ`; `y` is resized to `rows × out`.
    ///
    /// # Panics
    /// If the inputs do not match the block widths or differ in row count.
    pub fn forward(&self, inputs: &[&Matrix<T>], y: &mut Matrix<T>) {
        assert_eq!(
            inputs.len(),
            self.blocks.len(),
            "wrong number of input blocks"
        );
        let last = inputs.len() - 1;
        for (k, x) in inputs.iter().enumerate() {
            let finish = (k == last).then_some(Activation::Identity);
            self.forward_block(k, x, y, k > 0, finish, None);
        }
    }

    /// Gradients for `dy = ∂L/∂y` at `inputs`: overwrites the parameter
    /// gradients and writes `∂L/∂inputs[k]` into `dx[k]` (resized).
    ///
    /// # Panics
    /// If the shapes do not match the layer.
    pub fn backward(&mut self, inputs: &[&Matrix<T>], dy: &Matrix<T>, dx: &mut [Matrix<T>]) {
        assert_eq!(
            inputs.len(),
            self.blocks.len(),
            "wrong number of input blocks"
        );
        assert_eq!(
            dx.len(),
            self.blocks.len(),
            "wrong number of input gradients"
        );
        self.backward_bias(dy);
        for (k, (x, g)) in inputs.iter().zip(dx.iter_mut()).enumerate() {
            self.backward_block(k, x, dy, g);
        }
    }

    /// Adds the bias to every row of `y` and applies `activation`, row by
    /// row while the row is in cache (a tanh head, narrow, over all its
    /// rows at once after the biases).
    pub(crate) fn add_bias_and_activate(&self, y: &mut Matrix<T>, activation: Activation) {
        let whole = matches!(activation, Activation::Tanh | Activation::ScaledTanh(_));
        for r in 0..y.rows() {
            let row = y.row_mut(r);
            row.iter_mut().zip(&self.bias).for_each(|(v, &b)| *v += b);
            if !whole {
                activation.forward(row);
            }
        }
        if whole {
            // A tanh head is narrow (the action's width): the vector `tanh`
            // runs over all its rows at once, sixteen values per step,
            // instead of once per row of a few values.
            activation.forward(y.as_mut_slice());
        }
    }

    /// Packs `W_kᵀ` for several [`Linear::forward_block`] calls
    /// with the same weights.
    pub(crate) fn pack_block(&self, k: usize, dst: &mut PackedB) {
        dst.pack(self.weight_t(k));
    }

    /// `W_kᵀ` as the `B` operand of the forward product.
    fn weight_t(&self, k: usize) -> View<'_, T> {
        let (width, n) = (self.blocks[k], self.out_features);
        View::new(&self.weight, self.offsets[k], n, width, self.in_features, 1).t()
    }

    /// `y = x · W_kᵀ` for input block `k` (`y` resized to `rows × out`), or
    /// `y += x · W_kᵀ` when `accumulate`; for the last block, `finish`
    /// then adds the bias and applies the activation (fused into the
    /// product's last pass over `y` where the kernel allows: the same
    /// operations, one pass over `y` fewer). With `packed`, `W_kᵀ` packed
    /// already by [`Linear::pack_block`]: the same bits, without packing it
    /// again.
    pub(crate) fn forward_block(
        &self,
        k: usize,
        x: &Matrix<T>,
        y: &mut Matrix<T>,
        accumulate: bool,
        finish: Option<Activation>,
        packed: Option<&PackedB>,
    ) {
        if !accumulate {
            y.resize(x.rows(), self.out_features);
        }
        let width = self.blocks[k];
        assert_eq!(x.cols(), width, "input block {k} has the wrong width");
        assert_eq!(
            x.rows(),
            y.rows(),
            "input block {k} has the wrong row count"
        );
        let (m, n) = (x.rows(), self.out_features);
        let wt = self.weight_t(k);
        let xv = View::new(x.as_slice(), 0, m, width, width, 1);
        let yv = ViewMut::new(y.as_mut_slice(), 0, m, n, n, 1);
        let product = |yv, epilogue| match packed {
            Some(p) => matmul_packed(yv, xv, wt, p, accumulate, epilogue),
            None => match epilogue {
                Some(e) => matmul_fused(yv, xv, wt, accumulate, e),
                None => {
                    matmul(yv, xv, wt, accumulate);
                    true
                }
            },
        };
        let Some(activation) = finish else {
            product(yv, None);
            return;
        };
        let relu = match activation {
            Activation::Identity => false,
            Activation::Relu => true,
            _ => {
                product(yv, None);
                self.add_bias_and_activate(y, activation);
                return;
            }
        };
        let epilogue = Epilogue {
            bias: &self.bias,
            relu,
        };
        if !product(yv, Some(epilogue)) {
            self.add_bias_and_activate(y, activation);
        }
    }

    /// Bias gradient: the column sums of `dy`.
    pub(crate) fn backward_bias(&mut self, dy: &Matrix<T>) {
        assert_eq!(
            dy.cols(),
            self.out_features,
            "output gradient has the wrong width"
        );
        self.grad_bias.fill(T::ZERO);
        for r in 0..dy.rows() {
            for (g, &d) in self.grad_bias.iter_mut().zip(dy.row(r)) {
                *g += d;
            }
        }
    }

    /// Turns `g` from the gradient of the outputs `y` into that of the
    /// pre-activations (`activation.backward`) and sums it into the bias
    /// gradient, row by row in one pass while the row is in cache: the
    /// same element operations, in the same order, as the two passes. With
    /// `dy`, `g` is first overwritten by it in the same pass (the network's
    /// output gradient is copied into its buffer while each row is in
    /// cache, not in a pass of its own).
    pub(crate) fn backward_activation_and_bias(
        &mut self,
        activation: Activation,
        y: &Matrix<T>,
        dy: Option<&Matrix<T>>,
        g: &mut Matrix<T>,
    ) {
        if let Some(dy) = dy {
            g.resize(dy.rows(), dy.cols());
        }
        assert_eq!(
            g.cols(),
            self.out_features,
            "output gradient has the wrong width"
        );
        assert_eq!(
            y.shape(),
            g.shape(),
            "activation output and gradient differ in shape"
        );
        self.grad_bias.fill(T::ZERO);
        match crate::kernels::kernel_path() {
            // SAFETY: the path's CPU features are present (`kernel_path`
            // only returns available paths).
            #[cfg(target_arch = "x86_64")]
            KernelPath::Avx512 => unsafe {
                activation_and_bias_avx512(activation, y, dy, g, &mut self.grad_bias)
            },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            KernelPath::Avx2 => unsafe {
                activation_and_bias_avx2(activation, y, dy, g, &mut self.grad_bias)
            },
            _ => activation_and_bias(activation, y, dy, g, &mut self.grad_bias),
        }
    }

    /// Weight gradient of block `k`, `dW_k = dyᵀ · x`, and its input
    /// gradient `dx = dy · W_k`.
    fn backward_block(&mut self, k: usize, x: &Matrix<T>, dy: &Matrix<T>, dx: &mut Matrix<T>) {
        self.backward_block_params(k, x, dy);
        self.backward_block_input(k, dy, dx);
    }

    /// Weight gradient of block `k`: `dW_k = dyᵀ · x`.
    pub(crate) fn backward_block_params(&mut self, k: usize, x: &Matrix<T>, dy: &Matrix<T>) {
        let width = self.blocks[k];
        assert_eq!(x.cols(), width, "input block {k} has the wrong width");
        assert_eq!(
            x.rows(),
            dy.rows(),
            "input block {k} has the wrong row count"
        );
        let (m, n) = (dy.rows(), self.out_features);
        let dyt = View::new(dy.as_slice(), 0, m, n, n, 1).t();
        let xv = View::new(x.as_slice(), 0, m, width, width, 1);
        let gw = ViewMut::new(
            &mut self.grad_weight,
            self.offsets[k],
            n,
            width,
            self.in_features,
            1,
        );
        matmul(gw, dyt, xv, false);
    }

    /// Input gradient of block `k`: `dx = dy · W_k`.
    pub(crate) fn backward_block_input(&self, k: usize, dy: &Matrix<T>, dx: &mut Matrix<T>) {
        self.backward_block_input_columns(k, 0..self.blocks[k], dy, dx);
    }

    /// The columns `cols` of [`Linear::backward_block_input`] alone
    /// (`dx = dy · W_k[:, cols]`, resized to `rows × cols.len()`): each
    /// element the same sum, without computing the other columns.
    pub(crate) fn backward_block_input_columns(
        &self,
        k: usize,
        cols: Range<usize>,
        dy: &Matrix<T>,
        dx: &mut Matrix<T>,
    ) {
        assert!(
            cols.end <= self.blocks[k],
            "columns outside input block {k}"
        );
        let width = cols.len();
        let (m, n) = (dy.rows(), self.out_features);
        dx.resize(m, width);
        let dyv = View::new(dy.as_slice(), 0, m, n, n, 1);
        let w = View::new(
            &self.weight,
            self.offsets[k] + cols.start,
            n,
            width,
            self.in_features,
            1,
        );
        matmul(
            ViewMut::new(dx.as_mut_slice(), 0, m, width, width, 1),
            dyv,
            w,
            false,
        );
    }
}

impl<T: Float> Parameters<T> for Linear<T> {
    fn num_tensors(&self) -> usize {
        2
    }

    fn tensor_name(&self, i: usize) -> String {
        match i {
            0 => "weight".into(),
            _ => "bias".into(),
        }
    }

    fn tensor_shape(&self, i: usize) -> Vec<usize> {
        match i {
            0 => vec![self.out_features, self.in_features],
            _ => vec![self.out_features],
        }
    }

    fn tensor(&self, i: usize) -> &[T] {
        match i {
            0 => &self.weight,
            _ => &self.bias,
        }
    }

    fn tensor_mut(&mut self, i: usize) -> (&mut [T], &[T]) {
        match i {
            0 => (&mut self.weight, &self.grad_weight),
            _ => (&mut self.bias, &self.grad_bias),
        }
    }
}

/// The pass of [`Linear::backward_activation_and_bias`]: row by row, `g`
/// (first copied from `dy` if given) times the activation's derivative at
/// `y`, summed into `grad_bias`. Element operations only (no reassociation
/// across rows: each bias sum runs over the rows in order), so every vector
/// width computes the same bits.
#[inline(always)]
fn activation_and_bias<T: Float>(
    activation: Activation,
    y: &Matrix<T>,
    dy: Option<&Matrix<T>>,
    g: &mut Matrix<T>,
    grad_bias: &mut [T],
) {
    for r in 0..g.rows() {
        let row = g.row_mut(r);
        if let Some(dy) = dy {
            row.copy_from_slice(dy.row(r));
        }
        activation.backward(y.row(r), row);
        for (b, &d) in grad_bias.iter_mut().zip(&*row) {
            *b += d;
        }
    }
}

/// [`activation_and_bias`] compiled for AVX-512 (16 lanes instead of SSE's
/// 4): these passes were 4 % of the VAE encoder's backward.
///
/// # Safety
/// The CPU must support AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn activation_and_bias_avx512<T: Float>(
    activation: Activation,
    y: &Matrix<T>,
    dy: Option<&Matrix<T>>,
    g: &mut Matrix<T>,
    grad_bias: &mut [T],
) {
    activation_and_bias(activation, y, dy, g, grad_bias);
}

/// [`activation_and_bias`] compiled for AVX2 (8 lanes).
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn activation_and_bias_avx2<T: Float>(
    activation: Activation,
    y: &Matrix<T>,
    dy: Option<&Matrix<T>>,
    g: &mut Matrix<T>,
    grad_bias: &mut [T],
) {
    activation_and_bias(activation, y, dy, g, grad_bias);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{assert_grad_close, random_matrix, rng};

    /// Loss `Σ r ⊙ y` with fixed random weights `r`, so `∂L/∂y = r`.
    fn loss(layer: &Linear<f64>, xs: &[&Matrix<f64>], r: &Matrix<f64>) -> f64 {
        let mut y = Matrix::zeros(0, 0);
        layer.forward(xs, &mut y);
        y.as_slice()
            .iter()
            .zip(r.as_slice())
            .map(|(a, b)| a * b)
            .sum()
    }

    fn check(blocks: &[usize], out: usize) {
        let mut g = rng(7);
        let mut layer = Linear::<f64>::new(blocks, out, &mut g);
        let mut xs: Vec<Matrix<f64>> = blocks
            .iter()
            .map(|&w| random_matrix(5, w, &mut g))
            .collect();
        let r = random_matrix(5, out, &mut g);
        let mut dx = vec![Matrix::zeros(0, 0); blocks.len()];
        {
            let refs: Vec<&Matrix<f64>> = xs.iter().collect();
            layer.backward(&refs, &r, &mut dx);
        }
        let h = 1e-6;
        for t in 0..2 {
            let analytic = match t {
                0 => layer.grad_weight().to_vec(),
                _ => layer.grad_bias().to_vec(),
            };
            for (j, &a) in analytic.iter().enumerate() {
                let refs: Vec<&Matrix<f64>> = xs.iter().collect();
                let mut l = layer.clone();
                l.tensor_mut(t).0[j] += h;
                let up = loss(&l, &refs, &r);
                l.tensor_mut(t).0[j] -= 2.0 * h;
                let down = loss(&l, &refs, &r);
                assert_grad_close(a, (up - down) / (2.0 * h), &format!("tensor {t}[{j}]"));
            }
        }
        for k in 0..blocks.len() {
            for j in 0..xs[k].as_slice().len() {
                xs[k].as_mut_slice()[j] += h;
                let up = loss(&layer, &xs.iter().collect::<Vec<_>>(), &r);
                xs[k].as_mut_slice()[j] -= 2.0 * h;
                let down = loss(&layer, &xs.iter().collect::<Vec<_>>(), &r);
                xs[k].as_mut_slice()[j] += h;
                assert_grad_close(
                    dx[k].as_slice()[j],
                    (up - down) / (2.0 * h),
                    &format!("input {k}[{j}]"),
                );
            }
        }
    }

    #[test]
    fn gradients_match_finite_differences() {
        check(&[4], 3);
    }

    #[test]
    fn two_block_input_gradients_match_finite_differences() {
        check(&[4, 2], 3);
    }

    #[test]
    fn blocks_equal_the_concatenated_input() {
        let mut g = rng(3);
        let layer = Linear::<f64>::new(&[3, 2], 4, &mut g);
        let mut whole = Linear::<f64>::new(&[5], 4, &mut g);
        whole.weight_mut().copy_from_slice(layer.weight());
        whole.bias_mut().copy_from_slice(layer.bias());
        let s = random_matrix(6, 3, &mut g);
        let a = random_matrix(6, 2, &mut g);
        let sa = Matrix::from_fn(
            6,
            5,
            |i, j| if j < 3 { s.get(i, j) } else { a.get(i, j - 3) },
        );
        let (mut y1, mut y2) = (Matrix::zeros(0, 0), Matrix::zeros(0, 0));
        layer.forward(&[&s, &a], &mut y1);
        whole.forward(&[&sa], &mut y2);
        for (p, q) in y1.as_slice().iter().zip(y2.as_slice()) {
            assert!((p - q).abs() < 1e-12);
        }
    }

    #[test]
    fn initialisation_is_pytorch_uniform() {
        let layer = Linear::<f32>::new(&[16], 64, &mut rng(1));
        let bound = 0.25;
        assert!(
            layer
                .weight()
                .iter()
                .chain(layer.bias())
                .all(|w| w.abs() <= bound)
        );
        let max = layer.weight().iter().fold(0.0f32, |m, w| m.max(w.abs()));
        assert!(max > 0.9 * bound, "weights should fill the range");
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_vector_activation_passes_compute_the_same_bits() {
        let (avx512, avx2) = (KernelPath::Avx512.available(), KernelPath::Avx2.available());
        let mut g = rng(21);
        let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        for activation in [
            Activation::Identity,
            Activation::Relu,
            Activation::Tanh,
            Activation::ScaledTanh(2.5),
        ] {
            // 37 columns: whole vectors and a remainder; rows summed in order.
            let y: Matrix<f32> = random_matrix(29, 37, &mut g).cast();
            let dy: Matrix<f32> = random_matrix(29, 37, &mut g).cast();
            for src in [None, Some(&dy)] {
                let mut g1 = dy.clone();
                g1.as_mut_slice().iter_mut().for_each(|x| *x *= 0.5);
                let (mut g2, mut g3) = (g1.clone(), g1.clone());
                let mut b = [vec![0.0f32; 37], vec![0.0f32; 37], vec![0.0f32; 37]];
                activation_and_bias(activation, &y, src, &mut g1, &mut b[0]);
                if avx512 {
                    // SAFETY: AVX-512F is present.
                    unsafe { activation_and_bias_avx512(activation, &y, src, &mut g2, &mut b[1]) };
                    assert_eq!(bits(g1.as_slice()), bits(g2.as_slice()), "{activation:?}");
                    assert_eq!(bits(&b[0]), bits(&b[1]), "{activation:?}");
                }
                if avx2 {
                    // SAFETY: AVX2 and FMA are present.
                    unsafe { activation_and_bias_avx2(activation, &y, src, &mut g3, &mut b[2]) };
                    assert_eq!(bits(g1.as_slice()), bits(g3.as_slice()), "{activation:?}");
                    assert_eq!(bits(&b[0]), bits(&b[2]), "{activation:?}");
                }
            }
        }
    }
}
