//! The multiview count of a dive folder and its products.

use super::associate::Shell;
use super::config::MultiViewConfig;
use super::evaluate::{MultiViewEvaluation, evaluate_shells};
use super::frames::{RANGE_BANDS, dive_frames};
use super::poses::with_adjusted_cameras;
use super::ties::{TIE_MIN_INLIERS, registration_ties};
use super::triangulate::triangulate;
use crate::detect::TargetConfig;
use crate::dive_files::{self, read_truth_3d, read_truth_views};
use crate::error::DiveFileError;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The multiview count's shells in the dive folder.
pub const TARGETS_MULTIVIEW_CSV: &str = "targets-multiview.csv";
/// Its figures, read back by the report.
pub const TARGETS_MULTIVIEW_SCORE_JSON: &str = "targets-multiview-score.json";

/// What the multiview count of a dive found, and its score against truth when the dive has it.
#[derive(Debug, Clone)]
pub struct MultiViewOutcome {
    /// The shells, {W}.
    pub shells: Vec<Shell>,
    /// Frames detected.
    pub frames: usize,
    /// Registration ties used.
    pub ties: usize,
    /// Against `truth/targets.csv`.
    pub evaluation: Option<MultiViewEvaluation>,
}

/// The figures of `targets-multiview-score.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MultiViewScore {
    /// Shells found.
    pub found: usize,
    /// Frames detected.
    pub frames: usize,
    /// Against truth.
    pub evaluation: Option<MultiViewEvaluation>,
}

/// The multiview count of a dive folder (images, `camera.toml`, `nav.csv`, `mosaic.json` for the
/// registration's ties): detects shells in every frame, triangulates them, writes `targets-multiview.csv`
/// (`x,y,z,length_m,views,residual_m,strength`, {W}) and, when the dive has truth, scores them (match radius: the largest
/// shell's radius, 1.5 cm) into `targets-multiview-score.json`.
pub fn run_dive(
    dive: &Path,
    cfg: &TargetConfig,
    mv: &MultiViewConfig,
) -> Result<MultiViewOutcome, DiveFileError> {
    let report = dive_files::read_mosaic_report(dive)?;
    let max_range = RANGE_BANDS.iter().map(|b| b[1]).fold(0.0, f64::max);
    let (camera, frames) = dive_frames(dive, cfg, &RANGE_BANDS, 1)?;
    let frames = with_adjusted_cameras(&report, frames, &camera);
    let ties = registration_ties(&report, &frames, &camera, TIE_MIN_INLIERS, false);
    let shells = triangulate(&frames, &camera, &ties, mv);
    let out = dive.join(TARGETS_MULTIVIEW_CSV);
    let mut csv = String::from("x,y,z,length_m,views,residual_m,strength\n");
    for k in &shells {
        csv.push_str(&format!(
            "{:.4},{:.4},{:.4},{:.4},{},{:.4},{:.3}\n",
            k.position[0], k.position[1], k.position[2], k.length_m, k.views, k.residual_m, k.strength
        ));
    }
    std::fs::write(&out, csv).map_err(|e| DiveFileError::file(&out, e))?;
    let evaluation = match read_truth_3d(dive)? {
        Some(truth) => {
            let views = read_truth_views(dive, truth.len())?;
            Some(evaluate_shells(
                &shells,
                &truth,
                &frames,
                &camera,
                0.5 * cfg.max_diameter_m,
                dive_files::offset_search_radius(dive),
                mv.min_views.max(2),
                max_range,
                views.as_ref(),
            ))
        }
        None => None,
    };
    let score = MultiViewScore {
        found: shells.len(),
        frames: frames.len(),
        evaluation: evaluation.clone(),
    };
    let spath = dive.join(TARGETS_MULTIVIEW_SCORE_JSON);
    let text = serde_json::to_string_pretty(&score).map_err(|e| DiveFileError::file(&spath, e))?;
    std::fs::write(&spath, text).map_err(|e| DiveFileError::file(&spath, e))?;
    Ok(MultiViewOutcome {
        shells,
        frames: frames.len(),
        ties: ties.len(),
        evaluation,
    })
}

/// Reads `DIVE/targets-multiview-score.json` back.
pub fn read_multiview_score(dive: &Path) -> Result<MultiViewScore, DiveFileError> {
    let path = dive.join(TARGETS_MULTIVIEW_SCORE_JSON);
    let text = std::fs::read_to_string(&path).map_err(|e| DiveFileError::file(&path, e))?;
    serde_json::from_str(&text).map_err(|e| DiveFileError::file(&path, e))
}
