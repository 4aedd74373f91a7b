//! `batchrl toy`: the tabular experiments, from flags or a spec file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use agents::tabular::{ToyConfig, ToyReport};
use serde::Deserialize;
use toml::Spanned;

use crate::error::CliError;

/// A toy spec as written: the settings and scales overriding them.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ToyFile {
    #[serde(rename = "name")]
    _name: String,
    #[serde(default, rename = "description")]
    _description: String,
    gamma: Option<Spanned<f64>>,
    seed: Option<Spanned<u64>>,
    mdps: Option<Spanned<usize>>,
    states: Option<Spanned<usize>>,
    actions: Option<Spanned<usize>>,
    #[serde(default)]
    scales: BTreeMap<String, ToySettings>,
}

/// What a toy spec sets (every field optional: ToyConfig's defaults), each
/// with where it is written.
#[derive(Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct ToySettings {
    gamma: Option<Spanned<f64>>,
    seed: Option<Spanned<u64>>,
    /// Random MDPs of the Theorem 4 check.
    mdps: Option<Spanned<usize>>,
    /// States of each random MDP.
    states: Option<Spanned<usize>>,
    /// Actions of each random MDP.
    actions: Option<Spanned<usize>>,
}

/// The most random MDPs, and states × actions of each: the Theorem 4 check
/// holds a few tables of that size per MDP, and runs the MDPs in turn.
const MAX_MDPS: usize = 1_000_000;
const MAX_STATE_ACTIONS: usize = 10_000_000;

/// The settings in force, each with the key and span that set it last.
#[derive(Default)]
struct Resolved {
    gamma: Option<(String, Spanned<f64>)>,
    seed: Option<(String, Spanned<u64>)>,
    mdps: Option<(String, Spanned<usize>)>,
    states: Option<(String, Spanned<usize>)>,
    actions: Option<(String, Spanned<usize>)>,
}

impl Resolved {
    /// `settings` over what is resolved, their keys under `prefix`.
    fn apply(&mut self, settings: &ToySettings, prefix: &str) {
        fn set<T: Clone>(
            slot: &mut Option<(String, Spanned<T>)>,
            v: &Option<Spanned<T>>,
            key: String,
        ) {
            if let Some(v) = v {
                *slot = Some((key, v.clone()));
            }
        }
        let key = |k: &str| format!("{prefix}{k}");
        set(&mut self.gamma, &settings.gamma, key("gamma"));
        set(&mut self.seed, &settings.seed, key("seed"));
        set(&mut self.mdps, &settings.mdps, key("mdps"));
        set(&mut self.states, &settings.states, key("states"));
        set(&mut self.actions, &settings.actions, key("actions"));
    }
}

fn load(path: &Path, scale: &str) -> Result<ToyConfig, CliError> {
    let text = crate::spec::read_text(path)?;
    let at = |span: std::ops::Range<usize>| crate::spec::position(&text, span.start);
    let file: ToyFile = toml::from_str(&text).map_err(|e| {
        let at = e.span().map_or(String::new(), at);
        CliError::BadInput(format!("{}{at}: {}", path.display(), e.message().trim()))
    })?;
    let mut resolved = Resolved::default();
    let base = ToySettings {
        gamma: file.gamma,
        seed: file.seed,
        mdps: file.mdps,
        states: file.states,
        actions: file.actions,
    };
    resolved.apply(&base, "");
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
        resolved.apply(over, &format!("scales.{scale}."));
    }
    let bad = |(key, span): (&String, std::ops::Range<usize>), why: String| {
        CliError::BadInput(format!("{}{}: {key}: {why}", path.display(), at(span)))
    };
    let mut config = ToyConfig::default();
    if let Some((key, v)) = &resolved.gamma {
        if !(0.0..1.0).contains(v.get_ref()) {
            return Err(bad((key, v.span()), "must lie in [0, 1)".into()));
        }
        config.gamma = *v.get_ref();
    }
    if let Some((_, v)) = &resolved.seed {
        config.seed = *v.get_ref();
    }
    if let Some((key, v)) = &resolved.mdps {
        if !(1..=MAX_MDPS).contains(v.get_ref()) {
            return Err(bad((key, v.span()), format!("must lie in [1, {MAX_MDPS}]")));
        }
        config.n_mdps = *v.get_ref();
    }
    for (slot, count) in [
        (&resolved.states, &mut config.random_mdp.n_states),
        (&resolved.actions, &mut config.random_mdp.n_actions),
    ] {
        if let Some((key, v)) = slot {
            if *v.get_ref() == 0 {
                return Err(bad((key, v.span()), "must be at least 1".into()));
            }
            *count = *v.get_ref();
        }
    }
    let m = &config.random_mdp;
    if m.n_states.saturating_mul(m.n_actions) > MAX_STATE_ACTIONS {
        let (key, v) = resolved
            .states
            .as_ref()
            .or(resolved.actions.as_ref())
            .expect("a size beyond the defaults was set");
        return Err(bad(
            (key, v.span()),
            format!(
                "{} states × {} actions is more than {MAX_STATE_ACTIONS} pairs per MDP",
                m.n_states, m.n_actions
            ),
        ));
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
