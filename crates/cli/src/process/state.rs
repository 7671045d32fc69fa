//! What `inspecsub process` remembers between runs: per stage, the digest of its configuration and the
//! fingerprint of every file it read and wrote, in `DIVE/.inspecsub/process.json`.
//!
//! Key decision: files are compared by content (SHA-256), as build tools that must not rebuild on a
//! `touch` do, but a file whose size and modification time are those recorded is taken to have the
//! recorded digest without reading it (git's index does the same): the second run of a dive of
//! thousands of images then reads no image and answers in a fraction of a second, and a file that
//! was rewritten is hashed again and counts as changed only when its bytes did.

use anyhow::{Context, Result};
use mosaic::digest::file_sha256_hex;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Version of the state file's layout: a file of another version is ignored (every stage reruns).
const FORMAT: u32 = 1;

/// One file as a stage saw it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Fingerprint {
    /// Bytes.
    pub size: u64,
    /// Modification time, ns since the Unix epoch.
    pub mtime_ns: u128,
    /// SHA-256 of the bytes.
    pub sha256: String,
}

/// Size and modification time of `path`, or None when it is not a readable file.
fn stat(path: &Path) -> Option<(u64, u128)> {
    let m = std::fs::metadata(path).ok().filter(|m| m.is_file())?;
    let t = m.modified().ok()?.duration_since(std::time::UNIX_EPOCH).ok()?;
    Some((m.len(), t.as_nanos()))
}

/// The fingerprint of `path` now; `known` is trusted for its digest when size and time still match.
pub fn fingerprint(path: &Path, known: Option<&Fingerprint>) -> Result<Fingerprint> {
    let (size, mtime_ns) = stat(path).with_context(|| format!("{}: not a readable file", path.display()))?;
    if let Some(k) = known.filter(|k| k.size == size && k.mtime_ns == mtime_ns) {
        return Ok(k.clone());
    }
    let sha256 = file_sha256_hex(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(Fingerprint {
        size,
        mtime_ns,
        sha256,
    })
}

/// Files by their path relative to the dive folder.
pub type Files = BTreeMap<PathBuf, Fingerprint>;

/// What a stage's last complete run read and wrote.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageRecord {
    /// Digest of the stage's configuration.
    pub config: String,
    /// The files it read.
    pub inputs: Files,
    /// The files it wrote.
    pub outputs: Files,
}

/// The state file.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct State {
    format: u32,
    /// By stage name.
    pub stages: BTreeMap<String, StageRecord>,
}

impl State {
    /// The state of `dive` (empty when there is none, or one of another format).
    pub fn load(path: &Path) -> Result<Self> {
        match std::fs::read_to_string(path) {
            Ok(text) => {
                let s: State = serde_json::from_str(&text)
                    .with_context(|| format!("{}: not a process state file", path.display()))?;
                Ok(if s.format == FORMAT { s } else { State::default() })
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(State::default()),
            Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
        }
    }

    /// Writes the state (under a temporary name, renamed when complete).
    pub fn save(&mut self, path: &Path) -> Result<()> {
        self.format = FORMAT;
        let text = serde_json::to_string_pretty(self)?;
        dive_io::folder::write_atomic(path, text.as_bytes())?;
        Ok(())
    }
}

/// The fingerprints of `files` (relative to `root`), reusing `known`'s digests where size and time match.
pub fn fingerprints(root: &Path, files: &[PathBuf], known: Option<&Files>) -> Result<Files> {
    files
        .iter()
        .map(|rel| {
            let k = known.and_then(|k| k.get(rel));
            Ok((rel.clone(), fingerprint(&root.join(rel), k)?))
        })
        .collect()
}

/// Why `record` is not up to date with the files as they are now (`inputs`: the stage's inputs now,
/// fingerprinted), or None when it is.
pub fn out_of_date(root: &Path, record: &StageRecord, config: &str, inputs: &Files) -> Option<String> {
    if record.config != config {
        return Some("its configuration changed".into());
    }
    if record.inputs.keys().ne(inputs.keys()) {
        return Some("its set of input files changed".into());
    }
    if let Some((rel, _)) = inputs.iter().find(|(rel, f)| record.inputs.get(*rel) != Some(*f)) {
        return Some(format!("{} changed", rel.display()));
    }
    for (rel, f) in &record.outputs {
        match fingerprint(&root.join(rel), Some(f)) {
            Ok(now) if now.sha256 == f.sha256 => {}
            Ok(_) => return Some(format!("its product {} was changed since", rel.display())),
            Err(_) => return Some(format!("its product {} is missing", rel.display())),
        }
    }
    None
}

/// Size and time of every file under `root` (hidden entries left out: they are the tool's own state),
/// to tell afterwards which files a stage wrote.
pub fn snapshot(root: &Path) -> BTreeMap<PathBuf, (u64, u128)> {
    let mut out = BTreeMap::new();
    let mut stack = vec![PathBuf::new()];
    while let Some(rel) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(root.join(&rel)) else {
            continue;
        };
        for e in entries.flatten() {
            let name = e.file_name();
            if name.to_string_lossy().starts_with('.') {
                continue;
            }
            let r = rel.join(&name);
            match e.file_type() {
                Ok(t) if t.is_dir() => stack.push(r),
                Ok(t) if t.is_file() => {
                    if let Some(s) = stat(&root.join(&r)) {
                        out.insert(r, s);
                    }
                }
                _ => {}
            }
        }
    }
    out
}

/// The files new or changed between two snapshots.
pub fn written(
    before: &BTreeMap<PathBuf, (u64, u128)>,
    after: &BTreeMap<PathBuf, (u64, u128)>,
) -> Vec<PathBuf> {
    after
        .iter()
        .filter(|(p, s)| before.get(*p) != Some(*s))
        .map(|(p, _)| p.clone())
        .collect()
}
