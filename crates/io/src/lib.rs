//! The dive folder (paper §3.1): the MCAP dive log, CSV export, and imports of real device captures.

pub mod import;
