//! An RGB + alpha COG read by GDAL: bands Red/Green/Blue/Alpha, an alpha mask, the pixels as written,
//! and the overviews. Without `gdalinfo` the test is skipped with a notice, except under CI
//! (`CI=true`), where that is a failure.

use inspecsub_mosaic as mosaic;
use mosaic::geotiff::{Bands, CogWriter, GeoTiffSpec};
use std::process::Command;

fn gdal_available() -> bool {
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
            "NOTICE: gdalinfo not found; skipping the GDAL RGB read-back test (apt-get install gdal-bin)"
        );
    }
    found
}

#[test]
fn gdal_reads_an_rgb_cog_as_red_green_blue_alpha_with_its_pixels() {
    if !gdal_available() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("inspecsub-geotiff-rgb-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("mosaic.tif");
    let (w, h) = (600usize, 300usize);
    let spec = GeoTiffSpec {
        width: w as u32,
        height: h as u32,
        epsg: 32755,
        origin_easting_m: 522_962.5,
        origin_northing_m: 5_178_950.5,
        pixel_size_m: 0.0025,
        tile_px: 256,
        deflate_level: 6,
    };
    // Each band its own pattern, so a swapped or shifted band shows.
    let mut rgb = vec![0u8; 3 * w * h];
    let mut alpha = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let k = y * w + x;
            if x > 30 {
                rgb[3 * k] = (x % 256) as u8;
                rgb[3 * k + 1] = (y % 256) as u8;
                rgb[3 * k + 2] = ((x + 3 * y) % 251) as u8;
                alpha[k] = 255;
            }
        }
    }
    let mut writer = CogWriter::with_bands(&path, spec, Bands::RgbAlpha).unwrap();
    for (y0, rows) in [(0usize, 100usize), (100, 1), (101, 199)] {
        writer
            .write_rgb_rows(
                &rgb[3 * y0 * w..3 * (y0 + rows) * w],
                &alpha[y0 * w..(y0 + rows) * w],
                rows,
            )
            .unwrap();
    }
    writer.finish().unwrap();

    let out = Command::new("gdalinfo").arg("-json").arg(&path).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("ERROR") && !stderr.contains("Warning"),
        "gdalinfo complained: {stderr}"
    );
    let info: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(info["metadata"]["IMAGE_STRUCTURE"]["LAYOUT"], "COG");
    let bands = info["bands"].as_array().unwrap();
    let interp: Vec<&str> = bands
        .iter()
        .map(|b| b["colorInterpretation"].as_str().unwrap())
        .collect();
    assert_eq!(interp, ["Red", "Green", "Blue", "Alpha"]);
    for b in &bands[..3] {
        assert_eq!(b["mask"]["flags"], serde_json::json!(["PER_DATASET", "ALPHA"]));
        assert_eq!(
            b["overviews"].as_array().unwrap().len(),
            2,
            "600×300 → 300×150 → 150×75"
        );
    }
    let wkt = info["coordinateSystem"]["wkt"].as_str().unwrap();
    assert!(wkt.contains("ID[\"EPSG\",32755]"), "{wkt}");

    // The pixels, band by band, exactly as written.
    let raw = dir.join("readback.raw");
    let st = Command::new("gdal_translate")
        .args(["-q", "-of", "ENVI", "-co", "INTERLEAVE=BSQ"])
        .arg(&path)
        .arg(&raw)
        .status()
        .unwrap();
    assert!(st.success());
    let bytes = std::fs::read(&raw).unwrap();
    assert_eq!(bytes.len(), 4 * w * h);
    for c in 0..3 {
        let band: Vec<u8> = (0..w * h).map(|k| rgb[3 * k + c]).collect();
        assert!(
            bytes[c * w * h..(c + 1) * w * h] == band[..],
            "band {} differs",
            c + 1
        );
    }
    assert!(bytes[3 * w * h..] == alpha[..], "the alpha band differs");
    let _ = std::fs::remove_dir_all(&dir);
}
