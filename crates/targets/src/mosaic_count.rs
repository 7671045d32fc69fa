//! The count of mussels on the dive's mosaic (`inspecsub targets`): the shell detector on the mosaic
//! in the blend's linear intensity, `targets.csv` and `density.csv` (in {W} and on the map), their GIS
//! layers `targets.geojson` and `density.tif` ([`crate::gis`]), and the score against the simulator's
//! truth with the mosaic's offset removed, per connected part of it.

use crate::density::density;
use crate::detect::{Detection, Raster, TargetConfig, detect};
use crate::dive_files::{self, read_mosaic, read_truth_targets};
use crate::error::DiveFileError;
use crate::filters::erode_mask;
use crate::score::{ComponentMap, EvaluationConfig, Score, evaluate};
use dive_io::DiveFolder;
use dive_io::folder::{DensityRow, TargetRow, optional, read_json, write_json_pretty};
use mosaic::output::MosaicReport;
use std::path::Path;

/// What `inspecsub targets` found.
#[derive(Debug, Clone)]
pub struct TargetsOutcome {
    /// Detections with their {W} position (north, east), m.
    pub found: Vec<(Detection, [f64; 2])>,
    /// Against `truth/targets.csv`, when the dive has it (match radius: the largest shell radius).
    pub score: Option<Score>,
    /// True shells inside the mosaic's coverage.
    pub truth_in_coverage: usize,
    /// RMS distance of matched detections from their true shells after removing the common offset, m:
    /// the mosaic's local geometric error.
    pub matched_rms_m: Option<f64>,
    /// The common (north, east) offset of the detections from truth, m: the mosaic's georeference error.
    pub matched_bias_m: Option<[f64; 2]>,
    /// Density cell, m.
    pub cell_m: f64,
}

/// The mosaic's grey levels back in the blend's linear intensity (`mosaic.json` `blend.tone_range`: the
/// intensities that map to 0 and 255), scaled so that the range's top stays 255. The shell detector's
/// contrasts are relative to the background's brightness, so they must not depend on the stretch the
/// 8-bit product got: a mosaic cropped to different borders is stretched over another range, and the
/// same shell on the same bottom must keep its contrast. Without a range (another tool's mosaic) the
/// grey levels are taken as linear.
fn linear_intensity(gray: &[f32], (lo, hi): (f64, f64)) -> Vec<f32> {
    if !(lo.is_finite() && hi.is_finite() && hi > lo && lo >= 0.0) {
        return gray.to_vec();
    }
    let (a, b) = ((lo / hi * 255.0) as f32, ((hi - lo) / hi) as f32);
    gray.iter().map(|&g| a + b * g).collect()
}

/// Detects mussels on the dive's mosaic, writes `targets.csv` and `density.csv`, and scores them against
/// truth when the dive has it.
pub fn run_targets(dive: &Path, cfg: &TargetConfig) -> Result<TargetsOutcome, DiveFileError> {
    let m = read_mosaic(dive)?;
    let grid = &m.report.grid.grid;
    let linear = linear_intensity(&m.gray, m.report.blend.tone_range);
    let raster = Raster {
        data: &linear,
        width: grid.width,
        height: grid.height,
        valid: Some(&m.valid),
        metres_per_pixel: m.report.grid.pixel_size_m,
    };
    let folder = DiveFolder::new(dive);
    let tif = folder.mosaic_tif();
    let found: Vec<(Detection, [f64; 2])> = detect(&raster, cfg)
        .map_err(|e| DiveFileError::file(&tif, e))?
        .into_iter()
        .map(|d| {
            let (n, e) = grid.world(d.col, d.row);
            (d, [n, e])
        })
        .collect();
    let geo = &m.report.grid;
    let geo_err = |e: mosaic::output::OutputError| DiveFileError::file(&folder.mosaic_json(), e);
    let rows: Vec<TargetRow> = found
        .iter()
        .map(|(d, p)| {
            // The long axis mapped through the grid's linear part: heading clockwise from north in {W}.
            let a = &grid.pixel_to_world;
            let (c, s) = (d.axis_rad.cos(), d.axis_rad.sin());
            let (dn, de) = (a[0][0] * c + a[0][1] * s, a[1][0] * c + a[1][1] * s);
            let (easting_m, northing_m) = geo.utm_of_pixel(d.col, d.row);
            let g = geo.geodetic_of_utm(easting_m, northing_m).map_err(geo_err)?;
            Ok(TargetRow {
                x: p[0],
                y: p[1],
                easting_m,
                northing_m,
                latitude_deg: g.latitude_deg,
                longitude_deg: g.longitude_deg,
                epsg: geo.epsg,
                diameter_m: d.diameter_m,
                contrast: d.contrast,
                width_m: d.width_m,
                heading_deg: de.atan2(dn).to_degrees().rem_euclid(180.0),
                snr: d.snr,
            })
        })
        .collect::<Result<_, DiveFileError>>()?;
    folder.write_targets(&rows)?;
    crate::gis::write_targets_geojson(&folder.targets_geojson(), &rows)?;
    let cell_m = 0.5;
    let pts: Vec<[f64; 2]> = found.iter().map(|f| f.1).collect();
    let dmap = density(&pts, cell_m);
    let mut cells = Vec::with_capacity(dmap.rows * dmap.cols);
    for r in 0..dmap.rows {
        for c in 0..dmap.cols {
            let (x, y) = (
                dmap.north0 + (r as f64 + 0.5) * cell_m,
                dmap.east0 + (c as f64 + 0.5) * cell_m,
            );
            let (easting_m, northing_m) = geo.utm_of_world(x, y).map_err(geo_err)?;
            let g = geo.geodetic_of_utm(easting_m, northing_m).map_err(geo_err)?;
            cells.push(DensityRow {
                x,
                y,
                easting_m,
                northing_m,
                latitude_deg: g.latitude_deg,
                longitude_deg: g.longitude_deg,
                epsg: geo.epsg,
                mussels_per_m2: dmap.per_m2[r * dmap.cols + c],
            });
        }
    }
    folder.write_density(&cells)?;
    let at: Vec<(f64, f64)> = found.iter().map(|(d, _)| (d.col, d.row)).collect();
    crate::gis::write_density_tif(&folder.density_tif(), &at, &m.valid, geo, cell_m)?;

    let (mut sc, mut inside, mut rms, mut bias) = (None, 0, None, None);
    if let Some(truth) = read_truth_targets(dive)? {
        // Only shells the mosaic covers can be counted: the whole shell and the ring the detector compares
        // it with must be covered, so the coverage is eroded by the longest shell.
        let inv = invert_affine(&grid.pixel_to_world);
        let margin = (cfg.max_diameter_m / m.report.grid.pixel_size_m).ceil() as usize;
        let eroded = erode_mask(&m.valid, grid.width, grid.height, margin);
        let covered = |p: [f64; 2]| {
            let Some(inv) = inv else { return false };
            let c = (inv[0][0] * p[0] + inv[0][1] * p[1] + inv[0][2]).round();
            let r = (inv[1][0] * p[0] + inv[1][1] * p[1] + inv[1][2]).round();
            c >= 0.0
                && r >= 0.0
                && (c as usize) < grid.width
                && (r as usize) < grid.height
                && eroded[r as usize * grid.width + c as usize]
        };
        let truth_pts: Vec<[f64; 2]> = truth.iter().map(|t| [t[0], t[1]]).collect();
        let strength: Vec<f64> = found.iter().map(|f| f.0.strength()).collect();
        let ecfg = EvaluationConfig {
            match_radius_m: cfg.max_diameter_m / 2.0,
            search_radius_m: dive_files::offset_search_radius(dive),
            ..EvaluationConfig::default()
        };
        // Remove the mosaic's absolute offset (acoustic navigation: decimetres) before matching shells.
        let parts = mosaic_parts(dive, &m.report);
        let ev = evaluate(&pts, &strength, &truth_pts, &ecfg, covered, |p| parts.at(p));
        inside = ev.truth_in_coverage;
        rms = ev.matched_rms_m;
        bias = Some([-ev.offset_m[0], -ev.offset_m[1]]);
        sc = Some(ev.score);
    }
    Ok(TargetsOutcome {
        found,
        score: sc,
        truth_in_coverage: inside,
        matched_rms_m: rms,
        matched_bias_m: bias,
        cell_m,
    })
}

/// The connected parts of the mosaic (images linked by registration), located by the blended images'
/// centres on the ground; one part when `mosaic.json` has no registration or `camera.toml` is missing.
pub fn mosaic_parts(dive: &Path, report: &MosaicReport) -> ComponentMap {
    let (Some(reg), Some((cx, cy))) = (&report.registration, dive_files::read_principal_point(dive)) else {
        return ComponentMap::new(Vec::new(), Vec::new());
    };
    let part = reg.linked_parts();
    let blended: std::collections::HashSet<&Path> = report.images.iter().map(|i| i.file.as_path()).collect();
    let (mut centres, mut parts) = (Vec::new(), Vec::new());
    for (p, &k) in reg.placements.iter().zip(&part) {
        if !blended.contains(p.file.as_path()) {
            continue;
        }
        let h = &p.image_to_world;
        let row = |r: usize| h[(r, 0)] * cx + h[(r, 1)] * cy + h[(r, 2)];
        let z = row(2);
        if z.abs() > 1e-12 {
            centres.push([row(0) / z, row(1) / z]);
            parts.push(k);
        }
    }
    ComponentMap::new(centres, parts)
}

fn invert_affine(a: &[[f64; 3]; 2]) -> Option<[[f64; 3]; 2]> {
    let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
    if det.abs() < 1e-18 {
        return None;
    }
    let (i00, i01, i10, i11) = (a[1][1] / det, -a[0][1] / det, -a[1][0] / det, a[0][0] / det);
    Some([
        [i00, i01, -(i00 * a[0][2] + i01 * a[1][2])],
        [i10, i11, -(i10 * a[0][2] + i11 * a[1][2])],
    ])
}

/// The figures of `targets-score.json` written by [`write_targets_score`].
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct TargetsScore {
    /// Detections.
    pub found: usize,
    /// True shells in coverage.
    pub truth_in_coverage: usize,
    /// Precision / recall, when truth exists.
    pub score: Option<Score>,
    /// RMS distance of matched detections, m.
    pub matched_rms_m: Option<f64>,
    /// Mean offset of matched detections, m.
    pub matched_bias_m: Option<[f64; 2]>,
}

/// Writes `DIVE/targets-score.json` from an outcome, so the report does not detect again.
pub fn write_targets_score(dive: &Path, o: &TargetsOutcome) -> Result<(), DiveFileError> {
    let s = TargetsScore {
        found: o.found.len(),
        truth_in_coverage: o.truth_in_coverage,
        score: o.score,
        matched_rms_m: o.matched_rms_m,
        matched_bias_m: o.matched_bias_m,
    };
    Ok(write_json_pretty(
        &DiveFolder::new(dive).targets_score_json(),
        &s,
    )?)
}

/// Reads `DIVE/targets-score.json` back.
pub fn read_targets_score(dive: &Path) -> Result<TargetsScore, DiveFileError> {
    Ok(read_json(&DiveFolder::new(dive).targets_score_json())?)
}

/// Reads the positions of `DIVE/targets.csv` back, [north, east] m; `None` without the file.
pub fn read_targets_positions(dive: &Path) -> Result<Option<Vec<[f64; 2]>>, DiveFileError> {
    let rows = optional(DiveFolder::new(dive).read_targets())?;
    Ok(rows.map(|rows| rows.iter().map(|t| [t.x, t.y]).collect()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shell_contrast_does_not_depend_on_the_mosaics_stretch() {
        // A shell 30 % darker than its background, linear intensities, tone-mapped as the blend does
        // (`(lin − lo) / (hi − lo) · 255`) with two different floors.
        let (background, shell, hi) = (150.0f64, 105.0f64, 230.0f64);
        for lo in [45.0, 76.0] {
            let dn = |lin: f64| ((lin - lo) / (hi - lo) * 255.0) as f32;
            let back = linear_intensity(&[dn(background), dn(shell)], (lo, hi));
            assert!(
                (1.0 - back[1] as f64 / back[0] as f64 - 0.3).abs() < 1e-4,
                "lo {lo}: {back:?}"
            );
            // The stretched grey levels themselves would say otherwise.
            assert!((1.0 - dn(shell) as f64 / dn(background) as f64 - 0.3).abs() > 0.1);
        }
        // No range (another tool's mosaic): the grey levels as they are.
        assert_eq!(linear_intensity(&[10.0, 20.0], (0.0, 0.0)), vec![10.0, 20.0]);
    }
}
