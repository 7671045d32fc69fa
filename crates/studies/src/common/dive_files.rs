//! The dive folder's `mosaic.json` and `camera.toml`, for the studies that measure a mosaic against
//! the simulator's truth; errors name the file.

use anyhow::Context;
use mosaic::output::MosaicReport;
use std::path::Path;

/// `DIVE/mosaic.json`.
pub fn read_report(dive: &Path) -> anyhow::Result<MosaicReport> {
    let json = dive.join("mosaic.json");
    serde_json::from_str(&std::fs::read_to_string(&json).with_context(|| json.display().to_string())?)
        .with_context(|| json.display().to_string())
}

/// `DIVE/camera.toml`.
pub fn read_camera(dive: &Path) -> anyhow::Result<types::CameraModel> {
    let path = dive.join("camera.toml");
    toml::from_str(&std::fs::read_to_string(&path).with_context(|| path.display().to_string())?)
        .with_context(|| path.display().to_string())
}
