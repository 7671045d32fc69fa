//! Mosaics of images without navigation (`mosaic::inputs::unnavigated_inputs` then the same
//! `mosaic::pipeline::run`): the real Skerki and ACFR frames each give one piece with every frame, the
//! ACFR layout after the best similarity lies where the frames' own georeference (withheld from the
//! mosaic) puts them, a simulated two-lane survey with its navigation withheld comes back within 2 px
//! of its true geometry after the best similarity, and ground control of 5 mm σ ties it to the map
//! within 1 cm; the Sparus clip's frames give one piece that turns as the clip's camera poses did.

use geo::geotiff::GeoImage;
use inspecsub_mosaic as mosaic;
use mosaic::homography::{Correspondence, apply};
use mosaic::inputs::{CameraSource, Scale, similarity_b_to_a, unnavigated_inputs};
use mosaic::pipeline::{MosaicConfig, Products, Quiet};
use mosaic::{ImagePlacement, PoseInput};
use nalgebra::Matrix3;
use std::path::{Path, PathBuf};
use types::{CameraModel, Geodetic};

// The geotransform inverse of the shared file is for the coverage tests, not used here.
#[allow(dead_code)]
use crate::acfr;
use crate::pipeline_user_data::bottom;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("inspecsub-unnav-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The camera the placements are through (the self-calibrated one when the adjustment estimated it).
fn camera_of(products: &Products, inputs: &mosaic::inputs::MosaicInputs) -> CameraModel {
    products
        .registration
        .camera
        .clone()
        .unwrap_or(inputs.camera.clone())
}

/// A stored pixel → undistorted pixel of `camera`.
fn undistort(camera: &CameraModel, p: [f64; 2]) -> [f64; 2] {
    let (xn, yn) = camera.unproject_normalised(p[0], p[1]);
    [camera.cx + camera.fx * xn, camera.cy + camera.fy * yn]
}

/// One piece: every frame placed, drawn, and linked to the others by registered pairs.
pub(crate) fn assert_one_piece_with_every_frame(name: &str, products: &Products, frames: usize) {
    let parts = products.registration.linked_parts();
    let linked = parts.iter().all(|&p| p == parts[0]);
    println!(
        "{name}: {} of {frames} frames placed, {} drawn, {} pairs, linked in one part: {linked}",
        products.placements.len(),
        products.report.blend.images_used,
        products.registration.pairs.len()
    );
    assert_eq!(products.placements.len(), frames, "{name}: every frame placed");
    assert_eq!(
        products.report.blend.images_used, frames,
        "{name}: every frame drawn"
    );
    assert!(linked, "{name}: the frames are linked in one piece: {parts:?}");
}

/// RMS distance between `got` and `truth` (same handedness) after the best similarity got → truth.
fn rms_after_similarity(got: &[[f64; 2]], truth: &[[f64; 2]]) -> f64 {
    let corr: Vec<Correspondence> = got
        .iter()
        .zip(truth)
        .map(|(&b, &a)| Correspondence { a, b })
        .collect();
    similarity_b_to_a(&corr).unwrap().1
}

#[test]
fn skerki_frames_without_navigation_give_one_piece_with_every_frame() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/underwater/skerki");
    if !dir.is_dir() {
        eprintln!("SKIPPED: {} is absent", dir.display());
        return;
    }
    let mut config = MosaicConfig::default();
    // One pixel of the first frame in {L}: its nominal size on the carrier grid's scale.
    config.grid.resolution_m = Some(mosaic::inputs::NOMINAL_PIXEL_M * mosaic::inputs::CARRIER_GRID_SCALE);
    let (inputs, layout) = unnavigated_inputs(
        &dir,
        CameraSource::FieldOfView(42.0),
        Scale::Pixels,
        &config.register,
        &|_, _| {},
    )
    .unwrap();
    println!("skerki: chain {:?}; left out {:?}", layout.links, inputs.left_out);
    let out = tmp("skerki").join("mosaic.tif");
    let products = mosaic::pipeline::run(&inputs, &config, &out, &mut Quiet).unwrap();
    assert_one_piece_with_every_frame("skerki", &products, 6);
    // The GeoTIFF re-stated in {L}, in pixels: no EPSG code, one pixel a pixel, and the first frame's
    // principal point (the origin of {L}) where the mosaic's grid puts it.
    mosaic::local_frame::restate_geotiff(&out, &products.grid, mosaic::inputs::NOMINAL_PIXEL_M, false)
        .unwrap();
    let back = geo::geotiff::read(&out).unwrap();
    let t = back.georef.transform.0;
    assert!(back.georef.crs.is_none(), "{:?}", back.georef.crs);
    assert!(
        (t[1] - 1.0).abs() < 1e-6 && (t[5] + 1.0).abs() < 1e-6 && t[2] == 0.0 && t[4] == 0.0,
        "{t:?}"
    );
    // The mosaic pixel (column, row) of {W}'s origin, from the grid's pixel-centre map, and {L}'s
    // coordinates of it: (0, 0).
    let g = &products.grid.grid.pixel_to_world;
    let m = Matrix3::new(
        g[0][0], g[0][1], g[0][2], g[1][0], g[1][1], g[1][2], 0.0, 0.0, 1.0,
    );
    let [col, row] = apply(&m.try_inverse().unwrap(), [0.0, 0.0]);
    let (x, y) = back.georef.transform.apply(col + 0.5, row + 0.5);
    assert!(
        x.abs() < 1e-6 && y.abs() < 1e-6,
        "the origin of {{L}} at ({x}, {y})"
    );
    // GDAL, where it is installed, reads a local engineering CRS.
    if let Ok(o) = std::process::Command::new("gdalinfo").arg(&out).output() {
        let text = String::from_utf8_lossy(&o.stdout);
        println!(
            "gdalinfo: {}",
            text.lines()
                .filter(|l| l.contains("CRS") || l.contains("Pixel Size"))
                .collect::<Vec<_>>()
                .join(" | ")
        );
        assert!(text.contains("ENGCRS") || text.contains("LOCAL_CS"), "{text}");
    }
}

#[test]
fn acfr_runs_without_their_georeference_give_one_piece_where_it_puts_the_frames() {
    let Some(root) = acfr::acfr() else { return };
    let mut config = MosaicConfig::default();
    // 2.5 nominal pixels: the layout is measured, not the detail, and the test stays quick.
    config.grid.resolution_m = Some(0.0025);
    let work = tmp("acfr");
    let mut worst = (0.0f64, 0.0f64);
    for run in acfr::runs(&root) {
        let name = run.file_name().unwrap().to_string_lossy().into_owned();
        let (inputs, _) = unnavigated_inputs(
            &run,
            CameraSource::FieldOfView(42.0),
            Scale::Pixels,
            &config.register,
            &|_, _| {},
        )
        .unwrap();
        let frames: Vec<GeoImage> = mosaic::inputs::frame_files(&run)
            .unwrap()
            .iter()
            .map(|f| geo::geotiff::read(f).unwrap())
            .collect();
        let products =
            mosaic::pipeline::run(&inputs, &config, &work.join(&name).join("mosaic.tif"), &mut Quiet)
                .unwrap();
        assert_one_piece_with_every_frame(&name, &products, frames.len());
        // The frames' centres and corners where their own georeference puts them (north, east) and
        // where the mosaic placed them.
        let camera = camera_of(&products, &inputs);
        let (w, h) = (f64::from(camera.width), f64::from(camera.height));
        let mut got = (Vec::new(), Vec::new());
        let mut truth = (Vec::new(), Vec::new());
        for (f, p) in frames.iter().zip(&products.placements) {
            for (k, px) in [[w / 2.0, h / 2.0], [0.0, 0.0], [w, 0.0], [0.0, h], [w, h]]
                .iter()
                .enumerate()
            {
                let (e, n) = f.georef.transform.apply(px[0], px[1]);
                let g = apply(&p.image_to_world, undistort(&camera, *px));
                let (gs, ts) = if k == 0 {
                    (&mut got.0, &mut truth.0)
                } else {
                    (&mut got.1, &mut truth.1)
                };
                gs.push(g);
                ts.push([n, e]);
            }
        }
        let centres = rms_after_similarity(&got.0, &truth.0);
        let corners = rms_after_similarity(&got.1, &truth.1);
        println!(
            "{name}: after the best similarity, frame centres {centres:.4} m RMS, corners {corners:.4} m RMS"
        );
        worst = (worst.0.max(centres), worst.1.max(corners));
    }
    println!(
        "ACFR worst: centres {:.4} m, corners {:.4} m RMS",
        worst.0, worst.1
    );
    // The frames' georeference is the AUV's navigation (centimetres between frames) and an affine blind
    // to the lens (the self-calibrated pincushion moves the corners 5–9 % of the half-frame).
    assert!(
        worst.0 < 0.06,
        "frame centres {:.4} m RMS off the frames' georeference",
        worst.0
    );
    assert!(
        worst.1 < 0.15,
        "frame corners {:.4} m RMS off the frames' georeference",
        worst.1
    );
    let _ = std::fs::remove_dir_all(&work);
}

/// The simulated survey: two lanes east and back west over a flat textured bottom, 1.5 m up, the
/// navigation withheld; its camera and the true pose of each image (in a frame at 41.4° N, 0.35° E).
struct Survey {
    dir: PathBuf,
    camera: CameraModel,
    poses: Vec<PoseInput>,
    frame: geo::LocalFrame,
}

const ALTITUDE_M: f64 = 1.5;

fn survey(name: &str) -> Survey {
    let dir = tmp(name);
    let camera = CameraModel {
        width: 320,
        height: 240,
        fx: 300.0,
        fy: 300.0,
        cx: 159.5,
        cy: 119.5,
        ..Default::default()
    };
    std::fs::write(
        dir.join("camera.toml"),
        "width = 320\nheight = 240\nfx = 300\nfy = 300\ncx = 159.5\ncy = 119.5\n",
    )
    .unwrap();
    let mut poses = Vec::new();
    let mut csv = String::from("file\n");
    for k in 0..16 {
        // Lane 1 east at north 0, lane 2 back west 0.7 m south (0.5 m of side overlap), yaw along track.
        let (lane, step) = (k / 8, (k % 8) as f64);
        let east = if lane == 0 {
            0.3 * step
        } else {
            0.3 * (7.0 - step) + 0.05
        };
        let north = -0.7 * lane as f64 + 0.01 * step;
        let yaw: f64 = if lane == 0 {
            std::f64::consts::FRAC_PI_2
        } else {
            -std::f64::consts::FRAC_PI_2
        };
        let yaw = yaw + 0.02 * (step - 3.5).sin();
        let pose = PoseInput {
            file: dir.join(format!("{k:02}.png")),
            time: k as f64,
            north,
            east,
            yaw_rad: yaw,
            altitude_m: ALTITUDE_M,
            sigma_altitude: f64::NAN,
            sigma_north: 0.0,
            sigma_east: 0.0,
            sigma_yaw: 0.0,
            depth_m: 0.0,
            sigma_depth: 0.0,
            roll_pitch_rad: [0.0; 2],
            dead_reckoning: [f64::NAN; 2],
        };
        let s = truth_to_world(&pose, &camera);
        let img = image::GrayImage::from_fn(camera.width, camera.height, |u, v| {
            let [n, e] = apply(&s, [u as f64, v as f64]);
            let (xn, yn) = (
                (u as f64 - camera.cx) / camera.fx,
                (v as f64 - camera.cy) / camera.fy,
            );
            let light = 1.0 - 0.3 * (xn * xn + yn * yn);
            image::Luma([(40.0 + 200.0 * bottom(n, e) * light) as u8])
        });
        img.save(&pose.file).unwrap();
        csv.push_str(&format!("{k:02}.png\n"));
        poses.push(pose);
    }
    std::fs::write(dir.join("images.csv"), csv).unwrap();
    let frame = geo::LocalFrame::new(Geodetic {
        latitude_deg: 41.4,
        longitude_deg: 0.35,
        height_m: 0.0,
    });
    Survey {
        dir,
        camera,
        poses,
        frame,
    }
}

/// A true pose's undistorted pixels → {W} on the flat bottom.
fn truth_to_world(pose: &PoseInput, camera: &CameraModel) -> Matrix3<f64> {
    let k = mosaic::register::camera_matrix(camera);
    mosaic::register::nav_similarity(pose, camera) * k.try_inverse().unwrap()
}

/// Per image, a 5 × 4 lattice of its pixels: where the placement puts them and where they truly are.
fn lattice(
    survey: &Survey,
    placements: &[ImagePlacement],
    camera: &CameraModel,
) -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
    let (mut got, mut truth) = (Vec::new(), Vec::new());
    for p in placements {
        let t = survey.poses.iter().find(|q| q.file == p.file).unwrap();
        let s = truth_to_world(t, &survey.camera);
        for i in 0..5 {
            for j in 0..4 {
                let px = [
                    f64::from(camera.width - 1) * i as f64 / 4.0,
                    f64::from(camera.height - 1) * j as f64 / 3.0,
                ];
                got.push(apply(&p.image_to_world, undistort(camera, px)));
                truth.push(apply(&s, px));
            }
        }
    }
    (got, truth)
}

#[test]
fn a_simulated_survey_without_its_navigation_keeps_its_geometry_within_2_px() {
    let s = survey("sim");
    let config = MosaicConfig::default();
    let gsd = ALTITUDE_M / s.camera.fx;
    let (inputs, layout) = unnavigated_inputs(
        &s.dir.join("images.csv"),
        CameraSource::File(&s.dir.join("camera.toml")),
        Scale::Gsd(gsd),
        &config.register,
        &|_, _| {},
    )
    .unwrap();
    let products =
        mosaic::pipeline::run(&inputs, &config, &s.dir.join("out/mosaic.tif"), &mut Quiet).unwrap();
    assert_one_piece_with_every_frame("simulated survey", &products, 16);
    let loops = products
        .registration
        .pairs
        .iter()
        .filter(|p| p.j > p.i + 1)
        .count();
    let camera = camera_of(&products, &inputs);
    // The chained layout alone, and the mosaic: their geometry after the best similarity.
    let chained: Vec<ImagePlacement> = inputs
        .poses
        .iter()
        .map(|p| ImagePlacement {
            file: p.file.clone(),
            time: p.time,
            image_to_world: truth_to_world(p, &inputs.camera),
            camera: None,
        })
        .collect();
    let (cg, ct) = lattice(&s, &chained, &inputs.camera);
    let (g, t) = lattice(&s, &products.placements, &camera);
    let chained_px = rms_after_similarity(&cg, &ct) / gsd;
    let mosaic_px = rms_after_similarity(&g, &t) / gsd;
    println!(
        "simulated survey: {} chain links, {loops} non-consecutive pairs; after the best similarity the chained layout \
         {chained_px:.2} px RMS, the mosaic {mosaic_px:.2} px RMS off the truth",
        layout.links.len()
    );
    assert!(
        loops >= 4,
        "the return lane closes its loops with the first: {loops} non-consecutive pairs"
    );
    assert!(mosaic_px <= 2.0, "{mosaic_px:.2} px RMS");
}

#[test]
fn ground_control_of_5_mm_ties_an_unnavigated_survey_to_the_map_within_1_cm() {
    let s = survey("gcps");
    let config = MosaicConfig::default();
    // No scale given: the control sets it.
    let (inputs, layout) = unnavigated_inputs(
        &s.dir.join("images.csv"),
        CameraSource::File(&s.dir.join("camera.toml")),
        Scale::Pixels,
        &config.register,
        &|_, _| {},
    )
    .unwrap();
    // Four control points on the bottom near the survey's corners, each marked in one image, their
    // positions given to the map with a few millimetres of error (σ 5 mm).
    let mut csv = String::from("image,x,y,latitude,longitude,sigma\n");
    for (img, px, err) in [
        (0usize, [60.0, 50.0], [0.003, -0.002]),
        (7, [250.0, 70.0], [-0.002, 0.003]),
        (8, [80.0, 180.0], [0.002, 0.002]),
        (15, [270.0, 200.0], [-0.003, -0.001]),
    ]
    .iter()
    {
        let pose = &s.poses[*img];
        let w = apply(&truth_to_world(pose, &s.camera), *px);
        let g = s.frame.to_geodetic([w[0] + err[0], w[1] + err[1], 0.0]);
        csv.push_str(&format!(
            "{:02}.png,{},{},{:.10},{:.10},0.005\n",
            img, px[0], px[1], g.latitude_deg, g.longitude_deg
        ));
    }
    let gcps = s.dir.join("gcps.csv");
    std::fs::write(&gcps, csv).unwrap();
    let control = mosaic::inputs::gcps::read_gcps(&gcps, &layout.files).unwrap();
    let (products, report) = mosaic::pipeline::control::run_with_control(
        &inputs,
        &control,
        &config,
        &s.dir.join("out/mosaic.tif"),
        &mut Quiet,
    )
    .unwrap();
    assert_one_piece_with_every_frame("controlled survey", &products, 16);
    // Every image's centre and corners on the map against the truth.
    let camera = camera_of(&products, &inputs);
    let mut worst: f64 = 0.0;
    let mut ss = 0.0;
    let mut n = 0.0;
    for p in &products.placements {
        let t = s.poses.iter().find(|q| q.file == p.file).unwrap();
        for px in [
            [159.5, 119.5],
            [0.0, 0.0],
            [319.0, 0.0],
            [0.0, 239.0],
            [319.0, 239.0],
        ] {
            let got = apply(&p.image_to_world, undistort(&camera, px));
            let g = control.frame.to_geodetic([got[0], got[1], 0.0]);
            let truth = apply(&truth_to_world(t, &s.camera), px);
            let d = s.frame.to_ned(&g);
            let e = (d[0] - truth[0]).hypot(d[1] - truth[1]);
            worst = worst.max(e);
            ss += e * e;
            n += 1.0;
        }
    }
    let rms = (ss / n).sqrt();
    println!(
        "ground control: layout {:.4} m RMS at the points (scale {:.4}); mosaic {:.4} m RMS at them after {} run(s); \
         image centres and corners {rms:.4} m RMS, largest {worst:.4} m off the truth on the map",
        report.layout.rms_m, report.layout.scale, report.mosaic.rms_m, report.runs
    );
    assert!(rms < 0.01 && worst < 0.02, "{rms:.4} m RMS, largest {worst:.4} m");
}

/// The heading about the vertical of a camera pose `qz, qw` (the clip's tilts, `qx`, `qy` ≈ 0.04, are
/// left out), radians.
fn quaternion_yaw(qz: f64, qw: f64) -> f64 {
    2.0 * qz.atan2(qw)
}

#[test]
fn sparus_frames_without_navigation_give_one_piece_that_turns_as_the_camera_did() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/underwater/sparus");
    if !root.is_dir() {
        eprintln!("SKIPPED: {} is absent", root.display());
        return;
    }
    let config = MosaicConfig::default();
    let (inputs, _) = unnavigated_inputs(
        &root.join("frames"),
        CameraSource::FieldOfView(42.0),
        Scale::Pixels,
        &config.register,
        &|_, _| {},
    )
    .unwrap();
    let frames = inputs.poses.len() + inputs.left_out.len();
    let products =
        mosaic::pipeline::run(&inputs, &config, &tmp("sparus").join("mosaic.tif"), &mut Quiet).unwrap();
    assert_one_piece_with_every_frame("sparus", &products, frames);
    // The frames are 5 a second from the video's start.
    assert_turns_as_the_poses("sparus", &root, &products, &inputs, &|p| {
        let k: f64 = p.file.file_stem().unwrap().to_string_lossy()[6..]
            .parse()
            .unwrap();
        k / 5.0
    });
}

/// Checks that the mosaic's frames turn as the Sparus clip's camera poses did (in `root`):
/// `time_of` gives a placed frame's time from the video's start, s.
pub(crate) fn assert_turns_as_the_poses(
    name: &str,
    root: &Path,
    products: &Products,
    inputs: &mosaic::inputs::MosaicInputs,
    time_of: &dyn Fn(&ImagePlacement) -> f64,
) {
    // The camera's heading at each frame's time, from the clip's poses (10 Hz) interpolated.
    let start: f64 = std::fs::read_to_string(root.join("sparus_time_offset.yaml"))
        .unwrap()
        .split(':')
        .nth(1)
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    let table = dive_io::folder::CsvTable::read(&root.join("sparus_snippet.csv")).unwrap();
    let poses: Vec<(f64, f64)> = table
        .records()
        .map(|r| {
            let yaw = quaternion_yaw(r.number("qz").unwrap(), r.number("qw").unwrap());
            (r.number("ts").unwrap() - start, yaw)
        })
        .collect();
    let heading_at = |t: f64| {
        let k = poses.partition_point(|p| p.0 <= t).clamp(1, poses.len() - 1);
        let (a, b) = (poses[k - 1], poses[k]);
        let f = ((t - a.0) / (b.0 - a.0)).clamp(0.0, 1.0);
        a.1 + f * (b.1 - a.1)
    };
    // Each frame's image-right direction in the mosaic, and its time.
    let camera = camera_of(products, inputs);
    let c = [camera.cx, camera.cy];
    let frame_dirs: Vec<(f64, f64)> = products
        .placements
        .iter()
        .map(|p| {
            let (a, b) = (
                apply(&p.image_to_world, c),
                apply(&p.image_to_world, [c[0] + 100.0, c[1]]),
            );
            ((b[1] - a[1]).atan2(b[0] - a[0]), time_of(p))
        })
        .collect();
    let wrap = types::wrap_angle;
    let got: Vec<f64> = frame_dirs
        .iter()
        .map(|(g, _)| wrap(g - frame_dirs[0].0))
        .collect();
    // The poses' handedness against the mosaic's is not stated, nor how well the clip's clock meets
    // the poses' (the first six poses repeat one value): the sign and the lag, within ±1 s, that fit.
    let fit = |sign: f64, lag: f64| {
        let h0 = heading_at(frame_dirs[0].1 + lag);
        let ss: f64 = frame_dirs
            .iter()
            .zip(&got)
            .map(|((_, t), g)| (g - sign * wrap(heading_at(t + lag) - h0)).powi(2))
            .sum();
        (ss / got.len() as f64).sqrt()
    };
    let (sign, lag, err) = [1.0, -1.0]
        .iter()
        .flat_map(|&s| (-20..=20).map(move |k| (s, 0.05 * k as f64)))
        .map(|(s, l)| (s, l, fit(s, l)))
        .min_by(|a, b| a.2.total_cmp(&b.2))
        .unwrap();
    let turned = wrap(heading_at(frame_dirs.last().unwrap().1 + lag) - heading_at(frame_dirs[0].1 + lag));
    println!(
        "{name}: over the clip the camera turned {:.2}° (poses {lag:+.2} s from the clip's clock), the mosaic's \
         frames {:.2}° (sign {sign}); {:.2}° RMS frame by frame; at the video's own clock {:.2}° RMS",
        turned.to_degrees(),
        got.last().unwrap().to_degrees(),
        err.to_degrees(),
        fit(sign, 0.0).to_degrees()
    );
    assert!(turned.abs() > 10f64.to_radians(), "the clip turns");
    assert!(err < 1.5f64.to_radians(), "{:.2}° RMS", err.to_degrees());
}
