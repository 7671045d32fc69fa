//! The dive folder (paper §3.1): its files' paths and typed readers and writers, the MCAP dive log, CSV
//! export, and imports of real device captures.
//!
//! A dive is a folder (`docs/dive-format.md`): `log.mcap` holds every message of the dive on one
//! clock, `images/` the pictures its image events name, and each offline step writes its output
//! beside them. The paper's logging layer (§3.1) records every sensor and actuator message with the
//! time of the one synchronised clock; this crate is that log, read back for the offline steps.
//!
//! Key decision: the log is MCAP with JSON messages and JSON Schema, one channel per sensor and per
//! truth stream, written in small uncompressed chunks with a CRC each. MCAP is what Foxglove and the
//! ROS 2 tools open, so a user can look at a dive in tools that never heard of us; uncompressed CRC'd
//! chunks make damage local: a cut file keeps every complete message before the cut, a flipped byte
//! costs one chunk, and the reader reports exactly what was lost and where.
#![deny(missing_docs)]

pub mod folder;
pub mod import;
pub mod log;

pub use folder::{DiveFolder, FolderError};

pub use log::{
    DiveError, DiveReader, DiveSummary, DiveWriter, LogStats, RecoveryReport, WriteConfig, export_csv,
    read_dive_messages,
};
