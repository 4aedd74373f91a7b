//! Ensembles of independently initialised networks of one architecture
//! (the Q-ensembles of SPEC.md §3, "Ensemble uncertainty").

use rand::Rng;

use crate::mlp::ArchitectureError;
use crate::{Float, Matrix, Mlp, MlpBuilder, Parameters};

/// N networks of the same architecture, with helpers that run all of them
/// on one mini-batch.
#[derive(Clone, Debug, PartialEq)]
pub struct Ensemble<T = f32> {
    members: Vec<Mlp<T>>,
    outputs: Vec<Matrix<T>>,
    input_grads: Vec<Matrix<T>>,
}

impl<T: Float> Ensemble<T> {
    /// `n` networks built from `arch`, initialised one after another from `rng`.
    pub fn new<R: Rng + ?Sized>(
        n: usize,
        arch: &MlpBuilder,
        rng: &mut R,
    ) -> Result<Self, ArchitectureError> {
        let members = (0..n)
            .map(|_| arch.build(rng))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            outputs: vec![Matrix::zeros(0, 0); n],
            input_grads: vec![Matrix::zeros(0, 0); arch.input_widths().len()],
            members,
        })
    }

    /// Number of members.
    pub fn len(&self) -> usize {
        self.members.len()
    }

    /// Whether the ensemble has no member.
    pub fn is_empty(&self) -> bool {
        self.members.is_empty()
    }

    /// The members.
    pub fn members(&self) -> &[Mlp<T>] {
        &self.members
    }

    /// The members, mutably (e.g. to train each on its own mini-batch).
    pub fn members_mut(&mut self) -> &mut [Mlp<T>] {
        &mut self.members
    }

    /// Runs every member on the same inputs; returns their outputs, one
    /// matrix per member.
    pub fn forward_all(&mut self, inputs: &[&Matrix<T>]) -> &[Matrix<T>] {
        for (net, out) in self.members.iter_mut().zip(&mut self.outputs) {
            out.copy_from(net.forward(inputs));
        }
        &self.outputs
    }

    /// Back-propagates `grads[k] = ∂L/∂output_k` through member `k`'s last
    /// forward pass (overwriting its parameter gradients) and returns the
    /// input gradients summed over members, as for a loss that depends on
    /// every member's output at shared inputs.
    ///
    /// # Panics
    /// If there is not one gradient per member or a shape is wrong.
    pub fn backward_all(&mut self, grads: &[Matrix<T>]) -> &[Matrix<T>] {
        assert_eq!(
            grads.len(),
            self.members.len(),
            "need one output gradient per member"
        );
        for (k, (net, g)) in self.members.iter_mut().zip(grads).enumerate() {
            let dx = net.backward(g);
            for (acc, d) in self.input_grads.iter_mut().zip(dx) {
                if k == 0 {
                    acc.copy_from(d);
                } else {
                    acc.as_mut_slice()
                        .iter_mut()
                        .zip(d.as_slice())
                        .for_each(|(a, &b)| *a += b);
                }
            }
        }
        &self.input_grads
    }
}

impl<T: Float> Parameters<T> for Ensemble<T> {
    fn num_tensors(&self) -> usize {
        self.members.iter().map(Parameters::num_tensors).sum()
    }

    fn tensor_name(&self, i: usize) -> String {
        let per = self.members[0].num_tensors();
        format!("{}.{}", i / per, self.members[i / per].tensor_name(i % per))
    }

    fn tensor_shape(&self, i: usize) -> Vec<usize> {
        let per = self.members[0].num_tensors();
        self.members[i / per].tensor_shape(i % per)
    }

    fn tensor(&self, i: usize) -> &[T] {
        let per = self.members[0].num_tensors();
        self.members[i / per].tensor(i % per)
    }

    fn tensor_mut(&mut self, i: usize) -> (&mut [T], &[T]) {
        let per = self.members[0].num_tensors();
        self.members[i / per].tensor_mut(i % per)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Activation;
    use crate::testutil::{random_matrix, rng};

    #[test]
    fn members_differ_and_input_gradients_sum() {
        let arch = MlpBuilder::new()
            .input(3)
            .input(2)
            .layer(5, Activation::Relu)
            .layer(1, Activation::Identity);
        let mut g = rng(4);
        let mut ens = Ensemble::<f64>::new(3, &arch, &mut g).unwrap();
        assert_eq!(ens.len(), 3);
        assert_ne!(ens.members()[0].tensor(0), ens.members()[1].tensor(0));
        assert_eq!(ens.tensor_name(5), "1.0.bias");
        let s = random_matrix(4, 3, &mut g);
        let a = random_matrix(4, 2, &mut g);
        let ones = vec![Matrix::from_fn(4, 1, |_, _| 1.0); 3];
        ens.forward_all(&[&s, &a]);
        let summed = ens.backward_all(&ones)[1].clone();
        let mut expected = Matrix::<f64>::zeros(4, 2);
        for net in ens.members_mut() {
            net.forward(&[&s, &a]);
            let d = &net.backward(&ones[0])[1];
            expected
                .as_mut_slice()
                .iter_mut()
                .zip(d.as_slice())
                .for_each(|(e, &x)| *e += x);
        }
        assert_eq!(summed, expected);
    }
}
