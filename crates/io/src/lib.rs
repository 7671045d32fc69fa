//! placeholder, replaced by the io issue
