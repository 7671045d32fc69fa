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
use dive_io::DiveFolder;
use dive_io::folder::{MultiviewTargetRow, read_json, write_json_pretty};
use serde::{Deserialize, Serialize};
use std::path::Path;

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
    let folder = DiveFolder::new(dive);
    let rows: Vec<MultiviewTargetRow> = shells
        .iter()
        .map(|k| MultiviewTargetRow {
            x: k.position[0],
            y: k.position[1],
            z: k.position[2],
            length_m: k.length_m,
            views: k.views,
            residual_m: k.residual_m,
            strength: k.strength,
        })
        .collect();
    folder.write_multiview_targets(&rows)?;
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
    write_json_pretty(&folder.targets_multiview_score_json(), &score)?;
    Ok(MultiViewOutcome {
        shells,
        frames: frames.len(),
        ties: ties.len(),
        evaluation,
    })
}

/// Reads `DIVE/targets-multiview-score.json` back.
pub fn read_multiview_score(dive: &Path) -> Result<MultiViewScore, DiveFileError> {
    Ok(read_json(&DiveFolder::new(dive).targets_multiview_score_json())?)
}
