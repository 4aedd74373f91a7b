//! `batchrl env ...` and `batchrl bench env` as a user runs them.

use e2e::{batchrl, temp_dir};

/// (task, nq, nv, obs_dim, act_dim)
const TASKS: &[(&str, usize, usize, usize, usize)] = &[
    ("Hopper-v1", 6, 6, 11, 3),
    ("Walker2d-v1", 9, 9, 17, 6),
    ("HalfCheetah-v1", 9, 9, 17, 6),
    ("Reacher-v1", 4, 4, 11, 2),
    ("InvertedPendulum-v1", 2, 2, 4, 1),
    ("Pendulum-v0", 1, 1, 3, 1),
    ("Hopper-v5", 6, 6, 11, 3),
    ("Walker2d-v5", 9, 9, 17, 6),
    ("HalfCheetah-v5", 9, 9, 17, 6),
    ("Ant-v5", 15, 14, 105, 8),
    ("Reacher-v5", 4, 4, 10, 2),
    ("InvertedPendulum-v5", 2, 2, 4, 1),
];

#[test]
fn rollout_writes_the_documented_columns_for_every_task() {
    let dir = temp_dir("rollout");
    for &(name, nq, nv, obs, act) in TASKS {
        let out = dir.join(format!("{name}.csv"));
        let o = batchrl(&[
            "env",
            "rollout",
            "--env",
            name,
            "--seed",
            "0",
            "--steps",
            "1000",
            "--policy",
            "random",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let text = std::fs::read_to_string(&out).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let mut expected = vec!["t".to_string()];
        expected.extend((0..nq).map(|i| format!("qpos_{i}")));
        expected.extend((0..nv).map(|i| format!("qvel_{i}")));
        expected.extend((0..obs).map(|i| format!("obs_{i}")));
        expected.extend((0..act).map(|i| format!("action_{i}")));
        expected.extend(["reward", "terminal", "truncated"].map(String::from));
        assert_eq!(header, expected, "{name}");

        let rows: Vec<Vec<f64>> = lines
            .map(|l| l.split(',').map(|x| x.parse::<f64>().unwrap()).collect())
            .collect();
        assert!(!rows.is_empty());
        for (t, row) in rows.iter().enumerate() {
            assert_eq!(row.len(), header.len(), "{name} row {t}");
            assert_eq!(row[0], t as f64, "{name}: t column");
            // One episode: no row but the last ends it.
            if t + 1 < rows.len() {
                assert_eq!(
                    (row[row.len() - 2], row[row.len() - 1]),
                    (0.0, 0.0),
                    "{name} row {t}"
                );
            }
            let actions = &row[1 + nq + nv + obs..1 + nq + nv + obs + act];
            assert!(actions.iter().all(|a| a.abs() <= 3.0));
        }
        let last = rows.last().unwrap();
        match name {
            "Reacher-v1" | "Reacher-v5" => assert_eq!(
                (rows.len(), last[last.len() - 1]),
                (50, 1.0),
                "Reacher truncates at 50"
            ),
            "Pendulum-v0" => assert_eq!(
                (rows.len(), last[last.len() - 1]),
                (200, 1.0),
                "Pendulum truncates at 200"
            ),
            "HalfCheetah-v1" | "HalfCheetah-v5" => {
                assert_eq!((rows.len(), last[last.len() - 1]), (1000, 1.0))
            }
            // Random actions rarely flip or launch the ant: the time limit or a fall.
            "Ant-v5" => assert!(
                rows.len() == 1000 && last[last.len() - 1] == 1.0 || last[last.len() - 2] == 1.0
            ),
            "Hopper-v1"
            | "Walker2d-v1"
            | "InvertedPendulum-v1"
            | "Hopper-v5"
            | "Walker2d-v5"
            | "InvertedPendulum-v5" => {
                assert!(
                    rows.len() < 1000 && last[last.len() - 2] == 1.0,
                    "{name}: a random policy falls"
                )
            }
            _ => unreachable!(),
        }
        // Same seed, same file.
        let again = dir.join(format!("{name}-again.csv"));
        let o = batchrl(&[
            "env",
            "rollout",
            "--env",
            name,
            "--seed",
            "0",
            "--out",
            again.to_str().unwrap(),
        ]);
        assert!(o.status.success());
        assert_eq!(
            std::fs::read(&again).unwrap(),
            text.as_bytes(),
            "{name}: not deterministic"
        );
    }
    // --steps cuts an episode short; --policy zero gives zero actions.
    let out = dir.join("cut.csv");
    let o = batchrl(&[
        "env",
        "rollout",
        "--env",
        "HalfCheetah-v1",
        "--steps",
        "7",
        "--policy",
        "zero",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let text = std::fs::read_to_string(&out).unwrap();
    assert_eq!(text.lines().count(), 8);
    assert!(
        text.lines()
            .skip(1)
            .all(|l| l.split(',').skip(1 + 9 + 9 + 17).take(6).all(|a| a == "0"))
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn list_and_info_describe_the_tasks() {
    let o = batchrl(&["env", "list"]);
    assert!(o.status.success());
    let list = String::from_utf8(o.stdout).unwrap();
    for &(name, ..) in TASKS {
        assert!(list.contains(name), "{list}");
    }
    let o = batchrl(&["env", "info", "Walker2d-v1"]);
    assert!(o.status.success());
    let info = String::from_utf8(o.stdout).unwrap();
    for needle in [
        "obs_dim     17",
        "act_dim     6",
        "frame_skip  4",
        "dt          0.008",
        "max_steps   1000",
        "nq          9",
        "nv          9",
        "models/walker2d.xml",
        "sha256",
    ] {
        assert!(info.contains(needle), "missing {needle:?} in\n{info}");
    }
    let o = batchrl(&["env", "info", "Ant-v5"]);
    assert!(o.status.success());
    let info = String::from_utf8(o.stdout).unwrap();
    for needle in [
        "obs_dim     105",
        "act_dim     8",
        "dt          0.05",
        "models/ant.xml",
    ] {
        assert!(info.contains(needle), "missing {needle:?} in\n{info}");
    }
}

#[test]
fn bad_input_exits_2_with_one_clear_message() {
    let o = batchrl(&["env", "info", "Hopper-v9"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8(o.stderr).unwrap();
    assert!(
        err.contains("unknown env 'Hopper-v9'") && err.contains("Hopper-v1"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");

    let o = batchrl(&[
        "env",
        "rollout",
        "--env",
        "Hopper-v1",
        "--policy",
        "smart",
        "--out",
        "/tmp/x.csv",
    ]);
    assert_eq!(o.status.code(), Some(2));

    let o = batchrl(&[
        "env",
        "rollout",
        "--env",
        "Hopper-v1",
        "--out",
        "/nonexistent-dir/h.csv",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8(o.stderr).unwrap();
    assert!(err.contains("/nonexistent-dir/h.csv"), "{err}");
}

#[test]
fn bench_env_prints_both_rates() {
    let o = batchrl(&[
        "bench",
        "env",
        "--steps",
        "300",
        "--envs",
        "Hopper-v1,Ant-v5,Pendulum-v0",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8(o.stdout).unwrap();
    let hopper = table.lines().find(|l| l.starts_with("Hopper-v1")).unwrap();
    let cols: Vec<&str> = hopper.split_whitespace().collect();
    assert_eq!(cols.len(), 6, "{hopper}");
    assert!(cols[3].parse::<f64>().unwrap() > 0.0 && cols[4].parse::<f64>().unwrap() > 0.0);
    assert!(table.lines().any(|l| l.starts_with("Pendulum-v0")));
    // A task that carries derived values in its snapshots replays raw too.
    let ant = table.lines().find(|l| l.starts_with("Ant-v5")).unwrap();
    assert_eq!(ant.split_whitespace().count(), 6, "{ant}");
}
