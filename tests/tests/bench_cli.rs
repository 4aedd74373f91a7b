//! `batchrl bench nn` and `bench agent` as a user runs them (timings are not
//! checked, only the tables).

use e2e::batchrl;

#[test]
fn bench_nn_prints_gflops_against_the_sgemm_peak() {
    let o = batchrl(&["bench", "nn", "--seconds", "0.05"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8(o.stdout).unwrap();
    for case in [
        "sgemm 2048",
        "750→750, batch 100 forward",
        "750→750, batch 100 backward",
        "[1000,17]→750→750→3 forward",
        "[1000,17]→750→750→3 predict",
    ] {
        let line = table
            .lines()
            .find(|l| l.contains(case))
            .unwrap_or_else(|| panic!("no {case:?} in\n{table}"));
        // … GFLOP/s, the peak sampled with the case, % of it.
        let numbers: Vec<f64> = line
            .split_whitespace()
            .rev()
            .skip(1)
            .take(2)
            .map(|x| x.parse().unwrap())
            .collect();
        assert!(numbers.iter().all(|&x| x > 0.0), "{line}");
        assert!(line.trim_end().ends_with('%'), "{line}");
    }
    let o = batchrl(&["bench", "nn", "--seconds", "0"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn bench_agent_prints_iterations_and_the_share_of_the_peak() {
    let o = batchrl(&["bench", "agent", "--agents", "BC,DDPG", "--seconds", "0.05"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8(o.stdout).unwrap();
    for dims in ["(11, 3)", "(17, 6)"] {
        // iter/s, GFLOP/iter, GFLOP/s, peak, the share with its '%'; then
        // the reference count and its share, or dashes without one (BC).
        for (agent, reference) in [("BC ", false), ("DDPG ", true)] {
            let line = table
                .lines()
                .find(|l| l.starts_with(agent) && l.contains(dims))
                .unwrap_or_else(|| panic!("no {agent}{dims} row in\n{table}"));
            let fields: Vec<&str> = line.split_whitespace().skip(3).collect();
            assert_eq!(fields.len(), 7, "{line}");
            let numbers: Vec<f64> = fields
                .iter()
                .filter(|&&x| x != "—")
                .map(|x| x.trim_end_matches('%').parse().unwrap())
                .collect();
            assert_eq!(numbers.len(), if reference { 7 } else { 5 }, "{line}");
            assert!(numbers.iter().all(|&x| x > 0.0), "{line}");
            assert!(fields[4].ends_with('%'), "{line}");
            if reference {
                assert!(fields[6].ends_with('%'), "{line}");
                // The reference count is larger: it adds gradients nothing reads.
                assert!(numbers[5] > numbers[1], "{line}");
            } else {
                assert_eq!(&fields[5..], ["—", "—"], "{line}");
            }
        }
    }
    let o = batchrl(&["bench", "agent", "--agents", "NoSuchAgent"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn bench_flags_out_of_range_are_refused_before_any_output() {
    for args in [
        &["bench", "nn", "--state-dim", "100000000"][..],
        &["bench", "nn", "--action-dim", "0"],
        &["bench", "plan", "--cells", "0"],
        &["bench", "plan", "--cells", "100000000000"],
        &["bench", "env", "--steps", "0"],
        &["bench", "env", "--repeats", "0"],
        &["bench", "env", "--envs", "Nope-v1"],
    ] {
        let o = batchrl(args);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(o.stdout.is_empty(), "{args:?}: printed before refusing");
        assert!(
            err.starts_with("batchrl: ") && err.lines().count() == 1,
            "{err}"
        );
    }
}
