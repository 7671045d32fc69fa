//! What the tests of several crates share: the pieces of synthetic input that must be the same wherever a
//! test builds them, and the few calls to outside programs (GDAL) that read our files back. Kept here once
//! instead of copied into each crate's tests; a dev-dependency only.
#![deny(missing_docs)]

/// A 64-bit hash of the integer lattice point (`i`, `j`) in layer `k`: a multiplicative mix of the
/// coordinates finished with SplitMix64-style xor-shift-multiply steps. The tests' value-noise textures
/// read it at the corners of their cells, each mapping the bits to [0, 1] its own way.
pub fn lattice_hash(i: i64, j: i64, k: u64) -> u64 {
    let mut h =
        (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F) ^ k;
    h ^= h >> 29;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 32;
    h
}

/// GDAL, the real consumer of our GeoTIFFs, for the read-back tests.
pub mod gdal {
    use std::process::Command;

    /// Whether `gdalinfo` runs. Without it a read-back test is skipped with a notice, except under CI
    /// (`CI=true`), where that is a failure.
    pub fn available() -> bool {
        let found = Command::new("gdalinfo")
            .arg("--version")
            .output()
            .map(|o| o.status.success())
            .unwrap_or(false);
        if !found {
            if std::env::var("CI").is_ok_and(|v| v == "true" || v == "1") {
                panic!("gdalinfo is required under CI (install gdal-bin)");
            }
            eprintln!(
                "NOTICE: gdalinfo not found; skipping the GDAL read-back test (apt-get install gdal-bin)"
            );
        }
        found
    }

    /// The six numbers of `geoTransform` in `gdalinfo -json`'s output (origin easting, pixel width, row
    /// rotation, origin northing, column rotation, pixel height).
    pub fn geo_transform(info: &serde_json::Value) -> Vec<f64> {
        info["geoTransform"]
            .as_array()
            .expect("gdalinfo -json gives a geoTransform")
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    }
}
