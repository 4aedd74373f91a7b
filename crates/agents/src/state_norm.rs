//! State normalisation by the batch's mean and standard deviation, as
//! TD3+BC does it (Fujimoto & Gu 2021, §5 "State normalization"; the
//! authors' `ReplayBuffer.normalize_states`: `(s − mean) / (std + 1e-3)`
//! per feature, with numpy's population std over the batch's states s, and
//! the same statistics for s' and for the states the policy acts on).
//!
//! The statistics are sums over the rows the sampler holds, kept in f64 and
//! added row by row in index order, so they are the same bits however the
//! rows arrived: once for a fixed batch, or a few at a time while a
//! concurrent batch grows (the normaliser follows what the buffer holds).

use nn::{Checkpoint, Matrix};

use crate::agent::{AgentError, Sampler};

/// Added to every standard deviation (the authors' `eps = 1e-3`).
pub const STD_EPS: f64 = 1e-3;

/// Running per-feature sums of states and their squares, and the mean and
/// scale they give.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct StateNorm {
    count: usize,
    sum: Vec<f64>,
    sum_sq: Vec<f64>,
    mean: Vec<f64>,
    /// `std + STD_EPS`.
    scale: Vec<f64>,
}

impl StateNorm {
    /// No rows seen yet: the identity (mean 0, scale 1) until the first update.
    pub fn new(dim: usize) -> Self {
        StateNorm {
            count: 0,
            sum: vec![0.0; dim],
            sum_sq: vec![0.0; dim],
            mean: vec![0.0; dim],
            scale: vec![1.0; dim],
        }
    }

    /// Takes in the rows of `sampler` not yet counted (all of them if it
    /// holds fewer rows than were counted: another batch).
    pub fn update(&mut self, sampler: &dyn Sampler) {
        let len = sampler.len();
        if len == self.count {
            return;
        }
        if len < self.count {
            *self = StateNorm::new(self.sum.len());
        }
        for i in self.count..len {
            for ((s, q), &x) in self
                .sum
                .iter_mut()
                .zip(&mut self.sum_sq)
                .zip(sampler.state(i))
            {
                let x = f64::from(x);
                *s += x;
                *q += x * x;
            }
        }
        self.count = len;
        self.refresh();
    }

    fn refresh(&mut self) {
        if self.count == 0 {
            self.mean.fill(0.0);
            self.scale.fill(1.0);
            return;
        }
        let n = self.count as f64;
        for (j, (&s, &q)) in self.sum.iter().zip(&self.sum_sq).enumerate() {
            let mean = s / n;
            let var = (q / n - mean * mean).max(0.0);
            self.mean[j] = mean;
            self.scale[j] = var.sqrt() + STD_EPS;
        }
    }

    /// `(x − mean) / scale` for every row of `x`, into `out` (resized).
    pub fn apply(&self, x: &Matrix<f32>, out: &mut Matrix<f32>) {
        out.resize(x.rows(), x.cols());
        let dim = self.mean.len();
        for (o, (j, &v)) in out
            .as_mut_slice()
            .iter_mut()
            .zip(x.as_slice().iter().enumerate().map(|(k, v)| (k % dim, v)))
        {
            *o = ((f64::from(v) - self.mean[j]) / self.scale[j]) as f32;
        }
    }

    /// The mean of every feature.
    #[cfg(test)]
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// `std + 1e-3` of every feature.
    #[cfg(test)]
    pub fn scale(&self) -> &[f64] {
        &self.scale
    }

    /// Stores the sums under `key` in the checkpoint's metadata, exactly.
    pub fn save(&self, ckpt: &mut Checkpoint, key: &str) {
        let bits = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{:016x}", x.to_bits()))
                .collect::<Vec<_>>()
                .join(",")
        };
        ckpt.set_metadata(
            key,
            format!("{};{};{}", self.count, bits(&self.sum), bits(&self.sum_sq)),
        );
    }

    /// Restores what [`StateNorm::save`] stored.
    pub fn load(&mut self, ckpt: &Checkpoint, key: &str) -> Result<(), AgentError> {
        let bad = || AgentError::Mismatch(format!("state statistics '{key}' missing or malformed"));
        let text = ckpt.metadata(key).ok_or_else(bad)?;
        let mut parts = text.split(';');
        let count = parts.next().and_then(|c| c.parse().ok()).ok_or_else(bad)?;
        let dim = self.sum.len();
        let mut floats = || -> Option<Vec<f64>> {
            let v: Option<Vec<f64>> = parts
                .next()?
                .split(',')
                .map(|h| u64::from_str_radix(h, 16).ok().map(f64::from_bits))
                .collect();
            v.filter(|v| v.len() == dim)
        };
        let (sum, sum_sq) = (floats().ok_or_else(bad)?, floats().ok_or_else(bad)?);
        (self.count, self.sum, self.sum_sq) = (count, sum, sum_sq);
        self.refresh();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::Transitions;

    fn rows(states: &[[f32; 2]]) -> Transitions {
        let mut t = Transitions::new(2, 1);
        for s in states {
            t.push(s, &[0.0], 0.0, s, true);
        }
        t
    }

    #[test]
    fn normalises_by_the_population_std_plus_eps() {
        // Feature 0: 1, 2, 3, 6 → mean 3, population variance 3.5.
        // Feature 1: constant 5 → std 0, scale 1e-3.
        let data = rows(&[[1.0, 5.0], [2.0, 5.0], [3.0, 5.0], [6.0, 5.0]]);
        let mut norm = StateNorm::new(2);
        norm.update(&data);
        assert_eq!(norm.mean(), &[3.0, 5.0]);
        assert_eq!(norm.scale(), &[3.5f64.sqrt() + 1e-3, 1e-3]);
        let x = Matrix::from_vec(1, 2, vec![6.0, 5.5]).unwrap();
        let mut out = Matrix::default();
        norm.apply(&x, &mut out);
        let want0 = (3.0 / (3.5f64.sqrt() + 1e-3)) as f32;
        assert_eq!(out.as_slice(), &[want0, (0.5 / 1e-3) as f32]);
    }

    #[test]
    fn growing_batches_give_the_bits_of_one_pass_and_checkpoints_keep_them() {
        let all: Vec<[f32; 2]> = (0..50)
            .map(|i| [(i as f32 * 0.37).sin() * 3.0, i as f32 * 0.1 - 1.0])
            .collect();
        let mut once = StateNorm::new(2);
        once.update(&rows(&all));
        let mut growing = StateNorm::new(2);
        for n in [1, 7, 30, 50, 50] {
            growing.update(&rows(&all[..n]));
        }
        assert_eq!(growing, once);

        let mut ckpt = Checkpoint::new();
        once.save(&mut ckpt, "norm");
        let mut restored = StateNorm::new(2);
        restored.load(&ckpt, "norm").unwrap();
        assert_eq!(restored, once);
        assert!(StateNorm::new(3).load(&ckpt, "norm").is_err());

        // A smaller sampler is another batch: counted afresh.
        let mut other = once.clone();
        other.update(&rows(&all[..10]));
        let mut fresh = StateNorm::new(2);
        fresh.update(&rows(&all[..10]));
        assert_eq!(other, fresh);
    }
}
