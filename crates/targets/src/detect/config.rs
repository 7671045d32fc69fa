//! The detector's parameters, its input raster and what it reports.

use serde::{Deserialize, Serialize};

/// Parameters of the detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TargetConfig {
    /// Shortest shell length, m (zebra mussels: adults 1–3 cm).
    pub min_diameter_m: f64,
    /// Longest shell length, m.
    pub max_diameter_m: f64,
    /// Smallest darkening of a shell's core against its surroundings, as a fraction of the local
    /// background brightness (a shell takes away this much of the light at least). Default 0.16: the
    /// water's veil adds light to shell and bottom alike, so in turbid water a black shell on silt shows
    /// only 0.2–0.3 in a raw frame; an absolute contrast cannot tell shells from texture there, the
    /// signal-to-clutter ratio and the outline tests do.
    pub min_contrast: f64,
    /// Smallest darkening in units of the surrounding texture's spread (signal to clutter). Default 3.5:
    /// a square metre holds about 10⁴ shell-sized places, and texture spots 3σ dark are a per-mille event
    /// (tens per m² on grainy silt), 3.5σ ten times rarer.
    pub min_snr: f64,
    /// Largest ratio of the blob's two curvatures (≈ length / width at the detection scale); above it the
    /// dark thing is a line (crack, edge). Default 4.
    pub max_elongation: f64,
    /// Scales per doubling of σ.
    pub scales_per_octave: usize,
    /// Fit the template only over lengths near the candidate's detection scale (semi-axes 1.4–4.2 σ: a
    /// uniform ellipse of aspect 1–3 peaks at σ = a / (2√α)), widened to the whole range when the best
    /// length lies on the window's edge. Several times cheaper on a range of sizes as wide as a raw
    /// frame's (a shell 0.15–0.75 m from the camera); off by default, the mosaic's count fits the whole
    /// range.
    pub fit_near_scale: bool,
    /// Measure the texture's spread (the signal-to-clutter ratio's unit) on the annulus's brighter part,
    /// its 10–30 % quantiles, instead of its 16–50 % ones: the shells of a colony and their dark halos,
    /// which may fill most of a shell's annulus, then do not count as clutter, but more texture passes.
    /// On in the multiview count's frames (where a strength floor and a second view weed the texture
    /// out); off by default, for the mosaic's count, whose one view would keep the texture that passes.
    pub clutter_from_bright_side: bool,
}

impl Default for TargetConfig {
    fn default() -> Self {
        Self {
            min_diameter_m: 0.01,
            max_diameter_m: 0.03,
            min_contrast: 0.16,
            min_snr: 3.5,
            max_elongation: 4.0,
            scales_per_octave: 3,
            fit_near_scale: false,
            clutter_from_bright_side: false,
        }
    }
}

/// Why the detector cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TargetError {
    /// A configuration field is out of range.
    #[error("targets config: `{field}` {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The raster does not describe an image.
    #[error("mosaic raster: {0}")]
    Raster(String),
    /// The raster is too coarse to resolve the shortest shell.
    #[error(
        "the mosaic's {mm_per_pixel:.2} mm/px cannot resolve shells of {min_length_mm:.1} mm (at least 4 px needed)"
    )]
    TooCoarse {
        /// Ground sampling distance, mm.
        mm_per_pixel: f64,
        /// Shortest shell, mm.
        min_length_mm: f64,
    },
}

impl TargetConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), TargetError> {
        let bad = |field: &'static str, reason: &str| {
            Err(TargetError::Config {
                field,
                reason: reason.to_string(),
            })
        };
        if !(self.min_diameter_m.is_finite() && self.min_diameter_m > 0.0) {
            return bad("min_diameter_m", "must be a positive length");
        }
        if !(self.max_diameter_m.is_finite() && self.max_diameter_m >= self.min_diameter_m) {
            return bad("max_diameter_m", "must be finite and not below min_diameter_m");
        }
        if self.max_diameter_m > 40.0 * self.min_diameter_m {
            return bad("max_diameter_m", "must be within 40× min_diameter_m");
        }
        if !(self.min_contrast.is_finite() && (0.0..1.0).contains(&self.min_contrast)) {
            return bad("min_contrast", "must be in [0, 1)");
        }
        if !(self.min_snr.is_finite() && self.min_snr >= 0.0) {
            return bad("min_snr", "must be finite and non-negative");
        }
        if !(self.max_elongation.is_finite() && self.max_elongation >= 1.0) {
            return bad("max_elongation", "must be at least 1");
        }
        if !(1..=8).contains(&self.scales_per_octave) {
            return bad("scales_per_octave", "must be 1–8");
        }
        Ok(())
    }
}

impl Detection {
    /// Evidence that this is a shell (contrast discounted by a soft outline or busy surroundings), the
    /// order in which detections are kept and the ones trusted to find the georeference offset.
    pub fn strength(&self) -> f64 {
        self.contrast * self.sharpness.min(1.0) * self.snr.min(10.0) / 10.0
    }
}

/// A grey raster with its ground resolution; `valid` marks covered pixels (outside is ignored).
#[derive(Debug, Clone, Copy)]
pub struct Raster<'a> {
    /// Row-major intensities.
    pub data: &'a [f32],
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Covered pixels, or `None` when all are.
    pub valid: Option<&'a [bool]>,
    /// Ground sampling distance, m per pixel.
    pub metres_per_pixel: f64,
}

/// One detected shell.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Column of the centre, pixels of the input raster (sub-pixel).
    pub col: f64,
    /// Row of the centre, pixels of the input raster (sub-pixel).
    pub row: f64,
    /// Shell length (long axis of the fitted ellipse), m.
    pub diameter_m: f64,
    /// Shell width (short axis), m.
    pub width_m: f64,
    /// Direction of the long axis in the raster, radians from the +column axis towards +row, in
    /// (−π/2, π/2].
    pub axis_rad: f64,
    /// Darkening of the core against the surroundings, fraction of the local brightness.
    pub contrast: f64,
    /// Darkening over the surrounding texture's spread.
    pub snr: f64,
    /// Sharpness of the outline: the drop of darkening across it over the core's darkening (≈ 1 for a
    /// shell with a crisp edge, ≈ 0.4 for a soft Gaussian-like shadow or stain).
    pub sharpness: f64,
}
