use super::format::{self, MAGIC, RECORD_HEAD, op};
use super::{DiveError, INFO_FILE, INFO_METADATA, LOG_FILE, MESSAGE_ENCODING};
use mcap::sans_io::indexed_reader::{IndexedReadEvent, IndexedReader, IndexedReaderOptions, ReadOrder};
use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use types::{DiveInfo, Message};

/// A chunk record larger than this is taken for a damaged length field (our chunks are ~256 KiB).
const MAX_CHUNK_BYTES: u64 = 1 << 30;
/// The resynchronising scan reads the file in windows of this size.
const SCAN_WINDOW: usize = 1 << 20;

/// What kind of damage the scanner met.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DamageKind {
    /// The file does not start with the MCAP magic.
    BadMagic,
    /// The file ends inside a record: it was cut (a crash, a full disk, an interrupted copy).
    Truncated,
    /// Bytes that do not parse as records; the scanner skipped to the next intact chunk.
    Unreadable,
    /// A chunk whose records do not match its CRC: some bytes inside it changed.
    ChunkCrc,
    /// Something this reader does not read (a chunk compression codec, messages outside chunks).
    Unsupported(String),
    /// No usable summary at the end of the file (cut, or its CRC fails): other tools cannot seek in
    /// it. No data is lost by this alone; the index is rebuilt by scanning.
    Summary,
    /// A chunk header disagrees with the records it holds; the verified records were kept.
    ChunkHeader,
    /// The dive info stored in the log is lost; it was taken from `dive.toml`.
    Info,
    /// Messages on a channel whose definition is lost cannot be decoded.
    UndefinedChannel(u16),
}

/// One place where the log is damaged.
#[derive(Debug, Clone, PartialEq)]
pub struct Damage {
    /// First damaged byte (file offset).
    pub offset: u64,
    /// End of the damaged range, when known (exclusive).
    pub end: Option<u64>,
    /// Which record: e.g. `chunk #3 (record at byte 81234)`.
    pub place: String,
    /// What is wrong.
    pub kind: DamageKind,
    /// Messages known to be lost here (None: unknown).
    pub messages_lost: Option<u64>,
    /// Messages recovered from inside the damaged record (a cut chunk's complete messages).
    pub messages_salvaged: u64,
    /// The dive times (s) of the last intact message before this place and of the first after it: what
    /// was lost here lies between them (None: no intact message on that side). Taken from the intact
    /// chunks around the damage, not from the damaged record's own header, which may be wrong too.
    pub between_s: (Option<f64>, Option<f64>),
}

/// What a damaged log lost and where.
#[derive(Debug, Clone, PartialEq)]
pub struct RecoveryReport {
    /// The log file.
    pub log: PathBuf,
    /// Its size, bytes.
    pub file_len: u64,
    /// Messages that can be read, on every channel (ours decoded, other tools' counted).
    pub messages_recovered: u64,
    /// Messages the file's statistics say it held, when its summary survived.
    pub messages_expected: Option<u64>,
    /// Every damaged place, in file order.
    pub damage: Vec<Damage>,
}

impl RecoveryReport {
    /// Messages lost in all, when the summary survived to say how many there were.
    pub fn messages_lost(&self) -> Option<u64> {
        self.messages_expected
            .map(|n| n.saturating_sub(self.messages_recovered))
    }
}

impl fmt::Display for RecoveryReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: damaged log ({} bytes): {} messages recovered",
            self.log.display(),
            self.file_len,
            self.messages_recovered
        )?;
        match self.messages_lost() {
            Some(n) => write!(f, ", {n} lost")?,
            None => write!(f, ", an unknown number lost (no summary to count them)")?,
        }
        for d in &self.damage {
            write!(f, "\n  byte {}", d.offset)?;
            if let Some(end) = d.end {
                write!(f, "..{end}")?;
            }
            write!(f, ", {}: ", d.place)?;
            match &d.kind {
                DamageKind::BadMagic => write!(f, "not an MCAP magic")?,
                DamageKind::Truncated => write!(f, "the file ends inside this record")?,
                DamageKind::Unreadable => write!(f, "unreadable bytes, skipped")?,
                DamageKind::ChunkCrc => write!(f, "CRC mismatch, chunk dropped")?,
                DamageKind::Unsupported(what) => write!(f, "{what} not supported")?,
                DamageKind::Summary => write!(f, "summary missing or corrupt (index rebuilt by scanning)")?,
                DamageKind::ChunkHeader => {
                    write!(f, "chunk header disagrees with its records (records kept)")?
                }
                DamageKind::Info => write!(f, "dive info lost, taken from {INFO_FILE}")?,
                DamageKind::UndefinedChannel(id) => write!(f, "messages on undefined channel id {id}")?,
            }
            if d.messages_salvaged > 0 {
                write!(f, "; {} messages salvaged", d.messages_salvaged)?;
            }
            if let Some(n) = d.messages_lost {
                write!(f, "; {n} messages lost")?;
            }
            match d.between_s {
                (Some(a), Some(b)) => write!(f, "; lost messages lie between {a:.3} s and {b:.3} s")?,
                (Some(a), None) => write!(f, "; nothing after {a:.3} s was read")?,
                (None, Some(b)) => write!(f, "; nothing before {b:.3} s was read")?,
                (None, None) => {}
            }
        }
        Ok(())
    }
}

/// One channel of a log.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelInfo {
    /// Topic (one of `types::Message::CHANNELS` for channels we decode).
    pub topic: String,
    /// Schema name, e.g. `inspecsub.Depth`.
    pub schema_name: String,
    /// Messages that can be read.
    pub message_count: u64,
    /// False for a channel this program does not know (another tool wrote it); its messages are
    /// counted but not decoded.
    pub known: bool,
}

/// A chunk the scanner found intact (or the complete-records prefix of a cut one).
#[derive(Debug, Clone)]
struct ChunkEntry {
    record_offset: u64,
    /// File offset and length of the records to hand to the merge.
    data_offset: u64,
    data_len: u64,
    /// CRC the records must match again when they are read (None: salvaged, nothing to check).
    crc: Option<u32>,
    start_ns: u64,
    end_ns: u64,
    /// Channel ids present, for skipping chunks in per-channel reads.
    channel_ids: Vec<u16>,
}

#[derive(Debug, Clone)]
struct ChannelDef {
    topic: String,
    schema_id: u16,
    encoding: String,
}

/// The dive times of the last intact message before `d` and the first after it (see
/// [`Damage::between_s`]).
fn intact_times_around(chunks: &[ChunkEntry], d: &Damage, start_unix_s: f64) -> (Option<f64>, Option<f64>) {
    // The writer's clock: log time = round(start_unix_s·1e9) + round(t·1e9) ns.
    let start_ns = (start_unix_s * 1e9).round() as i128;
    let dive_s = |ns: u64| (i128::from(ns) - start_ns) as f64 * 1e-9;
    let end = d.end.unwrap_or(d.offset + 1);
    let before = chunks
        .iter()
        // A cut chunk's salvaged prefix starts at the damage's own offset and counts as before it.
        .filter(|c| c.record_offset <= d.offset)
        .map(|c| c.end_ns)
        .max();
    let after = chunks
        .iter()
        .filter(|c| c.record_offset > d.offset && c.record_offset >= end)
        .map(|c| c.start_ns)
        .min();
    (before.map(dive_s), after.map(dive_s))
}

/// An opened dive log: its info, its channels, and what (if anything) was lost.
///
/// `open` reads the whole file once to verify every chunk's CRC and to index it, so that the
/// [`RecoveryReport`] is complete before the first message is read. Reading the messages reads the
/// chunks again, in time order, holding only the chunks that overlap in time.
pub struct DiveReader {
    log: PathBuf,
    info: DiveInfo,
    chunks: Vec<ChunkEntry>,
    channels: BTreeMap<u16, ChannelDef>,
    schema_names: HashMap<u16, String>,
    counts: BTreeMap<u16, u64>,
    recovery: Option<RecoveryReport>,
}

impl DiveReader {
    /// Opens a dive folder (or a `log.mcap` file directly).
    pub fn open(dir: &Path) -> Result<DiveReader, DiveError> {
        let (dir, log) = if dir.is_file() {
            (
                dir.parent().unwrap_or(Path::new(".")).to_path_buf(),
                dir.to_path_buf(),
            )
        } else {
            (dir.to_path_buf(), dir.join(LOG_FILE))
        };
        if !log.is_file() {
            return Err(DiveError::NoLog { path: dir });
        }
        let mut file = File::open(&log).map_err(DiveError::io(&log))?;
        let scan = Scanner::new(&log, &mut file)?.run()?;
        let mut damage = scan.damage;
        let info = match scan.info {
            Some(info) => info,
            None => {
                let toml_path = dir.join(INFO_FILE);
                let from_toml = std::fs::read_to_string(&toml_path)
                    .map_err(|e| e.to_string())
                    .and_then(|s| toml::from_str::<DiveInfo>(&s).map_err(|e| e.to_string()));
                match from_toml {
                    Ok(info) => {
                        damage.insert(
                            0,
                            Damage {
                                offset: 0,
                                end: None,
                                place: format!("metadata record `{INFO_METADATA}`"),
                                kind: DamageKind::Info,
                                messages_lost: Some(0),
                                messages_salvaged: 0,
                                between_s: (None, None),
                            },
                        );
                        info
                    }
                    Err(e) => {
                        return Err(DiveError::NoInfo {
                            path: dir,
                            reason: format!(
                                "the log holds no intact `{INFO_METADATA}` metadata record, and {}: {e}",
                                toml_path.display()
                            ),
                        });
                    }
                }
            }
        };
        // A channel whose definition was lost with a damaged chunk is known by its declared id;
        // without one its messages cannot be decoded: count them as lost.
        let mut channels = scan.channels;
        let mut schema_names = scan.schema_names;
        for (id, topic) in &scan.fallback_ids {
            if scan.counts.contains_key(id) && !channels.contains_key(id) {
                let schema_id = u16::MAX - id;
                let def = ChannelDef {
                    topic: topic.clone(),
                    schema_id,
                    encoding: MESSAGE_ENCODING.into(),
                };
                channels.insert(*id, def);
                let name = Message::schema_name(topic).unwrap_or_default();
                schema_names.insert(schema_id, name.to_string());
            }
        }
        let mut counts = scan.counts;
        let undefined: Vec<u16> = counts
            .keys()
            .copied()
            .filter(|id| !channels.contains_key(id))
            .collect();
        for id in undefined {
            let n = counts.remove(&id).unwrap_or(0);
            damage.push(Damage {
                offset: 0,
                end: None,
                place: format!("channel id {id}"),
                kind: DamageKind::UndefinedChannel(id),
                messages_lost: Some(n),
                messages_salvaged: 0,
                between_s: (None, None),
            });
        }
        // Counted on every defined channel, ours and other tools' (Foxglove's), as the summary's
        // statistics count them: otherwise every foreign message would be reported lost.
        let recovered: u64 = counts
            .iter()
            .filter(|(id, _)| channels.contains_key(id))
            .map(|(_, n)| n)
            .sum();
        for d in &mut damage {
            if matches!(
                d.kind,
                DamageKind::Truncated
                    | DamageKind::Unreadable
                    | DamageKind::ChunkCrc
                    | DamageKind::ChunkHeader
            ) {
                d.between_s = intact_times_around(&scan.chunks, d, info.start_unix_s);
            }
        }
        let recovery = (!damage.is_empty()).then(|| RecoveryReport {
            log: log.clone(),
            file_len: scan.file_len,
            messages_recovered: recovered,
            messages_expected: scan.expected,
            damage,
        });
        Ok(DiveReader {
            log,
            info,
            chunks: scan.chunks,
            channels,
            schema_names,
            counts,
            recovery,
        })
    }

    /// The dive's anchor in space and time.
    pub fn info(&self) -> &DiveInfo {
        &self.info
    }

    /// The log file.
    pub fn log_path(&self) -> &Path {
        &self.log
    }

    /// What was lost, or None for an intact log.
    pub fn recovery(&self) -> Option<&RecoveryReport> {
        self.recovery.as_ref()
    }

    /// The channels of the log, in topic order.
    pub fn channels(&self) -> Vec<ChannelInfo> {
        let mut out: Vec<ChannelInfo> = self
            .channels
            .iter()
            .map(|(id, def)| ChannelInfo {
                topic: def.topic.clone(),
                schema_name: self.schema_names.get(&def.schema_id).cloned().unwrap_or_default(),
                message_count: self.counts.get(id).copied().unwrap_or(0),
                known: is_known(def),
            })
            .collect();
        out.sort_by(|a, b| a.topic.cmp(&b.topic));
        out
    }

    /// Messages that can be decoded (on known channels).
    pub fn message_count(&self) -> u64 {
        self.counts
            .iter()
            .filter(|(id, _)| self.channels.get(id).is_some_and(is_known))
            .map(|(_, n)| n)
            .sum()
    }

    /// Every message in time order across channels (ties: file order).
    pub fn messages(&self) -> Result<Messages, DiveError> {
        self.iter(None, ReadOrder::LogTime)
    }

    /// The messages of some channels only, in time order.
    pub fn messages_on(&self, channels: &[&str]) -> Result<Messages, DiveError> {
        self.iter(Some(channels), ReadOrder::LogTime)
    }

    /// Every message in the order it was written: the arrival order, which is what exposes a
    /// clock going backwards.
    pub fn messages_in_file_order(&self) -> Result<Messages, DiveError> {
        self.iter(None, ReadOrder::File)
    }

    fn iter(&self, only: Option<&[&str]>, order: ReadOrder) -> Result<Messages, DiveError> {
        let wanted =
            |def: &ChannelDef| is_known(def) && only.is_none_or(|only| only.contains(&def.topic.as_str()));
        let topics: HashMap<u16, String> = self
            .channels
            .iter()
            .filter(|(_, def)| wanted(def))
            .map(|(id, def)| (*id, def.topic.clone()))
            .collect();
        // The merge is mcap's IndexedReader, fed a chunk index of the intact chunks the scan found.
        // It only uses the keys of `message_index_offsets`, to skip chunks without wanted channels.
        let chunk_indexes = self
            .chunks
            .iter()
            .filter(|c| c.channel_ids.iter().any(|id| topics.contains_key(id)))
            .map(|c| mcap::records::ChunkIndex {
                message_start_time: c.start_ns,
                message_end_time: c.end_ns,
                chunk_start_offset: c.record_offset,
                chunk_length: c.data_offset - c.record_offset + c.data_len,
                message_index_offsets: c.channel_ids.iter().map(|id| (*id, 0)).collect(),
                message_index_length: 0,
                compression: String::new(),
                compressed_size: c.data_len,
                uncompressed_size: c.data_len,
            })
            .collect();
        let summary = mcap::Summary {
            stats: None,
            channels: topics
                .iter()
                .map(|(id, topic)| {
                    let channel = mcap::Channel {
                        id: *id,
                        topic: topic.clone(),
                        schema: None,
                        message_encoding: MESSAGE_ENCODING.to_string(),
                        metadata: BTreeMap::new(),
                    };
                    (*id, Arc::new(channel))
                })
                .collect(),
            schemas: HashMap::new(),
            chunk_indexes,
            attachment_indexes: Vec::new(),
            metadata_indexes: Vec::new(),
        };
        let mut options = IndexedReaderOptions::new().with_order(order);
        options = options.include_topics(topics.values().cloned());
        let merge = IndexedReader::new_with_options(&summary, options).map_err(|source| DiveError::Mcap {
            path: self.log.clone(),
            source,
        })?;
        let file = File::open(&self.log).map_err(DiveError::io(&self.log))?;
        Ok(Messages {
            log: self.log.clone(),
            file,
            merge,
            topics,
            crcs: self.chunks.iter().map(|c| (c.data_offset, c.crc)).collect(),
            buf: Vec::new(),
            current_chunk: 0,
            done: false,
        })
    }
}

fn is_known(def: &ChannelDef) -> bool {
    def.encoding == MESSAGE_ENCODING && Message::CHANNELS.contains(&def.topic.as_str())
}

/// A stream of decoded messages from a [`DiveReader`].
pub struct Messages {
    log: PathBuf,
    file: File,
    merge: IndexedReader,
    topics: HashMap<u16, String>,
    crcs: HashMap<u64, Option<u32>>,
    buf: Vec<u8>,
    current_chunk: u64,
    done: bool,
}

impl Iterator for Messages {
    type Item = Result<Message, DiveError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let item = self.step();
        if matches!(item, Some(Err(_)) | None) {
            self.done = true;
        }
        item
    }
}

impl Messages {
    fn step(&mut self) -> Option<Result<Message, DiveError>> {
        loop {
            let (offset, length) = match self.merge.next_event()? {
                Err(source) => {
                    return Some(Err(DiveError::Mcap {
                        path: self.log.clone(),
                        source,
                    }));
                }
                Ok(IndexedReadEvent::Message { header, data }) => {
                    let Some(topic) = self.topics.get(&header.channel_id) else {
                        continue;
                    };
                    return Some(Message::from_json(topic, data).map_err(|e| DiveError::Decode {
                        path: self.log.clone(),
                        chunk_offset: self.current_chunk,
                        channel: topic.clone(),
                        sequence: header.sequence,
                        reason: e.to_string(),
                    }));
                }
                Ok(IndexedReadEvent::ReadChunkRequest { offset, length }) => (offset, length),
            };
            if let Err(e) = self.load_chunk(offset, length) {
                return Some(Err(e));
            }
        }
    }

    fn load_chunk(&mut self, offset: u64, length: usize) -> Result<(), DiveError> {
        self.buf.resize(length, 0);
        self.file
            .seek(SeekFrom::Start(offset))
            .map_err(DiveError::io(&self.log))?;
        self.file
            .read_exact(&mut self.buf)
            .map_err(DiveError::io(&self.log))?;
        if let Some(Some(crc)) = self.crcs.get(&offset) {
            let got = crc32fast::hash(&self.buf);
            if got != *crc {
                return Err(DiveError::Changed {
                    path: self.log.clone(),
                    offset,
                    reason: format!("chunk CRC {got:08x}, expected {crc:08x}"),
                });
            }
        }
        self.current_chunk = offset;
        self.merge
            .insert_chunk_record_data(offset, &self.buf)
            .map_err(|source| DiveError::Mcap {
                path: self.log.clone(),
                source,
            })
    }
}

/// Opens a dive and reads all of it: its info, every message in time order, and the recovery report
/// of a damaged log.
pub fn read_dive_messages(dir: &Path) -> Result<(DiveInfo, Vec<Message>, Option<RecoveryReport>), DiveError> {
    let reader = DiveReader::open(dir)?;
    let messages = reader.messages()?.collect::<Result<Vec<_>, _>>()?;
    Ok((reader.info.clone(), messages, reader.recovery))
}

/// What the scan of a log file found.
struct Scan {
    file_len: u64,
    info: Option<DiveInfo>,
    chunks: Vec<ChunkEntry>,
    channels: BTreeMap<u16, ChannelDef>,
    schema_names: HashMap<u16, String>,
    counts: BTreeMap<u16, u64>,
    expected: Option<u64>,
    damage: Vec<Damage>,
    /// Channel ids the writer declared up front (in the dive info record), by id.
    fallback_ids: BTreeMap<u16, String>,
}

/// The summary section, when it survived.
struct SummaryFound {
    start: u64,
    /// Offsets of the chunks and metadata records the summary indexes, sorted: where a resync may
    /// land, and what an aligned walk must not jump over.
    targets: Vec<u64>,
    message_count: Option<u64>,
}

/// Walks a log file record by record, verifying chunks and stepping over damage.
struct Scanner<'a> {
    log: &'a Path,
    file: &'a mut File,
    file_len: u64,
    scan: Scan,
    chunk_ordinal: usize,
    window: Vec<u8>,
    window_at: u64,
    summary: Option<SummaryFound>,
    saw_data_end: bool,
    /// End of the data section: the summary's start, or the end of the file.
    data_end: u64,
    /// Damage entry of the last dropped chunk, to add the counts of its message indexes to.
    last_dropped: Option<usize>,
}

impl<'a> Scanner<'a> {
    fn new(log: &'a Path, file: &'a mut File) -> Result<Self, DiveError> {
        let file_len = file.metadata().map_err(DiveError::io(log))?.len();
        Ok(Scanner {
            log,
            file,
            file_len,
            scan: Scan {
                file_len,
                info: None,
                chunks: Vec::new(),
                channels: BTreeMap::new(),
                schema_names: HashMap::new(),
                counts: BTreeMap::new(),
                expected: None,
                damage: Vec::new(),
                fallback_ids: BTreeMap::new(),
            },
            chunk_ordinal: 0,
            window: Vec::new(),
            window_at: 0,
            summary: None,
            saw_data_end: false,
            data_end: file_len,
            last_dropped: None,
        })
    }

    /// Reads `len` bytes at `offset`, through a window of the file (most records are small).
    fn read_at(&mut self, offset: u64, len: usize) -> Result<Vec<u8>, DiveError> {
        let in_window =
            |w: &Self| offset >= w.window_at && offset + len as u64 <= w.window_at + w.window.len() as u64;
        if !in_window(self) && len < SCAN_WINDOW / 2 {
            let n = (self.file_len.saturating_sub(offset) as usize).min(SCAN_WINDOW);
            self.window.resize(n, 0);
            self.file
                .seek(SeekFrom::Start(offset))
                .map_err(DiveError::io(self.log))?;
            self.file
                .read_exact(&mut self.window)
                .map_err(DiveError::io(self.log))?;
            self.window_at = offset;
        }
        if in_window(self) {
            let at = (offset - self.window_at) as usize;
            return Ok(self.window[at..at + len].to_vec());
        }
        let mut buf = vec![0; len];
        self.file
            .seek(SeekFrom::Start(offset))
            .map_err(DiveError::io(self.log))?;
        self.file.read_exact(&mut buf).map_err(DiveError::io(self.log))?;
        Ok(buf)
    }

    fn damage(&mut self, offset: u64, end: Option<u64>, place: String, kind: DamageKind) -> usize {
        self.scan.damage.push(Damage {
            offset,
            end,
            place,
            kind,
            messages_lost: None,
            messages_salvaged: 0,
            between_s: (None, None),
        });
        self.scan.damage.len() - 1
    }

    fn run(mut self) -> Result<Scan, DiveError> {
        let head_len = self.file_len.min(8) as usize;
        let head = self.read_at(0, head_len)?;
        if head != MAGIC[..head_len] || head_len < 8 {
            let kind = if head == MAGIC[..head_len] {
                DamageKind::Truncated
            } else {
                DamageKind::BadMagic
            };
            self.damage(0, Some(head_len as u64), "file magic".into(), kind);
        }
        self.summary = self.summary()?;
        self.data_end = self.summary.as_ref().map_or(self.file_len, |s| s.start);
        let mut pos = 8u64.min(self.file_len);
        while pos < self.data_end {
            let step = match self.record(pos)? {
                Step::Next(next) if self.skips_known_record(pos, next) => Step::Bad,
                step => step,
            };
            match step {
                Step::Next(next) => pos = next,
                step => {
                    let next = self.resync(pos + 1)?;
                    let kind = match (next, step) {
                        (None, Step::Cut) => DamageKind::Truncated,
                        _ => DamageKind::Unreadable,
                    };
                    let end = next.unwrap_or(self.data_end);
                    self.damage(pos, Some(end), format!("record at byte {pos}"), kind);
                    self.last_dropped = None;
                    pos = end;
                }
            }
        }
        if self.summary.is_none() {
            if !self.saw_data_end && !self.scan.damage.iter().any(|d| d.kind == DamageKind::Truncated) {
                let place = "end of the data section".to_string();
                self.damage(self.file_len, None, place, DamageKind::Truncated);
            }
            self.damage(self.file_len, None, "summary section".into(), DamageKind::Summary);
        }
        self.scan.expected = self.summary.as_ref().and_then(|s| s.message_count);
        Ok(self.scan)
    }

    /// Reads the footer and the summary section; None when either is missing or corrupt.
    fn summary(&mut self) -> Result<Option<SummaryFound>, DiveError> {
        let tail = (format::FOOTER_RECORD + MAGIC.len()) as u64;
        if self.file_len < 8 + tail {
            return Ok(None);
        }
        let footer_at = self.file_len - tail;
        let footer = self.read_at(footer_at, tail as usize)?;
        if &footer[format::FOOTER_RECORD..] != MAGIC
            || footer[0] != op::FOOTER
            || format::u64_at(&footer, 1) != Some(20)
        {
            return Ok(None);
        }
        let start = format::u64_at(&footer, 9).unwrap_or(0);
        let crc = format::u32_at(&footer, 25).unwrap_or(0);
        if start < 8 || start > footer_at || footer_at - start > MAX_CHUNK_BYTES {
            return Ok(None);
        }
        // The CRC covers the summary section and the footer up to its crc field.
        let mut bytes = self.read_at(start, (footer_at - start) as usize)?;
        let summary_len = bytes.len();
        bytes.extend_from_slice(&footer[..25]);
        if crc != 0 && crc32fast::hash(&bytes) != crc {
            return Ok(None);
        }
        let mut found = SummaryFound {
            start,
            targets: Vec::new(),
            message_count: None,
        };
        // The summary repeats the schemas and channels: they survive damage to the chunks that
        // first defined them.
        let mut schemas = Vec::new();
        let mut channels = Vec::new();
        let covered = format::walk(&bytes[..summary_len], format::is_opcode, |r| {
            if !matches!(
                r.op,
                op::CHUNK_INDEX | op::STATISTICS | op::SCHEMA | op::CHANNEL | op::METADATA_INDEX
            ) {
                return true;
            }
            match mcap::read::parse_record(r.op, r.body) {
                Ok(mcap::records::Record::ChunkIndex(ci)) => found.targets.push(ci.chunk_start_offset),
                Ok(mcap::records::Record::MetadataIndex(mi)) => found.targets.push(mi.offset),
                Ok(mcap::records::Record::Statistics(s)) => found.message_count = Some(s.message_count),
                Ok(mcap::records::Record::Schema { header, .. }) => schemas.push(header),
                Ok(mcap::records::Record::Channel(c)) => channels.push(c),
                _ => {}
            }
            true
        });
        if covered != summary_len {
            return Ok(None);
        }
        found.targets.sort_unstable();
        for h in schemas {
            self.scan.schema_names.insert(h.id, h.name);
        }
        for c in channels {
            self.channel(c);
        }
        Ok(Some(found))
    }

    /// Reads the record at `pos`.
    fn record(&mut self, pos: u64) -> Result<Step, DiveError> {
        if pos + RECORD_HEAD as u64 > self.data_end {
            return Ok(Step::Cut);
        }
        let head = self.read_at(pos, RECORD_HEAD)?;
        let opcode = head[0];
        let len = format::u64_at(&head, 1).unwrap_or(u64::MAX);
        if !format::is_opcode(opcode) {
            return Ok(Step::Bad);
        }
        let body_at = pos + RECORD_HEAD as u64;
        let available = self.data_end - body_at;
        if opcode == op::CHUNK {
            return self.chunk(pos, len, available);
        }
        if len > available {
            return Ok(Step::Cut);
        }
        let next = body_at + len;
        let dropped = self.last_dropped.take();
        if len > MAX_CHUNK_BYTES {
            return Ok(Step::Bad);
        }
        // Every record is checked against its own layout, so that a damaged length field is caught
        // here instead of sending the walk into the middle of other records.
        match opcode {
            op::HEADER | op::METADATA | op::SCHEMA | op::CHANNEL => {
                if opcode == op::HEADER && pos != 8 {
                    return Ok(Step::Bad);
                }
                let body = self.read_at(body_at, len as usize)?;
                match mcap::read::parse_record(opcode, &body) {
                    Ok(mcap::records::Record::Header(_)) => {}
                    Ok(mcap::records::Record::Metadata(m)) => self.metadata(&m),
                    Ok(mcap::records::Record::Schema { header, .. }) => {
                        self.scan.schema_names.insert(header.id, header.name);
                    }
                    Ok(mcap::records::Record::Channel(c)) => self.channel(c),
                    _ => return Ok(Step::Bad),
                }
            }
            op::MESSAGE_INDEX => {
                // channel id, then an array of 16-byte (log_time, offset) entries.
                let body = self.read_at(body_at, len as usize)?;
                let Some(bytes) = format::u32_at(&body, 2) else {
                    return Ok(Step::Bad);
                };
                if u64::from(bytes) + 6 != len || bytes % 16 != 0 {
                    return Ok(Step::Bad);
                }
                // Counts what a dropped chunk held.
                if let Some(d) = dropped {
                    *self.scan.damage[d].messages_lost.get_or_insert(0) += u64::from(bytes) / 16;
                    self.last_dropped = Some(d);
                }
            }
            op::MESSAGE => {
                if len < format::MESSAGE_HEAD as u64 {
                    return Ok(Step::Bad);
                }
                let kind = DamageKind::Unsupported("messages outside chunks".into());
                let d = self.damage(pos, Some(next), format!("message record at byte {pos}"), kind);
                self.scan.damage[d].messages_lost = Some(1);
            }
            // The end of the data section: without a valid summary, this is where the scan stops.
            op::DATA_END if len == 4 => {
                self.saw_data_end = true;
                return Ok(Step::Next(self.data_end));
            }
            op::FOOTER if len == 20 => return Ok(Step::Next(self.data_end)),
            // Records we do not read (attachments, private records): trusted only where the
            // summary can confirm the walk stays aligned.
            _ if self.summary.is_some() && !matches!(opcode, op::DATA_END | op::FOOTER) => {}
            _ => return Ok(Step::Bad),
        }
        Ok(Step::Next(next))
    }

    /// Whether the walk from `pos` to `next` jumps over a record the summary knows: then the
    /// framing is wrong, whatever the bytes said.
    fn skips_known_record(&self, pos: u64, next: u64) -> bool {
        self.summary.as_ref().is_some_and(|s| {
            let i = s.targets.partition_point(|&t| t <= pos);
            s.targets.get(i).is_some_and(|&t| t < next)
        })
    }

    fn channel(&mut self, c: mcap::records::Channel) {
        let def = ChannelDef {
            topic: c.topic,
            schema_id: c.schema_id,
            encoding: c.message_encoding,
        };
        self.scan.channels.insert(c.id, def);
    }

    fn metadata(&mut self, m: &mcap::records::Metadata) {
        if m.name != INFO_METADATA || self.scan.info.is_some() {
            return;
        }
        let (Some(json), Some(crc)) = (m.metadata.get("dive_info"), m.metadata.get("crc32")) else {
            return;
        };
        if format!("{:08x}", crc32fast::hash(json.as_bytes())) != *crc {
            return;
        }
        if let Ok(info) = serde_json::from_str::<DiveInfo>(json) {
            self.scan.info = Some(info);
        }
        // Only trusted with the CRC of the dive info beside it, the record being intact.
        let ids = m
            .metadata
            .get("channel_ids")
            .and_then(|j| serde_json::from_str::<BTreeMap<String, u16>>(j).ok());
        if let Some(ids) = ids {
            self.scan.fallback_ids = ids.into_iter().map(|(topic, id)| (id, topic)).collect();
        }
    }

    /// Verifies and indexes the chunk record at `pos`, or salvages the complete records of a cut
    /// one.
    fn chunk(&mut self, pos: u64, len: u64, available: u64) -> Result<Step, DiveError> {
        self.last_dropped = None;
        let body_at = pos + RECORD_HEAD as u64;
        let place = format!("chunk #{} (record at byte {pos})", self.chunk_ordinal);
        let head_bytes = self.read_at(body_at, available.min(4096) as usize)?;
        let Some(head) = format::chunk_head(&head_bytes) else {
            return Ok(if len > available { Step::Cut } else { Step::Bad });
        };
        let records_at = body_at + head.records_at as u64;
        let record_end = body_at.saturating_add(len);
        if !head.compression.is_empty() {
            if len > available || head.records_at as u64 + head.records_len != len {
                return Ok(Step::Bad);
            }
            self.chunk_ordinal += 1;
            let kind = DamageKind::Unsupported(format!("chunk compression `{}`", head.compression));
            self.last_dropped = Some(self.damage(pos, Some(record_end), place, kind));
            return Ok(Step::Next(record_end));
        }
        // The records' own length and CRC are trusted over the record length: a CRC that verifies
        // proves the records, whatever a damaged length field says.
        let records_end = records_at.checked_add(head.records_len);
        let fits = records_end.is_some_and(|e| e <= self.data_end)
            && head.records_len == head.uncompressed_size
            && head.records_len <= MAX_CHUNK_BYTES;
        if fits {
            let records_end = records_at + head.records_len;
            let records = self.read_at(records_at, head.records_len as usize)?;
            let verified = head.crc != 0 && crc32fast::hash(&records) == head.crc;
            let consistent = record_end == records_end;
            if verified || (head.crc == 0 && consistent) {
                self.chunk_ordinal += 1;
                let walked = self.index_records(&records, records_at, verified.then_some(head.crc));
                if walked.covered != records.len() {
                    let at = records_at + walked.covered as u64;
                    let d = self.damage(at, Some(records_end), place, DamageKind::Unreadable);
                    self.scan.damage[d].messages_salvaged = walked.messages;
                } else if !consistent || walked.bounds.is_some_and(|b| b != (head.start_ns, head.end_ns)) {
                    let d = self.damage(pos, Some(records_at), place, DamageKind::ChunkHeader);
                    self.scan.damage[d].messages_lost = Some(0);
                }
                return Ok(Step::Next(records_end));
            }
            if consistent {
                self.chunk_ordinal += 1;
                self.last_dropped = Some(self.damage(pos, Some(record_end), place, DamageKind::ChunkCrc));
                return Ok(Step::Next(record_end));
            }
            return Ok(Step::Bad);
        }
        if len <= available {
            // The record fits the file but its header does not: damaged header.
            return Ok(Step::Bad);
        }
        // The record claims more bytes than the file has: a cut (or the placeholder header a crash
        // leaves while a chunk is written). Keep its complete records; there is nothing to verify
        // them against.
        self.chunk_ordinal += 1;
        let have = (self.data_end - records_at.min(self.data_end)).min(MAX_CHUNK_BYTES);
        let records = self.read_at(records_at.min(self.data_end), have as usize)?;
        let walked = self.index_records(&records, records_at, None);
        let salvaged_end = records_at + walked.covered as u64;
        // A damaged length rather than a cut: intact chunks may follow.
        let next = self.resync(salvaged_end.max(pos + 1))?;
        let kind = if next.is_some() {
            DamageKind::Unreadable
        } else {
            DamageKind::Truncated
        };
        let end = next.unwrap_or(self.data_end);
        let d = self.damage(salvaged_end, Some(end), place, kind);
        self.scan.damage[d].messages_salvaged = walked.messages;
        Ok(Step::Next(end))
    }

    /// Indexes the records of a chunk (schemas, channels, messages) and registers the chunk.
    fn index_records(&mut self, records: &[u8], records_at: u64, crc: Option<u32>) -> Walked {
        let mut bounds: Option<(u64, u64)> = None;
        let mut messages = 0u64;
        let mut ids: Vec<u16> = Vec::new();
        let scan = &mut self.scan;
        let chunk_ops = |o: u8| matches!(o, op::SCHEMA | op::CHANNEL | op::MESSAGE);
        let covered = format::walk(records, chunk_ops, |r| match r.op {
            op::MESSAGE => {
                let Some(m) = format::message_head(r.body) else {
                    return false;
                };
                bounds = Some(match bounds {
                    None => (m.log_time, m.log_time),
                    Some((a, b)) => (a.min(m.log_time), b.max(m.log_time)),
                });
                *scan.counts.entry(m.channel_id).or_insert(0) += 1;
                if !ids.contains(&m.channel_id) {
                    ids.push(m.channel_id);
                }
                messages += 1;
                true
            }
            op::SCHEMA => match mcap::read::parse_record(r.op, r.body) {
                Ok(mcap::records::Record::Schema { header, .. }) => {
                    scan.schema_names.insert(header.id, header.name);
                    true
                }
                _ => false,
            },
            _ => match mcap::read::parse_record(r.op, r.body) {
                Ok(mcap::records::Record::Channel(c)) => {
                    let def = ChannelDef {
                        topic: c.topic,
                        schema_id: c.schema_id,
                        encoding: c.message_encoding,
                    };
                    scan.channels.insert(c.id, def);
                    true
                }
                _ => false,
            },
        });
        if let Some((start_ns, end_ns)) = bounds {
            scan.chunks.push(ChunkEntry {
                record_offset: records_at - format::CHUNK_HEAD_UNCOMPRESSED as u64 - RECORD_HEAD as u64,
                data_offset: records_at,
                data_len: covered as u64,
                // A partial walk of a verified chunk hands over only a prefix: nothing to check.
                crc: crc.filter(|_| covered == records.len()),
                start_ns,
                end_ns,
                channel_ids: ids,
            });
        }
        Walked {
            covered,
            messages,
            bounds,
        }
    }

    /// Finds the next intact chunk at or after `from`: from the summary's chunk index when it
    /// survived, else by scanning for a chunk record whose CRC verifies.
    fn resync(&mut self, from: u64) -> Result<Option<u64>, DiveError> {
        let data_end = self.data_end;
        if let Some(s) = &self.summary {
            return Ok(s.targets.iter().copied().find(|&o| o >= from && o < data_end));
        }
        let mut window_at = from;
        while window_at < data_end {
            let len = ((data_end - window_at) as usize).min(SCAN_WINDOW);
            let window = self.read_at(window_at, len)?;
            for (i, _) in window.iter().enumerate().filter(|(_, b)| **b == op::CHUNK) {
                let at = window_at + i as u64;
                if self.is_intact_chunk(at, data_end)? {
                    return Ok(Some(at));
                }
            }
            window_at += len as u64;
        }
        Ok(None)
    }

    fn is_intact_chunk(&mut self, at: u64, data_end: u64) -> Result<bool, DiveError> {
        let fixed = (RECORD_HEAD + format::CHUNK_HEAD_UNCOMPRESSED) as u64;
        if at + fixed > data_end {
            return Ok(false);
        }
        let head = self.read_at(at, fixed as usize)?;
        let len = format::u64_at(&head, 1).unwrap_or(u64::MAX);
        let Some(ch) = format::chunk_head(&head[RECORD_HEAD..]) else {
            return Ok(false);
        };
        let plausible = ch.compression.is_empty()
            && ch.crc != 0
            && ch.records_len == ch.uncompressed_size
            && ch.records_len.checked_add(format::CHUNK_HEAD_UNCOMPRESSED as u64) == Some(len)
            && len <= data_end - at - RECORD_HEAD as u64
            && ch.start_ns <= ch.end_ns;
        if !plausible {
            return Ok(false);
        }
        let records = self.read_at(at + fixed, ch.records_len as usize)?;
        Ok(crc32fast::hash(&records) == ch.crc)
    }
}

/// What reading one record led to.
enum Step {
    /// The record was read; the next one starts here.
    Next(u64),
    /// The bytes here are not a record.
    Bad,
    /// The record runs past the end of the data.
    Cut,
}

struct Walked {
    covered: usize,
    messages: u64,
    bounds: Option<(u64, u64)>,
}
