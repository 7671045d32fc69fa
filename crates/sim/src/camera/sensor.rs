//! The sensor: vignetting, exposure, photon (shot) and read noise, 8-bit quantisation.

use image::GrayImage;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

use super::{LinearImage, SensorConfig};

/// Converts radiances to grey levels. Each row draws its noise from its own ChaCha8 stream of `seed`, so
/// the bytes are the same whatever the number of threads.
pub fn expose(lin: &LinearImage, vignette: &[f32], s: &SensorConfig, seed: u64) -> GrayImage {
    let (w, h) = (lin.width, lin.height);
    let k = (s.exposure_s * s.responsivity_e) as f32;
    let inv_gain = (1.0 / s.electrons_per_dn) as f32;
    let read2 = (s.read_noise_e * s.read_noise_e) as f32;
    let black = s.black_level_dn as f32;
    let mut buf = vec![0u8; w * h];
    buf.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(v as u64);
        for (u, px) in row.iter_mut().enumerate() {
            let i = v * w + u;
            let mut e = (lin.signal[i] + lin.veil[i]) * vignette[i] * k;
            if s.noise {
                let z: f32 = StandardNormal.sample(&mut rng);
                e += z * (e.max(0.0) + read2).sqrt();
            }
            *px = (black + e * inv_gain).round().clamp(0.0, 255.0) as u8;
        }
    });
    GrayImage::from_raw(w as u32, h as u32, buf).expect("buffer sized to the image")
}
