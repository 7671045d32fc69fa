//! The typed rows of the dive folder's CSV files, each with the number formatting its writer has
//! always used (so a file rewritten through these types keeps its bytes).
//!
//! Units are those of the file, not of the code: angles in `nav.csv` are degrees (what a person and
//! a GIS read), in `truth/trajectory.csv` radians (what the simulator knows); positions are metres in
//! {W} (north, east, down from the dive's origin).

use std::io::Write;

use super::FolderError;
use super::table::{CsvRow, Record};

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

impl CsvRow for NavRow {
    const HEADER: &'static str = "time,x,y,z,yaw,u,v,w,r,latitude,longitude,std_x,std_y,std_z,std_yaw";

    fn parse(r: &Record<'_>) -> Result<Self, FolderError> {
        Ok(Self {
            time: r.number("time")?,
            x: r.number("x")?,
            y: r.number("y")?,
            z: r.number("z")?,
            yaw_deg: r.number("yaw")?,
            u: r.number("u")?,
            v: r.number("v")?,
            w: r.number("w")?,
            r_deg_s: r.number("r")?,
            latitude_deg: r.number("latitude")?,
            longitude_deg: r.number("longitude")?,
            std_x: r.number("std_x")?,
            std_y: r.number("std_y")?,
            std_z: r.number("std_z")?,
            std_yaw_deg: r.number("std_yaw")?,
        })
    }

    fn write(&self, out: &mut dyn Write) -> std::io::Result<()> {
        writeln!(
            out,
            "{:.6},{:.4},{:.4},{:.4},{:.3},{:.4},{:.4},{:.4},{:.4},{:.9},{:.9},{:.4},{:.4},{:.4},{:.4}",
            self.time,
            self.x,
            self.y,
            self.z,
            self.yaw_deg,
            self.u,
            self.v,
            self.w,
            self.r_deg_s,
            self.latitude_deg,
            self.longitude_deg,
            self.std_x,
            self.std_y,
            self.std_z,
            self.std_yaw_deg,
        )
    }
}

/// One row of a simulated dive's `truth/trajectory.csv`: the true pose and body velocity (10 Hz).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthPoseRow {
    /// Time on the dive clock, s.
    pub time: f64,
    /// North in {W}, m.
    pub x: f64,
    /// East in {W}, m.
    pub y: f64,
    /// Depth, m.
    pub z: f64,
    /// Roll, rad.
    pub roll: f64,
    /// Pitch, rad.
    pub pitch: f64,
    /// Yaw, rad (clockwise from north, not wrapped).
    pub yaw: f64,
    /// Surge velocity, m/s.
    pub u: f64,
    /// Sway velocity, m/s.
    pub v: f64,
    /// Heave velocity, m/s.
    pub w: f64,
    /// Yaw rate, rad/s.
    pub r: f64,
}

impl TruthPoseRow {
    /// The row of a vehicle state: pose `eta` = `[x, y, z, roll, pitch, yaw]` and body velocity
    /// `nu` = `[u, v, w, p, q, r]` (Fossen's notation), at `time`.
    pub fn of_state(time: f64, eta: [f64; 6], nu: [f64; 6]) -> Self {
        let [x, y, z, roll, pitch, yaw] = eta;
        let [u, v, w, _, _, r] = nu;
        Self {
            time,
            x,
            y,
            z,
            roll,
            pitch,
            yaw,
            u,
            v,
            w,
            r,
        }
    }
}

impl CsvRow for TruthPoseRow {
    const HEADER: &'static str = "time,x,y,z,roll,pitch,yaw,u,v,w,r";

    fn parse(r: &Record<'_>) -> Result<Self, FolderError> {
        Ok(Self {
            time: r.number("time")?,
            x: r.number("x")?,
            y: r.number("y")?,
            z: r.number("z")?,
            roll: r.number("roll")?,
            pitch: r.number("pitch")?,
            yaw: r.number("yaw")?,
            u: r.number("u")?,
            v: r.number("v")?,
            w: r.number("w")?,
            r: r.number("r")?,
        })
    }

    fn write(&self, out: &mut dyn Write) -> std::io::Result<()> {
        writeln!(
            out,
            "{:.3},{:.5},{:.5},{:.5},{:.6},{:.6},{:.6},{:.5},{:.5},{:.5},{:.6}",
            self.time,
            self.x,
            self.y,
            self.z,
            self.roll,
            self.pitch,
            self.yaw,
            self.u,
            self.v,
            self.w,
            self.r
        )
    }
}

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

impl CsvRow for TruthTargetRow {
    const HEADER: &'static str = "x,y,z,diameter_m";

    fn parse(r: &Record<'_>) -> Result<Self, FolderError> {
        Ok(Self {
            x: r.number("x")?,
            y: r.number("y")?,
            z: r.number("z")?,
            diameter_m: r.number("diameter_m")?,
        })
    }

    fn write(&self, out: &mut dyn Write) -> std::io::Result<()> {
        writeln!(
            out,
            "{:.5},{:.5},{:.5},{:.5}",
            self.x, self.y, self.z, self.diameter_m
        )
    }
}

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

impl CsvRow for TargetViewRow {
    const HEADER: &'static str = "image,time,target,col,row,range_m,visible_fraction";

    fn parse(r: &Record<'_>) -> Result<Self, FolderError> {
        Ok(Self {
            image: r.text("image")?.to_string(),
            time: r.number("time")?,
            target: r.integer("target")?,
            col: r.number("col")?,
            row: r.number("row")?,
            range_m: r.number("range_m")?,
            visible_fraction: r.number("visible_fraction")?,
        })
    }

    fn write(&self, out: &mut dyn Write) -> std::io::Result<()> {
        writeln!(
            out,
            "{},{:.3},{},{:.2},{:.2},{:.4},{:.3}",
            self.image, self.time, self.target, self.col, self.row, self.range_m, self.visible_fraction
        )
    }
}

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

impl CsvRow for TieRow {
    const HEADER: &'static str = "north_m,east_m,down_m,views,rms_px";

    fn parse(r: &Record<'_>) -> Result<Self, FolderError> {
        Ok(Self {
            north_m: r.number("north_m")?,
            east_m: r.number("east_m")?,
            down_m: r.number("down_m")?,
            views: r.integer("views")?,
            rms_px: r.number("rms_px")? as f32,
        })
    }

    fn write(&self, out: &mut dyn Write) -> std::io::Result<()> {
        writeln!(
            out,
            "{:.5},{:.5},{:.5},{},{:.3}",
            self.north_m, self.east_m, self.down_m, self.views, self.rms_px
        )
    }
}

/// One row of `targets.csv`: a mussel found in the mosaic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetRow {
    /// North in {W}, m.
    pub x: f64,
    /// East in {W}, m.
    pub y: f64,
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

impl CsvRow for TargetRow {
    const HEADER: &'static str = "x,y,diameter_m,contrast,width_m,heading_deg,snr";

    fn parse(r: &Record<'_>) -> Result<Self, FolderError> {
        Ok(Self {
            x: r.number("x")?,
            y: r.number("y")?,
            diameter_m: r.number("diameter_m")?,
            contrast: r.number("contrast")?,
            width_m: r.number("width_m")?,
            heading_deg: r.number("heading_deg")?,
            snr: r.number("snr")?,
        })
    }

    fn write(&self, out: &mut dyn Write) -> std::io::Result<()> {
        writeln!(
            out,
            "{:.4},{:.4},{:.4},{:.3},{:.4},{:.1},{:.1}",
            self.x, self.y, self.diameter_m, self.contrast, self.width_m, self.heading_deg, self.snr
        )
    }
}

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

impl CsvRow for MultiviewTargetRow {
    const HEADER: &'static str = "x,y,z,length_m,views,residual_m,strength";

    fn parse(r: &Record<'_>) -> Result<Self, FolderError> {
        Ok(Self {
            x: r.number("x")?,
            y: r.number("y")?,
            z: r.number("z")?,
            length_m: r.number("length_m")?,
            views: r.integer("views")?,
            residual_m: r.number("residual_m")?,
            strength: r.number("strength")?,
        })
    }

    fn write(&self, out: &mut dyn Write) -> std::io::Result<()> {
        writeln!(
            out,
            "{:.4},{:.4},{:.4},{:.4},{},{:.4},{:.3}",
            self.x, self.y, self.z, self.length_m, self.views, self.residual_m, self.strength
        )
    }
}

/// One row of `density.csv`: mussels per square metre in one cell of the count grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DensityRow {
    /// North of the cell's centre in {W}, m.
    pub x: f64,
    /// East of the cell's centre in {W}, m.
    pub y: f64,
    /// Mussels per m².
    pub mussels_per_m2: f64,
}

impl CsvRow for DensityRow {
    const HEADER: &'static str = "x,y,mussels_per_m2";

    fn parse(r: &Record<'_>) -> Result<Self, FolderError> {
        Ok(Self {
            x: r.number("x")?,
            y: r.number("y")?,
            mussels_per_m2: r.number("mussels_per_m2")?,
        })
    }

    fn write(&self, out: &mut dyn Write) -> std::io::Result<()> {
        writeln!(out, "{:.3},{:.3},{}", self.x, self.y, self.mussels_per_m2)
    }
}
