//! NMEA 0183: GGA + GST → [`GpsFix`], HDT → [`Heading`], DPT → [`Altitude`], RMC and ZDA → the date.
//!
//! Framing and the checksum are checked here (so each failure gets its own count, and sentences longer
//! than the `nmea` crate's 102-character limit still parse); the fields of GGA, GST, HDT, RMC and ZDA are
//! then parsed by the `nmea` crate. DPT is parsed by hand because `nmea` 0.8 refuses a negative offset,
//! which NMEA 0183 defines (distance from the transducer to the keel). The crate stores HDOP, heights,
//! headings and GST σ as `f32`; once it has accepted a sentence we read those same fields' text as `f64`
//! so that `1102.537` m stays `1102.537` m.
//!
//! Times: GGA, GST, RMC and ZDA carry a UTC time of day; RMC (status A) and ZDA carry the date. Times of
//! day are unwrapped across midnight in file order (a drop of more than 12 h is the next day) and put on
//! the date of the first RMC/ZDA of the file (else [`super::ImportOptions::date`], else the date found in
//! another file of the import). HDT and DPT have no time and take the time of the latest timed sentence
//! before them (the receiver's epoch). A host-time prefix, when present, is the message time instead.
//!
//! Covariance of a fix, in NED, m²: from the GST whose time is nearest the GGA's (within
//! [`NmeaOptions::gst_max_dt_s`]). GST's error ellipse (σ semi-major a, σ semi-minor b, orientation θ of
//! the major axis clockwise from true north) gives the full horizontal block
//! `[[a²c²+b²s², (a²−b²)sc], [(a²−b²)sc, a²s²+b²c²]]` (c = cos θ, s = sin θ); it is used when it agrees
//! with GST's σ latitude / σ longitude within 5 %, otherwise the diagonal of σ lat² and σ lon² (receivers
//! disagree on the ellipse's convention; the per-axis σ are what gpsd and others read). Down is σ height².
//! Without GST: HDOP · UERE is the horizontal 2-D σ (the definition of HDOP), split equally on north and
//! east (σ = HDOP · UERE / √2 each, uncorrelated), and VDOP is taken as
//! [`NmeaOptions::vertical_over_horizontal`] × HDOP. UERE depends on the fix quality (autonomous, DGPS,
//! RTK float, RTK fixed) and is configurable.

use chrono::{Days, NaiveDate};
use nmea::sentences::FixType;
use nmea::sentences::rmc::RmcStatusOfFix;
use nmea::{NmeaSentence, SentenceType};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use types::{Altitude, GpsFix, Heading, Message, wrap_angle};

use super::clock::{seconds_of_day, split_host_prefix, unix_s};
use super::lines::{BoundedLines, RawLine};
use super::{Clock, Format, ImportError, ImportOptions, Issue, Parsed, Source, io_error};
use crate::import::report::FileReport;
use std::io::BufRead;

/// NMEA parameters: accuracies the sentences do not carry. SI units, radians.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct NmeaOptions {
    /// User-equivalent range error of an autonomous fix (GGA quality 1), m.
    pub uere_gps_m: f64,
    /// UERE of a differential fix (quality 2, 3), m.
    pub uere_dgps_m: f64,
    /// UERE of an RTK float fix (quality 5), m.
    pub uere_rtk_float_m: f64,
    /// UERE of an RTK fixed fix (quality 4), m.
    pub uere_rtk_fixed_m: f64,
    /// VDOP / HDOP assumed when only HDOP is known (GPS geometry makes vertical worse than horizontal).
    pub vertical_over_horizontal: f64,
    /// HDOP assumed when a GGA has neither HDOP nor a matching GST.
    pub assumed_hdop: f64,
    /// σ of the height when none is known (RMC-only fixes, GGA without altitude), m; the height is then 0.
    pub unknown_height_sigma_m: f64,
    /// Largest time difference between a GGA and the GST paired with it, s.
    pub gst_max_dt_s: f64,
    /// σ of an HDT heading (HDT carries no accuracy), rad.
    pub heading_sigma_rad: f64,
    /// σ of a DPT altitude, m.
    pub altitude_sigma_m: f64,
}

impl Default for NmeaOptions {
    fn default() -> Self {
        Self {
            uere_gps_m: 4.0,
            uere_dgps_m: 1.0,
            uere_rtk_float_m: 0.3,
            uere_rtk_fixed_m: 0.03,
            vertical_over_horizontal: 1.5,
            assumed_hdop: 2.0,
            unknown_height_sigma_m: 100.0,
            gst_max_dt_s: 0.5,
            heading_sigma_rad: 0.5_f64.to_radians(),
            altitude_sigma_m: 0.1,
        }
    }
}

#[derive(Debug, Clone)]
struct Gga {
    lat: f64,
    lon: f64,
    alt_msl: Option<f64>,
    geoid_sep: Option<f64>,
    hdop: Option<f64>,
    quality: FixType,
}

#[derive(Debug, Clone)]
enum Body {
    /// A timed sentence that yields nothing (no fix).
    Tick,
    Gga(Gga),
    /// Horizontal NE covariance and σ down.
    Gst([[f64; 2]; 2], Option<f64>),
    HdtDeg(f64),
    DptAltitude(f64),
    Rmc {
        date: Option<NaiveDate>,
        differential: bool,
        lat_lon: Option<(f64, f64)>,
    },
    Zda(Option<NaiveDate>),
}

#[derive(Debug, Clone)]
struct Record {
    line: u64,
    host: Option<f64>,
    tod: Option<f64>,
    body: Body,
}

struct FileRecords {
    path: PathBuf,
    records: Vec<Record>,
    report: FileReport,
}

/// Imports NMEA files: parse all, then put times of day on dates (a file without a date may borrow one).
pub(crate) fn import(sources: Vec<Source<'_>>, opts: &ImportOptions) -> Result<Vec<Parsed>, ImportError> {
    let parsed: Vec<FileRecords> = sources
        .into_iter()
        .map(|(p, input)| parse_file(&p, input, opts))
        .collect::<Result<_, _>>()?;
    let borrowed = parsed
        .iter()
        .find_map(|f| day_zero(&f.records).map(|d| (d, f.path.clone())));
    Ok(parsed
        .into_iter()
        .map(|f| resolve(f, borrowed.as_ref(), opts))
        .collect())
}

fn parse_file(path: &Path, input: impl BufRead, opts: &ImportOptions) -> Result<FileRecords, ImportError> {
    let mut lines = BoundedLines::new(input, opts.max_line_bytes);
    let mut report = FileReport::new(path.to_path_buf(), Format::Nmea);
    let mut records = Vec::new();
    while let Some((n, raw)) = lines.next_line().map_err(|e| io_error(path, e))? {
        report.lines = n;
        match raw {
            RawLine::NonUtf8 => report.add(Issue::NonUtf8, n, ""),
            RawLine::TooLong(len) => report.add(Issue::LineTooLong, n, format!("{len} bytes")),
            RawLine::Text(text) => {
                if let Some(r) = parse_line(text, n, &mut report) {
                    records.push(r);
                }
            }
        }
    }
    Ok(FileRecords {
        path: path.to_path_buf(),
        records,
        report,
    })
}

/// The first characters of a piece of input, for a report.
pub(crate) fn clip(s: &str) -> String {
    let mut out = escape_controls(&s.chars().take(24).collect::<String>());
    if s.chars().nth(24).is_some() {
        out.push('…');
    }
    out
}

/// `s` with its control characters escaped (`\u{1b}`, `\r`): echoed raw, the escape sequences of a
/// capture would drive the user's terminal.
pub(crate) fn escape_controls(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

/// Minimum number of data fields the crate's parser needs for each sentence we read.
fn min_fields(kind: &str) -> usize {
    match kind {
        "GGA" => 12,
        "GST" => 8,
        "HDT" => 2,
        "DPT" => 2,
        "RMC" => 11,
        "ZDA" => 6,
        _ => 0,
    }
}

fn parse_line(text: &str, n: u64, report: &mut FileReport) -> Option<Record> {
    let text = text.trim();
    if text.is_empty() || text.starts_with('#') {
        report.add(Issue::Comment, n, "");
        return None;
    }
    let (host, sentence) = match split_host_prefix(text, '$') {
        Ok(x) => x,
        Err(token) => {
            report.add(
                Issue::BadHostTime,
                n,
                format!("`{}` is neither a sentence nor a host time", clip(token)),
            );
            return None;
        }
    };
    if !sentence.starts_with('$') {
        report.add(
            Issue::Malformed,
            n,
            format!("`{}` does not start with `$`", clip(sentence)),
        );
        return None;
    }
    if !sentence.is_ascii() {
        report.add(Issue::Malformed, n, "non-ASCII characters");
        return None;
    }
    let Some(star) = sentence.rfind('*') else {
        report.add(Issue::MissingChecksum, n, "");
        return None;
    };
    let hex = sentence[star + 1..].trim_end();
    let found = match u8::from_str_radix(hex, 16) {
        Ok(v) if hex.len() == 2 => v,
        _ => {
            report.add(
                Issue::Malformed,
                n,
                format!("checksum `{}` is not two hex digits", clip(hex)),
            );
            return None;
        }
    };
    let body = &sentence[1..star];
    let computed = body.bytes().fold(0u8, |c, b| c ^ b);
    if computed != found {
        report.add(
            Issue::BadChecksum,
            n,
            format!("found {found:02X}, computed {computed:02X}"),
        );
        return None;
    }
    let (address, data) = body.split_once(',').unwrap_or((body, ""));
    if address.starts_with('P') || address.len() != 5 {
        report.add_type(Issue::UnsupportedSentence, n, address);
        return None;
    }
    let (talker, kind) = address.split_at(2);
    let needed = min_fields(kind);
    if needed == 0 {
        report.add_type(Issue::UnsupportedSentence, n, kind);
        return None;
    }
    let fields: Vec<&str> = data.split(',').collect();
    if fields.len() < needed {
        report.add(
            Issue::MissingField,
            n,
            format!("{kind} has {} of {needed} fields", fields.len()),
        );
        return None;
    }
    let sentence_of = |message_id| NmeaSentence {
        talker_id: talker,
        message_id,
        data,
        checksum: found,
    };
    let result = match kind {
        "GGA" => gga(sentence_of(SentenceType::GGA), &fields),
        "GST" => gst(sentence_of(SentenceType::GST), &fields, report, n),
        "HDT" => hdt(sentence_of(SentenceType::HDT), &fields),
        "DPT" => dpt(&fields, report, n),
        "RMC" => rmc(sentence_of(SentenceType::RMC)),
        _ => zda(sentence_of(SentenceType::ZDA)),
    };
    match result {
        Ok((tod, body)) => {
            if let Body::Tick = body {
                report.add(Issue::NoFix, n, format!("{kind} without a valid fix"));
            }
            Some(Record {
                line: n,
                host,
                tod,
                body,
            })
        }
        Err((issue, detail)) => {
            report.add(issue, n, format!("{kind}: {detail}"));
            None
        }
    }
}

type Parse = Result<(Option<f64>, Body), (Issue, String)>;

/// The crate's error in words for people: its parsing errors display as a parser's debug dump.
fn crate_error(e: nmea::Error<'_>) -> (Issue, String) {
    let text = match e {
        nmea::Error::ParsingError(_) => "a field is not in the form this sentence needs".to_string(),
        other => escape_controls(&other.to_string()),
    };
    (Issue::Malformed, text)
}

/// The text of field `i` as `f64` when the crate found a number there (see the module doc).
fn precise(fields: &[&str], i: usize, parsed: Option<f32>) -> Option<f64> {
    parsed.map(|v| {
        fields
            .get(i)
            .and_then(|f| f.trim().parse::<f64>().ok())
            .unwrap_or(f64::from(v))
    })
}

fn finite(name: &str, v: Option<f64>) -> Result<Option<f64>, (Issue, String)> {
    match v {
        Some(x) if !x.is_finite() => Err((Issue::NonFinite, format!("field `{name}` is {x}"))),
        _ => Ok(v),
    }
}

fn lat_lon(lat: Option<f64>, lon: Option<f64>) -> Result<Option<(f64, f64)>, (Issue, String)> {
    let (Some(lat), Some(lon)) = (finite("latitude", lat)?, finite("longitude", lon)?) else {
        return Ok(None);
    };
    if lat.abs() > 90.0 || lon.abs() > 180.0 {
        return Err((Issue::Malformed, format!("position {lat}, {lon} out of range")));
    }
    Ok(Some((lat, lon)))
}

fn gga(s: NmeaSentence<'_>, fields: &[&str]) -> Parse {
    let g = nmea::sentences::parse_gga(s).map_err(crate_error)?;
    let tod = g.fix_time.map(seconds_of_day);
    let quality = g.fix_type.unwrap_or(FixType::Invalid);
    if !quality.is_valid() {
        return Ok((tod, Body::Tick));
    }
    let Some((lat, lon)) = lat_lon(g.latitude, g.longitude)? else {
        return Err((Issue::MissingField, "latitude/longitude of a valid fix".into()));
    };
    let hdop = finite("hdop", precise(fields, 7, g.hdop))?;
    let alt_msl = finite("altitude", precise(fields, 8, g.altitude))?;
    let geoid_sep = finite("geoid separation", precise(fields, 10, g.geoid_separation))?;
    if hdop.is_some_and(|h| h <= 0.0) {
        return Err((Issue::Malformed, "HDOP is not positive".into()));
    }
    Ok((
        tod,
        Body::Gga(Gga {
            lat,
            lon,
            alt_msl,
            geoid_sep,
            hdop,
            quality,
        }),
    ))
}

/// The horizontal NE covariance of an error ellipse (see the module doc).
pub(crate) fn ellipse_covariance(major: f64, minor: f64, orientation_rad: f64) -> [[f64; 2]; 2] {
    let (s, c) = orientation_rad.sin_cos();
    let (a2, b2) = (major * major, minor * minor);
    let ne = (a2 - b2) * s * c;
    [[a2 * c * c + b2 * s * s, ne], [ne, a2 * s * s + b2 * c * c]]
}

fn gst(s: NmeaSentence<'_>, fields: &[&str], report: &mut FileReport, n: u64) -> Parse {
    let g = nmea::sentences::parse_gst(s).map_err(crate_error)?;
    let tod = g.time.map(seconds_of_day);
    let major = finite("semi-major σ", precise(fields, 2, g.ellipse_semi_major_sd))?;
    let minor = finite("semi-minor σ", precise(fields, 3, g.ellipse_semi_minor_sd))?;
    let orient = finite("orientation", precise(fields, 4, g.err_ellipse_orientation))?;
    let lat = finite("latitude σ", precise(fields, 5, g.lat_sd))?;
    let lon = finite("longitude σ", precise(fields, 6, g.long_sd))?;
    let alt = finite("altitude σ", precise(fields, 7, g.alt_sd))?;
    if [major, minor, lat, lon, alt].iter().flatten().any(|&v| v < 0.0) {
        return Err((Issue::Malformed, "negative σ".into()));
    }
    let ellipse = match (major, minor, orient) {
        (Some(a), Some(b), Some(o)) => Some(ellipse_covariance(a, b, o.to_radians())),
        _ => None,
    };
    let diagonal = lat.zip(lon).map(|(a, b)| [[a * a, 0.0], [0.0, b * b]]);
    let horizontal = match (ellipse, lat.zip(lon)) {
        (Some(e), Some((sl, so))) => {
            let tol = 0.05 * sl.max(so);
            if (e[0][0].sqrt() - sl).abs() <= tol && (e[1][1].sqrt() - so).abs() <= tol {
                e
            } else {
                report.add(
                    Issue::AssumedAccuracy,
                    n,
                    "GST error ellipse disagrees with its σ lat/lon: diagonal σ lat/lon used",
                );
                diagonal.unwrap_or(e)
            }
        }
        (Some(e), None) => e,
        (None, Some(_)) => diagonal.unwrap_or_default(),
        (None, None) => {
            return Err((
                Issue::MissingField,
                "σ latitude/longitude and error ellipse".into(),
            ));
        }
    };
    Ok((tod, Body::Gst(horizontal, alt)))
}

fn hdt(s: NmeaSentence<'_>, fields: &[&str]) -> Parse {
    let h = nmea::sentences::parse_hdt(s).map_err(crate_error)?;
    let Some(deg) = finite("heading", precise(fields, 0, h.heading))? else {
        return Err((Issue::MissingField, "heading".into()));
    };
    if !(0.0..=360.0).contains(&deg) {
        return Err((Issue::Malformed, format!("heading {deg}° out of range")));
    }
    Ok((None, Body::HdtDeg(deg)))
}

fn dpt(fields: &[&str], report: &mut FileReport, n: u64) -> Parse {
    let number = |i: usize, name: &str| -> Result<Option<f64>, (Issue, String)> {
        let f = fields.get(i).map_or("", |f| f.trim());
        if f.is_empty() {
            return Ok(None);
        }
        let v: f64 = f
            .parse()
            .map_err(|_| (Issue::Malformed, format!("`{}` is not a number", clip(f))))?;
        finite(name, Some(v))
    };
    let Some(depth) = number(0, "depth")? else {
        return Err((Issue::MissingField, "depth".into()));
    };
    if depth < 0.0 {
        return Err((Issue::Malformed, format!("negative depth {depth}")));
    }
    let offset = number(1, "offset")?.unwrap_or(0.0);
    number(2, "max range")?;
    // A negative offset is the distance from the transducer to the keel: depth + offset is the clearance
    // of the vehicle's lowest point, its altitude. A positive one is the distance to the water line (a
    // surface-vessel setting): adding it would turn altitude into water depth, so it is not applied.
    let altitude = if offset <= 0.0 {
        depth + offset
    } else {
        report.add(
            Issue::NotApplied,
            n,
            format!("DPT offset +{offset} m to the water line"),
        );
        depth
    };
    Ok((None, Body::DptAltitude(altitude.max(0.0))))
}

fn rmc(s: NmeaSentence<'_>) -> Parse {
    let r = nmea::sentences::parse_rmc(s).map_err(crate_error)?;
    let tod = r.fix_time.map(seconds_of_day);
    if r.status_of_fix == RmcStatusOfFix::Invalid {
        return Ok((tod, Body::Tick));
    }
    let lat_lon = lat_lon(r.lat, r.lon)?;
    let differential = r.status_of_fix == RmcStatusOfFix::Differential
        || r.faa_mode
            .is_some_and(|m| matches!(m, nmea::sentences::FaaMode::Differential));
    Ok((
        tod,
        Body::Rmc {
            date: r.fix_date,
            differential,
            lat_lon,
        },
    ))
}

fn zda(s: NmeaSentence<'_>) -> Parse {
    let z = nmea::sentences::parse_zda(s).map_err(crate_error)?;
    Ok((z.utc_time.map(seconds_of_day), Body::Zda(z.utc_date())))
}

/// Day index (0 = the day of the first timed sentence) of each record with a time of day.
fn day_indices(records: &[Record]) -> Vec<Option<i64>> {
    let mut day = 0i64;
    let mut prev: Option<f64> = None;
    records
        .iter()
        .map(|r| {
            let t = r.tod?;
            if let Some(p) = prev {
                if t < p - 43_200.0 {
                    day += 1;
                } else if t > p + 43_200.0 {
                    day -= 1;
                }
            }
            prev = Some(t);
            Some(day)
        })
        .collect()
}

fn anchor_date(body: &Body) -> Option<NaiveDate> {
    match body {
        Body::Rmc { date, .. } | Body::Zda(date) => *date,
        _ => None,
    }
}

fn shift_days(date: NaiveDate, days: i64) -> Option<NaiveDate> {
    if days >= 0 {
        date.checked_add_days(Days::new(days as u64))
    } else {
        date.checked_sub_days(Days::new(days.unsigned_abs()))
    }
}

/// The date of day index 0 according to the file's own RMC/ZDA.
fn day_zero(records: &[Record]) -> Option<NaiveDate> {
    let days = day_indices(records);
    records
        .iter()
        .zip(&days)
        .find_map(|(r, d)| shift_days(anchor_date(&r.body)?, -(*d)?))
}

fn uere(opts: &NmeaOptions, q: FixType) -> f64 {
    match q {
        FixType::Rtk => opts.uere_rtk_fixed_m,
        FixType::FloatRtk => opts.uere_rtk_float_m,
        FixType::DGps | FixType::Pps => opts.uere_dgps_m,
        _ => opts.uere_gps_m,
    }
}

/// A fix's covariance from HDOP × UERE (see the module doc).
fn dop_covariance(opts: &NmeaOptions, hdop: f64, q: FixType) -> [[f64; 3]; 3] {
    let sigma_2d = hdop * uere(opts, q);
    let axis = sigma_2d / std::f64::consts::SQRT_2;
    let down = opts.vertical_over_horizontal * sigma_2d;
    types::cov3_diag([axis, axis, down])
}

fn resolve(f: FileRecords, borrowed: Option<&(NaiveDate, PathBuf)>, opts: &ImportOptions) -> Parsed {
    let no = &opts.nmea;
    let mut out = Parsed {
        samples: Vec::new(),
        report: f.report,
    };
    let records = f.records;
    let days = day_indices(&records);

    let mut day0: Option<NaiveDate> = None;
    for (r, d) in records.iter().zip(&days) {
        let (Some(date), Some(d)) = (anchor_date(&r.body), d) else {
            continue;
        };
        let Some(d0) = shift_days(date, -d) else { continue };
        match day0 {
            None => day0 = Some(d0),
            Some(first) if first != d0 => {
                let expected = shift_days(first, *d).map_or_else(String::new, |e| e.to_string());
                out.report.add(
                    Issue::DateDisagrees,
                    r.line,
                    format!("{date}, expected {expected}"),
                );
            }
            Some(_) => {}
        }
    }
    let day0 = day0.or(opts.date).or_else(|| {
        let (date, from) = borrowed?;
        if let Some(r) = records.iter().find(|r| r.tod.is_some() && r.host.is_none()) {
            out.report.add(
                Issue::DateAssumed,
                r.line,
                format!("no RMC/ZDA: date {date} of {}", from.display()),
            );
        }
        Some(*date)
    });

    // Sentence times (Unix seconds) and effective times (host time when present).
    let sentence_time: Vec<Option<f64>> = records
        .iter()
        .zip(&days)
        .map(|(r, d)| Some(unix_s(shift_days(day0?, (*d)?)?, r.tod?)))
        .collect();
    let mut effective: Vec<Option<f64>> = Vec::with_capacity(records.len());
    let mut last_timed: Option<f64> = None;
    let first_timed = records
        .iter()
        .zip(&sentence_time)
        .find_map(|(r, s)| r.host.or(*s).filter(|_| r.tod.is_some()));
    for (r, s) in records.iter().zip(&sentence_time) {
        let t = if r.tod.is_some() {
            let t = r.host.or(*s);
            if t.is_some() {
                last_timed = t;
            }
            t
        } else {
            r.host.or(last_timed).or(first_timed)
        };
        effective.push(t);
    }

    // GSTs by unwrapped time of day, for pairing with GGAs.
    let unwrapped = |i: usize| Some(days[i]? as f64 * 86_400.0 + records[i].tod?);
    let mut gsts: Vec<(f64, usize)> = (0..records.len())
        .filter(|&i| matches!(records[i].body, Body::Gst(..)))
        .filter_map(|i| Some((unwrapped(i)?, i)))
        .collect();
    gsts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let nearest_gst = |t: f64| -> Option<usize> {
        let k = gsts.partition_point(|g| g.0 < t);
        [k.checked_sub(1), Some(k)]
            .into_iter()
            .flatten()
            .filter_map(|j| gsts.get(j))
            .filter(|g| (g.0 - t).abs() <= no.gst_max_dt_s)
            .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
            .map(|g| g.1)
    };
    let any_gga = records.iter().any(|r| matches!(r.body, Body::Gga(_)));
    // Without an effective time, a record lacks a date when the file has times of day, else any time.
    let any_timed = records.iter().any(|r| r.tod.is_some());

    for (i, r) in records.iter().enumerate() {
        let produces = match &r.body {
            Body::Gga(_) | Body::HdtDeg(_) | Body::DptAltitude(_) => true,
            Body::Rmc { lat_lon: Some(_), .. } => !any_gga,
            _ => false,
        };
        if !produces {
            continue;
        }
        let Some(time) = effective[i] else {
            if any_timed {
                out.report.add(
                    Issue::NoDate,
                    r.line,
                    "time of day without a date (no RMC/ZDA in the import): give the date",
                );
            } else {
                out.report.add(
                    Issue::NoTime,
                    r.line,
                    "no host time and no timed sentence in the file",
                );
            }
            continue;
        };
        let message = match &r.body {
            Body::Gga(g) => {
                let gst = unwrapped(i)
                    .and_then(nearest_gst)
                    .and_then(|j| match &records[j].body {
                        Body::Gst(h, d) => Some((*h, *d)),
                        _ => None,
                    });
                let mut covariance = match gst {
                    Some((h, down)) => {
                        let down =
                            down.unwrap_or_else(|| no.vertical_over_horizontal * (h[0][0] + h[1][1]).sqrt());
                        [
                            [h[0][0], h[0][1], 0.0],
                            [h[1][0], h[1][1], 0.0],
                            [0.0, 0.0, down * down],
                        ]
                    }
                    None => {
                        let hdop = g.hdop.unwrap_or_else(|| {
                            out.report.add(
                                Issue::AssumedAccuracy,
                                r.line,
                                format!("no GST, no HDOP: HDOP {} assumed", no.assumed_hdop),
                            );
                            no.assumed_hdop
                        });
                        if g.hdop.is_some() {
                            out.report
                                .add(Issue::AssumedAccuracy, r.line, "no GST: σ from HDOP × UERE");
                        }
                        dop_covariance(no, hdop, g.quality)
                    }
                };
                let height_m = match (g.alt_msl, g.geoid_sep) {
                    (Some(h), Some(n)) => h + n,
                    (Some(h), None) => {
                        out.report.add(
                            Issue::HeightNotEllipsoidal,
                            r.line,
                            "no geoid separation: height above mean sea level",
                        );
                        h
                    }
                    (None, _) => {
                        out.report.add(
                            Issue::HeightNotEllipsoidal,
                            r.line,
                            "no altitude: height 0 with a large σ",
                        );
                        covariance[2][2] = no.unknown_height_sigma_m.powi(2);
                        0.0
                    }
                };
                Message::Gps(GpsFix {
                    time,
                    latitude_deg: g.lat,
                    longitude_deg: g.lon,
                    height_m,
                    covariance,
                })
            }
            Body::Rmc {
                differential,
                lat_lon: Some((lat, lon)),
                ..
            } => {
                out.report.add(
                    Issue::AssumedAccuracy,
                    r.line,
                    "RMC-only fix: σ from the assumed HDOP × UERE",
                );
                out.report.add(
                    Issue::HeightNotEllipsoidal,
                    r.line,
                    "RMC-only fix: height 0 with a large σ",
                );
                let q = if *differential {
                    FixType::DGps
                } else {
                    FixType::Gps
                };
                let mut covariance = dop_covariance(no, no.assumed_hdop, q);
                covariance[2][2] = no.unknown_height_sigma_m.powi(2);
                Message::Gps(GpsFix {
                    time,
                    latitude_deg: *lat,
                    longitude_deg: *lon,
                    height_m: 0.0,
                    covariance,
                })
            }
            Body::HdtDeg(deg) => Message::Heading(Heading {
                time,
                yaw_rad: wrap_angle(deg.to_radians()),
                variance_rad2: no.heading_sigma_rad.powi(2),
            }),
            Body::DptAltitude(a) => Message::Altitude(Altitude {
                time,
                altitude_m: *a,
                variance_m2: no.altitude_sigma_m.powi(2),
            }),
            _ => continue,
        };
        out.push(r.line, Clock::Unix, message);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::{clip, crate_error, escape_controls};

    #[test]
    fn echoed_text_has_its_control_characters_escaped() {
        assert_eq!(escape_controls("a\u{1b}[31mb\r"), "a\\u{1b}[31mb\\r");
        assert_eq!(clip("\u{7}x"), "\\u{7}x");
        assert!(clip(&"y".repeat(30)).ends_with('…'));
    }

    #[test]
    fn the_crates_parse_errors_read_as_words_not_debug_dumps() {
        let body = "GPGGA,092750.000,53x1.6802,N,00630.3372,W,1,8,1.03,61.7,M,55.2,M,,";
        let checksum = body.bytes().fold(0u8, |x, b| x ^ b);
        let sentence = format!("${body}*{checksum:02X}");
        let e = nmea::parse_str(&sentence).unwrap_err();
        assert!(matches!(e, nmea::Error::ParsingError(_)), "{e:?}");
        let (_, text) = crate_error(e);
        assert_eq!(text, "a field is not in the form this sentence needs");
    }
}
