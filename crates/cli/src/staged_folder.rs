//! A dive folder written whole or not at all.
//!
//! `simulate` and `dive` write many files over minutes. Written in place, a run killed half-way leaves a
//! folder that looks like a dive (a log, some images, a cut trajectory), and a run over an existing dive
//! mixes the new log with the old navigation and mosaic. So the folder is built under a hidden sibling
//! name (`.DIVE.partial-PID`) and renamed onto `DIVE` when complete; an existing `DIVE` is replaced only
//! with `--force`, and only at that last rename, so the old dive stays whole until the new one is.

use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

/// A folder being written under a temporary name beside its final one.
pub struct StagedFolder {
    target: PathBuf,
    staging: PathBuf,
    committed: bool,
}

impl StagedFolder {
    /// Prepares to write `target`. Refuses an existing non-empty `target` unless `force`; the check is
    /// done now, before any work.
    pub fn begin(target: &Path, force: bool) -> Result<Self> {
        if target.exists() {
            if !target.is_dir() {
                bail!("{} exists and is not a folder", target.display());
            }
            let has_files = std::fs::read_dir(target)
                .with_context(|| format!("reading {}", target.display()))?
                .next()
                .is_some();
            if has_files && !force {
                bail!(
                    "{} already holds files; give --force to replace it (the old folder stays until the new one is complete)",
                    target.display()
                );
            }
        }
        let staging = sibling(target, "partial")?;
        if staging.exists() {
            std::fs::remove_dir_all(&staging)
                .with_context(|| format!("removing the stale {}", staging.display()))?;
        }
        std::fs::create_dir_all(&staging).with_context(|| format!("creating {}", staging.display()))?;
        Ok(Self {
            target: target.to_path_buf(),
            staging,
            committed: false,
        })
    }

    /// Where to write the folder's files until [`StagedFolder::commit`].
    pub fn path(&self) -> &Path {
        &self.staging
    }

    /// Moves the complete folder onto its final name, replacing what was there.
    pub fn commit(mut self) -> Result<()> {
        let replaced = sibling(&self.target, "replaced")?;
        let had_old = self.target.exists();
        if had_old {
            std::fs::rename(&self.target, &replaced)
                .with_context(|| format!("moving the old {} aside", self.target.display()))?;
        }
        std::fs::rename(&self.staging, &self.target)
            .with_context(|| format!("renaming {} to {}", self.staging.display(), self.target.display()))?;
        self.committed = true;
        if had_old {
            std::fs::remove_dir_all(&replaced)
                .with_context(|| format!("removing the old folder, now {}", replaced.display()))?;
        }
        Ok(())
    }
}

impl Drop for StagedFolder {
    /// A run that failed leaves nothing behind (a killed one leaves only the hidden `.partial` folder,
    /// removed by the next run into the same place).
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

/// `.NAME.KIND-PID` beside `target`.
fn sibling(target: &Path, kind: &str) -> Result<PathBuf> {
    let name = target
        .file_name()
        .with_context(|| format!("{} does not name a folder", target.display()))?
        .to_string_lossy();
    let parent = target
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    Ok(parent.join(format!(".{name}.{kind}-{}", std::process::id())))
}

#[cfg(test)]
mod tests {
    use super::StagedFolder;

    #[test]
    fn an_existing_folder_is_kept_until_the_new_one_is_complete() {
        let root = tempfile::tempdir().unwrap();
        let dive = root.path().join("dive");
        std::fs::create_dir(&dive).unwrap();
        std::fs::write(dive.join("nav.csv"), "old").unwrap();
        let refused = StagedFolder::begin(&dive, false).err().unwrap().to_string();
        assert!(refused.contains("--force"), "{refused}");

        // A failed run (dropped before commit) leaves the old folder as it was and no staging folder.
        let failed = StagedFolder::begin(&dive, true).unwrap();
        std::fs::write(failed.path().join("log.mcap"), "half").unwrap();
        drop(failed);
        assert_eq!(std::fs::read_to_string(dive.join("nav.csv")).unwrap(), "old");
        assert_eq!(std::fs::read_dir(root.path()).unwrap().count(), 1);

        // A complete run replaces the whole folder: the old nav.csv does not survive beside the new log.
        let run = StagedFolder::begin(&dive, true).unwrap();
        std::fs::write(run.path().join("log.mcap"), "new").unwrap();
        run.commit().unwrap();
        assert_eq!(std::fs::read_to_string(dive.join("log.mcap")).unwrap(), "new");
        assert!(!dive.join("nav.csv").exists());
        assert_eq!(std::fs::read_dir(root.path()).unwrap().count(), 1);
    }
}
