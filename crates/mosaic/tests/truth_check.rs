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

#[test]
fn a_mosaic_warped_from_the_truth_gives_back_the_known_distortion_and_offset() {
    // Truth: 1 mm/px, 1.6 m square. Mosaic: 0.7 mm/px, 1 m square inside it.
    let (tw, th) = (1600usize, 1600usize);
    let truth = GeoRaster {
        width: tw,
        height: th,
        gray: texture(tw, th, 7),
        valid: vec![true; tw * th],
        origin_easting_m: 300_000.0,
        origin_northing_m: 4_500_001.6,
        pixel_size_m: 0.001,
        epsg: Some(32631),
    };
    let (mw, mh, px) = (1400usize, 1400usize, 0.0007);
    let (me0, mn0) = (300_000.3, 4_500_001.3);
    let centre = [me0 + mw as f64 * px / 2.0, mn0 - mh as f64 * px / 2.0];
    let warp = Warp {
        scale: 1.006,
        rot: 0.4f64.to_radians(),
        shift: [0.031, -0.047],
        amp: 2.5 * px,
        wavelength: 0.8,
    };
    let mut gray = vec![0.0f32; mw * mh];
    let mut valid = vec![false; mw * mh];
    for r in 0..mh {
        for c in 0..mw {
            let (e, n) = (me0 + (c as f64 + 0.5) * px, mn0 - (r as f64 + 0.5) * px);
            let q = truth_point(&warp, centre, e, n);
            let (tc, tr) = truth.pixel_of(q[0], q[1]);
            if let Some(g) = truth.sample(tc, tr) {
                gray[r * mw + c] = g;
                valid[r * mw + c] = true;
            }
        }
    }
    let mosaic = GeoRaster {
        width: mw,
        height: mh,
        gray,
        valid,
        origin_easting_m: me0,
        origin_northing_m: mn0,
        pixel_size_m: px,
        epsg: Some(32631),
    };
    let cfg = TruthCheckConfig {
        search_m: 0.15,
        ..TruthCheckConfig::default()
    };
    let r = truth_check(&mosaic, &truth, &cfg).unwrap();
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
fn a_geotiff_written_by_the_mosaic_reads_back_with_its_georeference_and_coverage() {
    use inspecsub_mosaic::geotiff::{CogWriter, GeoTiffSpec};
    use inspecsub_mosaic::truth_check::read_geotiff;
    let dir = std::env::temp_dir().join(format!("truth-check-read-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("m.tif");
    let (w, h) = (300u32, 200u32);
    let spec = GeoTiffSpec {
        width: w,
        height: h,
        epsg: 32631,
        origin_easting_m: 274_188.194_7,
        origin_northing_m: 4_583_355.583_8,
        pixel_size_m: 0.0007,
        tile_px: 256,
        deflate_level: 6,
    };
    let gray: Vec<u8> = (0..w * h).map(|k| ((k % w) as u8).wrapping_mul(3)).collect();
    let alpha: Vec<u8> = (0..w * h).map(|k| if k % w < 250 { 255 } else { 0 }).collect();
    let mut wr = CogWriter::create(&path, spec.clone()).unwrap();
    wr.write_rows(&gray, &alpha, h as usize).unwrap();
    wr.finish().unwrap();
    let r = read_geotiff(&path).unwrap();
    assert_eq!((r.width, r.height, r.epsg), (300, 200, Some(32631)));
    assert!((r.origin_easting_m - spec.origin_easting_m).abs() < 1e-6);
    assert!((r.origin_northing_m - spec.origin_northing_m).abs() < 1e-6);
    assert!((r.pixel_size_m - 0.0007).abs() < 1e-12);
    assert_eq!(r.gray[5 * 300 + 7], gray[5 * 300 + 7] as f32);
    assert!(r.valid[5 * 300 + 249] && !r.valid[5 * 300 + 250]);
    // A missing file names itself.
    let err = read_geotiff(&dir.join("none.tif")).unwrap_err().to_string();
    assert!(err.contains("none.tif"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
