//! The mosaic's quality as the images themselves tell it, with no truth: what a user of a real dive can
//! check (issue 23's figures of `mosaic.json`). Simulated dives add the truth's figures elsewhere.

use crate::html::Table;
use mosaic::output::MosaicReport;

/// The quality table of a mosaic: the pairs' residuals, the tie points' reprojection, the scale's
/// evidence, the estimated lens, the share drawn on measured relief, the seams. Rows whose figure the
/// mosaic did not compute are left out.
pub fn table(rep: &MosaicReport) -> Table {
    let mut rows: Vec<Vec<String>> = Vec::new();
    let mut row = |what: &str, figure: String, reads: &str| {
        rows.push(vec![what.to_string(), figure, reads.to_string()]);
    };
    if let Some(reg) = &rep.registration {
        let mut rms: Vec<f64> = reg
            .pairs
            .iter()
            .map(|p| p.aligned_rms_px)
            .filter(|r| r.is_finite())
            .collect();
        if let Some(median) = types::stats::median(&mut rms) {
            let worst = rms.iter().copied().fold(0.0, f64::max);
            row(
                "pairs after global alignment",
                format!("{} pairs: median {median:.2} px, worst {worst:.2} px", rms.len()),
                "how well each pair's matches agree with the one layout",
            );
        }
        if let Some(b) = &reg.stats.bundle {
            row(
                "tie points' reprojection",
                format!(
                    "{:.2} px RMS ({:.2} px before), {} points seen {} times",
                    b.rms_px, b.rms_px_initial, b.points, b.observations
                ),
                "the 3D bottom against every picture of it",
            );
            if let Some(scale) = &b.scale {
                row(
                    "scale",
                    scale.to_string(),
                    "the altitude soundings against the tie points",
                );
            }
            if let Some(c) = &b.calibration {
                row("camera", c.summary(), "estimated in the adjustment");
            }
        }
    }
    if let Some(q) = &rep.relief_quality {
        row(
            "drawn on measured relief",
            format!(
                "{:.1} % of {} px; the rest a median {:.1} cm (95 %: {:.1} cm) from it",
                100.0 * q.on_measured_relief,
                q.drawn_px,
                100.0 * q.beyond_median_m,
                100.0 * q.beyond_p95_m
            ),
            "where the height map was measured; see the quality raster",
        );
    }
    if let Some(s) = &rep.seams {
        row(
            "seams",
            format!(
                "step across {} seams {:.3} blended vs {:.3} unblended (ratio {:.2})",
                s.seam_pairs, s.blended_step, s.unblended_step, s.ratio
            ),
            "below 1: the blend hides the seams",
        );
    }
    Table {
        title: "Mosaic quality (from the images, no truth)".into(),
        header: ["measure", "figure", "what it says"].map(String::from).to_vec(),
        rows,
    }
}
