//! placeholder, replaced by the sim issue
