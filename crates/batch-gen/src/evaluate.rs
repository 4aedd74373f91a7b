//! Returns of a policy over episodes run side by side (one batched policy call
//! per step), as the paper evaluates every policy: mean undiscounted return of
//! noise-free episodes.

use agents::Agent;
use mjenv::VecEnv;
use nn::Matrix;
use rand::{RngExt, SeedableRng};

/// Reset seeds of the `n` evaluation episodes of a run seeded `seed`: drawn
/// from a generator seeded `seed + 100`, as the authors seed their evaluation
/// env **(decision)**; every evaluation of a run starts from the same states.
pub fn eval_reset_seeds(seed: u64, n: usize) -> Vec<u64> {
    let mut rng = agents::AgentRng::seed_from_u64(seed.wrapping_add(100));
    (0..n).map(|_| rng.random()).collect()
}

/// Scratch buffers for batched rollouts of a policy on a [`VecEnv`].
#[derive(Debug, Default)]
pub struct Rollouts {
    obs: Matrix<f32>,
    rows: Vec<usize>,
    actions: Vec<f64>,
}

impl Rollouts {
    /// Steps every active instance of `venv` with `policy` until none is active,
    /// adding `discount^k · r_k` of each step k (counted from the call) to
    /// `returns[i]`. Returns the number of env steps taken.
    pub fn run(
        &mut self,
        venv: &mut VecEnv,
        policy: &mut dyn Agent,
        discount: f64,
        returns: &mut [f64],
    ) -> usize {
        let (d, a) = (venv.spec().obs_dim, venv.spec().act_dim);
        let n = venv.len();
        assert_eq!(returns.len(), n, "one return per instance");
        self.actions.resize(n * a, 0.0);
        let mut weight = vec![1.0; n];
        let mut steps = 0;
        while venv.any_active() {
            self.rows.clear();
            self.rows.extend((0..n).filter(|&i| venv.active()[i]));
            self.obs.resize(self.rows.len(), d);
            for (r, &i) in self.rows.iter().enumerate() {
                let src = &venv.observations()[i * d..(i + 1) * d];
                for (o, &x) in self.obs.row_mut(r).iter_mut().zip(src) {
                    *o = x as f32;
                }
            }
            let acted = policy.act(&self.obs);
            for (r, &i) in self.rows.iter().enumerate() {
                for (dst, &x) in self.actions[i * a..(i + 1) * a]
                    .iter_mut()
                    .zip(acted.row(r))
                {
                    *dst = f64::from(x);
                }
            }
            for (i, step) in venv.step(&self.actions).iter().enumerate() {
                if let Some(step) = step {
                    returns[i] += weight[i] * step.reward;
                    weight[i] *= discount;
                    steps += 1;
                }
            }
        }
        steps
    }
}

/// Undiscounted returns of `seeds.len()` noise-free episodes of `policy`, run
/// side by side on `venv` (which must have one instance per seed).
pub fn episode_returns(venv: &mut VecEnv, policy: &mut dyn Agent, seeds: &[u64]) -> Vec<f64> {
    assert_eq!(
        venv.len(),
        seeds.len(),
        "one instance per evaluation episode"
    );
    for (i, &seed) in seeds.iter().enumerate() {
        venv.reset(i, Some(seed));
    }
    let mut returns = vec![0.0; seeds.len()];
    Rollouts::default().run(venv, policy, 1.0, &mut returns);
    returns
}

/// Mean and (population) standard deviation.
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    (mean, var.sqrt())
}
