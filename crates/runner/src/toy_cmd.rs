//! `batchrl toy`: the tabular experiments, from flags or a spec file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use agents::tabular::{RandomMdpConfig, ToyConfig, ToyReport};
use serde::Deserialize;

use crate::error::CliError;

/// A toy spec as written: the settings and scales overriding them.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ToyFile {
    #[serde(rename = "name")]
    _name: String,
    #[serde(default, rename = "description")]
    _description: String,
    gamma: Option<f64>,
    seed: Option<u64>,
    mdps: Option<usize>,
    states: Option<usize>,
    actions: Option<usize>,
    #[serde(default)]
    scales: BTreeMap<String, ToySettings>,
}

/// What a toy spec sets (every field optional: ToyConfig's defaults).
#[derive(Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct ToySettings {
    gamma: Option<f64>,
    seed: Option<u64>,
    /// Random MDPs of the Theorem 4 check.
    mdps: Option<usize>,
    /// States of each random MDP.
    states: Option<usize>,
    /// Actions of each random MDP.
    actions: Option<usize>,
}

impl ToySettings {
    fn apply(&self, c: &mut ToyConfig) {
        c.gamma = self.gamma.unwrap_or(c.gamma);
        c.seed = self.seed.unwrap_or(c.seed);
        c.n_mdps = self.mdps.unwrap_or(c.n_mdps);
        c.random_mdp = RandomMdpConfig {
            n_states: self.states.unwrap_or(c.random_mdp.n_states),
            n_actions: self.actions.unwrap_or(c.random_mdp.n_actions),
            ..c.random_mdp.clone()
        };
    }
}

fn load(path: &Path, scale: &str) -> Result<ToyConfig, CliError> {
    let text = crate::spec::read_text(path)?;
    let file: ToyFile = toml::from_str(&text).map_err(|e| {
        let at = e
            .span()
            .map_or(String::new(), |s| crate::spec::position(&text, s.start));
        CliError::BadInput(format!("{}{at}: {}", path.display(), e.message().trim()))
    })?;
    let mut config = ToyConfig::default();
    let base = ToySettings {
        gamma: file.gamma,
        seed: file.seed,
        mdps: file.mdps,
        states: file.states,
        actions: file.actions,
    };
    base.apply(&mut config);
    if scale != "paper" {
        let over = file.scales.get(scale).ok_or_else(|| {
            let known: Vec<&str> = std::iter::once("paper")
                .chain(file.scales.keys().map(String::as_str))
                .collect();
            CliError::BadInput(format!(
                "{}: scale '{scale}' is not defined (the spec has: {})",
                path.display(),
                known.join(", ")
            ))
        })?;
        over.apply(&mut config);
    }
    Ok(config)
}

/// Runs the toy report; a spec gives the settings, flags override them.
pub fn run(
    spec: Option<&Path>,
    scale: &str,
    gamma: Option<f64>,
    seed: Option<u64>,
    out: Option<&PathBuf>,
) -> Result<(), CliError> {
    let mut config = match spec {
        Some(path) => load(path, scale)?,
        None => ToyConfig::default(),
    };
    config.gamma = gamma.unwrap_or(config.gamma);
    config.seed = seed.unwrap_or(config.seed);
    let report = ToyReport::run(&config).map_err(|e| CliError::BadInput(format!("toy: {e}")))?;
    let text = report.to_string();
    print!("{text}");
    if let Some(out) = out {
        let io = |e: std::io::Error| CliError::BadInput(format!("{}: {e}", out.display()));
        if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let mut file = batch_gen::Output::create(out)?;
        std::io::Write::write_all(&mut file, text.as_bytes())
            .map_err(|e| CliError::from(file.write_error(e)))?;
        file.commit()?;
    }
    Ok(())
}
