//! The post-2019 baselines through the whole protocol, as a user runs them:
//! `batchrl run` on a spec with BCQ, TD3+BC, IQL and CQL writes, for each,
//! a finished log with returns, value estimates, Monte Carlo true values
//! and the agent's own losses, and the summary and figure show all four;
//! `experiments/modern.toml` plans fig2's cells for the four agents.

use e2e::{arg, assert_ok, batchrl, files_with_ext, finished_log, spec_path, temp_dir, text};

/// The agents of `tests/specs/modern.toml` with the losses each logs.
const AGENTS: [(&str, &str, &[&str]); 4] = [
    ("BCQ", "BCQ", &["actor", "critic", "vae", "vae_recon"]),
    ("TD3+BC", "TD3_BC", &["actor", "critic"]),
    ("IQL", "IQL", &["actor", "critic", "value"]),
    ("CQL", "CQL", &["actor", "alpha", "critic", "penalty"]),
];

#[test]
fn every_modern_baseline_runs_the_papers_protocol_end_to_end() {
    let dir = temp_dir("modern");
    let (out, cache) = (dir.join("out"), dir.join("cache"));
    let spec = spec_path("modern.toml");
    let o = batchrl(&[
        "run",
        arg(&spec),
        "--scale",
        "smoke",
        "--out",
        arg(&out),
        "--cache",
        arg(&cache),
        "--jobs",
        "2",
    ]);
    assert_ok(&o, "run");

    for (label, dir_name, losses) in AGENTS {
        let logs = files_with_ext(&out.join("runs"), "mcap");
        let log = logs
            .iter()
            .find(|p| p.to_string_lossy().contains(&format!("/{dir_name}/")))
            .unwrap_or_else(|| panic!("no log of {label} in {logs:?}"));
        let r = finished_log(log);
        let meta = r.meta.as_ref().expect("run metadata");
        assert_eq!(meta.extra["agent"], label);
        let at = |its: Vec<u64>| its;
        assert_eq!(
            at(r.eval_return.iter().map(|m| m.iteration).collect()),
            [0, 100, 200],
            "{label}"
        );
        assert_eq!(
            at(r.value_estimate.iter().map(|m| m.iteration).collect()),
            [0, 50, 100, 150, 200],
            "{label}"
        );
        assert!(
            r.value_estimate.iter().all(|v| v.q_mean.is_finite()),
            "{label}: {:?}",
            r.value_estimate
        );
        assert_eq!(r.true_value.len(), 3, "{label}: Monte Carlo true values");
        for loss in &r.train_loss {
            let names: Vec<&str> = loss.losses.keys().map(String::as_str).collect();
            assert_eq!(names, losses, "{label}");
            assert!(loss.losses.values().all(|v| v.is_finite()), "{label}");
        }
        assert_eq!(r.train_loss.len(), 4, "{label}");
    }

    let summary = std::fs::read_to_string(out.join("summary.md")).expect("summary.md");
    for (label, _, _) in AGENTS {
        assert!(
            summary.contains(&format!("| {label} | 1/1 | 200 |")),
            "{label} in:\n{summary}"
        );
    }
    let png = std::fs::read(out.join("figures/e2e-modern.png")).expect("the figure");
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"));
    let svg = std::fs::read_to_string(out.join("figures/e2e-modern.svg")).expect("the SVG");
    for (label, _, _) in AGENTS {
        assert!(svg.contains(label), "{label} in the figure's legend");
    }
}

#[test]
fn the_modern_spec_plans_fig2s_cells_for_the_four_agents() {
    let dir = temp_dir("modern-plan");
    let spec = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments/modern.toml");
    for (scale, seeds) in [("quick", 3), ("smoke", 1)] {
        let o = batchrl(&[
            "plan",
            arg(&spec),
            "--scale",
            scale,
            "--out",
            arg(&dir.join(scale)),
            "--cache",
            arg(&dir.join("cache")),
        ]);
        assert_ok(&o, "plan");
        let plan = text(&o.stdout);
        for (label, dir_name, _) in AGENTS {
            for batch in ["final", "concurrent", "imitation", "imperfect"] {
                let runs = plan
                    .lines()
                    .filter(|l| l.contains(&format!(" run/Hopper-v1/{batch}/{dir_name}/seed")))
                    .count();
                assert_eq!(runs, seeds, "{scale}: {label} on {batch} in:\n{plan}");
            }
        }
    }
}
