//! Why a file of the dive folder could not be read or written.

use std::path::PathBuf;

/// Why a file of the dive folder could not be read or written. Every variant names the file; the
/// ones about a value also name its line and column (1-based, as an editor counts them) and field.
#[derive(Debug, thiserror::Error)]
pub enum FolderError {
    /// The operating system refused a read, a write or a rename.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The path given as a dive folder is not a folder.
    #[error("{}: not a dive folder (no such directory)", path.display())]
    NotAFolder {
        /// The path.
        path: PathBuf,
    },
    /// The CSV layer rejected a line (unbalanced quotes, a row with the wrong number of fields).
    #[error("{}: line {line}: {source}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// The line (1-based; 0 when the CSV layer does not know it).
        line: u64,
        /// The cause.
        source: csv::Error,
    },
    /// The header lacks a column the file's format requires.
    #[error("{}: line 1: missing required column `{column}` (the header has: {header})", path.display())]
    MissingColumn {
        /// The file.
        path: PathBuf,
        /// The column.
        column: String,
        /// The columns the header has, sorted, comma-separated.
        header: String,
    },
    /// A cell does not hold a value of its column's type.
    #[error("{}: line {line}, column {column} (`{field}`): `{raw}` {reason}", path.display())]
    BadValue {
        /// The file.
        path: PathBuf,
        /// The line (1-based).
        line: u64,
        /// The column (1-based).
        column: usize,
        /// The column's name.
        field: String,
        /// The cell as written.
        raw: String,
        /// What is wrong with it (`is not a number`, `is not finite`, …).
        reason: &'static str,
    },
    /// A TOML file does not parse as its type.
    #[error("{}: {source}", path.display())]
    TomlRead {
        /// The file.
        path: PathBuf,
        /// The cause, with the line and the key.
        source: toml::de::Error,
    },
    /// A value could not be written as TOML.
    #[error("{}: {source}", path.display())]
    TomlWrite {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: toml::ser::Error,
    },
    /// A JSON file does not parse as its type, or a value could not be written as JSON.
    #[error("{}: {source}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// The cause, with the line and column.
        source: serde_json::Error,
    },
}

impl FolderError {
    /// The error of an I/O failure on `path`.
    pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> FolderError {
        let path = path.into();
        move |source| FolderError::Io { path, source }
    }

    /// Whether the file does not exist (an optional file of the folder, such as `truth/…` of a real
    /// dive, is then simply absent).
    pub fn is_not_found(&self) -> bool {
        matches!(self, FolderError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound)
    }
}

/// `Ok(None)` for a file that does not exist, the value or the error otherwise: reads an optional
/// file of the folder (`optional(dive.read_truth_targets())?`).
pub fn optional<T>(read: Result<T, FolderError>) -> Result<Option<T>, FolderError> {
    match read {
        Ok(v) => Ok(Some(v)),
        Err(e) if e.is_not_found() => Ok(None),
        Err(e) => Err(e),
    }
}
