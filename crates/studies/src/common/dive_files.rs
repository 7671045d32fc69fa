//! The dive folder's `mosaic.json` and `camera.toml`, for the studies that measure a mosaic against
//! the simulator's truth; errors name the file.

use mosaic::output::MosaicReport;
use std::path::Path;

/// `DIVE/mosaic.json`.
pub fn read_report(dive: &Path) -> Result<MosaicReport, String> {
    let json = dive.join("mosaic.json");
    serde_json::from_str(&std::fs::read_to_string(&json).map_err(|e| format!("{}: {e}", json.display()))?)
        .map_err(|e| format!("{}: {e}", json.display()))
}

/// `DIVE/camera.toml`.
pub fn read_camera(dive: &Path) -> Result<types::CameraModel, String> {
    let path = dive.join("camera.toml");
    toml::from_str(&std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?)
        .map_err(|e| format!("{}: {e}", path.display()))
}
