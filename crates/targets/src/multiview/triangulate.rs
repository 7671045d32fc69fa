//! The multiview count's driver: associate, refine the poses, associate again, add the single views.

use super::associate::{Shell, associate, merge_apart, shells_of};
use super::config::MultiViewConfig;
use super::frames::Frame;
use super::poses::refine_poses;
use super::single_view::{SingleView, single_view_candidates};
use super::ties::Tie;
use crate::geometry::V3;
use types::CameraModel;

/// Joins the frames' detections into shells (see the module's method): associates with a tolerance
/// that covers the navigation's relative error, refines the frames' positions on the tracks, and
/// associates again with the fine tolerance.
pub fn triangulate(
    frames: &[Frame],
    camera: &CameraModel,
    ties: &[Tie],
    cfg: &MultiViewConfig,
) -> Vec<Shell> {
    triangulate_with_centres(frames, camera, ties, cfg).0
}

/// [`triangulate`], with the frames' refined camera centres.
pub fn triangulate_with_centres(
    frames: &[Frame],
    camera: &CameraModel,
    ties: &[Tie],
    cfg: &MultiViewConfig,
) -> (Vec<Shell>, Vec<V3>) {
    let (shells, refined) = triangulate_with_poses(frames, camera, ties, cfg);
    let centres = refined.iter().map(|f| f.pose.camera_centre(camera)).collect();
    (shells, centres)
}

/// [`triangulate`], with the frames at their refined poses (rays turned with them).
pub fn triangulate_with_poses(
    frames: &[Frame],
    camera: &CameraModel,
    ties: &[Tie],
    cfg: &MultiViewConfig,
) -> (Vec<Shell>, Vec<Frame>) {
    let (shells, cur, _) = triangulate_all(frames, camera, ties, cfg);
    (shells, cur)
}

/// The single-view candidates of [`triangulate`] (kept or not), for the study of the rule.
pub fn single_views(
    frames: &[Frame],
    camera: &CameraModel,
    ties: &[Tie],
    cfg: &MultiViewConfig,
) -> Vec<SingleView> {
    triangulate_all(frames, camera, ties, cfg).2
}

fn triangulate_all(
    frames: &[Frame],
    camera: &CameraModel,
    ties: &[Tie],
    cfg: &MultiViewConfig,
) -> (Vec<Shell>, Vec<Frame>, Vec<SingleView>) {
    let mut cur: Vec<Frame> = frames.to_vec();
    let rounds = cfg.refine_rounds;
    for round in 0..=rounds {
        let tol = if round == 0 {
            cfg.coarse_tolerance_m
        } else {
            cfg.ray_tolerance_m
        };
        let centres: Vec<V3> = cur.iter().map(|f| f.pose.camera_centre(camera)).collect();
        let tracks = associate(&cur, &centres, tol, cfg);
        if round == rounds {
            let mut shells = shells_of(&cur, &centres, &tracks, cfg);
            let singles = single_view_candidates(frames, &cur, camera, ties, &tracks, &shells, cfg);
            let mut add: Vec<Shell> = singles
                .iter()
                .filter(|c| c.accepted(cfg))
                .map(|c| c.shell)
                .collect();
            add.sort_by(|a, b| b.strength.total_cmp(&a.strength));
            merge_apart(&mut shells, add);
            return (shells, cur, singles);
        }
        let mut all: Vec<Tie> = ties.to_vec();
        all.extend(
            tracks
                .iter()
                .filter(|t| t.len() >= 2)
                .map(|t| t.iter().map(|&(i, k)| (i, frames[i].detections[k].ray)).collect()),
        );
        cur = refine_poses(frames, camera, &all, cfg);
    }
    (Vec::new(), cur, Vec::new())
}

#[cfg(test)]
mod tests {
    use super::super::evaluate::views_of;
    use super::super::frames::FrameDetection;
    use super::*;
    use crate::geometry::{FramePose, axpy, norm, sub};

    #[test]
    fn two_views_of_points_at_several_heights_meet_at_them() {
        let cam = CameraModel::ictineu_downward();
        let poses = [0.0, 0.15, 0.3].map(|n| FramePose::level(n * 5.0, [n, 0.0, 24.3], 0.05));
        // Shells on the sediment and on a boulder top, 0.2 m below the camera.
        let truth = [[0.1, 0.02, 25.0], [0.16, -0.05, 24.75], [0.2, 0.04, 24.75]];
        let frames: Vec<Frame> = poses
            .iter()
            .map(|pose| Frame {
                pose: *pose,
                detections: truth
                    .iter()
                    .filter_map(|&p| {
                        let (xn, yn) = pose.project(&cam, p)?;
                        let range = norm(sub(p, pose.camera_centre(&cam)));
                        Some(FrameDetection {
                            pixel: [0.0, 0.0],
                            ray: pose.ray(xn, yn),
                            angular_length: 0.02 / range,
                            axis_rad: 0.0,
                            aspect: 1.0,
                            strength: 1.0,
                        })
                    })
                    .collect(),
            })
            .collect();
        let cfg = MultiViewConfig {
            attitude_sigma_rad: std::env::var("ATT").map_or(0.01, |v| v.parse().unwrap()),
            ..Default::default()
        };
        let shells = triangulate(&frames, &cam, &[], &cfg);
        assert_eq!(shells.len(), truth.len(), "{shells:?}");
        for t in truth {
            assert!(
                shells
                    .iter()
                    .any(|s| norm(sub(s.position, t)) < 1e-6 && s.views == 3),
                "{t:?}: {shells:?}"
            );
        }
    }

    /// A detection of the shell at `p` as `pose` sees it, `None` outside the image.
    fn seen(
        cam: &CameraModel,
        pose: &FramePose,
        p: V3,
        length: f64,
        strength: f64,
    ) -> Option<FrameDetection> {
        let (xn, yn) = pose.project(cam, p)?;
        let (u, v) = cam.project_normalised(xn, yn);
        if !(u > 5.0 && v > 5.0 && u < cam.width as f64 - 6.0 && v < cam.height as f64 - 6.0) {
            return None;
        }
        let range = norm(sub(p, pose.camera_centre(cam)));
        Some(FrameDetection {
            pixel: [u, v],
            ray: pose.ray(xn, yn),
            angular_length: length / range,
            axis_rad: 0.0,
            aspect: 1.0,
            strength,
        })
    }

    #[test]
    fn a_shell_one_frame_saw_is_kept_and_a_detection_its_neighbours_contradict_is_not() {
        // A lane flown north over flat sediment 0.45 m below the cameras, a frame every 5 cm; a colony of
        // shells every frame sees (they place the bottom). Shell A lies on the southern border of the
        // second frame (14 px from it, where the detector finds few shells) and well inside the first,
        // which alone detects it. Detection B of the first frame is texture: the frames after it see its
        // place well inside their images and detect nothing there. C is like A but weak.
        let cam = CameraModel::ictineu_downward();
        let poses: Vec<FramePose> = (0..5)
            .map(|k| FramePose::level(k as f64, [0.05 * k as f64, 0.0, 24.5], 0.0))
            .collect();
        let cz = poses[0].camera_centre(&cam)[2];
        let bottom = cz + 0.45;
        let on_bottom = |pose: &FramePose, u: f64, v: f64| {
            let (xn, yn) = cam.unproject_normalised(u, v);
            let (c, d) = (pose.camera_centre(&cam), pose.ray(xn, yn));
            axpy(c, (bottom - c[2]) / d[2], d)
        };
        let a = on_bottom(&poses[1], 430.0, 575.0 - 14.0);
        let b = [0.08, -0.0775, bottom];
        let c = on_bottom(&poses[1], 250.0, 575.0 - 14.0);
        // Shells of several lengths, scattered (a regular grid's rays meet in ghosts).
        let frac = |x: f64| x - x.floor();
        let colony: Vec<(V3, f64)> = (0..8)
            .flat_map(|i| (0..4).map(move |j| (i, j)))
            .map(|(i, j)| {
                let h = frac(0.618_034 * (4 * i + j) as f64);
                let k = frac(0.414_214 * (4 * i + j) as f64);
                (
                    [
                        -0.1 + 0.04 * i as f64 + 0.012 * (h - 0.5),
                        -0.11 + 0.065 * j as f64 + 0.02 * (k - 0.5),
                        bottom,
                    ],
                    0.012 + 0.016 * k,
                )
            })
            .collect();
        let frames: Vec<Frame> = poses
            .iter()
            .enumerate()
            .map(|(k, pose)| {
                let mut detections: Vec<FrameDetection> = colony
                    .iter()
                    .filter_map(|&(p, l)| seen(&cam, pose, p, l, 0.5))
                    .collect();
                if k == 0 {
                    detections.push(seen(&cam, pose, a, 0.02, 0.4).unwrap());
                    detections.push(seen(&cam, pose, b, 0.015, 0.4).unwrap());
                    detections.push(seen(&cam, pose, c, 0.02, 0.1).unwrap());
                }
                Frame {
                    pose: *pose,
                    detections,
                }
            })
            .collect();
        // The scene is as described: A and C whole in the first two frames only, B in all.
        for (p, n) in [(a, 2), (b, 5), (c, 2)] {
            assert_eq!(views_of(&frames, &cam, p, 10.0, 0.75), n, "{p:?}");
        }
        let near =
            |shells: &[Shell], p: V3, r: f64| shells.iter().find(|s| norm(sub(s.position, p)) < r).copied();
        let cfg = MultiViewConfig::default();
        let shells = triangulate(&frames, &cam, &[], &cfg);
        let got = near(&shells, a, 0.002).unwrap_or_else(|| panic!("A not kept: {shells:?}"));
        assert_eq!(got.views, 1);
        assert!((got.length_m - 0.02).abs() < 1e-3, "{got:?}");
        assert!(near(&shells, b, 0.01).is_none(), "B kept: {shells:?}");
        assert!(near(&shells, c, 0.01).is_none(), "C kept: {shells:?}");
        // The colony whole, and nothing else.
        assert_eq!(shells.len(), colony.len() + 1, "{shells:?}");
        // Without the rule, A is lost.
        let off = MultiViewConfig {
            single_view_min_strength: f64::INFINITY,
            ..MultiViewConfig::default()
        };
        assert!(near(&triangulate(&frames, &cam, &[], &off), a, 0.01).is_none());
    }

    #[test]
    fn two_lone_detections_of_one_shell_are_joined_though_their_lengths_disagree() {
        // One shell, two frames; the detector's lengths differ by 1.8 (one view at its border). Nothing
        // else in either frame is a candidate for either detection.
        let cam = CameraModel::ictineu_downward();
        let poses = [0.0, 0.1].map(|n| FramePose::level(n * 10.0, [n, 0.0, 24.5], 0.0));
        let p = [0.05, 0.1, 25.0];
        let frames: Vec<Frame> = poses
            .iter()
            .zip([0.02, 0.036])
            .map(|(pose, l)| Frame {
                pose: *pose,
                detections: vec![seen(&cam, pose, p, l, 0.4).unwrap()],
            })
            .collect();
        let shells = triangulate(&frames, &cam, &[], &MultiViewConfig::default());
        assert!(
            shells.len() == 1 && shells[0].views == 2 && norm(sub(shells[0].position, p)) < 1e-6,
            "{shells:?}"
        );
        let strict = MultiViewConfig {
            unique_length_ratio: MultiViewConfig::default().max_length_ratio,
            ..MultiViewConfig::default()
        };
        assert!(
            triangulate(&frames, &cam, &[], &strict)
                .iter()
                .all(|s| s.views < 2)
        );
    }
}
