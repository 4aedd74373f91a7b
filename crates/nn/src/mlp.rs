//! Multilayer perceptrons: a chain of [`Linear`] layers and activations with
//! owned buffers, so a training step allocates nothing once warmed up.

use rand::Rng;

use std::any::Any;
use std::cell::RefCell;
use std::ops::Range;

use crate::adam::AdamStep;
use crate::matmul::PackedB;
use crate::{Activation, Adam, Float, Linear, Matrix, Parameters};

/// Why an [`MlpBuilder`] does not describe a network.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArchitectureError {
    /// The network has no layer.
    #[error("a network needs at least one layer")]
    NoLayers,
    /// The first layer has no input block.
    #[error("the first layer needs at least one input")]
    NoInput,
    /// An input block was declared after the last layer.
    #[error("input block {0} is declared after the last layer")]
    TrailingInput(usize),
    /// A width is zero.
    #[error("widths must be positive")]
    ZeroWidth,
    /// An activation is unusable (a scaled tanh with zero or non-finite scale).
    #[error("layer {0} has an invalid activation")]
    InvalidActivation(usize),
}

/// The shape of an [`Mlp`]: its external input blocks, each entering some
/// layer, and its layers' widths and activations.
///
/// ```
/// use nn::{Activation, MlpBuilder};
/// // DDPG's critic: (s,400) ReLU (400+a,300) ReLU (300,1).
/// let critic = MlpBuilder::new()
///     .input(11)
///     .layer(400, Activation::Relu)
///     .input(3)
///     .layer(300, Activation::Relu)
///     .layer(1, Activation::Identity);
/// # let _ = critic;
/// ```
#[derive(Clone, Debug, PartialEq, Default)]
pub struct MlpBuilder {
    /// `(width, layer it enters, needs a gradient)` for every external
    /// input, in forward-argument order.
    inputs: Vec<(usize, usize, bool)>,
    layers: Vec<(usize, Activation)>,
}

impl MlpBuilder {
    /// An empty architecture.
    pub fn new() -> Self {
        Self::default()
    }

    /// The paper's default `(in,400) ReLU (400,300) ReLU (300,out)` followed
    /// by `head`, on input blocks of the given widths (e.g. `[state, action]`).
    pub fn paper_default(inputs: &[usize], out: usize, head: Activation) -> Self {
        inputs
            .iter()
            .fold(Self::new(), |b, &w| b.input(w))
            .layer(400, Activation::Relu)
            .layer(300, Activation::Relu)
            .layer(out, head)
    }

    /// Adds an external input block of `width` columns that enters the next
    /// layer added (alongside the previous layer's output, if any);
    /// [`Mlp::backward`] returns its gradient.
    pub fn input(mut self, width: usize) -> Self {
        self.inputs.push((width, self.layers.len(), true));
        self
    }

    /// Like [`MlpBuilder::input`], for an input whose gradient is never
    /// needed (e.g. the state, or a detached sample): backward skips it and
    /// returns an empty matrix in its place.
    pub fn input_no_grad(mut self, width: usize) -> Self {
        self.inputs.push((width, self.layers.len(), false));
        self
    }

    /// Adds a layer of `width` units followed by `activation`.
    pub fn layer(mut self, width: usize, activation: Activation) -> Self {
        self.layers.push((width, activation));
        self
    }

    /// Widths of the external input blocks, in forward-argument order.
    pub fn input_widths(&self) -> Vec<usize> {
        self.inputs.iter().map(|&(w, _, _)| w).collect()
    }

    /// Width of the network's output.
    pub fn output_width(&self) -> usize {
        self.layers.last().map_or(0, |&(w, _)| w)
    }

    /// Checks the architecture without building it.
    pub fn validate(&self) -> Result<(), ArchitectureError> {
        if self.layers.is_empty() {
            return Err(ArchitectureError::NoLayers);
        }
        if !self.inputs.iter().any(|&(_, l, _)| l == 0) {
            return Err(ArchitectureError::NoInput);
        }
        if let Some(i) = self
            .inputs
            .iter()
            .position(|&(_, l, _)| l >= self.layers.len())
        {
            return Err(ArchitectureError::TrailingInput(i));
        }
        if self.inputs.iter().any(|&(w, _, _)| w == 0) || self.layers.iter().any(|&(w, _)| w == 0) {
            return Err(ArchitectureError::ZeroWidth);
        }
        if let Some(l) = self.layers.iter().position(|&(_, a)| !a.is_valid()) {
            return Err(ArchitectureError::InvalidActivation(l));
        }
        Ok(())
    }

    /// Builds the network with PyTorch-default initialisation drawn from
    /// `rng`, layer by layer.
    pub fn build<T: Float, R: Rng + ?Sized>(
        &self,
        rng: &mut R,
    ) -> Result<Mlp<T>, ArchitectureError> {
        self.validate()?;
        let mut layers = Vec::with_capacity(self.layers.len());
        let mut layer_inputs = vec![Vec::new(); self.layers.len()];
        for (i, &(_, l, _)) in self.inputs.iter().enumerate() {
            layer_inputs[l].push(i);
        }
        for (l, &(width, _)) in self.layers.iter().enumerate() {
            let mut blocks = Vec::new();
            if l > 0 {
                blocks.push(self.layers[l - 1].0);
            }
            let external: usize = layer_inputs[l].iter().map(|&i| self.inputs[i].0).sum();
            if external > 0 {
                blocks.push(external);
            }
            layers.push(Linear::new(&blocks, width, rng));
        }
        let n = self.layers.len();
        Ok(Mlp {
            layers,
            activations: self.layers.iter().map(|&(_, a)| a).collect(),
            input_widths: self.input_widths(),
            input_requires_grad: self.inputs.iter().map(|&(_, _, g)| g).collect(),
            layer_inputs,
            layer_input_cache: vec![Matrix::zeros(0, 0); n],
            layer_input_grad: Matrix::zeros(0, 0),
            outputs: vec![Matrix::zeros(0, 0); n],
            grad_outputs: vec![Matrix::zeros(0, 0); n],
            input_grads: vec![Matrix::zeros(0, 0); self.inputs.len()],
            predicted: Matrix::zeros(0, 0),
        })
    }
}

/// A multilayer perceptron over a mini-batch, with a forward/backward pair
/// that keeps what backward needs and reuses its buffers across calls.
///
/// External inputs may enter any layer (DDPG's critic takes the action at its
/// second layer). A layer multiplies the previous layer's output and its
/// external inputs as separate weight-column blocks, so hidden activations
/// are never copied; the narrow external inputs of one layer (`[s, a]`) are
/// gathered side by side in an owned buffer, which costs a few kB and lets
/// one matrix product serve them all. `backward` overwrites the parameter
/// gradients (there is no accumulation and no `zero_grad`) and returns the
/// gradients of the inputs, e.g. `∂Q/∂a` for DPG.
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp<T = f32> {
    layers: Vec<Linear<T>>,
    activations: Vec<Activation>,
    input_widths: Vec<usize>,
    input_requires_grad: Vec<bool>,
    /// For each layer, the external inputs entering it, after the previous layer's output.
    layer_inputs: Vec<Vec<usize>>,
    /// For each layer, its external inputs side by side (empty if it has none).
    layer_input_cache: Vec<Matrix<T>>,
    layer_input_grad: Matrix<T>,
    outputs: Vec<Matrix<T>>,
    grad_outputs: Vec<Matrix<T>>,
    input_grads: Vec<Matrix<T>>,
    predicted: Matrix<T>,
}

/// Rows per block of [`Mlp::predict`]: a multiple of the GEMM's 12-row
/// micro-tile, small enough that a block's activations (144 × 750 floats is
/// 432 kB) stay in L2 beside the weights and that the GEMM packs the block
/// whole (`144 × 750 ≤ 2¹⁷` floats), which the packed weights need; larger
/// blocks fall back to packing the weights per product.
pub const PREDICT_ROWS: usize = 144;

/// The scratch of [`Mlp::predict`]: one block's gathered inputs and layer
/// outputs, and the packed weights (per layer, per input block).
#[derive(Default)]
struct Predict<T> {
    inputs: Vec<Matrix<T>>,
    outputs: Vec<Matrix<T>>,
    packed: Vec<Vec<PackedB>>,
}

thread_local! {
    /// One [`Predict`] scratch per thread, shared by every network: BCQ's
    /// four target passes then write their hidden activations into buffers
    /// the previous pass has just used, which are in L2, instead of into
    /// their own, which are not (writing cold lines ran at ~2 GB/s here).
    static PREDICT_SCRATCH: RefCell<Option<Box<dyn Any>>> = const { RefCell::new(None) };
}

impl<T: Float> Mlp<T> {
    /// The layers, input first.
    pub fn layers(&self) -> &[Linear<T>] {
        &self.layers
    }

    /// The layers, mutably.
    pub fn layers_mut(&mut self) -> &mut [Linear<T>] {
        &mut self.layers
    }

    /// The activation after each layer.
    pub fn activations(&self) -> &[Activation] {
        &self.activations
    }

    /// Widths of the external input blocks, in forward-argument order.
    pub fn input_widths(&self) -> &[usize] {
        &self.input_widths
    }

    /// Width of the output.
    pub fn output_width(&self) -> usize {
        self.layers.last().map_or(0, Linear::out_features)
    }

    /// Runs the network on a mini-batch given as its input blocks (all with
    /// the same number of rows) and returns the output, `rows × out`.
    ///
    /// # Panics
    /// If the number, widths or row counts of the inputs are wrong.
    pub fn forward(&mut self, inputs: &[&Matrix<T>]) -> &Matrix<T> {
        let _flush = crate::denormal::FlushSubnormals::new();
        let rows = self.check_inputs(inputs);
        self.run(inputs, 0..rows, None);
        self.output()
    }

    /// The output of the last forward pass.
    pub fn output(&self) -> &Matrix<T> {
        &self.outputs[self.outputs.len() - 1]
    }

    /// Inference without gradients (PyTorch's `torch.no_grad()`): the
    /// output of [`Mlp::forward`], bit for bit, for batches of any size,
    /// computed in blocks of at most [`PREDICT_ROWS`] rows with every
    /// weight matrix packed once for all the blocks. A block's hidden activations stay in
    /// cache and only the output is written out, so a large batch (BCQ's
    /// target networks on `n × 100` rows) does not stream megabytes of
    /// activations through memory; the activations that [`Mlp::backward`]
    /// uses are left as the last forward pass wrote them.
    ///
    /// # Panics
    /// As [`Mlp::forward`].
    pub fn predict(&mut self, inputs: &[&Matrix<T>]) -> &Matrix<T> {
        let _flush = crate::denormal::FlushSubnormals::new();
        let rows = self.check_inputs(inputs);
        let width = self.output_width();
        let mut out = std::mem::take(&mut self.predicted);
        out.resize(rows, width);
        // Blocks of equal size (never a short tail, which the GEMM would
        // give to a kernel that sums in another order), and one block
        // where the GEMM is not this crate's own (its order may depend on
        // the row count).
        let blocks = if crate::matmul::own_f32_kernels::<T>() {
            rows.div_ceil(PREDICT_ROWS).max(1)
        } else {
            1
        };
        PREDICT_SCRATCH.with_borrow_mut(|slot| {
            if !slot.as_ref().is_some_and(|s| s.is::<Predict<T>>()) {
                *slot = Some(Box::new(Predict::<T>::default()));
            }
            let scratch = slot
                .as_mut()
                .and_then(|s| s.downcast_mut::<Predict<T>>())
                .expect("the scratch was just made for this type");
            scratch
                .inputs
                .resize_with(self.layers.len(), Matrix::default);
            scratch
                .outputs
                .resize_with(self.layers.len(), Matrix::default);
            scratch.packed.resize_with(self.layers.len(), Vec::new);
            for (layer, packed) in self.layers.iter().zip(&mut scratch.packed) {
                packed.resize_with(layer.blocks().len(), PackedB::default);
                for (k, dst) in packed.iter_mut().enumerate() {
                    layer.pack_block(k, dst);
                }
            }
            for (r0, len) in crate::matmul::balanced(rows, blocks) {
                let r1 = r0 + len;
                self.run(inputs, r0..r1, Some(scratch));
                let last = &scratch.outputs[self.layers.len() - 1];
                out.as_mut_slice()[r0 * width..r1 * width].copy_from_slice(last.as_slice());
            }
        });
        self.predicted = out;
        &self.predicted
    }

    /// The output of the last [`Mlp::predict`].
    pub fn predicted(&self) -> &Matrix<T> {
        &self.predicted
    }

    /// Checks the inputs against the architecture; their row count.
    fn check_inputs(&self, inputs: &[&Matrix<T>]) -> usize {
        assert_eq!(
            inputs.len(),
            self.input_widths.len(),
            "wrong number of inputs"
        );
        let rows = inputs[0].rows();
        for (i, x) in inputs.iter().enumerate() {
            assert_eq!(
                x.cols(),
                self.input_widths[i],
                "input {i} has the wrong width"
            );
            assert_eq!(x.rows(), rows, "input {i} has the wrong row count");
        }
        rows
    }

    /// Every layer on the input rows `rows`: into the buffers that
    /// [`Mlp::backward`] uses, or (`predict`) into the prediction scratch
    /// with the weights packed by [`Mlp::predict`].
    fn run(&mut self, inputs: &[&Matrix<T>], rows: Range<usize>, predict: Option<&mut Predict<T>>) {
        let (cache, outputs, packed) = match predict {
            Some(p) => (&mut p.inputs, &mut p.outputs, Some(&p.packed)),
            None => (&mut self.layer_input_cache, &mut self.outputs, None),
        };
        for (l, ids) in self.layer_inputs.iter().enumerate() {
            if !ids.is_empty() {
                gather(inputs, ids, rows.clone(), &mut cache[l]);
            }
        }
        for l in 0..self.layers.len() {
            let (before, after) = outputs.split_at_mut(l);
            let y = &mut after[0];
            let layer = &self.layers[l];
            let pack = |k: usize| packed.map(|p| &p[l][k]);
            // The bias and activation go with the layer's last input block.
            let external = !self.layer_inputs[l].is_empty();
            let finish = Some(self.activations[l]);
            if l > 0 {
                let finish = finish.filter(|_| !external);
                layer.forward_block(0, &before[l - 1], y, false, finish, pack(0));
            }
            if external {
                let k = usize::from(l > 0);
                layer.forward_block(k, &cache[l], y, l > 0, finish, pack(k));
            }
        }
    }

    /// Back-propagates `dy = ∂L/∂output` through the last forward pass:
    /// overwrites every parameter gradient and returns `∂L/∂input` for each
    /// input block, in forward-argument order.
    ///
    /// # Panics
    /// If `dy` does not have the shape of the last output.
    pub fn backward(&mut self, dy: &Matrix<T>) -> &[Matrix<T>] {
        self.backward_pass(dy, true, None);
        &self.input_grads
    }

    /// [`Mlp::backward`] without the parameter gradients, for a network
    /// that is differentiated but not trained here (the critic in an actor
    /// step, whose `∂Q/∂a` alone is used): the same input gradients, one
    /// product fewer per layer. The parameter gradients are not computed
    /// (those of an earlier backward pass are left, bias gradients
    /// excepted).
    ///
    /// # Panics
    /// If `dy` does not have the shape of the last output.
    pub fn backward_inputs(&mut self, dy: &Matrix<T>) -> &[Matrix<T>] {
        self.backward_pass_with(dy, true, false, None);
        &self.input_grads
    }

    /// [`Mlp::backward`] without the input gradients, for a network whose
    /// inputs' gradients are not used where it is trained (a critic
    /// regressing on its target): every parameter gradient, the same bits,
    /// one product fewer per external input that requires a gradient. The
    /// input gradients are left empty.
    ///
    /// # Panics
    /// If `dy` does not have the shape of the last output.
    pub fn backward_params(&mut self, dy: &Matrix<T>) {
        self.backward_pass(dy, false, None);
    }

    /// [`Mlp::backward_params`] and a step of `opt` on every parameter,
    /// each tensor updated as soon as its gradient is complete, while the
    /// gradient is still in cache: the same bits as `backward_params`
    /// followed by [`Adam::step`](crate::Adam::step) (every gradient of a
    /// layer is computed from its weights before they are updated).
    ///
    /// # Panics
    /// If `dy` does not have the shape of the last output, or `opt` was
    /// created for another network.
    pub fn backward_step(&mut self, dy: &Matrix<T>, opt: &mut Adam<T>) {
        let mut step = opt.begin_step(self.num_tensors());
        self.backward_pass(dy, false, Some((&mut step, 0)));
    }

    /// The backward pass; with `adam`, the step in progress and the index
    /// of this network's first tensor in the optimiser's (a VAE's two
    /// networks share one optimiser).
    pub(crate) fn backward_pass(
        &mut self,
        dy: &Matrix<T>,
        input_grads: bool,
        adam: Option<(&mut AdamStep<'_, T>, usize)>,
    ) {
        self.backward_pass_with(dy, input_grads, true, adam);
    }

    /// [`Mlp::backward_pass`], the weight gradients only if `params` (no
    /// optimiser step without them).
    fn backward_pass_with(
        &mut self,
        dy: &Matrix<T>,
        input_grads: bool,
        params: bool,
        mut adam: Option<(&mut AdamStep<'_, T>, usize)>,
    ) {
        assert!(params || adam.is_none(), "a step needs the gradients");
        let _flush = crate::denormal::FlushSubnormals::new();
        let last = self.layers.len() - 1;
        assert_eq!(
            dy.shape(),
            self.outputs[last].shape(),
            "output gradient has the wrong shape"
        );
        for l in (0..self.layers.len()).rev() {
            let (below, here) = self.grad_outputs.split_at_mut(l);
            let g = &mut here[0];
            let layer = &mut self.layers[l];
            // The output gradient is copied into the last layer's buffer in
            // the same pass.
            let src = (l == last).then_some(dy);
            layer.backward_activation_and_bias(self.activations[l], &self.outputs[l], src, g);
            // Input gradients first: they need the weights before the step.
            if l > 0 {
                layer.backward_block_input(0, g, &mut below[l - 1]);
                if params {
                    layer.backward_block_params(0, &self.outputs[l - 1], g);
                }
            }
            let ids = &self.layer_inputs[l];
            if !ids.is_empty() {
                let k = usize::from(l > 0);
                // Only the columns from the first input that needs a
                // gradient to the last (the decoder's `[s, z]`: z's alone).
                let needed = |i: &usize| input_grads && self.input_requires_grad[*i];
                let columns = |i: usize| {
                    let start: usize = ids[..i].iter().map(|&j| self.input_widths[j]).sum();
                    start..start + self.input_widths[ids[i]]
                };
                match (ids.iter().position(needed), ids.iter().rposition(needed)) {
                    (Some(a), Some(b)) if a == b => {
                        // One input: its gradient straight into place.
                        ids.iter().for_each(|&i| self.input_grads[i].resize(0, 0));
                        let dx = &mut self.input_grads[ids[a]];
                        layer.backward_block_input_columns(k, columns(a), g, dx);
                    }
                    (Some(a), Some(b)) => {
                        let span = columns(a).start..columns(b).end;
                        let dx = &mut self.layer_input_grad;
                        layer.backward_block_input_columns(k, span.clone(), g, dx);
                        scatter(
                            &self.layer_input_grad,
                            ids,
                            span.start,
                            &self.input_widths,
                            &self.input_requires_grad,
                            &mut self.input_grads,
                        );
                    }
                    _ => ids.iter().for_each(|&i| self.input_grads[i].resize(0, 0)),
                }
                if params {
                    layer.backward_block_params(k, &self.layer_input_cache[l], g);
                }
            }
            if let Some((step, first)) = adam.as_mut() {
                for t in 0..2 {
                    let (theta, grad) = layer.tensor_mut(t);
                    step.update(*first + 2 * l + t, theta, grad);
                }
            }
        }
    }

    /// The input gradients of the last backward pass.
    pub fn input_grads(&self) -> &[Matrix<T>] {
        &self.input_grads
    }

    /// Floating-point operations in the matrix products of one forward pass
    /// over `rows` samples.
    pub fn forward_flops(&self, rows: usize) -> f64 {
        self.layers.iter().map(|l| product_flops(l, rows)).sum()
    }

    /// Floating-point operations in the matrix products of one backward pass
    /// over `rows` samples (weight gradients, plus input gradients where needed).
    pub fn backward_flops(&self, rows: usize) -> f64 {
        self.backward_pass_flops(rows, true)
    }

    /// The same for [`Mlp::backward_inputs`] (no weight gradients).
    pub fn backward_inputs_flops(&self, rows: usize) -> f64 {
        // Each weight gradient costs what its layer's forward product does.
        self.backward_pass_flops(rows, true) - self.forward_flops(rows)
    }

    /// The same for [`Mlp::backward_params`] (no input gradients).
    pub fn backward_params_flops(&self, rows: usize) -> f64 {
        self.backward_pass_flops(rows, false)
    }

    /// Floating-point operations in the matrix products of PyTorch's
    /// autograd backward through the same network over `rows` samples, for
    /// counting a reference implementation's work: every weight gradient,
    /// and every layer's input gradient over its whole (concatenated)
    /// input, the first layer's only when `input_grad` (some input of the
    /// network requires a gradient there).
    pub fn autograd_backward_flops(&self, rows: usize, input_grad: bool) -> f64 {
        let first = self.layers.first().map_or(0.0, |l| product_flops(l, rows));
        2.0 * self.forward_flops(rows) - if input_grad { 0.0 } else { first }
    }

    fn backward_pass_flops(&self, rows: usize, input_grads: bool) -> f64 {
        let mut flops = self.forward_flops(rows);
        for (l, layer) in self.layers.iter().enumerate() {
            let per_input = 2.0 * rows as f64 * layer.out_features() as f64;
            if l > 0 {
                flops += per_input * layer.blocks()[0] as f64;
            }
            let ids = &self.layer_inputs[l];
            // The columns from the first input that needs a gradient to the last.
            let needed = |i: &usize| input_grads && self.input_requires_grad[*i];
            if let (Some(a), Some(b)) = (ids.iter().position(needed), ids.iter().rposition(needed))
            {
                let span: usize = ids[a..=b].iter().map(|&i| self.input_widths[i]).sum();
                flops += per_input * span as f64;
            }
        }
        flops
    }
}

/// Floating-point operations of one of `layer`'s products over `rows`
/// samples (its forward, its weight gradient, or its whole input gradient).
fn product_flops<T: Float>(layer: &Linear<T>, rows: usize) -> f64 {
    2.0 * rows as f64 * layer.in_features() as f64 * layer.out_features() as f64
}

/// Copies the rows `rows` of the inputs `ids` side by side into `dst`.
fn gather<T: Float>(inputs: &[&Matrix<T>], ids: &[usize], rows: Range<usize>, dst: &mut Matrix<T>) {
    let width = ids.iter().map(|&i| inputs[i].cols()).sum();
    dst.resize(rows.len(), width);
    for (d, r) in rows.enumerate() {
        let mut off = 0;
        let row = dst.row_mut(d);
        for &i in ids {
            let src = inputs[i].row(r);
            row[off..off + src.len()].copy_from_slice(src);
            off += src.len();
        }
    }
}

/// Splits the side-by-side gradient `src` (the block's columns from
/// `start` on) into the gradients of the inputs `ids` that need one (the
/// others are left empty).
fn scatter<T: Float>(
    src: &Matrix<T>,
    ids: &[usize],
    start: usize,
    widths: &[usize],
    needed: &[bool],
    grads: &mut [Matrix<T>],
) {
    let mut off = 0;
    for &i in ids {
        let width = widths[i];
        if needed[i] {
            let g = &mut grads[i];
            g.resize(src.rows(), width);
            let from = off - start;
            for r in 0..src.rows() {
                g.row_mut(r)
                    .copy_from_slice(&src.row(r)[from..from + width]);
            }
        } else {
            grads[i].resize(0, 0);
        }
        off += width;
    }
}

impl<T: Float> Parameters<T> for Mlp<T> {
    fn num_tensors(&self) -> usize {
        2 * self.layers.len()
    }

    fn tensor_name(&self, i: usize) -> String {
        format!("{}.{}", i / 2, self.layers[i / 2].tensor_name(i % 2))
    }

    fn tensor_shape(&self, i: usize) -> Vec<usize> {
        self.layers[i / 2].tensor_shape(i % 2)
    }

    fn tensor(&self, i: usize) -> &[T] {
        self.layers[i / 2].tensor(i % 2)
    }

    fn tensor_mut(&mut self, i: usize) -> (&mut [T], &[T]) {
        self.layers[i / 2].tensor_mut(i % 2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{assert_grad_close, random_matrix, rng};

    fn weighted_sum(y: &Matrix<f64>, r: &Matrix<f64>) -> f64 {
        y.as_slice()
            .iter()
            .zip(r.as_slice())
            .map(|(a, b)| a * b)
            .sum()
    }

    /// Checks every parameter and input gradient of `arch` against central
    /// differences of `L = Σ r ⊙ output`.
    fn check(arch: MlpBuilder) {
        let mut g = rng(11);
        let mut net: Mlp<f64> = arch.build(&mut g).unwrap();
        let mut xs: Vec<Matrix<f64>> = arch
            .input_widths()
            .iter()
            .map(|&w| random_matrix(4, w, &mut g))
            .collect();
        let r = random_matrix(4, arch.output_width(), &mut g);
        let refs: Vec<&Matrix<f64>> = xs.iter().collect();
        net.forward(&refs);
        let dx: Vec<Matrix<f64>> = net.backward(&r).to_vec();
        let h = 1e-6;
        let mut probe = net.clone();
        let eval = |net: &mut Mlp<f64>, xs: &[Matrix<f64>]| {
            let refs: Vec<&Matrix<f64>> = xs.iter().collect();
            weighted_sum(net.forward(&refs), &r)
        };
        for t in 0..net.num_tensors() {
            for j in 0..net.tensor(t).len() {
                probe.tensor_mut(t).0[j] += h;
                let up = eval(&mut probe, &xs);
                probe.tensor_mut(t).0[j] -= 2.0 * h;
                let down = eval(&mut probe, &xs);
                probe.tensor_mut(t).0[j] += h;
                let analytic = net.tensor_mut(t).1[j];
                assert_grad_close(analytic, (up - down) / (2.0 * h), &net.tensor_name(t));
            }
        }
        for k in 0..xs.len() {
            for j in 0..xs[k].as_slice().len() {
                xs[k].as_mut_slice()[j] += h;
                let up = eval(&mut probe, &xs);
                xs[k].as_mut_slice()[j] -= 2.0 * h;
                let down = eval(&mut probe, &xs);
                xs[k].as_mut_slice()[j] += h;
                assert_grad_close(
                    dx[k].as_slice()[j],
                    (up - down) / (2.0 * h),
                    &format!("input {k}"),
                );
            }
        }
    }

    #[test]
    fn mlp_gradients_match_finite_differences() {
        check(
            MlpBuilder::new()
                .input(3)
                .layer(6, Activation::Relu)
                .layer(5, Activation::Tanh)
                .layer(2, Activation::Identity),
        );
    }

    #[test]
    fn concatenated_input_and_scaled_tanh_head_gradients_match() {
        check(
            MlpBuilder::new()
                .input(3)
                .input(2)
                .layer(7, Activation::Relu)
                .layer(2, Activation::ScaledTanh(0.35)),
        );
    }

    #[test]
    fn ddpg_critic_with_action_at_second_layer_gradients_match() {
        check(
            MlpBuilder::new()
                .input(3)
                .layer(6, Activation::Relu)
                .input(2)
                .layer(5, Activation::Relu)
                .layer(1, Activation::Identity),
        );
    }

    #[test]
    fn inputs_without_grad_get_empty_gradients_and_the_others_are_unchanged() {
        let with = MlpBuilder::new()
            .input(3)
            .input(2)
            .layer(4, Activation::Relu)
            .layer(1, Activation::Identity);
        let without = MlpBuilder::new()
            .input_no_grad(3)
            .input(2)
            .layer(4, Activation::Relu)
            .layer(1, Activation::Identity);
        let mut a: Mlp<f64> = with.build(&mut rng(5)).unwrap();
        let mut b: Mlp<f64> = without.build(&mut rng(5)).unwrap();
        let mut g = rng(6);
        let (s, act, dy) = (
            random_matrix(3, 3, &mut g),
            random_matrix(3, 2, &mut g),
            random_matrix(3, 1, &mut g),
        );
        a.forward(&[&s, &act]);
        b.forward(&[&s, &act]);
        let ga = a.backward(&dy).to_vec();
        let gb = b.backward(&dy).to_vec();
        assert_eq!(gb[0].shape(), (0, 0));
        assert_eq!(ga[1], gb[1]);
        for t in 0..a.num_tensors() {
            assert_eq!(a.tensor_mut(t).1, b.tensor_mut(t).1);
        }
    }

    /// DDPG's critic shape, narrow: the state (11) in, the action (3)
    /// entering at the second layer, `out` outputs.
    fn small_ddpg_critic(out: usize) -> MlpBuilder {
        MlpBuilder::new()
            .input(11)
            .layer(40, Activation::Relu)
            .input(3)
            .layer(30, Activation::Relu)
            .layer(out, Activation::Identity)
    }

    #[test]
    fn backward_step_is_backward_params_then_an_adam_step() {
        // Weight decay on, several steps (the moments matter), the action
        // at the second layer (an external input block below the top).
        let mut g = rng(8);
        let mut fused: Mlp<f32> = small_ddpg_critic(2).build(&mut g).unwrap();
        let mut apart = fused.clone();
        let config = crate::AdamConfig::with_lr(1e-2).weight_decay(1e-3);
        let (mut opt_fused, mut opt_apart) = (Adam::new(&fused, config), Adam::new(&apart, config));
        for _ in 0..5 {
            let mut f32_matrix = |cols| random_matrix(64, cols, &mut g).cast::<f32>();
            let (s, a, dy) = (f32_matrix(11), f32_matrix(3), f32_matrix(2));
            fused.forward(&[&s, &a]);
            fused.backward_step(&dy, &mut opt_fused);
            apart.forward(&[&s, &a]);
            apart.backward_params(&dy);
            opt_apart.step(&mut apart);
            for t in 0..fused.num_tensors() {
                assert_eq!(slice_bits(fused.tensor(t)), slice_bits(apart.tensor(t)));
            }
        }
        assert_eq!(opt_fused, opt_apart);
    }

    #[test]
    fn only_the_inputs_that_need_a_gradient_get_one_and_it_is_the_same() {
        // The decoder's `[s, z]` (only z needs a gradient) and three inputs
        // with a gap, against the same network where every input needs one.
        let trunk = |b: MlpBuilder| b.layer(40, Activation::Relu).layer(2, Activation::Identity);
        let mut g = rng(6);
        for needs in [[false, true, false], [true, false, true]] {
            let widths = [5, 3, 4];
            let some = widths
                .iter()
                .zip(needs)
                .fold(MlpBuilder::new(), |b, (&w, n)| {
                    if n { b.input(w) } else { b.input_no_grad(w) }
                });
            let all = widths.iter().fold(MlpBuilder::new(), |b, &w| b.input(w));
            let mut some: Mlp<f32> = trunk(some).build(&mut rng(7)).unwrap();
            let mut all: Mlp<f32> = trunk(all).build(&mut rng(7)).unwrap();
            let xs: Vec<Matrix<f32>> = widths
                .iter()
                .map(|&w| random_matrix(30, w, &mut g).cast())
                .collect();
            let refs: Vec<&Matrix<f32>> = xs.iter().collect();
            let dy = random_matrix(30, 2, &mut g).cast::<f32>();
            some.forward(&refs);
            all.forward(&refs);
            let (dx_some, dx_all) = (some.backward(&dy).to_vec(), all.backward(&dy));
            for i in 0..3 {
                if needs[i] {
                    assert_eq!(dx_some[i], dx_all[i], "input {i}");
                } else {
                    assert_eq!(dx_some[i].rows(), 0, "input {i}");
                }
            }
            let columns = |n: [bool; 3]| {
                let (a, b) = (n.iter().position(|&x| x), n.iter().rposition(|&x| x));
                widths[a.unwrap()..=b.unwrap()].iter().sum::<usize>() as f64
            };
            assert_eq!(
                all.backward_flops(30) - some.backward_flops(30),
                2.0 * 30.0 * 40.0 * (12.0 - columns(needs))
            );
        }
    }

    /// A 100-row batch `(s, a, dy)` of a [`small_ddpg_critic`].
    type CriticBatch = (Matrix<f32>, Matrix<f32>, Matrix<f32>);

    /// An f32 [`small_ddpg_critic`] and a batch for it.
    fn f32_critic_and_batch(seed: u64) -> (Mlp<f32>, CriticBatch) {
        let mut g = rng(seed);
        let net = small_ddpg_critic(1).build(&mut g).unwrap();
        let mut f32_matrix = |cols| random_matrix(100, cols, &mut g).cast::<f32>();
        (net, (f32_matrix(11), f32_matrix(3), f32_matrix(1)))
    }

    #[test]
    fn backward_params_gives_the_same_parameter_gradients_without_input_ones() {
        // In f32 (the kernels of training); both inputs require a gradient.
        let (mut both, (s, a, dy)) = f32_critic_and_batch(5);
        let mut params = both.clone();
        both.forward(&[&s, &a]);
        let dx = both.backward(&dy);
        assert_eq!((dx[0].shape(), dx[1].shape()), ((100, 11), (100, 3)));
        params.forward(&[&s, &a]);
        params.backward_params(&dy);
        for t in 0..both.num_tensors() {
            let grad = |net: &mut Mlp<f32>| slice_bits(net.tensor_mut(t).1);
            assert_eq!(grad(&mut both), grad(&mut params));
        }
        assert!(params.input_grads().iter().all(|g| g.rows() == 0));
        let saved = both.backward_flops(100) - both.backward_params_flops(100);
        assert_eq!(saved, 2.0 * 100.0 * (40.0 * 11.0 + 30.0 * 3.0));
    }

    #[test]
    fn backward_inputs_gives_the_same_input_gradients_without_weight_ones() {
        let (mut both, (s, a, dy)) = f32_critic_and_batch(6);
        let mut inputs = both.clone();
        let all_bits = |grads: &[Matrix<f32>]| grads.iter().map(bits).collect::<Vec<_>>();
        both.forward(&[&s, &a]);
        let want = all_bits(both.backward(&dy));
        inputs.forward(&[&s, &a]);
        let got = all_bits(inputs.backward_inputs(&dy));
        assert_eq!(got, want);
        // No weight gradient was computed: they are still the zeros of a
        // network never differentiated.
        for l in 0..inputs.layers().len() {
            assert!(inputs.layers()[l].grad_weight().iter().all(|&w| w == 0.0));
        }
        let saved = both.backward_flops(100) - both.backward_inputs_flops(100);
        assert_eq!(saved, both.forward_flops(100));
    }

    #[test]
    fn invalid_architectures_are_rejected() {
        let mut g = rng(0);
        let no_layers = MlpBuilder::new().input(3).build::<f32, _>(&mut g);
        assert_eq!(no_layers.unwrap_err(), ArchitectureError::NoLayers);
        let trailing = MlpBuilder::new()
            .input(3)
            .layer(2, Activation::Relu)
            .input(1);
        assert_eq!(
            trailing.validate(),
            Err(ArchitectureError::TrailingInput(1))
        );
        let zero = MlpBuilder::new().input(0).layer(2, Activation::Relu);
        assert_eq!(zero.validate(), Err(ArchitectureError::ZeroWidth));
        let tanh0 = MlpBuilder::new()
            .input(1)
            .layer(2, Activation::ScaledTanh(0.0));
        assert_eq!(
            tanh0.validate(),
            Err(ArchitectureError::InvalidActivation(0))
        );
        assert_eq!(
            MlpBuilder::new().layer(2, Activation::Relu).validate(),
            Err(ArchitectureError::NoInput)
        );
    }

    #[test]
    fn buffers_are_reused_when_the_batch_shrinks() {
        let mut net: Mlp<f32> = MlpBuilder::paper_default(&[5, 2], 2, Activation::Tanh)
            .build(&mut rng(2))
            .unwrap();
        let big = Matrix::zeros(64, 5);
        let big_a = Matrix::zeros(64, 2);
        net.forward(&[&big, &big_a]);
        let ptr = net.output().as_slice().as_ptr();
        let small = Matrix::zeros(8, 5);
        let small_a = Matrix::zeros(8, 2);
        assert_eq!(net.forward(&[&small, &small_a]).rows(), 8);
        assert_eq!(net.output().as_slice().as_ptr(), ptr);
    }

    /// Bits of a matrix, so NaN and −0 compare exactly.
    fn bits(m: &Matrix<f32>) -> Vec<u32> {
        slice_bits(m.as_slice())
    }

    /// Bits of a slice (a tensor or its gradient).
    fn slice_bits(x: &[f32]) -> Vec<u32> {
        x.iter().map(|v| v.to_bits()).collect()
    }

    #[test]
    fn predict_is_forward_bit_for_bit_and_leaves_the_training_pass_alone() {
        // BCQ's networks (a 750-wide trunk on `[s, z]` with a scaled-tanh
        // head, the default critic) and DDPG's critic with the action at the
        // second layer; row counts below one micro-tile, inside one block,
        // at a block boundary and across several (balanced) blocks.
        let nets = [
            MlpBuilder::new()
                .input_no_grad(11)
                .input_no_grad(6)
                .layer(750, Activation::Relu)
                .layer(750, Activation::Relu)
                .layer(3, Activation::ScaledTanh(1.0)),
            MlpBuilder::paper_default(&[11, 3], 1, Activation::Identity),
            MlpBuilder::new()
                .input(17)
                .layer(400, Activation::Relu)
                .input(6)
                .layer(300, Activation::Relu)
                .layer(1, Activation::Identity),
        ];
        let mut g = rng(11);
        for (i, arch) in nets.iter().enumerate() {
            let mut net: Mlp<f32> = arch.build(&mut g).unwrap();
            let widths = arch.input_widths();
            for rows in [1, 7, 100, PREDICT_ROWS, PREDICT_ROWS + 1, 1000] {
                let inputs: Vec<Matrix<f32>> = widths
                    .iter()
                    .map(|&w| random_matrix(rows, w, &mut g).cast())
                    .collect();
                let refs: Vec<&Matrix<f32>> = inputs.iter().collect();
                let expected = bits(net.forward(&refs));
                // A different batch through the training pass, then predict:
                // predict's answer is its own and the pass is untouched.
                let other: Vec<Matrix<f32>> = widths
                    .iter()
                    .map(|&w| random_matrix(5, w, &mut g).cast())
                    .collect();
                let other_refs: Vec<&Matrix<f32>> = other.iter().collect();
                let kept = bits(net.forward(&other_refs));
                let width = net.output_width();
                let predicted = net.predict(&refs);
                assert_eq!(predicted.shape(), (rows, width));
                assert_eq!(bits(predicted), expected, "net {i}, {rows} rows");
                assert_eq!(bits(net.output()), kept, "net {i}: forward's output kept");
            }
        }
    }

    #[test]
    fn flop_counts_by_hand() {
        // DDPG's critic at Hopper's sizes: 11 → 400, then [400, 3] → 300 → 1.
        let arch = MlpBuilder::new()
            .input_no_grad(11)
            .layer(400, Activation::Relu)
            .input(3)
            .layer(300, Activation::Relu)
            .layer(1, Activation::Identity);
        let net: Mlp<f32> = arch.build(&mut rng(13)).unwrap();
        // 2 · 100 · (11 · 400 + 403 · 300 + 300 · 1).
        assert_eq!(net.forward_flops(100), 25_120_000.0);
        // Weight gradients, then the input gradients of l2 over its hidden
        // columns (400 · 300) and of l3: with the action's columns when they
        // are wanted.
        assert_eq!(net.backward_params_flops(100), 25_120_000.0 + 24_060_000.0);
        assert_eq!(net.backward_flops(100), 25_120_000.0 + 24_240_000.0);
        assert_eq!(net.backward_inputs_flops(100), 24_240_000.0);
        // PyTorch's autograd: every input gradient over the whole input,
        // the first layer's only when asked.
        assert_eq!(
            net.autograd_backward_flops(100, false),
            50_240_000.0 - 880_000.0
        );
        assert_eq!(net.autograd_backward_flops(100, true), 50_240_000.0);
    }

    #[test]
    fn predict_follows_the_weights_it_is_given() {
        // The packed weights are rebuilt at every call: after an update the
        // prediction is the new network's.
        let arch = MlpBuilder::paper_default(&[11, 3], 1, Activation::Identity);
        let mut g = rng(12);
        let mut net: Mlp<f32> = arch.build(&mut g).unwrap();
        let s: Matrix<f32> = random_matrix(300, 11, &mut g).cast();
        let a: Matrix<f32> = random_matrix(300, 3, &mut g).cast();
        let before = bits(net.predict(&[&s, &a]));
        net.layers_mut()[1].weight_mut()[7] += 0.5;
        let after = bits(net.predict(&[&s, &a]));
        assert_ne!(before, after);
        assert_eq!(after, bits(net.forward(&[&s, &a])));
    }

    #[test]
    fn predict_in_f64_matches_forward() {
        let arch = MlpBuilder::paper_default(&[4, 2], 2, Activation::Tanh);
        let mut g = rng(13);
        let mut net: Mlp<f64> = arch.build(&mut g).unwrap();
        let s = random_matrix(2 * PREDICT_ROWS + 3, 4, &mut g);
        let a = random_matrix(2 * PREDICT_ROWS + 3, 2, &mut g);
        let expected = net.forward(&[&s, &a]).clone();
        assert_eq!(net.predict(&[&s, &a]), &expected);
    }
}
