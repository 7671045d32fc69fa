//! Truth products of a seabed: the orthophoto of an area and the mussel targets in it.

use std::path::Path;

use dive_io::DiveFolder;
use dive_io::folder::{TruthTargetRow, write_atomic, write_json_pretty};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{Area, Mussel, Seabed, WorldError};

impl Mussel {
    /// Its row of `truth/targets.csv`.
    pub fn truth_row(&self) -> TruthTargetRow {
        TruthTargetRow {
            x: self.x,
            y: self.y,
            z: self.z,
            diameter_m: self.diameter_m,
        }
    }
}

/// Which part of the bottom an orthophoto shows and at what pixel size.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OrthoView {
    /// The rectangle, {W}.
    pub area: Area,
    /// Pixel size, m (1 mm is the mosaic's resolution).
    pub metres_per_pixel: f64,
}

/// Geometry of a written orthophoto (`truth/orthophoto.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OrthophotoInfo {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Pixel size, m.
    pub metres_per_pixel: f64,
    /// North of the centre of the top-left pixel in {W}, m. Rows run south, columns east.
    pub north_m: f64,
    /// East of the centre of the top-left pixel in {W}, m.
    pub east_m: f64,
    /// Pixel value = round(255 · albedo).
    pub encoding: String,
}

impl OrthoView {
    /// Pixel counts and top-left pixel centre.
    pub fn info(&self) -> OrthophotoInfo {
        let m = self.metres_per_pixel;
        let width = (self.area.east_len_m / m).round().max(1.0) as u32;
        let height = (self.area.north_len_m / m).round().max(1.0) as u32;
        OrthophotoInfo {
            width,
            height,
            metres_per_pixel: m,
            north_m: self.area.north_min_m + self.area.north_len_m - 0.5 * m,
            east_m: self.area.east_min_m + 0.5 * m,
            encoding: "grey = round(255 * albedo); north up".to_string(),
        }
    }
}

/// Renders the albedo over `view`, each pixel filtered over its own footprint.
pub fn orthophoto(seabed: &Seabed, view: &OrthoView) -> image::GrayImage {
    let info = view.info();
    let (w, h) = (info.width as usize, info.height as usize);
    let m = view.metres_per_pixel;
    let mut buf = vec![0u8; w * h];
    buf.par_chunks_mut(w).enumerate().for_each(|(r, row)| {
        let x = info.north_m - r as f64 * m;
        let mut scan = seabed.albedo_scan(m);
        for (c, px) in row.iter_mut().enumerate() {
            let a = scan.at(x, info.east_m + c as f64 * m);
            *px = (255.0 * a).round().clamp(0.0, 255.0) as u8;
        }
    });
    image::GrayImage::from_raw(info.width, info.height, buf).expect("buffer sized to the image")
}

/// Writes the truth files of the dive folder `dir`: `truth/orthophoto.png`, `truth/orthophoto.json`
/// and the mussels inside the view, `truth/targets.csv`.
pub fn write(seabed: &Seabed, dir: &Path, view: &OrthoView) -> Result<OrthophotoInfo, WorldError> {
    if !(view.metres_per_pixel.is_finite() && view.metres_per_pixel > 0.0) {
        return Err(WorldError::Config {
            field: "metres_per_pixel",
            reason: "must be positive".into(),
        });
    }
    let dive = DiveFolder::new(dir);
    let info = view.info();
    let png = dive.truth_orthophoto_png();
    let mut bytes = std::io::Cursor::new(Vec::new());
    orthophoto(seabed, view)
        .write_to(&mut bytes, image::ImageFormat::Png)
        .map_err(|source| WorldError::Image {
            path: png.clone(),
            source,
        })?;
    write_atomic(&png, bytes.get_ref())?;
    write_json_pretty(&dive.truth_orthophoto_json(), &info)?;
    let targets: Vec<TruthTargetRow> = seabed
        .mussels()
        .iter()
        .filter(|m| view.area.contains(m.x, m.y))
        .map(Mussel::truth_row)
        .collect();
    dive.write_truth_targets(&targets)?;
    Ok(info)
}
