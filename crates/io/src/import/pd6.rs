//! Teledyne RDI PD6: the ASCII output of RDI DVLs (WorkHorse Navigator, Pathfinder, …), one ensemble as
//! lines `:SA` (attitude), `:TS` (time and scaling), `:WI :WS :WE :WD` (water mass), `:BI :BS :BE :BD`
//! (bottom track in instrument, ship and earth axes, and earth distance).
//!
//! Field definitions follow the Teledyne RDI *Pathfinder DVL Guide* (P/N 95B-6116-00, April 2018), Table 50
//! "Pathfinder Output Data Format (PD6)", and the WorkHorse *Commands and Output Data Format* guide:
//! velocities in mm/s with −32768 meaning bad, status `A` good / `V` bad, distances in m, and — unlike PD0 —
//! the sign convention that the bottom is still and the vehicle moves (+ = ship moving forward, to
//! starboard, away from the bottom). There is no checksum in PD6; a line that does not have the manual's
//! fields is counted as malformed.
//!
//! What becomes a message:
//! - `:BS` → [`DvlVelocity`] in the Fossen body frame {V}: u = longitudinal (forward), v = transverse
//!   (starboard), w = −normal (RDI's normal is up, away from the bottom; Fossen's z is down). This assumes
//!   the DVL's ship axes are the vehicle's, i.e. its alignment (EA) was set so that ship forward is the
//!   vehicle's bow. `bottom_lock` is false when the status is `V` or any component is −32768 (a bad
//!   component is then written as 0, to be ignored with the lock).
//!   Covariance: for a four-beam Janus head at beam angle θ with independent beam errors σ,
//!   x = (b1 − b2)/(2 sin θ), y = (b4 − b3)/(2 sin θ), z = Σb/(4 cos θ), so
//!   var(x) = var(y) = σ²/(2 sin²θ), var(z) = σ²/(4 cos²θ) and all covariances vanish; a rotation about z
//!   (the alignment) leaves it unchanged.
//! - `:BD` range to bottom → [`Altitude`] (when positive and the ensemble has bottom lock).
//! - `:SA` heading → [`Heading`] only when [`Pd6Options::emit_heading`] (a DVL's compass is usually worse
//!   than the vehicle's).
//! - `:TS` gives the ensemble time (`YYMMDDHHmmsshh`, UTC); a host-time prefix on a line overrides it.
//! - `:BI`, `:BE` are checked but not kept (the ship frame is the one navigation needs); water-mass lines
//!   are counted as ignored.

use chrono::NaiveDate;
use serde::{Deserialize, Serialize};
use std::path::Path;
use types::{Altitude, DvlVelocity, Heading, Message, wrap_angle};

use super::clock::{split_host_prefix, unix_s};
use super::lines::{BoundedLines, RawLine};
use super::nmea0183::clip;
use super::{Clock, Format, ImportError, ImportOptions, Issue, Parsed, io_error};
use std::io::BufRead;

/// The "bad velocity" marker of RDI formats.
pub const BAD_VELOCITY: i64 = -32768;

/// PD6 parameters. SI units, radians.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Pd6Options {
    /// σ of one beam's radial velocity, m/s.
    pub beam_sigma_mps: f64,
    /// Beam angle from the DVL axis, rad (30° for WorkHorse Navigator and Pathfinder).
    pub beam_angle_rad: f64,
    /// Write `:SA` headings as heading messages.
    pub emit_heading: bool,
    /// σ of an `:SA` heading, rad.
    pub heading_sigma_rad: f64,
    /// Write `:BD` ranges to the bottom as altitude messages.
    pub emit_altitude: bool,
    /// σ of a `:BD` range to the bottom, m.
    pub altitude_sigma_m: f64,
}

impl Default for Pd6Options {
    fn default() -> Self {
        Self {
            beam_sigma_mps: 0.01,
            beam_angle_rad: 30f64.to_radians(),
            emit_heading: false,
            heading_sigma_rad: 2f64.to_radians(),
            emit_altitude: true,
            altitude_sigma_m: 0.05,
        }
    }
}

impl Pd6Options {
    /// The velocity covariance in {V} (see the module doc), (m/s)².
    pub fn covariance(&self) -> types::Cov3 {
        let s2 = self.beam_sigma_mps * self.beam_sigma_mps;
        let (sin, cos) = self.beam_angle_rad.sin_cos();
        let horizontal = s2 / (2.0 * sin * sin);
        let vertical = s2 / (4.0 * cos * cos);
        [
            [horizontal, 0.0, 0.0],
            [0.0, horizontal, 0.0],
            [0.0, 0.0, vertical],
        ]
    }
}

/// One line of an ensemble that yields a message, with what it needs to be timed.
#[derive(Debug, Clone, Copy)]
struct Pending<T> {
    line: u64,
    host: Option<f64>,
    value: T,
}

#[derive(Debug, Default)]
struct Ensemble {
    seen: Vec<&'static str>,
    ts: Option<f64>,
    heading_deg: Option<Pending<f64>>,
    /// Fossen u, v, w in m/s and the bottom lock.
    velocity: Option<Pending<([f64; 3], bool)>>,
    range_m: Option<Pending<f64>>,
}

type Fields<'a> = Vec<&'a str>;
type Check<T> = Result<T, (Issue, String)>;

fn need(fields: &Fields<'_>, n: usize, id: &str) -> Check<()> {
    if fields.len() < n || fields[..n].iter().any(|f| f.is_empty()) {
        Err((
            Issue::MissingField,
            format!(
                ":{id} needs {n} fields, has {}",
                fields.iter().filter(|f| !f.is_empty()).count()
            ),
        ))
    } else {
        Ok(())
    }
}

fn float(f: &str, name: &str) -> Check<f64> {
    let v: f64 = f
        .parse()
        .map_err(|_| (Issue::Malformed, format!("{name}: `{}` is not a number", clip(f))))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err((Issue::NonFinite, format!("field `{name}` is {v}")))
    }
}

/// A velocity in mm/s, `None` for the bad marker.
fn velocity(f: &str, name: &str) -> Check<Option<f64>> {
    let v: i64 = f.parse().map_err(|_| {
        (
            Issue::Malformed,
            format!("{name}: `{}` is not an integer", clip(f)),
        )
    })?;
    Ok(if v == BAD_VELOCITY {
        None
    } else {
        Some(v as f64 / 1000.0)
    })
}

fn status(f: &str) -> Check<bool> {
    match f {
        "A" => Ok(true),
        "V" => Ok(false),
        other => Err((
            Issue::Malformed,
            format!("status `{}` is neither A nor V", clip(other)),
        )),
    }
}

/// `YYMMDDHHmmsshh` → Unix seconds.
fn timestamp(f: &str) -> Check<f64> {
    let bad = || {
        (
            Issue::Malformed,
            format!("time `{}` is not YYMMDDHHmmsshh", clip(f)),
        )
    };
    if f.len() != 14 || !f.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad());
    }
    let n = |i: usize| -> u32 { f[i..i + 2].parse().unwrap_or(99) };
    let yy = n(0) as i32;
    let year = if yy < 80 { 2000 + yy } else { 1900 + yy };
    let date = NaiveDate::from_ymd_opt(year, n(2), n(4)).ok_or_else(bad)?;
    let (h, m, s, c) = (n(6), n(8), n(10), n(12));
    if h > 23 || m > 59 || s > 60 {
        return Err(bad());
    }
    Ok(unix_s(
        date,
        f64::from(h * 3600 + m * 60 + s) + f64::from(c) / 100.0,
    ))
}

pub(crate) fn import(path: &Path, input: impl BufRead, opts: &ImportOptions) -> Result<Parsed, ImportError> {
    let mut lines = BoundedLines::new(input, opts.max_line_bytes);
    let mut out = Parsed::new(path, Format::Pd6);
    let mut ens = Ensemble::default();
    while let Some((n, raw)) = lines.next_line().map_err(|e| io_error(path, e))? {
        out.report.lines = n;
        let text = match raw {
            RawLine::NonUtf8 => {
                out.report.add(Issue::NonUtf8, n, "");
                continue;
            }
            RawLine::TooLong(len) => {
                out.report.add(Issue::LineTooLong, n, format!("{len} bytes"));
                continue;
            }
            RawLine::Text(t) => t.trim(),
        };
        if text.is_empty() || text.starts_with('#') {
            out.report.add(Issue::Comment, n, "");
            continue;
        }
        let (host, sentence) = match split_host_prefix(text, ':') {
            Ok(x) => x,
            Err(token) => {
                out.report.add(
                    Issue::BadHostTime,
                    n,
                    format!("`{}` is neither a PD6 line nor a host time", clip(token)),
                );
                continue;
            }
        };
        let Some(id) = sentence.get(1..3).filter(|_| sentence.starts_with(':')) else {
            out.report.add(
                Issue::Malformed,
                n,
                format!("`{}` is not a PD6 line", clip(sentence)),
            );
            continue;
        };
        let Some(rest) = sentence[3..].strip_prefix(',') else {
            out.report.add(
                Issue::Malformed,
                n,
                format!("`{}`: no `,` after the identifier", clip(sentence)),
            );
            continue;
        };
        let fields: Fields<'_> = rest.split(',').map(str::trim).collect();
        let id: &'static str = match id {
            "SA" => "SA",
            "TS" => "TS",
            "BI" => "BI",
            "BS" => "BS",
            "BE" => "BE",
            "BD" => "BD",
            "WI" | "WS" | "WE" | "WD" | "RA" | "HM" => {
                out.report.add_type(Issue::Ignored, n, id);
                continue;
            }
            other => {
                out.report.add_type(Issue::UnsupportedSentence, n, other);
                continue;
            }
        };
        if ens.seen.contains(&id) {
            flush(std::mem::take(&mut ens), &mut out, opts);
        }
        ens.seen.push(id);
        if let Err((issue, detail)) = parse_into(&mut ens, id, &fields, n, host) {
            out.report.add(issue, n, detail);
        }
    }
    flush(ens, &mut out, opts);
    Ok(out)
}

fn parse_into(ens: &mut Ensemble, id: &str, f: &Fields<'_>, line: u64, host: Option<f64>) -> Check<()> {
    match id {
        "SA" => {
            need(f, 3, id)?;
            float(f[0], "pitch")?;
            float(f[1], "roll")?;
            let heading = float(f[2], "heading")?;
            ens.heading_deg = Some(Pending {
                line,
                host,
                value: heading,
            });
        }
        "TS" => {
            need(f, 6, id)?;
            let t = timestamp(f[0])?;
            for (v, name) in f[1..6]
                .iter()
                .zip(["salinity", "temperature", "depth", "speed of sound", "BIT"])
            {
                float(v, name)?;
            }
            ens.ts = Some(t);
        }
        "BI" => {
            need(f, 5, id)?;
            for (v, name) in f[..4].iter().zip(["x", "y", "z", "error"]) {
                velocity(v, name)?;
            }
            status(f[4])?;
        }
        "BS" => {
            need(f, 4, id)?;
            let t = velocity(f[0], "transverse")?;
            let l = velocity(f[1], "longitudinal")?;
            let n = velocity(f[2], "normal")?;
            let good = status(f[3])?;
            let lock = good && t.is_some() && l.is_some() && n.is_some();
            let uvw = [l.unwrap_or(0.0), t.unwrap_or(0.0), n.map_or(0.0, |n| -n)];
            ens.velocity = Some(Pending {
                line,
                host,
                value: (uvw, lock),
            });
        }
        "BE" => {
            need(f, 4, id)?;
            for (v, name) in f[..3].iter().zip(["east", "north", "up"]) {
                velocity(v, name)?;
            }
            status(f[3])?;
        }
        _ => {
            need(f, 5, id)?;
            for (v, name) in f[..3]
                .iter()
                .zip(["east distance", "north distance", "up distance"])
            {
                float(v, name)?;
            }
            let range = float(f[3], "range to bottom")?;
            float(f[4], "time since last good velocity")?;
            ens.range_m = Some(Pending {
                line,
                host,
                value: range,
            });
        }
    }
    Ok(())
}

fn flush(ens: Ensemble, out: &mut Parsed, opts: &ImportOptions) {
    let p = &opts.pd6;
    let timed = |line: u64, host: Option<f64>, out: &mut Parsed| -> Option<f64> {
        let t = host.or(ens.ts);
        if t.is_none() {
            out.report
                .add(Issue::NoTime, line, "no host time and no :TS in the ensemble");
        }
        t
    };
    if p.emit_heading
        && let Some(h) = ens.heading_deg
        && let Some(time) = timed(h.line, h.host, out)
    {
        let m = Heading {
            time,
            yaw_rad: wrap_angle(h.value.to_radians()),
            variance_rad2: p.heading_sigma_rad.powi(2),
        };
        out.push(h.line, Clock::Unix, Message::Heading(m));
    }
    let lock = ens.velocity.map(|v| v.value.1);
    if let Some(v) = ens.velocity
        && let Some(time) = timed(v.line, v.host, out)
    {
        let ([u, vv, w], bottom_lock) = v.value;
        if !bottom_lock {
            out.report.add(
                Issue::NoFix,
                v.line,
                "bottom track not locked (status V or bad value)",
            );
        }
        let m = DvlVelocity {
            time,
            u,
            v: vv,
            w,
            covariance: p.covariance(),
            bottom_lock,
            beam_range_m: [None; 3],
        };
        out.push(v.line, Clock::Unix, Message::Dvl(m));
    }
    if p.emit_altitude
        && let Some(r) = ens.range_m
        && r.value > 0.0
        && lock != Some(false)
        && let Some(time) = timed(r.line, r.host, out)
    {
        let m = Altitude {
            time,
            altitude_m: r.value,
            variance_m2: p.altitude_sigma_m.powi(2),
        };
        out.push(r.line, Clock::Unix, Message::Altitude(m));
    }
}
