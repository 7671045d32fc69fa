//! The simulator's true vehicle poses (`DIVE/truth/trajectory.csv`), interpolated to an image's time.

use std::path::Path;

use super::csv_columns;

/// The true trajectory: rows of time, then north, east, down, roll, pitch, yaw.
pub struct TruthPoses(Vec<[f64; 7]>);

impl TruthPoses {
    /// `DIVE/truth/trajectory.csv`; the error names the file.
    pub fn read(dive: &Path) -> anyhow::Result<Self> {
        let rows = csv_columns::read_columns(
            &dive.join("truth").join("trajectory.csv"),
            ["time", "x", "y", "z", "roll", "pitch", "yaw"],
        )?;
        if rows.len() < 2 {
            anyhow::bail!(
                "{}: fewer than two rows",
                dive.join("truth/trajectory.csv").display()
            );
        }
        Ok(Self(rows))
    }

    /// The pose (north, east, down, roll, pitch, yaw) at `t`, linearly between samples (angles across
    /// the ±π cut); `None` more than 0.2 s outside the trajectory.
    pub fn at(&self, t: f64) -> Option<[f64; 6]> {
        let truth = &self.0;
        let k = truth.partition_point(|r| r[0] <= t).clamp(1, truth.len() - 1);
        let (a, b) = (&truth[k - 1], &truth[k]);
        let f = ((t - a[0]) / (b[0] - a[0]).max(1e-12)).clamp(0.0, 1.0);
        (t >= a[0] - 0.2 && t <= b[0] + 0.2).then(|| {
            std::array::from_fn(|i| {
                let d = b[i + 1] - a[i + 1];
                let d = if i >= 3 { types::wrap_angle(d) } else { d };
                a[i + 1] + f * d
            })
        })
    }
}
