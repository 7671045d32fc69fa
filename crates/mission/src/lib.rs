//! placeholder, replaced by the mission issue
