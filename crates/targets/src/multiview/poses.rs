//! Pose refinement of the frames on the ties (a small linear bundle adjustment).

use super::config::MultiViewConfig;
use super::frames::{Frame, FrameDetection};
use super::ties::Tie;
use crate::geometry::{FramePose, V3, axpy, dot, meet, mul, norm, ray_distance, sub};
use types::CameraModel;

fn skew(v: V3) -> nalgebra::Matrix3<f64> {
    nalgebra::Matrix3::new(0.0, -v[2], v[1], v[2], 0.0, -v[0], -v[1], v[0], 0.0)
}

/// Rotation by the rotation vector `w` (Rodrigues).
fn rotation_vector(w: V3) -> [[f64; 3]; 3] {
    let th = norm(w);
    if th < 1e-15 {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let k = [w[0] / th, w[1] / th, w[2] / th];
    let (s, c) = th.sin_cos();
    let kx = skew(k);
    let r = nalgebra::Matrix3::identity() + kx * s + kx * kx * (1.0 - c);
    std::array::from_fn(|i| std::array::from_fn(|j| r[(i, j)]))
}

/// A frame's pose corrected by a shift of the vehicle's origin `dc` and a small rotation `dw` (rotation
/// vector in {W}); its detections' rays turned with it.
fn corrected(frame: &Frame, dc: V3, dw: V3) -> Frame {
    let r0 = frame.pose.rot();
    let q = rotation_vector(dw);
    let r: [[f64; 3]; 3] =
        std::array::from_fn(|i| std::array::from_fn(|j| dot(q[i], [r0[0][j], r0[1][j], r0[2][j]])));
    // ZYX Euler angles of R = Rz(ψ) Ry(θ) Rx(φ).
    let pitch = (-r[2][0]).clamp(-1.0, 1.0).asin();
    let roll = r[2][1].atan2(r[2][2]);
    let yaw = r[1][0].atan2(r[0][0]);
    let pose = FramePose {
        time: frame.pose.time,
        position: axpy(frame.pose.position, 1.0, dc),
        yaw,
        pitch,
        roll,
    };
    let detections = frame
        .detections
        .iter()
        .map(|d| FrameDetection {
            ray: mul(&q, d.ray),
            ..*d
        })
        .collect();
    Frame { pose, detections }
}

/// The frames started at the mosaic's bundle-adjusted cameras where `mosaic.json` has them (3D poses
/// with roll and pitch, tied by the features over the boulders too, so closer to the truth than the
/// smoothed navigation, which gives neither roll nor pitch), the navigation's elsewhere.
pub fn with_adjusted_cameras(
    report: &mosaic::output::MosaicReport,
    frames: Vec<Frame>,
    camera: &CameraModel,
) -> Vec<Frame> {
    let Some(reg) = &report.registration else {
        return frames;
    };
    let mut by_time: Vec<(f64, mosaic::PlacedCamera)> = reg
        .placements
        .iter()
        .filter_map(|p| p.camera.map(|c| (p.time, c)))
        .collect();
    by_time.sort_by(|a, b| a.0.total_cmp(&b.0));
    frames
        .into_iter()
        .map(|f| {
            let k = by_time.partition_point(|(t, _)| *t < f.pose.time - 1e-6);
            let Some((_, c)) = by_time.get(k).filter(|(t, _)| (t - f.pose.time).abs() < 1e-6) else {
                return f;
            };
            at_camera(&f, c, camera)
        })
        .collect()
}

/// `frame` moved to the camera `c` (its rays turned with it): the vehicle's pose is the camera's less
/// its mounting ([`types::geometry::camera_to_vehicle`], [`CameraModel::offset_m`]).
fn at_camera(frame: &Frame, c: &mosaic::PlacedCamera, camera: &CameraModel) -> Frame {
    let r_wv = nalgebra::Matrix3::from_row_slice(&c.r_wc) * types::geometry::camera_to_vehicle().transpose();
    let lever = r_wv * nalgebra::Vector3::from(camera.offset_m);
    let position = sub(c.centre, [lever.x, lever.y, lever.z]);
    // The rotation taking the frame's present attitude to the adjusted one, as a vector in {W}.
    let r0 = frame.pose.rot();
    let m = r_wv * nalgebra::Matrix3::from_fn(|i, j| r0[j][i]);
    let w = nalgebra::Rotation3::from_matrix(&m).scaled_axis();
    corrected(frame, sub(position, frame.pose.position), [w.x, w.y, w.z])
}

/// The frames' poses that best explain the ties (every ray through its tie's point), tied to the
/// navigation: consecutive position corrections differ by the navigation's relative error,
/// [`MultiViewConfig::nav_step_sigma_m`] per √s, each stays within
/// [`MultiViewConfig::nav_abs_sigma_m`] of the navigation, and each frame's roll and pitch (which the
/// navigation does not give: a degree of pitch moves the bottom 0.45 m below by 8 mm) within
/// [`MultiViewConfig::attitude_sigma_rad`] of its pose's. The heading's error (hundredths of a degree:
/// a tenth of a millimetre at the bottom) is not estimated. Linearised about the frames' poses, so the
/// problem is linear: a rotation `ω` moves the ray at range `s` by `ω × (o + s·d)` (`o` the camera's
/// lever arm); each tie's point is eliminated (Schur complement) and the frames' corrections solved at
/// once; ties whose rays miss their point by more than 3σ are dropped and the solve repeated.
/// `ties` hold rays at the frames' given poses.
pub fn refine_poses(
    frames: &[Frame],
    camera: &CameraModel,
    ties: &[Tie],
    cfg: &MultiViewConfig,
) -> Vec<Frame> {
    let n = frames.len();
    // Unknowns per frame: the origin's shift (3) and, with attitude, the rotation about north and east.
    let na = if cfg.attitude_sigma_rad > 0.0 { 2 } else { 0 };
    let nu = 3 + na;
    let nav: Vec<V3> = frames.iter().map(|f| f.pose.camera_centre(camera)).collect();
    let lever: Vec<V3> = frames
        .iter()
        .map(|f| mul(&f.pose.rot(), camera.offset_m))
        .collect();
    // Each tie's point from the given poses, for the rays' ranges in the linearisation.
    let jac: Vec<Vec<nalgebra::SMatrix<f64, 3, 5>>> = ties
        .iter()
        .map(|tie| {
            let rays: Vec<(V3, V3)> = tie.iter().map(|&(i, d)| (nav[i], d)).collect();
            let p = meet(&rays);
            tie.iter()
                .map(|&(i, d)| {
                    let s = p.map_or(0.45, |p| ray_distance(p, nav[i], d).1);
                    let arm = axpy(lever[i], s, d);
                    let mut j = nalgebra::SMatrix::<f64, 3, 5>::zeros();
                    j.fixed_view_mut::<3, 3>(0, 0)
                        .copy_from(&nalgebra::Matrix3::identity());
                    // ω × arm = −[arm]× ω, ω = (ωN, ωE, 0).
                    let m = -skew(arm);
                    j.fixed_view_mut::<3, 2>(0, 3)
                        .copy_from(&m.fixed_view::<3, 2>(0, 0));
                    j
                })
                .collect()
        })
        .collect();
    let mut x = nalgebra::DVector::<f64>::zeros(nu * n);
    let mut active: Vec<bool> = vec![true; ties.len()];
    let m_of = |d: V3| -> nalgebra::Matrix3<f64> {
        nalgebra::Matrix3::from_fn(|r, c| f64::from(u8::from(r == c)) - d[r] * d[c])
    };
    let shift_of = |x: &nalgebra::DVector<f64>, i: usize, j: &nalgebra::SMatrix<f64, 3, 5>| -> V3 {
        let mut u = nalgebra::SVector::<f64, 5>::zeros();
        for k in 0..nu {
            u[k] = x[nu * i + k];
        }
        let v = j * u;
        [v[0], v[1], v[2]]
    };
    for _ in 0..4 {
        let mut h = nalgebra::DMatrix::<f64>::zeros(nu * n, nu * n);
        let mut g = nalgebra::DVector::<f64>::zeros(nu * n);
        let w = 1.0 / cfg.ray_sigma_m.powi(2);
        for ((tie, jt), _) in ties.iter().zip(&jac).zip(&active).filter(|(_, a)| **a) {
            let ms: Vec<nalgebra::Matrix3<f64>> = tie.iter().map(|(_, d)| m_of(*d) * w).collect();
            let a: nalgebra::Matrix3<f64> = ms.iter().sum();
            let Some(ai) = a.try_inverse() else { continue };
            let cs: Vec<nalgebra::Vector3<f64>> = tie
                .iter()
                .map(|(i, _)| nalgebra::Vector3::from(nav[*i]))
                .collect();
            // Q = diag(W M_k) − (W M_k) A⁻¹ (W M_l); normal equations Q (C + J δ) = 0.
            for (k, (ik, _)) in tie.iter().enumerate() {
                let jk = jt[k].columns(0, nu);
                for (l, (il, _)) in tie.iter().enumerate() {
                    let mut q = -(ms[k] * ai * ms[l]);
                    if k == l {
                        q += ms[k];
                    }
                    let jl = jt[l].columns(0, nu);
                    let hb = jk.transpose() * q * jl;
                    let gb = jk.transpose() * (q * cs[l]);
                    for r in 0..nu {
                        for c in 0..nu {
                            h[(nu * ik + r, nu * il + c)] += hb[(r, c)];
                        }
                        g[nu * ik + r] -= gb[r];
                    }
                }
            }
        }
        let w_abs = 1.0 / cfg.nav_abs_sigma_m.powi(2);
        let w_att = if na > 0 {
            1.0 / cfg.attitude_sigma_rad.powi(2)
        } else {
            0.0
        };
        for i in 0..n {
            for r in 0..3 {
                h[(nu * i + r, nu * i + r)] += w_abs;
            }
            for r in 3..nu {
                h[(nu * i + r, nu * i + r)] += w_att;
            }
            if i + 1 < n {
                let dt = (frames[i + 1].pose.time - frames[i].pose.time).abs().max(0.05);
                let w = 1.0 / (cfg.nav_step_sigma_m.powi(2) * dt);
                for r in 0..3 {
                    let (a, b) = (nu * i + r, nu * (i + 1) + r);
                    h[(a, a)] += w;
                    h[(b, b)] += w;
                    h[(a, b)] -= w;
                    h[(b, a)] -= w;
                }
            }
        }
        let Some(ch) = h.cholesky() else { break };
        x = ch.solve(&g);
        // Drop the ties the solution does not explain.
        let mut dropped = 0;
        for ((tie, jt), act) in ties.iter().zip(&jac).zip(active.iter_mut()) {
            if !*act {
                continue;
            }
            // A ray turned by ω is, near its tie's point, the ray moved by J δ.
            let rays: Vec<(V3, V3)> = tie
                .iter()
                .zip(jt)
                .map(|(&(i, d), j)| (axpy(nav[i], 1.0, shift_of(&x, i, j)), d))
                .collect();
            let bad = meet(&rays).is_none_or(|p| {
                rays.iter()
                    .any(|&(c, d)| ray_distance(p, c, d).0 > 3.0 * cfg.ray_sigma_m.max(cfg.tie_sigma_floor_m))
            });
            if bad {
                *act = false;
                dropped += 1;
            }
        }
        if dropped == 0 {
            break;
        }
    }
    frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let dc = [x[nu * i], x[nu * i + 1], x[nu * i + 2]];
            let dw = if na > 0 {
                [x[nu * i + 3], x[nu * i + 4], 0.0]
            } else {
                [0.0; 3]
            };
            corrected(f, dc, dw)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_moved_to_an_adjusted_camera_takes_its_pose_and_turns_its_rays() {
        let cam = CameraModel::ictineu_downward();
        let nav = FramePose::level(3.0, [1.0, 2.0, 20.0], 0.7);
        let truth = FramePose {
            time: 3.0,
            position: [1.02, 1.99, 20.01],
            yaw: 0.71,
            pitch: 0.015,
            roll: -0.01,
        };
        // A shell seen by the true camera; its ray as the detector drew it at the navigation's pose.
        let p = [1.1, 2.05, 20.6];
        let (xn, yn) = truth.project(&cam, p).unwrap();
        let frame = Frame {
            pose: nav,
            detections: vec![FrameDetection {
                pixel: [0.0, 0.0],
                ray: nav.ray(xn, yn),
                angular_length: 0.03,
                axis_rad: 0.0,
                aspect: 1.0,
                strength: 1.0,
            }],
        };
        let c = mosaic::pose::CameraPose::from_vehicle(
            &cam,
            truth.position[0],
            truth.position[1],
            truth.position[2],
            truth.roll,
            truth.pitch,
            truth.yaw,
        );
        let placed = mosaic::PlacedCamera {
            centre: c.centre,
            r_wc: std::array::from_fn(|k| c.r_wc[(k / 3, k % 3)]),
        };
        let moved = at_camera(&frame, &placed, &cam);
        let q = moved.pose;
        assert!(norm(sub(q.position, truth.position)) < 1e-9, "{q:?}");
        for (a, b) in [(q.yaw, truth.yaw), (q.pitch, truth.pitch), (q.roll, truth.roll)] {
            assert!((a - b).abs() < 1e-9, "{q:?}");
        }
        // The turned ray passes through the shell from the true camera centre.
        let (d, s) = ray_distance(p, q.camera_centre(&cam), moved.detections[0].ray);
        assert!(d < 1e-9 && s > 0.0, "{d} {s}");
    }

    #[test]
    fn ties_across_lanes_take_out_the_navigations_drift_between_them() {
        // Two lanes 0.3 m apart flown north then south; the navigation is right on the first and 3 cm
        // north, 2 cm east off on the second. Points of the bottom (flat, 0.45 m below the cameras) seen
        // by frames of both lanes tie them.
        let cam = CameraModel::ictineu_downward();
        let mut frames = Vec::new();
        let mut truth_centres = Vec::new();
        for k in 0..12 {
            let (lane, n) = if k < 6 {
                (0.0, k as f64 * 0.15)
            } else {
                (0.3, (11 - k) as f64 * 0.15)
            };
            // The turn between the lanes takes half a minute, over which the navigation drifts.
            let true_pose = FramePose::level(
                if k < 6 { k as f64 } else { k as f64 + 30.0 },
                [n, lane, 24.3],
                0.0,
            );
            truth_centres.push(true_pose.camera_centre(&cam));
            let off = if k < 6 { [0.0, 0.0] } else { [0.03, 0.02] };
            let nav_pose = FramePose {
                position: [n + off[0], lane + off[1], 24.3],
                ..true_pose
            };
            frames.push((
                true_pose,
                Frame {
                    pose: nav_pose,
                    detections: vec![],
                },
            ));
        }
        let mut ties = Vec::new();
        for gn in 0..16 {
            for ge in 0..8 {
                let p = [-0.1 + gn as f64 * 0.06, -0.1 + ge as f64 * 0.07, 25.0];
                let tie: Tie = frames
                    .iter()
                    .enumerate()
                    .filter_map(|(i, (t, _))| {
                        let (xn, yn) = t.project(&cam, p)?;
                        let (u, v) = cam.project_normalised(xn, yn);
                        (u > 0.0 && v > 0.0 && u < 767.0 && v < 575.0).then(|| (i, t.ray(xn, yn)))
                    })
                    .collect();
                if tie.len() >= 2 {
                    ties.push(tie);
                }
            }
        }
        let frames: Vec<Frame> = frames.into_iter().map(|(_, f)| f).collect();
        let nav: Vec<V3> = frames.iter().map(|f| f.pose.camera_centre(&cam)).collect();
        let refined: Vec<V3> = refine_poses(&frames, &cam, &ties, &MultiViewConfig::default())
            .iter()
            .map(|f| f.pose.camera_centre(&cam))
            .collect();
        // The lanes agree again: the same offset for every frame (the absolute one stays free, pulled
        // to the navigation's mean).
        let err: Vec<V3> = refined
            .iter()
            .zip(&truth_centres)
            .map(|(r, t)| sub(*r, *t))
            .collect();
        let before = nav.iter().zip(&truth_centres).map(|(r, t)| sub(*r, *t));
        let spread = |e: &mut dyn Iterator<Item = V3>| {
            let v: Vec<V3> = e.collect();
            let m: V3 = std::array::from_fn(|c| v.iter().map(|x| x[c]).sum::<f64>() / v.len() as f64);
            v.iter().map(|x| norm(sub(*x, m))).fold(0.0, f64::max)
        };
        let (s0, s1) = (spread(&mut before.into_iter()), spread(&mut err.iter().copied()));
        assert!(
            s0 > 0.015 && s1 < 0.002,
            "spread before {s0}, after {s1}: {err:?}"
        );
    }

    #[test]
    fn the_frames_pitch_and_roll_are_estimated_from_the_ties() {
        // One lane flown north, level navigation but a vehicle that pitches and rolls by up to a degree
        // (the simulator's survey: 0.4° RMS, 1.6° at most); the navigation's positions are right. Points
        // of a bottom with relief (sediment 0.45 m and boulder tops 0.25 m below the cameras) tie them.
        let cam = CameraModel::ictineu_downward();
        let mut frames = Vec::new();
        let mut truth = Vec::new();
        for k in 0..10 {
            let t = k as f64;
            let pitch = 0.015 * (1.3 * t).sin();
            let roll = 0.008 * (0.7 * t + 1.0).cos();
            let true_pose = FramePose {
                pitch,
                roll,
                ..FramePose::level(t, [0.12 * t, 0.0, 24.3], 0.02)
            };
            truth.push(true_pose);
            frames.push(Frame {
                pose: FramePose::level(t, true_pose.position, true_pose.yaw),
                detections: vec![],
            });
        }
        let mut points = Vec::new();
        for gn in 0..24 {
            for ge in 0..7 {
                let depth = if (gn + ge) % 3 == 0 { 24.8 } else { 25.0 };
                points.push([-0.15 + gn as f64 * 0.06, -0.2 + ge as f64 * 0.065, depth + 0.25]);
            }
        }
        let mut ties = Vec::new();
        for &p in &points {
            let tie: Tie = truth
                .iter()
                .enumerate()
                .filter_map(|(i, t)| {
                    let (xn, yn) = t.project(&cam, p)?;
                    let (u, v) = cam.project_normalised(xn, yn);
                    if !(u > 0.0 && v > 0.0 && u < 767.0 && v < 575.0) {
                        return None;
                    }
                    // The ray as the level navigation sees the same pixel.
                    Some((i, frames[i].pose.ray(xn, yn)))
                })
                .collect();
            if tie.len() >= 2 {
                ties.push(tie);
            }
        }
        // Where each frame's optical axis meets the sediment, against the truth.
        // Where rays through a few pixels meet the sediment and a boulder top, against the truth.
        let foot_err = |poses: &[FramePose]| -> f64 {
            let mut e = Vec::new();
            for (p, t) in poses.iter().zip(&truth) {
                for depth in [25.05, 25.25] {
                    for (xn, yn) in [(0.0, 0.0), (0.3, -0.2), (-0.3, 0.2)] {
                        let foot = |q: &FramePose| {
                            let (c, d) = (q.camera_centre(&cam), q.ray(xn, yn));
                            axpy(c, (depth - c[2]) / d[2], d)
                        };
                        e.push(norm(sub(foot(p), foot(t))));
                    }
                }
            }
            (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt()
        };
        let nav: Vec<FramePose> = frames.iter().map(|f| f.pose).collect();
        let level_cfg = MultiViewConfig {
            attitude_sigma_rad: 0.0,
            ..MultiViewConfig::default()
        };
        let refined = |cfg: &MultiViewConfig| -> Vec<FramePose> {
            refine_poses(&frames, &cam, &ties, cfg)
                .iter()
                .map(|f| f.pose)
                .collect()
        };
        let (e_nav, e_level, e_att) = (
            foot_err(&nav),
            foot_err(&refined(&level_cfg)),
            foot_err(&refined(&MultiViewConfig::default())),
        );
        assert!(
            e_nav > 0.004 && e_att < 0.3 * e_nav && e_att < e_level,
            "ground error RMS: navigation {e_nav}, refined level {e_level}, refined with attitude {e_att}"
        );
    }
}
