//! The geometry measure against a known answer: a "mosaic" made by warping a textured truth orthophoto with
//! a known similarity and a known local distortion must give back that distortion, patch by patch, and the
//! similarity's translation as the absolute offset.

use inspecsub_mosaic::truth_check::{GeoRaster, TruthCheckConfig, truth_check};
use rand::{RngExt, SeedableRng};

/// Multi-octave value noise (bilinear between random lattice values), grey 0–255.
fn texture(w: usize, h: usize, seed: u64) -> Vec<f32> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out = vec![128.0f32; w * h];
    for (cell, amp) in [(96usize, 40.0f32), (24, 30.0), (7, 25.0), (3, 12.0)] {
        let (gw, gh) = (w / cell + 2, h / cell + 2);
        let g: Vec<f32> = (0..gw * gh).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        for y in 0..h {
            for x in 0..w {
                let (fx, fy) = (x as f32 / cell as f32, y as f32 / cell as f32);
                let (x0, y0) = (fx as usize, fy as usize);
                let (tx, ty) = (fx - x0 as f32, fy - y0 as f32);
                let v = |i: usize, j: usize| g[j * gw + i];
                let top = v(x0, y0) * (1.0 - tx) + v(x0 + 1, y0) * tx;
                let bot = v(x0, y0 + 1) * (1.0 - tx) + v(x0 + 1, y0 + 1) * tx;
                out[y * w + x] += amp * (top * (1.0 - ty) + bot * ty);
            }
        }
    }
    out
}

struct Warp {
    /// Similarity about the mosaic's centre, in world metres: scale, rotation (rad), shift (east, north).
    scale: f64,
    rot: f64,
    shift: [f64; 2],
    /// Local distortion: amplitude (m) and wavelength (m) of a smooth field.
    amp: f64,
    wavelength: f64,
}

impl Warp {
    /// [scale, rotation (degrees)], shift (east, north; m), [amplitude, wavelength] of the field (m).
    fn new(similarity: [f64; 2], shift: [f64; 2], field: [f64; 2]) -> Self {
        Self {
            scale: similarity[0],
            rot: similarity[1].to_radians(),
            shift,
            amp: field[0],
            wavelength: field[1],
        }
    }

    /// Where the truth shows what the mosaic shows at world point (e, n).
    fn truth_point(&self, centre: [f64; 2], e: f64, n: f64) -> [f64; 2] {
        let (x, y) = (e - centre[0], n - centre[1]);
        let (c, s) = (self.rot.cos() * self.scale, self.rot.sin() * self.scale);
        let k = std::f64::consts::TAU / self.wavelength;
        [
            centre[0] + c * x - s * y + self.shift[0] + self.amp * (k * y).sin(),
            centre[1] + s * x + c * y + self.shift[1] + self.amp * (k * x + 0.7).cos(),
        ]
    }
}

/// A textured truth orthophoto at 1 mm/px in UTM 31N, its top-left corner at (300 000, `northing`).
fn truth_raster(side: usize, seed: u64, northing: f64) -> GeoRaster {
    GeoRaster {
        width: side,
        height: side,
        gray: texture(side, side, seed),
        valid: vec![true; side * side],
        origin_easting_m: 300_000.0,
        origin_northing_m: northing,
        pixel_size_m: 0.001,
        epsg: Some(32631),
    }
}

/// A square "mosaic" of `side` px at `px` m/px, top-left corner at `origin` (east, north), showing the
/// truth through `warp`, each pixel's content moved by a further `offset_px(column, row)` mosaic pixels.
fn warped_mosaic(
    truth: &GeoRaster,
    side: usize,
    px: f64,
    origin: [f64; 2],
    warp: &Warp,
    offset_px: impl Fn(usize, usize) -> [f64; 2],
) -> GeoRaster {
    let [me0, mn0] = origin;
    let centre = [me0 + side as f64 * px / 2.0, mn0 - side as f64 * px / 2.0];
    let mut gray = vec![0.0f32; side * side];
    let mut valid = vec![false; side * side];
    for r in 0..side {
        for c in 0..side {
            let o = offset_px(c, r);
            let (e, n) = (
                me0 + (c as f64 + 0.5 + o[0]) * px,
                mn0 - (r as f64 + 0.5 + o[1]) * px,
            );
            let q = warp.truth_point(centre, e, n);
            let (tc, tr) = truth.pixel_of(q[0], q[1]);
            if let Some(g) = truth.sample(tc, tr) {
                gray[r * side + c] = g;
                valid[r * side + c] = true;
            }
        }
    }
    GeoRaster {
        width: side,
        height: side,
        gray,
        valid,
        origin_easting_m: me0,
        origin_northing_m: mn0,
        pixel_size_m: px,
        epsg: Some(32631),
    }
}

#[test]
fn a_mosaic_warped_from_the_truth_gives_back_the_known_distortion_and_offset() {
    // Truth: 1 mm/px, 1.6 m square. Mosaic: 0.7 mm/px, 1 m square inside it.
    let truth = truth_raster(1600, 7, 4_500_001.6);
    let (mw, px, [me0, mn0]) = (1400usize, 0.0007, [300_000.3, 4_500_001.3]);
    let centre = [me0 + mw as f64 * px / 2.0, mn0 - mw as f64 * px / 2.0];
    let warp = Warp::new([1.006, 0.4], [0.031, -0.047], [2.5 * px, 0.8]);
    let mosaic = warped_mosaic(&truth, mw, px, [me0, mn0], &warp, |_, _| [0.0, 0.0]);
    let cfg = TruthCheckConfig {
        search_m: 0.15,
        ..TruthCheckConfig::default()
    };
    let r = truth_check(&mosaic, &truth, &cfg).unwrap();
    // A smooth distortion is geometry, not false matches: the median test leaves every patch in (with the
    // PIV ε of 0.1 px it rejected 8 of these, at the field's extremes).
    assert_eq!(r.patches_rejected, 0, "{} rejected", r.patches_rejected);
    assert!(r.patches.iter().all(|p| !p.rejected));
    assert!((r.residual_rms_raw_px - r.residual_rms_px).abs() < 1e-12);
    assert!(
        r.patches_used as f64 >= 0.9 * r.patches_tried as f64,
        "{} of {}",
        r.patches_used,
        r.patches_tried
    );
    assert!(r.patches_used >= 150, "{} patches", r.patches_used);

    // The true displacement at each measured patch, and its residual after its own best similarity.
    let truth_d: Vec<[f64; 2]> = r
        .patches
        .iter()
        .map(|p| {
            let (e, n) = mosaic.point_of(p.at_px[0], p.at_px[1]);
            let q = truth_point(&warp, centre, e, n);
            let (c, rr) = mosaic.pixel_of(q[0], q[1]);
            [c - p.at_px[0], rr - p.at_px[1]]
        })
        .collect();
    let mut worst = 0.0f64;
    for (p, d) in r.patches.iter().zip(&truth_d) {
        worst = worst.max((p.d_px[0] - d[0]).hypot(p.d_px[1] - d[1]));
    }
    assert!(worst < 0.35, "worst displacement error {worst} px");
    // Expected residual field: the true one minus its least-squares similarity over the same patches.
    let n = truth_d.len() as f64;
    let pts: Vec<[f64; 2]> = r.patches.iter().map(|p| p.at_px).collect();
    let mp = pts
        .iter()
        .fold([0.0; 2], |s, v| [s[0] + v[0] / n, s[1] + v[1] / n]);
    let q: Vec<[f64; 2]> = pts
        .iter()
        .zip(&truth_d)
        .map(|(p, d)| [p[0] + d[0], p[1] + d[1]])
        .collect();
    let mq = q.iter().fold([0.0; 2], |s, v| [s[0] + v[0] / n, s[1] + v[1] / n]);
    let (mut sa, mut sb, mut den) = (0.0, 0.0, 0.0);
    for (a, b) in pts.iter().zip(&q) {
        let (x, y, u, v) = (a[0] - mp[0], a[1] - mp[1], b[0] - mq[0], b[1] - mq[1]);
        sa += x * u + y * v;
        sb += x * v - y * u;
        den += x * x + y * y;
    }
    let (a, b) = (sa / den, sb / den);
    let mut s2 = 0.0;
    for ((p, qq), meas) in pts.iter().zip(&q).zip(&r.patches) {
        let (x, y) = (p[0] - mp[0], p[1] - mp[1]);
        let s = [mq[0] + a * x - b * y, mq[1] + b * x + a * y];
        let res = [qq[0] - s[0], qq[1] - s[1]];
        s2 += res[0] * res[0] + res[1] * res[1];
        let e = (meas.residual_px[0] - res[0]).hypot(meas.residual_px[1] - res[1]);
        assert!(
            e < 0.35,
            "residual at {:?}: measured {:?}, true {res:?}",
            p,
            meas.residual_px
        );
    }
    let true_rms = (s2 / n).sqrt();
    // The distortion is not a similarity: it is still there, at its own size (≈ 2.5 px amplitude).
    assert!(true_rms > 1.5, "true residual {true_rms}");
    assert!(
        (r.residual_rms_px - true_rms).abs() < 0.1,
        "measured {} px, true {true_rms} px",
        r.residual_rms_px
    );
    // The similarity is the warp's (scale 1.006, 0.4° anticlockwise) plus what the smooth field adds to it
    // over these patches.
    let (ts, tr) = (a.hypot(b) - 1.0, -b.atan2(a).to_degrees());
    assert!(
        (ts - 0.006).abs() < 3e-3 && (tr - 0.4).abs() < 0.2,
        "true field: scale {ts}, rotation {tr}"
    );
    assert!(
        (r.scale_error - ts).abs() < 1e-4,
        "scale {} vs {ts}",
        r.scale_error
    );
    assert!(
        (r.rotation_deg - tr).abs() < 0.01,
        "rotation {} vs {tr}",
        r.rotation_deg
    );
    // Absolute: the mosaic shows at x what lies at x + d, so it is off by −d on average: the warp's shift
    // plus the mean of the local field over the patches.
    let mean_d = truth_d
        .iter()
        .fold([0.0; 2], |s, v| [s[0] + v[0] / n, s[1] + v[1] / n]);
    let [on, oe] = r.offset_north_east_m;
    assert!((on - mean_d[1] * px).abs() < 0.1 * px, "north offset {on}");
    assert!((oe + mean_d[0] * px).abs() < 0.1 * px, "east offset {oe}");
    assert!(
        (on + warp.shift[1]).abs() < 4.0 * px && (oe + warp.shift[0]).abs() < 4.0 * px,
        "{on} {oe}"
    );
}

fn truth_point(w: &Warp, centre: [f64; 2], e: f64, n: f64) -> [f64; 2] {
    w.truth_point(centre, e, n)
}

#[test]
fn a_flat_mosaic_is_refused_with_a_clear_message() {
    let raster = |w: usize, px: f64, g: f32| GeoRaster {
        width: w,
        height: w,
        gray: vec![g; w * w],
        valid: vec![true; w * w],
        origin_easting_m: 0.0,
        origin_northing_m: 1.0,
        pixel_size_m: px,
        epsg: Some(32631),
    };
    let err = truth_check(
        &raster(400, 0.001, 90.0),
        &raster(400, 0.001, 90.0),
        &TruthCheckConfig::default(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("truth check"), "{err}");
}

#[test]
fn a_grey_alpha_north_up_image_becomes_a_raster_with_its_georeference_and_coverage() {
    // The file format itself is geo's (`crates/geo/tests/geotiff.rs` writes and reads a COG); here, what
    // the check takes of a read image and what it refuses.
    use geo::geotiff::{Crs, GeoImage, GeoReference, GeoTransform, Layout, Samples};
    use std::path::Path;
    let (w, h) = (300usize, 200usize);
    let (e0, n0, px) = (274_188.194_7, 4_583_355.583_8, 0.0007);
    let image = |transform: [f64; 6], layout: Layout, samples: Samples| GeoImage {
        width: w,
        height: h,
        layout,
        samples,
        georef: GeoReference {
            transform: GeoTransform(transform),
            crs: Some(Crs::Projected(32631)),
        },
    };
    let gray: Vec<u8> = (0..w * h).map(|k| ((k % w) as u8).wrapping_mul(3)).collect();
    let ga: Vec<u8> = gray
        .iter()
        .enumerate()
        .flat_map(|(k, &g)| [g, if k % w < 250 { 255 } else { 0 }])
        .collect();
    let north_up = [e0, px, 0.0, n0, 0.0, -px];
    let file = Path::new("m.tif");
    let r =
        GeoRaster::from_geo_image(image(north_up, Layout::GrayAlpha, Samples::U8(ga.clone())), file).unwrap();
    assert_eq!((r.width, r.height, r.epsg), (300, 200, Some(32631)));
    assert_eq!((r.origin_easting_m, r.origin_northing_m), (e0, n0));
    assert!((r.pixel_size_m - px).abs() < 1e-12);
    assert_eq!(r.gray[5 * 300 + 7], gray[5 * 300 + 7] as f32);
    assert!(r.valid[5 * 300 + 249] && !r.valid[5 * 300 + 250]);
    // A rotated frame and a colour raster are refused, naming the file.
    let rotated = [e0, 0.0, px, n0, px, 0.0];
    for refused in [
        image(rotated, Layout::GrayAlpha, Samples::U8(ga.clone())),
        image(north_up, Layout::Rgb, Samples::U8(vec![0; 3 * w * h])),
    ] {
        let err = GeoRaster::from_geo_image(refused, file).unwrap_err().to_string();
        assert!(err.contains("m.tif"), "{err}");
    }
}

/// What is left of `q ≈ s(p)` after its own least-squares similarity `s`, per point.
fn similarity_residuals(p: &[[f64; 2]], q: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let n = p.len() as f64;
    let mp = p.iter().fold([0.0; 2], |s, v| [s[0] + v[0] / n, s[1] + v[1] / n]);
    let mq = q.iter().fold([0.0; 2], |s, v| [s[0] + v[0] / n, s[1] + v[1] / n]);
    let (mut sa, mut sb, mut den) = (0.0, 0.0, 0.0);
    for (a, b) in p.iter().zip(q) {
        let (x, y, u, v) = (a[0] - mp[0], a[1] - mp[1], b[0] - mq[0], b[1] - mq[1]);
        sa += x * u + y * v;
        sb += x * v - y * u;
        den += x * x + y * y;
    }
    let (a, b) = (sa / den, sb / den);
    p.iter()
        .zip(q)
        .map(|(v, w)| {
            let (x, y) = (v[0] - mp[0], v[1] - mp[1]);
            [w[0] - mq[0] - (a * x - b * y), w[1] - mq[1] - (b * x + a * y)]
        })
        .collect()
}

/// Grid cells `count` isolated ones: at least `gap` cells apart from each other, off the grid's outer ring,
/// and outside `avoid` (column range, row range) grown by one cell.
fn isolated_cells(
    cols: i64,
    rows: i64,
    count: usize,
    gap: i64,
    avoid: ([i64; 2], [i64; 2]),
    seed: u64,
) -> Vec<[i64; 2]> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out: Vec<[i64; 2]> = Vec::new();
    while out.len() < count {
        let c = [rng.random_range(1..cols - 1), rng.random_range(1..rows - 1)];
        let near_block =
            c[0] >= avoid.0[0] - 1 && c[0] <= avoid.0[1] && c[1] >= avoid.1[0] - 1 && c[1] <= avoid.1[1];
        if !near_block
            && out
                .iter()
                .all(|o| (o[0] - c[0]).abs().max((o[1] - c[1]).abs()) >= gap)
        {
            out.push(c);
        }
    }
    out
}

#[test]
fn the_median_test_rejects_isolated_wild_vectors_and_keeps_a_coherent_block() {
    use inspecsub_mosaic::truth_check::median_test;
    // A 30 × 40 patch grid (96 px apart) with a tenth of the patches unmeasured; the field: a similarity
    // (scale +0.3%, 0.1°, a translation), 0.1 px of noise, a misplaced image (+3, −2 px over 6 × 8 patches),
    // and 2% isolated wild vectors (3 to 50 px off).
    let (cols, rows) = (30i64, 40i64);
    let block = ([10i64, 16i64], [12i64, 20i64]);
    let in_block =
        |c: [i64; 2]| (block.0[0]..block.0[1]).contains(&c[0]) && (block.1[0]..block.1[1]).contains(&c[1]);
    let wild = isolated_cells(cols, rows, 24, 3, block, 11);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let (a, b) = (
        1.003 * 0.1f64.to_radians().cos() - 1.0,
        1.003 * 0.1f64.to_radians().sin(),
    );
    let (mut cells, mut d, mut kinds) = (Vec::new(), Vec::new(), Vec::new());
    for row in 0..rows {
        for col in 0..cols {
            let c = [col, row];
            let is_wild = wild.contains(&c);
            if !is_wild && !in_block(c) && rng.random_range(0.0..1.0) < 0.1 {
                continue;
            }
            let (x, y) = (48.0 + 96.0 * col as f64, 48.0 + 96.0 * row as f64);
            let mut v = [
                a * x - b * y + 40.0 + rng.random_range(-0.17..0.17),
                b * x + a * y - 25.0 + rng.random_range(-0.17..0.17),
            ];
            if in_block(c) {
                v = [v[0] + 3.0, v[1] - 2.0];
            }
            if is_wild {
                let (len, ang) = (
                    rng.random_range(3.0..50.0),
                    rng.random_range(0.0..std::f64::consts::TAU),
                );
                v = [v[0] + len * ang.cos(), v[1] + len * ang.sin()];
            }
            cells.push(c);
            d.push(v);
            kinds.push((is_wild, in_block(c)));
        }
    }
    let cfg = TruthCheckConfig::default();
    let t = median_test(&cells, &d, &cfg);
    assert_eq!(t.rejected.len(), cells.len());
    for (k, &(is_wild, _)) in kinds.iter().enumerate() {
        if is_wild {
            assert!(
                t.rejected[k],
                "wild vector at {:?} kept: residual {:?}",
                cells[k], t.residual[k]
            );
        }
    }
    let block_kept = (0..cells.len()).filter(|&k| kinds[k].1 && !t.rejected[k]).count();
    // All of the block but, at most, its four corners (whose neighbours are mostly outside it).
    assert!(block_kept >= 48 - 4, "{block_kept} of 48 block patches kept");
    let others = (0..cells.len()).filter(|&k| !kinds[k].0 && !kinds[k].1);
    let (n_other, rejected_other) = others.fold((0, 0), |(n, r), k| (n + 1, r + usize::from(t.rejected[k])));
    assert!(
        rejected_other * 100 <= n_other,
        "{rejected_other} of {n_other} good vectors rejected"
    );
    // The test can see: with no margin at all it rejects most of the field.
    let strict = TruthCheckConfig {
        median_threshold: 1e-3,
        median_epsilon_px: 1e-3,
        ..TruthCheckConfig::default()
    };
    let s = median_test(&cells, &d, &strict);
    assert!(s.rejected.iter().filter(|&&r| r).count() > cells.len() / 2);
}

#[test]
fn false_matches_are_rejected_and_a_misplaced_image_still_shows_in_the_residual() {
    // Truth: 1 mm/px, 2 m square. Mosaic: 0.7 mm/px, 20 × 20 patches of 96 px, warped from the truth by a
    // similarity and a mild smooth field, with (a) a misplaced image: 6 × 8 patches showing the truth
    // 3 px east and 2 px north of where they should, and (b) 8 isolated patches (2%) pasted from 8 to 12 px
    // away, which the correlation matches there: false matches with a perfect peak.
    let truth = truth_raster(2000, 3, 4_500_002.0);
    let (mw, px, [me0, mn0]) = (1920usize, 0.0007, [300_000.33, 4_500_001.67]);
    let centre = [me0 + mw as f64 * px / 2.0, mn0 - mw as f64 * px / 2.0];
    let warp = Warp::new([1.004, 0.3], [0.021, -0.017], [0.5 * px, 0.9]);
    let block = ([4i64, 10i64], [6i64, 14i64]);
    let in_block =
        |c: [i64; 2]| (block.0[0]..block.0[1]).contains(&c[0]) && (block.1[0]..block.1[1]).contains(&c[1]);
    let pasted = isolated_cells(20, 20, 8, 3, block, 23);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let paste_offsets: Vec<[f64; 2]> = pasted
        .iter()
        .map(|_| {
            let (len, ang) = (
                rng.random_range(8.0..12.0),
                rng.random_range(0.0..std::f64::consts::TAU),
            );
            [len * ang.cos(), len * ang.sin()]
        })
        .collect();
    // The extra offset, mosaic px (column, row), of the truth a mosaic pixel shows: what the geometry is
    // (the block) and what the content is (a pasted patch).
    let geometry_px = |cell: [i64; 2]| if in_block(cell) { [3.0, -2.0] } else { [0.0, 0.0] };
    let content_px = |cell: [i64; 2]| {
        let g = geometry_px(cell);
        match pasted.iter().position(|&p| p == cell) {
            Some(k) => [g[0] + paste_offsets[k][0], g[1] + paste_offsets[k][1]],
            None => g,
        }
    };
    let mosaic = warped_mosaic(&truth, mw, px, [me0, mn0], &warp, |c, r| {
        content_px([(c / 96) as i64, (r / 96) as i64])
    });
    let cfg = TruthCheckConfig {
        search_m: 0.15,
        ..TruthCheckConfig::default()
    };
    let r = truth_check(&mosaic, &truth, &cfg).unwrap();
    assert!(
        r.patches_used >= 340,
        "{} of {} patches",
        r.patches_used,
        r.patches_tried
    );
    let cell_of = |p: &[f64; 2]| {
        [
            ((p[0] - 48.0) / 96.0).round() as i64,
            ((p[1] - 48.0) / 96.0).round() as i64,
        ]
    };
    // The true displacement of each measured patch (the geometry, not the pasted content).
    let true_d: Vec<[f64; 2]> = r
        .patches
        .iter()
        .map(|p| {
            let g = geometry_px(cell_of(&p.at_px));
            let (e, n) = mosaic.point_of(p.at_px[0] + g[0], p.at_px[1] + g[1]);
            let q = warp.truth_point(centre, e, n);
            let (c, rr) = mosaic.pixel_of(q[0], q[1]);
            [c - p.at_px[0], rr - p.at_px[1]]
        })
        .collect();
    let (mut wild_seen, mut block_seen, mut block_kept) = (0, 0, 0);
    for (p, d) in r.patches.iter().zip(&true_d) {
        let cell = cell_of(&p.at_px);
        let err = (p.d_px[0] - d[0]).hypot(p.d_px[1] - d[1]);
        if pasted.contains(&cell) {
            if err > 4.0 {
                wild_seen += 1;
                assert!(
                    p.rejected,
                    "false match at {cell:?} ({err:.1} px off) kept: {:?}",
                    p.median_residual
                );
            }
            continue;
        }
        assert!(err < 0.35, "patch {cell:?}: measured {:?}, true {d:?}", p.d_px);
        if in_block(cell) {
            block_seen += 1;
            block_kept += usize::from(!p.rejected);
        } else {
            assert!(
                !p.rejected,
                "good patch {cell:?} rejected: {:?}",
                p.median_residual
            );
        }
    }
    // The pasted patches are measured where they were pasted from (else this test tests nothing).
    assert!(
        wild_seen >= 6,
        "{wild_seen} of 8 pasted patches read as false matches"
    );
    assert!(
        block_seen >= 44 && block_kept + 4 >= block_seen,
        "{block_kept} of {block_seen} block patches kept"
    );
    assert_eq!(
        r.patches_rejected,
        r.patches.iter().filter(|p| p.rejected).count()
    );
    // The validated figure is the misplaced image's: the true field over the validated patches less its own
    // best similarity.
    let kept: Vec<usize> = (0..r.patches.len()).filter(|&k| !r.patches[k].rejected).collect();
    let pts: Vec<[f64; 2]> = kept.iter().map(|&k| r.patches[k].at_px).collect();
    let q: Vec<[f64; 2]> = kept
        .iter()
        .map(|&k| {
            let (at, d) = (r.patches[k].at_px, true_d[k]);
            [at[0] + d[0], at[1] + d[1]]
        })
        .collect();
    let res = similarity_residuals(&pts, &q);
    let true_rms = (res.iter().map(|v| v[0] * v[0] + v[1] * v[1]).sum::<f64>() / res.len() as f64).sqrt();
    assert!(true_rms > 0.9, "the misplaced image leaves {true_rms} px");
    assert!(
        (r.residual_rms_px - true_rms).abs() < 0.1,
        "validated {} px, true {true_rms} px",
        r.residual_rms_px
    );
    // The raw figure keeps the false matches: they rule it.
    assert!(
        r.residual_rms_raw_px > r.residual_rms_px + 0.5,
        "raw {} px, validated {} px",
        r.residual_rms_raw_px,
        r.residual_rms_px
    );
    assert!(
        r.residual_max_raw_px > 7.0 && r.residual_max_px < 6.0,
        "{} {}",
        r.residual_max_raw_px,
        r.residual_max_px
    );
}
