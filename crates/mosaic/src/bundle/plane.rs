//! What the adjustment says about each image's plane: the plane its mosaic placement stands for.

use super::BundleResult;
use super::camera::{pixel, to_camera};
use super::solver::huber;
use crate::pose::CameraPose;
use nalgebra::{Matrix3, Vector3};

/// The plane an image is best placed on after the adjustment: (depth under the camera centre, slope
/// (∂depth/∂north, ∂depth/∂east)), fitted to the tie points it sees, weighted like the blend (falling with
/// the distance from the image centre, where the mosaic takes most of its pixels) and robustly (Huber at
/// 1 cm); with fewer than 12 points, the level plane at the echosounder's range.
pub fn image_plane(
    res: &BundleResult,
    i: usize,
    pose: &CameraPose,
    k: &Matrix3<f64>,
    altitude_m: f64,
) -> (f64, [f64; 2]) {
    let c = Vector3::from(pose.centre);
    let echo = (c.z + altitude_m, [0.0, 0.0]);
    let (cx, cy) = (k[(0, 2)], k[(1, 2)]);
    let rmax = cx.hypot(cy);
    let pts: Vec<(Vector3<f64>, f64)> = res.observed[i]
        .iter()
        .filter_map(|&p| {
            let x = Vector3::from(res.points[p as usize].position);
            let xc = to_camera(&c, &pose.r_wc, &x)?;
            let uv = pixel(k, &xc);
            let w = (1.0 - (uv[0] - cx).hypot(uv[1] - cy) / rmax).max(0.0).powi(2);
            (w > 0.0).then_some((x - c, w))
        })
        .collect();
    if pts.len() < 12 {
        return echo;
    }
    let mut sol = Vector3::new(echo.0 - c.z, 0.0, 0.0);
    for _ in 0..5 {
        let mut a = Matrix3::zeros();
        let mut b = Vector3::zeros();
        for (d, w) in &pts {
            let row = Vector3::new(1.0, d.x, d.y);
            let r = d.z - row.dot(&sol);
            let w = w * huber(r / 0.01, 1.0).0;
            a += w * row * row.transpose();
            b += w * d.z * row;
        }
        let Some(s) = a.cholesky().map(|ch| ch.solve(&b)) else {
            return echo;
        };
        sol = s;
    }
    if !sol.iter().all(|v| v.is_finite()) || sol[0] <= 0.0 {
        return echo;
    }
    (c.z + sol[0], [sol[1].clamp(-1.0, 1.0), sol[2].clamp(-1.0, 1.0)])
}
