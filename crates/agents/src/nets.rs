//! The paper's default networks (Figure 7) and small pieces several agents share.

use nn::{Activation, Adam, AdamConfig, Checkpoint, Matrix, Mlp, MlpBuilder};

use crate::agent::{AgentError, AgentRng};

/// Widths of the default hidden layers, `(in, 400) ReLU (400, 300) ReLU (300, out)`.
pub const HIDDEN: [usize; 2] = [400, 300];

/// A default-architecture network on the concatenation of `inputs`; only the
/// inputs marked `true` get gradients.
pub(crate) fn default_mlp(
    agent: &'static str,
    inputs: &[(usize, bool)],
    out: usize,
    head: Activation,
    rng: &mut AgentRng,
) -> Result<Mlp<f32>, AgentError> {
    let mut builder = MlpBuilder::new();
    for &(width, grad) in inputs {
        builder = if grad {
            builder.input(width)
        } else {
            builder.input_no_grad(width)
        };
    }
    builder
        .layer(HIDDEN[0], Activation::Relu)
        .layer(HIDDEN[1], Activation::Relu)
        .layer(out, head)
        .build(rng)
        .map_err(|source| AgentError::Architecture { agent, source })
}

/// A network with its optimiser and (optionally) its Polyak target.
#[derive(Clone, Debug)]
pub(crate) struct Trained {
    pub net: Mlp<f32>,
    pub opt: Adam<f32>,
    pub target: Option<Mlp<f32>>,
}

impl Trained {
    /// `net` with Adam at `lr` (and L2 `weight_decay`), and a target copy if `with_target`.
    pub fn new(net: Mlp<f32>, lr: f64, weight_decay: f64, with_target: bool) -> Self {
        let opt = Adam::new(&net, AdamConfig::with_lr(lr).weight_decay(weight_decay));
        let target = with_target.then(|| net.clone());
        Trained { net, opt, target }
    }

    /// The target network.
    pub fn target(&mut self) -> &mut Mlp<f32> {
        self.target
            .as_mut()
            .expect("a network trained with a target")
    }

    /// Back-propagates `dy` (no input gradients) and takes an optimiser step,
    /// each tensor updated as soon as its gradient is ready
    /// ([`Mlp::backward_step`]).
    pub fn learn(&mut self, dy: &Matrix<f32>) {
        self.net.backward_step(dy, &mut self.opt);
    }

    /// Polyak update of the target: θ' ← τθ + (1 − τ)θ'.
    pub fn soft_update(&mut self, tau: f64) {
        if let Some(target) = &mut self.target {
            nn::polyak_update(target, &self.net, tau);
        }
    }

    pub fn save(&self, ckpt: &mut Checkpoint, name: &str) {
        ckpt.insert_params(name, &self.net);
        ckpt.insert_adam(&format!("{name}.adam"), &self.opt, &self.net);
        if let Some(target) = &self.target {
            ckpt.insert_params(&format!("{name}_target"), target);
        }
    }

    pub fn load(&mut self, ckpt: &Checkpoint, name: &str) -> Result<(), AgentError> {
        ckpt.restore_params(name, &mut self.net)?;
        ckpt.restore_adam(&format!("{name}.adam"), &mut self.opt, &self.net)?;
        if let Some(target) = &mut self.target {
            ckpt.restore_params(&format!("{name}_target"), target)?;
        }
        Ok(())
    }
}

/// BCQ's perturbed action `clip(a + ξ, ±max_action)` into `out`; `mask` gets
/// 1 where the clip let the sum through (the gradient of the clip), else 0.
pub(crate) fn perturb(
    a: &Matrix<f32>,
    xi: &Matrix<f32>,
    max_action: f32,
    out: &mut Matrix<f32>,
    mask: Option<&mut Matrix<f32>>,
) {
    out.resize(a.rows(), a.cols());
    for ((o, &x), &d) in out
        .as_mut_slice()
        .iter_mut()
        .zip(a.as_slice())
        .zip(xi.as_slice())
    {
        *o = (x + d).clamp(-max_action, max_action);
    }
    if let Some(mask) = mask {
        mask.resize(a.rows(), a.cols());
        for ((m, &x), &d) in mask
            .as_mut_slice()
            .iter_mut()
            .zip(a.as_slice())
            .zip(xi.as_slice())
        {
            let sum = x + d;
            // As torch.clamp's gradient: 1 on the closed interval.
            *m = if (-max_action..=max_action).contains(&sum) {
                1.0
            } else {
                0.0
            };
        }
    }
}

/// `grad = −1/n` for every row of an `n × 1` output: the gradient of `−mean(q)`.
pub(crate) fn negative_mean_grad(q: &Matrix<f32>, grad: &mut Matrix<f32>) -> f64 {
    let n = q.rows();
    grad.resize(n, 1);
    grad.fill(-1.0 / n as f32);
    -q.as_slice().iter().map(|&v| f64::from(v)).sum::<f64>() / n as f64
}

/// An MLP `(in, h₁) ReLU … (h_k, out)` followed by `head`, on the
/// concatenation of `inputs`, with hidden widths `hidden` (the default
/// architecture when `hidden` is [`HIDDEN`]); only the inputs marked `true`
/// get gradients.
pub(crate) fn mlp(
    agent: &'static str,
    inputs: &[(usize, bool)],
    hidden: &[usize],
    out: usize,
    head: Activation,
    rng: &mut AgentRng,
) -> Result<Mlp<f32>, AgentError> {
    let builder = inputs.iter().fold(MlpBuilder::new(), |b, &(width, grad)| {
        if grad {
            b.input(width)
        } else {
            b.input_no_grad(width)
        }
    });
    hidden
        .iter()
        .fold(builder, |b, &width| b.layer(width, Activation::Relu))
        .layer(out, head)
        .build(rng)
        .map_err(|source| AgentError::Architecture { agent, source })
}

/// Checks a `hidden` setting: at least one layer, every width positive.
pub(crate) fn check_hidden(agent: &'static str, hidden: &[usize]) -> Result<(), AgentError> {
    let ok = !hidden.is_empty() && hidden.iter().all(|&w| w >= 1);
    crate::agent::require(
        ok,
        agent,
        "hidden",
        format!("{hidden:?}"),
        "needs at least one layer, every width positive",
    )
}

/// Checks that a learning rate (or other step size) is positive and finite.
pub(crate) fn check_lr(agent: &'static str, key: &'static str, lr: f64) -> Result<(), AgentError> {
    crate::agent::require(
        lr > 0.0 && lr.is_finite(),
        agent,
        key,
        lr,
        "must be positive",
    )
}

/// A free parameter vector trained by Adam, outside any network: IQL's
/// state-independent log σ, CQL's log temperatures. Its gradient is set by
/// hand before each step.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct ParamVector {
    name: &'static str,
    pub value: Vec<f32>,
    pub grad: Vec<f32>,
}

impl ParamVector {
    /// `len` parameters, each `init`, named `name` in checkpoints.
    pub fn new(name: &'static str, len: usize, init: f32) -> Self {
        ParamVector {
            name,
            value: vec![init; len],
            grad: vec![0.0; len],
        }
    }
}

impl nn::Parameters<f32> for ParamVector {
    fn num_tensors(&self) -> usize {
        1
    }

    fn tensor_name(&self, _: usize) -> String {
        self.name.to_string()
    }

    fn tensor_shape(&self, _: usize) -> Vec<usize> {
        vec![self.value.len()]
    }

    fn tensor(&self, _: usize) -> &[f32] {
        &self.value
    }

    fn tensor_mut(&mut self, _: usize) -> (&mut [f32], &[f32]) {
        (&mut self.value, &self.grad)
    }
}

/// `min(Q₁, Q₂)(s, a)` per row into `out`: the value IQL and CQL improve
/// their policies against, and report as their estimate.
pub(crate) fn twin_min<'a>(
    critic1: &mut Mlp<f32>,
    critic2: &mut Mlp<f32>,
    state: &Matrix<f32>,
    action: &Matrix<f32>,
    out: &'a mut Matrix<f32>,
) -> &'a Matrix<f32> {
    out.copy_from(critic1.forward(&[state, action]));
    let q2 = critic2.forward(&[state, action]);
    for (m, &b) in out.as_mut_slice().iter_mut().zip(q2.as_slice()) {
        *m = m.min(b);
    }
    out
}
