//! Our frames in Foxglove's terms: the frame tree, rotations as quaternions, covariances in ENU.
//!
//! Key decision: the frame tree is rooted at `map`, east-north-up, because Foxglove's 3D panel draws
//! +z up; {W} (north-east-down, the frame of every position we log) hangs below it as `world` with a
//! fixed half-turn about the north-east diagonal. Vehicle, boat and camera frames are then given in
//! {W} exactly as our messages state them, and the scene shows the seabed below the boat.

use super::schema::{Pose, Quaternion, Vector3};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion};
use types::Cov3;

/// Root of the frame tree: east-north-up at the dive origin.
pub const MAP_FRAME: &str = "map";
/// {W}: north-east-down at the dive origin.
pub const WORLD_FRAME: &str = "world";
/// The vehicle body {V}, as the vehicle's navigator estimated it on line.
pub const VEHICLE_FRAME: &str = "vehicle";
/// The vehicle body {V}, true pose (simulated dives).
pub const VEHICLE_TRUTH_FRAME: &str = "vehicle_truth";
/// The surface unit (boat): GPS position and MRU attitude.
pub const BOAT_FRAME: &str = "boat";
/// The surface unit, true pose (simulated dives).
pub const BOAT_TRUTH_FRAME: &str = "boat_truth";

/// The vehicle body {V} along navigated track `track` of `nav.mcap` (`vehicle_smoothed`).
pub fn nav_frame(track: &str) -> String {
    format!("vehicle_{track}")
}

/// The frame of camera `camera` (`down` → `camera_down`).
pub fn camera_frame(camera: &str) -> String {
    format!("camera_{camera}")
}

/// NED → ENU: swap north and east, negate down. Its own inverse.
const NED_TO_ENU: Matrix3<f64> = Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0);

/// The rotation of `world` (NED) in `map` (ENU).
pub fn world_in_map() -> Quaternion {
    quaternion(&UnitQuaternion::from_rotation_matrix(
        &Rotation3::from_matrix_unchecked(NED_TO_ENU),
    ))
}

/// The rotation of a body with ZYX Euler angles (roll, pitch, yaw; Fossen's convention) in its frame.
pub fn euler_zyx(roll: f64, pitch: f64, yaw: f64) -> Quaternion {
    // nalgebra's from_euler_angles is R = Rz(yaw)·Ry(pitch)·Rx(roll): the same convention.
    quaternion(&UnitQuaternion::from_euler_angles(roll, pitch, yaw))
}

/// The rotation of a camera's optical frame (x right in the image, y down, z along the axis) in {V}.
///
/// The down camera looks along {V}'s +z with image right along +y and image down along −x (aft),
/// as [`types::CameraModel`] states; a forward camera looks along +x with image right along +y and
/// image down along +z. `None` for another camera name.
pub fn camera_in_vehicle(camera: &str) -> Option<Quaternion> {
    // Columns: the optical x, y, z axes in {V}.
    let m = match camera {
        "down" => Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0),
        "forward" => Matrix3::new(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0),
        _ => return None,
    };
    Some(quaternion(&UnitQuaternion::from_rotation_matrix(
        &Rotation3::from_matrix_unchecked(m),
    )))
}

/// A pose in {W}: position (north, east, down) and ZYX Euler angles.
pub fn pose_ned(ned: [f64; 3], roll: f64, pitch: f64, yaw: f64) -> Pose {
    Pose {
        position: Vector3::from(ned),
        orientation: euler_zyx(roll, pitch, yaw),
    }
}

/// A covariance of (north, east, down) in the (east, north, up) order and signs of
/// `foxglove.LocationFix`, row-major, after rotating it by `w_to_local` (from {W}'s axes into the
/// NED axes at the point: `LocalFrame::rotation_from_ned_at(point)` transposed), because Foxglove
/// states it on the tangent plane at the fix.
pub fn covariance_enu(cov_ned: &Cov3, w_to_local: &Matrix3<f64>) -> [f64; 9] {
    let c = types::cov3_to_matrix(cov_ned);
    let t = NED_TO_ENU * w_to_local;
    let e = t * c * t.transpose();
    // Symmetric by construction; averaging the two triangles removes rounding asymmetry.
    std::array::from_fn(|k| {
        let (i, j) = (k / 3, k % 3);
        0.5 * (e[(i, j)] + e[(j, i)])
    })
}

fn quaternion(q: &UnitQuaternion<f64>) -> Quaternion {
    // One sign for each rotation (w ≥ 0), so equal rotations write equal bytes.
    let q = if q.w < 0.0 {
        -q.into_inner()
    } else {
        q.into_inner()
    };
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Quaternion as NQ, Vector3 as V3};

    fn rotate(q: Quaternion, v: [f64; 3]) -> [f64; 3] {
        let q = UnitQuaternion::from_quaternion(NQ::new(q.w, q.x, q.y, q.z));
        (q * V3::from(v)).into()
    }

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn world_north_is_map_y_and_world_down_is_map_minus_z() {
        let q = world_in_map();
        assert!(close(rotate(q, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0]));
        assert!(close(rotate(q, [0.0, 1.0, 0.0]), [1.0, 0.0, 0.0]));
        assert!(close(rotate(q, [0.0, 0.0, 1.0]), [0.0, 0.0, -1.0]));
    }

    #[test]
    fn a_vehicle_heading_east_has_its_bow_along_world_east() {
        let q = euler_zyx(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        assert!(close(rotate(q, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0]));
    }

    #[test]
    fn the_down_camera_looks_down_with_the_bow_up_in_the_picture() {
        let q = camera_in_vehicle("down").unwrap();
        assert!(close(rotate(q, [0.0, 0.0, 1.0]), [0.0, 0.0, 1.0]));
        // Image up (−y optical) is the bow (+x of {V}).
        assert!(close(rotate(q, [0.0, -1.0, 0.0]), [1.0, 0.0, 0.0]));
        assert!(close(rotate(q, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0]));
        let f = camera_in_vehicle("forward").unwrap();
        assert!(close(rotate(f, [0.0, 0.0, 1.0]), [1.0, 0.0, 0.0]));
        assert!(camera_in_vehicle("aft").is_none());
    }

    #[test]
    fn a_covariance_long_in_north_is_long_in_the_second_enu_axis() {
        let c = [[4.0, 0.5, 0.0], [0.5, 1.0, 0.0], [0.0, 0.0, 9.0]];
        let e = covariance_enu(&c, &Matrix3::identity());
        assert_eq!(e, [1.0, 0.5, 0.0, 0.5, 4.0, 0.0, 0.0, 0.0, 9.0]);
    }
}
