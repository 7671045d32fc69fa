//! The integration tests of `inspecsub-mosaic`, one module per subject, in one test binary: a file of its
//! own under `tests/` would be a binary of its own, linking the whole dependency tree again (issue 22: CI
//! time). Run one subject with `cargo test -p inspecsub-mosaic --test mosaic_tests SUBJECT::`.

#[path = "common/acfr.rs"]
mod acfr;
mod reg_common;
#[path = "common/small_camera.rs"]
mod small_camera;

mod blend_colour;
mod blend_poisson;
mod blend_relief;
mod blend_seams;
mod geotiff_georef;
mod gis_layers;
mod pipeline_user_data;
mod real_frames;
mod real_frames_colour;
mod real_lens;
mod real_pairs;
mod reg_faint;
mod reg_global;
mod reg_pair;
mod self_calibration;
mod truth_check;
mod unnavigated;
mod video;
