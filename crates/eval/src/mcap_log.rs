//! The MCAP run log of one run cell (DESIGN.md "MCAP run logs"): a writer
//! that survives being killed, and a reader that recovers what it left.
//!
//! Every channel carries JSON messages (message encoding `json`) described by
//! a JSON Schema (schema encoding `jsonschema`), so Foxglove and Lichtblick
//! plot the file directly. `log_time` (= `publish_time`) is wall-clock
//! nanoseconds since the UNIX epoch at write time; the sequence number counts
//! per channel from 0; every payload carries the training `iteration` so
//! curves from different seeds align on it rather than on wall time. The
//! metadata record [`RUN_METADATA`] holds the [`RunMeta`].
//!
//! The writer writes the final path directly: the header, the `run` metadata
//! and every channel's schema reach the disk when the log is created, and
//! [`RunLog::flush`] closes the current chunk, so a process killed at any
//! point leaves a file whose messages up to its last flush are readable.
//! Only [`RunLog::finish`] writes the summary and footer; a log dropped
//! without it (an error path, a panic) is left footer-less like a killed
//! run's, so "finished" always means the run reached its end.

use mcap::records::{MessageHeader, Metadata, Record};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Deserializer, Serialize};
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// Name of the metadata record that describes the run.
pub const RUN_METADATA: &str = "run";

/// Errors of the run log writer and reader; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// The file could not be created, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The run log.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The MCAP library refused a record.
    #[error("{path}: MCAP: {source}")]
    Mcap {
        /// The run log.
        path: PathBuf,
        /// The underlying error.
        source: mcap::McapError,
    },
    /// The file does not start with the MCAP magic bytes.
    #[error("{path}: not an MCAP file")]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
    /// A message in a complete chunk does not match its channel's payload type.
    #[error("{path}: message {sequence} on {topic}: {source}")]
    Payload {
        /// The run log.
        path: PathBuf,
        /// The channel.
        topic: String,
        /// The message's sequence number.
        sequence: u32,
        /// The JSON error.
        source: serde_json::Error,
    },
    /// A payload's topic is not one of the run log's channels.
    #[error("{path}: {topic} is not a run-log channel")]
    UnknownTopic {
        /// The run log.
        path: PathBuf,
        /// The topic.
        topic: String,
    },
    /// A log to resume does not hold the evaluation its checkpoint was taken
    /// at (it was cut short of it or replaced by an older copy): resuming
    /// would leave a gap, so the run must start again.
    #[error(
        "{path}: holds no evaluation at iteration {checkpoint}, where its checkpoint was taken{}",
        reached.map(|r| format!(" (its last is at iteration {r})")).unwrap_or_default()
    )]
    BehindCheckpoint {
        /// The run log.
        path: PathBuf,
        /// The checkpoint's iteration.
        checkpoint: u64,
        /// The last evaluation the log holds, if any.
        reached: Option<u64>,
    },
    /// The `run` metadata record lacks a key or holds an unparsable value.
    #[error("{path}: metadata record `run`: {message}")]
    Metadata {
        /// The run log.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// What determines a run, stored as the metadata record `run` (a string map:
/// `config` is the JSON text of the resolved configuration, `seed` decimal;
/// `extra` entries are stored under their own keys).
#[derive(Debug, Clone, PartialEq)]
pub struct RunMeta {
    /// The fully resolved configuration of the run (agent, batch, cadences, ...).
    pub config: Value,
    /// Version of the program that wrote the log.
    pub crate_version: String,
    /// Content hash of the batch the run learned from.
    pub batch_hash: String,
    /// The run seed.
    pub seed: u64,
    /// Further string entries (e.g. `env`, `batch`, `agent`).
    pub extra: BTreeMap<String, String>,
}

const META_KEYS: [&str; 4] = ["config", "crate_version", "batch_hash", "seed"];

impl RunMeta {
    fn to_map(&self) -> BTreeMap<String, String> {
        let mut map: BTreeMap<String, String> = self
            .extra
            .iter()
            .filter(|(k, _)| !META_KEYS.contains(&k.as_str()))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        map.insert("config".into(), self.config.to_string());
        map.insert("crate_version".into(), self.crate_version.clone());
        map.insert("batch_hash".into(), self.batch_hash.clone());
        map.insert("seed".into(), self.seed.to_string());
        map
    }

    fn from_map(path: &Path, mut map: BTreeMap<String, String>) -> Result<Self, LogError> {
        let bad = |message: String| LogError::Metadata {
            path: path.to_owned(),
            message,
        };
        let mut take = |key: &str| {
            map.remove(key)
                .ok_or_else(|| bad(format!("no key `{key}`")))
        };
        let config = take("config")?;
        let crate_version = take("crate_version")?;
        let batch_hash = take("batch_hash")?;
        let seed = take("seed")?;
        Ok(Self {
            config: serde_json::from_str(&config)
                .map_err(|e| bad(format!("`config` is not JSON: {e}")))?,
            crate_version,
            batch_hash,
            seed: seed
                .parse()
                .map_err(|_| bad(format!("`seed` is not an integer: {seed:?}")))?,
            extra: map,
        })
    }
}

/// A message type of the run log: its channel and JSON Schema.
pub trait Payload: Serialize + DeserializeOwned {
    /// The channel's topic.
    const TOPIC: &'static str;
    /// The schema's name.
    const SCHEMA_NAME: &'static str;
    /// The JSON Schema of the payload.
    fn schema() -> Value;
}

/// Non-finite numbers are written as JSON `null` (serde_json's rule) and
/// read back as NaN.
fn f64_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

fn vec_f64_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    Ok(Vec::<Option<f64>>::deserialize(d)?
        .into_iter()
        .map(|x| x.unwrap_or(f64::NAN))
        .collect())
}

fn object_schema(title: &str, description: &str, properties: Value) -> Value {
    let required: Vec<&String> = properties
        .as_object()
        .map(|o| o.keys().collect())
        .unwrap_or_default();
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": required,
    })
}

const ITERATION: &str = "training iteration at which this was measured";

fn number(description: &str) -> Value {
    json!({"type": ["number", "null"], "description": description})
}

fn integer(description: &str) -> Value {
    json!({"type": "integer", "minimum": 0, "description": description})
}

/// `/eval/return`: undiscounted returns of the noise-free evaluation episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReturn {
    /// Training iteration.
    pub iteration: u64,
    /// Mean return over the episodes.
    #[serde(deserialize_with = "f64_or_nan")]
    pub mean: f64,
    /// Standard deviation of the returns.
    #[serde(deserialize_with = "f64_or_nan")]
    pub std: f64,
    /// Return of each episode.
    #[serde(deserialize_with = "vec_f64_or_nan")]
    pub returns: Vec<f64>,
}

impl Payload for EvalReturn {
    const TOPIC: &'static str = "/eval/return";
    const SCHEMA_NAME: &'static str = "batchrl.EvalReturn";
    fn schema() -> Value {
        object_schema(
            "EvalReturn",
            "Undiscounted returns of the noise-free evaluation episodes",
            json!({
                "iteration": integer(ITERATION),
                "mean": number("mean return"),
                "std": number("standard deviation of the returns"),
                "returns": {"type": "array", "items": {"type": ["number", "null"]},
                            "description": "return of each episode"},
            }),
        )
    }
}

/// `/value/estimate`: the agent's mean Q over a mini-batch of batch pairs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValueEstimate {
    /// Training iteration.
    pub iteration: u64,
    /// Mean Q(s, a) over the sampled pairs.
    #[serde(deserialize_with = "f64_or_nan")]
    pub q_mean: f64,
}

impl Payload for ValueEstimate {
    const TOPIC: &'static str = "/value/estimate";
    const SCHEMA_NAME: &'static str = "batchrl.ValueEstimate";
    fn schema() -> Value {
        object_schema(
            "ValueEstimate",
            "Mean of the agent's Q(s,a) over a mini-batch of (s,a) from the batch",
            json!({
                "iteration": integer(ITERATION),
                "q_mean": number("mean estimated value"),
            }),
        )
    }
}

/// `/value/true`: Monte Carlo discounted returns from batch pairs under the
/// current policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrueValue {
    /// Training iteration.
    pub iteration: u64,
    /// Mean discounted return.
    #[serde(deserialize_with = "f64_or_nan")]
    pub mc_mean: f64,
    /// Standard deviation of the discounted returns.
    #[serde(deserialize_with = "f64_or_nan")]
    pub mc_std: f64,
    /// Number of (s, a) pairs rolled out.
    pub n: u64,
}

impl Payload for TrueValue {
    const TOPIC: &'static str = "/value/true";
    const SCHEMA_NAME: &'static str = "batchrl.TrueValue";
    fn schema() -> Value {
        object_schema(
            "TrueValue",
            "Monte Carlo discounted return from (s,a) pairs of the batch under the current policy",
            json!({
                "iteration": integer(ITERATION),
                "mc_mean": number("mean discounted return"),
                "mc_std": number("standard deviation of the discounted returns"),
                "n": integer("number of (s,a) pairs rolled out"),
            }),
        )
    }
}

/// `/train/loss`: the agent's named losses (critic, actor, vae, ...).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainLoss {
    /// Training iteration.
    pub iteration: u64,
    /// Loss values by name, stored as top-level fields of the payload.
    #[serde(flatten, deserialize_with = "losses_or_nan")]
    pub losses: BTreeMap<String, f64>,
}

fn losses_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<BTreeMap<String, f64>, D::Error> {
    Ok(BTreeMap::<String, Option<f64>>::deserialize(d)?
        .into_iter()
        .map(|(k, v)| (k, v.unwrap_or(f64::NAN)))
        .collect())
}

impl Payload for TrainLoss {
    const TOPIC: &'static str = "/train/loss";
    const SCHEMA_NAME: &'static str = "batchrl.TrainLoss";
    fn schema() -> Value {
        let mut schema = object_schema(
            "TrainLoss",
            "The agent's training losses; every field but iteration is a loss",
            json!({"iteration": integer(ITERATION)}),
        );
        schema["additionalProperties"] = json!({"type": ["number", "null"]});
        schema
    }
}

/// `/batch/info`: the batch the run learns from (written once).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BatchInfo {
    /// Training iteration at which it was logged (0 unless the batch grows).
    pub iteration: u64,
    /// Transitions in the batch.
    pub transitions: u64,
    /// Episodes in the batch.
    pub episodes: u64,
    /// Mean undiscounted return of the batch's episodes (the "Behavioral" line).
    #[serde(deserialize_with = "f64_or_nan")]
    pub mean_episode_return: f64,
}

impl Payload for BatchInfo {
    const TOPIC: &'static str = "/batch/info";
    const SCHEMA_NAME: &'static str = "batchrl.BatchInfo";
    fn schema() -> Value {
        object_schema(
            "BatchInfo",
            "The batch the run learns from",
            json!({
                "iteration": integer(ITERATION),
                "transitions": integer("transitions in the batch"),
                "episodes": integer("episodes in the batch"),
                "mean_episode_return": number("mean undiscounted return of the batch's episodes"),
            }),
        )
    }
}

/// `/behavioral/return`: the behavioural agent's evaluation curve
/// (concurrent runs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BehavioralReturn {
    /// Training iteration of the offline agent.
    pub iteration: u64,
    /// The behavioural agent's mean evaluation return.
    #[serde(deserialize_with = "f64_or_nan")]
    pub mean: f64,
}

impl Payload for BehavioralReturn {
    const TOPIC: &'static str = "/behavioral/return";
    const SCHEMA_NAME: &'static str = "batchrl.BehavioralReturn";
    fn schema() -> Value {
        object_schema(
            "BehavioralReturn",
            "The behavioural agent's evaluation return (concurrent learning)",
            json!({
                "iteration": integer(ITERATION),
                "mean": number("mean evaluation return of the behavioural agent"),
            }),
        )
    }
}

/// Topic, schema name and schema of every channel, in channel-id order.
pub fn channel_specs() -> [(&'static str, &'static str, Value); 6] {
    fn spec<P: Payload>() -> (&'static str, &'static str, Value) {
        (P::TOPIC, P::SCHEMA_NAME, P::schema())
    }
    [
        spec::<EvalReturn>(),
        spec::<ValueEstimate>(),
        spec::<TrueValue>(),
        spec::<TrainLoss>(),
        spec::<BatchInfo>(),
        spec::<BehavioralReturn>(),
    ]
}

struct Channel {
    id: u16,
    sequence: u32,
}

/// Writer of one run's MCAP log (see the module docs for its guarantees).
pub struct RunLog {
    path: PathBuf,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    channels: BTreeMap<&'static str, Channel>,
}

impl RunLog {
    /// Creates (or truncates) the log at `path`, creating its directory, and
    /// writes the header, the `run` metadata and every channel to disk.
    pub fn create(path: &Path, meta: &RunMeta) -> Result<Self, LogError> {
        let io = |source| LogError::Io {
            path: path.to_owned(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let file = File::create(path).map_err(io)?;
        let mcap_err = |source| LogError::Mcap {
            path: path.to_owned(),
            source,
        };
        let mut writer = mcap::WriteOptions::new()
            .compression(None)
            .profile("")
            .library(concat!("batchrl-eval/", env!("CARGO_PKG_VERSION")))
            // Chunks end at flush() only (and past this size, as a bound on memory).
            .chunk_size(Some(4 << 20))
            .create(BufWriter::new(file))
            .map_err(mcap_err)?;
        writer
            .write_metadata(&Metadata {
                name: RUN_METADATA.into(),
                metadata: meta.to_map(),
            })
            .map_err(mcap_err)?;
        let mut channels = BTreeMap::new();
        for (topic, schema_name, schema) in channel_specs() {
            let schema_id = writer
                .add_schema(schema_name, "jsonschema", schema.to_string().as_bytes())
                .map_err(mcap_err)?;
            let id = writer
                .add_channel(schema_id, topic, "json", &BTreeMap::new())
                .map_err(mcap_err)?;
            channels.insert(topic, Channel { id, sequence: 0 });
        }
        writer.flush().map_err(mcap_err)?;
        Ok(Self {
            path: path.to_owned(),
            writer: Some(writer),
            channels,
        })
    }

    /// Rewrites the log at `path` keeping the `run` metadata given and the
    /// messages of the readable prefix whose iteration is at most
    /// `through_iteration` (with their original times), then continues it:
    /// for a run resumed from a checkpoint taken at that iteration.
    /// `/behavioral/return` messages are kept whatever their iteration: a run
    /// logs the batch's whole behavioural curve when it starts, not as it goes.
    /// The copy is written beside the file and renamed over it once flushed.
    ///
    /// # Errors
    /// [`LogError::BehindCheckpoint`] when the readable prefix lacks the
    /// evaluation (`/eval/return` and `/value/true`) at `through_iteration`,
    /// which a checkpoint is only taken after: the log lost messages the
    /// resumed run would not write again. The file is left as it was.
    pub fn resume(path: &Path, meta: &RunMeta, through_iteration: u64) -> Result<Self, LogError> {
        let behind = |reached| LogError::BehindCheckpoint {
            path: path.to_owned(),
            checkpoint: through_iteration,
            reached,
        };
        let old = match RunLogReader::open(path) {
            Err(LogError::NotMcap { .. }) => return Err(behind(None)),
            other => other?,
        };
        let evaluated = old
            .eval_return
            .iter()
            .any(|m| m.iteration == through_iteration)
            && old
                .true_value
                .iter()
                .any(|m| m.iteration == through_iteration);
        if !evaluated {
            return Err(behind(old.eval_return.iter().map(|m| m.iteration).max()));
        }
        let tmp = path.with_extension("mcap.resume");
        let mut log = Self::create(&tmp, meta)?;
        for (topic, sequence, log_time, data) in old.raw {
            let iteration = serde_json::from_slice::<Value>(&data)
                .ok()
                .and_then(|v| v.get("iteration").and_then(Value::as_u64))
                .unwrap_or(0);
            if iteration <= through_iteration || topic == BehavioralReturn::TOPIC {
                log.write_raw(&topic, sequence, log_time, &data)?;
            }
        }
        log.flush()?;
        std::fs::rename(&tmp, path).map_err(|source| LogError::Io {
            path: path.to_owned(),
            source,
        })?;
        log.path = path.to_owned();
        Ok(log)
    }

    /// The log's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends a message on its payload's channel, stamped with the wall clock.
    pub fn log<P: Payload>(&mut self, payload: &P) -> Result<(), LogError> {
        let sequence = self.channels.get(P::TOPIC).map_or(0, |c| c.sequence);
        let data = serde_json::to_vec(payload).map_err(|source| LogError::Payload {
            path: self.path.clone(),
            topic: P::TOPIC.into(),
            sequence,
            source,
        })?;
        let now = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
        self.write_raw(P::TOPIC, sequence, now, &data)
    }

    fn write_raw(
        &mut self,
        topic: &str,
        sequence: u32,
        log_time: u64,
        data: &[u8],
    ) -> Result<(), LogError> {
        let Some(channel) = self.channels.get_mut(topic) else {
            return Err(LogError::UnknownTopic {
                path: self.path.clone(),
                topic: topic.into(),
            });
        };
        let header = MessageHeader {
            channel_id: channel.id,
            sequence,
            log_time,
            publish_time: log_time,
        };
        channel.sequence = sequence.wrapping_add(1);
        let writer = self.writer.as_mut().expect("writer present until finish");
        writer
            .write_to_known_channel(&header, data)
            .map_err(|source| LogError::Mcap {
                path: self.path.clone(),
                source,
            })
    }

    /// Ends the current chunk and flushes it to the file: everything logged
    /// so far is readable even if the process is killed next.
    pub fn flush(&mut self) -> Result<(), LogError> {
        let writer = self.writer.as_mut().expect("writer present until finish");
        writer.flush().map_err(|source| LogError::Mcap {
            path: self.path.clone(),
            source,
        })
    }

    /// Writes the summary section and footer and closes the file.
    pub fn finish(mut self) -> Result<(), LogError> {
        let mut writer = self.writer.take().expect("writer present until finish");
        let mcap_err = |source| LogError::Mcap {
            path: self.path.clone(),
            source,
        };
        writer.finish().map_err(mcap_err)?;
        let mut inner = writer.into_inner();
        std::io::Write::flush(&mut inner).map_err(|source| LogError::Io {
            path: self.path.clone(),
            source,
        })
    }
}

impl Drop for RunLog {
    /// An unfinished log is flushed but left without a footer (see the module docs).
    fn drop(&mut self) {
        if let Some(mut writer) = self.writer.take() {
            let _ = writer.flush();
            drop(writer.into_inner());
        }
    }
}

/// Per-channel statistics of a run log.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelInfo {
    /// Topic.
    pub topic: String,
    /// Schema name.
    pub schema_name: String,
    /// Schema encoding (`jsonschema`).
    pub schema_encoding: String,
    /// The schema text.
    pub schema: String,
    /// Message encoding (`json`).
    pub message_encoding: String,
    /// Messages recovered.
    pub count: usize,
    /// Earliest and latest `log_time` (ns since the UNIX epoch).
    pub log_time_span: Option<(u64, u64)>,
    /// Smallest and largest iteration among the channel's payloads.
    pub iteration_span: Option<(u64, u64)>,
    /// Sequence number of each message, in file order.
    pub sequences: Vec<u32>,
}

/// Everything recovered from one run log.
#[derive(Debug, Clone, Default)]
pub struct RunRecord {
    /// The file.
    pub path: PathBuf,
    /// The `run` metadata, if the file holds it.
    pub meta: Option<RunMeta>,
    /// True when the file ends with its summary and footer (the run called
    /// `finish`); false for a killed or failed run.
    pub finished: bool,
    /// Why reading stopped before the end, for an unfinished file.
    pub stopped_at: Option<String>,
    /// True when the file ends with its footer but part of it does not read
    /// back (a chunk's CRC fails: bytes changed after the run finished).
    pub damaged: bool,
    /// Channels in id order.
    pub channels: Vec<ChannelInfo>,
    /// `/eval/return` messages in file order.
    pub eval_return: Vec<EvalReturn>,
    /// `/value/estimate` messages.
    pub value_estimate: Vec<ValueEstimate>,
    /// `/value/true` messages.
    pub true_value: Vec<TrueValue>,
    /// `/train/loss` messages.
    pub train_loss: Vec<TrainLoss>,
    /// `/batch/info` messages (one per run).
    pub batch_info: Vec<BatchInfo>,
    /// `/behavioral/return` messages.
    pub behavioral_return: Vec<BehavioralReturn>,
    /// Every message as (topic, sequence, log_time, JSON bytes), in file order.
    pub raw: Vec<(String, u32, u64, Vec<u8>)>,
}

impl RunRecord {
    /// Earliest and latest `log_time` over all channels.
    pub fn log_time_span(&self) -> Option<(u64, u64)> {
        span(self.channels.iter().filter_map(|c| c.log_time_span))
    }

    /// Smallest and largest iteration over all channels.
    pub fn iteration_span(&self) -> Option<(u64, u64)> {
        span(self.channels.iter().filter_map(|c| c.iteration_span))
    }

    /// The `/batch/info` of the run, if logged.
    pub fn batch(&self) -> Option<&BatchInfo> {
        self.batch_info.first()
    }
}

fn span(it: impl Iterator<Item = (u64, u64)>) -> Option<(u64, u64)> {
    it.reduce(|a, b| (a.0.min(b.0), a.1.max(b.1)))
}

/// Reader of run logs, finished or not.
pub struct RunLogReader;

struct ReadState {
    schemas: BTreeMap<u16, (String, String, String)>,
    channels: BTreeMap<u16, ChannelInfo>,
    record: RunRecord,
}

impl ReadState {
    fn record(&mut self, rec: Record<'_>) -> Result<(), LogError> {
        match rec {
            Record::Schema { header, data } => {
                self.schemas.entry(header.id).or_insert((
                    header.name,
                    header.encoding,
                    String::from_utf8_lossy(&data).into_owned(),
                ));
            }
            Record::Channel(c) => {
                let (schema_name, schema_encoding, schema) =
                    self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                self.channels.entry(c.id).or_insert(ChannelInfo {
                    topic: c.topic,
                    schema_name,
                    schema_encoding,
                    schema,
                    message_encoding: c.message_encoding,
                    count: 0,
                    log_time_span: None,
                    iteration_span: None,
                    sequences: Vec::new(),
                });
            }
            Record::Message { header, data } => self.message(header, &data)?,
            Record::Metadata(m) if m.name == RUN_METADATA && self.record.meta.is_none() => {
                self.record.meta = Some(RunMeta::from_map(&self.record.path, m.metadata)?);
            }
            _ => {}
        }
        Ok(())
    }

    fn message(&mut self, header: MessageHeader, data: &[u8]) -> Result<(), LogError> {
        let path = &self.record.path.clone();
        let Some(channel) = self.channels.get_mut(&header.channel_id) else {
            return Err(LogError::Metadata {
                path: path.clone(),
                message: format!("message on unknown channel {}", header.channel_id),
            });
        };
        fn parse<P: Payload>(
            path: &Path,
            header: &MessageHeader,
            data: &[u8],
            out: &mut Vec<P>,
        ) -> Result<(), LogError> {
            let p = serde_json::from_slice(data).map_err(|source| LogError::Payload {
                path: path.to_owned(),
                topic: P::TOPIC.into(),
                sequence: header.sequence,
                source,
            })?;
            out.push(p);
            Ok(())
        }
        let r = &mut self.record;
        match channel.topic.as_str() {
            EvalReturn::TOPIC => parse(path, &header, data, &mut r.eval_return)?,
            ValueEstimate::TOPIC => parse(path, &header, data, &mut r.value_estimate)?,
            TrueValue::TOPIC => parse(path, &header, data, &mut r.true_value)?,
            TrainLoss::TOPIC => parse(path, &header, data, &mut r.train_loss)?,
            BatchInfo::TOPIC => parse(path, &header, data, &mut r.batch_info)?,
            BehavioralReturn::TOPIC => parse(path, &header, data, &mut r.behavioral_return)?,
            _ => {}
        }
        let iteration = serde_json::from_slice::<Value>(data)
            .ok()
            .and_then(|v| v.get("iteration").and_then(Value::as_u64));
        channel.count += 1;
        channel.sequences.push(header.sequence);
        let t = header.log_time;
        channel.log_time_span = span(channel.log_time_span.into_iter().chain([(t, t)]));
        if let Some(i) = iteration {
            channel.iteration_span = span(channel.iteration_span.into_iter().chain([(i, i)]));
        }
        r.raw
            .push((channel.topic.clone(), header.sequence, t, data.to_vec()));
        Ok(())
    }
}

/// Whether `bytes` end as a closed MCAP file does: a footer record (opcode
/// 0x02, 20 bytes of content), then the magic.
fn ends_with_footer(bytes: &[u8]) -> bool {
    const FOOTER: usize = 1 + 8 + 20;
    let n = bytes.len();
    n >= mcap::MAGIC.len() * 2 + FOOTER
        && bytes.ends_with(mcap::MAGIC)
        && bytes[n - 8 - FOOTER] == 0x02
        && bytes[n - 8 - FOOTER + 1..n - 8 - FOOTER + 9] == 20u64.to_le_bytes()
}

impl RunLogReader {
    /// Reads every message of every channel, the `run` metadata and whether
    /// the file is finished. A file without a footer (killed, or cut short
    /// anywhere, mid-chunk included) yields the messages of every complete
    /// chunk before the damage, i.e. everything up to its last flush.
    pub fn open(path: &Path) -> Result<RunRecord, LogError> {
        let bytes = std::fs::read(path).map_err(|source| LogError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(path, &bytes)
    }

    /// [`RunLogReader::open`] on bytes already read from `path`.
    pub fn parse(path: &Path, bytes: &[u8]) -> Result<RunRecord, LogError> {
        if !bytes.starts_with(mcap::MAGIC) {
            return Err(LogError::NotMcap {
                path: path.to_owned(),
            });
        }
        let mut state = ReadState {
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            record: RunRecord {
                path: path.to_owned(),
                ..RunRecord::default()
            },
        };
        let mut saw_footer = false;
        let mut past_data_end = false;
        let reader = mcap::read::LinearReader::new(bytes).map_err(|source| LogError::Mcap {
            path: path.to_owned(),
            source,
        })?;
        for rec in reader {
            let rec = match rec {
                Ok(rec) => rec,
                Err(mcap::McapError::UnexpectedEof) => {
                    state.record.stopped_at =
                        Some("end of file without footer (any partial record dropped)".into());
                    break;
                }
                Err(e) => {
                    state.record.stopped_at = Some(e.to_string());
                    break;
                }
            };
            match rec {
                Record::Chunk { header, data } => {
                    // A chunk counts only if all of it reads back (CRC included).
                    let inner: Result<Vec<Record<'_>>, _> =
                        match mcap::read::ChunkReader::new(header, &data) {
                            Ok(r) => r.collect(),
                            Err(e) => Err(e),
                        };
                    match inner {
                        Ok(records) => {
                            for r in records {
                                state.record(r)?;
                            }
                        }
                        Err(e) => {
                            state.record.stopped_at = Some(format!("damaged chunk: {e}"));
                            break;
                        }
                    }
                }
                Record::DataEnd(_) => past_data_end = true,
                Record::Footer(_) => saw_footer = true,
                // The summary section repeats schemas and channels.
                _ if past_data_end => {}
                rec => state.record(rec)?,
            }
        }
        let mut record = state.record;
        record.finished = saw_footer && record.stopped_at.is_none();
        record.damaged = record.stopped_at.is_some() && ends_with_footer(bytes);
        record.channels = state.channels.into_values().collect();
        Ok(record)
    }
}
