use super::camera::{pixel, to_camera};
use super::epipolar::match_pair;
use super::*;
use crate::features::{FeatureSet, Keypoint};
use crate::pose::vehicle_rotation;

/// A bottom point's own descriptor (unique per point: matching is exact, the geometry is the test).
fn descriptor(p: usize) -> [f32; 64] {
    let mut d = [0f32; 64];
    let mut s = p as u64 * 2654435761 + 12345;
    for v in d.iter_mut() {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        *v = (s % 1000) as f32 / 1000.0 - 0.5;
    }
    d
}

/// The features a camera sees of the bottom points: their exact undistorted pixels.
fn view(
    camera: &types::CameraModel,
    k: &Matrix3<f64>,
    (c, r): (Vector3<f64>, Matrix3<f64>),
    world: &[Vector3<f64>],
) -> FeatureSet {
    let mut set = FeatureSet::default();
    for (p, w) in world.iter().enumerate() {
        if let Some(xc) = to_camera(&c, &r, w) {
            let uv = pixel(k, &xc);
            if uv[0] > 0.0 && uv[1] > 0.0 && uv[0] < camera.width as f64 && uv[1] < camera.height as f64 {
                set.keypoints.push(Keypoint {
                    x: uv[0],
                    y: uv[1],
                    scale: 2.0,
                    orientation_rad: 0.0,
                    response: 1.0,
                    laplacian_positive: true,
                });
                set.descriptors.push(descriptor(p));
            }
        }
    }
    set
}

/// Two cameras 0.14 m apart along the track over a flat bottom, the second started 8 cm off across
/// the baseline (the demo dive's hovering frames against the lane): its epipolar band misses every
/// true match, and the pair is lost; with the registration's homography of the pair as a second gate
/// the true matches are found and verified.
#[test]
fn the_registration_homography_finds_a_pair_the_starting_cameras_miss() {
    let camera = types::CameraModel::ictineu_downward();
    let k = crate::register::camera_matrix(&camera);
    let world: Vec<Vector3<f64>> = (-30..=30)
        .flat_map(|a| (-30..=30).map(move |b| Vector3::new(a as f64 * 0.011, b as f64 * 0.013, 10.0)))
        .collect();
    let truth = [[0.0, 0.0, 9.3], [0.14, 0.0, 9.3]];
    let poses: Vec<_> = truth
        .iter()
        .map(|t| {
            let p = CameraPose::from_vehicle(&camera, t[0], t[1], t[2], 0.0, 0.0, 0.0);
            (Vector3::from(p.centre), p.r_wc)
        })
        .collect();
    let sets: Vec<FeatureSet> = poses.iter().map(|&p| view(&camera, &k, p, &world)).collect();
    // The plane's homography A → B from the true correspondences.
    let corr: Vec<crate::homography::Correspondence> = world
        .iter()
        .filter_map(|w| {
            let (a, b) = (
                to_camera(&poses[0].0, &poses[0].1, w)?,
                to_camera(&poses[1].0, &poses[1].1, w)?,
            );
            Some(crate::homography::Correspondence {
                a: pixel(&k, &a),
                b: pixel(&k, &b),
            })
        })
        .collect();
    let h = crate::homography::dlt(&corr).unwrap();
    let start = |i: usize, east: f64| BundleCamera {
        position: [truth[i][0], truth[i][1] + east, truth[i][2]],
        attitude: [0.0; 3],
        prior_position: [truth[i][0], truth[i][1] + east, truth[i][2]],
        sigma_position: [0.05; 3],
        prior_attitude: [0.0; 3],
        sigma_attitude: [0.01; 3],
        altitude_m: 0.45,
        sigma_altitude_m: 0.01,
        dead_reckoning: [f64::NAN; 2],
    };
    let inp = BundleInput {
        features: sets.iter().collect(),
        k,
        camera: &camera,
        cameras: vec![start(0, 0.0), start(1, 0.08)],
        pairs: vec![(0, 1)],
        homographies: vec![None],
        seed: 3,
    };
    let cfg = BundleConfig::default();
    let cams: Vec<_> = inp
        .cameras
        .iter()
        .map(|c| camera_of(&start_of(c), &Vector3::from(camera.offset_m)))
        .collect();
    let truth_matches = |ms: &[(u32, u32)]| {
        ms.iter()
            .filter(|&&(a, b)| sets[0].descriptors[a as usize] == sets[1].descriptors[b as usize])
            .count()
    };
    let without = match_pair(&inp, &cams, &DepthGuides::default(), (0, 1), None, 4.0, &cfg);
    assert!(
        without.is_empty(),
        "{} matches found without the homography",
        without.len()
    );
    let with = match_pair(&inp, &cams, &DepthGuides::default(), (0, 1), Some(&h), 4.0, &cfg);
    let common = sets[0].len().min(sets[1].len()) / 2;
    assert!(with.len() > common / 2, "{} of ~{common} found", with.len());
    assert_eq!(truth_matches(&with), with.len(), "a false match passed");
    // Off, the gate finds nothing again.
    let off = BundleConfig {
        homography_gate_px: 0.0,
        ..cfg.clone()
    };
    assert!(match_pair(&inp, &cams, &DepthGuides::default(), (0, 1), Some(&h), 4.0, &off).is_empty());
}

/// A feature's guided depths are those of the tie points in its cell and the 8 around, widened by the
/// margin; with none there, it keeps the whole ray.
#[test]
fn a_depth_guide_bounds_a_feature_by_the_tie_points_around_it() {
    let mut cells = vec![[f64::INFINITY, f64::NEG_INFINITY]; 12];
    cells[4 + 1] = [0.40, 0.45];
    cells[4 + 2] = [0.30, 0.50];
    let mut g = DepthGuides {
        cell_px: 32.0,
        cols: 4,
        rows: 3,
        cells: vec![cells],
        margin: 0.1,
    };
    let r = g.range(0, 40.0, 40.0).unwrap();
    assert!(
        (r[0] - 0.27).abs() < 1e-12 && (r[1] - 0.55).abs() < 1e-12,
        "{r:?}"
    );
    // The cells around those read them too.
    assert!(g.range(0, 120.0, 80.0).is_some());
    assert!(g.range(0, 5.0, 90.0).is_some());
    assert_eq!(g.range(0, -1.0, 40.0), None);
    // An image the guides do not cover, and guiding off.
    assert_eq!(g.range(1, 40.0, 40.0), None);
    assert_eq!(DepthGuides::default().range(0, 40.0, 40.0), None);
    // Two cells from the tie points: nothing to go by.
    g.cells[0][4 + 2] = [f64::INFINITY, f64::NEG_INFINITY];
    assert_eq!(g.range(0, 110.0, 10.0), None);
}

/// The relief scenes' bottom: a 0.25 m bump on a level floor 10 m down.
fn bump_bottom(n: f64, e: f64) -> f64 {
    10.0 - 0.25 * (-((n - 0.3).powi(2) + e * e) / 0.02).exp()
}

/// The relief scenes' vehicle attitudes (roll, pitch, yaw): tilted by up to 0.6°.
fn bump_attitude(i: usize) -> [f64; 3] {
    [0.01 * (i as f64).sin(), 0.008 * (i as f64).cos(), 0.02]
}

/// Sixteen cameras in two lanes 0.3 m apart (the second flown back) over [`bump_bottom`], 0.7 m up,
/// seeing a 0.02 m lattice of bottom points, each with its own descriptor; and each camera's true
/// first return: the nearest bottom inside the echosounder's 10° cone at the vehicle's origin, found on
/// a 2 mm grid of the continuous bottom (finer than the tie points).
struct BumpScene {
    camera: types::CameraModel,
    k: Matrix3<f64>,
    world: Vec<Vector3<f64>>,
    truth: Vec<[f64; 3]>,
    sets: Vec<FeatureSet>,
    first_returns: Vec<f64>,
}

fn bump_scene() -> BumpScene {
    let camera = types::CameraModel::ictineu_downward();
    let k = crate::register::camera_matrix(&camera);
    let mut world = Vec::new();
    for a in -40..=60 {
        for b in -45..=45 {
            let (n, e) = (a as f64 * 0.02 + 0.003 * (b % 3) as f64, b as f64 * 0.02);
            world.push(Vector3::new(n, e, bump_bottom(n, e)));
        }
    }
    let truth: Vec<[f64; 3]> = (0..16)
        .map(|i| {
            let (lane, k) = (i / 8, i % 8);
            let n = if lane == 0 { k } else { 7 - k } as f64 * 0.1;
            [n, lane as f64 * 0.3 - 0.15, 9.3]
        })
        .collect();
    let mut sets = Vec::new();
    for (i, t) in truth.iter().enumerate() {
        let a = bump_attitude(i);
        let cam = CameraPose::from_vehicle(&camera, t[0], t[1], t[2], a[0], a[1], a[2]);
        sets.push(view(&camera, &k, (Vector3::from(cam.centre), cam.r_wc), &world));
    }
    let cos_half = 5f64.to_radians().cos();
    let first_returns = (0..truth.len())
        .map(|i| {
            let (t, a) = (Vector3::from(truth[i]), bump_attitude(i));
            let axis = vehicle_rotation(a[0], a[1], a[2]) * Vector3::z();
            let mut best = f64::INFINITY;
            for gn in -50..=50 {
                for ge in -50..=50 {
                    let (n, e) = (t.x + gn as f64 * 0.002, t.y + ge as f64 * 0.002);
                    let d = Vector3::new(n, e, bump_bottom(n, e)) - t;
                    if d.dot(&axis) >= cos_half * d.norm() {
                        best = best.min(d.norm());
                    }
                }
            }
            best
        })
        .collect();
    BumpScene {
        camera,
        k,
        world,
        truth,
        sets,
        first_returns,
    }
}

impl BumpScene {
    /// The adjustment's input: cameras started off by up to 2 cm along the track and level, and
    /// `sounding(i)` = (range, σ) of camera i's echosounder.
    fn input(&self, sounding: impl Fn(usize) -> (f64, f64)) -> BundleInput<'_> {
        let truth = &self.truth;
        let cameras = truth
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let start = [t[0] + 0.02 * ((i % 3) as f64 - 1.0), t[1] + 0.005, t[2]];
                let (range, sigma) = sounding(i);
                BundleCamera {
                    position: start,
                    attitude: [0.0, 0.0, 0.02],
                    prior_position: start,
                    sigma_position: [0.05, 0.05, 0.005],
                    prior_attitude: [0.0, 0.0, 0.02],
                    sigma_attitude: [0.03, 0.03, 0.01],
                    // The sounding less the camera's mounting depth below the transducer.
                    altitude_m: range - self.camera.offset_m[2],
                    sigma_altitude_m: sigma,
                    dead_reckoning: [f64::NAN; 2],
                }
            })
            .collect();
        BundleInput {
            features: self.sets.iter().collect(),
            k: self.k,
            camera: &self.camera,
            cameras,
            pairs: (0..16)
                .flat_map(|i| (i + 1..16).map(move |j| (i, j)))
                .filter(|&(i, j)| (truth[i][0] - truth[j][0]).hypot(truth[i][1] - truth[j][1]) < 0.35)
                .collect(),
            homographies: Vec::new(),
            seed: 1,
        }
    }

    /// The reconstruction's points against the true bottom once the gauge is removed (the priors
    /// started 5 mm east and up to 2 cm along the track of the truth, so the whole reconstruction
    /// may sit off by a translation, the cameras' mean offset): signed height errors, m (negative:
    /// the point lies above the bottom, nearer the cameras).
    fn point_errors(&self, res: &BundleResult) -> Vec<f64> {
        let shift = self
            .truth
            .iter()
            .zip(&res.positions)
            .map(|(t, p)| Vector3::from(*p) - Vector3::from(*t))
            .sum::<Vector3<f64>>()
            / self.truth.len() as f64;
        res.points
            .iter()
            .map(|p| {
                let q = Vector3::from(p.position) - shift;
                q.z - bump_bottom(q.x, q.y)
            })
            .collect()
    }
}

/// Cameras over a bumpy bottom (a 0.25 m bump seen from 0.45 m) seeing a lattice of points with unique
/// descriptors, started 2 cm off along the track and level (they are tilted by up to 0.6°): the
/// adjustment must recover the baselines and put the points on the bottom.
#[test]
fn the_adjustment_recovers_cameras_over_relief() {
    let scene = bump_scene();
    let (camera, world, truth) = (&scene.camera, &scene.world, &scene.truth);
    // Exact soundings, each with its own σ, which the adjustment must use: the configured fallback
    // below is too loose to hold the scale.
    let input = scene.input(|i| (scene.first_returns[i], 0.0015));
    let cfg = BundleConfig {
        odometry_sigma_min_m: 0.05,
        // Exact soundings in this test; the tie points sample the bump 2 cm apart, so the first return
        // modelled on them is off by up to 2 mm.
        sigma_first_return_m: 0.0015,
        sigma_altitude_m: 1.0,
        // This scene's cameras tilt by up to 0.6°.
        sigma_tilt_rad: 2f64.to_radians(),
        ..BundleConfig::default()
    };
    // The first return modelled from the true tie points (a quadric over them) is within 2.5 mm of the
    // true one on every camera; the nearest tie point inside the beam is up to 23 mm long.
    for (i, t) in truth.iter().enumerate() {
        let a = bump_attitude(i);
        let cam = CameraPose::from_vehicle(camera, t[0], t[1], t[2], a[0], a[1], a[2]);
        let (c, r) = (Vector3::from(cam.centre), cam.r_wc);
        let echo = camera_to_vehicle().transpose() * (-Vector3::from(camera.offset_m));
        let pts: Vec<Vector3<f64>> = world.iter().map(|w| r.transpose() * (w - c) - echo).collect();
        let modelled = modelled_first_return(&pts, cfg.echosounder_beam_deg).unwrap();
        let err = modelled - scene.first_returns[i];
        assert!(err.abs() < 2.5e-3, "camera {i}: first return off by {err} m");
    }
    let res = bundle_adjust(&input, &cfg).unwrap();
    assert!(res.stats.points > 500, "{:?}", res.stats);
    // Noise-free observations; the priors, 2 cm off on purpose, leave a few hundredths of a pixel.
    assert!(res.stats.rms_px < 0.1, "{:?}", res.stats);
    // The reconstruction's relative geometry: consecutive baselines to a millimetre.
    for i in 1..16 {
        let d = |v: &[[f64; 3]], i: usize| Vector3::from(v[i]) - Vector3::from(v[i - 1]);
        let err = (d(&res.positions, i) - d(truth, i)).norm();
        assert!(err < 1e-3, "baseline {i}: {err} m; {:?}", res.stats);
    }
    // Points on the bump lie on the true bottom.
    let mut errs: Vec<f64> = scene.point_errors(&res).iter().map(|e| e.abs()).collect();
    errs.sort_by(f64::total_cmp);
    let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
    let p99 = errs[errs.len() * 99 / 100];
    assert!(
        rms < 2e-3 && p99 < 3e-3,
        "rms {rms}, p99 {p99}, max {}",
        errs[errs.len() - 1]
    );
}

/// The same scene with centimetre soundings, three of which caught something the tie points do not
/// describe (a boulder top the lights clip white) and read 6 cm short. Held under the Huber loss they
/// pull the whole bottom towards the cameras, and the scale with it; dropped, they leave the bottom
/// where the other soundings put it.
#[test]
fn soundings_the_tie_points_cannot_explain_are_dropped() {
    let scene = bump_scene();
    let short = [2usize, 7, 11];
    let input = scene.input(|i| {
        let r = scene.first_returns[i];
        (if short.contains(&i) { r - 0.06 } else { r }, 0.01)
    });
    let cfg = BundleConfig {
        odometry_sigma_min_m: 0.05,
        sigma_first_return_m: 0.0015,
        sigma_tilt_rad: 2f64.to_radians(),
        ..BundleConfig::default()
    };
    let bias = |cfg: &BundleConfig| {
        let res = bundle_adjust(&input, cfg).unwrap();
        let e = scene.point_errors(&res);
        (e.iter().sum::<f64>() / e.len() as f64, res.stats)
    };
    let (kept, stats) = bias(&BundleConfig {
        range_outlier_sigma: f64::INFINITY,
        ..cfg.clone()
    });
    assert_eq!(stats.soundings_rejected, 0);
    assert!(
        kept < -3e-3,
        "held, the short soundings lift the bottom {kept} m; {stats:?}"
    );
    let (dropped, stats) = bias(&cfg);
    assert_eq!((stats.soundings, stats.soundings_rejected), (13, 3), "{stats:?}");
    assert!(dropped.abs() < 1e-3, "bottom {dropped} m off; {stats:?}");
}

/// The relief scene seen through the true camera, adjusted from a camera matrix whose focal length is
/// `wrong` × the true one: the focal length estimated (None: not estimated), the consecutive baselines'
/// RMS error against the truth (m) and the points' RMS height error (m).
fn focal_run(
    wrong: f64,
    estimate: bool,
    distortion: bool,
    sounding_sigma: f64,
) -> (Option<Calibration>, f64, f64) {
    let scene = bump_scene();
    let mut input = scene.input(|i| (scene.first_returns[i], sounding_sigma));
    let mut camera = scene.camera.clone();
    camera.fx *= wrong;
    camera.fy *= wrong;
    input.camera = &camera;
    input.k = crate::register::camera_matrix(&camera);
    let cfg = BundleConfig {
        odometry_sigma_min_m: 0.05,
        sigma_first_return_m: 0.0015,
        sigma_altitude_m: 1.0,
        sigma_tilt_rad: 2f64.to_radians(),
        estimate_focal: Some(estimate),
        estimate_distortion: distortion,
        ..BundleConfig::default()
    };
    let res = bundle_adjust(&input, &cfg).unwrap();
    let truth = &scene.truth;
    let d = |v: &[[f64; 3]], i: usize| Vector3::from(v[i]) - Vector3::from(v[i - 1]);
    let baselines = (1..truth.len())
        .map(|i| (d(&res.positions, i) - d(truth, i)).norm_squared())
        .sum::<f64>()
        / (truth.len() - 1) as f64;
    let e = scene.point_errors(&res);
    let heights = (e.iter().map(|e| e * e).sum::<f64>() / e.len() as f64).sqrt();
    assert_eq!(res.camera.is_some(), estimate);
    (res.stats.calibration, baselines.sqrt(), heights)
}

/// Self-calibration: started 9 % long, the focal length comes back to the true one; held at the
/// wrong one, the reconstruction is off.
#[test]
fn the_adjustment_estimates_a_wrong_focal_length() {
    let truth = types::CameraModel::ictineu_downward().fx;
    let (none, base_fixed, h_fixed) = focal_run(1.09, false, false, 0.0015);
    assert!(none.is_none());
    let (cal, base_est, h_est) = focal_run(1.09, true, false, 0.0015);
    let cal = cal.unwrap();
    let err = cal.focal_px / truth - 1.0;
    eprintln!(
        "fixed: baselines {base_fixed} m, heights {h_fixed} m; estimated {cal:?}: baselines {base_est} m, heights {h_est} m"
    );
    assert!(err.abs() < 0.01, "focal {} px against {truth} px", cal.focal_px);
    // The soundings' 1.5 mm over 0.7 m hold it to a few percent at 1 px per observation.
    assert!(
        cal.focal_sigma_px > 0.0 && cal.focal_sigma_px < 0.05 * truth,
        "{cal:?}"
    );
    assert!(base_est < 0.5 * base_fixed && h_est < 0.5 * h_fixed);
    // With k1, k2 free too (the true lens has none left in the observations).
    let (cal, _, _) = focal_run(1.09, true, true, 0.0015);
    let cal = cal.unwrap();
    eprintln!("with distortion: {cal:?}");
    assert!(
        (cal.focal_px / truth - 1.0).abs() < 0.01 && cal.k1.abs() < 0.02,
        "{cal:?}"
    );
}

/// Started at the true focal length, the estimate stays there (within the half percent that the
/// first return modelled on a 2 cm lattice of tie points leaves in this scene's scale).
#[test]
fn a_right_focal_length_stays_put() {
    let (cal, _, _) = focal_run(1.0, true, false, 0.0015);
    let cal = cal.unwrap();
    assert!(
        (cal.focal_px / cal.focal_px_initial - 1.0).abs() < 0.01,
        "{cal:?}"
    );
}

#[test]
fn one_feature_set_per_camera_or_a_typed_error() {
    let scene = bump_scene();
    let mut input = scene.input(|i| (scene.first_returns[i], 0.0015));
    let cameras = input.cameras.len();
    input.features.pop();
    let err = bundle_adjust(&input, &BundleConfig::default()).unwrap_err();
    assert_eq!(
        err,
        BundleError::FeatureCount {
            features: cameras - 1,
            cameras
        }
    );
    assert_eq!(
        err.to_string(),
        format!("{} feature sets for {cameras} cameras", cameras - 1)
    );
    let mosaic = crate::MosaicError::from(err);
    assert!(
        mosaic.to_string().starts_with("bundle adjustment failed: "),
        "{mosaic}"
    );
}

/// The unit-weight σ of errors drawn with a known scatter per coordinate comes back to it over σ_px,
/// with the unknowns taken off the redundancy; lost observations (infinite) are left out.
#[test]
fn the_unit_weight_sigma_is_the_scatter_over_the_redundancy() {
    // 2-D errors of length √2·0.5: 0.5 px per coordinate.
    let mut errs = vec![0.5 * std::f64::consts::SQRT_2; 400];
    errs.push(f64::INFINITY);
    let s = unit_weight_sigma(&errs, 0, 1.0);
    assert!((s - 0.5).abs() < 1e-12, "{s}");
    // Half the 800 coordinates spent on unknowns: the same residuals weigh √2 as much.
    let s = unit_weight_sigma(&errs, 400, 0.5);
    assert!((s - 2f64.sqrt()).abs() < 1e-12, "{s}");
    assert!(unit_weight_sigma(&errs, 800, 1.0).is_nan());
}
