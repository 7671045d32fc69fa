//! Which true shells each picture saw: `truth/target_views.csv`.
//!
//! A count of mussels in the frames is scored on the shells the frames could show. Inside a frame's
//! field of view is not enough on a rocky bottom: a shell on the sediment at the foot of a boulder is
//! hidden behind it from a camera over the boulder's top, and a shell on the far slope of a boulder from
//! a camera beside it. The simulator knows the relief, so it says, per picture and shell, how much of
//! the shell's outline the camera saw: each of a few points of the outline inside the image and not
//! behind the relief, by the same exact ray–relief intersection the renderer uses.

use std::path::Path;

use dive_io::DiveFolder;
use dive_io::folder::TargetViewRow;
use nalgebra::Vector3;
use rayon::prelude::*;
use types::CameraModel;

use crate::camera::{VehiclePose, project};
use crate::world::{OrthoView, Seabed, WorldError};

/// Width of a shell over its length, as the renderer draws it.
const SHELL_ASPECT: f64 = 0.55;

/// Points of a shell's outline tested, as (along, across) fractions of its half length and half width:
/// the centre, the two ends, the two sides and the four diagonals (a point 5 % inside the outline, so
/// that it lies on the shell itself).
const OUTLINE: [[f64; 2]; 9] = [
    [0.0, 0.0],
    [0.95, 0.0],
    [-0.95, 0.0],
    [0.0, 0.95],
    [0.0, -0.95],
    [0.67, 0.67],
    [0.67, -0.67],
    [-0.67, 0.67],
    [-0.67, -0.67],
];

/// A point closer than this to the relief along its ray is not behind it, m: the relief's bilinear
/// surface and the shell's point on it agree to far less.
const OCCLUSION_SLACK_M: f64 = 0.002;

/// A picture taken during the dive: its file number and the vehicle's true pose then.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shot {
    /// 1-based image number (`images/NNNNNN.png`).
    pub index: u64,
    /// Mid-exposure time, s.
    pub time: f64,
    /// The vehicle's true pose.
    pub pose: VehiclePose,
}

impl Shot {
    /// The shot of a picture the sensor suite asked for.
    pub fn of(req: &crate::suite::ImageRequest) -> Self {
        Self {
            index: req.index,
            time: req.time,
            pose: VehiclePose::from_eta(req.truth.eta),
        }
    }
}

/// Farthest a listed shell is from the camera, m: twice the Mequinenza water's visibility (40–80 cm);
/// beyond it a shell is a few pixels of veil.
pub const MAX_RANGE_M: f64 = 1.6;

/// [`target_views`] of a dive's pictures (those rendered: `shots`) written to `truth/target_views.csv`.
pub fn write_dive_target_views(
    dir: &Path,
    seabed: &Seabed,
    camera: &CameraModel,
    view: &OrthoView,
    shots: &[Shot],
) -> Result<(), WorldError> {
    write_target_views(dir, &target_views(seabed, camera, view, shots, MAX_RANGE_M))
}

/// One true shell in one picture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetView {
    /// 1-based image number.
    pub index: u64,
    /// Mid-exposure time, s.
    pub time: f64,
    /// Row of the shell in `truth/targets.csv` (0 = the first after the header).
    pub target: usize,
    /// Distorted pixel of the shell's centre, [column, row].
    pub pixel: [f64; 2],
    /// Distance from the camera to the shell's centre, m.
    pub range_m: f64,
    /// Fraction of the outline points inside the image and not behind the relief: 1 = seen whole.
    pub visible_fraction: f64,
}

/// The shells of `view` (the order of `truth/targets.csv`) each shot shows: every shell whose centre or
/// any outline point falls inside the image, within `max_range_m` of the camera.
pub fn target_views(
    seabed: &Seabed,
    camera: &CameraModel,
    view: &OrthoView,
    shots: &[Shot],
    max_range_m: f64,
) -> Vec<TargetView> {
    let shells: Vec<_> = seabed
        .mussels()
        .iter()
        .filter(|m| view.area.contains(m.x, m.y))
        .collect();
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    let inside = |(u, v): (f64, f64)| u >= 0.0 && v >= 0.0 && u <= w - 1.0 && v <= h - 1.0;
    shots
        .par_iter()
        .flat_map_iter(|shot| {
            let r_wv = shot.pose.rotation();
            let origin = shot.pose.position() + r_wv * Vector3::from(camera.offset_m);
            shells.iter().enumerate().filter_map(move |(target, m)| {
                let centre = Vector3::new(m.x, m.y, m.z);
                let range_m = (centre - origin).norm();
                if range_m > max_range_m {
                    return None;
                }
                let (sn, cs) = m.heading_rad.sin_cos();
                let (half_l, half_w) = (0.5 * m.diameter_m, 0.5 * SHELL_ASPECT * m.diameter_m);
                let mut seen = 0usize;
                let mut any_inside = false;
                for [a, c] in OUTLINE {
                    let (dn, de) = (a * half_l, c * half_w);
                    let (x, y) = (m.x + dn * cs - de * sn, m.y + dn * sn + de * cs);
                    let p = Vector3::new(x, y, seabed.height_at(x, y));
                    let Some(px) = project(camera, &shot.pose, &p) else {
                        continue;
                    };
                    if !inside(px) {
                        continue;
                    }
                    any_inside = true;
                    let d = p - origin;
                    let len = d.norm();
                    let hidden = seabed
                        .intersect_ray(&origin, &(d / len), len - OCCLUSION_SLACK_M)
                        .is_some();
                    seen += usize::from(!hidden);
                }
                let pixel = project(camera, &shot.pose, &centre)?;
                any_inside.then_some(TargetView {
                    index: shot.index,
                    time: shot.time,
                    target,
                    pixel: [pixel.0, pixel.1],
                    range_m,
                    visible_fraction: seen as f64 / OUTLINE.len() as f64,
                })
            })
        })
        .collect()
}

/// Writes `truth/target_views.csv` under the dive folder `dir`:
/// `image,time,target,col,row,range_m,visible_fraction` ([`TargetView`]), one row per shell per picture.
pub fn write_target_views(dir: &Path, views: &[TargetView]) -> Result<(), WorldError> {
    let rows: Vec<TargetViewRow> = views
        .iter()
        .map(|v| TargetViewRow {
            image: DiveFolder::image_name(v.index),
            time: v.time,
            target: v.target,
            col: v.pixel[0],
            row: v.pixel[1],
            range_m: v.range_m,
            visible_fraction: v.visible_fraction,
        })
        .collect();
    Ok(DiveFolder::new(dir).write_target_views(&rows)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{AlbedoRaster, Area, HeightRaster, Mussel};

    /// A flat bottom at 25 m, 2 × 2 m, with a 0.3 m high block 0.2 m square in its middle, and three
    /// 2 cm shells: in the open, at the block's foot on its south side, and on its top.
    fn bottom_with_block() -> (Seabed, OrthoView) {
        let (n, mpp) = (200usize, 0.01);
        let mut depth = vec![25.0f32; n * n];
        for r in 90..110 {
            for c in 90..110 {
                depth[r * n + c] = 24.7;
            }
        }
        let (north_m, east_m) = (1.0, -1.0);
        let albedo = AlbedoRaster {
            width: n,
            height: n,
            data: vec![0.5; n * n],
            metres_per_pixel: mpp,
            north_m,
            east_m,
        };
        let height = HeightRaster {
            width: n,
            height: n,
            depth_m: depth,
            metres_per_pixel: mpp,
            north_m,
            east_m,
        };
        let shell = |x: f64, y: f64| Mussel {
            x,
            y,
            z: 0.0,
            diameter_m: 0.02,
            heading_rad: 0.0,
        };
        let seabed = Seabed::from_rasters(albedo, Some(height), 25.0)
            .unwrap()
            .with_mussels(vec![shell(-0.35, 0.15), shell(-0.125, 0.0), shell(0.0, 0.0)], 0.1);
        let view = OrthoView {
            area: Area::centred(0.0, 0.0, 1.8, 1.8),
            metres_per_pixel: 0.01,
        };
        (seabed, view)
    }

    #[test]
    fn a_shell_behind_a_block_is_hidden_and_one_in_the_open_is_seen_whole() {
        let (seabed, view) = bottom_with_block();
        let camera = CameraModel::ictineu_downward();
        let offset = Vector3::from(camera.offset_m);
        // The camera 0.45 m over the block's top, north of it: the shell at the block's south foot is
        // behind the block (its near face rises 0.3 m between them), the one on top is in plain view.
        let over_block = Shot {
            index: 1,
            time: 0.0,
            pose: VehiclePose::level(0.06 - offset.x, -offset.y, 24.25 - offset.z, 0.0),
        };
        // Over the open bottom, south of the block: the foot shell is in plain view.
        let south = Shot {
            index: 2,
            time: 0.5,
            pose: VehiclePose::level(-0.3 - offset.x, 0.1 - offset.y, 24.55 - offset.z, 0.0),
        };
        let views = target_views(&seabed, &camera, &view, &[over_block, south], 1.2);
        let of = |index: u64, target: usize| {
            views
                .iter()
                .find(|v| v.index == index && v.target == target)
                .map(|v| v.visible_fraction)
        };
        assert_eq!(of(1, 2), Some(1.0), "{views:?}");
        assert_eq!(of(1, 1), Some(0.0), "{views:?}");
        assert_eq!(of(2, 1), Some(1.0), "{views:?}");
        assert_eq!(of(2, 0), Some(1.0), "{views:?}");
        // Each view's pixel is where the camera model puts the shell's centre.
        for v in &views {
            let m = seabed.mussels()[v.target];
            let shot = [over_block, south][(v.index - 1) as usize];
            let (u, r) = project(&camera, &shot.pose, &Vector3::new(m.x, m.y, m.z)).unwrap();
            assert!((u - v.pixel[0]).abs() < 1e-9 && (r - v.pixel[1]).abs() < 1e-9);
        }
        // Farther than the range asked for: not listed.
        assert!(target_views(&seabed, &camera, &view, &[over_block], 0.3).is_empty());
    }
}
