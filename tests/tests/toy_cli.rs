//! `batchrl toy` as a user runs it.

use e2e::batchrl;

#[test]
fn toy_prints_the_closed_forms_and_theorem_4() {
    let o = batchrl(&["toy", "--gamma", "0.9"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report = String::from_utf8(o.stdout).unwrap();
    // 1/(1−γ²) and γ/(1−γ²) at γ = 0.9.
    assert!(
        report.contains("5.263158") && report.contains("4.736842"),
        "{report}"
    );
    let kbrl = report
        .lines()
        .find(|l| l.starts_with("KBRL Gaussian τ = 1"))
        .unwrap();
    assert!(kbrl.contains("a1,a1"), "KBRL's degenerate policy: {kbrl}");
    let bcql = report
        .lines()
        .find(|l| l.starts_with("BCQL (Q0 = 0)") && l.contains("e-"))
        .unwrap();
    assert!(bcql.contains("0/100"), "BCQL stays in the batch: {bcql}");
    assert_eq!(
        batchrl(&["toy", "--gamma", "0.9"]).stdout,
        report.as_bytes(),
        "deterministic"
    );

    let o = batchrl(&["toy", "--gamma", "1.0"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("γ"));
    // A negative discount is a value to refuse, not a flag to misread.
    let o = batchrl(&["toy", "--gamma", "-0.5"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("-0.5") && err.contains("[0, 1)"), "{err}");
}

#[test]
fn toy_reads_its_spec_and_scale() {
    let spec = e2e::spec_path("../../experiments/toy.toml");
    let out = e2e::temp_dir("toy").join("report.txt");
    let o = batchrl(&[
        "toy",
        "--spec",
        spec.to_str().unwrap(),
        "--scale",
        "smoke",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report = String::from_utf8(o.stdout).unwrap();
    assert!(
        report.contains("10 random deterministic MDPs"),
        "the smoke scale's 10 MDPs: {report}"
    );
    assert_eq!(std::fs::read_to_string(&out).unwrap(), report);
    let o = batchrl(&["toy", "--spec", spec.to_str().unwrap(), "--scale", "huge"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("scale 'huge'"));
}

/// Impossible or oversized toy settings: exit 2, one line naming the file,
/// line, column and key, before any work.
#[test]
fn bad_toy_specs_name_the_file_line_and_key() {
    let dir = e2e::temp_dir("toy-bad");
    let good = std::fs::read_to_string(e2e::spec_path("../../experiments/toy.toml")).unwrap();
    for (case, from, to, expect) in [
        (
            "huge",
            "states = 20",
            "states = 100_000_000",
            ":10:10: states: ",
        ),
        (
            "no-actions",
            "actions = 4",
            "actions = 0",
            ":11:11: actions: must be at least 1",
        ),
        (
            "gamma",
            "gamma = 0.99",
            "gamma = 1.0",
            ":7:9: gamma: must lie in [0, 1)",
        ),
        (
            "scale",
            "mdps = 10\n",
            "mdps = 0\n",
            ":17:8: scales.smoke.mdps: must lie in",
        ),
    ] {
        let file = dir.join(format!("{case}.toml"));
        assert!(good.contains(from), "{from}");
        std::fs::write(&file, good.replacen(from, to, 1)).unwrap();
        let o = e2e::batchrl(&["toy", "--spec", e2e::arg(&file), "--scale", "smoke"]);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert_eq!(o.status.code(), Some(2), "{case}: {err}");
        assert!(o.stdout.is_empty(), "{case}: no report");
        assert!(
            err.contains(&format!("{}{expect}", file.display())),
            "{case}: {err}"
        );
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
