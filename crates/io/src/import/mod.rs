//! Imports of raw captures of real devices (paper §3.1: every sensor on one dive clock): NMEA 0183 from
//! the GPS, compass and echosounder, Teledyne RDI PD6 from the DVL, and generic CSV of timestamped values.
//!
//! Key decision: each format is parsed line by line into `(absolute time, message)` samples and a
//! [`FileReport`]; only when every file is read is the dive clock fixed (zero = the earliest absolute time
//! of the import, [`types::DiveInfo::start_unix_s`]) and [`types::DiveInfo::origin`] chosen (the earliest
//! valid GPS fix). Parsers therefore never need to know about each other, a bad line costs one line and
//! one count in the summary, and times that go backwards stay as the device wrote them, so `log info`
//! can flag them.
//!
//! Times. A capture line may start with the host time it was received (ISO 8601 UTC such as
//! `2024-05-01T10:00:00.123Z`, or Unix seconds such as `1714557600.123`) and a space; that time is then the
//! message's time. Without it the sentence's own time is used (NMEA: time of day on the date of RMC/ZDA;
//! PD6: the `:TS` ensemble time).

mod clock;
mod lines;
mod nmea0183;
mod pd6;
mod report;
mod table;

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use types::{DiveInfo, Geodetic, Message};

pub use chrono::NaiveDate;
pub use clock::{parse_date, parse_host_time, parse_iso8601, parse_unix_seconds};
pub use lines::MAX_LINE_BYTES;
pub use nmea0183::NmeaOptions;
pub use pd6::Pd6Options;
pub use report::{FIRST_LINES_KEPT, FileReport, Issue, IssueCount};
pub use table::{CsvTime, csv_columns};

/// The format of a capture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// NMEA 0183 sentences (GGA, GST, HDT, DPT, RMC, ZDA).
    Nmea,
    /// Teledyne RDI PD6 ASCII DVL output.
    Pd6,
    /// CSV with a header, first column `time`.
    Csv,
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Format::Nmea => "nmea",
            Format::Pd6 => "pd6",
            Format::Csv => "csv",
        })
    }
}

impl std::str::FromStr for Format {
    type Err = UnknownName;
    fn from_str(s: &str) -> Result<Self, UnknownName> {
        match s.to_ascii_lowercase().as_str() {
            "nmea" => Ok(Format::Nmea),
            "pd6" => Ok(Format::Pd6),
            "csv" => Ok(Format::Csv),
            other => Err(UnknownName {
                kind: "format",
                name: other.to_string(),
                expected: "nmea, pd6 or csv",
            }),
        }
    }
}

/// A name that none of an option's values spells (a [`Format`] or a [`CsvTime`] read from text).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {kind} `{name}` (expected {expected})")]
pub struct UnknownName {
    /// What was named (`format`, `time kind`).
    pub kind: &'static str,
    /// The name given.
    pub name: String,
    /// The names it takes.
    pub expected: &'static str,
}

/// Parameters of an import; defaults in [`Default`], units in the field docs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ImportOptions {
    /// CSV: the channel the rows belong to (one of [`Message::CHANNELS`]); `None` takes the file stem
    /// (`depth.csv` → `depth`).
    pub channel: Option<String>,
    /// CSV: how the `time` column is written.
    pub csv_time: CsvTime,
    /// NMEA: the UTC date of the first timed sentence of a file that has no RMC/ZDA and no host times.
    pub date: Option<NaiveDate>,
    /// NMEA parameters.
    pub nmea: NmeaOptions,
    /// PD6 parameters.
    pub pd6: Pd6Options,
    /// Free text for [`DiveInfo::description`].
    pub description: String,
    /// Longest line kept, bytes.
    pub max_line_bytes: usize,
}

impl Default for ImportOptions {
    fn default() -> Self {
        Self {
            channel: None,
            csv_time: CsvTime::Auto,
            date: None,
            nmea: NmeaOptions::default(),
            pd6: Pd6Options::default(),
            description: String::new(),
            max_line_bytes: MAX_LINE_BYTES,
        }
    }
}

/// The result of an import: the dive's anchor, its messages on the dive clock, one report per file.
#[derive(Debug, Clone, PartialEq)]
pub struct Import {
    /// Clock zero and origin.
    pub info: DiveInfo,
    /// Messages, each file's in its own order, files interleaved by time.
    pub messages: Vec<Message>,
    /// One summary per file, in the order given.
    pub reports: Vec<FileReport>,
    /// Import-wide warnings (e.g. no GPS fix for the origin).
    pub warnings: Vec<String>,
}

/// Why an import could not run at all. Bad lines are never an error: they are counted in [`FileReport`].
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// No input file.
    #[error("no input file")]
    NoFiles,
    /// A file could not be opened or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A CSV header that does not fit its channel.
    #[error("{}: line {line}, column {column}: {message}", path.display())]
    CsvHeader {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: u64,
        /// 1-based column.
        column: usize,
        /// What is wrong.
        message: String,
    },
    /// A CSV channel name that is not a log channel.
    #[error("{}: unknown channel `{channel}` (known: {})", path.display(), Message::CHANNELS.join(", "))]
    UnknownChannel {
        /// The file.
        path: PathBuf,
        /// The name given.
        channel: String,
    },
}

/// Which clock a sample's time is on before the dive clock is fixed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Clock {
    /// Unix seconds (UTC).
    Unix,
    /// Already seconds on the dive clock (CSV `time` in dive seconds).
    Dive,
}

/// One imported message, its time on `clock` in `message.time`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Sample {
    pub(crate) clock: Clock,
    pub(crate) message: Message,
}

/// Samples of one file and its report.
pub(crate) struct Parsed {
    pub(crate) samples: Vec<Sample>,
    pub(crate) report: FileReport,
}

impl Parsed {
    pub(crate) fn new(path: &Path, format: Format) -> Self {
        Self {
            samples: Vec::new(),
            report: FileReport::new(path.to_path_buf(), format),
        }
    }

    /// Keeps a message after the last check at the edge: NaN / infinity rejected with the field named.
    pub(crate) fn push(&mut self, line: u64, clock: Clock, message: Message) {
        if let Err(e) = message.check_finite() {
            self.report.add(Issue::NonFinite, line, e.to_string());
            return;
        }
        *self.report.messages.entry(message.channel()).or_default() += 1;
        self.samples.push(Sample { clock, message });
    }
}

/// One input: the name it is reported under and its bytes.
pub(crate) type Source<'a> = (PathBuf, Box<dyn BufRead + 'a>);

pub(crate) fn open(path: &Path) -> Result<BufReader<File>, ImportError> {
    File::open(path)
        .map(|f| BufReader::with_capacity(1 << 16, f))
        .map_err(|source| ImportError::Io {
            path: path.to_path_buf(),
            source,
        })
}

pub(crate) fn io_error(path: &Path, source: std::io::Error) -> ImportError {
    ImportError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Imports capture files of one format into messages on one dive clock.
///
/// Each file is read line by line with bounded memory per line; every line that is not imported is
/// counted in that file's [`FileReport`]. Fails only when a file cannot be read or a CSV header does not
/// fit its channel.
pub fn import_files(format: Format, files: &[PathBuf], opts: &ImportOptions) -> Result<Import, ImportError> {
    if files.is_empty() {
        return Err(ImportError::NoFiles);
    }
    let mut sources: Vec<Source<'_>> = Vec::with_capacity(files.len());
    for p in files {
        sources.push((p.clone(), Box::new(open(p)?)));
    }
    import_sources(format, sources, opts)
}

/// [`import_files`] for a capture already in memory; `name` names it in the report (and, for CSV, its
/// stem is the default channel).
pub fn import_bytes(
    format: Format,
    name: &Path,
    bytes: &[u8],
    opts: &ImportOptions,
) -> Result<Import, ImportError> {
    import_sources(format, vec![(name.to_path_buf(), Box::new(bytes))], opts)
}

fn import_sources(
    format: Format,
    sources: Vec<Source<'_>>,
    opts: &ImportOptions,
) -> Result<Import, ImportError> {
    let parsed: Vec<Parsed> = match format {
        Format::Nmea => nmea0183::import(sources, opts)?,
        Format::Pd6 => sources
            .into_iter()
            .map(|(p, r)| pd6::import(&p, r, opts))
            .collect::<Result<_, _>>()?,
        Format::Csv => sources
            .into_iter()
            .map(|(p, r)| table::import(&p, r, opts))
            .collect::<Result<_, _>>()?,
    };
    Ok(assemble(parsed, opts))
}

/// Fixes the dive clock and the origin, and interleaves the files.
fn assemble(parsed: Vec<Parsed>, opts: &ImportOptions) -> Import {
    let mut warnings = Vec::new();
    let start_unix_s = parsed
        .iter()
        .flat_map(|p| &p.samples)
        .filter(|s| s.clock == Clock::Unix)
        .map(|s| s.message.time())
        .fold(f64::INFINITY, f64::min);
    let start_unix_s = if start_unix_s.is_finite() {
        start_unix_s
    } else {
        warnings.push("no absolute time in the input: the dive clock starts at Unix time 0".to_string());
        0.0
    };
    let mut reports = Vec::with_capacity(parsed.len());
    let mut streams: Vec<std::vec::IntoIter<Message>> = Vec::with_capacity(parsed.len());
    for p in parsed {
        reports.push(p.report);
        let msgs: Vec<Message> = p
            .samples
            .into_iter()
            .map(|mut s| {
                if s.clock == Clock::Unix {
                    *s.message.time_mut() -= start_unix_s;
                }
                s.message
            })
            .collect();
        streams.push(msgs.into_iter());
    }
    let messages = merge_by_time(streams);
    let fixes: Vec<&types::GpsFix> = {
        let mut f: Vec<&types::GpsFix> = messages
            .iter()
            .filter_map(|m| if let Message::Gps(g) = m { Some(g) } else { None })
            .collect();
        f.sort_by(|a, b| a.time.total_cmp(&b.time));
        f
    };
    // The first fix fixes latitude and longitude; the height comes from the first fix that has one (a
    // GGA without altitude or an RMC-only fix carries 0 m with the "unknown" σ).
    let unknown_height = opts.nmea.unknown_height_sigma_m.powi(2);
    let origin = match fixes.first() {
        Some(first) => {
            let height_m = fixes
                .iter()
                .find(|g| g.covariance[2][2] < unknown_height)
                .map(|g| g.height_m);
            if height_m.is_none() {
                warnings.push("no GPS fix has a height: the origin of {W} is at 0 m".to_string());
            }
            Geodetic {
                latitude_deg: first.latitude_deg,
                longitude_deg: first.longitude_deg,
                height_m: height_m.unwrap_or(0.0),
            }
        }
        None => {
            warnings.push("no valid GPS fix: the origin of {W} is 0°, 0°, 0 m".to_string());
            Geodetic {
                latitude_deg: 0.0,
                longitude_deg: 0.0,
                height_m: 0.0,
            }
        }
    };
    Import {
        info: DiveInfo {
            origin,
            start_unix_s,
            description: opts.description.clone(),
            simulated: false,
        },
        messages,
        reports,
        warnings,
    }
}

/// Interleaves several streams by the time of their next message, never reordering a stream itself (a
/// time going backwards in a file stays where the device put it).
fn merge_by_time(mut streams: Vec<std::vec::IntoIter<Message>>) -> Vec<Message> {
    let total = streams.iter().map(|s| s.len()).sum();
    let mut out = Vec::with_capacity(total);
    let mut heads: Vec<Option<Message>> = streams.iter_mut().map(Iterator::next).collect();
    loop {
        let next = heads
            .iter()
            .enumerate()
            .filter_map(|(i, h)| h.as_ref().map(|m| (i, m.time())))
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        let Some((i, _)) = next else { break };
        out.extend(heads[i].take());
        heads[i] = streams[i].next();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use types::Depth;

    fn depth(t: f64) -> Message {
        Message::Depth(Depth {
            time: t,
            depth_m: t,
            variance_m2: 0.0,
        })
    }

    #[test]
    fn merge_interleaves_files_but_keeps_a_backwards_step_inside_a_file() {
        let a = vec![depth(0.0), depth(2.0), depth(1.0), depth(5.0)];
        let b = vec![depth(1.5), depth(3.0)];
        let times: Vec<f64> = merge_by_time(vec![a.into_iter(), b.into_iter()])
            .iter()
            .map(Message::time)
            .collect();
        assert_eq!(times, vec![0.0, 1.5, 2.0, 1.0, 3.0, 5.0]);
    }

    #[test]
    fn formats_parse_by_name() {
        assert_eq!("NMEA".parse::<Format>(), Ok(Format::Nmea));
        assert_eq!("pd6".parse::<Format>(), Ok(Format::Pd6));
        assert!("pd0".parse::<Format>().is_err());
    }
}
