//! The typed rows of the dive folder's CSV files, each with the number formatting its writer has
//! always used (so a file rewritten through these types keeps its bytes).
//!
//! Units are those of the file, not of the code: angles in `nav.csv` are degrees (what a person and
//! a GIS read), in `truth/trajectory.csv` radians (what the simulator knows); positions are metres in
//! {W} (north, east, down from the dive's origin).

use std::io::Write;

use super::FolderError;
use super::table::{CsvRow, Record};

/// Implements [`CsvRow`] for a row struct whose columns are its fields, in the file's order:
/// `field: "column" as kind` (`number`, `f32`, `integer`, `text`; `added_number`, `added_integer` for a
/// column a later version added, listed in `added: [...]`), the header the columns joined by commas
/// and the line the fields written with `format`, so a row's column list is written once.
macro_rules! csv_row {
    ($row:ty, $format:literal, { $($body:tt)* }) => {
        csv_row!($row, $format, added: [], { $($body)* });
    };
    ($row:ty, $format:literal, added: [$($added:literal),*], {
        $first:ident: $first_col:literal as $first_kind:ident
        $(, $field:ident: $col:literal as $kind:ident)* $(,)?
    }) => {
        impl CsvRow for $row {
            const HEADER: &'static str = concat!($first_col $(, ",", $col)*);
            const ADDED: &'static [&'static str] = &[$($added),*];

            fn parse(r: &Record<'_>) -> Result<Self, FolderError> {
                Ok(Self {
                    $first: csv_row!(@get r, $first_kind, $first_col),
                    $($field: csv_row!(@get r, $kind, $col),)*
                })
            }

            fn write(&self, out: &mut dyn Write) -> std::io::Result<()> {
                writeln!(out, $format, self.$first $(, self.$field)*)
            }
        }
    };
    (@get $r:ident, number, $col:literal) => { $r.number($col)? };
    (@get $r:ident, f32, $col:literal) => { $r.number($col)? as f32 };
    (@get $r:ident, integer, $col:literal) => { $r.integer($col)? };
    (@get $r:ident, text, $col:literal) => { $r.text($col)?.to_string() };
    (@get $r:ident, added_number, $col:literal) => { $r.number_or_nan($col)? };
    (@get $r:ident, added_integer, $col:literal) => { $r.integer_or($col, 0)? };
}

/// One row of `nav.csv`: the navigator's estimate (paper §4) at one output time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavRow {
    /// Time on the dive clock, s.
    pub time: f64,
    /// North in {W}, m.
    pub x: f64,
    /// East in {W}, m.
    pub y: f64,
    /// Depth (down in {W}), m.
    pub z: f64,
    /// Heading, degrees clockwise from north, in [0, 360).
    pub yaw_deg: f64,
    /// Surge (body x) velocity, m/s.
    pub u: f64,
    /// Sway (body y) velocity, m/s.
    pub v: f64,
    /// Heave (body z) velocity, m/s.
    pub w: f64,
    /// Yaw rate, degrees per second.
    pub r_deg_s: f64,
    /// WGS84 latitude, degrees.
    pub latitude_deg: f64,
    /// WGS84 longitude, degrees.
    pub longitude_deg: f64,
    /// σ of `x`, m.
    pub std_x: f64,
    /// σ of `y`, m.
    pub std_y: f64,
    /// σ of `z`, m.
    pub std_z: f64,
    /// σ of the heading, degrees.
    pub std_yaw_deg: f64,
}

csv_row!(NavRow, "{:.6},{:.4},{:.4},{:.4},{:.3},{:.4},{:.4},{:.4},{:.4},{:.9},{:.9},{:.4},{:.4},{:.4},{:.4}", {
    time: "time" as number,
    x: "x" as number,
    y: "y" as number,
    z: "z" as number,
    yaw_deg: "yaw" as number,
    u: "u" as number,
    v: "v" as number,
    w: "w" as number,
    r_deg_s: "r" as number,
    latitude_deg: "latitude" as number,
    longitude_deg: "longitude" as number,
    std_x: "std_x" as number,
    std_y: "std_y" as number,
    std_z: "std_z" as number,
    std_yaw_deg: "std_yaw" as number,
});

/// One row of a simulated dive's `truth/trajectory.csv`: the true pose and body velocity (10 Hz), the
/// fields of the log's truth message (yaw in radians, not wrapped: the file is written from the vehicle's
/// state, [`types::TruthPose::of_state`]).
pub type TruthPoseRow = types::TruthPose;

csv_row!(TruthPoseRow, "{:.3},{:.5},{:.5},{:.5},{:.6},{:.6},{:.6},{:.5},{:.5},{:.5},{:.6}", {
    time: "time" as number,
    x: "x" as number,
    y: "y" as number,
    z: "z" as number,
    roll: "roll" as number,
    pitch: "pitch" as number,
    yaw: "yaw" as number,
    u: "u" as number,
    v: "v" as number,
    w: "w" as number,
    r: "r" as number,
});

/// One row of a simulated dive's `truth/targets.csv`: a mussel on the bottom.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthTargetRow {
    /// North in {W}, m.
    pub x: f64,
    /// East in {W}, m.
    pub y: f64,
    /// Depth of the shell, m.
    pub z: f64,
    /// Shell length, m.
    pub diameter_m: f64,
}

csv_row!(TruthTargetRow, "{:.5},{:.5},{:.5},{:.5}", {
    x: "x" as number,
    y: "y" as number,
    z: "z" as number,
    diameter_m: "diameter_m" as number,
});

/// One row of a simulated dive's `truth/target_views.csv`: a mussel as one picture saw it.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetViewRow {
    /// The picture, relative to the dive folder (`images/000042.png`).
    pub image: String,
    /// Time the picture was taken, s.
    pub time: f64,
    /// The mussel: its row in `truth/targets.csv` (0-based).
    pub target: usize,
    /// Image column of the shell's centre, px.
    pub col: f64,
    /// Image row of the shell's centre, px.
    pub row: f64,
    /// Distance from the camera to the shell, m.
    pub range_m: f64,
    /// Share of the shell's outline inside the picture and not hidden by the relief, in [0, 1].
    pub visible_fraction: f64,
}

csv_row!(TargetViewRow, "{},{:.3},{},{:.2},{:.2},{:.4},{:.3}", {
    image: "image" as text,
    time: "time" as number,
    target: "target" as integer,
    col: "col" as number,
    row: "row" as number,
    range_m: "range_m" as number,
    visible_fraction: "visible_fraction" as number,
});

/// One row of `mosaic-ties.csv`: a point of the bottom the bundle adjustment placed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TieRow {
    /// North in {W}, m.
    pub north_m: f64,
    /// East in {W}, m.
    pub east_m: f64,
    /// Down in {W}, m.
    pub down_m: f64,
    /// How many images see the point.
    pub views: u32,
    /// RMS reprojection error over those images, px.
    pub rms_px: f32,
}

impl TieRow {
    /// The row of a point at `[north, east, down]` m in {W}, seen in `views` images with `rms_px`
    /// reprojection error.
    pub fn at([north_m, east_m, down_m]: [f64; 3], views: u32, rms_px: f32) -> Self {
        Self {
            north_m,
            east_m,
            down_m,
            views,
            rms_px,
        }
    }
}

csv_row!(TieRow, "{:.5},{:.5},{:.5},{},{:.3}", {
    north_m: "north_m" as number,
    east_m: "east_m" as number,
    down_m: "down_m" as number,
    views: "views" as integer,
    rms_px: "rms_px" as f32,
});

/// One row of `targets.csv`: a mussel found in the mosaic, in {W} and on the map (the mosaic's UTM grid
/// and WGS84), so the file goes into a GIS as it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetRow {
    /// North in {W}, m.
    pub x: f64,
    /// East in {W}, m.
    pub y: f64,
    /// Easting in the mosaic's CRS (`epsg`), m (NaN when read from a file written before the column).
    pub easting_m: f64,
    /// Northing in the mosaic's CRS, m (NaN likewise).
    pub northing_m: f64,
    /// WGS84 latitude, degrees (NaN likewise).
    pub latitude_deg: f64,
    /// WGS84 longitude, degrees (NaN likewise).
    pub longitude_deg: f64,
    /// EPSG code of the mosaic's CRS (the survey's UTM zone; 0 when read from an older file).
    pub epsg: u32,
    /// Shell length, m.
    pub diameter_m: f64,
    /// Contrast against the ring around it (the detector's measure).
    pub contrast: f64,
    /// Shell width, m.
    pub width_m: f64,
    /// Long axis, degrees clockwise from north, in [0, 180).
    pub heading_deg: f64,
    /// Signal-to-noise ratio of the detection.
    pub snr: f64,
}

csv_row!(TargetRow, "{:.4},{:.4},{:.4},{:.4},{:.9},{:.9},{},{:.4},{:.3},{:.4},{:.1},{:.1}",
    added: ["easting_m", "northing_m", "latitude", "longitude", "epsg"], {
    x: "x" as number,
    y: "y" as number,
    easting_m: "easting_m" as added_number,
    northing_m: "northing_m" as added_number,
    latitude_deg: "latitude" as added_number,
    longitude_deg: "longitude" as added_number,
    epsg: "epsg" as added_integer,
    diameter_m: "diameter_m" as number,
    contrast: "contrast" as number,
    width_m: "width_m" as number,
    heading_deg: "heading_deg" as number,
    snr: "snr" as number,
});

/// One row of `targets-multiview.csv`: a mussel triangulated from several pictures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MultiviewTargetRow {
    /// North in {W}, m.
    pub x: f64,
    /// East in {W}, m.
    pub y: f64,
    /// Depth, m.
    pub z: f64,
    /// Shell length, m.
    pub length_m: f64,
    /// Pictures that saw it.
    pub views: usize,
    /// RMS distance of those pictures' rays from the point, m.
    pub residual_m: f64,
    /// Detection strength (the detector's measure, summed over the views).
    pub strength: f64,
}

csv_row!(MultiviewTargetRow, "{:.4},{:.4},{:.4},{:.4},{},{:.4},{:.3}", {
    x: "x" as number,
    y: "y" as number,
    z: "z" as number,
    length_m: "length_m" as number,
    views: "views" as integer,
    residual_m: "residual_m" as number,
    strength: "strength" as number,
});

/// One row of `density.csv`: mussels per square metre in one cell of the count grid ({W}-aligned), its
/// centre also on the map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DensityRow {
    /// North of the cell's centre in {W}, m.
    pub x: f64,
    /// East of the cell's centre in {W}, m.
    pub y: f64,
    /// Easting of the cell's centre in the mosaic's CRS (`epsg`), m.
    pub easting_m: f64,
    /// Northing of the cell's centre in the mosaic's CRS, m.
    pub northing_m: f64,
    /// WGS84 latitude of the cell's centre, degrees.
    pub latitude_deg: f64,
    /// WGS84 longitude of the cell's centre, degrees.
    pub longitude_deg: f64,
    /// EPSG code of the mosaic's CRS.
    pub epsg: u32,
    /// Mussels per m².
    pub mussels_per_m2: f64,
}

csv_row!(DensityRow, "{:.3},{:.3},{:.3},{:.3},{:.9},{:.9},{},{}",
    added: ["easting_m", "northing_m", "latitude", "longitude", "epsg"], {
    x: "x" as number,
    y: "y" as number,
    easting_m: "easting_m" as added_number,
    northing_m: "northing_m" as added_number,
    latitude_deg: "latitude" as added_number,
    longitude_deg: "longitude" as added_number,
    epsg: "epsg" as added_integer,
    mussels_per_m2: "mussels_per_m2" as number,
});
