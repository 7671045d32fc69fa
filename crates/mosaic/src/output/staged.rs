//! A mosaic's products written as one set: whole, or the previous set left as it was.
//!
//! Key decision: every product of a run (`STEM.tif`, `STEM.png`, the quality raster, the tie points,
//! the GIS layers, `STEM.json`) is written into a hidden folder beside them, `.STEM.partial`, on the same
//! file system, under its final name, and [`ProductSet::commit`] then renames each onto its place in a
//! fixed order with `STEM.json` — the file that says the set is complete — last. A run killed before
//! the renames leaves the previous set untouched and only the hidden folder (removed by the next run);
//! one killed during them leaves a `STEM.json` older than its `.tif`, which [`check_complete`] names.

use super::OutputError;
use std::path::{Path, PathBuf};

/// The products of one run, being written.
pub struct ProductSet {
    /// The final GeoTIFF.
    tif: PathBuf,
    /// The hidden folder they are written into.
    staging: PathBuf,
}

fn io_error(path: &Path, e: std::io::Error) -> OutputError {
    OutputError::Write {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

impl ProductSet {
    /// Prepares the set whose GeoTIFF is `tif`: creates its folder and an empty staging folder (a stale
    /// one, from a killed run, is removed first).
    pub fn begin(tif: &Path) -> Result<Self, OutputError> {
        let dir = tif
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let stem = tif
            .file_stem()
            .ok_or_else(|| OutputError::Grid(format!("{}: not a file name", tif.display())))?
            .to_string_lossy()
            .into_owned();
        let staging = dir.join(format!(".{stem}.partial"));
        if staging.exists() {
            std::fs::remove_dir_all(&staging).map_err(|e| io_error(&staging, e))?;
        }
        std::fs::create_dir_all(&staging).map_err(|e| io_error(&staging, e))?;
        let name = tif.file_name().unwrap_or_default();
        Ok(Self {
            tif: dir.join(name),
            staging,
        })
    }

    /// Where the GeoTIFF is written until the commit (the other products beside it).
    pub fn staged_tif(&self) -> PathBuf {
        self.staging.join(self.tif.file_name().unwrap_or_default())
    }

    /// The final place of a file written in the staging folder (other paths are returned unchanged).
    pub fn final_path(&self, staged: &Path) -> PathBuf {
        match staged.strip_prefix(&self.staging) {
            Ok(rel) => self.tif.with_file_name(rel),
            Err(_) => staged.to_path_buf(),
        }
    }

    /// Renames every staged product onto its final name, in name order with `STEM.json` last, and
    /// removes the staging folder. Returns the final paths, in the order renamed.
    pub fn commit(self) -> Result<Vec<PathBuf>, OutputError> {
        let json_name = self.tif.with_extension("json");
        let json_name = json_name.file_name().unwrap_or_default().to_os_string();
        let mut names: Vec<_> = std::fs::read_dir(&self.staging)
            .map_err(|e| io_error(&self.staging, e))?
            .map(|e| e.map(|e| e.file_name()))
            .collect::<Result<_, _>>()
            .map_err(|e| io_error(&self.staging, e))?;
        // Name order, then the json: a fixed order, so that what a kill leaves is predictable.
        names.sort_by(|a, b| (*a == json_name).cmp(&(*b == json_name)).then(a.cmp(b)));
        let mut done = Vec::with_capacity(names.len());
        for name in names {
            let (from, to) = (self.staging.join(&name), self.tif.with_file_name(&name));
            std::fs::rename(&from, &to).map_err(|e| io_error(&to, e))?;
            done.push(to);
        }
        std::fs::remove_dir(&self.staging).map_err(|e| io_error(&self.staging, e))?;
        Ok(done)
    }
}

/// Whether the set of products of `tif` is complete: `STEM.json` exists and is not older than
/// `STEM.tif` or `STEM.png` (a set replaced half-way by a killed run has a new `.tif` and the old
/// `.json`). The reason when it is not.
pub fn check_complete(tif: &Path) -> Result<(), String> {
    let mtime = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    let json = tif.with_extension("json");
    let Some(json_time) = mtime(&json) else {
        return Err(format!(
            "{} is missing: the set of products is not complete",
            json.display()
        ));
    };
    for member in [tif.to_path_buf(), tif.with_extension("png")] {
        match mtime(&member) {
            None => return Err(format!("{} is missing", member.display())),
            Some(t) if t > json_time => {
                return Err(format!(
                    "{} is newer than {}: a run was stopped while it replaced the set",
                    member.display(),
                    json.display()
                ));
            }
            Some(_) => {}
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_set_appears_whole_with_its_json_last_and_a_half_replaced_one_is_named() {
        let dir = std::env::temp_dir().join(format!("inspecsub-staged-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let tif = dir.join("m.tif");
        for (name, text) in [("m.tif", "old"), ("m.png", "old"), ("m.json", "old")] {
            std::fs::write(dir.join(name), text).unwrap();
        }
        assert_eq!(check_complete(&tif), Ok(()));
        let set = ProductSet::begin(&tif).unwrap();
        let staged = set.staged_tif();
        for ext in ["json", "tif", "png"] {
            std::fs::write(staged.with_extension(ext), "new").unwrap();
        }
        std::fs::write(staged.with_file_name("m-dsm.tif"), "new").unwrap();
        // Before the commit the old set is whole.
        assert_eq!(std::fs::read_to_string(&tif).unwrap(), "old");
        assert_eq!(set.final_path(&staged), tif);
        let order = set.commit().unwrap();
        let names: Vec<_> = order.iter().map(|p| p.file_name().unwrap().to_owned()).collect();
        assert_eq!(names, ["m-dsm.tif", "m.png", "m.tif", "m.json"]);
        assert!(!dir.join(".m.partial").exists());
        assert_eq!(std::fs::read_to_string(&tif).unwrap(), "new");
        assert_eq!(check_complete(&tif), Ok(()));
        // A json older than its tif: the set was stopped half-way.
        std::thread::sleep(std::time::Duration::from_millis(20));
        std::fs::write(&tif, "newer").unwrap();
        assert!(check_complete(&tif).unwrap_err().contains("newer than"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
