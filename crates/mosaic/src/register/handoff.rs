//! The hand-off to the bundle adjustment: the registration's state as the adjustment's input.

use super::RegisterConfig;
use super::state::State;
use crate::MosaicError;
use crate::bundle::{BundleCamera, BundleInput, bundle_adjust};
use nalgebra::Matrix3;

/// The bundle adjustment started from the navigation (position, heading, depth; roll and pitch when it
/// has them, else level), which is also its prior. Not from the planar alignment: its cameras carry the
/// relief's parallax (centimetres along the track over the boulders), and started there the epipolar
/// check verified 317 of the demo dive's 908 pairs against 545 from the navigation, and the cameras
/// ended 2.7 / 3.8 cm RMS off the truth north / east instead of 1.4 / 1.1 cm.
pub(super) fn bundle_from_state(
    st: &State<'_>,
    camera: &types::CameraModel,
    pairs: Vec<(usize, usize)>,
    homographies: Vec<Option<Matrix3<f64>>>,
    cfg: &RegisterConfig,
) -> Result<crate::bundle::BundleResult, MosaicError> {
    let b = &cfg.bundle;
    let cameras: Vec<BundleCamera> = st
        .poses
        .iter()
        .map(|p| {
            let [roll, pitch] = p.roll_pitch_rad;
            let yaw = p.yaw_rad;
            let s = if p.sigma_depth.is_finite() {
                p.sigma_depth
            } else {
                0.0
            };
            let (depth, sigma_depth) = (p.depth_m, s.max(b.sigma_depth_min_m));
            let position = [p.north, p.east, depth];
            BundleCamera {
                position,
                attitude: [roll, pitch, yaw],
                prior_position: [p.north, p.east, depth],
                sigma_position: [
                    p.sigma_north.max(b.sigma_position_min_m),
                    p.sigma_east.max(b.sigma_position_min_m),
                    sigma_depth,
                ],
                prior_attitude: [roll, pitch, p.yaw_rad],
                sigma_attitude: [
                    b.sigma_tilt_rad,
                    b.sigma_tilt_rad,
                    p.sigma_yaw.max(b.sigma_yaw_min_rad),
                ],
                altitude_m: p.altitude_m,
                sigma_altitude_m: p.sigma_altitude,
                dead_reckoning: p.dead_reckoning,
            }
        })
        .collect();
    let input = BundleInput {
        features: st.images.iter().map(|im| &im.features).collect(),
        k: st.k,
        camera,
        cameras,
        pairs,
        homographies,
        seed: cfg.seed,
    };
    bundle_adjust(&input, b).map_err(MosaicError::Bundle)
}
