//! The sensor: vignetting, exposure, photon (shot) and read noise, 8-bit quantisation.

use image::GrayImage;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

use super::{LinearImage, SensorConfig};

/// The largest electrons-per-radiance factor that keeps the frame's metered highlights (99th percentile
/// of the noise-free signal on a sparse grid of pixels, as a camera's metering does) at the target level.
fn auto_exposure_gain(lin: &LinearImage, vignette: &[f32], s: &SensorConfig) -> f32 {
    const STRIDE: usize = 4;
    let (w, h) = (lin.width, lin.height);
    let mut metered: Vec<f32> = (0..h)
        .step_by(STRIDE)
        .flat_map(|v| (0..w).step_by(STRIDE).map(move |u| v * w + u))
        .map(|i| (lin.signal[i] + lin.veil[i]) * vignette[i])
        .filter(|x| x.is_finite())
        .collect();
    if metered.is_empty() {
        return f32::INFINITY;
    }
    let n = ((metered.len() - 1) as f64 * 0.99).round() as usize;
    let (_, p99, _) = metered.select_nth_unstable_by(n, f32::total_cmp);
    let full_e = ((s.auto_exposure_target_dn - s.black_level_dn) * s.electrons_per_dn) as f32;
    if *p99 > 0.0 { full_e / *p99 } else { f32::INFINITY }
}

/// Converts radiances to grey levels; returns the picture and the exposure time it was taken with, s
/// (the configured one, or shorter under automatic exposure). Each row draws its noise from its own
/// ChaCha8 stream of `seed`, so the bytes are the same whatever the number of threads.
pub fn expose(lin: &LinearImage, vignette: &[f32], s: &SensorConfig, seed: u64) -> (GrayImage, f64) {
    let (w, h) = (lin.width, lin.height);
    let mut k = (s.exposure_s * s.responsivity_e) as f32;
    let mut exposure_s = s.exposure_s;
    if s.auto_exposure {
        let cap = auto_exposure_gain(lin, vignette, s);
        if cap < k {
            k = cap;
            exposure_s = if s.responsivity_e > 0.0 {
                k as f64 / s.responsivity_e
            } else {
                s.exposure_s
            };
        }
    }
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
            // Rounded by adding a half and truncating: the value is clamped non-negative first, and
            // `round` is a library call on baseline x86-64.
            *px = ((black + e * inv_gain).clamp(0.0, 255.0) + 0.5) as u8;
        }
    });
    (
        GrayImage::from_raw(w as u32, h as u32, buf).expect("buffer sized to the image"),
        exposure_s,
    )
}
