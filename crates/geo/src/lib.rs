//! placeholder, replaced by the geo issue
