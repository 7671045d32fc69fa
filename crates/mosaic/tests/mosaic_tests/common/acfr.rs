//! The shared ACFR frame runs (`shared/data/underwater/acfr/`) for the real-photograph tests, and the
//! geotransform inverse both check the mosaics with.

use geo::geotiff::GeoTransform;
use std::path::{Path, PathBuf};

/// The folder of ACFR runs, or None (and a SKIPPED line) where the shared data is absent.
pub fn acfr() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/underwater/acfr");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!("SKIPPED: {} is absent", dir.display());
        None
    }
}

/// The runs (sub-folders) of the ACFR folder, in name order.
pub fn runs(root: &Path) -> Vec<PathBuf> {
    let mut runs: Vec<PathBuf> = std::fs::read_dir(root)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_dir())
        .collect();
    runs.sort();
    runs
}

/// The map point → pixel inverse of a geotransform.
pub fn inverse(t: &GeoTransform) -> impl Fn(f64, f64) -> (f64, f64) + use<> {
    let c = t.0;
    let det = c[1] * c[5] - c[2] * c[4];
    move |x, y| {
        let (dx, dy) = (x - c[0], y - c[3]);
        ((c[5] * dx - c[2] * dy) / det, (-c[4] * dx + c[1] * dy) / det)
    }
}
