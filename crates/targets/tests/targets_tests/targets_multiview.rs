//! Shells counted in a flown dive's frames and triangulated, against the simulator's truth.
//!
//! Needs a finished dive folder (e.g. from `inspecsub demo --out DIR`, which runs the same count itself
//! and writes `targets-multiview-score.json`); the frames' detection takes about 0.45 s of CPU a frame
//! (`cargo run --release -p inspecsub-studies -- frame-detect DIR`). Run with
//! `TARGETS_MV_DIVE=DIR cargo test --release -p inspecsub-targets --test targets_tests targets_multiview:: -- --ignored --nocapture`.
//! Knobs for the study: `TARGETS_MV_CACHE=FILE` keeps the detections, `TARGETS_MV_TRUTH_POSES=1` puts the
//! frames at the simulator's poses (`TARGETS_MV_LEVEL=1`: taken level), `TARGETS_MV_DIAG=1` scores the
//! per-frame detections against the projected truth and lists the misses and false shells,
//! `TARGETS_MV_DUMP=FILE` (with `TARGETS_MV_DIAG=1`) writes each frame's projected true shells and
//! detections as a JSON line, `TARGETS_MV_MIN_STRENGTH=S` drops the detections weaker than S
//! (`TARGETS_MV_EDGE=R,S2`: weaker than S2 beyond the normalised image radius R),
//! `TARGETS_MV_MIN_CONTRAST=C` and `TARGETS_MV_SPO=N` set the detector (default: the demo's),
//! `TARGETS_MV_NAV_POSES=1` keeps the navigation's poses instead of the mosaic's adjusted cameras,
//! `TARGETS_MV_NO_VIEWS=1` takes the coverage through the frames' poses instead of
//! `truth/target_views.csv`,
//! `TARGETS_MV_POSE_DIAG=1` the refined poses' error, `TARGETS_MV_RUN_DIVE=1` times `run_dive`,
//! `TARGETS_MV_SINGLES=FILE` writes every single-view candidate (kept or not, its other views, the true
//! shell it is of) and `TARGETS_MV_PAIRS=FILE` every pair of detections whose rays meet within the
//! coarse tolerance (the true shells they are of, lengths, axes, borders) as JSON lines, `MV_*` the
//! configuration.

use inspecsub_targets::TargetConfig;
use inspecsub_targets::multiview::{
    Frame, MultiViewConfig, RANGE_BANDS, TruthViews, dive_frames, evaluate_shells, read_truth_3d,
    read_truth_track, read_truth_views, registration_ties, triangulate_with_poses, with_adjusted_cameras,
};
use types::CameraModel;

#[test]
#[ignore = "needs a dive folder in TARGETS_MV_DIVE"]
fn triangulated_shells_of_a_flown_dive_match_truth() {
    let dive = std::path::PathBuf::from(std::env::var("TARGETS_MV_DIVE").expect("TARGETS_MV_DIVE=DIR"));
    let t0 = std::time::Instant::now();
    if std::env::var("TARGETS_MV_RUN_DIVE").is_ok() {
        let c0 = process_cpu_s();
        let tcfg = TargetConfig {
            // The demo's choice (`crates/cli/src/demo.rs`).
            scales_per_octave: std::env::var("TARGETS_MV_SPO").map_or(2, |v| v.parse().unwrap()),
            ..TargetConfig::default()
        };
        let o = inspecsub_targets::multiview::run_dive(&dive, &tcfg, &MultiViewConfig::default()).unwrap();
        println!(
            "run_dive: {} frames, {} ties, {} shells, {:.1} s wall, {:.1} s process CPU; {:?}",
            o.frames,
            o.ties,
            o.shells.len(),
            t0.elapsed().as_secs_f64(),
            process_cpu_s() - c0,
            o.evaluation
        );
        return;
    }
    // `TARGETS_MV_CACHE=FILE` keeps the frames' detections between runs (tuning the association).
    let cache = std::env::var("TARGETS_MV_CACHE").ok();
    let (camera, frames) = match cache.as_ref().and_then(|c| std::fs::read_to_string(c).ok()) {
        Some(text) => serde_json::from_str(&text).unwrap(),
        None => {
            let bands: Vec<[f64; 2]> = std::env::var("TARGETS_MV_BANDS").map_or(RANGE_BANDS.to_vec(), |v| {
                let x: Vec<f64> = v.split(',').map(|s| s.parse().unwrap()).collect();
                x.chunks(2).map(|c| [c[0], c[1]]).collect()
            });
            let every = std::env::var("TARGETS_MV_EVERY").map_or(1, |v| v.parse().unwrap());
            // The demo's detector (`crates/cli/src/demo.rs`: two scales per octave); `TARGETS_MV_SPO=N`.
            let tcfg = TargetConfig {
                scales_per_octave: std::env::var("TARGETS_MV_SPO").map_or(2, |v| v.parse().unwrap()),
                min_contrast: std::env::var("TARGETS_MV_MIN_CONTRAST").map_or(0.16, |v| v.parse().unwrap()),
                ..TargetConfig::default()
            };
            let got = dive_frames(&dive, &tcfg, &bands, every).unwrap();
            if let Some(c) = &cache {
                std::fs::write(c, serde_json::to_string(&got).unwrap()).unwrap();
            }
            got
        }
    };
    let report: mosaic::output::MosaicReport = dive_io::DiveFolder::new(&dive).read_mosaic_json().unwrap();
    // As `run_dive` does: the frames at the mosaic's bundle-adjusted cameras (`TARGETS_MV_NAV_POSES=1`:
    // at the navigation's).
    let mut frames = if std::env::var("TARGETS_MV_NAV_POSES").is_ok() {
        frames
    } else {
        with_adjusted_cameras(&report, frames, &camera)
    };
    // `TARGETS_MV_MIN_STRENGTH=S`: detections (of a cache, say) weaker than S dropped.
    if let Ok(v) = std::env::var("TARGETS_MV_MIN_STRENGTH") {
        let m: f64 = v.parse().unwrap();
        // `TARGETS_MV_EDGE=R,S`: floor S instead beyond the normalised image radius R.
        let edge: Option<(f64, f64)> = std::env::var("TARGETS_MV_EDGE").ok().map(|e| {
            let x: Vec<f64> = e.split(',').map(|s| s.parse().unwrap()).collect();
            (x[0], x[1])
        });
        for f in &mut frames {
            f.detections.retain(|d| {
                let (xn, yn) = camera.unproject_normalised(d.pixel[0], d.pixel[1]);
                match edge {
                    Some((r, s)) if xn.hypot(yn) >= r => d.strength >= s,
                    _ => d.strength >= m,
                }
            });
        }
    }
    let nd: usize = frames.iter().map(|f| f.detections.len()).sum();
    println!(
        "{} frames, {nd} detections, {:.1} s",
        frames.len(),
        t0.elapsed().as_secs_f64()
    );
    // `TARGETS_MV_TRUTH_POSES=1`: the frames at the simulator's true poses (yaw and position, level), to
    // separate the method's own error from the navigation's.
    if std::env::var("TARGETS_MV_TRUTH_POSES").is_ok() {
        let truth = read_truth_track(&dive).unwrap().expect("the dive has truth");
        let level = std::env::var("TARGETS_MV_LEVEL").is_ok();
        for f in &mut frames {
            let mut pose = truth.at(f.pose.time).unwrap();
            if level {
                pose.pitch = 0.0;
                pose.roll = 0.0;
            }
            for d in &mut f.detections {
                let (xn, yn) = camera.unproject_normalised(d.pixel[0], d.pixel[1]);
                d.ray = pose.ray(xn, yn);
            }
            f.pose = pose;
        }
    }
    if std::env::var("TARGETS_MV_DIAG").is_ok() {
        diagnose(&dive, &camera, &frames);
    }
    let env = |k: &str, d: f64| std::env::var(k).map_or(d, |v| v.parse().unwrap());
    let d = MultiViewConfig::default();
    let cfg = MultiViewConfig {
        ray_sigma_m: env("MV_RAY_SIGMA", d.ray_sigma_m),
        nav_step_sigma_m: env("MV_NAV_STEP", d.nav_step_sigma_m),
        ray_tolerance_m: env("MV_TOL", d.ray_tolerance_m),
        coarse_tolerance_m: env("MV_COARSE", d.coarse_tolerance_m),
        tie_sigma_floor_m: env("MV_FLOOR", d.tie_sigma_floor_m),
        min_views: env("MV_MIN_VIEWS", d.min_views as f64) as usize,
        max_length_ratio: env("MV_LEN_RATIO", d.max_length_ratio),
        max_axis_diff_rad: env("MV_AXIS", d.max_axis_diff_rad),
        unique_length_ratio: env("MV_UNIQUE_RATIO", d.unique_length_ratio),
        single_view_min_strength: env("MV_SINGLE_STRENGTH", d.single_view_min_strength),
        single_view_border_px: env("MV_SINGLE_BORDER", d.single_view_border_px),
        max_gap_s: env("MV_GAP", d.max_gap_s),
        attitude_sigma_rad: env("MV_ATT", d.attitude_sigma_rad),
        refine_rounds: env("MV_ROUNDS", d.refine_rounds as f64) as usize,
        length_m: [env("MV_MIN_LEN", d.length_m[0]), env("MV_MAX_LEN", d.length_m[1])],
        ..d
    };
    let ties = if std::env::var("TARGETS_MV_NO_TIES").is_ok() {
        Vec::new()
    } else {
        registration_ties(
            &report,
            &frames,
            &camera,
            env(
                "MV_MIN_INLIERS",
                inspecsub_targets::multiview::TIE_MIN_INLIERS as f64,
            ) as usize,
            std::env::var("MV_CROSS").is_ok(),
        )
    };
    println!("{} registration ties", ties.len());
    let (shells, refined) = triangulate_with_poses(&frames, &camera, &ties, &cfg);
    let centres: Vec<[f64; 3]> = refined.iter().map(|f| f.pose.camera_centre(&camera)).collect();
    if std::env::var("TARGETS_MV_POSE_DIAG").is_ok() {
        let truth = read_truth_track(&dive).unwrap().expect("truth");
        // Where the optical axis meets a level bottom 0.45 m below the camera.
        let foot = |p: &inspecsub_targets::multiview::FramePose| {
            let c = p.camera_centre(&camera);
            let d = p.ray(0.0, 0.0);
            let s = 0.45 / d[2];
            [c[0] + s * d[0], c[1] + s * d[1], c[2] + s * d[2]]
        };
        let err: Vec<[f64; 3]> = refined
            .iter()
            .map(|f| {
                let (a, b) = (foot(&f.pose), foot(&truth.at(f.pose.time).unwrap()));
                [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
            })
            .collect();
        let navd: Vec<[f64; 3]> = frames
            .iter()
            .map(|f| {
                let (a, b) = (foot(&f.pose), foot(&truth.at(f.pose.time).unwrap()));
                [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
            })
            .collect();
        let stats = |e: &[[f64; 3]]| -> [f64; 3] {
            std::array::from_fn(|k| {
                let m = e.iter().map(|x| x[k]).sum::<f64>() / e.len() as f64;
                (e.iter().map(|x| (x[k] - m).powi(2)).sum::<f64>() / e.len() as f64).sqrt()
            })
        };
        println!(
            "footprint centre error std (N, E, D) mm: nav {:?}, refined {:?}",
            stats(&navd).map(|v| (v * 1e3).round()),
            stats(&err).map(|v| (v * 1e3).round())
        );
        let mut tie_n = vec![0usize; frames.len()];
        let mut tie_far = vec![0.0f64; frames.len()];
        for t in &ties {
            for &(i, _) in t {
                tie_n[i] += 1;
                for &(j, _) in t {
                    tie_far[i] = tie_far[i].max((frames[j].pose.time - frames[i].pose.time).abs());
                }
            }
        }
        let tt = read_truth_track(&dive).unwrap().unwrap();
        for (k, (f, e)) in frames.iter().zip(&err).enumerate() {
            let step: usize = std::env::var("MV_DIAG_STEP").map_or(6, |v| v.parse().unwrap());
            if k % step != 0 {
                continue;
            }
            let p = tt.at(f.pose.time).unwrap();
            println!(
                "  t {:6.1}: ties {:3} (farthest {:5.1} s) truth ({:.2},{:.2},{:.2}) yaw {:5.1} pitch {:4.1} roll {:4.1}",
                f.pose.time,
                tie_n[k],
                tie_far[k],
                p.position[0],
                p.position[1],
                p.position[2],
                p.yaw.to_degrees(),
                p.pitch.to_degrees(),
                p.roll.to_degrees()
            );
            let _ = e;
        }
        for (f, e) in frames
            .iter()
            .zip(&err)
            .step_by(std::env::var("MV_DIAG_STEP").map_or(6, |v| v.parse().unwrap()))
        {
            println!(
                "  t {:6.1}: refined − truth {:+6.1} {:+6.1} {:+6.1} mm",
                f.pose.time,
                e[0] * 1e3,
                e[1] * 1e3,
                e[2] * 1e3
            );
        }
    }
    println!("{} shells, {:.1} s", shells.len(), t0.elapsed().as_secs_f64());
    let truth = read_truth_3d(&dive).unwrap().expect("the dive has truth");
    let max_range = env("MV_EVAL_RANGE", RANGE_BANDS[0][1]);
    // `TARGETS_MV_NO_VIEWS=1`: the coverage through the frames' poses, blind to what the relief hides.
    let views = if std::env::var("TARGETS_MV_NO_VIEWS").is_ok() {
        None
    } else {
        read_truth_views(&dive, truth.len()).unwrap()
    };
    println!("truth views: {}", views.is_some());
    let ev = evaluate_shells(
        &shells,
        &truth,
        &frames,
        &camera,
        0.015,
        1.0,
        2,
        max_range,
        views.as_ref(),
    );
    println!("{ev:?}");
    if let Ok(path) = std::env::var("TARGETS_MV_PAIRS") {
        pair_dump(&path, &dive, &camera, &refined, &truth, &cfg);
    }
    if let Ok(path) = std::env::var("TARGETS_MV_SINGLES") {
        single_dump(
            &path,
            &dive,
            &camera,
            &frames,
            &refined,
            &ties,
            &cfg,
            &shells,
            &truth,
            &ev,
            max_range,
            views.as_ref(),
        );
    }
    if std::env::var("TARGETS_MV_DIAG").is_ok() {
        diagnose_shells(&shells, &truth, &frames, &camera, &ev, max_range, views.as_ref());
    }
    // Issue 7's 0.9 / 0.8 is asserted by `crates/cli/tests/demo_mussels.rs`; this one guards the gain on
    // any dive: at least the mosaic count's precision and recall on the same dive (its
    // `targets-score.json`).
    assert!(
        ev.truth_in_coverage >= 30,
        "too few true shells seen twice: {}",
        ev.truth_in_coverage
    );
    let mosaic: Option<serde_json::Value> =
        std::fs::read_to_string(dive_io::DiveFolder::new(&dive).targets_score_json())
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok());
    let of = |k: &str| mosaic.as_ref().and_then(|m| m["score"][k].as_f64());
    if let (Some(p), Some(r)) = (of("precision"), of("recall")) {
        println!("mosaic count: precision {p:.3}, recall {r:.3}");
        assert!(
            ev.score.precision >= p && ev.score.recall >= r,
            "multiview precision {:.3}, recall {:.3} below the mosaic's {p:.3}, {r:.3}",
            ev.score.precision,
            ev.score.recall
        );
    }
    if let Ok(out) = std::env::var("TARGETS_MV_CSV") {
        let mut s = String::from("x,y,z,length_m,views,residual_m,strength\n");
        for k in &shells {
            s.push_str(&format!(
                "{:.4},{:.4},{:.4},{:.4},{},{:.4},{:.3}\n",
                k.position[0], k.position[1], k.position[2], k.length_m, k.views, k.residual_m, k.strength
            ));
        }
        std::fs::write(&out, s).unwrap();
        let mut c = String::from("time,x,y,z\n");
        for (f, p) in frames.iter().zip(&centres) {
            c.push_str(&format!(
                "{:.3},{:.5},{:.5},{:.5}\n",
                f.pose.time, p[0], p[1], p[2]
            ));
        }
        std::fs::write(format!("{out}.centres"), c).unwrap();
    }
}

/// Per-frame detections against the true shells projected into each frame at the frames' poses: the
/// detector's own precision and recall, how far the matched rays pass from the true shells, and how many
/// true shells are detected in two frames or more.
fn diagnose(dive: &std::path::Path, camera: &CameraModel, frames: &[Frame]) {
    let truth = read_truth_3d(dive).unwrap().expect("truth");
    let f = 0.5 * (camera.fx + camera.fy);
    let (mut tp, mut fp, mut fnn) = (0usize, 0usize, 0usize);
    let mut miss: Vec<f64> = Vec::new();
    let mut seen = vec![0usize; truth.len()];
    let truth_d: Vec<f64> = inspecsub_targets::dive_files::read_truth_targets(dive)
        .unwrap()
        .unwrap()
        .iter()
        .map(|t| t[2])
        .collect();
    let mut miss_by: std::collections::BTreeMap<(&str, usize), [usize; 2]> = Default::default();
    let mut visible = vec![0usize; truth.len()];
    // `TARGETS_MV_DUMP=FILE`: per frame, the projected true shells and the detections (one JSON line a
    // frame), to look at the misses in the images.
    let mut dump = String::new();
    for fr in frames {
        let c = fr.pose.camera_centre(camera);
        let mut used = vec![false; fr.detections.len()];
        if std::env::var("TARGETS_MV_DUMP").is_ok() {
            let proj: Vec<serde_json::Value> = truth
                .iter()
                .enumerate()
                .filter_map(|(ti, t)| {
                    let (xn, yn) = fr.pose.project(camera, *t)?;
                    let (u, v) = camera.project_normalised(xn, yn);
                    let range =
                        ((t[0] - c[0]).powi(2) + (t[1] - c[1]).powi(2) + (t[2] - c[2]).powi(2)).sqrt();
                    (u > -20.0
                        && v > -20.0
                        && u < camera.width as f64 + 20.0
                        && v < camera.height as f64 + 20.0)
                        .then(|| serde_json::json!([ti, u, v, range, truth_d[ti]]))
                })
                .collect();
            let dets: Vec<serde_json::Value> = fr
                .detections
                .iter()
                .map(|d| {
                    serde_json::json!([
                        d.pixel[0],
                        d.pixel[1],
                        d.angular_length,
                        d.axis_rad,
                        d.aspect,
                        d.strength
                    ])
                })
                .collect();
            dump.push_str(&serde_json::json!({"time": fr.pose.time, "truth": proj, "det": dets}).to_string());
            dump.push('\n');
        }
        for (ti, t) in truth.iter().enumerate() {
            let Some((xn, yn)) = fr.pose.project(camera, *t) else {
                continue;
            };
            let (u, v) = camera.project_normalised(xn, yn);
            let range = ((t[0] - c[0]).powi(2) + (t[1] - c[1]).powi(2) + (t[2] - c[2]).powi(2)).sqrt();
            let m = 0.015 * f / range;
            if !(u >= m
                && v >= m
                && u <= camera.width as f64 - 1.0 - m
                && v <= camera.height as f64 - 1.0 - m)
            {
                continue;
            }
            visible[ti] += 1;
            // Nearest detection within a shell's half-length in pixels.
            let best = fr
                .detections
                .iter()
                .enumerate()
                .filter(|(k, _)| !used[*k])
                .map(|(k, d)| (k, (d.pixel[0] - u).hypot(d.pixel[1] - v)))
                .filter(|(_, dist)| *dist < 0.5 * m)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            match best {
                Some((k, _)) => {
                    used[k] = true;
                    tp += 1;
                    seen[ti] += 1;
                    let d = fr.detections[k].ray;
                    let w = [t[0] - c[0], t[1] - c[1], t[2] - c[2]];
                    let s = w[0] * d[0] + w[1] * d[1] + w[2] * d[2];
                    let p = [w[0] - s * d[0], w[1] - s * d[1], w[2] - s * d[2]];
                    miss.push((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt());
                }
                None => {
                    fnn += 1;
                    let rb = ((range / 0.05) as usize).min(20);
                    let e = miss_by.entry(("range_cm/5", rb)).or_insert([0, 0]);
                    e[1] += 1;
                    let r = (xn * xn + yn * yn).sqrt();
                    miss_by
                        .entry(("radius_x10", (r * 10.0) as usize))
                        .or_insert([0, 0])[1] += 1;
                    miss_by
                        .entry(("diam_mm/3", (truth_d[ti] * 1e3 / 3.0) as usize))
                        .or_insert([0, 0])[1] += 1;
                }
            }
            if best.is_some() {
                let rb = ((range / 0.05) as usize).min(20);
                miss_by.entry(("range_cm/5", rb)).or_insert([0, 0])[0] += 1;
                let r = (xn * xn + yn * yn).sqrt();
                miss_by
                    .entry(("radius_x10", (r * 10.0) as usize))
                    .or_insert([0, 0])[0] += 1;
                miss_by
                    .entry(("diam_mm/3", (truth_d[ti] * 1e3 / 3.0) as usize))
                    .or_insert([0, 0])[0] += 1;
            }
        }
        fp += used.iter().filter(|u| !**u).count();
    }
    if let Ok(path) = std::env::var("TARGETS_MV_DUMP") {
        std::fs::write(path, dump).unwrap();
    }
    miss.sort_by(f64::total_cmp);
    let q = |x: f64| {
        miss.get(((miss.len() as f64 - 1.0) * x) as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    println!(
        "per frame: precision {:.3} recall {:.3} ({tp} tp, {fp} fp, {fnn} fn); ray miss mm p50 {:.2} p90 {:.2} p99 {:.2}",
        tp as f64 / (tp + fp).max(1) as f64,
        tp as f64 / (tp + fnn).max(1) as f64,
        q(0.5) * 1e3,
        q(0.9) * 1e3,
        q(0.99) * 1e3
    );
    let vis2 = visible.iter().filter(|v| **v >= 2).count();
    let seen2 = seen
        .iter()
        .zip(&visible)
        .filter(|(s, v)| **v >= 2 && **s >= 2)
        .count();
    println!("true shells visible in ≥2 frames: {vis2}; detected in ≥2 of them: {seen2}");
    let mut hist = std::collections::BTreeMap::new();
    for (s, v) in seen.iter().zip(&visible) {
        if *v >= 2 {
            *hist.entry((*v, *s)).or_insert(0) += 1;
        }
    }
    println!("(visible, detected) → count: {hist:?}");
    for (ti, t) in truth.iter().enumerate() {
        if visible[ti] >= 2 && seen[ti] < 2 {
            println!(
                "UNDETECTED truth ({:.3},{:.3},{:.3}) length {:.1} mm: visible in {}, detected in {}",
                t[0],
                t[1],
                t[2],
                truth_d[ti] * 1e3,
                visible[ti],
                seen[ti]
            );
        }
    }
    println!("[found, missed] by bucket: {miss_by:?}");
}

/// The misses and the false shells, one line each: the true shells not matched (how many frames saw
/// and detected them, the nearest shell), the shells not matched (nearest true shell, views, residual).
fn diagnose_shells(
    shells: &[inspecsub_targets::multiview::Shell],
    truth: &[[f64; 3]],
    frames: &[Frame],
    camera: &CameraModel,
    ev: &inspecsub_targets::multiview::MultiViewEvaluation,
    max_range: f64,
    views: Option<&TruthViews>,
) {
    let o = ev.offset_m;
    let f = 0.5 * (camera.fx + camera.fy);
    let seen = |i: usize| {
        let t = truth[i];
        views.map_or_else(
            || {
                inspecsub_targets::multiview::views_of(
                    frames,
                    camera,
                    [t[0] - o[0], t[1] - o[1], t[2]],
                    0.015 * f / 0.45,
                    max_range,
                )
            },
            |v| v.count(i, frames, max_range),
        )
    };
    let tin: Vec<usize> = (0..truth.len()).filter(|&i| seen(i) >= 2).collect();
    let t2: Vec<[f64; 2]> = tin.iter().map(|&i| [truth[i][0], truth[i][1]]).collect();
    let shells: Vec<_> = shells
        .iter()
        .filter(|s| {
            inspecsub_targets::multiview::views_of(frames, camera, s.position, 0.015 * f / 0.45, max_range)
                >= 2
        })
        .copied()
        .collect();
    let al: Vec<[f64; 2]> = shells
        .iter()
        .map(|s| [s.position[0] + o[0], s.position[1] + o[1]])
        .collect();
    let pairs = inspecsub_targets::score::match_pairs(&al, &t2, 0.015);
    let (mut md, mut mt) = (vec![false; al.len()], vec![false; t2.len()]);
    for p in &pairs {
        md[p.0] = true;
        mt[p.1] = true;
    }
    // The sediment's depth near a point: the deepest true shell within 0.3 m (shells lie on the bottom).
    let bottom = |p: [f64; 3]| {
        truth
            .iter()
            .filter(|t| (t[0] - p[0]).hypot(t[1] - p[1]) < 0.3)
            .map(|t| t[2])
            .fold(p[2], f64::max)
    };
    for (j, &i) in tin.iter().enumerate() {
        if mt[j] {
            continue;
        }
        let t = truth[i];
        let near = al
            .iter()
            .enumerate()
            .map(|(k, a)| (k, (a[0] - t[0]).hypot(a[1] - t[1])))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let views = seen(i);
        println!(
            "FN truth ({:.3},{:.3},{:.3}) above bottom {:.2} m, views {views}; nearest shell {:?}",
            t[0],
            t[1],
            t[2],
            bottom(t) - t[2],
            near.map(|(k, d)| (
                k,
                (d * 1e3).round(),
                md[k],
                shells[k].views,
                (shells[k].position[2] - t[2]) * 1e3
            ))
        );
    }
    for (k, s) in shells.iter().enumerate() {
        if md[k] {
            continue;
        }
        let a = al[k];
        let near = truth
            .iter()
            .map(|t| ((a[0] - t[0]).hypot(a[1] - t[1]), t[2]))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        println!(
            "FP shell ({:.3},{:.3},{:.3}) views {} residual {:.1} mm length {:.1} mm strength {:.2}; nearest truth {:?}",
            a[0],
            a[1],
            s.position[2],
            s.views,
            s.residual_m * 1e3,
            s.length_m * 1e3,
            s.strength,
            near.map(|(d, z)| ((d * 1e3).round(), ((s.position[2] - z) * 1e3).round()))
        );
    }
}

/// CPU time of the whole process, s.
fn process_cpu_s() -> f64 {
    // SAFETY: an all-zero rusage is a valid value for the call to overwrite.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `ru` is a valid rusage for the call to write.
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

/// `TARGETS_MV_SINGLES=FILE`: every single-view candidate as a JSON line, against truth.
#[allow(clippy::too_many_arguments)]
fn single_dump(
    path: &str,
    dive: &std::path::Path,
    camera: &CameraModel,
    frames: &[Frame],
    refined: &[Frame],
    ties: &[inspecsub_targets::multiview::Tie],
    cfg: &MultiViewConfig,
    shells: &[inspecsub_targets::multiview::Shell],
    truth: &[[f64; 3]],
    ev: &inspecsub_targets::multiview::MultiViewEvaluation,
    max_range: f64,
    views: Option<&TruthViews>,
) {
    let tt = read_truth_track(dive).unwrap().expect("truth");
    let o = ev.offset_m;
    let f = 0.5 * (camera.fx + camera.fy);
    let mut out = String::new();
    for c in inspecsub_targets::multiview::single_views(frames, camera, ties, cfg) {
        let fr = &frames[c.frame];
        let d = &fr.detections[c.detection];
        let pose = tt.at(fr.pose.time).unwrap();
        let cc = pose.camera_centre(camera);
        // The true shell this detection is of, if any (as the per-frame diagnosis matches).
        let mut best: Option<(usize, f64)> = None;
        for (ti, t) in truth.iter().enumerate() {
            let Some((xn, yn)) = pose.project(camera, *t) else {
                continue;
            };
            let (u, v) = camera.project_normalised(xn, yn);
            let range = ((t[0] - cc[0]).powi(2) + (t[1] - cc[1]).powi(2) + (t[2] - cc[2]).powi(2)).sqrt();
            let m = 0.015 * f / range;
            let dist = (d.pixel[0] - u).hypot(d.pixel[1] - v);
            if dist < 0.5 * m && best.is_none_or(|b| dist < b.1) {
                best = Some((ti, dist));
            }
        }
        let info = best.map(|(ti, _)| {
            let t = truth[ti];
            let cov = views.map_or(0, |v| v.count(ti, frames, max_range));
            let have = shells.iter().any(|s| (s.position[0] + o[0] - t[0]).hypot(s.position[1] + o[1] - t[1]) < 0.015);
            let err = (c.shell.position[0] + o[0] - t[0]).hypot(c.shell.position[1] + o[1] - t[1]);
            serde_json::json!({"truth": ti, "cov": cov, "have": have, "err_mm": err * 1e3, "dz_mm": (c.shell.position[2]-t[2])*1e3})
        });
        let in_cov = inspecsub_targets::multiview::views_of(
            frames,
            camera,
            c.shell.position,
            0.015 * f / 0.45,
            max_range,
        );
        let others: Vec<_> = c
            .others
            .iter()
            .map(|v| {
                // The nearest detection's ray against this one's, at the refined poses.
                let pair = v.nearest.map(|k| {
                    let (a, b) = (&refined[c.frame], &refined[v.frame]);
                    let (da, db) = (&a.detections[c.detection], &b.detections[k]);
                    let (ca, cb) = (a.pose.camera_centre(camera), b.pose.camera_centre(camera));
                    let w: Vec<f64> = (0..3).map(|i| ca[i] - cb[i]).collect();
                    let dd = |x: &[f64; 3], y: &[f64]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
                    let bb = dd(&da.ray, &db.ray);
                    let den = 1.0 - bb * bb;
                    let (d1, e1) = (dd(&da.ray, &w), dd(&db.ray, &w));
                    let s = (bb * e1 - d1) / den;
                    let t = (e1 - bb * d1) / den;
                    let p1: Vec<f64> = (0..3).map(|i| ca[i] + s * da.ray[i]).collect();
                    let p2: Vec<f64> = (0..3).map(|i| cb[i] + t * db.ray[i]).collect();
                    let dist = (0..3).map(|i| (p1[i] - p2[i]).powi(2)).sum::<f64>().sqrt();
                    let (la, lb) = (da.angular_length * s, db.angular_length * t);
                    let dyaw = b.pose.yaw - a.pose.yaw;
                    let mut ad = (da.axis_rad - db.axis_rad + dyaw).rem_euclid(std::f64::consts::PI);
                    if ad > std::f64::consts::FRAC_PI_2 {
                        ad = std::f64::consts::PI - ad;
                    }
                    serde_json::json!({"k": k, "dist_mm": dist * 1e3, "s": s, "t": t, "ratio": la.max(lb) / la.min(lb), "axis": ad, "asp": db.aspect, "str": db.strength})
                });
                serde_json::json!([v.frame, v.border_px, v.range_m, v.nearest_px, v.half_length_px, pair, v.nearest_ray_m * 1e3])
            })
            .collect();
        let (xn, yn) = camera.unproject_normalised(d.pixel[0], d.pixel[1]);
        let w = camera.width as f64;
        let h = camera.height as f64;
        let border = d.pixel[0]
            .min(d.pixel[1])
            .min(w - 1.0 - d.pixel[0])
            .min(h - 1.0 - d.pixel[1]);
        out.push_str(
            &serde_json::json!({
                "frame": c.frame, "det": c.detection, "strength": d.strength, "aspect": d.aspect,
                "radius": xn.hypot(yn), "border": border, "support": c.support, "length_mm": c.shell.length_m * 1e3,
                "pos": c.shell.position, "views_cov": in_cov, "accepted": c.accepted(cfg), "truth": info, "others": others
            })
            .to_string(),
        );
        out.push('\n');
    }
    std::fs::write(path, out).unwrap();
}

/// `TARGETS_MV_PAIRS=FILE`: every pair of detections whose rays meet within the fine tolerance, labelled
/// by truth (the true shell each detection is of, by its frame's true pose).
fn pair_dump(
    path: &str,
    dive: &std::path::Path,
    camera: &CameraModel,
    refined: &[Frame],
    truth: &[[f64; 3]],
    cfg: &MultiViewConfig,
) {
    let tt = read_truth_track(dive).unwrap().expect("truth");
    let f = 0.5 * (camera.fx + camera.fy);
    let label: Vec<Vec<Option<usize>>> = refined
        .iter()
        .map(|fr| {
            let pose = tt.at(fr.pose.time).unwrap();
            let cc = pose.camera_centre(camera);
            fr.detections
                .iter()
                .map(|d| {
                    let mut best: Option<(usize, f64)> = None;
                    for (ti, t) in truth.iter().enumerate() {
                        let Some((xn, yn)) = pose.project(camera, *t) else {
                            continue;
                        };
                        let (u, v) = camera.project_normalised(xn, yn);
                        let range =
                            ((t[0] - cc[0]).powi(2) + (t[1] - cc[1]).powi(2) + (t[2] - cc[2]).powi(2)).sqrt();
                        let dist = (d.pixel[0] - u).hypot(d.pixel[1] - v);
                        if dist < 0.5 * 0.015 * f / range && best.is_none_or(|b| dist < b.1) {
                            best = Some((ti, dist));
                        }
                    }
                    best.map(|b| b.0)
                })
                .collect()
        })
        .collect();
    let (w, h) = (camera.width as f64, camera.height as f64);
    let border = |p: [f64; 2]| p[0].min(p[1]).min(w - 1.0 - p[0]).min(h - 1.0 - p[1]);
    let dd = |x: &[f64; 3], y: &[f64; 3]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
    let mut out = String::new();
    for i in 0..refined.len() {
        for j in i + 1..refined.len() {
            let (a, b) = (&refined[i], &refined[j]);
            if (b.pose.time - a.pose.time).abs() > cfg.max_gap_s {
                continue;
            }
            let (ca, cb) = (a.pose.camera_centre(camera), b.pose.camera_centre(camera));
            for (ka, da) in a.detections.iter().enumerate() {
                for (kb, db) in b.detections.iter().enumerate() {
                    let w3 = [ca[0] - cb[0], ca[1] - cb[1], ca[2] - cb[2]];
                    let bb = dd(&da.ray, &db.ray);
                    let den = 1.0 - bb * bb;
                    if den < 1e-9 {
                        continue;
                    }
                    let (d1, e1) = (dd(&da.ray, &w3), dd(&db.ray, &w3));
                    let s = (bb * e1 - d1) / den;
                    let t = (e1 - bb * d1) / den;
                    let dist = (0..3)
                        .map(|k| (ca[k] + s * da.ray[k] - cb[k] - t * db.ray[k]).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    if dist > cfg.coarse_tolerance_m
                        || s < cfg.range_m[0]
                        || t < cfg.range_m[0]
                        || s > cfg.range_m[1]
                        || t > cfg.range_m[1]
                    {
                        continue;
                    }
                    let (la, lb) = (da.angular_length * s, db.angular_length * t);
                    let dyaw = b.pose.yaw - a.pose.yaw;
                    let mut ad = (da.axis_rad - db.axis_rad + dyaw).rem_euclid(std::f64::consts::PI);
                    if ad > std::f64::consts::FRAC_PI_2 {
                        ad = std::f64::consts::PI - ad;
                    }
                    let (ta, tb) = (label[i][ka], label[j][kb]);
                    out.push_str(&serde_json::json!({
                        "i": i, "j": j, "a": ka, "b": kb, "ta": ta, "tb": tb, "same": ta.is_some() && ta == tb,
                        "dist_mm": dist * 1e3, "s": s, "t": t, "la": la * 1e3, "lb": lb * 1e3, "axis": ad,
                        "aspa": da.aspect, "aspb": db.aspect, "stra": da.strength, "strb": db.strength,
                        "bda": border(da.pixel), "bdb": border(db.pixel)
                    }).to_string());
                    out.push('\n');
                }
            }
        }
    }
    std::fs::write(path, out).unwrap();
}
