//! CSV export: one file per channel, `time` first, then the message's fields by name.
//!
//! The columns come from the message's JSON, flattened generically in field order (numeric arrays
//! become `covariance_0_0`, `covariance_0_1`, …; nested structs `outer_inner`; a list of strings
//! stays one cell holding its JSON; `null` is an empty cell), so a new message type or field needs
//! no code here. Numbers are printed with the shortest text that reads back to the same f64 (ryu).

use super::{DiveError, DiveReader};
use serde::de::{DeserializeSeed, Deserializer, MapAccess, SeqAccess, Visitor};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use types::Message;

/// The files an export wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSummary {
    /// Per channel: the CSV file and its number of rows (header excluded).
    pub files: BTreeMap<String, (PathBuf, u64)>,
}

/// The columns and values of one message, `time` first; an error when the message does not encode as JSON.
pub fn flatten_message(msg: &Message) -> Result<Vec<(String, String)>, serde_json::Error> {
    let json = msg.to_json()?;
    let mut out = vec![("time".to_string(), format_f64(msg.time()))];
    let mut de = serde_json::Deserializer::from_slice(&json);
    Flatten {
        prefix: String::new(),
        out: &mut out,
    }
    .deserialize(&mut de)?;
    // The message's own `time` field is the first column already.
    if let Some(i) = out.iter().skip(1).position(|(k, _)| k == "time") {
        out.remove(i + 1);
    }
    Ok(out)
}

/// Writes `<dir>/<channel>.csv` for every channel of the dive, rows in time order.
pub fn export_csv(reader: &DiveReader, dir: &Path) -> Result<ExportSummary, DiveError> {
    std::fs::create_dir_all(dir).map_err(DiveError::io(dir))?;
    struct Sheet {
        path: PathBuf,
        columns: Vec<String>,
        writer: csv::Writer<BufWriter<File>>,
        rows: u64,
    }
    let csv_err = |path: &Path, e: csv::Error| DiveError::Csv {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let mut sheets: BTreeMap<&'static str, Sheet> = BTreeMap::new();
    for msg in reader.messages()? {
        let msg = msg?;
        let channel = msg.channel();
        let cells = flatten_message(&msg).map_err(|e| DiveError::Csv {
            path: dir.join(format!("{channel}.csv")),
            reason: e.to_string(),
        })?;
        if !sheets.contains_key(channel) {
            let path = dir.join(format!("{channel}.csv"));
            let file = File::create(&path).map_err(DiveError::io(&path))?;
            let mut writer = csv::Writer::from_writer(BufWriter::new(file));
            let columns: Vec<String> = cells.iter().map(|(k, _)| k.clone()).collect();
            writer.write_record(&columns).map_err(|e| csv_err(&path, e))?;
            sheets.insert(
                channel,
                Sheet {
                    path,
                    columns,
                    writer,
                    rows: 0,
                },
            );
        }
        let sheet = sheets.get_mut(channel).expect("inserted above");
        if cells.len() != sheet.columns.len() || cells.iter().zip(&sheet.columns).any(|((k, _), c)| k != c) {
            return Err(DiveError::Csv {
                path: sheet.path.clone(),
                reason: format!(
                    "row {} has columns {:?}, the header has {:?}",
                    sheet.rows + 1,
                    cells.iter().map(|(k, _)| k.as_str()).collect::<Vec<_>>(),
                    sheet.columns
                ),
            });
        }
        sheet
            .writer
            .write_record(cells.iter().map(|(_, v)| v))
            .map_err(|e| csv_err(&sheet.path, e))?;
        sheet.rows += 1;
    }
    let mut files = BTreeMap::new();
    for (channel, mut sheet) in sheets {
        sheet.writer.flush().map_err(DiveError::io(&sheet.path))?;
        files.insert(channel.to_string(), (sheet.path, sheet.rows));
    }
    Ok(ExportSummary { files })
}

fn format_f64(v: f64) -> String {
    if v.is_finite() {
        ryu::Buffer::new().format_finite(v).to_string()
    } else {
        v.to_string()
    }
}

/// Whether every leaf of an array is a number, a boolean or `null` (an `Option` number, say a DVL beam
/// that found no bottom): such arrays (covariances, setpoints, beam ranges) have a fixed size per message
/// type and expand into one column per element, a `null` one an empty cell.
fn numeric(v: &serde_json::Value) -> bool {
    match v {
        serde_json::Value::Array(a) => !a.is_empty() && a.iter().all(numeric),
        serde_json::Value::Number(_) | serde_json::Value::Bool(_) | serde_json::Value::Null => true,
        _ => false,
    }
}

/// Flattens a numeric array into indexed columns.
fn flatten_value(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, String)>) {
    match v {
        serde_json::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                flatten_value(&Flatten::child(prefix, &i.to_string()), x, out);
            }
        }
        serde_json::Value::Number(n) => {
            let text = if let Some(u) = n.as_u64() {
                u.to_string()
            } else if let Some(i) = n.as_i64() {
                i.to_string()
            } else {
                format_f64(n.as_f64().unwrap_or(f64::NAN))
            };
            out.push((prefix.to_string(), text));
        }
        serde_json::Value::Null => out.push((prefix.to_string(), String::new())),
        other => out.push((prefix.to_string(), other.to_string())),
    }
}

/// Flattens a JSON value into (column, text) pairs in document order.
struct Flatten<'a> {
    prefix: String,
    out: &'a mut Vec<(String, String)>,
}

impl Flatten<'_> {
    fn child(prefix: &str, key: &str) -> String {
        if prefix.is_empty() {
            key.to_string()
        } else {
            format!("{prefix}_{key}")
        }
    }
}

impl<'de> DeserializeSeed<'de> for Flatten<'_> {
    type Value = ();
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Flatten<'_> {
    type Value = ();

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_bool<E: serde::de::Error>(self, v: bool) -> Result<(), E> {
        self.out.push((self.prefix, v.to_string()));
        Ok(())
    }
    fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<(), E> {
        self.out.push((self.prefix, v.to_string()));
        Ok(())
    }
    fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<(), E> {
        self.out.push((self.prefix, v.to_string()));
        Ok(())
    }
    fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<(), E> {
        self.out.push((self.prefix, format_f64(v)));
        Ok(())
    }
    fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<(), E> {
        self.out.push((self.prefix, v.to_string()));
        Ok(())
    }
    fn visit_unit<E: serde::de::Error>(self) -> Result<(), E> {
        self.out.push((self.prefix, String::new()));
        Ok(())
    }
    fn visit_none<E: serde::de::Error>(self) -> Result<(), E> {
        self.visit_unit()
    }
    fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_any(self)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        let mut items = Vec::new();
        while let Some(v) = seq.next_element::<serde_json::Value>()? {
            items.push(v);
        }
        let items = serde_json::Value::Array(items);
        if numeric(&items) {
            flatten_value(&self.prefix, &items, self.out);
        } else {
            // A list of names (say, the active behaviours) has no fixed length to make columns of.
            self.out.push((self.prefix, items.to_string()));
        }
        Ok(())
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        while let Some(key) = map.next_key::<String>()? {
            let prefix = Self::child(&self.prefix, &key);
            map.next_value_seed(Flatten {
                prefix,
                out: &mut *self.out,
            })?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nested_arrays_become_indexed_columns_in_field_order() {
        let m = Message::Dvl(types::DvlVelocity {
            time: 12.5,
            u: 0.1,
            v: -0.2,
            w: 0.3,
            covariance: [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]],
            bottom_lock: true,
            beam_range_m: [Some(0.66), None, Some(0.7)],
        });
        let cells = flatten_message(&m).unwrap();
        let names: Vec<&str> = cells.iter().map(|(k, _)| k.as_str()).collect();
        assert_eq!(
            names,
            [
                "time",
                "u",
                "v",
                "w",
                "covariance_0_0",
                "covariance_0_1",
                "covariance_0_2",
                "covariance_1_0",
                "covariance_1_1",
                "covariance_1_2",
                "covariance_2_0",
                "covariance_2_1",
                "covariance_2_2",
                "bottom_lock",
                "beam_range_m_0",
                "beam_range_m_1",
                "beam_range_m_2"
            ]
        );
        assert_eq!(cells[0].1, "12.5");
        assert_eq!(cells[2].1, "-0.2");
        assert_eq!(cells[9].1, "6.0");
        assert_eq!(cells[13].1, "true");
        assert_eq!((cells[14].1.as_str(), cells[15].1.as_str()), ("0.66", ""));
    }

    #[test]
    fn lists_of_names_stay_one_cell_and_none_is_empty() {
        let m = Message::Mission(types::MissionStatus {
            time: 1.0,
            mode: "auto".into(),
            state: "survey".into(),
            active: vec!["KeepDepth".into(), "GoTo".into()],
            events: vec![],
            safety_level: 2,
            abort_reason: None,
        });
        let cells = flatten_message(&m).unwrap();
        let get = |k: &str| cells.iter().find(|(c, _)| c == k).map(|(_, v)| v.as_str());
        assert_eq!(get("active"), Some(r#"["KeepDepth","GoTo"]"#));
        assert_eq!(get("events"), Some("[]"));
        assert_eq!(get("safety_level"), Some("2"));
        assert_eq!(get("abort_reason"), Some(""));
    }
}
