//! The height map as `inspecsub mosaic` refines it: the plane sweep ([`mosaic::sweep`]) over
//! the registration's images in `mosaic.json`, from the cameras it records.

use anyhow::Context;
use mosaic::output::MosaicReport;
use mosaic::relief::{HeightMap, HeightMapConfig};
use mosaic::sweep::{self, SweepStats};

/// `map` swept over the report's images with `config.sweep`; errors name `mosaic.json` when no image
/// carries a camera.
pub fn refine(
    report: &MosaicReport,
    camera: &types::CameraModel,
    map: &HeightMap,
    config: &HeightMapConfig,
) -> anyhow::Result<(HeightMap, SweepStats)> {
    let placements = &report
        .registration
        .as_ref()
        .context("mosaic.json has no registration")?
        .placements;
    if placements.iter().all(|p| p.camera.is_none()) {
        anyhow::bail!("mosaic.json: no image carries a camera (no bundle adjustment)");
    }
    let images = sweep::load_images(placements, &mosaic::blend::FileImages, config.sweep.image_scale);
    Ok(sweep::refine_height_map(
        map,
        &images,
        camera,
        config,
        &config.sweep,
    )?)
}
