//! A plain strip GeoTIFF of one 8-bit grey band, written with the `tiff` crate (Deflate): for rasters that
//! are compared pixel by pixel rather than viewed (the simulator's truth orthophoto), where tiles and
//! overviews buy nothing. It carries the three tags GDAL and QGIS need: `ModelPixelScale`,
//! `ModelTiepoint` and the GeoKey directory naming the projected CRS.

use super::{GeoTiffError, io_err, projected_geokeys};
use std::path::Path;
use tiff::encoder::{Compression, DeflateLevel, TiffEncoder, colortype};
use tiff::tags::Tag;

/// Where a north-up raster lies on the map.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NorthUp {
    /// EPSG code of the projected CRS.
    pub epsg: u32,
    /// Easting of the top-left corner of pixel (0, 0), m.
    pub origin_easting_m: f64,
    /// Northing of the top-left corner of pixel (0, 0), m.
    pub origin_northing_m: f64,
    /// Pixel side, m (square pixels).
    pub pixel_size_m: f64,
}

/// Writes `pixels` (`width × height`, row-major) to `path` as a Deflate strip GeoTIFF at `place`.
pub fn write_gray_strips(
    path: &Path,
    width: u32,
    height: u32,
    pixels: &[u8],
    place: &NorthUp,
) -> Result<(), GeoTiffError> {
    let file = std::io::BufWriter::new(std::fs::File::create(path).map_err(io_err(path))?);
    let px = place.pixel_size_m;
    let write = || -> tiff::TiffResult<()> {
        let mut enc = TiffEncoder::new(file)?.with_compression(Compression::Deflate(DeflateLevel::Fast));
        let mut img = enc.new_image::<colortype::Gray8>(width, height)?;
        let d = img.encoder();
        d.write_tag(Tag::ModelPixelScaleTag, &[px, px, 0.0][..])?;
        d.write_tag(
            Tag::ModelTiepointTag,
            &[
                0.0,
                0.0,
                0.0,
                place.origin_easting_m,
                place.origin_northing_m,
                0.0,
            ][..],
        )?;
        d.write_tag(Tag::GeoKeyDirectoryTag, &projected_geokeys(place.epsg as u16)[..])?;
        img.write_data(pixels)
    };
    write().map_err(|source| GeoTiffError::Encode {
        path: path.to_path_buf(),
        source: Box::new(source),
    })
}
