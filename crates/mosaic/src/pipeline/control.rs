//! A pipeline run tied to ground control: the unnavigated layout carried onto the control points'
//! similarity ([`tie_to_control`]) before the chain, and checked against them after it; when the
//! adjusted placements moved off the control, the layout is carried back and the chain runs once more.
//! The control itself (reading `gcps.csv`, the weighted fits) is `inputs::gcps`.

use crate::ImagePlacement;
use crate::inputs::gcps::{Control, ControlReport, placements_fit, tie_to_control, undistorted};
use crate::inputs::reseed_from_placements;
use crate::inputs::{InputError, MosaicInputs};
use crate::pipeline::{MosaicConfig, Observer, PipelineError, Products};
use std::path::Path;

/// Why a run with control failed.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// The control file or its points.
    #[error(transparent)]
    Input(#[from] InputError),
    /// The pipeline.
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
}

/// [`crate::pipeline::run`] on an unnavigated layout tied to `control` ([`tie_to_control`]); when the
/// adjusted placements sit more than a quarter of the smallest σ off the control's similarity, the
/// layout is carried onto it once more from those placements ([`reseed_from_placements`]) and the
/// pipeline runs again.
pub fn run_with_control(
    inputs: &MosaicInputs,
    control: &Control,
    config: &MosaicConfig,
    out: &Path,
    observer: &mut dyn Observer,
) -> Result<(Products, ControlReport), ControlError> {
    let mut tied = inputs.clone();
    let layout = tie_to_control(&mut tied, control)?;
    let tolerance = 0.25
        * control
            .points
            .iter()
            .map(|p| p.sigma_m)
            .fold(f64::INFINITY, f64::min);
    let mut runs = 1;
    let mut products = crate::pipeline::run(&tied, config, out, observer)?;
    let camera = products
        .registration
        .camera
        .clone()
        .unwrap_or(tied.camera.clone());
    let (t, _, moved) = placements_fit(&products.placements, &camera, control)?;
    if moved > tolerance {
        let carried: Vec<ImagePlacement> = products
            .placements
            .iter()
            .map(|p| ImagePlacement {
                image_to_world: t * p.image_to_world,
                ..p.clone()
            })
            .collect();
        reseed_from_placements(&mut tied, &carried);
        runs = 2;
        products = crate::pipeline::run(&tied, config, out, observer)?;
    }
    let camera = products
        .registration
        .camera
        .clone()
        .unwrap_or(tied.camera.clone());
    let (_, mut mosaic, _) = placements_fit(&products.placements, &camera, control)?;
    // The mosaic's own residuals: where it draws each point against where the control says it is.
    mosaic.residuals = control
        .points
        .iter()
        .filter_map(|p| {
            let h = products
                .placements
                .iter()
                .find(|q| q.file == p.file)?
                .image_to_world;
            let m = crate::homography::apply(&h, undistorted(&camera, p.pixel));
            Some((p.line, [p.target[0] - m[0], p.target[1] - m[1]]))
        })
        .collect();
    let d: Vec<f64> = mosaic.residuals.iter().map(|(_, r)| r[0].hypot(r[1])).collect();
    mosaic.rms_m = (d.iter().map(|x| x * x).sum::<f64>() / d.len().max(1) as f64).sqrt();
    mosaic.max_m = d.iter().copied().fold(0.0, f64::max);
    Ok((products, ControlReport { layout, mosaic, runs }))
}
