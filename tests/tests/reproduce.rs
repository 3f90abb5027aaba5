#![allow(clippy::unwrap_used, clippy::disallowed_methods)] // tests: panics are failures
//! Issue 10: `emslev reproduce thesis --fast` runs (exit 0: no row's verdict regressed) and the
//! committed docs/thesis-report.md is what the command gives today: every row computed in fast
//! mode appears there with the same verdict and the same emslev value.

mod harness;
use harness::*;

fn rows(md: &str) -> Vec<(String, String, String)> {
    md.lines()
        .filter(|l| {
            l.starts_with("| ") && !l.starts_with("| item") && !l.contains("(skipped: --fast)")
        })
        .map(|l| {
            let c: Vec<&str> = l.split(" | ").collect();
            let id = c[0]
                .trim_start_matches("| ")
                .split(" — ")
                .next()
                .unwrap()
                .to_string();
            (
                id,
                c[3].to_string(),
                c[6].trim_end_matches(" |").to_string(),
            )
        })
        .collect()
}

#[test]
fn fast_reproduction_matches_the_committed_report() {
    let dir = TempDir::new("repro");
    let out = emslev(&["reproduce", "thesis", "--fast", "--out", &dir.path("r")]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let fast = std::fs::read_to_string(dir.path("r/thesis-report.md")).unwrap();
    let committed = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/thesis-report.md"
    ))
    .unwrap();
    let (f, c) = (rows(&fast), rows(&committed));
    assert!(f.len() >= 20, "{}", f.len());
    for r in &f {
        assert!(c.contains(r), "row {r:?} differs from docs/thesis-report.md: regenerate with `emslev reproduce thesis --out docs`");
    }
    assert!(
        c.len() == f.len() + 2,
        "the full report has the two slow rows more"
    );
    // The verdicts are counted at the top.
    assert!(
        committed.contains("**28 agree · 19 differ · 1 not computable**"),
        "{committed}"
    );
}
