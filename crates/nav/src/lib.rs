//! placeholder, replaced by the nav issue
