//! `agents`: the `Agent` trait and one file per algorithm of the paper: BCQ,
//! DDPG, discretised DQN, BC, VAE-BC, uncertainty ensembles, and the tabular
//! BCQL, batch Q-learning and KBRL. (Issue 4 fills it in.)
//!
//! [`tabular`] holds the tabular part: BCQL (Algorithm 1), plain batch
//! Q-learning and KBRL on finite MDPs, and the report of `batchrl toy`.

pub mod tabular;
