//! Files that appear complete or not at all.
//!
//! Key decision: every file of the dive folder is written under a hidden temporary name in its own
//! folder and renamed onto its real name once the last byte is flushed. A step that dies half-way
//! (a crash, a full disk, Ctrl-C) leaves the previous version or nothing, never a truncated file
//! that the next step would read as a short dive. The temporary file sits beside the target so the
//! rename stays inside one file system, where it is atomic.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use super::FolderError;

/// A file being written: bytes go to `.NAME.partial-PID` beside `NAME`, [`AtomicFile::commit`]
/// renames it; dropped without a commit, the temporary file is removed.
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
    out: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Starts writing `path`, creating its folder if needed.
    pub fn create(path: &Path) -> Result<Self, FolderError> {
        let dir = path.parent().filter(|p| !p.as_os_str().is_empty());
        if let Some(dir) = dir {
            std::fs::create_dir_all(dir).map_err(FolderError::io(dir))?;
        }
        let name = path
            .file_name()
            .map_or_else(|| "file".into(), |n| n.to_string_lossy().into_owned());
        let tmp = path.with_file_name(format!(".{name}.partial-{}", std::process::id()));
        let file = File::create(&tmp).map_err(FolderError::io(&tmp))?;
        Ok(Self {
            path: path.to_path_buf(),
            tmp,
            out: Some(BufWriter::with_capacity(64 * 1024, file)),
        })
    }

    /// The file's final name.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The error of a failed write, naming the final file.
    pub fn err(&self, source: std::io::Error) -> FolderError {
        FolderError::Io {
            path: self.path.clone(),
            source,
        }
    }

    /// Flushes the bytes and renames the file onto its final name.
    pub fn commit(mut self) -> Result<(), FolderError> {
        let out = self.out.take().expect("present until commit");
        out.into_inner().map_err(|e| self.err(e.into_error()))?;
        std::fs::rename(&self.tmp, &self.path).map_err(|e| self.err(e))
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.out.as_mut().expect("present until commit").write(buf)
    }

    fn write_all(&mut self, buf: &[u8]) -> std::io::Result<()> {
        self.out.as_mut().expect("present until commit").write_all(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.out.as_mut().expect("present until commit").flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.out.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes `bytes` to `path` through an [`AtomicFile`].
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FolderError> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes).map_err(|e| f.err(e))?;
    f.commit()
}
