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
