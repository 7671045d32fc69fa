//! The dive folder's one owner: where every file of `docs/dive-format.md` lives, and typed readers and
//! writers for those this crate can type without knowing the crates above it.
//!
//! Key decision: no other code joins a dive file's name by hand. [`DiveFolder`] names every path
//! (`dive.nav_csv()`, `dive.mosaic_tif()`, `dive.truth_targets_csv()`), and each CSV file has one row
//! type ([`NavRow`], [`TieRow`], …) that both its writer and its readers use, so the header, the
//! column names and the number formatting exist once and a reader reports a bad cell by file, line,
//! column and field. Files whose types live higher up (`mosaic.json`, `scenario.toml`) get their path
//! here and a generic JSON/TOML read and write. Every write goes to a temporary name and is renamed
//! when complete ([`AtomicFile`]): a step that dies half-way never leaves a file that looks complete.
//!
//! ```no_run
//! # fn main() -> Result<(), inspecsub_io::FolderError> {
//! let dive = inspecsub_io::DiveFolder::open("DIVE")?;
//! let nav = dive.read_nav()?;
//! let camera = dive.camera()?;
//! println!("{} rows, {} px wide, mosaic at {}", nav.len(), camera.width, dive.mosaic_tif().display());
//! # Ok(()) }
//! ```

mod atomic;
mod error;
mod rows;
mod table;

use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;
use types::CameraModel;

pub use atomic::{AtomicFile, write_atomic};
pub use error::{FolderError, optional};
pub use rows::{
    DensityRow, MultiviewTargetRow, NavRow, TargetRow, TargetViewRow, TieRow, TruthPoseRow, TruthTargetRow,
};
pub use table::{CsvRow, CsvTable, Record, RowWriter, read_rows, write_rows};

/// The log file inside a dive folder.
pub const LOG_FILE: &str = "log.mcap";
/// The navigated trajectory in Foxglove's terms inside a dive folder
/// ([`crate::log::foxglove::write_nav_log`]).
pub const NAV_LOG_FILE: &str = "nav.mcap";
/// The human-readable copy of the dive's [`types::DiveInfo`] inside a dive folder.
pub const INFO_FILE: &str = "dive.toml";
/// The folder of a dive that holds the image files its image events name.
pub const IMAGES_DIR: &str = "images";
/// The folder of the simulator's ground truth inside a dive folder.
pub const TRUTH_DIR: &str = "truth";

/// A dive folder (`docs/dive-format.md`): the paths of its files and their readers and writers.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct DiveFolder {
    root: PathBuf,
}

impl DiveFolder {
    /// The dive folder at `root`, whether or not it exists yet (for a step that will create it).
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    /// The existing dive folder at `root`; an error naming the path when it is not a directory.
    pub fn open(root: impl Into<PathBuf>) -> Result<Self, FolderError> {
        let root = root.into();
        if root.is_dir() {
            Ok(Self { root })
        } else {
            Err(FolderError::NotAFolder { path: root })
        }
    }

    /// The dive folder at `root`, created (with its parents) if it does not exist.
    pub fn create(root: impl Into<PathBuf>) -> Result<Self, FolderError> {
        let root = root.into();
        std::fs::create_dir_all(&root).map_err(FolderError::io(&root))?;
        Ok(Self { root })
    }

    /// The folder itself.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// A file the dive's records name relative to the folder (an image event's `images/000042.png`).
    pub fn file(&self, relative: impl AsRef<Path>) -> PathBuf {
        self.root.join(relative)
    }

    /// `log.mcap`: every message of the dive ([`crate::DiveWriter`], [`crate::DiveReader`]).
    pub fn log_mcap(&self) -> PathBuf {
        self.root.join(LOG_FILE)
    }

    /// `dive.toml`: the human-readable copy of the dive info.
    pub fn dive_toml(&self) -> PathBuf {
        self.root.join(INFO_FILE)
    }

    /// `images/`: the pictures the log's image events name.
    pub fn images_dir(&self) -> PathBuf {
        self.root.join(IMAGES_DIR)
    }

    /// The name, relative to the folder, of picture number `index` as the simulator and the vehicle
    /// write it (`images/000042.png`): the `file` of its image event.
    pub fn image_name(index: u64) -> String {
        format!("{IMAGES_DIR}/{index:06}.png")
    }

    /// `camera.toml`: the down camera's model ([`types::CameraModel`]).
    pub fn camera_toml(&self) -> PathBuf {
        self.root.join("camera.toml")
    }

    /// `scenario.toml`: the scenario a simulated dive was run from.
    pub fn scenario_toml(&self) -> PathBuf {
        self.root.join("scenario.toml")
    }

    /// `mission.mcl`: the mission a closed-loop dive ran (`inspecsub dive`).
    pub fn mission_mcl(&self) -> PathBuf {
        self.root.join("mission.mcl")
    }

    /// `nav.toml`: the navigator configuration the vehicle ran with on line (`inspecsub dive`).
    pub fn nav_toml(&self) -> PathBuf {
        self.root.join("nav.toml")
    }

    /// `nav-smooth.toml`: the navigator configuration `nav.csv` was smoothed with (`inspecsub demo`).
    pub fn nav_smooth_toml(&self) -> PathBuf {
        self.root.join("nav-smooth.toml")
    }

    /// `nav.csv`: the navigated (and smoothed) trajectory ([`NavRow`]).
    pub fn nav_csv(&self) -> PathBuf {
        self.root.join("nav.csv")
    }

    /// `mosaic.tif`: the georeferenced mosaic.
    pub fn mosaic_tif(&self) -> PathBuf {
        self.root.join("mosaic.tif")
    }

    /// `mosaic.png`: the mosaic for viewing.
    pub fn mosaic_png(&self) -> PathBuf {
        self.root.join("mosaic.png")
    }

    /// `mosaic.json`: the mosaic's registration and georeference (its type is the mosaic crate's).
    pub fn mosaic_json(&self) -> PathBuf {
        self.root.join("mosaic.json")
    }

    /// `mosaic-ties.csv`: the bundle adjustment's tie points ([`TieRow`]).
    pub fn ties_csv(&self) -> PathBuf {
        ties_beside(&self.mosaic_tif())
    }

    /// `mosaic-ties.ply`: the tie points as a point cloud in the mosaic's UTM zone.
    pub fn ties_ply(&self) -> PathBuf {
        ties_ply_beside(&self.mosaic_tif())
    }

    /// `mosaic-dsm.tif`: the bundle adjustment's height map, depth below the surface (Float32 COG).
    pub fn dsm_tif(&self) -> PathBuf {
        dsm_beside(&self.mosaic_tif())
    }

    /// `mosaic-footprints.geojson`: each image's footprint on the bottom, with its time and quality.
    pub fn footprints_geojson(&self) -> PathBuf {
        footprints_beside(&self.mosaic_tif())
    }

    /// `targets.geojson`: the mussels of `targets.csv` as WGS84 points with their properties.
    pub fn targets_geojson(&self) -> PathBuf {
        self.root.join("targets.geojson")
    }

    /// `density.tif`: mussels per m² on the mosaic's UTM grid (Float32 COG).
    pub fn density_tif(&self) -> PathBuf {
        self.root.join("density.tif")
    }

    /// `targets.csv`: the mussels counted in the mosaic ([`TargetRow`]).
    pub fn targets_csv(&self) -> PathBuf {
        self.root.join("targets.csv")
    }

    /// `density.csv`: mussels per m² on the count grid ([`DensityRow`]).
    pub fn density_csv(&self) -> PathBuf {
        self.root.join("density.csv")
    }

    /// `targets-score.json`: the mosaic count's score against truth.
    pub fn targets_score_json(&self) -> PathBuf {
        self.root.join("targets-score.json")
    }

    /// `targets-multiview.csv`: the mussels triangulated from several pictures ([`MultiviewTargetRow`]).
    pub fn targets_multiview_csv(&self) -> PathBuf {
        self.root.join("targets-multiview.csv")
    }

    /// `targets-multiview-score.json`: the multiview count's score against truth.
    pub fn targets_multiview_score_json(&self) -> PathBuf {
        self.root.join("targets-multiview-score.json")
    }

    /// `report.html`: the dive report.
    pub fn report_html(&self) -> PathBuf {
        self.root.join("report.html")
    }

    /// `truth/`: a simulated dive's ground truth.
    pub fn truth_dir(&self) -> PathBuf {
        self.root.join(TRUTH_DIR)
    }

    /// `truth/trajectory.csv`: the true pose at 10 Hz ([`TruthPoseRow`]).
    pub fn truth_trajectory_csv(&self) -> PathBuf {
        self.truth_dir().join("trajectory.csv")
    }

    /// `truth/targets.csv`: the true mussels ([`TruthTargetRow`]).
    pub fn truth_targets_csv(&self) -> PathBuf {
        self.truth_dir().join("targets.csv")
    }

    /// `truth/target_views.csv`: which pictures saw which mussels ([`TargetViewRow`]).
    pub fn truth_target_views_csv(&self) -> PathBuf {
        self.truth_dir().join("target_views.csv")
    }

    /// `truth/orthophoto_utm.tif`: the bottom as a GeoTIFF in the dive's UTM zone.
    pub fn truth_orthophoto_utm_tif(&self) -> PathBuf {
        self.truth_dir().join("orthophoto_utm.tif")
    }

    /// `truth/orthophoto_utm.json`: the geometry of `orthophoto_utm.tif`.
    pub fn truth_orthophoto_utm_json(&self) -> PathBuf {
        self.truth_dir().join("orthophoto_utm.json")
    }

    /// `truth/orthophoto.png`: a {W}-aligned preview of the bottom.
    pub fn truth_orthophoto_png(&self) -> PathBuf {
        self.truth_dir().join("orthophoto.png")
    }

    /// `truth/orthophoto.json`: the geometry of `orthophoto.png`.
    pub fn truth_orthophoto_json(&self) -> PathBuf {
        self.truth_dir().join("orthophoto.json")
    }

    /// Reads `nav.csv`.
    pub fn read_nav(&self) -> Result<Vec<NavRow>, FolderError> {
        read_rows(&self.nav_csv())
    }

    /// Writes `nav.csv`.
    pub fn write_nav(&self, rows: &[NavRow]) -> Result<(), FolderError> {
        write_rows(&self.nav_csv(), rows)
    }

    /// Reads `camera.toml`.
    pub fn camera(&self) -> Result<CameraModel, FolderError> {
        read_toml(&self.camera_toml())
    }

    /// Writes `camera.toml`.
    pub fn write_camera(&self, camera: &CameraModel) -> Result<(), FolderError> {
        write_toml(&self.camera_toml(), camera)
    }

    /// Reads `mosaic.json` as `T` (the mosaic crate's report type, or [`serde_json::Value`]).
    pub fn read_mosaic_json<T: DeserializeOwned>(&self) -> Result<T, FolderError> {
        read_json(&self.mosaic_json())
    }

    /// Reads `mosaic-ties.csv`.
    pub fn read_ties(&self) -> Result<Vec<TieRow>, FolderError> {
        read_rows(&self.ties_csv())
    }

    /// Writes `mosaic-ties.csv`.
    pub fn write_ties(&self, rows: &[TieRow]) -> Result<(), FolderError> {
        write_rows(&self.ties_csv(), rows)
    }

    /// Reads `targets.csv`.
    pub fn read_targets(&self) -> Result<Vec<TargetRow>, FolderError> {
        read_rows(&self.targets_csv())
    }

    /// Writes `targets.csv`.
    pub fn write_targets(&self, rows: &[TargetRow]) -> Result<(), FolderError> {
        write_rows(&self.targets_csv(), rows)
    }

    /// Reads `density.csv`.
    pub fn read_density(&self) -> Result<Vec<DensityRow>, FolderError> {
        read_rows(&self.density_csv())
    }

    /// Writes `density.csv`.
    pub fn write_density(&self, rows: &[DensityRow]) -> Result<(), FolderError> {
        write_rows(&self.density_csv(), rows)
    }

    /// Reads `targets-multiview.csv`.
    pub fn read_multiview_targets(&self) -> Result<Vec<MultiviewTargetRow>, FolderError> {
        read_rows(&self.targets_multiview_csv())
    }

    /// Writes `targets-multiview.csv`.
    pub fn write_multiview_targets(&self, rows: &[MultiviewTargetRow]) -> Result<(), FolderError> {
        write_rows(&self.targets_multiview_csv(), rows)
    }

    /// Reads `truth/trajectory.csv`.
    pub fn read_truth_trajectory(&self) -> Result<Vec<TruthPoseRow>, FolderError> {
        read_rows(&self.truth_trajectory_csv())
    }

    /// Starts `truth/trajectory.csv`, written row by row as the dive runs.
    pub fn create_truth_trajectory(&self) -> Result<RowWriter<TruthPoseRow>, FolderError> {
        RowWriter::create(&self.truth_trajectory_csv())
    }

    /// Reads `truth/targets.csv`.
    pub fn read_truth_targets(&self) -> Result<Vec<TruthTargetRow>, FolderError> {
        read_rows(&self.truth_targets_csv())
    }

    /// Writes `truth/targets.csv`.
    pub fn write_truth_targets(&self, rows: &[TruthTargetRow]) -> Result<(), FolderError> {
        write_rows(&self.truth_targets_csv(), rows)
    }

    /// Reads `truth/target_views.csv`.
    pub fn read_target_views(&self) -> Result<Vec<TargetViewRow>, FolderError> {
        read_rows(&self.truth_target_views_csv())
    }

    /// Writes `truth/target_views.csv`.
    pub fn write_target_views(&self, rows: &[TargetViewRow]) -> Result<(), FolderError> {
        write_rows(&self.truth_target_views_csv(), rows)
    }
}

/// The tie points' file beside a mosaic written anywhere: `DIR/STEM-ties.csv` for `DIR/STEM.tif`.
pub fn ties_beside(tif: &Path) -> PathBuf {
    let stem = tif
        .file_stem()
        .map_or("mosaic".into(), |s| s.to_string_lossy().into_owned());
    tif.with_file_name(format!("{stem}-ties.csv"))
}

/// A file beside a mosaic written anywhere, named by the mosaic's stem: `DIR/STEM-SUFFIX` for
/// `DIR/STEM.tif`.
fn beside(tif: &Path, suffix: &str) -> PathBuf {
    let stem = tif
        .file_stem()
        .map_or("mosaic".into(), |s| s.to_string_lossy().into_owned());
    tif.with_file_name(format!("{stem}-{suffix}"))
}

/// The tie points' point cloud beside a mosaic: `DIR/STEM-ties.ply` for `DIR/STEM.tif`.
pub fn ties_ply_beside(tif: &Path) -> PathBuf {
    beside(tif, "ties.ply")
}

/// The height map's GeoTIFF beside a mosaic: `DIR/STEM-dsm.tif` for `DIR/STEM.tif`.
pub fn dsm_beside(tif: &Path) -> PathBuf {
    beside(tif, "dsm.tif")
}

/// The images' footprints beside a mosaic: `DIR/STEM-footprints.geojson` for `DIR/STEM.tif`.
pub fn footprints_beside(tif: &Path) -> PathBuf {
    beside(tif, "footprints.geojson")
}

/// Reads a TOML file as `T`.
pub fn read_toml<T: DeserializeOwned>(path: &Path) -> Result<T, FolderError> {
    let text = std::fs::read_to_string(path).map_err(FolderError::io(path))?;
    toml::from_str(&text).map_err(|source| FolderError::TomlRead {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes `value` as TOML (`toml::to_string`'s layout) to `path`, renamed when complete.
pub fn write_toml<T: Serialize + ?Sized>(path: &Path, value: &T) -> Result<(), FolderError> {
    let text = toml::to_string(value).map_err(|source| FolderError::TomlWrite {
        path: path.to_path_buf(),
        source,
    })?;
    write_atomic(path, text.as_bytes())
}

/// Reads a JSON file as `T`.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T, FolderError> {
    let text = std::fs::read_to_string(path).map_err(FolderError::io(path))?;
    serde_json::from_str(&text).map_err(|source| FolderError::Json {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes `value` as indented JSON (`serde_json::to_string_pretty`'s layout) to `path`, renamed when
/// complete.
pub fn write_json_pretty<T: Serialize + ?Sized>(path: &Path, value: &T) -> Result<(), FolderError> {
    let text = serde_json::to_string_pretty(value).map_err(|source| FolderError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    write_atomic(path, text.as_bytes())
}
