//! Pairwise registration on real photographs: the consecutive frames of the five ACFR survey runs in
//! `../shared/data/underwater/acfr` (1360 × 1024 colour JPEG-in-GeoTIFF, rugose, unevenly lit bottoms).
//! Nobody knows their true motion; each frame carries the vehicle's own georeference (a pixel → UTM
//! affine written from its navigation), so two frames' geotransforms composed give the navigation's
//! pixel → pixel similarity, a prior good to centimetres. The test asserts that every tested pair
//! registers and agrees with that prior to within the navigation's own error, and that registration is
//! consistent with itself around a triangle of frames (1 → 2 → 3 against 1 → 3), which needs no prior;
//! and that every pair one and two frames apart registers near the study's independent reference (a dense
//! optical flow's fit over the overlap, started from OpenCV's SIFT answers), recorded once and frozen in
//! `tests/data/acfr_opencv_reference.csv`.

use inspecsub_mosaic as mosaic;

use mosaic::features::{Surf, load_gray};
use mosaic::homography::apply;
use mosaic::register::{PreparedImage, RegisterConfig, register_pair};
use nalgebra::Matrix3;
use std::path::{Path, PathBuf};

fn data_dir() -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/underwater/acfr");
    if d.is_dir() {
        Some(d)
    } else {
        eprintln!(
            "\n\n*** real_pairs: {} is absent: the real-photograph registration test DID NOT RUN ***\n\n",
            d.display()
        );
        None
    }
}

/// The first IFD's ModelTransformationTag (34264) as a pixel → map affine, or the tie point (33922) and
/// pixel scale (33550) when that is what the file has.
fn georeference(path: &Path) -> Matrix3<f64> {
    let b = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let le = match &b[..2] {
        b"II" => true,
        b"MM" => false,
        _ => panic!("{}: not a TIFF", path.display()),
    };
    let u16_at = |o: usize| {
        let v = [b[o], b[o + 1]];
        if le {
            u16::from_le_bytes(v)
        } else {
            u16::from_be_bytes(v)
        }
    };
    let u32_at = |o: usize| {
        let v = [b[o], b[o + 1], b[o + 2], b[o + 3]];
        if le {
            u32::from_le_bytes(v)
        } else {
            u32::from_be_bytes(v)
        }
    };
    let f64_at = |o: usize| {
        let v: [u8; 8] = b[o..o + 8].try_into().unwrap();
        if le {
            f64::from_le_bytes(v)
        } else {
            f64::from_be_bytes(v)
        }
    };
    let ifd = u32_at(4) as usize;
    let mut doubles = std::collections::HashMap::new();
    for k in 0..u16_at(ifd) as usize {
        let e = ifd + 2 + 12 * k;
        let (tag, typ, count) = (u16_at(e), u16_at(e + 2), u32_at(e + 4) as usize);
        if typ == 12 {
            let at = if count == 1 { e + 8 } else { u32_at(e + 8) as usize };
            doubles.insert(tag, (0..count).map(|i| f64_at(at + 8 * i)).collect::<Vec<f64>>());
        }
    }
    if let Some(m) = doubles.get(&34264) {
        return Matrix3::new(m[0], m[1], m[3], m[4], m[5], m[7], 0.0, 0.0, 1.0);
    }
    match (doubles.get(&33922), doubles.get(&33550)) {
        (Some(t), Some(s)) => Matrix3::new(
            s[0],
            0.0,
            t[3] - t[0] * s[0],
            0.0,
            -s[1],
            t[4] + t[1] * s[1],
            0.0,
            0.0,
            1.0,
        ),
        _ => panic!("{}: no georeference", path.display()),
    }
}

/// RMS distance, pixels of B, between where `h` and `reference` put a 16 × 12 grid of A's points that
/// `reference` maps inside B (the overlap).
fn overlap_rms(h: &Matrix3<f64>, reference: &Matrix3<f64>, w: usize, hh: usize) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for gy in 0..12 {
        for gx in 0..16 {
            let p = [
                (gx as f64 + 0.5) / 16.0 * w as f64,
                (gy as f64 + 0.5) / 12.0 * hh as f64,
            ];
            let q = apply(reference, p);
            if q[0] < 0.0 || q[1] < 0.0 || q[0] > w as f64 || q[1] > hh as f64 {
                continue;
            }
            let r = apply(h, p);
            sum += (r[0] - q[0]).powi(2) + (r[1] - q[1]).powi(2);
            n += 1;
        }
    }
    assert!(n > 0, "the reference leaves no overlap");
    (sum / n as f64).sqrt()
}

#[test]
fn acfr_consecutive_pairs_register_and_agree_with_the_navigation_and_around_a_triangle() {
    let Some(dir) = data_dir() else { return };
    let cfg = RegisterConfig::default();
    let detector = Surf::new(cfg.surf.clone());
    let mut runs: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    runs.sort();
    assert!(
        runs.len() >= 5,
        "expected the five ACFR runs in {}",
        dir.display()
    );
    let (mut geo_rms, mut largest_diag) = (Vec::new(), 0.0f64);
    for run in &runs {
        // Frames 1, 2, 3 of every run: two consecutive pairs and the pair two apart that closes the
        // triangle.
        let files: Vec<PathBuf> = (1..=3).map(|k| run.join(format!("{k}.tif"))).collect();
        let imgs: Vec<PreparedImage> = files
            .iter()
            .map(|f| {
                let raw = load_gray(f).unwrap_or_else(|e| panic!("{e}"));
                PreparedImage::new(&raw, None, &detector, &cfg).unwrap()
            })
            .collect();
        let (w, h) = (imgs[0].width(), imgs[0].height());
        let diag = (w as f64).hypot(h as f64);
        largest_diag = largest_diag.max(diag);
        let geo: Vec<Matrix3<f64>> = files.iter().map(|f| georeference(f)).collect();
        let mut reg = std::collections::HashMap::new();
        for (i, j) in [(0, 1), (1, 2), (0, 2)] {
            let r = register_pair(&imgs[i], &imgs[j], None, &cfg, cfg.seed)
                .unwrap_or_else(|e| panic!("{} {}→{}: {e}", run.display(), i + 1, j + 1));
            let prior = geo[j].try_inverse().unwrap() * geo[i];
            let e = overlap_rms(&r.homography, &prior, w, h);
            eprintln!(
                "{} {}→{}: {} inliers of {} matches, {:.1} px RMS from the georeference",
                run.file_name().unwrap().to_string_lossy(),
                i + 1,
                j + 1,
                r.inliers,
                r.matches,
                e
            );
            // The georeference is the navigation's: between consecutive frames of these runs it is off by
            // 2–20 cm (20–170 px at 1.2 mm/px), while a wrong registration lands anywhere in the frame.
            if j == i + 1 {
                assert!(
                    e < 0.12 * diag,
                    "{} {}→{}: {e:.1} px RMS from the georeference",
                    run.display(),
                    i + 1,
                    j + 1
                );
                geo_rms.push(e);
            }
            reg.insert((i, j), r.homography);
        }
        // Around the triangle: the two consecutive homographies composed against the direct one, on their
        // common overlap. Relief makes each homography an approximation of a different part of the
        // bottom, so they need not compose exactly (on these runs OpenCV's own SIFT + MAGSAC loops miss
        // by up to 25 px RMS, 1.5 % of the diagonal), but a wrong pair breaks the loop by a sizeable part
        // of the frame.
        let chained = reg[&(1, 2)] * reg[&(0, 1)];
        let loop_rms = overlap_rms(&reg[&(0, 2)], &chained, w, h);
        eprintln!("  triangle 1→2→3 against 1→3: {loop_rms:.1} px RMS");
        assert!(
            loop_rms < 0.025 * diag,
            "{}: 1→2→3 and 1→3 disagree by {loop_rms:.1} px RMS",
            run.display()
        );
    }
    // Over all runs, the typical disagreement is the navigation's typical relative error (a few cm).
    geo_rms.sort_by(f64::total_cmp);
    let median = geo_rms[geo_rms.len() / 2];
    assert!(
        median < 0.04 * largest_diag,
        "median {median:.1} px RMS from the georeference"
    );
}

/// RMS distance, pixels of B, between where `h` and `reference` put the points of a 32 × 24 grid over A
/// (corners included) that `reference` maps inside B: the metric of `tools/compare_pairs.py`.
fn grid_rms(h: &Matrix3<f64>, reference: &Matrix3<f64>, w: usize, hh: usize) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for gy in 0..24 {
        for gx in 0..32 {
            let p = [
                gx as f64 / 31.0 * (w - 1) as f64,
                gy as f64 / 23.0 * (hh - 1) as f64,
            ];
            let q = apply(reference, p);
            if q[0] < 0.0 || q[1] < 0.0 || q[0] > (w - 1) as f64 || q[1] > (hh - 1) as f64 {
                continue;
            }
            let r = apply(h, p);
            sum += (r[0] - q[0]).powi(2) + (r[1] - q[1]).powi(2);
            n += 1;
        }
    }
    assert!(n > 0, "the reference leaves no overlap");
    (sum / n as f64).sqrt()
}

/// One row of `tests/data/acfr_opencv_reference.csv`.
struct Reference {
    run: String,
    a: String,
    b: String,
    gap: usize,
    homography: Matrix3<f64>,
    overlap_rms_px: f64,
}

fn read_reference(path: &Path) -> Vec<Reference> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut rows = Vec::new();
    for (k, line) in text.lines().enumerate() {
        if line.starts_with('#') || line.starts_with("run,") || line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(
            f.len(),
            14,
            "{}: line {}: {} fields",
            path.display(),
            k + 1,
            f.len()
        );
        let num = |i: usize| -> f64 {
            f[i].parse()
                .unwrap_or_else(|e| panic!("{}: line {}: field {}: {e}", path.display(), k + 1, i + 1))
        };
        rows.push(Reference {
            run: f[0].into(),
            a: f[1].into(),
            b: f[2].into(),
            gap: num(3) as usize,
            homography: Matrix3::from_fn(|r, c| num(4 + 3 * r + c)),
            overlap_rms_px: num(13),
        });
    }
    rows
}

/// The study's independent reference, recorded once and frozen in the test data
/// (`tools/dense_pairs.py` on the output of `tools/opencv_pairs.py`): the least-squares homography of a
/// forward-backward-checked dense optical flow (OpenCV DIS) over the whole overlap, 3-RMS clipped. It
/// uses no keypoint detector (ours is SURF, OpenCV's SIFT), weighs every part of the overlap by its area
/// (the one homography that best explains a bottom with relief), does not depend on where its flow
/// starts (from OpenCV's MAGSAC or its balanced SIFT fit: within 0.5 px on 57 of the 65 pairs, 3.4 px on
/// all but one), and is the most consistent of the estimates around triangles of frames (median 2.8 px
/// RMS between H(i→i+2) and H(i+1→i+2)·H(i→i+1), against 6.8 px for the balanced SIFT fit, 9.1 px for
/// MAGSAC + ECC and 4.9 px for ours). Every pair one and two frames apart registers, and ours lands
/// within 8 px RMS over the overlap of it on most pairs. Measured: 32/35 and 23/30 within 8 px, at most
/// 13.1 px (OpenCV's own MAGSAC + ECC: 24/35 and 9/30). The floors leave a pair of margin for a change of
/// seed or of the machine's floating point; the bound on the largest error holds the rest: a pair that
/// registers on the wrong part of the frame lands hundreds of pixels off.
#[test]
fn acfr_pairs_one_and_two_apart_agree_with_the_frozen_opencv_reference() {
    use rayon::prelude::*;
    let Some(dir) = data_dir() else { return };
    let reference =
        read_reference(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/acfr_opencv_reference.csv"));
    assert_eq!(reference.len(), 65, "5 runs × (7 consecutive + 6 two apart)");
    let cfg = RegisterConfig::default();
    let detector = Surf::new(cfg.surf.clone());
    let mut files: Vec<PathBuf> = reference
        .iter()
        .flat_map(|r| [dir.join(&r.run).join(&r.a), dir.join(&r.run).join(&r.b)])
        .collect();
    files.sort();
    files.dedup();
    let prepared: std::collections::HashMap<PathBuf, PreparedImage> = files
        .par_iter()
        .map(|f| {
            let raw = load_gray(f).unwrap_or_else(|e| panic!("{e}"));
            (
                f.clone(),
                PreparedImage::new(&raw, None, &detector, &cfg).unwrap(),
            )
        })
        .collect();
    let errors: Vec<f64> = reference
        .par_iter()
        .enumerate()
        .map(|(k, r)| {
            let (a, b) = (
                &prepared[&dir.join(&r.run).join(&r.a)],
                &prepared[&dir.join(&r.run).join(&r.b)],
            );
            let reg = register_pair(a, b, None, &cfg, cfg.seed ^ k as u64)
                .unwrap_or_else(|e| panic!("{} {}→{}: {e}", r.run, r.a, r.b));
            grid_rms(&reg.homography, &r.homography, a.width(), a.height())
        })
        .collect();
    let mut within = [0usize; 3];
    let mut total = [0usize; 3];
    for (r, e) in reference.iter().zip(&errors) {
        eprintln!(
            "{} {}→{}: {e:.1} px RMS from the reference (its own residual {:.1} px)",
            r.run, r.a, r.b, r.overlap_rms_px
        );
        total[r.gap] += 1;
        within[r.gap] += usize::from(*e <= 8.0);
    }
    eprintln!(
        "within 8 px: {}/{} consecutive, {}/{} two apart",
        within[1], total[1], within[2], total[2]
    );
    let largest = errors.iter().copied().fold(0.0, f64::max);
    assert!(
        within[1] >= 31,
        "{}/{} consecutive pairs within 8 px",
        within[1],
        total[1]
    );
    assert!(
        within[2] >= 22,
        "{}/{} two-apart pairs within 8 px",
        within[2],
        total[2]
    );
    assert!(
        largest < 20.0,
        "a pair lands {largest:.1} px RMS from the reference"
    );
}
