//! Issue 7's counting criterion on the whole chain: a shorter demo dive (the semi-autonomous Mequinenza
//! mission flown in the simulator, navigated, mosaicked, shells counted) finds the simulator's truth
//! mussels with precision ≥ 0.9 and recall ≥ 0.8. The demo counts twice: on the mosaic
//! (`targets-score.json`: one translation for the whole mosaic and one per part of it that registration
//! did not link, see `report::targets::evaluate`) and in the frames themselves, triangulated
//! (`targets-multiview-score.json`: one translation for the whole dive, see
//! `report::multiview::evaluate_shells`). The criterion is asserted on the multiview count, which must
//! also be at least the mosaic's.
//!
//! Minutes of rendering and mosaicking, so ignored in the default suite; run it in release:
//! `cargo test --release -p inspecsub --test demo_mussels -- --ignored --nocapture`
//! (`DEMO_MUSSELS_DURATION=S` for another dive length, default 200 s: the descent and the first lane and
//! a half).
//!
//! It does not pass yet. On the 200 s dive (the test's default) the multiview count scores precision
//! 0.91, recall 0.68 (126 true shells seen by two frames) and the mosaic count 0.71 / 0.51 (164 in
//! coverage), so the test passes its first check and stops at the recall. The last stop's build scored
//! 0.67 / 0.56 and 0.71 / 0.52: the bundle adjustment now gates its first matching pass with the
//! registration's homographies too, which ties the frames hovering at the dive's start to the lane
//! (their cameras 3–4 cm off before, about 1 cm now). On the 270 s demo dive the multiview count scores
//! 0.88 / 0.78 and the mosaic count 0.77 / 0.71 (0.92 / 0.83 with the simulator's true poses: what the
//! per-frame detection and the association leave). The detector alone, on the dive's truth orthophoto,
//! scores 0.89 / 0.96 (`crates/report/tests/targets_dive.rs`). What is left is geometric (issue 6): the
//! hovering frames' centimetre, and the ortho-mosaic's error on the boulders' steep sides.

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

#[derive(serde::Deserialize, Debug)]
struct MultiViewEvaluation {
    score: Score,
    truth_in_coverage: usize,
}

#[derive(serde::Deserialize, Debug)]
struct MultiViewScore {
    found: usize,
    evaluation: Option<MultiViewEvaluation>,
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
    let text = std::fs::read_to_string(dir.join("targets-multiview-score.json")).unwrap();
    let m: MultiViewScore = serde_json::from_str(&text).unwrap();
    println!("{m:?}");
    let mv = m.evaluation.expect("the simulated dive has truth");
    assert!(
        mv.truth_in_coverage >= 30 && m.found > 0,
        "too few true shells seen by two frames to measure: {}",
        mv.truth_in_coverage
    );
    assert!(
        mv.score.precision >= score.precision && mv.score.recall >= score.recall,
        "multiview {:.3} / {:.3} below the mosaic's {:.3} / {:.3}",
        mv.score.precision,
        mv.score.recall,
        score.precision,
        score.recall
    );
    assert!(
        mv.score.precision >= 0.9 && mv.score.recall >= 0.8,
        "multiview precision {:.3}, recall {:.3} ({} found, {} true shells seen by two frames); mosaic \
         {:.3} / {:.3}",
        mv.score.precision,
        mv.score.recall,
        m.found,
        mv.truth_in_coverage,
        score.precision,
        score.recall
    );
    let _ = std::fs::remove_dir_all(&dir);
}
