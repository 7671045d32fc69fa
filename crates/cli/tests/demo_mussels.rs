//! Issue 7's counting criterion on the whole chain: a shorter demo dive (the semi-autonomous Mequinenza
//! mission flown in the simulator, navigated, mosaicked, shells detected) finds the simulator's truth
//! mussels with precision ≥ 0.9 and recall ≥ 0.8. The score removes one translation for the whole mosaic
//! and one per part of it that registration did not link (see `report::targets::evaluate`), nothing else.
//!
//! Minutes of rendering and mosaicking, so ignored in the default suite; run it in release:
//! `cargo test --release -p inspecsub --test demo_mussels -- --ignored --nocapture`
//! (`DEMO_MUSSELS_DURATION=S` for another dive length, default 200 s: the descent and the first lane and
//! a half).
//!
//! It does not pass yet: the 270 s demo scores precision 0.37 and recall 0.36. The detector alone, on the
//! dive's truth orthophoto, scores 0.89 / 0.96 (`crates/report/tests/targets_dive.rs`); what it loses on the
//! mosaic is the mosaic's geometry (13.7 px RMS against the truth after the best similarity, issue 6), which
//! moves shells beyond the 1.5 cm match radius.

use std::process::Command;

#[derive(serde::Deserialize, Debug)]
struct Score {
    precision: f64,
    recall: f64,
    true_positives: usize,
}

#[derive(serde::Deserialize, Debug)]
struct TargetsScore {
    found: usize,
    truth_in_coverage: usize,
    score: Option<Score>,
}

#[test]
#[ignore = "minutes in release; fails today (see the module doc)"]
fn a_short_demo_dive_counts_the_true_mussels() {
    let duration = std::env::var("DEMO_MUSSELS_DURATION").unwrap_or_else(|_| "200".into());
    let dir = std::env::temp_dir().join(format!("inspecsub-demo-mussels-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_inspecsub"))
        .args(["demo", "--duration", &duration, "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "demo failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "mosaic.tif",
        "mosaic.png",
        "nav.csv",
        "targets.csv",
        "report.html",
    ] {
        assert!(dir.join(f).exists(), "the demo did not write {f}");
    }
    let text = std::fs::read_to_string(dir.join("targets-score.json")).unwrap();
    let s: TargetsScore = serde_json::from_str(&text).unwrap();
    println!("{s:?}");
    let score = s.score.expect("the simulated dive has truth");
    assert!(
        s.truth_in_coverage >= 30,
        "too few true shells under the mosaic to measure: {}",
        s.truth_in_coverage
    );
    assert!(score.true_positives > 0 && s.found > 0);
    assert!(
        score.precision >= 0.9 && score.recall >= 0.8,
        "precision {:.3}, recall {:.3} ({} found, {} true shells in coverage)",
        score.precision,
        score.recall,
        s.found,
        s.truth_in_coverage
    );
    let _ = std::fs::remove_dir_all(&dir);
}
