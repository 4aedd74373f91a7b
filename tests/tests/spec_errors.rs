//! Every class of bad spec or bad flag: one short message naming the file,
//! the key and (for spec errors) the line and column, and exit code 2.

use std::path::Path;

use e2e::{arg, batchrl, temp_dir};

/// A valid spec, to which each case makes one change (lines numbered from 1).
const GOOD: &str = r#"name = "bad"
envs = ["Pendulum-v0"]
batches = ["random"]
seeds = [0, 1]
iterations = 100

[[agents]]
name = "BCQ"
config = { vae_hidden = 32 }

[eval]
every = 50

[batch.random]
transitions = 100

[scales.smoke]
iterations = 10
"#;

/// Runs `batchrl <cmd> FILE --out … --cache …` plus `extra`, expects exit 2
/// and a short message holding every fragment of `expect`; returns it.
fn rejects(dir: &Path, cmd: &str, file: &Path, extra: &[&str], expect: &[&str]) -> String {
    let out = dir.join("out");
    let cache = dir.join("cache");
    let mut args = vec![cmd, arg(file), "--out", arg(&out), "--cache", arg(&cache)];
    args.extend_from_slice(extra);
    let o = batchrl(&args);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(
        o.status.code(),
        Some(2),
        "{file:?} {extra:?}: exit code; stderr:\n{err}"
    );
    assert!(o.stdout.is_empty(), "{file:?}: nothing on stdout");
    assert!(err.starts_with("batchrl: "), "{err}");
    assert!(
        err.lines().count() <= 3,
        "{file:?}: a short message, not:\n{err}"
    );
    for word in ["panicked", "backtrace", "RUST_BACKTRACE"] {
        assert!(!err.contains(word), "{file:?}: {err}");
    }
    for fragment in expect {
        assert!(
            err.contains(fragment),
            "{file:?} {extra:?}: the message lacks {fragment:?}:\n{err}"
        );
    }
    assert!(!out.join("plan.json").exists(), "nothing was started");
    err
}

/// `GOOD` with line `line` (1-based) replaced by `with` (which may span lines).
fn edit(line: usize, with: &str) -> String {
    let mut lines: Vec<&str> = GOOD.lines().collect();
    lines[line - 1] = with;
    lines.join("\n") + "\n"
}

/// `GOOD` with `extra` appended.
fn append(extra: &str) -> String {
    format!("{GOOD}{extra}\n")
}

#[test]
fn each_class_of_bad_spec_is_one_clear_message_with_exit_2() {
    let dir = temp_dir("spec-errors");
    let good = dir.join("good.toml");
    std::fs::write(&good, GOOD).unwrap();
    for scale in ["paper", "smoke"] {
        let o = batchrl(&[
            "plan",
            arg(&good),
            "--scale",
            scale,
            "--out",
            arg(&dir.join("good-out")),
            "--cache",
            arg(&dir.join("cache")),
        ]);
        assert!(
            o.status.success(),
            "the base spec is valid: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }

    // (case, spec text, extra flags, what the message must say).
    let cases: Vec<(&str, String, Vec<&str>, Vec<&str>)> = vec![
        (
            "malformed",
            edit(3, r#"batches = ["random""#),
            vec![],
            // The missing `]` shows at the next line.
            vec!["malformed.toml:4:1", "expected `,`"],
        ),
        (
            "unclosed-table",
            edit(11, "[eval"),
            vec![],
            vec!["unclosed-table.toml:11:6", "unclosed table"],
        ),
        (
            "duplicate-key",
            edit(5, "iterations = 100\niterations = 200"),
            vec![],
            vec!["duplicate-key.toml:6:1", "`iterations`", "duplicate key"],
        ),
        (
            "missing-dataset",
            edit(
                3,
                r#"batches = ["random", { dataset = "no-such-dataset" }]"#,
            ),
            vec![],
            vec![
                "missing-dataset.toml:3:22",
                "batches.dataset",
                "no-such-dataset",
                "no such directory",
            ],
        ),
        (
            "dataset-key",
            edit(3, r#"batches = [{ dataset = "d", envs = "Hopper-v1" }]"#),
            vec![],
            vec![
                "dataset-key.toml:3:29",
                "batches",
                "unknown field `envs`",
                "`env`",
            ],
        ),
        (
            "batch-entry-type",
            edit(3, "batches = [3]"),
            vec![],
            vec![
                "batch-entry-type.toml:3:12",
                "a batch type's name or a table",
            ],
        ),
        (
            "unknown-top-key",
            edit(5, "iterations = 100\ncolour = \"blue\""),
            vec![],
            vec!["unknown-top-key.toml:6:1", "unknown field `colour`"],
        ),
        (
            "unknown-eval-key",
            edit(12, "evry = 50"),
            vec![],
            vec!["unknown-eval-key.toml:12:1", "eval", "`evry`", "`every`"],
        ),
        (
            "unknown-scale-agent",
            append(r#"agents = ["DDPG"]"#),
            vec!["--scale", "smoke"],
            vec![
                "unknown-scale-agent.toml:19:11",
                "agents",
                "unknown agent label 'DDPG'",
                "BCQ",
            ],
        ),
        (
            "unknown-scale-key",
            append("eval = { evry = 5 }"),
            vec!["--scale", "smoke"],
            vec![
                "unknown-scale-key.toml:19:10",
                "scales.smoke.eval",
                "`evry`",
            ],
        ),
        (
            "unknown-agent-field",
            edit(8, "name = \"BCQ\"\ncolour = 1"),
            vec![],
            vec!["unknown-agent-field.toml:9:1", "agents", "`colour`"],
        ),
        (
            "wrong-type",
            edit(5, r#"iterations = "many""#),
            vec![],
            vec!["wrong-type.toml:5:14", "iterations", "\"many\"", "u64"],
        ),
        (
            "wrong-type-eval",
            edit(12, "every = -3"),
            vec![],
            vec!["wrong-type-eval.toml:12:9", "eval.every", "-3"],
        ),
        (
            "wrong-type-seeds",
            edit(4, r#"seeds = ["zero"]"#),
            vec![],
            vec!["wrong-type-seeds.toml:4:10", "seeds"],
        ),
        (
            "missing-key",
            edit(3, ""),
            vec![],
            vec!["missing-key.toml", "`batches`"],
        ),
        (
            "unknown-env",
            edit(2, r#"envs = ["Pendulum-v0", "Hoper-v1"]"#),
            vec![],
            vec!["unknown-env.toml:2:24", "envs", "'Hoper-v1'", "Hopper-v1"],
        ),
        (
            "unknown-batch",
            edit(3, r#"batches = ["randm"]"#),
            vec![],
            vec!["unknown-batch.toml:3:12", "batches", "'randm'", "imperfect"],
        ),
        (
            "unknown-agent",
            edit(8, r#"name = "BCQX""#),
            vec![],
            vec!["unknown-agent.toml:8:8", "agents.algo", "'BCQX'", "DDPG"],
        ),
        (
            "label-without-algo",
            edit(8, r#"name = "BCQ-small""#),
            vec![],
            vec![
                "label-without-algo.toml:8:8",
                "agents.algo",
                "'BCQ-small'",
                "needs `algo`",
            ],
        ),
        (
            "unknown-algo",
            edit(8, "name = \"mine\"\nalgo = \"BQC\""),
            vec![],
            vec!["unknown-algo.toml:9:8", "agents.algo", "'BQC'"],
        ),
        (
            "unknown-agent-config",
            edit(9, "config = { phii = 0.1 }"),
            vec![],
            vec![
                "unknown-agent-config.toml:9:10",
                "agents.config (BCQ)",
                "`phii`",
                "`phi`",
            ],
        ),
        (
            "wrong-type-agent-config",
            edit(9, r#"config = { phi = "small" }"#),
            vec![],
            vec!["wrong-type-agent-config.toml:9:10", "agents.config (BCQ)"],
        ),
        (
            "duplicate-agent",
            edit(
                9,
                "config = { vae_hidden = 32 }\n[[agents]]\nname = \"BCQ\"",
            ),
            vec![],
            vec!["duplicate-agent.toml:11:8", "agents.name", "twice"],
        ),
        (
            "bcq-lambda",
            edit(9, "config = { lambda = 2 }"),
            vec![],
            vec!["bcq-lambda.toml:9:10", "agents.config (BCQ)", "lambda"],
        ),
        (
            "eval-every-zero",
            edit(12, "every = 0"),
            vec![],
            vec!["eval-every-zero.toml:12:9", "eval.every"],
        ),
        (
            "eval-gamma",
            edit(12, "every = 50\ngamma = 1.5"),
            vec![],
            vec!["eval-gamma.toml:13:9", "eval.gamma"],
        ),
        (
            "scale-eval-zero",
            append("eval = { every = 0 }"),
            vec!["--scale", "smoke"],
            vec!["scale-eval-zero.toml:19:18", "eval.every"],
        ),
        (
            "random-prob",
            edit(3, r#"batches = ["imperfect"]"#) + "[batch.imperfect]\nrandom_prob = 1.5\n",
            vec![],
            vec![
                "random-prob.toml:20:15",
                "batch.imperfect",
                "random_prob",
                "1.5",
            ],
        ),
        (
            "zero-transitions",
            edit(15, "transitions = 0"),
            vec![],
            vec!["zero-transitions.toml:15:15", "batch.random", "transitions"],
        ),
        (
            "seed-without-expert",
            edit(3, r#"batches = ["imitation"]"#).replace("seeds = [0, 1]", "seeds = [0, 7]"),
            vec![],
            vec!["seed-without-expert.toml:4:9", "seeds", "seed 7", "experts"],
        ),
        (
            "no-seeds",
            edit(4, "seeds = []"),
            vec![],
            vec!["no-seeds.toml:4:9", "seeds"],
        ),
        (
            "bad-name",
            edit(1, r#"name = "my spec""#),
            vec![],
            vec!["bad-name.toml:1:8", "name"],
        ),
        (
            "unknown-scale",
            GOOD.to_string(),
            vec!["--scale", "quick"],
            vec!["unknown-scale.toml", "'quick'", "paper, smoke"],
        ),
    ];
    for (case, spec, extra, expect) in &cases {
        let file = dir.join(format!("{case}.toml"));
        std::fs::write(&file, spec).unwrap();
        for cmd in ["run", "plan"] {
            rejects(&dir, cmd, &file, extra, expect);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// What a hostile user tries: names that would leave the results dir or
/// share one, repeated seeds, non-finite numbers, sizes no machine holds.
#[test]
fn hostile_specs_are_refused_before_anything_is_written() {
    let dir = temp_dir("spec-hostile");
    let long = format!("name = \"{}\"\nalgo = \"BCQ\"", "B".repeat(250));
    let cases: Vec<(&str, String, Vec<&str>, Vec<&str>)> = vec![
        (
            "scale-up",
            append("[scales.\"../../../X\"]\niterations = 5"),
            vec!["--scale", "../../../X"],
            vec!["scale-up.toml:19:10", "scales.../../../X", "scale's name"],
        ),
        (
            "scale-absolute",
            append("[scales.\"/tmp/X\"]\niterations = 5"),
            vec!["--scale", "/tmp/X"],
            vec!["scale-absolute.toml:19:10", "scale's name"],
        ),
        (
            "label-dotdot",
            edit(8, "name = \"..\"\nalgo = \"BCQ\""),
            vec![],
            vec!["label-dotdot.toml:8:8", "agents.name", "no directory"],
        ),
        (
            "label-collision",
            edit(
                8,
                "name = \"A/B\"\nalgo = \"BCQ\"\n[[agents]]\nname = \"A_B\"\nalgo = \"BC\"",
            ),
            vec![],
            vec!["label-collision.toml:11:8", "'A_B' and 'A/B'", "share"],
        ),
        (
            "label-long",
            edit(8, &long),
            vec![],
            vec!["label-long.toml:8:8", "250 characters", "at most 100"],
        ),
        (
            "seeds-twice",
            edit(4, "seeds = [0, 0]"),
            vec![],
            vec!["seeds-twice.toml:4:9", "seeds", "seed 0 appears twice"],
        ),
        (
            "envs-twice",
            edit(2, r#"envs = ["Pendulum-v0", "Pendulum-v0"]"#),
            vec![],
            vec!["envs-twice.toml:2:24", "envs", "twice"],
        ),
        (
            "batches-twice",
            edit(3, r#"batches = ["random", "random"]"#),
            vec![],
            vec!["batches-twice.toml:3:22", "batches", "twice"],
        ),
        (
            "envs-empty",
            edit(2, "envs = []"),
            vec![],
            vec!["envs-empty.toml:2:8", "envs", "lists no env"],
        ),
        (
            "batches-empty",
            edit(3, "batches = []"),
            vec![],
            vec!["batches-empty.toml:3:11", "batches", "lists no batch"],
        ),
        (
            "phi-nan",
            edit(9, "config = { phi = nan }"),
            vec![],
            vec![
                "phi-nan.toml:9:10",
                "agents.config (BCQ).phi",
                "not a finite number",
            ],
        ),
        (
            "gamma-nan",
            edit(12, "every = 50\ngamma = nan"),
            vec![],
            vec!["gamma-nan.toml:13:1", "eval.gamma", "not a finite number"],
        ),
        (
            "noise-inf",
            edit(
                15,
                "transitions = 100\n[batch.behavioral]\nexploration_noise = -inf",
            ),
            vec![],
            vec![
                "noise-inf.toml:17:1",
                "batch.behavioral.exploration_noise",
                "not a finite number",
            ],
        ),
        (
            "transitions-huge",
            edit(15, "transitions = 1_000_000_000_000"),
            vec![],
            vec![
                "transitions-huge.toml:15:1",
                "batch.random.transitions",
                "more than a batch holds",
            ],
        ),
        (
            "transitions-memory",
            edit(15, "transitions = 4_000_000_000"),
            vec![],
            vec![
                "transitions-memory.toml:15:1",
                "batch.random.transitions",
                "GiB of memory",
                "this machine has",
            ],
        ),
        (
            "vae-hidden-memory",
            edit(9, "config = { vae_hidden = 1_000_000 }"),
            vec![],
            vec![
                "vae-hidden-memory.toml:9:10",
                "agents.config (BCQ)",
                "BCQ on Pendulum-v0 needs about",
                "this machine has",
            ],
        ),
        (
            "sampled-actions-memory",
            edit(9, "config = { n_act = 100_000_000 }"),
            vec![],
            vec!["sampled-actions-memory.toml:9:10", "of memory"],
        ),
        (
            "widths-memory",
            edit(
                9,
                "config = { vae_hidden = 32 }\n[[agents]]\nname = \"TD3+BC\"\nconfig = { hidden = [200_000, 200_000] }",
            ),
            vec![],
            vec![
                "widths-memory.toml:12:10",
                "agents.config (TD3+BC)",
                "TiB of memory",
            ],
        ),
        (
            "batch-size-huge",
            edit(9, "config = { batch_size = 1_000_000_000_000 }"),
            vec![],
            vec!["batch-size-huge.toml:9:10", "batch_size", "[1, 65536]"],
        ),
        (
            "iterations-beyond-toml",
            edit(5, "iterations = 99999999999999999999"),
            vec![],
            vec![
                "iterations-beyond-toml.toml:5:14",
                "iterations",
                "beyond TOML's integer range",
            ],
        ),
    ];
    for (case, spec, extra, expect) in &cases {
        let file = dir.join(format!("{case}.toml"));
        std::fs::write(&file, spec).unwrap();
        for cmd in ["run", "plan"] {
            rejects(&dir, cmd, &file, extra, expect);
        }
    }
    // Not a spec: a device that never ends, a directory, a huge file.
    let huge = dir.join("huge.toml");
    std::fs::write(&huge, format!("{GOOD}#{}\n", "x".repeat(2 << 20))).unwrap();
    for (file, expect) in [
        (Path::new("/dev/zero"), "not a regular file"),
        (dir.as_path(), "not a regular file"),
        (huge.as_path(), "larger than 1024 KiB"),
    ] {
        rejects(&dir, "plan", file, &[], &[expect]);
        rejects(&dir, "run", file, &[], &[expect]);
    }
    // --out or --cache that cannot be a directory.
    let good = dir.join("good.toml");
    std::fs::write(&good, GOOD).unwrap();
    let file = dir.join("a-file");
    std::fs::write(&file, "x").unwrap();
    for (flag, path) in [
        ("--out", file.as_path()),
        ("--cache", Path::new("/dev/null")),
    ] {
        let o = batchrl(&["run", arg(&good), flag, arg(path)]);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert_eq!(o.status.code(), Some(2), "{flag}: {err}");
        assert!(
            err.contains("is not a directory") && err.contains(flag),
            "{err}"
        );
    }
    assert_eq!(std::fs::read(&file).unwrap(), b"x");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_files_and_flags_are_one_clear_message_with_exit_2() {
    let dir = temp_dir("flag-errors");
    let good = dir.join("good.toml");
    std::fs::write(&good, GOOD).unwrap();

    let missing = dir.join("no-such-spec.toml");
    rejects(&dir, "run", &missing, &[], &["no-such-spec.toml"]);
    rejects(&dir, "plan", &missing, &[], &["no-such-spec.toml"]);
    rejects(&dir, "run", &dir, &[], &[arg(&dir)]);

    for (flags, expect) in [
        (&["--shard", "3/2"][..], &["--shard 3/2"][..]),
        (&["--shard", "2/2"], &["--shard 2/2"]),
        (&["--shard", "0/0"], &["--shard 0/0"]),
        (&["--shard", "1"], &["--shard 1", "I/N"]),
        (&["--shard", "a/2"], &["--shard a/2"]),
        (&["--jobs", "0"], &["--jobs"]),
        (&["--seeds", "0,7"], &["--seeds", "seed 7"]),
        (
            &["--seeds", "0", "--scale", "smoke", "--seeds", "3"],
            &["seed 3"],
        ),
    ] {
        rejects(&dir, "run", &good, flags, expect);
    }
    // Flags clap itself rejects: exit 2 too (with clap's usage text).
    for flags in [&["--jobs", "x"][..], &["--bogus"], &["--shard"]] {
        let mut args = vec!["run", arg(&good)];
        args.extend_from_slice(flags);
        let o = batchrl(&args);
        assert_eq!(o.status.code(), Some(2), "{flags:?}");
        assert!(!dir.join("out").exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_scale_may_run_a_subset_of_the_agents() {
    let dir = temp_dir("spec-agent-subset");
    let file = dir.join("subset.toml");
    let text = GOOD.replace(
        "[eval]",
        "[[agents]]\nname = \"DDPG\"\n\n[[agents]]\nname = \"BC\"\n\n[eval]",
    ) + "agents = [\"BC\", \"BCQ\"]\n";
    std::fs::write(&file, text).unwrap();
    let plan = |scale: &str| {
        let o = batchrl(&[
            "plan",
            arg(&file),
            "--scale",
            scale,
            "--out",
            arg(&dir.join(scale)),
            "--cache",
            arg(&dir.join("cache")),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let paper = plan("paper");
    for agent in ["/BCQ/", "/DDPG/", "/BC/"] {
        assert!(paper.contains(agent), "paper has {agent}:\n{paper}");
    }
    let smoke = plan("smoke");
    assert!(smoke.contains("/BCQ/") && smoke.contains("/BC/"), "{smoke}");
    assert!(
        !smoke.contains("/DDPG/"),
        "the smoke scale drops DDPG:\n{smoke}"
    );
}
