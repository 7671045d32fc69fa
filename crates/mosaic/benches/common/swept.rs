//! The height map as `inspecsub mosaic` refines it: the plane sweep ([`inspecsub_mosaic::sweep`]) over
//! the images of `mosaic.json`, from the cameras it records.

use inspecsub_mosaic as mosaic;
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
) -> Result<(HeightMap, SweepStats), String> {
    let placements: Vec<mosaic::ImagePlacement> = report
        .images
        .iter()
        .map(|im| mosaic::ImagePlacement {
            file: im.file.clone(),
            time: im.time,
            image_to_world: nalgebra::Matrix3::from_row_slice(&im.image_to_world),
            camera: im.camera,
        })
        .collect();
    if placements.iter().all(|p| p.camera.is_none()) {
        return Err("mosaic.json: no image carries a camera (written before the sweep existed?)".into());
    }
    let images = sweep::load_images(&placements, &mosaic::blend::FileImages, config.sweep.image_scale);
    sweep::refine_height_map(map, &images, camera, config, &config.sweep).map_err(|e| e.to_string())
}
