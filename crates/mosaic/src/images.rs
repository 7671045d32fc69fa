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

/// Where a stage gets its images: 8-bit grey, the size of the camera model.
pub trait ImageSource: Sync {
    /// Loads image `index` (its placement's `file` is given for messages and file-based sources).
    fn load(&self, index: usize, file: &Path) -> Result<image::GrayImage, ImageError>;
}

/// Reads image files (any format the `image` crate decodes; colour is converted to luma).
#[derive(Debug, Clone, Copy, Default)]
pub struct FileImages;

impl ImageSource for FileImages {
    fn load(&self, _index: usize, file: &Path) -> Result<image::GrayImage, ImageError> {
        image::open(file).map(|i| i.to_luma8()).map_err(|e| ImageError {
            file: file.to_path_buf(),
            reason: e.to_string(),
        })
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
