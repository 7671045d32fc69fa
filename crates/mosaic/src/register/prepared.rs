//! The prepared images: each photograph undistorted, illumination-normalised and stored 8-bit, with its
//! features, computed once (or read back from the feature cache).

use super::{PoseInput, RegisterConfig};
use crate::MosaicError;
use crate::features::{
    FeatureDetector, FeatureSet, GrayImage, Surf, Undistorter, load_gray, normalise_illumination, read_cache,
    write_cache,
};
use std::path::{Path, PathBuf};

/// A prepared image: illumination-normalised on the undistorted grid (8-bit to keep a long dive in memory),
/// with its features.
#[derive(Debug, Clone)]
pub struct PreparedImage {
    pub(super) width: usize,
    pub(super) height: usize,
    pub(super) pixels: Vec<u8>,
    /// Its features.
    pub features: FeatureSet,
}

impl PreparedImage {
    /// Prepares a raw grey image: undistort (when `undistorter` is given), normalise, detect.
    pub fn new(
        raw: &GrayImage,
        undistorter: Option<&Undistorter>,
        detector: &dyn FeatureDetector,
        cfg: &RegisterConfig,
    ) -> Result<Self, MosaicError> {
        let img = prepare_pixels(raw, undistorter, cfg)?;
        let features = detector.detect(&img);
        Ok(Self::from_parts(&img, features))
    }

    fn from_parts(img: &GrayImage, features: FeatureSet) -> Self {
        let mut pixels = Vec::with_capacity(img.width() * img.height());
        for y in 0..img.height() {
            pixels.extend(
                img.row(y)
                    .iter()
                    .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8),
            );
        }
        Self {
            width: img.width(),
            height: img.height(),
            pixels,
            features,
        }
    }

    /// The prepared pixels as f32 in [0, 1].
    pub fn image(&self) -> GrayImage {
        GrayImage::from_vec(
            self.width,
            self.height,
            self.width,
            self.pixels.iter().map(|&p| p as f32 / 255.0).collect(),
        )
        .expect("w·h pixels")
    }

    /// Width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }
}

fn prepare_pixels(
    raw: &GrayImage,
    undistorter: Option<&Undistorter>,
    cfg: &RegisterConfig,
) -> Result<GrayImage, MosaicError> {
    let und = match undistorter {
        Some(u) => u.apply(raw)?,
        None => raw.clone(),
    };
    Ok(normalise_illumination(&und, &cfg.normalise))
}

/// The cache entry's key: the detector and its settings, the illumination normalisation, the camera
/// (the features are found on the undistorted image), and the SHA-256 of the image file's bytes, so
/// that an image replaced under the same name (or copied with a new time) is never served stale
/// features, and an unchanged one is found again wherever its time stamp says otherwise.
fn cache_key(
    detector: &dyn FeatureDetector,
    cfg: &RegisterConfig,
    camera: &types::CameraModel,
    file: &Path,
) -> Result<String, MosaicError> {
    let content = crate::digest::file_sha256_hex(file).map_err(|e| MosaicError::Image {
        file: file.to_path_buf(),
        reason: e.to_string(),
    })?;
    Ok(format!(
        "{}|{:?}|{}x{} {} {} {} {} {:?}|{content}",
        detector.name(),
        cfg.normalise,
        camera.width,
        camera.height,
        camera.fx,
        camera.fy,
        camera.cx,
        camera.cy,
        camera.distortion()
    ))
}

fn cache_path(dir: &Path, file: &Path) -> PathBuf {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    file.hash(&mut h);
    let stem = file
        .file_stem()
        .map_or_else(|| "image".into(), |s| s.to_string_lossy().into_owned());
    dir.join(format!("{stem}-{:016x}.surf", h.finish()))
}

pub(super) fn prepare_one(
    pose: &PoseInput,
    camera: &types::CameraModel,
    und: Option<&Undistorter>,
    detector: &Surf,
    cfg: &RegisterConfig,
) -> Result<PreparedImage, MosaicError> {
    let raw = load_gray(&pose.file)?;
    if raw.width() != camera.width as usize || raw.height() != camera.height as usize {
        return Err(MosaicError::Image {
            file: pose.file.clone(),
            reason: format!(
                "{}×{} but the camera is {}×{}",
                raw.width(),
                raw.height(),
                camera.width,
                camera.height
            ),
        });
    }
    let img = prepare_pixels(&raw, und, cfg).map_err(|e| MosaicError::Image {
        file: pose.file.clone(),
        reason: e.to_string(),
    })?;
    let (_, std) = raw.mean_std();
    if std < 1e-3 {
        return Err(MosaicError::Image {
            file: pose.file.clone(),
            reason: "no texture (uniform image)".into(),
        });
    }
    let features = match &cfg.cache_dir {
        Some(dir) => {
            let key = cache_key(detector, cfg, camera, &pose.file)?;
            let path = cache_path(dir, &pose.file);
            match read_cache(&path, &key)? {
                Some(f) => f,
                None => {
                    let f = detector.detect(&img);
                    write_cache(&path, &key, &f)?;
                    f
                }
            }
        }
        None => detector.detect(&img),
    };
    Ok(PreparedImage::from_parts(&img, features))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An image rewritten in place with the same size and time stamp keys a new cache entry: the key
    /// follows the bytes, not the file's metadata.
    #[test]
    fn the_cache_key_follows_the_image_bytes_not_its_time_stamp() {
        let dir = std::env::temp_dir().join(format!("inspecsub-cache-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("frame.png");
        let (surf, cfg) = (Surf::new(Default::default()), RegisterConfig::default());
        let camera = types::CameraModel::ictineu_downward();
        std::fs::write(&file, [1u8; 64]).unwrap();
        let stamp = std::fs::metadata(&file).unwrap().modified().unwrap();
        let first = cache_key(&surf, &cfg, &camera, &file).unwrap();
        assert_eq!(first, cache_key(&surf, &cfg, &camera, &file).unwrap());
        std::fs::write(&file, [2u8; 64]).unwrap();
        std::fs::File::options()
            .write(true)
            .open(&file)
            .unwrap()
            .set_modified(stamp)
            .unwrap();
        let second = cache_key(&surf, &cfg, &camera, &file).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_ne!(first, second);
    }
}
