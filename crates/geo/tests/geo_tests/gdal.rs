//! GDAL, the real consumer of our GeoTIFFs, for the read-back tests.

use std::process::Command;

/// Whether `gdalinfo` runs. Without it a read-back test is skipped with a notice, except under CI
/// (`CI=true`), where that is a failure.
pub fn gdal_available() -> bool {
    let found = Command::new("gdalinfo")
        .arg("--version")
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !found {
        if std::env::var("CI").is_ok_and(|v| v == "true" || v == "1") {
            panic!("gdalinfo is required under CI (install gdal-bin)");
        }
        eprintln!("NOTICE: gdalinfo not found; skipping the GDAL read-back test (apt-get install gdal-bin)");
    }
    found
}
