//! A CSV table read by column name, with line numbers for messages.

use super::InputError;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The header, then rows of fields, each with its line number.
pub(super) struct Table {
    pub(super) path: PathBuf,
    pub(super) columns: HashMap<String, usize>,
    pub(super) rows: Vec<(u64, csv::StringRecord)>,
}

impl Table {
    /// Reads `path`: fields trimmed, `#` lines skipped, column names compared without case.
    pub(super) fn read(path: &Path) -> Result<Self, InputError> {
        let format = |e: csv::Error| InputError::Format {
            file: path.to_path_buf(),
            reason: e.to_string(),
        };
        let file = std::fs::File::open(path).map_err(|source| InputError::Read {
            file: path.to_path_buf(),
            source,
        })?;
        let mut rdr = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .comment(Some(b'#'))
            .from_reader(file);
        let header = rdr.headers().map_err(format)?.clone();
        let columns = header
            .iter()
            .enumerate()
            .map(|(i, h)| (h.to_ascii_lowercase(), i))
            .collect();
        let mut rows = Vec::new();
        for rec in rdr.records() {
            let rec = rec.map_err(format)?;
            let line = rec.position().map_or(0, |p| p.line());
            rows.push((line, rec));
        }
        Ok(Self {
            path: path.to_path_buf(),
            columns,
            rows,
        })
    }

    /// The index of column `name`, or an error listing the header.
    pub(super) fn require(&self, name: &str) -> Result<usize, InputError> {
        self.columns.get(name).copied().ok_or_else(|| {
            let mut have: Vec<&str> = self.columns.keys().map(String::as_str).collect();
            have.sort();
            InputError::MissingColumn {
                file: self.path.clone(),
                column: name.to_string(),
                header: have.join(", "),
            }
        })
    }

    /// The index of column `name`, when the table has it.
    pub(super) fn optional(&self, name: &str) -> Option<usize> {
        self.columns.get(name).copied()
    }

    /// The finite number in column `col` (named `name`) of the row at `line`.
    pub(super) fn number(
        &self,
        line: u64,
        rec: &csv::StringRecord,
        col: usize,
        name: &str,
    ) -> Result<f64, InputError> {
        let raw = rec.get(col).unwrap_or("");
        let v: f64 = raw
            .parse()
            .map_err(|_| self.field(line, col, name, format!("`{raw}` is not a number")))?;
        if !v.is_finite() {
            return Err(self.field(line, col, name, format!("`{raw}` is not finite")));
        }
        Ok(v)
    }

    /// An error about the value in column `col` of the row at `line`.
    pub(super) fn field(&self, line: u64, col: usize, name: &str, reason: String) -> InputError {
        InputError::Field {
            file: self.path.clone(),
            line,
            column: col + 1,
            name: name.to_string(),
            reason,
        }
    }
}
