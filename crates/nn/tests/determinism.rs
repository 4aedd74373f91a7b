//! Same seed, same data → bit-identical parameters after 100 training steps
//! of a BCQ-shaped set of networks (VAE, perturbation actor, twin critics
//! with Polyak targets).

use nn::{
    Activation, Adam, AdamConfig, Matrix, Mlp, MlpBuilder, Parameters, Vae, VaeConfig, loss,
    polyak_update,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const S: usize = 5;
const A: usize = 2;

struct Agent {
    vae: Vae<f32>,
    vae_opt: Adam<f32>,
    actor: Mlp<f32>,
    actor_opt: Adam<f32>,
    critic: Mlp<f32>,
    critic_target: Mlp<f32>,
    critic_opt: Adam<f32>,
    grad: Matrix<f32>,
    rng: ChaCha8Rng,
}

impl Agent {
    fn new(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let config = VaeConfig {
            hidden: vec![32, 32],
            ..VaeConfig::paper(S, A, 1.0)
        };
        let vae = Vae::new(&config, &mut rng).unwrap();
        let actor = MlpBuilder::new()
            .input_no_grad(S)
            .input(A)
            .layer(32, Activation::Relu)
            .layer(A, Activation::ScaledTanh(0.05))
            .build(&mut rng)
            .unwrap();
        let critic = MlpBuilder::new()
            .input(S)
            .layer(32, Activation::Relu)
            .input(A)
            .layer(16, Activation::Relu)
            .layer(1, Activation::Identity)
            .build(&mut rng)
            .unwrap();
        Self {
            vae_opt: Adam::new(&vae, AdamConfig::default().weight_decay(1e-3)),
            actor_opt: Adam::new(&actor, AdamConfig::default()),
            critic_opt: Adam::new(&critic, AdamConfig::with_lr(1e-3).weight_decay(1e-2)),
            critic_target: critic.clone(),
            vae,
            actor,
            critic,
            grad: Matrix::zeros(0, 0),
            rng,
        }
    }

    fn step(&mut self, s: &Matrix<f32>, a: &Matrix<f32>, y: &Matrix<f32>) {
        self.vae.train_loss(s, a, &mut self.rng);
        self.vae_opt.step(&mut self.vae);
        let q = self.critic.forward(&[s, a]);
        loss::mse_grad(q, y, &mut self.grad);
        self.critic.backward(&self.grad);
        self.critic_opt.step(&mut self.critic);
        let sampled = self.vae.decode(s, &mut self.rng).clone();
        let xi = self.actor.forward(&[s, &sampled]).clone();
        let q = self.critic.forward(&[s, &xi]);
        let dq = Matrix::from_fn(q.rows(), 1, |_, _| -1.0 / q.rows() as f32);
        let dq_da = self.critic.backward(&dq)[1].clone();
        self.actor.backward(&dq_da);
        self.actor_opt.step(&mut self.actor);
        polyak_update(&mut self.critic_target, &self.critic, 0.005);
    }

    fn params(&self) -> Vec<u32> {
        let mut bits = Vec::new();
        push_bits(&self.vae, &mut bits);
        push_bits(&self.actor, &mut bits);
        push_bits(&self.critic, &mut bits);
        push_bits(&self.critic_target, &mut bits);
        bits
    }
}

fn push_bits(net: &impl Parameters<f32>, bits: &mut Vec<u32>) {
    (0..net.num_tensors()).for_each(|i| bits.extend(net.tensor(i).iter().map(|x| x.to_bits())));
}

fn train(seed: u64) -> Vec<u32> {
    let mut data = ChaCha8Rng::seed_from_u64(1234);
    let s = Matrix::from_fn(64, S, |_, _| data.random_range(-1.0..1.0));
    let a = Matrix::from_fn(64, A, |_, _| data.random_range(-1.0..1.0));
    let y = Matrix::from_fn(64, 1, |_, _| data.random_range(-1.0..1.0));
    let mut agent = Agent::new(seed);
    for _ in 0..100 {
        agent.step(&s, &a, &y);
    }
    agent.params()
}

#[test]
fn same_seed_gives_bit_identical_parameters_after_100_steps() {
    let first = train(7);
    assert_eq!(first, train(7));
    assert_ne!(first, train(8));
}
