use super::foxglove::{Bridge, Channels, FoxgloveConfig};
use super::{
    DiveError, IMAGES_DIR, INFO_FILE, INFO_METADATA, LOG_FILE, MESSAGE_ENCODING, PROFILE, SCHEMA_ENCODING,
};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use types::{DiveInfo, Message};

/// How a dive log is written.
#[derive(Debug, Clone, PartialEq)]
pub struct WriteConfig {
    /// A chunk is closed once its records pass this many bytes, so the writer holds at most about
    /// this much (plus one message) and a damaged chunk loses at most this much. Bytes; default
    /// 256 KiB (about 1 700 small messages).
    pub chunk_size_bytes: u64,
}

impl Default for WriteConfig {
    fn default() -> Self {
        WriteConfig {
            chunk_size_bytes: 256 * 1024,
        }
    }
}

/// What a finished log holds.
#[derive(Debug, Clone, PartialEq)]
pub struct DiveSummary {
    /// The log file.
    pub log: PathBuf,
    /// Messages written.
    pub message_count: u64,
    /// Messages per channel (ours).
    pub channel_counts: BTreeMap<String, u64>,
    /// Messages per Foxglove topic (the copies beside ours, see [`super::foxglove`]).
    pub foxglove_counts: BTreeMap<String, u64>,
    /// Earliest and latest message time on the dive clock, s (None when empty).
    pub time_range: Option<(f64, f64)>,
    /// Size of the log file, bytes.
    pub bytes: u64,
}

#[derive(Debug, Clone, Copy)]
struct ChannelSlot {
    id: u16,
    sequence: u32,
    count: u64,
}

/// Streams messages into a dive folder's `log.mcap` (see `docs/dive-format.md`).
///
/// Memory stays bounded by the chunk size: records go to the file as they come, a chunk is closed
/// once it passes [`WriteConfig::chunk_size_bytes`], and only the small chunk index is kept for the
/// summary. Messages may arrive in any time order; the reader sorts them.
pub struct DiveWriter {
    log: PathBuf,
    mcap: Option<mcap::Writer<BufWriter<File>>>,
    start_ns: i128,
    start_unix_s: f64,
    /// One slot per entry of `Message::CHANNELS`, filled on the channel's first message.
    channels: Vec<Option<ChannelSlot>>,
    message_count: u64,
    time_range: Option<(f64, f64)>,
    /// The Foxglove copies, unless turned off.
    foxglove: Option<(Bridge, Channels)>,
}

impl DiveWriter {
    /// Creates the dive folder (and its `images/`) if needed and starts its log, replacing any
    /// previous `log.mcap` and `dive.toml` there. The log gets Foxglove's channels beside ours, with
    /// [`FoxgloveConfig::default`].
    pub fn create(dir: &Path, info: &DiveInfo) -> Result<DiveWriter, DiveError> {
        Self::create_with(dir, info, &WriteConfig::default())
    }

    /// [`DiveWriter::create`] with explicit settings.
    pub fn create_with(dir: &Path, info: &DiveInfo, config: &WriteConfig) -> Result<DiveWriter, DiveError> {
        Self::create_with_foxglove(dir, info, config, &FoxgloveConfig::default())
    }

    /// [`DiveWriter::create`] with explicit settings for the log and for its Foxglove channels.
    pub fn create_with_foxglove(
        dir: &Path,
        info: &DiveInfo,
        config: &WriteConfig,
        foxglove: &FoxgloveConfig,
    ) -> Result<DiveWriter, DiveError> {
        check_info(dir, info)?;
        std::fs::create_dir_all(dir.join(IMAGES_DIR)).map_err(DiveError::io(dir))?;
        let info_toml = toml::to_string(info).map_err(|e| DiveError::InvalidInfo {
            path: dir.to_path_buf(),
            field: "(all)",
            reason: e.to_string(),
        })?;
        let info_path = dir.join(INFO_FILE);
        crate::folder::write_atomic(&info_path, info_toml.as_bytes())?;

        let log = dir.join(LOG_FILE);
        let file = File::create(&log).map_err(DiveError::io(&log))?;
        let mcap_err = |source| DiveError::Mcap {
            path: log.clone(),
            source,
        };
        let mut mcap = mcap::WriteOptions::new()
            .profile(PROFILE)
            .compression(None)
            // Chunks are closed by size here, and by `flush`; see WriteConfig.
            .chunk_size(Some(config.chunk_size_bytes.max(1)))
            .create(BufWriter::with_capacity(64 * 1024, file))
            .map_err(mcap_err)?;
        let info_json = serde_json::to_string(info).map_err(|e| DiveError::InvalidInfo {
            path: dir.to_path_buf(),
            field: "(all)",
            reason: e.to_string(),
        })?;
        let metadata = mcap::records::Metadata {
            name: INFO_METADATA.to_string(),
            metadata: BTreeMap::from([
                (
                    "crc32".to_string(),
                    format!("{:08x}", crc32fast::hash(info_json.as_bytes())),
                ),
                ("dive_info".to_string(), info_json),
                ("format".to_string(), "inspecsub-dive 1".to_string()),
                // Fixed channel ids, stated up front: messages stay decodable even when damage
                // takes the chunk that defined their channel and there is no summary.
                ("channel_ids".to_string(), channel_ids_json()),
            ]),
        };
        mcap.write_metadata(&metadata).map_err(mcap_err)?;
        mcap.flush().map_err(mcap_err)?;
        let foxglove = foxglove.enabled.then(|| {
            (
                Bridge::new(foxglove.clone(), info, dir, &log),
                Channels::default(),
            )
        });
        Ok(DiveWriter {
            foxglove,
            start_ns: (info.start_unix_s * 1e9).round() as i128,
            start_unix_s: info.start_unix_s,
            mcap: Some(mcap),
            log,
            channels: vec![None; Message::CHANNELS.len()],
            message_count: 0,
            time_range: None,
        })
    }

    /// The log file being written.
    pub fn log_path(&self) -> &Path {
        &self.log
    }

    /// Messages written so far.
    pub fn message_count(&self) -> u64 {
        self.message_count
    }

    /// Appends one message. Rejects NaN and infinite values, naming the channel and the field.
    pub fn write(&mut self, msg: &Message) -> Result<(), DiveError> {
        let channel = msg.channel();
        msg.check_finite().map_err(|source| DiveError::NonFinite {
            path: self.log.clone(),
            index: self.message_count,
            source,
        })?;
        let time = msg.time();
        let ns = self.start_ns + (time * 1e9).round() as i128;
        let log_time = u64::try_from(ns).map_err(|_| DiveError::TimeOutOfRange {
            path: self.log.clone(),
            channel,
            time,
            start_unix_s: self.start_unix_s,
        })?;
        let data = msg.to_json().map_err(|e| DiveError::Encode {
            path: self.log.clone(),
            channel,
            reason: e.to_string(),
        })?;
        // The copies first: a message whose copy fails (a picture that does not decode) is not
        // stored half.
        let copies = match &mut self.foxglove {
            Some((bridge, _)) => bridge.translate(msg, log_time)?,
            None => Vec::new(),
        };
        let slot = self.slot(channel)?;
        let header = mcap::records::MessageHeader {
            channel_id: slot.id,
            sequence: slot.sequence,
            log_time,
            publish_time: log_time,
        };
        let mcap = self.mcap.as_mut().expect("writer is open until finish");
        mcap.write_to_known_channel(&header, &data)
            .map_err(|source| DiveError::Mcap {
                path: self.log.clone(),
                source,
            })?;
        if let Some((_, channels)) = &mut self.foxglove {
            for copy in &copies {
                channels.write(mcap, copy, log_time, &self.log)?;
            }
        }
        let index = channel_index(channel);
        let slot = self.channels[index].as_mut().expect("slot was just filled");
        slot.sequence = slot.sequence.wrapping_add(1);
        slot.count += 1;
        self.message_count += 1;
        self.time_range = Some(match self.time_range {
            None => (time, time),
            Some((a, b)) => (a.min(time), b.max(time)),
        });
        Ok(())
    }

    /// Closes the current chunk and pushes it to the operating system, so that a crash loses
    /// nothing written before. A live logger calls this every few seconds.
    pub fn flush(&mut self) -> Result<(), DiveError> {
        let mcap = self.mcap.as_mut().expect("writer is open until finish");
        mcap.flush().map_err(|source| DiveError::Mcap {
            path: self.log.clone(),
            source,
        })
    }

    /// Writes the summary (chunk index, statistics) and the footer, and syncs the file to disk.
    pub fn finish(mut self) -> Result<DiveSummary, DiveError> {
        let mut mcap = self.mcap.take().expect("writer is open until finish");
        mcap.finish().map_err(|source| DiveError::Mcap {
            path: self.log.clone(),
            source,
        })?;
        let file = mcap.into_inner().into_inner().map_err(|e| DiveError::Io {
            path: self.log.clone(),
            source: e.into_error(),
        })?;
        file.sync_all().map_err(DiveError::io(&self.log))?;
        let bytes = file.metadata().map_err(DiveError::io(&self.log))?.len();
        let channel_counts = Message::CHANNELS
            .iter()
            .zip(&self.channels)
            .filter_map(|(name, slot)| slot.map(|s| (name.to_string(), s.count)))
            .collect();
        Ok(DiveSummary {
            log: self.log.clone(),
            message_count: self.message_count,
            channel_counts,
            foxglove_counts: self
                .foxglove
                .as_ref()
                .map(|(_, c)| c.counts())
                .unwrap_or_default(),
            time_range: self.time_range,
            bytes,
        })
    }

    /// The channel's slot, registering its schema and channel on first use.
    fn slot(&mut self, channel: &'static str) -> Result<ChannelSlot, DiveError> {
        let index = channel_index(channel);
        if let Some(slot) = self.channels[index] {
            return Ok(slot);
        }
        let log = &self.log;
        let mcap_err = |source| DiveError::Mcap {
            path: log.clone(),
            source,
        };
        let mcap = self.mcap.as_mut().expect("writer is open until finish");
        let schema = Message::json_schema(channel).expect("every channel has a schema");
        let schema = serde_json::to_vec(&schema).map_err(|e| DiveError::Encode {
            path: log.clone(),
            channel,
            reason: e.to_string(),
        })?;
        let name = Message::schema_name(channel).expect("every channel has a schema name");
        // Definitions get a chunk of their own, so that damage to a chunk of messages never takes
        // the definitions of later messages with it (the summary repeats them, but a cut file has
        // no summary).
        mcap.flush().map_err(mcap_err)?;
        let schema_id = mcap
            .add_schema(name, SCHEMA_ENCODING, &schema)
            .map_err(mcap_err)?;
        let id = mcap
            .add_channel_with_id(
                channel_id(index),
                schema_id,
                channel,
                MESSAGE_ENCODING,
                &BTreeMap::new(),
            )
            .map_err(mcap_err)?;
        mcap.flush().map_err(mcap_err)?;
        let slot = ChannelSlot {
            id,
            sequence: 0,
            count: 0,
        };
        self.channels[index] = Some(slot);
        Ok(slot)
    }
}

impl Drop for DiveWriter {
    /// A writer dropped without `finish` (an error path, a panic) still closes its log properly;
    /// errors are lost here, which is why `finish` exists.
    fn drop(&mut self) {
        if let Some(mut mcap) = self.mcap.take() {
            let _ = mcap.finish();
        }
    }
}

/// The MCAP channel id of `Message::CHANNELS[index]`.
fn channel_id(index: usize) -> u16 {
    index as u16 + 1
}

/// `{"dvl": 1, "depth": 2, …}`: the channel ids this writer uses.
fn channel_ids_json() -> String {
    let ids: BTreeMap<&str, u16> = Message::CHANNELS
        .iter()
        .enumerate()
        .map(|(i, c)| (*c, channel_id(i)))
        .collect();
    serde_json::to_string(&ids).expect("a map of strings to numbers serialises")
}

fn channel_index(channel: &str) -> usize {
    Message::CHANNELS
        .iter()
        .position(|c| *c == channel)
        .expect("Message::channel() returns one of Message::CHANNELS")
}

fn check_info(dir: &Path, info: &DiveInfo) -> Result<(), DiveError> {
    let bad = |field, reason: String| {
        Err(DiveError::InvalidInfo {
            path: dir.to_path_buf(),
            field,
            reason,
        })
    };
    let o = &info.origin;
    for (field, v) in [
        ("origin.latitude_deg", o.latitude_deg),
        ("origin.longitude_deg", o.longitude_deg),
        ("origin.height_m", o.height_m),
        ("start_unix_s", info.start_unix_s),
    ] {
        if !v.is_finite() {
            return bad(field, format!("{v} is not a finite number"));
        }
    }
    if !(-90.0..=90.0).contains(&o.latitude_deg) {
        return bad(
            "origin.latitude_deg",
            format!("{} is outside [-90, 90]", o.latitude_deg),
        );
    }
    if !(-180.0..=360.0).contains(&o.longitude_deg) {
        return bad(
            "origin.longitude_deg",
            format!("{} is outside [-180, 360]", o.longitude_deg),
        );
    }
    if !(0.0..=1.8e10).contains(&info.start_unix_s) {
        return bad(
            "start_unix_s",
            format!(
                "{} is outside the range of MCAP times (1970 to 2540)",
                info.start_unix_s
            ),
        );
    }
    Ok(())
}
