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
    use std::path::Path;
    use std::process::Command;

    /// Whether `gdalinfo` runs. Without it a read-back test is skipped with a notice, except under CI
    /// (`CI=true`), where that is a failure.
    pub fn available() -> bool {
        tools_available(&["gdalinfo"])
    }

    /// Whether `gdalinfo` and `ogrinfo` (the vector layers) both run; as [`available`] otherwise.
    pub fn available_with_ogr() -> bool {
        tools_available(&["gdalinfo", "ogrinfo"])
    }

    fn tools_available(tools: &[&str]) -> bool {
        let found = tools.iter().all(|tool| {
            Command::new(tool)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success())
        });
        if !found {
            let names = tools.join(" and ");
            if std::env::var("CI").is_ok_and(|v| v == "true" || v == "1") {
                panic!("{names} required under CI (install gdal-bin)");
            }
            eprintln!(
                "NOTICE: {names} not found; skipping the GDAL read-back test (apt-get install gdal-bin)"
            );
        }
        found
    }

    /// The pixels of a one-band Float32 raster as GDAL decodes them: `gdal_translate -of ENVI` to `raw`
    /// (raw little-endian floats, row by row), read back.
    pub fn f32_band(tif: &Path, raw: &Path) -> Vec<f32> {
        let st = Command::new("gdal_translate")
            .args(["-q", "-of", "ENVI"])
            .arg(tif)
            .arg(raw)
            .status()
            .expect("gdal_translate runs");
        assert!(st.success(), "gdal_translate {} failed", tif.display());
        std::fs::read(raw)
            .unwrap()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    }

    /// `ogrinfo -ro -al -so` of a vector layer (its summary: geometry, feature count, CRS, fields), which
    /// must succeed.
    pub fn ogr_summary(path: &Path) -> String {
        let out = Command::new("ogrinfo")
            .args(["-ro", "-al", "-so"])
            .arg(path)
            .output()
            .expect("ogrinfo runs");
        assert!(
            out.status.success(),
            "ogrinfo: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    /// Whether an `ogrinfo` summary names WGS 84 as the layer's CRS (GDAL 3 writes its WKT as `GEOGCRS`,
    /// GDAL 2 as `GEOGCS`).
    pub fn is_wgs84(summary: &str) -> bool {
        summary.contains("GEOGCRS[\"WGS 84\"") || summary.contains("GEOGCS[\"WGS 84\"")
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
