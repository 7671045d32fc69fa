use std::path::PathBuf;

/// Why a dive log could not be written or read. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum DiveError {
    /// A file of the dive folder beside the log (`dive.toml`) could not be written (boxed: it names
    /// file, line and field, and would make every `Result` of the log as large).
    #[error(transparent)]
    Folder(Box<crate::folder::FolderError>),
    /// The operating system refused a read or write.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The MCAP library refused a write.
    #[error("{}: {source}", path.display())]
    Mcap {
        /// The log file.
        path: PathBuf,
        /// The cause.
        source: mcap::McapError,
    },
    /// A message field is NaN or infinite; such values are rejected at the edge.
    #[error("{}: message #{index}: {source}", path.display())]
    NonFinite {
        /// The log file.
        path: PathBuf,
        /// Zero-based index of the message among those written.
        index: u64,
        /// The channel and field.
        source: types::NonFinite,
    },
    /// A field of the dive info is invalid (not finite, or out of range).
    #[error("{}: dive info field `{field}` is invalid: {reason}", path.display())]
    InvalidInfo {
        /// The dive folder.
        path: PathBuf,
        /// The offending field.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A message time cannot be stored as Unix nanoseconds (before 1970 or past 2554).
    #[error(
        "{}: channel `{channel}`: time {time} s on the dive clock (start {start_unix_s} Unix s) is outside the range MCAP can store",
        path.display()
    )]
    TimeOutOfRange {
        /// The log file.
        path: PathBuf,
        /// The channel.
        channel: &'static str,
        /// The dive-clock time.
        time: f64,
        /// Unix time of dive-clock zero.
        start_unix_s: f64,
    },
    /// A message could not be serialised (should not happen for the types' messages).
    #[error("{}: channel `{channel}`: cannot encode message: {reason}", path.display())]
    Encode {
        /// The log file.
        path: PathBuf,
        /// The channel.
        channel: &'static str,
        /// The cause.
        reason: String,
    },
    /// A stored message is not a valid message of its channel.
    #[error(
        "{}: chunk at byte {chunk_offset}: channel `{channel}` message #{sequence}: {reason}",
        path.display()
    )]
    Decode {
        /// The log file.
        path: PathBuf,
        /// File offset of the chunk's records.
        chunk_offset: u64,
        /// The channel.
        channel: String,
        /// The message's sequence number on its channel.
        sequence: u32,
        /// The cause.
        reason: String,
    },
    /// The folder holds no dive log.
    #[error("{}: no dive log (expected {})", path.display(), super::LOG_FILE)]
    NoLog {
        /// The path given.
        path: PathBuf,
    },
    /// Neither the log nor `dive.toml` holds a readable dive info.
    #[error("{}: the dive info is lost: {reason}", path.display())]
    NoInfo {
        /// The dive folder.
        path: PathBuf,
        /// What was tried.
        reason: String,
    },
    /// The file changed between `open` and reading it.
    #[error("{}: byte {offset}: {reason} (did the file change while it was read?)", path.display())]
    Changed {
        /// The log file.
        path: PathBuf,
        /// Where.
        offset: u64,
        /// What.
        reason: String,
    },
    /// A camera frame for the Foxglove image channel could not be read or re-encoded.
    #[error("{}: image `{file}` for the Foxglove image channel: {reason}", path.display())]
    Image {
        /// The log file.
        path: PathBuf,
        /// The image file.
        file: PathBuf,
        /// The cause.
        reason: String,
    },
    /// A CSV file could not be written.
    #[error("{}: {reason}", path.display())]
    Csv {
        /// The CSV file.
        path: PathBuf,
        /// The cause.
        reason: String,
    },
}

impl DiveError {
    pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> DiveError {
        let path = path.into();
        move |source| DiveError::Io { path, source }
    }
}

impl From<crate::folder::FolderError> for DiveError {
    fn from(e: crate::folder::FolderError) -> Self {
        DiveError::Folder(Box::new(e))
    }
}
