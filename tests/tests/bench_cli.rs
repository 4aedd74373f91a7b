//! `batchrl bench nn` as a user runs it (timings are not checked, only the table).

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
    ] {
        let line = table
            .lines()
            .find(|l| l.contains(case))
            .unwrap_or_else(|| panic!("no {case:?} in\n{table}"));
        let gflops: f64 = line
            .split_whitespace()
            .rev()
            .nth(1)
            .unwrap()
            .parse()
            .unwrap();
        assert!(gflops > 0.0, "{line}");
        assert!(line.trim_end().ends_with('%'), "{line}");
    }
    let o = batchrl(&["bench", "nn", "--seconds", "0"]);
    assert_eq!(o.status.code(), Some(2));
}
