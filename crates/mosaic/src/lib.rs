//! placeholder, replaced by the mosaic issue
