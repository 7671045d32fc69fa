//! Colour on real AUV frames (`shared/data/underwater/acfr/`): the mosaic of a run of colour frames is
//! RGB + alpha, and its colour is the frames' — over the whole mosaic and at every frame's centre, where
//! that frame is drawn. The evidence is the frames' own pixels, placed by their own georeference. The
//! check runs on the mosaics `real_frames` makes (one pipeline run per ACFR run serves both).
//!
//! Colour is compared as the mean per-pixel chroma `ln((C + 1) / (Y + 1))` of each channel C to the
//! luma Y, which the luminance's tone stretch leaves alone (a ratio of summed channels would weigh the
//! stretched bright pixels more in the mosaic than in the frames).

use geo::geotiff::{GeoImage, Layout, Samples};
use inspecsub_mosaic as mosaic;

use crate::acfr::inverse;

fn u8_samples(img: &GeoImage) -> &[u8] {
    let Samples::U8(px) = &img.samples else {
        panic!("8-bit samples expected")
    };
    px
}

/// Mean chroma of an image's pixels (alpha > 0 where there is alpha) within `r` pixels of (cx, cy), and
/// how many.
fn window_chroma(img: &GeoImage, cx: f64, cy: f64, r: f64) -> ([f64; 3], usize) {
    let ch = img.layout.channels();
    let px = u8_samples(img);
    let (mut sum, mut n) = ([0.0f64; 3], 0usize);
    let (x0, x1) = (
        (cx - r).floor().max(0.0) as usize,
        ((cx + r).ceil() as usize).min(img.width),
    );
    let (y0, y1) = (
        (cy - r).floor().max(0.0) as usize,
        ((cy + r).ceil() as usize).min(img.height),
    );
    for y in y0..y1 {
        for x in x0..x1 {
            let p = &px[(y * img.width + x) * ch..(y * img.width + x + 1) * ch];
            if ch == 4 && p[3] == 0 {
                continue;
            }
            let luma = 0.2126 * p[0] as f64 + 0.7152 * p[1] as f64 + 0.0722 * p[2] as f64;
            for c in 0..3 {
                sum[c] += ((p[c] as f64 + 1.0) / (luma + 1.0)).ln();
            }
            n += 1;
        }
    }
    (sum.map(|s| s / n.max(1) as f64), n)
}

fn worst(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|c| (a[c] - b[c]).abs()).fold(0.0, f64::max)
}

/// How a run's colour mosaic compares with its frames.
pub struct ColourCheck {
    /// What failed, if anything.
    pub failure: Option<String>,
    /// How far the frames' mean chroma is from grey: what a grey mosaic would miss by.
    pub cast: f64,
}

/// The colour checks on the mosaic `out` that the pipeline made from `frames` (RGB) with `products`.
pub fn check(
    name: &str,
    frames: &[GeoImage],
    out: &std::path::Path,
    products: &mosaic::pipeline::Products,
) -> ColourCheck {
    assert!(
        frames.iter().all(|f| f.layout == Layout::Rgb),
        "{name}: the frames are RGB"
    );
    let colour = products.report.blend.colour.clone().expect("colour statistics");
    let m = geo::geotiff::read(out).unwrap();
    assert_eq!(m.layout, Layout::Rgba, "{name}: the mosaic is RGB + alpha");
    let png = image::open(out.with_extension("png")).unwrap();
    assert_eq!(
        png.color(),
        image::ColorType::Rgba8,
        "{name}: the preview is RGBA"
    );

    // The whole mosaic against all the frames.
    let whole = |img: &GeoImage| window_chroma(img, 0.0, 0.0, 1e9).0;
    let want = frames.iter().map(whole).fold([0.0; 3], |a, s| {
        std::array::from_fn(|c| a[c] + s[c] / frames.len() as f64)
    });
    let got = whole(&m);
    let global = worst(want, got);

    // At each frame's centre: a 40 cm window of the mosaic against the same ground in the frame (the
    // window outgrows the registration's departures from the frames' own georeference).
    let to_mosaic = inverse(&m.georef.transform);
    let mosaic_px = m.georef.transform.north_up_pixel_m().unwrap();
    let (mut worst_centre, mut spread) = (0.0f64, 0.0f64);
    for f in frames {
        let (cu, cv) = (f.width as f64 / 2.0, f.height as f64 / 2.0);
        let (x, y) = f.georef.transform.apply(cu, cv);
        let (mx, my) = to_mosaic(x, y);
        let c = f.georef.transform.0;
        let frame_px = (c[1] * c[5] - c[2] * c[4]).abs().sqrt();
        let (mc, mn) = window_chroma(&m, mx, my, 0.2 / mosaic_px);
        let (fc, _) = window_chroma(f, cu, cv, 0.2 / frame_px);
        assert!(mn > 100, "{name}: the mosaic draws a frame's centre");
        worst_centre = worst_centre.max(worst(fc, mc));
        // How far the frame's centre is from grey (chroma 0): what a grey mosaic would miss by.
        spread = spread.max(worst(fc, [0.0; 3]));
    }
    println!(
        "{name}: chroma frames {want:.4?} mosaic {got:.4?} (worst {global:.4}); frame centres: worst {worst_centre:.4}, \
         {spread:.3} from grey; gains up to {:.4}; overlaps' chroma RMS {:.4} -> {:.4}",
        colour.max_gain, colour.overlap_chroma_rms_before, colour.overlap_chroma_rms_after
    );
    // At a frame's centre the mosaic shows that frame, moved by its balance gain; over the whole
    // mosaic the gains average out (their weighted mean is zero); the balance must take most of
    // the overlaps' colour difference away.
    let failed = global > 0.02
        || worst_centre > colour.max_gain + 0.05
        || colour.overlap_chroma_rms_after > 0.5 * colour.overlap_chroma_rms_before;
    ColourCheck {
        failure: failed.then(|| {
            format!("{name}: global {global:.4}, centre {worst_centre:.4}, spread {spread:.3}, {colour:?}")
        }),
        cast: worst(want, [0.0; 3]),
    }
}
