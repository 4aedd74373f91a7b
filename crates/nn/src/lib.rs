//! `nn`: fixed multilayer perceptrons with hand-written forward and backward
//! passes over mini-batches, Adam, the VAE, Polyak target updates and
//! checkpoints. It knows nothing of reinforcement learning.
