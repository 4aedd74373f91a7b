//! `batchrl toy`'s library side through the public API: the report is
//! deterministic and shows the paper's closed forms.

use agents::tabular::toy_report;

#[test]
fn toy_report_is_deterministic_and_shows_closed_forms() {
    let first = toy_report(0.9, 3).unwrap().to_string();
    let second = toy_report(0.9, 3).unwrap().to_string();
    assert_eq!(first, second);
    // 1/(1 − 0.81) and 0.9/(1 − 0.81)
    assert!(
        first.contains("5.263158") && first.contains("4.736842"),
        "{first}"
    );
    assert!(
        first.contains("KBRL Gaussian τ = 1") && first.contains("a1,a1"),
        "{first}"
    );
    assert_ne!(first, toy_report(0.9, 4).unwrap().to_string());
}
