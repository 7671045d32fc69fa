//! Reads the tie points `inspecsub mosaic` writes beside the mosaic (`mosaic-ties.csv`).

use mosaic::bundle::TiePoint;
use std::path::Path;

use super::csv_columns;

/// `north_m,east_m,down_m,views,rms_px` rows as tie points.
pub fn read_ties(path: &Path) -> anyhow::Result<Vec<TiePoint>> {
    let rows = csv_columns::read_columns(path, ["north_m", "east_m", "down_m", "views", "rms_px"])?;
    Ok(rows
        .iter()
        .map(|r| TiePoint {
            position: [r[0], r[1], r[2]],
            views: r[3] as u32,
            rms_px: r[4] as f32,
        })
        .collect())
}
