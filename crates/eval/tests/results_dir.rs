//! `inspect` and `plot` on a synthetic results dir.

use eval::plot::{LEGEND_HEIGHT, PAIR_WIDTH, ROW_HEIGHT};
use eval::summary::mean_std;
use eval::{
    InspectError, PlotError, RunLogReader, SummaryError, ValueAxis, inspect, load_results,
    plot_results, plot_results_default, render, summary_markdown, write_summary,
    write_synthetic_results,
};
use std::path::PathBuf;

fn temp_dir(name: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    let dir = std::env::temp_dir().join(format!("eval-test-{name}-{}-{nanos}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `<tmp>/results/synthetic/quick` holding the synthetic runs.
fn synthetic(name: &str) -> (PathBuf, PathBuf, eval::SyntheticResults) {
    let root = temp_dir(name);
    let dir = root.join("results/synthetic/quick");
    let s = write_synthetic_results(&dir).unwrap();
    (root, dir, s)
}

#[test]
fn plot_writes_png_and_svg_with_a_panel_pair_per_cell() {
    let (root, dir, s) = synthetic("plot");
    let results = load_results(&dir).unwrap();
    let png = root.join("out/fig.png");
    let layout = render(&results, &png).unwrap();
    assert_eq!(layout.envs, s.envs);
    assert_eq!(layout.batches, s.batches);
    assert_eq!(layout.agents, s.agents);
    assert_eq!(layout.width, 2 * PAIR_WIDTH);
    assert_eq!(layout.height, LEGEND_HEIGHT + 2 * ROW_HEIGHT);
    assert_eq!(layout.panels.len(), 4);
    for p in &layout.panels {
        assert_eq!(p.title, format!("{} — {}", p.env, p.batch));
        assert_eq!(s.envs[p.col], p.env);
        assert_eq!(s.batches[p.row], p.batch);
        // DDPG's estimate diverges on imitation data only.
        let expect = if p.batch == "imitation" {
            ValueAxis::SymLog
        } else {
            ValueAxis::Linear
        };
        assert_eq!(p.value_axis, expect, "{}", p.title);
    }

    // The PNG decodes at the layout's size, and each panel pair shows
    // BCQ's red (returns) and DDPG's blue (values) inside its own area.
    let decoder = png::Decoder::new(std::fs::File::open(&png).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (layout.width, layout.height));
    assert_eq!(info.color_type, png::ColorType::Rgb);
    let pixel = |x: u32, y: u32| {
        let i = ((y * info.width + x) * 3) as usize;
        (buf[i], buf[i + 1], buf[i + 2])
    };
    for p in &layout.panels {
        let (x0, y0) = p.origin;
        let (w, h) = p.size;
        let has = |colour: (u8, u8, u8), xs: std::ops::Range<u32>| {
            xs.flat_map(|x| (y0..y0 + h).map(move |y| (x, y)))
                .any(|(x, y)| pixel(x, y) == colour)
        };
        assert!(
            has((214, 39, 40), x0..x0 + w / 2),
            "{}: no BCQ return",
            p.title
        );
        assert!(
            has((31, 119, 180), x0 + w / 2..x0 + w),
            "{}: no DDPG value",
            p.title
        );
    }

    let svg_path = root.join("out/fig.svg");
    render(&results, &svg_path).unwrap();
    let svg = std::fs::read_to_string(&svg_path).unwrap();
    assert!(svg.starts_with("<svg"));
    assert!(svg.contains(&format!("width=\"{}\"", layout.width)));
    for p in &layout.panels {
        assert!(svg.contains(&p.title), "SVG lacks {}", p.title);
    }
    for text in [
        "BCQ",
        "DDPG",
        "Behavioral",
        "Average Return",
        "Estimated Value",
        "Estimated Value (symlog)",
        "Time steps (1e5)",
    ] {
        assert!(svg.contains(text), "SVG lacks {text}");
    }

    // The CLI's defaults: figures/<spec>.png and .svg in the results dir.
    let written = plot_results_default(&dir).unwrap();
    assert_eq!(
        written,
        [
            dir.join("figures/synthetic.png"),
            dir.join("figures/synthetic.svg")
        ]
    );
    for f in &written {
        assert!(std::fs::metadata(f).unwrap().len() > 10_000);
    }
    assert_eq!(
        plot_results(&dir, &root.join("one.svg")).unwrap(),
        [root.join("one.svg")]
    );
    let bad = plot_results(&dir, &root.join("fig.jpg")).unwrap_err();
    assert!(matches!(bad, PlotError::Format { .. }), "{bad}");
    assert!(bad.to_string().contains("fig.jpg"));
    std::fs::remove_dir_all(root).unwrap();
}

#[test]
fn each_panel_pairs_time_axis_ends_at_its_own_cells_last_iteration() {
    let (root, dir, s) = synthetic("time-axis");
    // Leave HalfCheetah/final only its unfinished run (150 000 of 300 000
    // iterations), as a row of shorter runs would be (e.g. the final batch
    // beside a concurrent one that lasts as long as its behavioural
    // training).
    let (env, batch, agent, seed) = &s.unfinished;
    let cell = dir.join("runs").join(env).join(batch);
    for a in &s.agents {
        for k in &s.seeds {
            if (a, k) != (agent, seed) {
                std::fs::remove_file(cell.join(a).join(format!("seed{k}.mcap"))).unwrap();
            }
        }
    }
    let layout = eval::plot::figure_layout(&load_results(&dir).unwrap());
    assert_eq!(layout.panels.len(), 4);
    for p in &layout.panels {
        let expect = if (&p.env, &p.batch) == (env, batch) {
            s.iterations / 2
        } else {
            s.iterations
        };
        assert_eq!(p.last_iteration, expect, "{}", p.title);
    }
    std::fs::remove_dir_all(root).unwrap();
}

#[test]
fn summary_has_a_table_per_cell_with_seed_counts_and_means() {
    let (root, dir, s) = synthetic("summary");
    let md = summary_markdown(&dir).unwrap();
    assert!(md.starts_with("# synthetic / quick"), "{md}");
    let sections: Vec<&str> = md.split("\n## ").skip(1).collect();
    assert_eq!(sections.len(), 4, "{md}");
    let mut i = 0;
    for env in &s.envs {
        for batch in &s.batches {
            let section = sections[i];
            i += 1;
            assert!(
                section.starts_with(&format!("{env} — {batch}\n")),
                "{section}"
            );
            let rows: Vec<&str> = section
                .lines()
                .filter(|l| l.starts_with("| ") && !l.starts_with("| agent"))
                .collect();
            assert_eq!(rows.len(), s.agents.len(), "{section}");
            for (agent, row) in s.agents.iter().zip(rows) {
                let cols: Vec<&str> = row.split('|').map(str::trim).collect();
                assert_eq!(cols[1], agent);
                let unfinished =
                    (env, batch, agent) == (&s.unfinished.0, &s.unfinished.1, &s.unfinished.2);
                let done = if unfinished { "2/3" } else { "3/3" };
                assert_eq!(cols[2], done, "{row}");
                // Final return: the mean ± std over seeds of the last evaluation.
                let last: Vec<f64> = s
                    .seeds
                    .iter()
                    .map(|k| {
                        let path = dir.join(format!("runs/{env}/{batch}/{agent}/seed{k}.mcap"));
                        RunLogReader::open(&path)
                            .unwrap()
                            .eval_return
                            .last()
                            .unwrap()
                            .mean
                    })
                    .collect();
                let (m, sd) = mean_std(&last).unwrap();
                assert_eq!(cols[4], format!("{m:.1} ± {sd:.1}"), "{row}");
                let best: f64 = cols[5].parse().unwrap();
                assert!(best >= last.iter().copied().fold(f64::MIN, f64::max) - 0.05);
                // DDPG's estimate on imitation data is far above its true value.
                let q: f64 = cols[6].parse().unwrap();
                let v: f64 = cols[7].parse().unwrap();
                if agent == "ddpg" && batch == "imitation" {
                    assert!(q > 1e5 && v < 100.0, "{row}");
                } else {
                    assert!(q > 0.0 && v > 0.0, "{row}");
                }
                let behavioral: f64 = cols[8].parse().unwrap();
                assert!(behavioral > 1000.0, "{row}");
                // Late spread: per seed, the population std of the returns
                // evaluated after half the last iteration, then the mean.
                let spreads: Vec<f64> = s
                    .seeds
                    .iter()
                    .map(|k| {
                        let path = dir.join(format!("runs/{env}/{batch}/{agent}/seed{k}.mcap"));
                        let evals = RunLogReader::open(&path).unwrap().eval_return;
                        let last = evals.last().unwrap().iteration;
                        let late: Vec<f64> = evals
                            .iter()
                            .filter(|e| e.iteration * 2 > last)
                            .map(|e| e.mean)
                            .collect();
                        assert!(late.len() >= 2, "{path:?}: {} late evaluations", late.len());
                        let mean = late.iter().sum::<f64>() / late.len() as f64;
                        (late.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>()
                            / late.len() as f64)
                            .sqrt()
                    })
                    .collect();
                let spread = spreads.iter().sum::<f64>() / spreads.len() as f64;
                assert_eq!(cols[9], format!("{spread:.1}"), "{row}");
            }
        }
    }
    assert_eq!(write_summary(&dir).unwrap(), md);
    assert_eq!(std::fs::read_to_string(dir.join("summary.md")).unwrap(), md);
    assert_eq!(inspect(&dir).unwrap(), md);
    std::fs::remove_dir_all(root).unwrap();
}

#[test]
fn inspect_reports_one_file_and_says_when_it_is_unfinished() {
    let (root, dir, s) = synthetic("inspect");
    let (env, batch, agent, seed) = &s.unfinished;
    let file = dir.join(format!("runs/{env}/{batch}/{agent}/seed{seed}.mcap"));
    let report = inspect(&file).unwrap();
    for text in [
        "status: unfinished",
        "/eval/return",
        "31 messages",
        "/value/estimate",
        "61 messages",
        "iterations: 0 .. 150000",
        "\"value_every\": 2500",
        "last return:",
        "best return (after iteration 0):",
        "last value estimate:",
        "last true value:",
        "time span: ",
    ] {
        assert!(report.contains(text), "report lacks {text:?}:\n{report}");
    }
    let finished = dir.join(format!("runs/{env}/{batch}/bcq/seed0.mcap"));
    assert!(inspect(&finished).unwrap().contains("status: finished"));

    let missing = inspect(&root.join("nothing")).unwrap_err();
    assert!(matches!(missing, InspectError::Missing { .. }));
    let empty = root.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let e = summary_markdown(&empty).unwrap_err();
    assert!(matches!(e, SummaryError::NotResultsDir { .. }), "{e}");
    std::fs::create_dir_all(empty.join("runs")).unwrap();
    let e = summary_markdown(&empty).unwrap_err();
    assert!(matches!(e, SummaryError::NoRuns { .. }), "{e}");
    std::fs::remove_dir_all(root).unwrap();
}
