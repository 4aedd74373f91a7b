//! `batchrl inspect` and `batchrl plot` on a synthetic results dir, as a user
//! runs them.

use std::path::Path;

use e2e::{arg, batchrl, temp_dir};

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn ok(args: &[&str]) -> String {
    let o = batchrl(args);
    assert!(
        o.status.success(),
        "{args:?}: {:?}\n{}",
        o.status,
        text(&o.stderr)
    );
    text(&o.stdout)
}

/// Exit code 2 with one short line.
fn bad(args: &[&str], expect: &str) {
    let o = batchrl(args);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert!(
        err.starts_with("batchrl: ") && err.lines().count() <= 3,
        "{err}"
    );
    assert!(err.contains(expect), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

/// A synthetic results dir laid out as `results/<spec>/<scale>`.
fn synthetic(name: &str) -> (std::path::PathBuf, eval::SyntheticResults) {
    let dir = temp_dir(name).join("synth").join("quick");
    let what = eval::write_synthetic_results(&dir).expect("synthetic results");
    (dir, what)
}

fn mcap(dir: &Path, env: &str, batch: &str, agent: &str, seed: u64) -> std::path::PathBuf {
    dir.join("runs")
        .join(env)
        .join(batch)
        .join(agent)
        .join(format!("seed{seed}.mcap"))
}

#[test]
fn inspect_tabulates_a_results_dir_and_describes_one_log() {
    let (dir, what) = synthetic("inspect");

    let table = ok(&["inspect", arg(&dir)]);
    assert!(table.starts_with("# synth / quick"), "{table}");
    for env in &what.envs {
        for batch in &what.batches {
            assert!(table.contains(&format!("## {env} — {batch}")), "{table}");
        }
    }
    for agent in &what.agents {
        // One row per env × batch.
        let rows = table
            .lines()
            .filter(|l| l.starts_with(&format!("| {agent} |")))
            .count();
        assert_eq!(rows, 4, "{agent}:\n{table}");
    }
    // The unfinished run counts as not done.
    assert!(table.contains("| ddpg | 2/3 |"), "{table}");
    assert!(table.contains("| bcq | 3/3 |"), "{table}");
    // The same table is written to summary.md.
    let summary = std::fs::read_to_string(dir.join("summary.md")).expect("summary.md");
    assert_eq!(summary.trim(), table.trim());

    // One finished log: channels with their counts, the config, the returns.
    let file = mcap(&dir, "Hopper", "imitation", "bcq", 1);
    let report = ok(&["inspect", arg(&file)]);
    assert!(report.contains("status: finished"), "{report}");
    let evals = what.iterations / 5000 + 1;
    let values = what.iterations / 2500 + 1;
    for (channel, count) in [
        ("/eval/return", evals),
        ("/value/estimate", values),
        ("/value/true", evals),
        ("/train/loss", evals),
        ("/batch/info", 1),
    ] {
        let line = report
            .lines()
            .find(|l| l.trim_start().starts_with(channel))
            .unwrap_or_else(|| panic!("no {channel} in:\n{report}"));
        assert!(
            line.contains(&format!(" {count} messages")),
            "{channel}: {line}"
        );
    }
    let behavioral = report
        .lines()
        .find(|l| l.trim_start().starts_with("/behavioral/return"))
        .unwrap_or("");
    assert!(behavioral.contains(" 0 messages"), "{report}");
    for word in ["Hopper", "imitation", "bcq", "\"seed\": 1"] {
        assert!(report.contains(word), "{word}: {report}");
    }

    // The synthetic unfinished log, and a finished one cut short, are unfinished, not errors.
    let (env, batch, agent, seed) = &what.unfinished;
    let report = ok(&["inspect", arg(&mcap(&dir, env, batch, agent, *seed))]);
    assert!(report.contains("status: unfinished"), "{report}");
    let cut = dir.join("cut.mcap");
    let bytes = std::fs::read(&file).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let report = ok(&["inspect", arg(&cut)]);
    assert!(report.contains("status: unfinished"), "{report}");
    let line = report
        .lines()
        .find(|l| l.trim_start().starts_with("/eval/return"))
        .unwrap();
    let n: u64 = line.split_whitespace().nth(1).unwrap().parse().unwrap();
    assert!(
        n > 0 && n < evals,
        "a prefix of the evaluations survives: {line}"
    );

    // What is not a run log or a results dir.
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file at all").unwrap();
    bad(&["inspect", arg(&junk)], "junk.mcap");
    bad(&["inspect", arg(&dir.join("nowhere"))], "nowhere");
    let empty = dir.join("empty-dir");
    std::fs::create_dir_all(&empty).unwrap();
    bad(&["inspect", arg(&empty)], "empty-dir");
    let _ = std::fs::remove_dir_all(dir.parent().unwrap().parent().unwrap());
}

#[test]
fn inspect_reads_a_results_dir_it_cannot_write() {
    // summary.md cannot be written (here a directory stands in its way, as
    // a read-only share would refuse it): the table is printed all the
    // same, with a warning, exit 0.
    let (dir, _) = synthetic("inspect-unwritable");
    std::fs::create_dir_all(dir.join("summary.md").join("x")).unwrap();
    let o = batchrl(&["inspect", arg(&dir)]);
    let err = text(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(text(&o.stdout).starts_with("# synth / quick"));
    assert!(
        err.contains("warning") && err.contains("summary.md"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(dir.parent().unwrap().parent().unwrap());
}

#[test]
fn inspect_csv_never_overwrites_the_results_own_files() {
    let (dir, what) = synthetic("csv-own-files");
    let log = mcap(&dir, &what.envs[0], &what.batches[0], &what.agents[0], 0);
    let before = std::fs::read(&log).unwrap();
    for target in [log.clone(), dir.join("summary.md")] {
        bad(
            &["inspect", arg(&dir), "--csv", arg(&target)],
            "one of the results' own files",
        );
    }
    assert_eq!(std::fs::read(&log).unwrap(), before);
    let _ = std::fs::remove_dir_all(dir.parent().unwrap().parent().unwrap());
}

#[test]
fn plot_writes_png_and_svg_figures() {
    let (dir, _) = synthetic("plot");

    // --out names a file in a directory that exists, as every --out.
    let png = dir.join("out").join("f.png");
    bad(
        &["plot", arg(&dir), "--out", arg(&png)],
        "is not a directory",
    );
    assert!(!dir.join("out").exists(), "no directory made");
    std::fs::create_dir(dir.join("out")).unwrap();
    ok(&["plot", arg(&dir), "--out", arg(&png)]);
    let bytes = std::fs::read(&png).unwrap();
    assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n") && bytes.len() > 10_000);

    let svg = dir.join("out").join("f.svg");
    ok(&["plot", arg(&dir), "--out", arg(&svg)]);
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.contains("<svg") && text.trim_end().ends_with("</svg>"));

    // Without --out: figures/<spec>.png and .svg, their paths on stdout.
    let printed = ok(&["plot", arg(&dir)]);
    let paths: Vec<&str> = printed.lines().collect();
    assert_eq!(paths.len(), 2, "{printed}");
    for (p, ext) in paths.iter().zip(["png", "svg"]) {
        let p = Path::new(p);
        assert_eq!(p, dir.join("figures").join(format!("synth.{ext}")));
        assert!(std::fs::metadata(p).unwrap().len() > 1000);
    }
    // Drawn under temporary names renamed into place: none is left.
    let names: Vec<String> = std::fs::read_dir(dir.join("figures"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");

    let jpg = dir.join("out").join("f.jpg");
    bad(&["plot", arg(&dir), "--out", arg(&jpg)], "jpg");
    assert!(!jpg.exists());
    bad(&["plot", arg(&dir.join("nowhere"))], "nowhere");

    // A log that cannot be read is left out and named, as inspect lists it.
    let (dir, what) = synthetic("plot-unreadable");
    let broken = mcap(&dir, &what.envs[0], &what.batches[0], &what.agents[0], 0);
    std::fs::write(&broken, b"not an mcap file").unwrap();
    let o = batchrl(&["plot", arg(&dir)]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("warning") && err.contains(&*broken.to_string_lossy()),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(dir.parent().unwrap().parent().unwrap());
}

#[test]
fn inspect_writes_every_series_as_one_table_that_pandas_reads_exactly() {
    let (dir, _) = synthetic("csv");
    let csv = dir.join("..").join("series.csv");
    let o = batchrl(&["inspect", arg(&dir), "--csv", arg(&csv)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).starts_with("# synth / quick"),
        "the summary too"
    );

    // What the table must hold: every readable log's three series.
    let results = eval::load_results(&dir).unwrap();
    let mut want = Vec::new();
    for cell in &results.cells {
        for agent in &cell.agents {
            for run in &agent.runs {
                let r = &run.record;
                let key = |it: u64, metric: &str, v: f64| {
                    let who = format!("{}\t{}\t{}", cell.env, cell.batch, agent.agent);
                    (format!("{who}\t{}\t{it}\t{metric}", run.seed), v)
                };
                want.extend(
                    r.eval_return
                        .iter()
                        .map(|m| key(m.iteration, "/eval/return", m.mean)),
                );
                want.extend(
                    r.value_estimate
                        .iter()
                        .map(|m| key(m.iteration, "/value/estimate", m.q_mean)),
                );
                want.extend(
                    r.true_value
                        .iter()
                        .map(|m| key(m.iteration, "/value/true", m.mc_mean)),
                );
            }
        }
    }
    assert!(want.len() > 100, "{} rows", want.len());
    assert!(
        text(&o.stderr).contains(&format!("{} rows written", want.len())),
        "{}",
        text(&o.stderr)
    );

    let o = std::process::Command::new(e2e::python())
        .arg(e2e::python_script("csv_check.py"))
        .arg(&csv)
        .output()
        .expect("python runs");
    assert!(o.status.success(), "{}", text(&o.stderr));
    let got: Vec<(String, f64)> = text(&o.stdout)
        .lines()
        .map(|l| {
            let (key, v) = l.rsplit_once('\t').unwrap();
            (key.to_string(), v.parse().unwrap())
        })
        .collect();
    assert_eq!(got.len(), want.len());
    for ((gk, gv), (wk, wv)) in got.iter().zip(&want) {
        assert_eq!(gk, wk);
        assert!(
            gv.to_bits() == wv.to_bits() || (gv.is_nan() && wv.is_nan()),
            "{wk}: pandas read {gv:e}, the log holds {wv:e}"
        );
    }

    // A file is not a results dir; nothing is written.
    let one = mcap(&dir, "Hopper-v1", "final", "BCQ", 0);
    let other = dir.join("..").join("other.csv");
    bad(
        &["inspect", arg(&one), "--csv", arg(&other)],
        "--csv needs a results dir",
    );
    assert!(!other.exists());
}
