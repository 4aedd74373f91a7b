//! `eval`: returns, value estimates and Monte Carlo true values as the paper
//! measures them; MCAP run logs; `inspect` tables and paper-style figures.
//!
//! In batchrl's stack (`runner` → `eval` → `batch-gen` → `agents` → `nn`,
//! with `mjenv` beside) it runs one run cell: an agent trained on a batch,
//! evaluated by the protocol, logged to MCAP and checkpointed, resumable
//! with exactly the metrics of an uninterrupted run. It then reads the logs
//! back into `summary.md` and the figures. It knows nothing of specs or
//! scheduling. A new channel is a [`mcap_log::Payload`] type listed in
//! [`mcap_log::channel_specs`], read into [`RunRecord`] and logged from
//! `run` (see docs/ARCHITECTURE.md).
//!
//! - [`mcap_log`]: [`RunLog`] writes one run's MCAP log (JSON messages with
//!   a JSON Schema per channel, `log_time` in ns, per-channel sequences, the
//!   iteration in every payload, the `run` metadata record from a
//!   [`RunMeta`]); `log(&payload)`, `flush()` at every evaluation (ends the
//!   chunk: a killed run leaves a readable prefix), `finish()` (summary and
//!   footer). [`RunLogReader::open`] reads any log back into a
//!   [`RunRecord`]: typed vectors per channel ([`EvalReturn`],
//!   [`ValueEstimate`], [`TrueValue`], [`TrainLoss`], [`BatchInfo`],
//!   [`BehavioralReturn`]), channel statistics, the metadata and `finished`;
//!   an unfinished or truncated file yields every complete chunk.
//! - [`summary`]: [`discover_runs`] and [`load_results`] over a results dir
//!   (`runs/<env>/<batch>/<agent>/seed<k>.mcap`), per-agent
//!   [`AgentSummary`] rows, mean-over-seeds curves.
//! - [`inspect`](mod@inspect): [`inspect()`] of a file ([`inspect_file`]) or a
//!   results dir ([`summary_markdown`], [`write_summary`] to `summary.md`).
//! - [`plot`]: [`plot_results`] (`.png` or `.svg`), [`plot_results_default`]
//!   (`figures/<spec>.png` and `.svg`), [`render`] returning the
//!   [`FigureLayout`] drawn.
//! - [`synthetic`]: [`write_synthetic_results`], a made-up results dir for
//!   tests of `inspect` and `plot`.

pub mod inspect;
pub mod mcap_log;
pub mod plot;
pub mod protocol;
pub mod run;
pub mod summary;
pub mod synthetic;
pub mod table;

pub use inspect::{InspectError, inspect, inspect_file, summary_markdown, write_summary};
pub use mcap_log::{
    BatchInfo, BehavioralReturn, ChannelInfo, EvalReturn, LogError, Payload, RunLog, RunLogReader,
    RunMeta, RunRecord, TrainLoss, TrueValue, ValueEstimate,
};
pub use plot::{
    FigureLayout, PanelPair, PlotError, ValueAxis, default_figure_paths, plot_results,
    plot_results_default, render,
};
pub use summary::{
    AgentRuns, AgentSummary, CellRuns, Results, RunFile, SeedRun, SummaryError, discover_runs,
    load_results,
};
pub use synthetic::{SyntheticResults, write_synthetic_results};
pub use table::{CSV_HEADER, write_csv};
