//! Reading a GeoTIFF's first (full-resolution) image with its georeference.

use super::keys::{self, PIXEL_IS_POINT};
use super::{GeoTiffError, ReadProblem, io_err, read_err};
use std::path::Path;
use tiff::decoder::{Decoder, DecodingResult, Limits};
use tiff::tags::Tag;

/// GDAL's geotransform: the map point of the top-left corner of pixel (`col`, `row`) is
/// `x = c[0] + col·c[1] + row·c[2]`, `y = c[3] + col·c[4] + row·c[5]` (easting and northing in a projected
/// CRS, longitude and latitude in degrees in a geographic one).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoTransform(pub [f64; 6]);

impl GeoTransform {
    /// The map point of continuous pixel coordinates measured from the top-left corner of pixel (0, 0).
    pub fn apply(&self, col: f64, row: f64) -> (f64, f64) {
        let c = &self.0;
        (c[0] + col * c[1] + row * c[2], c[3] + col * c[4] + row * c[5])
    }

    /// The pixel side when the raster is north-up with square pixels (no rotation, columns eastwards,
    /// rows southwards), to a relative 1e-9; `None` otherwise.
    pub fn north_up_pixel_m(&self) -> Option<f64> {
        let c = &self.0;
        let px = c[1];
        let square = (px + c[5]).abs() <= 1e-9 * px.abs();
        (c.iter().all(|v| v.is_finite()) && px > 0.0 && square && c[2] == 0.0 && c[4] == 0.0).then_some(px)
    }
}

/// The coordinate reference system a GeoKey directory names by EPSG code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Crs {
    /// `ProjectedCSTypeGeoKey` (e.g. 32755 = WGS 84 / UTM zone 55S).
    Projected(u32),
    /// `GeographicTypeGeoKey` (e.g. 4326 = WGS 84), when no projected CRS is named.
    Geographic(u32),
}

impl Crs {
    /// The EPSG code.
    pub fn epsg(&self) -> u32 {
        match *self {
            Crs::Projected(c) | Crs::Geographic(c) => c,
        }
    }
}

/// Where a raster lies on the map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoReference {
    /// Pixel corners to map coordinates.
    pub transform: GeoTransform,
    /// The CRS, when the file names one by EPSG code (not user-defined).
    pub crs: Option<Crs>,
}

/// The bands of a pixel, in file order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// One grey band.
    Gray,
    /// Grey and alpha (0 = not covered).
    GrayAlpha,
    /// Red, green, blue.
    Rgb,
    /// Red, green, blue, alpha.
    Rgba,
}

impl Layout {
    /// Samples per pixel.
    pub fn channels(&self) -> usize {
        match self {
            Layout::Gray => 1,
            Layout::GrayAlpha => 2,
            Layout::Rgb => 3,
            Layout::Rgba => 4,
        }
    }
}

/// Interleaved samples, row-major, [`Layout::channels`] per pixel.
#[derive(Debug, Clone, PartialEq)]
pub enum Samples {
    /// 8-bit samples.
    U8(Vec<u8>),
    /// 16-bit samples.
    U16(Vec<u16>),
}

/// A GeoTIFF's first image and its georeference.
#[derive(Debug, Clone, PartialEq)]
pub struct GeoImage {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// The bands.
    pub layout: Layout,
    /// The pixels.
    pub samples: Samples,
    /// Where the pixels lie.
    pub georef: GeoReference,
}

fn tag_err(tag: &'static str, reason: impl Into<String>) -> ReadProblem {
    ReadProblem::Tag {
        tag,
        reason: reason.into(),
    }
}

fn f64_tag<R: std::io::Read + std::io::Seek>(
    dec: &mut Decoder<R>,
    tag: Tag,
    name: &'static str,
) -> Result<Option<Vec<f64>>, ReadProblem> {
    match dec.find_tag(tag)? {
        None => Ok(None),
        Some(v) => v
            .into_f64_vec()
            .map(Some)
            .map_err(|e| tag_err(name, e.to_string())),
    }
}

/// The geotransform from `ModelTransformation` (any affine, rotated frames) or else `ModelPixelScale` +
/// `ModelTiepoint` (north-up), shifted by half a pixel for a `PixelIsPoint` raster as GDAL does.
fn transform<R: std::io::Read + std::io::Seek>(
    dec: &mut Decoder<R>,
    pixel_is_point: bool,
) -> Result<GeoTransform, ReadProblem> {
    let half = if pixel_is_point { 0.5 } else { 0.0 };
    let c = if let Some(m) = f64_tag(dec, Tag::ModelTransformationTag, "ModelTransformation")? {
        if m.len() < 16 {
            return Err(tag_err(
                "ModelTransformation",
                format!("{} values, 16 needed", m.len()),
            ));
        }
        let (a, b, d, e) = (m[0], m[1], m[4], m[5]);
        [m[3] - half * (a + b), a, b, m[7] - half * (d + e), d, e]
    } else {
        let scale = f64_tag(dec, Tag::ModelPixelScaleTag, "ModelPixelScale")?
            .ok_or_else(|| tag_err("ModelPixelScale", "missing, and no ModelTransformation"))?;
        let tie = f64_tag(dec, Tag::ModelTiepointTag, "ModelTiepoint")?
            .ok_or_else(|| tag_err("ModelTiepoint", "missing, and no ModelTransformation"))?;
        if scale.len() < 2 || tie.len() < 6 {
            return Err(tag_err(
                "ModelPixelScale",
                "ModelPixelScale or ModelTiepoint too short",
            ));
        }
        let (sx, sy) = (scale[0], scale[1]);
        [
            tie[3] - (tie[0] + half) * sx,
            sx,
            0.0,
            tie[4] + (tie[1] + half) * sy,
            0.0,
            -sy,
        ]
    };
    if !c.iter().all(|v| v.is_finite()) {
        return Err(tag_err(
            "ModelTransformation",
            format!("geotransform {c:?} is not finite"),
        ));
    }
    Ok(GeoTransform(c))
}

/// Reads the first (full-resolution) image of a GeoTIFF: grey, grey + alpha, RGB or RGBA, 8 or 16 bits,
/// any compression the `tiff` crate decodes (Deflate, LZW, JPEG, PackBits …), with its geotransform and
/// the EPSG code of its CRS.
pub fn read(path: &Path) -> Result<GeoImage, GeoTiffError> {
    let f = std::fs::File::open(path).map_err(io_err(path))?;
    decode(std::io::BufReader::new(f)).map_err(read_err(path))
}

/// A GeoTIFF's first image's size and georeference, without decoding its pixels (a folder of frames
/// is placed before any image is read).
pub fn read_header(path: &Path) -> Result<(usize, usize, GeoReference), GeoTiffError> {
    let f = std::fs::File::open(path).map_err(io_err(path))?;
    let header = || -> Result<_, ReadProblem> {
        let mut dec = Decoder::new(std::io::BufReader::new(f))?.with_limits(Limits::unlimited());
        let (w, h) = dec.dimensions()?;
        Ok((w as usize, h as usize, georeference(&mut dec)?))
    };
    header().map_err(read_err(path))
}

/// The geotransform and CRS of the decoder's current image.
fn georeference<R: std::io::Read + std::io::Seek>(dec: &mut Decoder<R>) -> Result<GeoReference, ReadProblem> {
    let directory = dec
        .find_tag_unsigned_vec::<u16>(Tag::GeoKeyDirectoryTag)?
        .unwrap_or_default();
    let key = |id| keys::lookup(&directory, id);
    let transform = transform(dec, key(keys::RASTER_TYPE) == Some(PIXEL_IS_POINT))?;
    // 32767 is "user-defined": no EPSG code to name.
    let named = |c: Option<u16>| c.filter(|&c| c != 0 && c != 32767).map(u32::from);
    let crs = named(key(keys::PROJECTED_CS_TYPE))
        .map(Crs::Projected)
        .or_else(|| named(key(keys::GEOGRAPHIC_TYPE)).map(Crs::Geographic));
    Ok(GeoReference { transform, crs })
}

fn decode<R: std::io::Read + std::io::Seek>(r: R) -> Result<GeoImage, ReadProblem> {
    let mut dec = Decoder::new(r)?.with_limits(Limits::unlimited());
    let (w, h) = dec.dimensions()?;
    let (width, height) = (w as usize, h as usize);
    let georef = georeference(&mut dec)?;
    let layout = match dec.colortype()? {
        tiff::ColorType::Gray(8 | 16) => Layout::Gray,
        tiff::ColorType::GrayA(8 | 16)
        | tiff::ColorType::Multiband {
            bit_depth: 8 | 16,
            num_samples: 2,
        } => Layout::GrayAlpha,
        tiff::ColorType::RGB(8 | 16) => Layout::Rgb,
        tiff::ColorType::RGBA(8 | 16) => Layout::Rgba,
        other => return Err(ReadProblem::Unsupported(format!("colour type {other:?}"))),
    };
    let samples = match dec.read_image()? {
        DecodingResult::U8(v) => Samples::U8(v),
        DecodingResult::U16(v) => Samples::U16(v),
        _ => {
            return Err(ReadProblem::Unsupported(
                "sample format (8 or 16-bit unsigned only)".into(),
            ));
        }
    };
    let len = match &samples {
        Samples::U8(v) => v.len(),
        Samples::U16(v) => v.len(),
    };
    if len != width * height * layout.channels() {
        return Err(ReadProblem::Unsupported(format!(
            "{len} samples for {width} × {height} pixels of {layout:?}"
        )));
    }
    Ok(GeoImage {
        width,
        height,
        layout,
        samples,
        georef,
    })
}
