//! Experiment specs: the TOML format, its validation (every error names the
//! file, the key, and the line and column), scales, and the resolved spec.

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};

use agents::AgentConfig;
use batch_gen::{BATCH_KINDS, BatchKind, BehavioralConfig};
use eval::protocol::EvalConfig;
use serde::Deserialize;
use toml::Spanned;

use crate::error::CliError;

/// The default seeds: the paper's five.
fn default_seeds() -> Spanned<Vec<u64>> {
    Spanned::new(0..0, vec![0, 1, 2, 3, 4])
}

fn default_iterations() -> Spanned<u64> {
    Spanned::new(0..0, 1_000_000)
}

/// A spec file as written.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SpecFile {
    name: Spanned<String>,
    #[serde(default)]
    description: String,
    envs: Vec<Spanned<String>>,
    batches: Vec<Spanned<String>>,
    agents: Vec<AgentEntry>,
    #[serde(default = "default_seeds")]
    seeds: Spanned<Vec<u64>>,
    #[serde(default = "default_iterations")]
    iterations: Spanned<u64>,
    #[serde(default)]
    eval: EvalParams,
    #[serde(default)]
    batch: BatchParams,
    #[serde(default)]
    scales: BTreeMap<String, ScaleFile>,
}

/// One agent of a spec: a label (shown in figures), its algorithm (the label
/// itself when that is an algorithm's name) and overrides of its settings.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AgentEntry {
    name: Spanned<String>,
    #[serde(default)]
    algo: Option<Spanned<String>>,
    #[serde(default)]
    config: Option<Spanned<toml::Table>>,
}

/// What a scale may override.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ScaleFile {
    #[serde(default)]
    description: Option<String>,
    #[serde(default)]
    envs: Option<Vec<Spanned<String>>>,
    #[serde(default)]
    batches: Option<Vec<Spanned<String>>>,
    #[serde(default)]
    seeds: Option<Spanned<Vec<u64>>>,
    #[serde(default)]
    iterations: Option<Spanned<u64>>,
    /// A subset of the spec's agents, by label.
    #[serde(default)]
    agents: Option<Vec<Spanned<String>>>,
    #[serde(default)]
    eval: EvalParams,
    #[serde(default)]
    batch: BatchParams,
}

/// Overrides of the evaluation protocol (EvalConfig's fields).
#[derive(Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct EvalParams {
    every: Option<Spanned<u64>>,
    episodes: Option<Spanned<usize>>,
    value_every: Option<Spanned<u64>>,
    value_samples: Option<Spanned<usize>>,
    mc_samples: Option<Spanned<usize>>,
    gamma: Option<Spanned<f64>>,
    loss_every: Option<Spanned<u64>>,
}

/// Overrides of the batch parameters.
#[derive(Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct BatchParams {
    /// Every behavioural training (final, concurrent, and the experts').
    #[serde(default)]
    behavioral: BehavioralParams,
    #[serde(default, rename = "final")]
    final_: NoiseParams,
    #[serde(default)]
    expert: ExpertParams,
    #[serde(default)]
    imitation: CollectParams,
    #[serde(default)]
    imperfect: ImperfectParams,
    #[serde(default)]
    random: CollectParams,
}

#[derive(Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct BehavioralParams {
    steps: Option<Spanned<u64>>,
    start_steps: Option<Spanned<u64>>,
    exploration_noise: Option<Spanned<f64>>,
    eval_every: Option<Spanned<u64>>,
    eval_episodes: Option<Spanned<usize>>,
}

#[derive(Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct NoiseParams {
    exploration_noise: Option<Spanned<f64>>,
}

#[derive(Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct ExpertParams {
    candidates: Option<Spanned<u64>>,
    experts: Option<Spanned<u64>>,
}

#[derive(Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct CollectParams {
    transitions: Option<Spanned<u64>>,
}

#[derive(Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct ImperfectParams {
    transitions: Option<Spanned<u64>>,
    random_prob: Option<Spanned<f64>>,
    noise: Option<Spanned<f64>>,
}

/// An agent of a resolved spec.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentSpec {
    /// The label (figures, result paths).
    pub label: String,
    /// The algorithm and its full configuration.
    pub config: AgentConfig,
}

/// A spec resolved at one scale: everything a sweep needs.
#[derive(Clone, Debug)]
pub struct Spec {
    /// The spec file.
    pub path: PathBuf,
    /// Its name (results go to `results/<name>/<scale>`).
    pub name: String,
    /// What it is.
    pub description: String,
    /// The scale resolved.
    pub scale: String,
    /// Tasks.
    pub envs: Vec<String>,
    /// Batch types with their settings at this scale.
    pub batches: Vec<BatchKind>,
    /// Agents.
    pub agents: Vec<AgentSpec>,
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Training iterations per run (concurrent runs follow their schedule).
    pub iterations: u64,
    /// The evaluation protocol.
    pub eval: EvalConfig,
}

fn read(path: &Path) -> Result<(String, SpecFile), CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::BadInput(format!("{}: {e}", path.display())))?;
    let file: SpecFile = toml::from_str(&text).map_err(|e| {
        let at = e
            .span()
            .map(|s| position(&text, s.start))
            .unwrap_or_default();
        // The key path (e.g. `iterations`, `eval.every`) is only shown by the
        // error's Display, and only when it has no input to quote.
        let mut bare = e.clone();
        bare.set_input(None);
        let key = bare
            .to_string()
            .lines()
            .find_map(|l| {
                l.strip_prefix("in `")?
                    .strip_suffix('`')
                    .map(|k| format!("{k}: "))
            })
            .or_else(|| {
                // A syntax error (e.g. `duplicate key`): quote the text it points at.
                let quoted = text.get(e.span()?)?.trim();
                (!quoted.is_empty() && !quoted.contains('\n') && quoted.len() <= 40)
                    .then(|| format!("`{quoted}`: "))
            })
            .unwrap_or_default();
        CliError::BadInput(format!(
            "{}{at}: {key}{}",
            path.display(),
            e.message().trim()
        ))
    })?;
    Ok((text, file))
}

/// `:line:column` of a byte offset (1-based), or nothing for an unknown span.
pub(crate) fn position(text: &str, offset: usize) -> String {
    if offset == 0 && text.is_empty() {
        return String::new();
    }
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    format!(":{line}:{column}")
}

/// Parsing context: the file's text, to place errors.
struct Ctx<'a> {
    path: &'a Path,
    text: &'a str,
}

impl Ctx<'_> {
    fn err(&self, span: Range<usize>, key: &str, message: impl std::fmt::Display) -> CliError {
        let at = if span.is_empty() && span.start == 0 {
            String::new()
        } else {
            position(self.text, span.start)
        };
        CliError::BadInput(format!("{}{at}: {key}: {message}", self.path.display()))
    }
}

/// Reads `path` and resolves it at `scale`.
///
/// # Errors
/// [`CliError::BadInput`] naming the file, key, line and column of the first problem.
pub fn load(path: &Path, scale: &str) -> Result<Spec, CliError> {
    let (text, file) = read(path)?;
    let ctx = Ctx { path, text: &text };
    let overrides = match scale {
        "paper" => None,
        other => Some(file.scales.get(other).ok_or_else(|| {
            let known: Vec<&str> = std::iter::once("paper")
                .chain(file.scales.keys().map(String::as_str))
                .collect();
            CliError::BadInput(format!(
                "{}: scale '{other}' is not defined (the spec has: {})",
                path.display(),
                known.join(", ")
            ))
        })?),
    };

    let name = file.name.get_ref().clone();
    if name.is_empty()
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(ctx.err(
            file.name.span(),
            "name",
            "must be a non-empty name of letters, digits, '-' and '_'",
        ));
    }
    let envs = overrides
        .and_then(|o| o.envs.clone())
        .unwrap_or_else(|| file.envs.clone());
    for env in &envs {
        if !mjenv::TASK_NAMES.contains(&env.get_ref().as_str()) {
            return Err(ctx.err(
                env.span(),
                "envs",
                format!(
                    "unknown env '{}' (known: {})",
                    env.get_ref(),
                    mjenv::TASK_NAMES.join(", ")
                ),
            ));
        }
    }
    if envs.is_empty() {
        return Err(ctx.err(0..0, "envs", "lists no env"));
    }
    let batch_names = overrides
        .and_then(|o| o.batches.clone())
        .unwrap_or_else(|| file.batches.clone());
    if batch_names.is_empty() {
        return Err(ctx.err(0..0, "batches", "lists no batch type"));
    }
    let seeds = overrides
        .and_then(|o| o.seeds.clone())
        .unwrap_or_else(|| file.seeds.clone());
    if seeds.get_ref().is_empty() {
        return Err(ctx.err(seeds.span(), "seeds", "lists no seed"));
    }
    let iterations = overrides
        .and_then(|o| o.iterations.clone())
        .unwrap_or_else(|| file.iterations.clone());
    if *iterations.get_ref() == 0 {
        return Err(ctx.err(iterations.span(), "iterations", "must be at least 1"));
    }

    let eval = resolve_eval(&ctx, &file.eval, overrides.map(|o| &o.eval))?;
    let params = [Some(&file.batch), overrides.map(|o| &o.batch)];
    let mut batches = Vec::new();
    for b in &batch_names {
        let kind = BatchKind::paper(b.get_ref()).ok_or_else(|| {
            ctx.err(
                b.span(),
                "batches",
                format!(
                    "unknown batch type '{}' (known: {})",
                    b.get_ref(),
                    BATCH_KINDS.join(", ")
                ),
            )
        })?;
        batches.push(resolve_batch(&ctx, kind, &params)?);
    }
    let max_seed = *seeds.get_ref().iter().max().expect("seeds are not empty");
    for kind in &batches {
        if let BatchKind::Imitation { expert, .. } | BatchKind::Imperfect { expert, .. } = kind
            && max_seed >= expert.experts
        {
            return Err(ctx.err(
                seeds.span(),
                "seeds",
                format!(
                    "seed {max_seed} needs expert {max_seed}, but batch.expert.experts is {}",
                    expert.experts
                ),
            ));
        }
    }

    let mut agents = Vec::new();
    for entry in &file.agents {
        let label = entry.name.get_ref().clone();
        if label.is_empty() {
            return Err(ctx.err(entry.name.span(), "agents.name", "is empty"));
        }
        if agents.iter().any(|a: &AgentSpec| a.label == label) {
            return Err(ctx.err(
                entry.name.span(),
                "agents.name",
                format!("'{label}' appears twice"),
            ));
        }
        let (algo, algo_span) = match &entry.algo {
            Some(a) => (a.get_ref().clone(), a.span()),
            None => (label.clone(), entry.name.span()),
        };
        if !agents::AGENT_NAMES.contains(&algo.as_str()) {
            return Err(ctx.err(
                algo_span,
                "agents.algo",
                format!(
                    "unknown agent '{algo}' (known: {}; a label that is not one needs `algo`)",
                    agents::AGENT_NAMES.join(", ")
                ),
            ));
        }
        let (settings, span) = match &entry.config {
            Some(c) => (c.get_ref().clone(), c.span()),
            None => (toml::Table::new(), entry.name.span()),
        };
        let json = serde_json::to_value(&settings)
            .map_err(|e| ctx.err(span.clone(), "agents.config", e))?;
        let config = AgentConfig::parse(&algo, json)
            .map_err(|e| ctx.err(span, &format!("agents.config ({label})"), e))?;
        agents.push(AgentSpec { label, config });
    }
    if agents.is_empty() {
        return Err(ctx.err(0..0, "agents", "lists no agent"));
    }
    if let Some(subset) = overrides.and_then(|o| o.agents.as_ref()) {
        for wanted in subset {
            if !agents.iter().any(|a| &a.label == wanted.get_ref()) {
                let labels: Vec<&str> = agents.iter().map(|a| a.label.as_str()).collect();
                return Err(ctx.err(
                    wanted.span(),
                    "agents",
                    format!(
                        "unknown agent label '{}' (the spec's agents: {})",
                        wanted.get_ref(),
                        labels.join(", ")
                    ),
                ));
            }
        }
        if subset.is_empty() {
            return Err(ctx.err(0..0, "agents", "lists no agent"));
        }
        agents.retain(|a| subset.iter().any(|w| w.get_ref() == &a.label));
    }

    Ok(Spec {
        path: path.to_path_buf(),
        name,
        description: overrides
            .and_then(|o| o.description.clone())
            .unwrap_or(file.description),
        scale: scale.to_string(),
        envs: envs.into_iter().map(Spanned::into_inner).collect(),
        batches,
        agents,
        seeds: seeds.into_inner(),
        iterations: iterations.into_inner(),
        eval,
    })
}

/// The later of two overrides (the scale's over the file's).
fn pick<T: Clone>(
    base: &Option<Spanned<T>>,
    over: Option<&Option<Spanned<T>>>,
) -> Option<Spanned<T>> {
    over.and_then(|o| o.clone()).or_else(|| base.clone())
}

fn resolve_eval(
    ctx: &Ctx<'_>,
    base: &EvalParams,
    over: Option<&EvalParams>,
) -> Result<EvalConfig, CliError> {
    let mut e = EvalConfig::default();
    let mut spans: BTreeMap<&str, Range<usize>> = BTreeMap::new();
    macro_rules! set {
        ($field:ident) => {
            if let Some(v) = pick(&base.$field, over.map(|o| &o.$field)) {
                spans.insert(stringify!($field), v.span());
                e.$field = v.into_inner();
            }
        };
    }
    set!(every);
    set!(episodes);
    set!(value_every);
    set!(value_samples);
    set!(mc_samples);
    set!(gamma);
    set!(loss_every);
    e.check().map_err(|(key, reason)| {
        ctx.err(
            spans.get(key).cloned().unwrap_or(0..0),
            &format!("eval.{key}"),
            reason,
        )
    })?;
    Ok(e)
}

fn resolve_behavioral(
    b: &mut BehavioralConfig,
    params: &[Option<&BatchParams>; 2],
    final_noise: bool,
) {
    for p in params.iter().flatten() {
        let bp = &p.behavioral;
        if let Some(v) = &bp.steps {
            b.steps = *v.get_ref();
        }
        if let Some(v) = &bp.start_steps {
            b.start_steps = Some(*v.get_ref());
        }
        if let Some(v) = &bp.exploration_noise {
            b.exploration_noise = *v.get_ref();
        }
        if let Some(v) = &bp.eval_every {
            b.eval_every = *v.get_ref();
        }
        if let Some(v) = &bp.eval_episodes {
            b.eval_episodes = *v.get_ref();
        }
        if final_noise && let Some(v) = &p.final_.exploration_noise {
            b.exploration_noise = *v.get_ref();
        }
    }
    if final_noise
        && params
            .iter()
            .flatten()
            .all(|p| p.final_.exploration_noise.is_none())
    {
        // The final buffer's noise stays 0.5 unless [batch.final] says otherwise.
        b.exploration_noise = 0.5;
    }
}

fn resolve_batch(
    ctx: &Ctx<'_>,
    mut kind: BatchKind,
    params: &[Option<&BatchParams>; 2],
) -> Result<BatchKind, CliError> {
    // The spans of the values used, by the key a validation message starts with.
    let mut spans: Vec<(&str, Range<usize>)> = Vec::new();
    let mut last_u64 = |key: &'static str, f: &dyn Fn(&BatchParams) -> Option<Spanned<u64>>| {
        let v = params.iter().flatten().filter_map(|p| f(p)).last();
        if let Some(v) = &v {
            spans.push((key, v.span()));
        }
        v.map(Spanned::into_inner)
    };
    let is_imitation = matches!(kind, BatchKind::Imitation { .. });
    match &mut kind {
        BatchKind::Final { behavioral } => resolve_behavioral(behavioral, params, true),
        BatchKind::Concurrent { behavioral } => resolve_behavioral(behavioral, params, false),
        BatchKind::Imitation {
            expert,
            transitions,
        }
        | BatchKind::Imperfect {
            expert,
            transitions,
            ..
        } => {
            resolve_behavioral(&mut expert.behavioral, params, false);
            if let Some(v) = last_u64("expert.candidates", &|p| p.expert.candidates.clone()) {
                expert.candidates = v;
            }
            if let Some(v) = last_u64("expert.experts", &|p| p.expert.experts.clone()) {
                expert.experts = v;
            }
            let t = if is_imitation {
                last_u64("transitions", &|p| p.imitation.transitions.clone())
            } else {
                last_u64("transitions", &|p| p.imperfect.transitions.clone())
            };
            if let Some(v) = t {
                *transitions = v;
            }
        }
        BatchKind::Random { transitions } => {
            if let Some(v) = last_u64("transitions", &|p| p.random.transitions.clone()) {
                *transitions = v;
            }
        }
    }
    for p in params.iter().flatten() {
        let b = &p.behavioral;
        for (key, span) in [
            ("behavioral.steps", b.steps.as_ref().map(Spanned::span)),
            (
                "behavioral.eval_every",
                b.eval_every.as_ref().map(Spanned::span),
            ),
            (
                "behavioral.eval_episodes",
                b.eval_episodes.as_ref().map(Spanned::span),
            ),
            (
                "behavioral.exploration_noise",
                b.exploration_noise.as_ref().map(Spanned::span),
            ),
        ] {
            if let Some(span) = span {
                spans.push((key, span));
            }
        }
    }
    if let BatchKind::Imperfect {
        random_prob, noise, ..
    } = &mut kind
    {
        for p in params.iter().flatten() {
            if let Some(v) = &p.imperfect.random_prob {
                *random_prob = *v.get_ref();
                spans.push(("random_prob", v.span()));
            }
            if let Some(v) = &p.imperfect.noise {
                *noise = *v.get_ref();
                spans.push(("noise", v.span()));
            }
        }
    }
    let cell = batch_gen::BatchCell {
        env: "Pendulum-v0".into(),
        seed: 0,
        kind: kind.clone(),
    };
    cell.validate().map_err(|e| {
        let message = e.to_string();
        let span = spans
            .iter()
            .rev()
            .find(|(key, _)| message.starts_with(key))
            .map_or(0..0, |(_, s)| s.clone());
        ctx.err(span, &format!("batch.{}", kind.name()), message)
    })?;
    Ok(kind)
}
