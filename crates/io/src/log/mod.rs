//! The dive log: every message of a dive, on one clock, in one MCAP file (paper §3.1).
//!
//! `docs/dive-format.md` is the specification of the file; this module writes and reads it.
//!
//! - [`DiveWriter`] streams messages into `DIVE/log.mcap` with bounded memory: uncompressed chunks
//!   of at most [`WriteConfig::chunk_size_bytes`], each with a CRC, and a summary (chunk index,
//!   statistics) at the end.
//! - [`DiveReader`] opens a log, verifies every chunk, and streams the messages in time order across
//!   channels (a k-way merge over chunks, holding only the chunks that overlap in time), or in file
//!   order, optionally for some channels only.
//! - Damage (a cut anywhere, flipped bytes) never aborts a read: everything intact is recovered and a
//!   [`RecoveryReport`] says what was lost and where.
//! - [`LogStats`] is what `inspecsub log info` prints; [`export_csv`] writes one CSV per channel.
//! - [`foxglove`]: Foxglove's well-known channels that the writer adds beside ours (GPS and vehicle
//!   fixes on the map, camera frames, the frame tree, mission lines), and `nav.mcap`.

mod error;
mod export;
mod format;
pub mod foxglove;
mod reader;
mod stats;
mod writer;

pub use error::DiveError;
pub use export::{ExportSummary, export_csv, flatten_message};
pub use foxglove::FoxgloveConfig;
pub use reader::{ChannelInfo, Damage, DamageKind, DiveReader, Messages, RecoveryReport, read_dive_messages};
pub use stats::{ChannelStats, Gap, LogStats, TimeStep};
pub use writer::{DiveSummary, DiveWriter, WriteConfig};

// The dive folder's file names belong to the folder (`crate::folder`, their one owner); the log's
// modules use them from there.
pub use crate::folder::{IMAGES_DIR, INFO_FILE, LOG_FILE, NAV_LOG_FILE};

/// MCAP profile written in the header record.
pub(crate) const PROFILE: &str = "inspecsub";
/// Name of the MCAP metadata record that holds the [`types::DiveInfo`].
pub(crate) const INFO_METADATA: &str = "inspecsub.dive";
/// Message encoding of every channel.
pub(crate) const MESSAGE_ENCODING: &str = "json";
/// Schema encoding of every channel.
pub(crate) const SCHEMA_ENCODING: &str = "jsonschema";
