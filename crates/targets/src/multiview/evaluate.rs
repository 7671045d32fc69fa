//! Triangulated shells against the simulator's truth.

use super::associate::Shell;
use super::frames::Frame;
use crate::dive_files::TruthViews;
use crate::geometry::{V3, norm, sub};
use serde::{Deserialize, Serialize};
use types::CameraModel;

impl TruthViews {
    /// How many of `frames` (matched by time, to a millisecond) saw true shell `target` whole from no
    /// farther than `max_range_m`.
    pub fn count(&self, target: usize, frames: &[Frame], max_range_m: f64) -> usize {
        self.whole.get(target).map_or(0, |views| {
            views
                .iter()
                .filter(|(t, r)| *r <= max_range_m && frames.iter().any(|f| (f.pose.time - t).abs() < 1e-3))
                .count()
        })
    }
}

/// How many frames see the {W} point `p` whole (inside the image by `margin_px` at least) from no
/// farther than `max_range_m`.
pub fn views_of(frames: &[Frame], camera: &CameraModel, p: V3, margin_px: f64, max_range_m: f64) -> usize {
    frames
        .iter()
        .filter(|f| {
            norm(sub(p, f.pose.camera_centre(camera))) <= max_range_m
                && f.pose.project(camera, p).is_some_and(|(xn, yn)| {
                    let (u, v) = camera.project_normalised(xn, yn);
                    u >= margin_px
                        && v >= margin_px
                        && u <= camera.width as f64 - 1.0 - margin_px
                        && v <= camera.height as f64 - 1.0 - margin_px
                })
        })
        .count()
}

/// Shells against truth: one translation for the whole dive (the navigation's absolute error), found
/// by [`crate::score::consensus_offset`] on the strongest shells; the true shells counted are those
/// that at least `min_views` frames saw whole from within `max_range_m` (by the simulator's
/// [`TruthViews`] when the dive has them, which know what the relief hides; else through the frames'
/// poses after the translation, as if nothing hid anything): the
/// water's visibility (40–80 cm at Mequinenza) is why the survey flies 0.45 m over the bottom, and a
/// shell farther away than the detection's range bands ([`RANGE_BANDS`](super::frames::RANGE_BANDS)) is a few pixels of veil. The
/// shells scored are those in the same coverage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MultiViewEvaluation {
    /// Precision and recall.
    pub score: crate::score::Score,
    /// Added to the shells to bring them onto truth, [north, east] m.
    pub offset_m: [f64; 2],
    /// True shells seen by enough frames.
    pub truth_in_coverage: usize,
    /// RMS horizontal error of the matched shells, m.
    pub matched_rms_m: Option<f64>,
}

/// Scores `shells` against `truth` (see [`MultiViewEvaluation`]).
#[allow(clippy::too_many_arguments)]
pub fn evaluate_shells(
    shells: &[Shell],
    truth: &[V3],
    frames: &[Frame],
    camera: &CameraModel,
    match_radius_m: f64,
    search_radius_m: f64,
    min_views: usize,
    max_range_m: f64,
    truth_views: Option<&TruthViews>,
) -> MultiViewEvaluation {
    let mut order: Vec<usize> = (0..shells.len()).collect();
    order.sort_by(|&a, &b| shells[b].strength.total_cmp(&shells[a].strength).then(a.cmp(&b)));
    let strongest: Vec<[f64; 2]> = order
        .iter()
        .take(200)
        .map(|&i| [shells[i].position[0], shells[i].position[1]])
        .collect();
    let t2: Vec<[f64; 2]> = truth.iter().map(|t| [t[0], t[1]]).collect();
    let o = crate::score::consensus_offset(&strongest, &t2, search_radius_m, match_radius_m)
        .filter(|&(_, n)| n >= 3)
        .map_or([0.0, 0.0], |(o, _)| o);
    let f = 0.5 * (camera.fx + camera.fy);
    // Which true shells are in the coverage, and which shells.
    let truth_in: Vec<bool> = truth
        .iter()
        .enumerate()
        .map(|(k, t)| match truth_views {
            Some(tv) => tv.count(k, frames, max_range_m) >= min_views,
            None => {
                let p = [t[0] - o[0], t[1] - o[1], t[2]];
                // The shell's half-length (the longest) at its range, about 0.45 m.
                views_of(frames, camera, p, 0.015 * f / 0.45, max_range_m) >= min_views
            }
        })
        .collect();
    let shell_in: Vec<bool> = shells
        .iter()
        .map(|s| views_of(frames, camera, s.position, 0.015 * f / 0.45, max_range_m) >= min_views)
        .collect();
    // Every shell is matched to every true shell (one to one); then a match counts when its true shell
    // is in the coverage, and is left out otherwise (a shell found where the truth says two frames did
    // not see it whole, not a false one); a shell matched to no true shell counts against the precision
    // when it is in the coverage itself (as the mosaic's count scores only its detections inside the
    // mosaic's coverage: a shell at the edge of the frames, seen whole by one frame and in part by
    // another, is neither counted against the truth nor for it). A shell's own coverage is drawn through
    // the frames' estimated poses from its estimated place, the truth's from what the simulator knows;
    // so a shell that found its true shell is judged by the latter.
    let aligned: Vec<[f64; 2]> = shells
        .iter()
        .map(|s| [s.position[0] + o[0], s.position[1] + o[1]])
        .collect();
    let t2: Vec<[f64; 2]> = truth.iter().map(|t| [t[0], t[1]]).collect();
    let pairs: Vec<(usize, usize, f64)> = crate::score::match_pairs(&aligned, &t2, match_radius_m);
    let mut matched = vec![false; shells.len()];
    for p in &pairs {
        matched[p.0] = true;
    }
    let counted: Vec<&(usize, usize, f64)> = pairs.iter().filter(|p| truth_in[p.1]).collect();
    let tp = counted.len();
    let fp = (0..shells.len()).filter(|&k| shell_in[k] && !matched[k]).count();
    let n_in = truth_in.iter().filter(|x| **x).count();
    let ratio = |a: usize, b: usize| {
        if a + b == 0 {
            1.0
        } else {
            a as f64 / (a + b) as f64
        }
    };
    let rms = (!counted.is_empty())
        .then(|| (counted.iter().map(|p| p.2 * p.2).sum::<f64>() / counted.len() as f64).sqrt());
    MultiViewEvaluation {
        score: crate::score::Score {
            true_positives: tp,
            false_positives: fp,
            false_negatives: n_in - tp,
            precision: ratio(tp, fp),
            recall: ratio(tp, n_in - tp),
        },
        offset_m: o,
        truth_in_coverage: n_in,
        matched_rms_m: rms,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dive_files::read_truth_views;
    use crate::geometry::{FramePose, axpy};

    #[test]
    fn a_shell_that_found_its_true_shell_is_judged_by_the_truths_coverage() {
        // Two frames 5 cm apart. T0: in the coverage (the simulator says both frames saw it whole), its
        // shell placed 7 mm off, where the frames' poses put it less than a half-shell from the second
        // frame's border: found. T1: one frame saw it whole; its shell is neither for nor against. S2: a
        // shell in the coverage with no true shell: false. S3: outside the coverage, no true shell: left
        // out.
        let cam = CameraModel::ictineu_downward();
        let poses = [0.0, 0.05].map(|n| FramePose::level(n * 10.0, [n, 0.0, 24.5], 0.0));
        let frames: Vec<Frame> = poses
            .iter()
            .map(|pose| Frame {
                pose: *pose,
                detections: Vec::new(),
            })
            .collect();
        let at = |pose: &FramePose, u: f64, v: f64| {
            let (xn, yn) = cam.unproject_normalised(u, v);
            let (c, d) = (pose.camera_centre(&cam), pose.ray(xn, yn));
            axpy(c, 0.45 / d[2], d)
        };
        let t0 = at(&poses[1], 600.0, 575.0 - 25.0);
        let s0 = at(&poses[1], 600.0, 575.0 - 15.0);
        let t1 = at(&poses[0], 200.0, 30.0);
        let s2 = at(&poses[0], 380.0, 300.0);
        let s3 = at(&poses[0], 380.0, 5.0);
        let margin = 0.015 * 0.5 * (cam.fx + cam.fy) / 0.45;
        assert_eq!(views_of(&frames, &cam, s0, margin, 0.75), 1);
        assert_eq!(views_of(&frames, &cam, s2, margin, 0.75), 2);
        let shell = |p: V3| Shell {
            position: p,
            length_m: 0.02,
            views: 2,
            residual_m: 0.0,
            strength: 1.0,
        };
        let shells = [
            shell(s0),
            shell([t1[0] + 0.003, t1[1], t1[2]]),
            shell(s2),
            shell(s3),
        ];
        let tv = TruthViews {
            whole: vec![vec![(0.0, 0.45), (0.5, 0.45)], vec![(0.0, 0.45)]],
        };
        let ev = evaluate_shells(&shells, &[t0, t1], &frames, &cam, 0.015, 0.1, 2, 0.75, Some(&tv));
        let sc = ev.score;
        assert_eq!(ev.truth_in_coverage, 1, "{ev:?}");
        assert_eq!(
            (sc.true_positives, sc.false_positives, sc.false_negatives),
            (1, 1, 0),
            "{ev:?}"
        );
    }

    #[test]
    fn a_true_shell_counts_only_in_the_frames_that_saw_it_whole() {
        let dir = std::env::temp_dir().join(format!("inspecsub-truth-views-{}", std::process::id()));
        let folder = dive_io::DiveFolder::new(&dir);
        std::fs::create_dir_all(folder.truth_dir()).unwrap();
        let path = folder.truth_target_views_csv();
        std::fs::write(
            &path,
            "image,time,target,col,row,range_m,visible_fraction\n\
             images/000001.png,0.000,0,100.00,100.00,0.4500,1.000\n\
             images/000002.png,0.500,0,300.00,100.00,0.4600,1.000\n\
             images/000003.png,1.000,0,500.00,100.00,0.9000,1.000\n\
             images/000002.png,0.500,1,20.00,100.00,0.4500,0.556\n\
             images/000003.png,1.000,1,220.00,100.00,0.4500,1.000\n",
        )
        .unwrap();
        let frames: Vec<Frame> = [0.0, 0.5, 1.0]
            .iter()
            .map(|&t| Frame {
                pose: FramePose::level(t, [0.0, 0.0, 24.5], 0.0),
                detections: Vec::new(),
            })
            .collect();
        let tv = read_truth_views(&dir, 2).unwrap().unwrap();
        // Shell 0: whole in three frames, one of them farther than the range asked for.
        assert_eq!(tv.count(0, &frames, 0.75), 2);
        assert_eq!(tv.count(0, &frames, 1.0), 3);
        // Shell 1: partly hidden (or outside the image) in one frame, whole in the other.
        assert_eq!(tv.count(1, &frames, 0.75), 1);
        // Only the frames given count.
        assert_eq!(tv.count(0, &frames[..1], 0.75), 1);
        // A row naming a shell that `truth/targets.csv` does not have is an error naming its line.
        let e = read_truth_views(&dir, 1).unwrap_err().to_string();
        assert!(e.contains("target_views.csv") && e.contains("line 5"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(read_truth_views(&dir, 1).unwrap().is_none());
    }
}
