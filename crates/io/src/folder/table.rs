//! CSV files of the dive folder: columns found by name, values checked where they are read.
//!
//! Key decision: a file's columns are found by their header names, never by position, so a file
//! with its columns reordered, or with extra columns another tool added, reads the same; and every
//! value is parsed where its name is known, so a bad cell is reported with its file, line, column
//! and field. [`CsvTable`] is the untyped layer (what a reader of a user's own table needs);
//! [`CsvRow`] types one file's rows on top of it, and [`RowWriter`] writes them back.

use std::collections::HashMap;
use std::io::Write;
use std::marker::PhantomData;
use std::path::{Path, PathBuf};

use super::FolderError;
use super::atomic::AtomicFile;

/// A CSV file with a header row, read whole: header names lowercased, cells trimmed, lines starting
/// with `#` skipped.
#[derive(Debug, Clone)]
pub struct CsvTable {
    path: PathBuf,
    columns: HashMap<String, usize>,
    rows: Vec<(u64, csv::StringRecord)>,
}

impl CsvTable {
    /// Reads `path`.
    pub fn read(path: &Path) -> Result<Self, FolderError> {
        let file = std::fs::File::open(path).map_err(FolderError::io(path))?;
        let csv_err = |source: csv::Error| FolderError::Csv {
            path: path.to_path_buf(),
            line: source.position().map_or(0, csv::Position::line),
            source,
        };
        let mut rdr = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .comment(Some(b'#'))
            .from_reader(std::io::BufReader::new(file));
        let columns = rdr
            .headers()
            .map_err(csv_err)?
            .iter()
            .enumerate()
            .map(|(i, h)| (h.to_ascii_lowercase(), i))
            .collect();
        let mut rows = Vec::new();
        for rec in rdr.records() {
            let rec = rec.map_err(csv_err)?;
            rows.push((rec.position().map_or(0, csv::Position::line), rec));
        }
        Ok(Self {
            path: path.to_path_buf(),
            columns,
            rows,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The 0-based index of column `name` (lowercase), if the header has it.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.columns.get(name).copied()
    }

    /// The 0-based index of column `name` (lowercase); an error naming the file and the columns the
    /// header has when it is missing.
    pub fn require(&self, name: &str) -> Result<usize, FolderError> {
        self.column(name).ok_or_else(|| {
            let mut have: Vec<&str> = self.columns.keys().map(String::as_str).collect();
            have.sort_unstable();
            FolderError::MissingColumn {
                path: self.path.clone(),
                column: name.to_string(),
                header: have.join(", "),
            }
        })
    }

    /// The data rows, each with its line number, in file order.
    pub fn records(&self) -> impl Iterator<Item = Record<'_>> {
        self.rows.iter().map(|(line, rec)| Record {
            table: self,
            line: *line,
            rec,
        })
    }

    /// How many data rows the file has.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Whether the file has no data row.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
}

/// One data row of a [`CsvTable`]; its getters name the file, line, column and field on a bad cell.
#[derive(Debug, Clone, Copy)]
pub struct Record<'a> {
    table: &'a CsvTable,
    line: u64,
    rec: &'a csv::StringRecord,
}

impl Record<'_> {
    /// The row's line in the file (1-based).
    pub fn line(&self) -> u64 {
        self.line
    }

    /// The cell of column `col` (0-based), empty past the row's end.
    pub fn cell(&self, col: usize) -> &str {
        self.rec.get(col).unwrap_or("")
    }

    /// The error for the cell of column `col`, named `field`.
    pub fn bad(&self, col: usize, field: &str, reason: &'static str) -> FolderError {
        FolderError::BadValue {
            path: self.table.path.clone(),
            line: self.line,
            column: col + 1,
            field: field.to_string(),
            raw: self.cell(col).to_string(),
            reason,
        }
    }

    /// The finite number in column `col` (0-based), named `field` in errors.
    pub fn number_at(&self, col: usize, field: &str) -> Result<f64, FolderError> {
        let v: f64 = self
            .cell(col)
            .parse()
            .map_err(|_| self.bad(col, field, "is not a number"))?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.bad(col, field, "is not finite"))
        }
    }

    /// The finite number in the required column `name`.
    pub fn number(&self, name: &str) -> Result<f64, FolderError> {
        self.number_at(self.table.require(name)?, name)
    }

    /// The integer in the required column `name`.
    pub fn integer<T: std::str::FromStr>(&self, name: &str) -> Result<T, FolderError> {
        let col = self.table.require(name)?;
        self.cell(col)
            .parse()
            .map_err(|_| self.bad(col, name, "is not a non-negative integer in range"))
    }

    /// The finite number in column `name`, or NaN when the header has no such column (a column a later
    /// version of the file added, read from a file written before it).
    pub fn number_or_nan(&self, name: &str) -> Result<f64, FolderError> {
        match self.table.column(name) {
            Some(col) => self.number_at(col, name),
            None => Ok(f64::NAN),
        }
    }

    /// The integer in column `name`, or `absent` when the header has no such column.
    pub fn integer_or<T: std::str::FromStr>(&self, name: &str, absent: T) -> Result<T, FolderError> {
        match self.table.column(name) {
            Some(_) => self.integer(name),
            None => Ok(absent),
        }
    }

    /// The text in the required column `name`.
    pub fn text(&self, name: &str) -> Result<&str, FolderError> {
        Ok(self.cell(self.table.require(name)?))
    }
}

/// The typed row of one CSV file of the dive folder.
pub trait CsvRow: Sized {
    /// The header line the writer puts first; its names are the columns the reader requires.
    const HEADER: &'static str;

    /// The columns of [`Self::HEADER`] a later version of the file added: a file written before them
    /// still reads (its rows get NaN or 0 there), so an older dive folder stays readable.
    const ADDED: &'static [&'static str] = &[];

    /// Reads one row (the columns of [`Self::HEADER`] by name).
    fn parse(record: &Record<'_>) -> Result<Self, FolderError>;

    /// Writes the row as one line, newline included, with the file's own number formatting.
    fn write(&self, out: &mut dyn Write) -> std::io::Result<()>;
}

/// Reads every row of `path` as `T`; a header without one of `T`'s columns (other than those of
/// [`CsvRow::ADDED`]) is rejected before any row is read.
pub fn read_rows<T: CsvRow>(path: &Path) -> Result<Vec<T>, FolderError> {
    let table = CsvTable::read(path)?;
    for name in T::HEADER.split(',').filter(|n| !T::ADDED.contains(n)) {
        table.require(name)?;
    }
    table.records().map(|r| T::parse(&r)).collect()
}

/// Writes `rows` to `path` (header first) through a temporary file renamed when complete.
pub fn write_rows<T: CsvRow>(path: &Path, rows: &[T]) -> Result<(), FolderError> {
    let mut w = RowWriter::create(path)?;
    for row in rows {
        w.write(row)?;
    }
    w.finish()
}

/// A CSV file of `T` rows written one at a time (a trajectory as the dive runs); it appears under its
/// name only at [`RowWriter::finish`].
pub struct RowWriter<T: CsvRow> {
    file: AtomicFile,
    rows: PhantomData<fn(&T)>,
}

impl<T: CsvRow> RowWriter<T> {
    /// Starts `path` (creating its folder) and writes the header.
    pub fn create(path: &Path) -> Result<Self, FolderError> {
        let mut file = AtomicFile::create(path)?;
        writeln!(file, "{}", T::HEADER).map_err(|e| file.err(e))?;
        Ok(Self {
            file,
            rows: PhantomData,
        })
    }

    /// Appends a row.
    pub fn write(&mut self, row: &T) -> Result<(), FolderError> {
        row.write(&mut self.file).map_err(|e| self.file.err(e))
    }

    /// Flushes the rows and gives the file its name.
    pub fn finish(self) -> Result<(), FolderError> {
        self.file.commit()
    }
}
