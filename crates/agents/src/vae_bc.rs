//! VAE-BC (supplementary §G): BCQ's generative model G_ω alone, acting by
//! decoding a clipped latent sample.

use nn::{Checkpoint, Matrix, Vae, VaeConfig};
use serde::{Deserialize, Serialize};

use crate::agent::{
    Agent, AgentError, AgentRng, Dims, Losses, MiniBatch, Sampler, check_batch_size, check_header,
    config_json, load_rng, require, rngs, save_header, save_rng,
};
use crate::nets::check_lr;

const NAME: &str = "VAE-BC";

/// VAE-BC's hyperparameters; the defaults are SPEC.md §3's (BCQ's VAE).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VaeBcConfig {
    /// Mini-batch size (100).
    pub batch_size: usize,
    /// Adam learning rate of the VAE (1e-3).
    pub vae_lr: f64,
    /// L2 weight decay of the VAE (0; 1e-3 in the small-scale runs of §D.3).
    pub vae_weight_decay: f64,
    /// Width of the VAE's two hidden layers (750).
    pub vae_hidden: usize,
    /// Latent dimension J of the VAE; 0 means 2 × action_dim (the paper's choice).
    pub latent_dim: usize,
}

impl Default for VaeBcConfig {
    fn default() -> Self {
        VaeBcConfig {
            batch_size: 100,
            vae_lr: 1e-3,
            vae_weight_decay: 0.0,
            vae_hidden: 750,
            latent_dim: 0,
        }
    }
}

impl VaeBcConfig {
    /// Checks every value.
    ///
    /// # Errors
    /// [`AgentError::Config`] naming the first impossible value.
    pub fn validate(&self) -> Result<(), AgentError> {
        check_batch_size(NAME, self.batch_size)?;
        check_lr(NAME, "vae_lr", self.vae_lr)?;
        require(
            self.vae_weight_decay >= 0.0 && self.vae_weight_decay.is_finite(),
            NAME,
            "vae_weight_decay",
            self.vae_weight_decay,
            "must be non-negative",
        )?;
        require(
            self.vae_hidden >= 1,
            NAME,
            "vae_hidden",
            self.vae_hidden,
            "must be at least 1",
        )
    }
}

/// VAE-BC: the conditional VAE of BCQ trained on the batch (eq. 15–18);
/// acting decodes z ~ N(0, I) clipped to ±0.5.
pub struct VaeBc {
    config: VaeBcConfig,
    dims: Dims,
    seed: u64,
    vae: Vae<f32>,
    vae_opt: nn::Adam<f32>,
    rng: AgentRng,
    act_rng: AgentRng,
    iterations: u64,
    batch: MiniBatch,
    losses: Vec<(&'static str, f64)>,
}

impl VaeBc {
    /// A freshly initialised VAE-BC for `dims`, every generator seeded from `seed`.
    ///
    /// # Errors
    /// If the configuration is invalid.
    pub fn new(config: VaeBcConfig, dims: Dims, seed: u64) -> Result<Self, AgentError> {
        config.validate()?;
        let (mut init, rng, act_rng) = rngs(seed);
        let (s, a) = (dims.state_dim, dims.action_dim);
        let latent_dim = if config.latent_dim == 0 {
            2 * a
        } else {
            config.latent_dim
        };
        let vae_config = VaeConfig {
            hidden: vec![config.vae_hidden; 2],
            latent_dim,
            ..VaeConfig::paper(s, a, dims.max_action)
        };
        let vae = Vae::new(&vae_config, &mut init).map_err(|source| AgentError::Architecture {
            agent: NAME,
            source,
        })?;
        let vae_opt = nn::Adam::new(
            &vae,
            nn::AdamConfig::with_lr(config.vae_lr).weight_decay(config.vae_weight_decay),
        );
        Ok(VaeBc {
            config,
            dims,
            seed,
            vae,
            vae_opt,
            rng,
            act_rng,
            iterations: 0,
            batch: MiniBatch::default(),
            losses: Vec::with_capacity(3),
        })
    }

    /// The configuration.
    pub fn vae_bc_config(&self) -> &VaeBcConfig {
        &self.config
    }

    /// The VAE G_ω (for tests and diagnostics).
    pub fn vae_mut(&mut self) -> &mut Vae<f32> {
        &mut self.vae
    }
}

impl Agent for VaeBc {
    fn name(&self) -> &'static str {
        NAME
    }

    fn iterations(&self) -> u64 {
        self.iterations
    }

    fn train(&mut self, sampler: &dyn Sampler) -> &Losses {
        sampler.sample(self.config.batch_size, &mut self.rng, &mut self.batch);
        // eq. 15–18: reconstruction MSE + 0.5 · mean KL.
        let loss = self.vae.train_step(
            &self.batch.state,
            &self.batch.action,
            &mut self.rng,
            &mut self.vae_opt,
        );
        self.iterations += 1;
        self.losses.clear();
        self.losses.extend([
            ("vae", loss.total),
            ("vae_recon", loss.recon),
            ("vae_kl", loss.kl),
        ]);
        &self.losses
    }

    /// One decoded action per state, z ~ N(0, I) clipped to ±0.5 drawn from
    /// the acting generator.
    fn act(&mut self, obs: &Matrix<f32>) -> &Matrix<f32> {
        self.vae.decode(obs, &mut self.act_rng)
    }

    fn value(&mut self, _state: &Matrix<f32>, _action: &Matrix<f32>) -> Option<&Matrix<f32>> {
        None
    }

    fn flops_per_iteration(&self) -> f64 {
        let b = self.config.batch_size;
        let (enc, dec) = (self.vae.encoder(), self.vae.decoder());
        enc.forward_flops(b) + enc.backward_flops(b) + dec.forward_flops(b) + dec.backward_flops(b)
    }

    fn checkpoint(&self) -> Checkpoint {
        let mut ckpt = Checkpoint::new();
        save_header(&mut ckpt, self);
        ckpt.insert_params("vae", &self.vae);
        ckpt.insert_adam("vae.adam", &self.vae_opt, &self.vae);
        save_rng(&mut ckpt, "rng", &self.rng);
        save_rng(&mut ckpt, "act_rng", &self.act_rng);
        ckpt
    }

    fn restore(&mut self, ckpt: &Checkpoint) -> Result<(), AgentError> {
        let iterations = check_header(ckpt, self)?;
        let (rng, act_rng) = (load_rng(ckpt, "rng")?, load_rng(ckpt, "act_rng")?);
        ckpt.restore_params("vae", &mut self.vae)?;
        ckpt.restore_adam("vae.adam", &mut self.vae_opt, &self.vae)?;
        (self.rng, self.act_rng, self.iterations) = (rng, act_rng, iterations);
        Ok(())
    }

    fn config(&self) -> serde_json::Value {
        config_json(NAME, self.seed, self.dims, &self.config)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::Transitions;
    use crate::bench::random_transitions;
    use crate::testutil::{self, DIMS};
    use detmath::StandardNormal;
    use rand::{RngExt, SeedableRng};

    fn small() -> VaeBcConfig {
        VaeBcConfig {
            vae_hidden: 32,
            ..VaeBcConfig::default()
        }
    }

    #[test]
    fn sampled_actions_stay_near_a_narrow_batch_distribution() {
        // Actions ≈ N((0.5, −0.3), 0.02²) whatever the state.
        let centre = [0.5f32, -0.3];
        let mut rng = AgentRng::seed_from_u64(9);
        let mut data = Transitions::new(DIMS.state_dim, 2);
        for _ in 0..1000 {
            let s: Vec<f32> = (0..DIMS.state_dim)
                .map(|_| rng.random_range(-1.0f32..1.0))
                .collect();
            let a: Vec<f32> = centre
                .iter()
                .map(|&c| c + 0.02 * rng.sample::<f32, _>(StandardNormal))
                .collect();
            data.push(&s, &a, 0.0, &s, true);
        }
        let obs = Matrix::from_fn(500, DIMS.state_dim, |i, j| {
            ((i * 3 + j) as f32 * 0.77).sin()
        });
        let worst = |agent: &mut VaeBc| {
            let actions = agent.act(&obs);
            (0..500)
                .flat_map(|i| (0..2).map(move |j| (i, j)))
                .map(|(i, j)| (actions.get(i, j) - centre[j]).abs())
                .fold(0.0f32, f32::max)
        };
        let mut agent = VaeBc::new(small(), DIMS, 2).unwrap();
        let before = worst(&mut agent);
        for _ in 0..1500 {
            agent.train(&data);
        }
        let after = worst(&mut agent);
        assert!(
            before > 0.3,
            "the untrained decoder is already near: {before}"
        );
        assert!(
            after < 0.1,
            "a sampled action is {after} from the batch's (untrained {before})"
        );
        assert!(agent.value(&obs, &obs).is_none());
    }

    #[test]
    fn acting_draws_from_its_own_generator() {
        let data = random_transitions(DIMS, 100, 3);
        let obs = Matrix::from_fn(4, DIMS.state_dim, |i, j| (i + j) as f32 * 0.1);
        let (mut a, mut b) = (
            VaeBc::new(small(), DIMS, 4).unwrap(),
            VaeBc::new(small(), DIMS, 4).unwrap(),
        );
        a.act(&obs);
        let la: Vec<u64> = a.train(&data).iter().map(|l| l.1.to_bits()).collect();
        let lb: Vec<u64> = b.train(&data).iter().map(|l| l.1.to_bits()).collect();
        assert_eq!(la, lb, "acting must not move the training generator");
        let first = a.act(&obs).clone();
        assert_ne!(&first, a.act(&obs), "successive acts draw fresh latents");
    }

    #[test]
    fn reproducible_and_resumable() {
        let other = crate::Bc::new(
            crate::BcConfig {
                hidden: vec![8],
                ..Default::default()
            },
            DIMS,
            0,
        )
        .unwrap();
        testutil::check_determinism_and_checkpoints(
            |seed| Box::new(VaeBc::new(small(), DIMS, seed).unwrap()),
            &other,
        );
        let latent3 = VaeBc::new(
            VaeBcConfig {
                latent_dim: 3,
                ..small()
            },
            DIMS,
            0,
        )
        .unwrap();
        let err = VaeBc::new(small(), DIMS, 0)
            .unwrap()
            .restore(&latent3.checkpoint())
            .unwrap_err();
        assert!(matches!(err, AgentError::Mismatch(_)), "{err}");
    }

    #[test]
    fn defaults_are_the_papers() {
        let c = VaeBcConfig::default();
        assert_eq!(
            (c.batch_size, c.vae_lr, c.vae_weight_decay, c.vae_hidden),
            (100, 1e-3, 0.0, 750)
        );
        const HOPPER: Dims = Dims {
            state_dim: 11,
            action_dim: 3,
            max_action: 1.0,
        };
        let vae_bc = VaeBc::new(c, HOPPER, 0).unwrap();
        assert_eq!(vae_bc.vae.latent_dim(), 6, "J = 2 × action_dim");
        assert_eq!(
            vae_bc
                .vae
                .decoder()
                .layers()
                .iter()
                .map(|l| (l.in_features(), l.out_features()))
                .collect::<Vec<_>>(),
            vec![(17, 750), (750, 750), (750, 3)]
        );
    }

    #[test]
    fn invalid_configs_are_rejected() {
        for bad in [
            VaeBcConfig {
                batch_size: 0,
                ..small()
            },
            VaeBcConfig {
                vae_lr: -1.0,
                ..small()
            },
            VaeBcConfig {
                vae_weight_decay: -1e-3,
                ..small()
            },
            VaeBcConfig {
                vae_hidden: 0,
                ..small()
            },
        ] {
            assert!(matches!(
                VaeBc::new(bad, DIMS, 0),
                Err(AgentError::Config { .. })
            ));
        }
    }
}
