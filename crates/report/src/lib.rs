//! What the customer reads after a dive: the self-contained HTML dive report ([`html`], with its plots
//! drawn as inline SVG by [`svg`]), gathered from the dive folder by [`dive`]. The mussels are counted
//! by the `targets` crate; the report only shows its figures.
//!
//! Key decision: the report is one HTML file with every plot as inline SVG and the mosaic preview as an
//! embedded PNG, no script or style fetched from anywhere, so it opens offline on a boat and can be mailed.
//! SVG is written by hand here because the plotting crates of Rust either need a font stack (plotters'
//! bitmap back-ends) or produce SVG no smaller than these few primitives; we need axes, lines, points,
//! bands and bars, nothing more.
#![deny(missing_docs)]

pub mod dive;
pub mod html;
pub mod mosaic_quality;
pub mod svg;
