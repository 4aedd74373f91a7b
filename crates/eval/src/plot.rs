//! `batchrl plot`: the paper's figure style (SPEC.md §5) from a results dir.
//!
//! One panel pair per env × batch cell, laid out with a column per env and a
//! row per batch type (as in the paper's Figure 2), under a shared legend:
//! - left, "Average Return" against training time: per agent the mean over
//!   seeds with a band of ±½ std over seeds, and the batch's mean episode
//!   return as a straight black "Behavioral" line (for a concurrent batch,
//!   whose runs log `/behavioral/return`, the behavioural agent's curve);
//! - right, "Estimated Value": each seed's estimate as a thin line, their
//!   mean bold, and the mean Monte Carlo true value dotted, in the agent's
//!   colour. When estimates diverge — the largest |estimate| exceeds ten
//!   times the largest |true value| (and 10) — the value axis is
//!   symmetric-logarithmic: y ↦ y for |y| ≤ 1, sign(y)·(1 + log10|y|)
//!   beyond, ticked at 0 and ±10^k, so diverging and negative estimates
//!   both stay visible.
//!
//! Each panel's time axis ends at its own runs' last iteration, so a
//! concurrent row (as long as its behavioural training) does not squeeze
//! the others.
//!
//! Agents keep one colour across panels (the paper's order: BCQ red, DDPG
//! blue, ...). Text is drawn with DejaVu Sans embedded in the binary
//! (plotters' `ab_glyph` backend): no system font library is needed. In
//! the SVG, text stays text with `font-family="sans-serif"`, laid out with
//! DejaVu Sans metrics.

use crate::summary::{
    CellRuns, Results, SummaryError, curve_over_seeds, display_name, load_results,
};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{KeyPointHint, NoDefaultFormatting, Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::FontStyle;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::collections::BTreeMap;
use std::error::Error;
use std::path::{Path, PathBuf};

/// DejaVu Sans (see `assets/DejaVuSans-LICENSE`).
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";

/// Width of one panel pair in pixels.
pub const PAIR_WIDTH: u32 = 1600;
/// Height of one row of panel pairs (title included) in pixels.
pub const ROW_HEIGHT: u32 = 640;
/// Height of the legend band at the top in pixels.
pub const LEGEND_HEIGHT: u32 = 80;
const TITLE_HEIGHT: u32 = 56;
const TITLE_FONT: u32 = 32;
const AXIS_FONT: u32 = 26;
const TICK_FONT: u32 = 22;
const LEGEND_FONT: u32 = 26;

/// Agent colours in order (matplotlib's "tab10" less its grey).
const PALETTE: [RGBColor; 9] = [
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Errors of `plot`.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The results dir could not be loaded.
    #[error(transparent)]
    Summary(#[from] SummaryError),
    /// The output name does not end in `.png` or `.svg`.
    #[error("{path}: the figure must be a .png or .svg file")]
    Format {
        /// The output path given.
        path: PathBuf,
    },
    /// The output directory could not be created.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Drawing or encoding the figure failed.
    #[error("{path}: drawing the figure: {message}")]
    Draw {
        /// The output path.
        path: PathBuf,
        /// What failed.
        message: String,
    },
}

/// The value axis of a panel pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ValueAxis {
    /// Linear.
    Linear,
    /// Symmetric-logarithmic (estimates diverge; see the module docs).
    SymLog,
}

/// Where one env × batch cell is drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct PanelPair {
    /// Environment.
    pub env: String,
    /// Batch type.
    pub batch: String,
    /// `"<env> — <batch>"`.
    pub title: String,
    /// Row (batch index).
    pub row: usize,
    /// Column (env index).
    pub col: usize,
    /// Top-left pixel of the pair.
    pub origin: (u32, u32),
    /// Size of the pair (both panels and title) in pixels.
    pub size: (u32, u32),
    /// The value panel's axis.
    pub value_axis: ValueAxis,
    /// Where both panels' time axes end: the last iteration any of the
    /// cell's runs logged.
    pub last_iteration: u64,
}

/// The figure's size and panels.
#[derive(Debug, Clone, PartialEq)]
pub struct FigureLayout {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Environments, one column each.
    pub envs: Vec<String>,
    /// Batch types, one row each.
    pub batches: Vec<String>,
    /// Agents in legend (and colour) order.
    pub agents: Vec<String>,
    /// One pair per cell that has runs.
    pub panels: Vec<PanelPair>,
}

/// Series of one agent in one cell, iterations as they were logged.
struct AgentSeries {
    colour: RGBColor,
    returns: Vec<(u64, f64, f64, usize)>,
    value_seeds: Vec<Vec<(u64, f64)>>,
    value_mean: Vec<(u64, f64, f64, usize)>,
    true_mean: Vec<(u64, f64, f64, usize)>,
}

enum Behavioral {
    Level(f64),
    Curve(Vec<(u64, f64)>),
    None,
}

struct CellSeries {
    agents: Vec<AgentSeries>,
    behavioral: Behavioral,
}

fn cell_series(cell: &CellRuns, colours: &BTreeMap<String, RGBColor>) -> CellSeries {
    let agents = cell
        .agents
        .iter()
        .map(|a| {
            let per_seed = |f: &dyn Fn(&crate::mcap_log::RunRecord) -> Vec<(u64, f64)>| {
                a.runs.iter().map(|r| f(&r.record)).collect::<Vec<_>>()
            };
            let returns = per_seed(&|r| {
                r.eval_return
                    .iter()
                    .map(|e| (e.iteration, e.mean))
                    .collect()
            });
            let value_seeds = per_seed(&|r| {
                r.value_estimate
                    .iter()
                    .map(|v| (v.iteration, v.q_mean))
                    .collect()
            });
            let truth = per_seed(&|r| {
                r.true_value
                    .iter()
                    .map(|v| (v.iteration, v.mc_mean))
                    .collect()
            });
            AgentSeries {
                colour: colours[&a.agent],
                returns: curve_over_seeds(returns.iter().map(Vec::as_slice)),
                value_mean: curve_over_seeds(value_seeds.iter().map(Vec::as_slice)),
                true_mean: curve_over_seeds(truth.iter().map(Vec::as_slice)),
                value_seeds,
            }
        })
        .collect();
    // One behavioural reference per seed (all agents of a seed share its batch).
    let mut level: BTreeMap<u64, f64> = BTreeMap::new();
    let mut curve: BTreeMap<u64, Vec<(u64, f64)>> = BTreeMap::new();
    for run in cell.agents.iter().flat_map(|a| &a.runs) {
        if let Some(b) = run
            .record
            .batch()
            .filter(|b| b.mean_episode_return.is_finite())
        {
            level.entry(run.seed).or_insert(b.mean_episode_return);
        }
        if !run.record.behavioral_return.is_empty() {
            curve.entry(run.seed).or_insert_with(|| {
                run.record
                    .behavioral_return
                    .iter()
                    .map(|b| (b.iteration, b.mean))
                    .collect()
            });
        }
    }
    let behavioral = if !curve.is_empty() {
        Behavioral::Curve(
            curve_over_seeds(curve.values().map(Vec::as_slice))
                .into_iter()
                .map(|(i, m, _, _)| (i, m))
                .collect(),
        )
    } else if !level.is_empty() {
        Behavioral::Level(level.values().sum::<f64>() / level.len() as f64)
    } else {
        Behavioral::None
    };
    CellSeries { agents, behavioral }
}

fn value_axis(series: &CellSeries) -> ValueAxis {
    let max_abs = |xs: &mut dyn Iterator<Item = f64>| {
        xs.filter(|x| x.is_finite())
            .fold(0.0f64, |m, x| m.max(x.abs()))
    };
    let est = max_abs(
        &mut series
            .agents
            .iter()
            .flat_map(|a| a.value_seeds.iter().flat_map(|s| s.iter().map(|&(_, y)| y))),
    );
    let truth = max_abs(
        &mut series
            .agents
            .iter()
            .flat_map(|a| a.true_mean.iter().map(|&(_, m, _, _)| m)),
    );
    if est > 10.0 * truth.max(1.0) {
        ValueAxis::SymLog
    } else {
        ValueAxis::Linear
    }
}

fn colours(agents: &[String]) -> BTreeMap<String, RGBColor> {
    agents
        .iter()
        .enumerate()
        .map(|(i, a)| (a.clone(), PALETTE[i % PALETTE.len()]))
        .collect()
}

/// The layout [`render`] draws for `results`.
pub fn figure_layout(results: &Results) -> FigureLayout {
    let envs = results.envs();
    let batches = results.batches();
    let agents = results.agents();
    let colours = colours(&agents);
    let panels = results
        .cells
        .iter()
        .map(|cell| {
            let col = envs.iter().position(|e| *e == cell.env).unwrap_or(0);
            let row = batches.iter().position(|b| *b == cell.batch).unwrap_or(0);
            PanelPair {
                env: cell.env.clone(),
                batch: cell.batch.clone(),
                title: cell.title(),
                row,
                col,
                origin: (
                    col as u32 * PAIR_WIDTH,
                    LEGEND_HEIGHT + row as u32 * ROW_HEIGHT,
                ),
                size: (PAIR_WIDTH, ROW_HEIGHT),
                value_axis: value_axis(&cell_series(cell, &colours)),
                last_iteration: last_iteration(cell),
            }
        })
        .collect();
    FigureLayout {
        width: envs.len().max(1) as u32 * PAIR_WIDTH,
        height: LEGEND_HEIGHT + batches.len().max(1) as u32 * ROW_HEIGHT,
        envs,
        batches,
        agents,
        panels,
    }
}

/// Draws the figure of the results dir `dir` to `out` (`.png` or `.svg`),
/// creating its directory; returns the files written.
pub fn plot_results(dir: &Path, out: &Path) -> Result<Vec<PathBuf>, PlotError> {
    let results = load_results(dir)?;
    render(&results, out)?;
    Ok(vec![out.to_owned()])
}

/// The CLI's default outputs: `<dir>/figures/<spec>.png` and `.svg`.
pub fn default_figure_paths(results: &Results) -> [PathBuf; 2] {
    let name = if results.spec.is_empty() {
        "figure"
    } else {
        &results.spec
    };
    let figures = results.dir.join("figures");
    [
        figures.join(format!("{name}.png")),
        figures.join(format!("{name}.svg")),
    ]
}

/// Draws both default outputs ([`default_figure_paths`]) of `dir`.
pub fn plot_results_default(dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    let results = load_results(dir)?;
    let paths = default_figure_paths(&results);
    for p in &paths {
        render(&results, p)?;
    }
    Ok(paths.to_vec())
}

/// Draws `results` to `out` (`.png` or `.svg`); returns the layout drawn.
pub fn render(results: &Results, out: &Path) -> Result<FigureLayout, PlotError> {
    let ext = out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if !matches!(ext.as_deref(), Some("png" | "svg")) {
        return Err(PlotError::Format {
            path: out.to_owned(),
        });
    }
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|source| PlotError::Io {
            path: parent.to_owned(),
            source,
        })?;
    }
    register_font();
    let layout = figure_layout(results);
    let size = (layout.width, layout.height);
    // Drawn under a temporary name (keeping the extension, which picks the
    // encoder) and renamed into place: a reader, or a kill, never meets a
    // half-written figure.
    let name = out.file_name().unwrap_or_default().to_string_lossy();
    let ext = ext.unwrap_or_default();
    let tmp = out.with_file_name(format!(".{name}.{}.tmp.{ext}", std::process::id()));
    let drawn = if ext == "png" {
        let root = BitMapBackend::new(&tmp, size).into_drawing_area();
        draw_figure(&root, results, &layout).and_then(|()| Ok(root.present()?))
    } else {
        let root = SVGBackend::new(&tmp, size).into_drawing_area();
        draw_figure(&root, results, &layout).and_then(|()| Ok(root.present()?))
    };
    let placed = drawn
        .map_err(|e| PlotError::Draw {
            path: out.to_owned(),
            message: e.to_string(),
        })
        .and_then(|()| {
            std::fs::rename(&tmp, out).map_err(|source| PlotError::Io {
                path: out.to_owned(),
                source,
            })
        });
    if placed.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    placed.map(|()| layout)
}

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The embedded font is a valid TrueType file; a failure would show as missing text.
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT);
    });
}

type DrawResult = Result<(), Box<dyn Error>>;

fn draw_figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    results: &Results,
    layout: &FigureLayout,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let colours = colours(&layout.agents);
    let (legend, body) = root.split_vertically(LEGEND_HEIGHT);
    draw_legend(&legend, layout, &colours)?;
    let grid = body.split_evenly((layout.batches.len().max(1), layout.envs.len().max(1)));
    for (cell, panel) in results.cells.iter().zip(&layout.panels) {
        let area = &grid[panel.row * layout.envs.len().max(1) + panel.col];
        let (title, panels) = area.split_vertically(TITLE_HEIGHT);
        let (w, h) = title.dim_in_pixel();
        title.draw(&Text::new(
            panel.title.clone(),
            (w as i32 / 2, h as i32 / 2 + 4),
            (FAMILY, TITLE_FONT)
                .into_font()
                .color(&BLACK)
                .pos(Pos::new(HPos::Center, VPos::Center)),
        ))?;
        let (left, right) = panels.split_horizontally(PAIR_WIDTH / 2);
        let series = cell_series(cell, &colours);
        let (x_scale, x_desc) = time_axis(panel.last_iteration);
        let x_max = (panel.last_iteration as f64 / x_scale).max(1e-9);
        let ctx = Axes {
            x_scale,
            x_max,
            x_desc: &x_desc,
            returns_desc: if results.normalized {
                "Normalized Return"
            } else {
                "Average Return"
            },
        };
        draw_returns(&left, &series, &ctx)?;
        draw_values(&right, &series, panel.value_axis, &ctx)?;
    }
    Ok(())
}

struct Axes<'a> {
    x_scale: f64,
    x_max: f64,
    x_desc: &'a str,
    /// The returns panel's label: raw or normalized returns.
    returns_desc: &'a str,
}

/// The last iteration any run of `cell` logged. Each panel's time axis ends
/// there, so a concurrent row (as long as its behavioural training) does not
/// squeeze the others.
fn last_iteration(cell: &CellRuns) -> u64 {
    cell.agents
        .iter()
        .flat_map(|a| &a.runs)
        .filter_map(|r| r.record.iteration_span().map(|(_, b)| b))
        .max()
        .unwrap_or(0)
}

/// Unit and label of the time axis: the paper's "Time steps (1e5)" for long
/// runs, finer units for short ones.
fn time_axis(max_iter: u64) -> (f64, String) {
    match max_iter {
        m if m >= 100_000 => (1e5, "Time steps (1e5)".into()),
        m if m >= 1000 => (1e3, "Time steps (1e3)".into()),
        _ => (1.0, "Time steps".into()),
    }
}

fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    layout: &FigureLayout,
    colours: &BTreeMap<String, RGBColor>,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let font = (FAMILY, LEGEND_FONT)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    // (label, colour, stroke width, dotted)
    let mut items: Vec<(String, RGBColor, u32, bool)> = layout
        .agents
        .iter()
        .map(|a| (display_name(a), colours[a], 4, false))
        .collect();
    items.push(("Behavioral".into(), BLACK, 3, false));
    items.push(("value per seed".into(), RGBColor(90, 90, 90), 1, false));
    items.push(("true value (MC)".into(), RGBColor(90, 90, 90), 3, true));
    const SWATCH: i32 = 46;
    const GAP: i32 = 12;
    const SPACING: i32 = 40;
    let widths: Vec<i32> = items
        .iter()
        .map(|(label, ..)| {
            area.estimate_text_size(label, &font)
                .map(|(w, _)| w as i32)
                .unwrap_or(0)
        })
        .collect();
    let total: i32 =
        widths.iter().map(|w| SWATCH + GAP + w).sum::<i32>() + SPACING * (items.len() as i32 - 1);
    let (w, h) = area.dim_in_pixel();
    let y = h as i32 / 2;
    let mut x = ((w as i32 - total) / 2).max(10);
    for ((label, colour, width, dotted), tw) in items.iter().zip(widths) {
        if *dotted {
            for k in 0..6 {
                area.draw(&Circle::new((x + 3 + k * 8, y), 2, colour.filled()))?;
            }
        } else {
            area.draw(&PathElement::new(
                vec![(x, y), (x + SWATCH, y)],
                colour.stroke_width(*width),
            ))?;
        }
        area.draw(&Text::new(
            label.clone(),
            (x + SWATCH + GAP, y),
            font.clone(),
        ))?;
        x += SWATCH + GAP + tw + SPACING;
    }
    Ok(())
}

/// Round tick positions covering [lo, hi].
fn nice_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| span / s <= 6.0)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

/// A tick label: integers plain, large numbers in scientific notation.
fn tick_label(v: f64) -> String {
    let a = v.abs();
    if a >= 1e5 {
        let e = a.log10().floor() as i32;
        let m = v / 10f64.powi(e);
        if (m - m.round()).abs() < 1e-9 {
            format!("{}e{e}", m.round())
        } else {
            format!("{m:.1}e{e}")
        }
    } else if (v - v.round()).abs() < 1e-9 {
        format!("{}", v.round() as i64)
    } else {
        let s = format!("{v:.2}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

fn symlog(y: f64) -> f64 {
    if y.abs() <= 1.0 {
        y
    } else {
        y.signum() * (1.0 + y.abs().log10())
    }
}

fn superscript(n: i64) -> String {
    const DIGITS: [char; 10] = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];
    let s: String = n
        .unsigned_abs()
        .to_string()
        .chars()
        .map(|c| DIGITS[c.to_digit(10).unwrap_or(0) as usize])
        .collect();
    if n < 0 { format!("⁻{s}") } else { s }
}

/// Label of a symlog tick at transformed position `t` (an integer).
fn symlog_label(t: f64) -> String {
    let k = t.round() as i64;
    if k == 0 {
        "0".into()
    } else {
        let sign = if k < 0 { "−" } else { "" };
        format!("{sign}10{}", superscript(k.abs() - 1))
    }
}

fn padded(lo: f64, hi: f64, frac: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    let span = hi - lo;
    if span <= 1e-12 {
        let d = lo.abs().max(1.0) * 0.1;
        (lo - d, hi + d)
    } else {
        (lo - frac * span, hi + frac * span)
    }
}

fn extent(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        })
}

fn draw_returns<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    series: &CellSeries,
    axes: &Axes<'_>,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let behavioral_values: Vec<f64> = match &series.behavioral {
        Behavioral::Level(b) => vec![*b],
        Behavioral::Curve(c) => c.iter().map(|&(_, m)| m).collect(),
        Behavioral::None => vec![],
    };
    let (lo, hi) = extent(
        series
            .agents
            .iter()
            .flat_map(|a| {
                a.returns
                    .iter()
                    .flat_map(|&(_, m, s, _)| [m - s / 2.0, m + s / 2.0])
            })
            .chain(behavioral_values),
    );
    let (lo, hi) = padded(lo, hi, 0.05);
    let ticks = nice_ticks(lo, hi);
    let mut chart = ChartBuilder::on(area)
        .margin_top(8)
        .margin_left(12)
        .margin_right(36)
        .margin_bottom(8)
        .x_label_area_size(70)
        .y_label_area_size(110)
        .build_cartesian_2d(0.0..axes.x_max, Ticked::new(lo..hi, ticks))?;
    configure_mesh(&mut chart, axes, axes.returns_desc, &|v| tick_label(*v))?;
    let x = |i: u64| i as f64 / axes.x_scale;
    for a in &series.agents {
        if a.returns.is_empty() {
            continue;
        }
        let upper = a.returns.iter().map(|&(i, m, s, _)| (x(i), m + s / 2.0));
        let lower = a
            .returns
            .iter()
            .rev()
            .map(|&(i, m, s, _)| (x(i), m - s / 2.0));
        chart.draw_series(std::iter::once(Polygon::new(
            upper.chain(lower).collect::<Vec<_>>(),
            a.colour.mix(0.18).filled(),
        )))?;
    }
    match &series.behavioral {
        Behavioral::Level(b) => {
            chart.draw_series(LineSeries::new(
                [(0.0, *b), (axes.x_max, *b)],
                BLACK.stroke_width(3),
            ))?;
        }
        Behavioral::Curve(c) => {
            chart.draw_series(LineSeries::new(
                c.iter().map(|&(i, m)| (x(i), m)),
                BLACK.stroke_width(3),
            ))?;
        }
        Behavioral::None => {}
    }
    for a in &series.agents {
        chart.draw_series(LineSeries::new(
            a.returns.iter().map(|&(i, m, _, _)| (x(i), m)),
            a.colour.stroke_width(3),
        ))?;
    }
    Ok(())
}

/// A linear f64 axis with the tick positions given (plotters' own choice
/// cannot be told to tick at 0 and ±10^k only).
struct Ticked {
    inner: RangedCoordf64,
    ticks: Vec<f64>,
}

impl Ticked {
    fn new(range: std::ops::Range<f64>, ticks: Vec<f64>) -> Self {
        Self {
            inner: range.into(),
            ticks,
        }
    }
}

impl Ranged for Ticked {
    type FormatOption = NoDefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(value, limit)
    }

    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.ticks.clone()
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.inner.range()
    }
}

impl ValueFormatter<f64> for Ticked {
    fn format_ext(&self, value: &f64) -> String {
        tick_label(*value)
    }
}

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Ticked>>;

fn configure_mesh<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    axes: &Axes<'_>,
    y_desc: &str,
    y_fmt: &dyn Fn(&f64) -> String,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    chart
        .configure_mesh()
        .x_labels(7)
        .x_label_formatter(&|v| tick_label(*v))
        .y_label_formatter(y_fmt)
        .x_desc(axes.x_desc)
        .y_desc(y_desc)
        .label_style((FAMILY, TICK_FONT).into_font().color(&BLACK))
        .axis_desc_style((FAMILY, AXIS_FONT).into_font().color(&BLACK))
        .bold_line_style(BLACK.mix(0.10).stroke_width(1))
        .light_line_style(TRANSPARENT)
        .axis_style(BLACK.stroke_width(1))
        .draw()?;
    Ok(())
}

fn draw_values<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    series: &CellSeries,
    axis: ValueAxis,
    axes: &Axes<'_>,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let f = |y: f64| match axis {
        ValueAxis::Linear => y,
        ValueAxis::SymLog => symlog(y),
    };
    let (lo, hi) = extent(series.agents.iter().flat_map(|a| {
        a.value_seeds
            .iter()
            .flat_map(|s| s.iter().map(|&(_, y)| f(y)))
            .chain(a.true_mean.iter().map(|&(_, m, _, _)| f(m)))
    }));
    let (lo, hi, ticks) = match axis {
        ValueAxis::Linear => {
            let (lo, hi) = padded(lo, hi, 0.05);
            (lo, hi, nice_ticks(lo, hi))
        }
        ValueAxis::SymLog => {
            let (lo, hi) = padded(lo, hi, 0.03);
            let (first, last) = (lo.ceil() as i64, hi.floor() as i64);
            let step = ((last - first) / 9 + 1).max(1);
            let ticks = (first..=last)
                .filter(|k| k % step == 0)
                .map(|k| k as f64)
                .collect();
            (lo, hi, ticks)
        }
    };
    let mut chart = ChartBuilder::on(area)
        .margin_top(8)
        .margin_left(12)
        .margin_right(36)
        .margin_bottom(8)
        .x_label_area_size(70)
        .y_label_area_size(110)
        .build_cartesian_2d(0.0..axes.x_max, Ticked::new(lo..hi, ticks))?;
    let y_desc = match axis {
        ValueAxis::Linear => "Estimated Value",
        ValueAxis::SymLog => "Estimated Value (symlog)",
    };
    let fmt_linear = |v: &f64| tick_label(*v);
    let fmt_symlog = |v: &f64| symlog_label(*v);
    let fmt: &dyn Fn(&f64) -> String = match axis {
        ValueAxis::Linear => &fmt_linear,
        ValueAxis::SymLog => &fmt_symlog,
    };
    configure_mesh(&mut chart, axes, y_desc, fmt)?;
    let x = |i: u64| i as f64 / axes.x_scale;
    for a in &series.agents {
        for seed in &a.value_seeds {
            chart.draw_series(LineSeries::new(
                seed.iter()
                    .filter(|(_, y)| y.is_finite())
                    .map(|&(i, y)| (x(i), f(y))),
                a.colour.mix(0.45).stroke_width(1),
            ))?;
        }
    }
    for a in &series.agents {
        let colour = a.colour;
        let truth: Vec<(f64, f64)> = a
            .true_mean
            .iter()
            .map(|&(i, m, _, _)| (x(i), f(m)))
            .collect();
        chart.draw_series(DottedLineSeries::new(truth, 0, 11, move |c| {
            Circle::new(c, 2, colour.filled())
        }))?;
        chart.draw_series(LineSeries::new(
            a.value_mean.iter().map(|&(i, m, _, _)| (x(i), f(m))),
            a.colour.stroke_width(3),
        ))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symlog_is_linear_near_zero_and_logarithmic_beyond() {
        assert_eq!(symlog(0.5), 0.5);
        assert_eq!(symlog(-1.0), -1.0);
        assert!((symlog(1000.0) - 4.0).abs() < 1e-12);
        assert!((symlog(-1e6) + 7.0).abs() < 1e-12);
        assert_eq!(symlog_label(0.0), "0");
        assert_eq!(symlog_label(1.0), "10⁰");
        assert_eq!(symlog_label(4.0), "10³");
        assert_eq!(symlog_label(-3.0), "−10²");
    }

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(nice_ticks(-130.0, 3300.0), [0.0, 1000.0, 2000.0, 3000.0]);
        assert_eq!(
            nice_ticks(0.0, 1.0),
            [0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]
        );
        assert_eq!(tick_label(2500.0), "2500");
        assert_eq!(tick_label(0.25), "0.25");
        assert_eq!(tick_label(2e6), "2e6");
    }
}
