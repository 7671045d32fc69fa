//! Issue 7's counting criterion on the whole chain: a shorter demo dive (the semi-autonomous Mequinenza
//! mission flown in the simulator, navigated, mosaicked, shells counted) finds the simulator's truth
//! mussels with precision ≥ 0.9 and recall ≥ 0.8. The demo counts twice: on the mosaic
//! (`targets-score.json`: one translation for the whole mosaic and one per part of it that registration
//! did not link, see `targets::score::evaluate`) and in the frames themselves, triangulated
//! (`targets-multiview-score.json`: one translation for the whole dive, see
//! `targets::multiview::evaluate_shells`). The criterion is asserted on the multiview count, which must
//! also find at least as many of the true shells as the mosaic's (their coverages differ: the mosaic is
//! drawn only where its height map is measured, so its scores are over fewer shells).
//!
//! Minutes of rendering and mosaicking, so ignored in the default suite; run it in release:
//! `cargo test --release -p inspecsub --test cli_tests demo_mussels:: -- --ignored --nocapture`
//! (`DEMO_MUSSELS_DURATION=S` for another dive length, default 200 s: the descent and the first lane and
//! a half).
//!
//! What limits the multiview count is the per-frame detection: a shell seen whole by two frames but
//! missed is mostly detected in one frame or none (on the right edge of the only two frames that see
//! it, or on the sediment at a boulder's foot seen from over its top, beyond the detector's reach);
//! lowering the detector's floors only trades precision for recall along the same curve. The figures of
//! this build are in `docs/results.md`; the detector alone, on the dive's truth orthophoto, is checked by
//! `crates/targets/tests/targets_dive.rs`.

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
#[ignore = "minutes of rendering and mosaicking: run it in release (see the module doc)"]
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
        mv.score.true_positives >= score.true_positives,
        "multiview found {} true shells, the mosaic {}",
        mv.score.true_positives,
        score.true_positives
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
