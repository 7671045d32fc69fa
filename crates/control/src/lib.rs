//! placeholder, replaced by the control issue
