//! Generic CSV of timestamped values: the header names the fields of one channel's message.
//!
//! The first column is `time`; the others are the message's fields by name, in any order, with arrays
//! flattened the way [`csv_columns`] spells them (`covariance_0_1` is row 0, column 1). The fields come from
//! the channel's JSON Schema, so a message type added to `types` is importable without touching this file.
//! An unknown, duplicated or missing column rejects the file (naming line and column); a bad row costs
//! that row and one count in the report.

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use std::path::Path;
use types::Message;

use super::clock::{parse_iso8601, parse_unix_seconds};
use super::lines::{BoundedLines, RawLine};
use super::nmea0183::clip;
use super::{Clock, Format, ImportError, ImportOptions, Issue, Parsed, UnknownName, io_error};
use std::io::BufRead;

/// How the `time` column of a CSV is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CsvTime {
    /// Decided by the first row: ISO 8601 if it has a `-`, Unix seconds if ≥ 10⁹ (after 2001-09-09),
    /// dive seconds otherwise.
    Auto,
    /// Seconds on the dive clock.
    Dive,
    /// Unix seconds, UTC.
    Unix,
    /// ISO 8601 / RFC 3339, UTC unless an offset is given.
    Iso,
}

impl std::str::FromStr for CsvTime {
    type Err = UnknownName;
    fn from_str(s: &str) -> Result<Self, UnknownName> {
        match s {
            "auto" => Ok(CsvTime::Auto),
            "dive" => Ok(CsvTime::Dive),
            "unix" => Ok(CsvTime::Unix),
            "iso" => Ok(CsvTime::Iso),
            other => Err(UnknownName {
                kind: "time kind",
                name: other.to_string(),
                expected: "auto, dive, unix or iso",
            }),
        }
    }
}

/// The shape of one message field.
#[derive(Debug, Clone, PartialEq)]
enum Shape {
    Number,
    Integer,
    Bool,
    Text,
    Array(usize, Box<Shape>),
    /// An `Option`: an empty cell is `None`, and a file may leave the column out.
    Nullable(Box<Shape>),
}

fn shape_of(schema: &Value) -> Option<Shape> {
    let ty = match schema.get("type")? {
        Value::String(s) => s.as_str(),
        // `["number", "null"]` is an Option of its inner type.
        Value::Array(a) => {
            let inner = a.iter().filter_map(Value::as_str).find(|t| *t != "null")?;
            let mut one = schema.clone();
            one["type"] = Value::from(inner);
            let shape = shape_of(&one)?;
            return Some(if a.iter().any(|t| t == "null") {
                Shape::Nullable(Box::new(shape))
            } else {
                shape
            });
        }
        _ => return None,
    };
    Some(match ty {
        "number" => Shape::Number,
        "integer" => Shape::Integer,
        "boolean" => Shape::Bool,
        "string" => Shape::Text,
        "array" => {
            let n = schema.get("maxItems")?.as_u64()?;
            if schema.get("minItems")?.as_u64()? != n {
                return None;
            }
            Shape::Array(n as usize, Box::new(shape_of(schema.get("items")?)?))
        }
        _ => return None,
    })
}

fn flatten(name: &str, shape: &Shape, out: &mut Vec<(String, Shape)>) {
    match shape {
        Shape::Array(n, inner) => {
            for i in 0..*n {
                flatten(&format!("{name}_{i}"), inner, out);
            }
        }
        Shape::Nullable(inner) if matches!(**inner, Shape::Array(..)) => {
            let Shape::Array(n, item) = &**inner else {
                unreachable!()
            };
            flatten(
                name,
                &Shape::Array(*n, Box::new(Shape::Nullable(item.clone()))),
                out,
            );
        }
        leaf => out.push((name.to_string(), leaf.clone())),
    }
}

/// A value of `shape` that every field type accepts (zero, false, empty).
fn placeholder(shape: &Shape) -> Value {
    match shape {
        Shape::Number | Shape::Integer => Value::from(0),
        Shape::Bool => Value::from(false),
        Shape::Text => Value::from(""),
        Shape::Array(n, inner) => Value::Array((0..*n).map(|_| placeholder(inner)).collect()),
        Shape::Nullable(inner) => placeholder(inner),
    }
}

/// The fields of a channel's message (except `time`) with their shapes, in the export's column order.
fn fields(channel: &str) -> Option<Vec<(String, Shape)>> {
    let schema = Message::json_schema(channel)?;
    let props = schema.as_value().get("properties")?.as_object()?;
    let mut flat = Vec::new();
    let mut sample = Map::new();
    for (name, s) in props {
        let shape = shape_of(s)?;
        sample.insert(name.clone(), placeholder(&shape));
        if name != "time" {
            flatten(name, &shape, &mut flat);
        }
    }
    // The CSV export names and orders the columns (declaration order, which the schema's map loses);
    // asking it for a placeholder message keeps import and export spelled the same by construction.
    let message = Message::from_json(channel, Value::Object(sample).to_string().as_bytes()).ok()?;
    let order = crate::log::flatten_message(&message).ok()?;
    let mut out = Vec::with_capacity(flat.len());
    for (name, _) in order.into_iter().skip(1) {
        let k = flat.iter().position(|(f, _)| *f == name)?;
        out.push(flat.swap_remove(k));
    }
    out.extend(flat);
    Some(out)
}

/// The CSV columns of a channel: `time`, then its fields with arrays flattened (`covariance_0_0`, …), as
/// `log export` writes them. `None` for an unknown channel.
pub fn csv_columns(channel: &str) -> Option<Vec<String>> {
    let mut cols = vec!["time".to_string()];
    cols.extend(fields(channel)?.into_iter().map(|(n, _)| n));
    Some(cols)
}

/// Splits one CSV line into fields (quotes as in RFC 4180, through the `csv` crate).
fn split_record(line: &str) -> Result<Vec<String>, csv::Error> {
    let mut r = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(line.as_bytes());
    let mut rec = csv::StringRecord::new();
    match r.read_record(&mut rec) {
        Ok(true) => Ok(rec.iter().map(|f| f.trim().to_string()).collect()),
        Ok(false) => Ok(Vec::new()),
        Err(e) => Err(e),
    }
}

pub(crate) fn import(path: &Path, input: impl BufRead, opts: &ImportOptions) -> Result<Parsed, ImportError> {
    let channel = match &opts.channel {
        Some(c) => c.clone(),
        None => path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
    };
    let Some(schema_fields) = fields(&channel) else {
        return Err(ImportError::UnknownChannel {
            path: path.to_path_buf(),
            channel,
        });
    };
    let header_error = |line: u64, column: usize, message: String| ImportError::CsvHeader {
        path: path.to_path_buf(),
        line,
        column,
        message,
    };
    let mut lines = BoundedLines::new(input, opts.max_line_bytes);
    let mut out = Parsed::new(path, Format::Csv);

    // The header: the first line that is not blank.
    let header: Vec<String> = loop {
        let Some((n, raw)) = lines.next_line().map_err(|e| io_error(path, e))? else {
            return Err(header_error(1, 1, "empty file: no header".into()));
        };
        out.report.lines = n;
        let text = match raw {
            RawLine::Text(t) => t,
            RawLine::NonUtf8 => return Err(header_error(n, 1, "header is not UTF-8".into())),
            RawLine::TooLong(len) => return Err(header_error(n, 1, format!("header of {len} bytes"))),
        };
        if text.trim().is_empty() {
            continue;
        }
        let h = split_record(text).map_err(|e| header_error(n, 1, e.to_string()))?;
        if h.first().map(String::as_str) != Some("time") {
            return Err(header_error(
                n,
                1,
                format!("the first column must be `time`, not `{}`", clip(&h[0])),
            ));
        }
        // Column i of the file → index into `schema_fields` (None for `time`).
        let mut seen = vec![false; schema_fields.len()];
        for (i, name) in h.iter().enumerate().skip(1) {
            let Some(k) = schema_fields.iter().position(|(f, _)| f == name) else {
                let known: Vec<&str> = schema_fields.iter().map(|(f, _)| f.as_str()).collect();
                return Err(header_error(
                    n,
                    i + 1,
                    format!(
                        "`{}` is not a field of `{channel}` (fields: {})",
                        clip(name),
                        known.join(", ")
                    ),
                ));
            };
            if seen[k] {
                return Err(header_error(n, i + 1, format!("column `{name}` appears twice")));
            }
            seen[k] = true;
        }
        // An optional field may be left out (a file written before it existed): it reads as `None`.
        if let Some(k) = seen
            .iter()
            .zip(&schema_fields)
            .position(|(s, (_, shape))| !s && !matches!(shape, Shape::Nullable(_)))
        {
            return Err(header_error(
                n,
                h.len() + 1,
                format!("missing column `{}` of `{channel}`", schema_fields[k].0),
            ));
        }
        break h;
    };
    let shapes: Vec<&Shape> = header[1..]
        .iter()
        .map(|name| {
            &schema_fields
                .iter()
                .find(|(f, _)| f == name)
                .expect("checked above")
                .1
        })
        .collect();

    let mut time_kind = opts.csv_time;
    while let Some((n, raw)) = lines.next_line().map_err(|e| io_error(path, e))? {
        out.report.lines = n;
        let text = match raw {
            RawLine::Text(t) => t,
            RawLine::NonUtf8 => {
                out.report.add(Issue::NonUtf8, n, "");
                continue;
            }
            RawLine::TooLong(len) => {
                out.report.add(Issue::LineTooLong, n, format!("{len} bytes"));
                continue;
            }
        };
        if text.trim().is_empty() || text.starts_with('#') {
            out.report.add(Issue::Comment, n, "");
            continue;
        }
        match row(text, &header, &shapes, &mut time_kind) {
            Ok((clock, json)) => match Message::from_json(&channel, json.as_bytes()) {
                Ok(m) => out.push(n, clock, m),
                Err(e) => out.report.add(Issue::Malformed, n, e.to_string()),
            },
            Err((issue, detail)) => out.report.add(issue, n, detail),
        }
    }
    Ok(out)
}

/// Parses one data row into the message's JSON and the clock of its time.
fn row(
    text: &str,
    header: &[String],
    shapes: &[&Shape],
    time_kind: &mut CsvTime,
) -> Result<(Clock, String), (Issue, String)> {
    let cells = split_record(text).map_err(|e| (Issue::Malformed, e.to_string()))?;
    if cells.len() != header.len() {
        return Err((
            Issue::MissingField,
            format!("{} columns, the header has {}", cells.len(), header.len()),
        ));
    }
    let t = cells[0].as_str();
    if t.is_empty() {
        return Err((Issue::MissingField, "column 1 `time` is empty".into()));
    }
    if *time_kind == CsvTime::Auto {
        *time_kind = if t.contains('-') && !t.starts_with('-') {
            CsvTime::Iso
        } else if t.parse::<f64>().is_ok_and(|v| v >= 1e9) {
            CsvTime::Unix
        } else {
            CsvTime::Dive
        };
    }
    let bad_time = || {
        (
            Issue::Malformed,
            format!("column 1 `time`: `{}` is not {:?} time", clip(t), time_kind),
        )
    };
    let (clock, time) = match *time_kind {
        CsvTime::Iso => (Clock::Unix, parse_iso8601(t).ok_or_else(bad_time)?),
        CsvTime::Unix => (Clock::Unix, parse_unix_seconds(t).ok_or_else(bad_time)?),
        _ => {
            let v: f64 = t.parse().map_err(|_| bad_time())?;
            if !v.is_finite() {
                return Err((Issue::NonFinite, "column 1 `time`".into()));
            }
            (Clock::Dive, v)
        }
    };
    let mut flat = Map::new();
    flat.insert("time".into(), Value::from(time));
    for (i, (cell, shape)) in cells[1..].iter().zip(shapes).enumerate() {
        let col = || format!("column {} `{}`", i + 2, header[i + 1]);
        let (shape, nullable) = match shape {
            Shape::Nullable(inner) => (&**inner, true),
            other => (*other, false),
        };
        let v = match shape {
            _ if cell.is_empty() && nullable => Value::Null,
            _ if cell.is_empty() => return Err((Issue::MissingField, format!("{} is empty", col()))),
            Shape::Number => {
                let v: f64 = cell.parse().map_err(|_| {
                    (
                        Issue::Malformed,
                        format!("{}: `{}` is not a number", col(), clip(cell)),
                    )
                })?;
                if !v.is_finite() {
                    return Err((Issue::NonFinite, format!("{} is {v}", col())));
                }
                Value::from(v)
            }
            Shape::Integer => Value::from(cell.parse::<i64>().map_err(|_| {
                (
                    Issue::Malformed,
                    format!("{}: `{}` is not an integer", col(), clip(cell)),
                )
            })?),
            Shape::Bool => Value::from(match cell.to_ascii_lowercase().as_str() {
                "true" | "1" => true,
                "false" | "0" => false,
                _ => {
                    return Err((
                        Issue::Malformed,
                        format!("{}: `{}` is not true/false", col(), clip(cell)),
                    ));
                }
            }),
            _ => Value::from(cell.as_str()),
        };
        flat.insert(header[i + 1].clone(), v);
    }
    Ok((clock, unflatten(flat)))
}

/// Rebuilds nested arrays from flattened names (`covariance_1_2`) and serialises the message.
fn unflatten(flat: Map<String, Value>) -> String {
    fn put(slot: &mut Value, idx: &[usize], v: Value) {
        let Some((&i, rest)) = idx.split_first() else {
            *slot = v;
            return;
        };
        if !slot.is_array() {
            *slot = Value::Array(Vec::new());
        }
        if let Some(arr) = slot.as_array_mut() {
            while arr.len() <= i {
                arr.push(Value::Null);
            }
            put(&mut arr[i], rest, v);
        }
    }
    let mut obj = Map::new();
    for (name, v) in flat {
        let mut parts: Vec<&str> = name.split('_').collect();
        let mut idx = Vec::new();
        while let Some(last) = parts.last().and_then(|p| p.parse::<usize>().ok()) {
            idx.insert(0, last);
            parts.pop();
        }
        if idx.is_empty() || parts.is_empty() {
            obj.insert(name, v);
        } else {
            put(obj.entry(parts.join("_")).or_insert(Value::Null), &idx, v);
        }
    }
    Value::Object(obj).to_string()
}
