//! `mosaic-footprints.geojson`: where each image of the dive lies on the bottom, with its time and how
//! far it can be trusted, for a GIS to overlay on the mosaic.
//!
//! Key decision: RFC 7946 GeoJSON, so the coordinates are WGS84 longitude, latitude (degrees, 1e-9°
//! ≈ 0.1 mm) and the file names no CRS (GDAL/OGR then reports WGS 84); the mosaic's own easting and
//! northing of the image's centre are properties. A footprint is the image's border (eight points a
//! side, undistorted) through its placement's homography onto its plane in {W}, then onto the map
//! through the mosaic's grid ([`GeoGrid::utm_of_world`]). Every placed image is a feature — those the
//! blend left out too, with `drawn` false — so a user sees where the mosaic has a gap and why. The
//! JSON is built with `serde_json` and written under a temporary name, renamed when complete.

use super::{GeoGrid, OutputError, apply, border_points};
use crate::ImagePlacement;
use crate::register::Registration;
use crate::surface::HeightMap;
use serde_json::{Value, json};
use std::collections::HashSet;
use std::path::Path;
use types::CameraModel;

/// Degrees rounded to 1e-9 (0.1 mm on the ground): a shorter file, the same places.
fn deg(v: f64) -> f64 {
    (v * 1e9).round() / 1e9
}

/// Metres rounded to 0.1 mm.
fn metres(v: f64) -> f64 {
    (v * 1e4).round() / 1e4
}

/// A number, or null when it is not finite (JSON has no NaN).
fn number(v: f64) -> Value {
    if v.is_finite() { json!(v) } else { Value::Null }
}

/// Writes the footprints of `registration`'s placements to `path`; `drawn` are the placements the
/// mosaic blended, `relief` the height map they were drawn on (for each footprint's share on measured
/// relief). Returns the features written.
pub fn write_footprints(
    registration: &Registration,
    drawn: &[ImagePlacement],
    relief: Option<&HeightMap>,
    camera: &CameraModel,
    grid: &GeoGrid,
    path: &Path,
) -> Result<usize, OutputError> {
    let border = border_points(camera, 8);
    let drawn: HashSet<&Path> = drawn.iter().map(|p| p.file.as_path()).collect();
    // Per image, its registered pairs' residuals after the global alignment.
    let n = registration.placements.len();
    let (mut pairs, mut sq) = (vec![0usize; n], vec![0f64; n]);
    for p in &registration.pairs {
        for i in [p.i, p.j] {
            if i < n && p.aligned_rms_px.is_finite() {
                pairs[i] += 1;
                sq[i] += p.aligned_rms_px * p.aligned_rms_px;
            }
        }
    }
    let mut features = Vec::with_capacity(n);
    for (i, p) in registration.placements.iter().enumerate() {
        let world: Option<Vec<(f64, f64)>> = border
            .iter()
            .map(|&(u, v)| apply(&p.image_to_world, u, v))
            .collect();
        let mut ring = Vec::new();
        if let Some(world) = &world {
            for &(wn, we) in world {
                let (e, nn) = grid.utm_of_world(wn, we)?;
                let g = grid.geodetic_of_utm(e, nn)?;
                ring.push([deg(g.longitude_deg), deg(g.latitude_deg)]);
            }
            // RFC 7946: the exterior ring counterclockwise (positive shoelace area in lon, lat).
            let area: f64 = (0..ring.len())
                .map(|k| {
                    let (a, b) = (ring[k], ring[(k + 1) % ring.len()]);
                    a[0] * b[1] - b[0] * a[1]
                })
                .sum();
            if area < 0.0 {
                ring.reverse();
            }
            if let Some(&first) = ring.first() {
                ring.push(first);
            }
        }
        let geometry = if ring.len() >= 4 {
            json!({ "type": "Polygon", "coordinates": [ring] })
        } else {
            Value::Null
        };
        let centre = apply(&p.image_to_world, camera.cx, camera.cy)
            .map(|(wn, we)| grid.utm_of_world(wn, we))
            .transpose()?;
        let on_measured = match (relief, &world) {
            (Some(map), Some(_)) => {
                // The share of the footprint's own grid of 16 × 16 points whose relief was measured.
                let (w, h) = (f64::from(camera.width), f64::from(camera.height));
                let (mut inside, mut total) = (0u32, 0u32);
                for a in 0..16 {
                    for b in 0..16 {
                        let (u, v) = ((a as f64 + 0.5) / 16.0 * w, (b as f64 + 0.5) / 16.0 * h);
                        if let Some((wn, we)) = apply(&p.image_to_world, u, v) {
                            total += 1;
                            inside += u32::from(map.supports(wn, we));
                        }
                    }
                }
                number(f64::from(inside) / f64::from(total.max(1)))
            }
            _ => Value::Null,
        };
        let rms = if pairs[i] > 0 {
            number((sq[i] / pairs[i] as f64).sqrt())
        } else {
            Value::Null
        };
        features.push(json!({
            "type": "Feature",
            "geometry": geometry,
            "properties": {
                "file": p.file.to_string_lossy(),
                "time_s": p.time,
                "drawn": drawn.contains(p.file.as_path()),
                "pairs": pairs[i],
                "registration_rms_px": rms,
                "on_measured_relief": on_measured,
                "easting_m": centre.map_or(Value::Null, |c| number(metres(c.0))),
                "northing_m": centre.map_or(Value::Null, |c| number(metres(c.1))),
                "epsg": grid.epsg,
            }
        }));
    }
    let count = features.len();
    let doc = json!({
        "type": "FeatureCollection",
        "name": "footprints",
        "features": features,
    });
    let text = serde_json::to_string(&doc).map_err(|e| OutputError::Write {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    dive_io::folder::write_atomic(path, text.as_bytes()).map_err(|e| OutputError::Write {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    Ok(count)
}
