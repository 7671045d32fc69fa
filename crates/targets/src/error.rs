//! Why a dive's files could not be read or written.

use std::path::{Path, PathBuf};

/// A dive file could not be read, parsed or written.
#[derive(Debug, thiserror::Error)]
pub enum DiveFileError {
    /// A file could not be read, parsed or written; the reason names the line and column where one is
    /// at fault.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The dive log could not be read.
    #[error(transparent)]
    Log(#[from] dive_io::DiveError),
    /// A file of the dive folder could not be read or written ([`dive_io::DiveFolder`]'s readers and
    /// writers name the file, and the line, column and field of a bad value).
    #[error(transparent)]
    Folder(#[from] dive_io::FolderError),
}

impl DiveFileError {
    /// The error of `path` for `reason`.
    pub fn file(path: &Path, reason: impl ToString) -> Self {
        Self::File {
            path: path.to_path_buf(),
            reason: reason.to_string(),
        }
    }
}
