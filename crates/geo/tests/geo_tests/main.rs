//! The integration tests of `inspecsub-geo`, one module per subject, in one test binary: a file of its own
//! under `tests/` would be a binary of its own, linking the whole dependency tree again (issue 22:
//! CI time). Run one subject with `cargo test -p inspecsub-geo --test geo_tests SUBJECT::`.

mod cog_float32;
mod cog_rgb;
mod geotiff;
mod geotiff_gdal;
