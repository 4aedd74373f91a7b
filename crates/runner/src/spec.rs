//! Experiment specs: the TOML format, its validation (every error names the
//! file, the key, and the line and column), scales, and the resolved spec.

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};

use agents::AgentConfig;
use batch_gen::{BATCH_KINDS, BatchKind, BehavioralConfig, DatasetCell, DatasetSource};
use eval::protocol::{EvalConfig, PairSource};
use serde::{Deserialize, Deserializer};
use toml::Spanned;

use crate::error::CliError;

/// The default seeds: the paper's five.
fn default_seeds() -> Spanned<Vec<u64>> {
    Spanned::new(0..0, vec![0, 1, 2, 3, 4])
}

fn default_iterations() -> Spanned<u64> {
    Spanned::new(0..0, 1_000_000)
}

/// No envs: a spec whose batches are all datasets needs none.
fn no_envs() -> Spanned<Vec<Spanned<String>>> {
    Spanned::new(0..0, Vec::new())
}

/// One entry of `batches`: a batch type's name, or a dataset to import,
/// `{ dataset = "DIR", env = "...", name = "..." }`.
#[derive(Clone)]
enum BatchEntry {
    Type(String),
    Dataset(DatasetEntry),
}

/// A dataset entry of `batches`.
#[derive(Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct DatasetEntry {
    /// The Minari dataset directory or D4RL file, relative to the spec
    /// file's directory.
    dataset: String,
    /// The task (default: a Minari dataset's `env_spec` id; a D4RL file
    /// needs it).
    #[serde(default)]
    env: Option<String>,
    /// The batch's label in result paths and figures (default: the
    /// directory's name, or the file's stem).
    #[serde(default)]
    name: Option<String>,
}

impl<'de> Deserialize<'de> for BatchEntry {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Entry;
        impl<'de> serde::de::Visitor<'de> for Entry {
            type Value = BatchEntry;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a batch type's name or a table { dataset = \"DIR\" }")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<BatchEntry, E> {
                Ok(BatchEntry::Type(v.to_string()))
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                map: A,
            ) -> Result<BatchEntry, A::Error> {
                DatasetEntry::deserialize(serde::de::value::MapAccessDeserializer::new(map))
                    .map(BatchEntry::Dataset)
            }
        }
        d.deserialize_any(Entry)
    }
}

/// A spec file as written.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SpecFile {
    name: Spanned<String>,
    #[serde(default)]
    description: String,
    #[serde(default = "no_envs")]
    envs: Spanned<Vec<Spanned<String>>>,
    batches: Spanned<Vec<Spanned<BatchEntry>>>,
    agents: Spanned<Vec<AgentEntry>>,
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
    envs: Option<Spanned<Vec<Spanned<String>>>>,
    #[serde(default)]
    batches: Option<Spanned<Vec<Spanned<BatchEntry>>>>,
    #[serde(default)]
    seeds: Option<Spanned<Vec<u64>>>,
    #[serde(default)]
    iterations: Option<Spanned<u64>>,
    /// A subset of the spec's agents, by label.
    #[serde(default)]
    agents: Option<Spanned<Vec<Spanned<String>>>>,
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
    pairs: Option<Spanned<PairSource>>,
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
    /// Batch types with their settings at this scale (each on every env).
    pub batches: Vec<BatchKind>,
    /// Datasets imported as batches (each on its own env).
    pub datasets: Vec<DatasetSpec>,
    /// Agents.
    pub agents: Vec<AgentSpec>,
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Training iterations per run (concurrent runs follow their schedule).
    pub iterations: u64,
    /// The evaluation protocol.
    pub eval: EvalConfig,
}

/// A dataset batch of a resolved spec.
#[derive(Clone, Debug)]
pub struct DatasetSpec {
    /// Its label (result paths, figures).
    pub label: String,
    /// The dataset, its metadata read.
    pub source: DatasetSource,
    /// The batch it becomes (its env and content hash).
    pub cell: DatasetCell,
}

/// The largest spec read: specs are a few kilobytes, and a path such as
/// `/dev/zero` must not be read forever.
pub const MAX_SPEC_BYTES: u64 = 1 << 20;

/// A spec's text: a regular file of at most [`MAX_SPEC_BYTES`], in UTF-8.
pub(crate) fn read_text(path: &Path) -> Result<String, CliError> {
    use std::io::Read;
    let bad = |what: String| CliError::BadInput(format!("{}: {what}", path.display()));
    let meta = std::fs::metadata(path).map_err(|e| bad(e.to_string()))?;
    if !meta.is_file() {
        return Err(bad("not a regular file (a spec is a TOML file)".into()));
    }
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(MAX_SPEC_BYTES + 1).read_to_end(&mut bytes))
        .map_err(|e| bad(e.to_string()))?;
    if bytes.len() as u64 > MAX_SPEC_BYTES {
        return Err(bad(format!(
            "larger than {} KiB; a spec is a short TOML file",
            MAX_SPEC_BYTES >> 10
        )));
    }
    String::from_utf8(bytes).map_err(|e| {
        bad(format!(
            "not UTF-8 text (invalid byte at offset {})",
            e.utf8_error().valid_up_to()
        ))
    })
}

fn read(path: &Path) -> Result<(String, SpecFile), CliError> {
    let text = read_text(path)?;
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
        let message = e.message().trim();
        // toml reads an integer beyond i64 as i128 and says so in its terms.
        let message = if message.contains("as i128") {
            format!(
                "{message}: the number is beyond TOML's integer range (at most {})",
                i64::MAX
            )
        } else {
            message.to_string()
        };
        CliError::BadInput(format!("{}{at}: {key}{message}", path.display()))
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

    // NaN and infinities are caught here, with their key: TOML has them
    // (`nan`, `inf`), JSON, which configs go through, has not, and a range
    // check compares false with NaN.
    if let Ok(mut all) = toml::from_str::<toml::Table>(&text) {
        all.remove("agents");
        if let Some(key) = non_finite(&toml::Value::Table(all)) {
            let leaf = key.rsplit('.').next().unwrap_or(&key);
            let at = text
                .lines()
                .scan(0, |offset, line| {
                    let start = *offset;
                    *offset += line.len() + 1;
                    Some((start, line))
                })
                .find(|(_, line)| {
                    line.contains(leaf) && (line.contains("nan") || line.contains("inf"))
                })
                .map_or(0, |(start, _)| start);
            return Err(ctx.err(at..at + 1, &key, "not a finite number"));
        }
    }
    let name = file.name.get_ref().clone();
    if !is_name(&name) {
        return Err(ctx.err(
            file.name.span(),
            "name",
            "must be a non-empty name of letters, digits, '-' and '_'",
        ));
    }
    for name in file.scales.keys() {
        if !is_name(name) {
            let at = text
                .find(&format!("\"{name}\""))
                .map(|i| i + 1)
                .or_else(|| text.find(&format!("scales.{name}")))
                .unwrap_or(0);
            return Err(ctx.err(
                at..at + 1,
                &format!("scales.{name}"),
                "a scale's name must be letters, digits, '-' and '_' (it names a results dir)",
            ));
        }
    }
    let envs_spanned = overrides
        .and_then(|o| o.envs.clone())
        .unwrap_or_else(|| file.envs.clone());
    let envs_span = envs_spanned.span();
    let envs = envs_spanned.into_inner();
    no_duplicates(&ctx, "envs", &envs)?;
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
    let batch_entries = overrides
        .and_then(|o| o.batches.clone())
        .unwrap_or_else(|| file.batches.clone());
    if batch_entries.get_ref().is_empty() {
        return Err(ctx.err(batch_entries.span(), "batches", "lists no batch type"));
    }
    let mut batch_names = Vec::new();
    let mut datasets = Vec::new();
    for entry in batch_entries.into_inner() {
        let span = entry.span();
        match entry.into_inner() {
            BatchEntry::Type(name) => batch_names.push(Spanned::new(span, name)),
            BatchEntry::Dataset(d) => datasets.push(resolve_dataset(&ctx, span, d)?),
        }
    }
    no_duplicates(&ctx, "batches", &batch_names)?;
    if envs.is_empty() && !batch_names.is_empty() {
        return Err(ctx.err(envs_span, "envs", "lists no env"));
    }
    let seeds = overrides
        .and_then(|o| o.seeds.clone())
        .unwrap_or_else(|| file.seeds.clone());
    if seeds.get_ref().is_empty() {
        return Err(ctx.err(seeds.span(), "seeds", "lists no seed"));
    }
    if let Some(twice) = first_repeat(seeds.get_ref()) {
        return Err(ctx.err(seeds.span(), "seeds", format!("seed {twice} appears twice")));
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
    let tasks = agent_tasks(&envs, &datasets)?;
    if file.agents.get_ref().is_empty() {
        return Err(ctx.err(file.agents.span(), "agents", "lists no agent"));
    }
    for entry in file.agents.get_ref() {
        let label = entry.name.get_ref().clone();
        check_label(&ctx, &entry.name)?;
        if agents.iter().any(|a: &AgentSpec| a.label == label) {
            return Err(ctx.err(
                entry.name.span(),
                "agents.name",
                format!("'{label}' appears twice"),
            ));
        }
        if let Some(other) = agents
            .iter()
            .find(|a: &&AgentSpec| crate::cells::slug(&a.label) == crate::cells::slug(&label))
        {
            return Err(ctx.err(
                entry.name.span(),
                "agents.name",
                format!(
                    "'{label}' and '{}' would share the results dir '{}' (labels name \
                     files: characters other than letters, digits, '-', '_', '.' and '=' \
                     become '_'); rename one",
                    other.label,
                    crate::cells::slug(&label)
                ),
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
        if let Some(key) = non_finite(&toml::Value::Table(settings.clone())) {
            return Err(ctx.err(
                span,
                &format!("agents.config ({label}).{key}"),
                "not a finite number",
            ));
        }
        let json = serde_json::to_value(&settings)
            .map_err(|e| ctx.err(span.clone(), "agents.config", e))?;
        let config = AgentConfig::parse(&algo, json)
            .map_err(|e| ctx.err(span.clone(), &format!("agents.config ({label})"), e))?;
        check_agent_memory(&ctx, span, &label, &config, &tasks)?;
        agents.push(AgentSpec { label, config });
    }
    if let Some(subset) = overrides.and_then(|o| o.agents.as_ref()) {
        if subset.get_ref().is_empty() {
            return Err(ctx.err(subset.span(), "agents", "lists no agent"));
        }
        let subset = subset.get_ref();
        no_duplicates(&ctx, "agents", subset)?;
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
        agents.retain(|a| subset.iter().any(|w| w.get_ref() == &a.label));
    }

    for (i, (span, d)) in datasets.iter().enumerate() {
        let clash = BATCH_KINDS.contains(&d.label.as_str())
            || datasets[..i].iter().any(|(_, o)| o.label == d.label);
        if clash {
            return Err(ctx.err(
                span.clone(),
                "batches.name",
                format!(
                    "'{}' names another batch too; give this dataset a `name` of its own",
                    d.label
                ),
            ));
        }
    }
    let env_names: Vec<String> = envs.iter().map(|e| e.get_ref().clone()).collect();
    check_memory(&ctx, &env_names, &batches)?;

    Ok(Spec {
        path: path.to_path_buf(),
        name,
        description: overrides
            .and_then(|o| o.description.clone())
            .unwrap_or(file.description),
        scale: scale.to_string(),
        envs: envs.into_iter().map(Spanned::into_inner).collect(),
        batches,
        datasets: datasets.into_iter().map(|(_, d)| d).collect(),
        agents,
        seeds: seeds.into_inner(),
        iterations: iterations.into_inner(),
        eval,
    })
}

/// A dataset entry resolved: its directory (relative to the spec file's),
/// metadata, env and label.
fn resolve_dataset(
    ctx: &Ctx<'_>,
    span: Range<usize>,
    entry: DatasetEntry,
) -> Result<(Range<usize>, DatasetSpec), CliError> {
    let dir = ctx
        .path
        .parent()
        .map_or_else(|| PathBuf::from(&entry.dataset), |p| p.join(&entry.dataset));
    let source =
        DatasetSource::open(&dir).map_err(|e| ctx.err(span.clone(), "batches.dataset", e))?;
    if let Some(env) = &entry.env
        && !mjenv::TASK_NAMES.contains(&env.as_str())
    {
        return Err(ctx.err(
            span,
            "batches.env",
            format!(
                "unknown env '{env}' (known: {})",
                mjenv::TASK_NAMES.join(", ")
            ),
        ));
    }
    let cell = source
        .cell(entry.env.as_deref())
        .map_err(|e| ctx.err(span.clone(), "batches.dataset", e))?;
    let label = match entry.name {
        Some(name) => name,
        // A directory's name, or a file's without its extension.
        None if dir.is_file() => dir
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        None => std::path::Path::new(&entry.dataset)
            .components()
            .next_back()
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .unwrap_or_default(),
    };
    let ok = (1..=64).contains(&label.len())
        && label
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
        && !label.chars().all(|c| c == '.');
    if !ok {
        return Err(ctx.err(
            span,
            "batches.name",
            format!(
                "'{label}': a dataset batch's label names a results dir: 1 to 64 letters, \
                 digits, '-', '_' and '.' (set `name`)"
            ),
        ));
    }
    Ok((
        span,
        DatasetSpec {
            label,
            source,
            cell,
        },
    ))
}

/// A spec's or scale's name, which names a results dir: 1 to 64 letters,
/// digits, `-` and `_`.
fn is_name(name: &str) -> bool {
    (1..=64).contains(&name.len())
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

/// The longest agent label: it names a directory and, within a cell's
/// marker name, a file, which most file systems cap at 255 bytes.
pub const MAX_LABEL_CHARS: usize = 100;

/// An agent label: not empty, at most [`MAX_LABEL_CHARS`], and naming a
/// directory under the results dir (not `.` or `..`).
fn check_label(ctx: &Ctx<'_>, name: &Spanned<String>) -> Result<(), CliError> {
    let label = name.get_ref();
    let problem = if label.is_empty() {
        Some("is empty".to_string())
    } else if label.chars().count() > MAX_LABEL_CHARS {
        Some(format!(
            "is {} characters long; a label names files, so at most {MAX_LABEL_CHARS}",
            label.chars().count()
        ))
    } else if crate::cells::slug(label).chars().all(|c| c == '.') {
        Some(format!("'{label}' would name no directory of its own"))
    } else {
        None
    };
    match problem {
        Some(p) => Err(ctx.err(name.span(), "agents.name", p)),
        None => Ok(()),
    }
}

/// The first value of a list that appears again.
fn first_repeat<T: PartialEq>(values: &[T]) -> Option<&T> {
    values
        .iter()
        .enumerate()
        .find(|(i, v)| values[..*i].contains(v))
        .map(|(_, v)| v)
}

/// A list of names may not name one twice.
fn no_duplicates(ctx: &Ctx<'_>, key: &str, names: &[Spanned<String>]) -> Result<(), CliError> {
    let plain: Vec<&String> = names.iter().map(Spanned::get_ref).collect();
    match names
        .iter()
        .enumerate()
        .find(|(i, n)| plain[..*i].contains(&n.get_ref()))
    {
        Some((_, twice)) => Err(ctx.err(
            twice.span(),
            key,
            format!("'{}' appears twice", twice.get_ref()),
        )),
        None => Ok(()),
    }
}

/// The dotted key of the first NaN or infinity in a TOML value (TOML writes
/// them `nan` and `inf`; JSON, which configs go through, has neither).
fn non_finite(value: &toml::Value) -> Option<String> {
    match value {
        toml::Value::Float(f) if !f.is_finite() => Some(String::new()),
        toml::Value::Table(t) => t.iter().find_map(|(k, v)| {
            non_finite(v).map(|rest| {
                if rest.is_empty() {
                    k.clone()
                } else {
                    format!("{k}.{rest}")
                }
            })
        }),
        toml::Value::Array(a) => a.iter().enumerate().find_map(|(i, v)| {
            non_finite(v).map(|rest| {
                if rest.is_empty() {
                    format!("[{i}]")
                } else {
                    format!("[{i}].{rest}")
                }
            })
        }),
        _ => None,
    }
}

/// The byte offset of the first line setting `key` (`key =` or `key=`), or 0.
fn locate(text: &str, key: &str) -> usize {
    let mut offset = 0;
    for line in text.lines() {
        for (i, _) in line.match_indices(key) {
            let whole = line[..i]
                .chars()
                .next_back()
                .is_none_or(|c| !(c.is_alphanumeric() || c == '_'));
            if whole && line[i + key.len()..].trim_start().starts_with('=') {
                return offset + i;
            }
        }
        offset += line.len() + 1;
    }
    0
}

/// The most transitions a batch or behavioural run may have: indices and
/// episode counters are 32-bit in the file format.
pub const MAX_TRANSITIONS: u64 = u32::MAX as u64;

/// Bytes one transition of a `obs`-by-`act` task takes in memory: obs,
/// next_obs, action and reward in f32, a done flag, an episode and a step index.
fn transition_bytes(obs: usize, act: usize) -> u64 {
    (4 * (2 * obs + act + 1) + 1 + 8) as u64
}

/// A readable size.
fn bytes_text(bytes: f64) -> String {
    let units = ["B", "KiB", "MiB", "GiB", "TiB", "PiB"];
    let mut value = bytes;
    let mut unit = 0;
    while value >= 1024.0 && unit + 1 < units.len() {
        value /= 1024.0;
        unit += 1;
    }
    format!("{value:.1} {}", units[unit])
}

/// This machine's memory (MemTotal), if known.
fn machine_memory() -> Option<u64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let kib: u64 = info
        .lines()
        .find_map(|l| l.strip_prefix("MemTotal:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kib * 1024)
}

/// The tasks the spec's agents train on (its envs and its datasets'), with
/// their dimensions, and this machine's memory: what
/// [`check_agent_memory`] measures each agent against.
struct AgentTasks {
    dims: Vec<(String, agents::Dims)>,
    memory: Option<u64>,
}

fn agent_tasks(
    envs: &[Spanned<String>],
    datasets: &[(Range<usize>, DatasetSpec)],
) -> Result<AgentTasks, CliError> {
    let names = envs.iter().map(|e| e.get_ref().as_str());
    let names = names.chain(datasets.iter().map(|(_, d)| d.cell.env.as_str()));
    let mut dims = Vec::new();
    for env in names {
        let spec = mjenv::make(env)?.spec().clone();
        let d = agents::Dims {
            state_dim: spec.obs_dim,
            action_dim: spec.act_dim,
            max_action: spec.max_action(),
        };
        dims.push((env.to_string(), d));
    }
    Ok(AgentTasks {
        dims,
        memory: machine_memory(),
    })
}

/// An agent whose networks and sampled products would not fit in this
/// machine's memory on one of the spec's tasks is refused at plan time,
/// with the size it would need, rather than aborting its runs.
fn check_agent_memory(
    ctx: &Ctx<'_>,
    span: Range<usize>,
    label: &str,
    config: &AgentConfig,
    tasks: &AgentTasks,
) -> Result<(), CliError> {
    let Some(have) = tasks.memory else {
        return Ok(());
    };
    for (env, dims) in &tasks.dims {
        let need = config.memory_estimate(*dims);
        if need > have as f64 {
            return Err(ctx.err(
                span,
                &format!("agents.config ({label})"),
                format!(
                    "{} on {env} needs about {} of memory for its networks and \
                     sampled actions; this machine has {}",
                    config.algo(),
                    bytes_text(need),
                    bytes_text(have as f64)
                ),
            ));
        }
    }
    Ok(())
}

/// Every batch, and every behavioural run's buffer, must fit: a count
/// beyond the format's range, or one whose transitions alone exceed this
/// machine's memory, is refused at plan time with the size it would need,
/// rather than aborting a run when an allocation fails.
fn check_memory(ctx: &Ctx<'_>, envs: &[String], batches: &[BatchKind]) -> Result<(), CliError> {
    let memory = machine_memory();
    for kind in batches {
        let (key, count) = match kind {
            BatchKind::Final { behavioral } | BatchKind::Concurrent { behavioral } => {
                ("behavioral.steps", behavioral.steps)
            }
            BatchKind::Imitation {
                transitions,
                expert,
            }
            | BatchKind::Imperfect {
                transitions,
                expert,
                ..
            } => {
                if expert.behavioral.steps > *transitions {
                    ("behavioral.steps", expert.behavioral.steps)
                } else {
                    ("transitions", *transitions)
                }
            }
            BatchKind::Random { transitions } => ("transitions", *transitions),
        };
        let full_key = if key == "transitions" {
            format!("batch.{}.transitions", kind.name())
        } else {
            format!("batch.{key}")
        };
        let at = locate(ctx.text, key.rsplit('.').next().unwrap_or(key));
        if count > MAX_TRANSITIONS {
            return Err(ctx.err(
                at..at + 1,
                &full_key,
                format!("{count} is more than a batch holds ({MAX_TRANSITIONS})"),
            ));
        }
        for env in envs {
            let spec = mjenv::make(env)?.spec().clone();
            let need = count.saturating_mul(transition_bytes(spec.obs_dim, spec.act_dim));
            if let Some(have) = memory
                && need > have
            {
                return Err(ctx.err(
                    at..at + 1,
                    &full_key,
                    format!(
                        "{count} transitions of {env} need about {} of memory; this \
                         machine has {}",
                        bytes_text(need as f64),
                        bytes_text(have as f64)
                    ),
                ));
            }
        }
    }
    Ok(())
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
    set!(pairs);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locate_finds_the_key_itself_not_a_longer_one_ending_in_it() {
        let text = "[batch.behavioral]\nstart_steps = 3\nsteps = 10\n";
        assert_eq!(locate(text, "steps"), text.find("\nsteps").unwrap() + 1);
        assert_eq!(
            locate(text, "start_steps"),
            text.find("start_steps").unwrap()
        );
        assert_eq!(locate(text, "missing"), 0);
    }
}
