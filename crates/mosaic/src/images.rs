//! Where the pixels come from: [`ImageSource`] loads a placement's image, and [`ImageCache`] holds what
//! a stage has loaded, by placement index.
//!
//! Key decision: this module is a leaf that knows nothing of what the images are loaded for. The sweep
//! ([`crate::sweep`]) and the blend ([`crate::blend`]) both read images through an [`ImageSource`], so a
//! caller hands either the same source (files on disk, images in memory, a procedural scene) and neither
//! stage depends on the other.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use thiserror::Error;

/// An image that could not be loaded.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("cannot read image {file}: {reason}")]
pub struct ImageError {
    /// The image file (its placement's, for an in-memory source).
    pub file: PathBuf,
    /// Why.
    pub reason: String,
}

/// Where a stage gets its images: 8-bit grey (a colour image's luma), the size of the camera model,
/// and, for the blend's colour, the image's RGB where it has colour.
///
/// Every stage that measures geometry (registration, the sweep, the luminance blend) reads
/// [`Self::load`]; only the blend's chroma reads [`Self::load_rgb`], so a colour dive registers and
/// blends its luminance exactly as the same dive in grey.
pub trait ImageSource: Sync {
    /// Loads image `index` (its placement's `file` is given for messages and file-based sources).
    fn load(&self, index: usize, file: &Path) -> Result<image::GrayImage, ImageError>;

    /// Loads image `index` in colour; `None` when it is grey (the default: a source of grey images).
    /// Its luma ([`luma`]) is what [`Self::load`] gives.
    fn load_rgb(&self, index: usize, file: &Path) -> Result<Option<image::RgbImage>, ImageError> {
        let _ = (index, file);
        Ok(None)
    }
}

/// The luma of an RGB image, as every colour source's [`ImageSource::load`] gives it (the `image`
/// crate's Rec. 709 weights, rounded to 8 bits).
pub fn luma(rgb: &image::RgbImage) -> image::GrayImage {
    image::DynamicImage::ImageRgb8(rgb.clone()).to_luma8()
}

/// Reads image files: any format the `image` crate decodes, and any GeoTIFF the project's reader does
/// ([`geo::geotiff::read`]: JPEG-compressed RGB frames of AUV chains among them), tried when the `image`
/// crate refuses a file. Colour is converted to luma for [`ImageSource::load`].
#[derive(Debug, Clone, Copy, Default)]
pub struct FileImages;

/// The decoded file, by the `image` crate or else the GeoTIFF reader.
fn open(file: &Path) -> Result<image::DynamicImage, ImageError> {
    let err = |reason: String| ImageError {
        file: file.to_path_buf(),
        reason,
    };
    let first = match image::open(file) {
        Ok(img) => return Ok(img),
        Err(e) => e.to_string(),
    };
    let Ok(g) = geo::geotiff::read(file) else {
        return Err(err(first));
    };
    use geo::geotiff::{Layout, Samples};
    use image::{DynamicImage as D, ImageBuffer as B};
    let (w, h) = (g.width as u32, g.height as u32);
    let img = match (g.layout, g.samples) {
        (Layout::Gray, Samples::U8(v)) => B::from_raw(w, h, v).map(D::ImageLuma8),
        (Layout::GrayAlpha, Samples::U8(v)) => B::from_raw(w, h, v).map(D::ImageLumaA8),
        (Layout::Rgb, Samples::U8(v)) => B::from_raw(w, h, v).map(D::ImageRgb8),
        (Layout::Rgba, Samples::U8(v)) => B::from_raw(w, h, v).map(D::ImageRgba8),
        (Layout::Gray, Samples::U16(v)) => B::from_raw(w, h, v).map(D::ImageLuma16),
        (Layout::GrayAlpha, Samples::U16(v)) => B::from_raw(w, h, v).map(D::ImageLumaA16),
        (Layout::Rgb, Samples::U16(v)) => B::from_raw(w, h, v).map(D::ImageRgb16),
        (Layout::Rgba, Samples::U16(v)) => B::from_raw(w, h, v).map(D::ImageRgba16),
    };
    img.ok_or_else(|| err(format!("{first}; its GeoTIFF samples do not fill {w}×{h}")))
}

impl ImageSource for FileImages {
    fn load(&self, _index: usize, file: &Path) -> Result<image::GrayImage, ImageError> {
        open(file).map(|i| i.to_luma8())
    }

    fn load_rgb(&self, _index: usize, file: &Path) -> Result<Option<image::RgbImage>, ImageError> {
        open(file).map(|i| i.color().has_color().then(|| i.to_rgb8()))
    }
}

/// Images already in memory, indexed like the placements.
#[derive(Debug, Clone, Default)]
pub struct MemoryImages(pub Vec<image::GrayImage>);

impl ImageSource for MemoryImages {
    fn load(&self, index: usize, file: &Path) -> Result<image::GrayImage, ImageError> {
        self.0.get(index).cloned().ok_or_else(|| ImageError {
            file: file.to_path_buf(),
            reason: format!("no image {index} in memory"),
        })
    }
}

/// Colour images already in memory, indexed like the placements; [`ImageSource::load`] gives their
/// [`luma`].
#[derive(Debug, Clone, Default)]
pub struct MemoryRgbImages(pub Vec<image::RgbImage>);

impl MemoryRgbImages {
    fn get(&self, index: usize, file: &Path) -> Result<&image::RgbImage, ImageError> {
        self.0.get(index).ok_or_else(|| ImageError {
            file: file.to_path_buf(),
            reason: format!("no image {index} in memory"),
        })
    }
}

impl ImageSource for MemoryRgbImages {
    fn load(&self, index: usize, file: &Path) -> Result<image::GrayImage, ImageError> {
        self.get(index, file).map(luma)
    }

    fn load_rgb(&self, index: usize, file: &Path) -> Result<Option<image::RgbImage>, ImageError> {
        self.get(index, file).map(|i| Some(i.clone()))
    }
}

/// Loaded images by placement index: a plain vector, because a stage looks an image up once per
/// candidate view and pixel, where hashing the index costs a measurable share of the run.
#[derive(Debug)]
pub struct ImageCache<T>(Vec<Option<Arc<T>>>);

impl<T> Default for ImageCache<T> {
    fn default() -> Self {
        Self(Vec::new())
    }
}

impl<T> ImageCache<T> {
    /// Whether image `i` is loaded.
    pub fn contains_key(&self, i: &usize) -> bool {
        self.0.get(*i).is_some_and(|s| s.is_some())
    }

    /// Keeps only the images `keep` says.
    pub fn retain(&mut self, mut keep: impl FnMut(&usize) -> bool) {
        for (i, s) in self.0.iter_mut().enumerate() {
            if s.is_some() && !keep(&i) {
                *s = None;
            }
        }
    }
}

impl<T> Extend<(usize, Arc<T>)> for ImageCache<T> {
    fn extend<I: IntoIterator<Item = (usize, Arc<T>)>>(&mut self, iter: I) {
        for (i, s) in iter {
            if self.0.len() <= i {
                self.0.resize(i + 1, None);
            }
            self.0[i] = Some(s);
        }
    }
}

impl<T> FromIterator<(usize, Arc<T>)> for ImageCache<T> {
    fn from_iter<I: IntoIterator<Item = (usize, Arc<T>)>>(iter: I) -> Self {
        let mut c = Self::default();
        c.extend(iter);
        c
    }
}

impl<T> std::ops::Index<&usize> for ImageCache<T> {
    type Output = T;

    /// The loaded image `i`; panics when it is not loaded (a caller checks [`Self::contains_key`]).
    #[inline]
    fn index(&self, i: &usize) -> &T {
        self.0[*i].as_deref().expect("image loaded")
    }
}
