//! The GeoTIFF read by its real consumer, GDAL: CRS, geotransform, bands, alpha, tiling, compression,
//! overviews and the pixels themselves. Without `gdalinfo` the test is skipped with a notice, except
//! under CI (`CI=true`), where that is a failure.

use inspecsub_geo::geotiff::{Bands, CogWriter, GeoTiffSpec};
use std::path::{Path, PathBuf};
use std::process::Command;

fn scratch_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("inspecsub-geotiff-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A 700 × 530 raster: a ramp pattern with a hole of no coverage.
fn pattern(w: usize, h: usize) -> (Vec<u8>, Vec<u8>) {
    let mut gray = vec![0u8; w * h];
    let mut alpha = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let (dx, dy) = (x as f64 - 500.0, y as f64 - 150.0);
            let covered = dx * dx + dy * dy > 80.0 * 80.0 && x > 20;
            if covered {
                gray[y * w + x] = ((x * 7 + y * 3) % 251) as u8;
                alpha[y * w + x] = 255;
            }
        }
    }
    (gray, alpha)
}

fn write(path: &Path, spec: &GeoTiffSpec, gray: &[u8], alpha: &[u8]) {
    let w = spec.width as usize;
    let mut writer = CogWriter::create(path, spec.clone()).unwrap();
    // Stream in uneven chunks, as the blender does.
    let mut y = 0;
    for chunk in [100usize, 256, 1, 173] {
        writer
            .write_rows(
                &gray[y * w..(y + chunk) * w],
                &alpha[y * w..(y + chunk) * w],
                chunk,
            )
            .unwrap();
        y += chunk;
    }
    assert_eq!(y, spec.height as usize);
    writer.finish().unwrap();
}

fn spec() -> GeoTiffSpec {
    GeoTiffSpec {
        width: 700,
        height: 530,
        epsg: 32631,
        origin_easting_m: 301_234.56,
        origin_northing_m: 4_600_321.25,
        pixel_size_m: 0.0025,
        tile_px: 256,
        deflate_level: 6,
    }
}

#[test]
fn gdal_reads_crs_geotransform_bands_tiling_overviews_and_pixels() {
    if !testkit::gdal::available() {
        return;
    }
    let dir = scratch_dir("read");
    let path = dir.join("mosaic.tif");
    let spec = spec();
    let (gray, alpha) = pattern(700, 530);
    write(&path, &spec, &gray, &alpha);
    assert!(
        !dir.join("mosaic.tif.tiles").exists(),
        "the scratch file must be removed"
    );

    let out = Command::new("gdalinfo")
        .args(["-json"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "gdalinfo failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let info: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("ERROR") && !stderr.contains("Warning"),
        "gdalinfo complained: {stderr}"
    );

    assert_eq!(info["size"], serde_json::json!([700, 530]));
    let wkt = info["coordinateSystem"]["wkt"].as_str().unwrap();
    assert!(
        wkt.contains("UTM zone 31N") && wkt.contains("ID[\"EPSG\",32631]"),
        "{wkt}"
    );
    let gt = testkit::gdal::geo_transform(&info);
    let want = [301_234.56, 0.0025, 0.0, 4_600_321.25, 0.0, -0.0025];
    for (g, w) in gt.iter().zip(want) {
        assert!((g - w).abs() < 1e-9, "geotransform {gt:?} vs {want:?}");
    }
    assert_eq!(info["metadata"]["IMAGE_STRUCTURE"]["COMPRESSION"], "DEFLATE");
    assert_eq!(info["metadata"]["IMAGE_STRUCTURE"]["LAYOUT"], "COG");
    let bands = info["bands"].as_array().unwrap();
    assert_eq!(bands.len(), 2);
    assert_eq!(bands[0]["type"], "Byte");
    assert_eq!(bands[0]["colorInterpretation"], "Gray");
    assert_eq!(bands[1]["colorInterpretation"], "Alpha");
    assert_eq!(bands[0]["block"], serde_json::json!([256, 256]));
    assert_eq!(
        bands[0]["mask"]["flags"],
        serde_json::json!(["PER_DATASET", "ALPHA"])
    );
    // 700×530 → 350×265 → 175×133 (fits one tile).
    let ovr: Vec<_> = bands[0]["overviews"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["size"].clone())
        .collect();
    assert_eq!(
        ovr,
        vec![serde_json::json!([350, 265]), serde_json::json!([175, 133])]
    );

    // Pixels: GDAL's decoding of our tiles must give back exactly what we wrote.
    let raw = dir.join("readback.raw");
    let st = Command::new("gdal_translate")
        .args(["-q", "-of", "ENVI", "-co", "INTERLEAVE=BSQ"])
        .arg(&path)
        .arg(&raw)
        .status()
        .unwrap();
    assert!(st.success());
    let bytes = std::fs::read(&raw).unwrap();
    assert_eq!(bytes.len(), 2 * 700 * 530);
    assert!(
        bytes[..700 * 530] == gray[..],
        "band 1 differs from what was written"
    );
    assert!(
        bytes[700 * 530..] == alpha[..],
        "band 2 differs from what was written"
    );

    // The first overview is the 2×2 mean over covered pixels.
    let raw1 = dir.join("ovr1.raw");
    let st = Command::new("gdal_translate")
        .args(["-q", "-of", "ENVI", "-co", "INTERLEAVE=BSQ", "-ovr", "0"])
        .arg(&path)
        .arg(&raw1)
        .status()
        .unwrap();
    assert!(st.success());
    let o = std::fs::read(&raw1).unwrap();
    assert_eq!(o.len(), 2 * 350 * 265);
    let (ox, oy) = (123usize, 200usize);
    let (mut sum, mut n) = (0u32, 0u32);
    for (x, y) in [
        (2 * ox, 2 * oy),
        (2 * ox + 1, 2 * oy),
        (2 * ox, 2 * oy + 1),
        (2 * ox + 1, 2 * oy + 1),
    ] {
        if alpha[y * 700 + x] > 0 {
            sum += gray[y * 700 + x] as u32;
            n += 1;
        }
    }
    assert_eq!(n, 4);
    assert_eq!(o[oy * 350 + ox] as u32, (sum + 2) / 4);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_specs_and_row_counts_are_errors() {
    let dir = scratch_dir("bad");
    let path = dir.join("bad.tif");
    assert!(
        CogWriter::create(
            &path,
            GeoTiffSpec {
                tile_px: 100,
                ..spec()
            }
        )
        .is_err()
    );
    assert!(
        CogWriter::create(
            &path,
            GeoTiffSpec {
                pixel_size_m: -1.0,
                ..spec()
            }
        )
        .is_err()
    );
    assert!(
        CogWriter::create(
            &path,
            GeoTiffSpec {
                epsg: 99999,
                ..spec()
            }
        )
        .is_err()
    );
    let mut w = CogWriter::create(&path, spec()).unwrap();
    assert!(w.write_rows(&[0; 10], &[0; 10], 1).is_err());
    let g = vec![0u8; 700 * 10];
    w.write_rows(&g, &g, 10).unwrap();
    assert!(
        w.finish().is_err(),
        "finishing before every row is written must fail"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// An RGB + alpha COG: bands Red/Green/Blue/Alpha, an alpha mask, the pixels as written, the overviews.
#[test]
fn gdal_reads_an_rgb_cog_as_red_green_blue_alpha_with_its_pixels() {
    if !testkit::gdal::available() {
        return;
    }
    let dir = scratch_dir("rgb");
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
