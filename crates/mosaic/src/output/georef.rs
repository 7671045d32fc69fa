//! Points of {W} on the mosaic's map: the UTM coordinates of the mosaic's own grid and their WGS84
//! latitude and longitude, for every layer written beside the mosaic (and for the counts made on it).
//!
//! Key decision: {W} → UTM goes through the mosaic grid's affine map ([`GeoGrid::grid`], fitted to
//! exact conversions over the mosaic's extent, its worst error [`GeoGrid::affine_residual_m`]), not
//! through a fresh geodetic conversion: a layer then lands on the mosaic's pixels exactly as the blend
//! drew them, whatever the meridian convergence, and a point read off the mosaic at pixel (col, row)
//! has the easting and northing of that pixel. UTM → latitude, longitude is the exact inverse
//! projection ([`geo::from_utm`]).

use super::{GeoGrid, OutputError};
use types::Geodetic;

impl GeoGrid {
    /// The mosaic pixel (column, row; fractional, pixel centres at whole numbers) of {W} (north, east).
    pub fn pixel_of_world(&self, north: f64, east: f64) -> Result<(f64, f64), OutputError> {
        let m = &self.grid.pixel_to_world;
        let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        // NaN fails this test too.
        if det.abs() <= 1e-300 || det.is_nan() {
            return Err(OutputError::Grid("singular grid".into()));
        }
        let (dn, de) = (north - m[0][2], east - m[1][2]);
        Ok((
            (m[1][1] * dn - m[0][1] * de) / det,
            (m[0][0] * de - m[1][0] * dn) / det,
        ))
    }

    /// Easting and northing (m, in [`GeoGrid::epsg`]) of mosaic pixel (column, row) (pixel centres at
    /// whole numbers).
    pub fn utm_of_pixel(&self, col: f64, row: f64) -> (f64, f64) {
        (
            self.origin_easting_m + (col + 0.5) * self.pixel_size_m,
            self.origin_northing_m - (row + 0.5) * self.pixel_size_m,
        )
    }

    /// The mosaic pixel (column, row) of easting, northing (m).
    pub fn pixel_of_utm(&self, easting: f64, northing: f64) -> (f64, f64) {
        (
            (easting - self.origin_easting_m) / self.pixel_size_m - 0.5,
            (self.origin_northing_m - northing) / self.pixel_size_m - 0.5,
        )
    }

    /// Easting and northing (m) of {W} (north, east).
    pub fn utm_of_world(&self, north: f64, east: f64) -> Result<(f64, f64), OutputError> {
        let (c, r) = self.pixel_of_world(north, east)?;
        Ok(self.utm_of_pixel(c, r))
    }

    /// WGS84 latitude and longitude (degrees) of easting, northing in the grid's zone.
    pub fn geodetic_of_utm(&self, easting: f64, northing: f64) -> Result<Geodetic, OutputError> {
        geo::from_utm(&geo::Utm {
            zone: self.zone,
            north: self.north,
            easting_m: easting,
            northing_m: northing,
        })
        .map_err(|e| OutputError::Geo(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_of_the_world_maps_to_its_pixel_and_back_through_exact_utm() {
        let frame = geo::LocalFrame::new(Geodetic {
            latitude_deg: 41.35,
            longitude_deg: 0.27,
            height_m: 0.0,
        });
        let camera = types::CameraModel::ictineu_downward();
        // One image 1 mm per pixel about (3, 4) m, north along −v.
        let h = nalgebra::Matrix3::new(
            0.0,
            -0.001,
            3.0 + 0.001 * camera.cy,
            0.001,
            0.0,
            4.0 - 0.001 * camera.cx,
            0.0,
            0.0,
            1.0,
        );
        let placement = crate::ImagePlacement {
            file: "a.png".into(),
            time: 0.0,
            image_to_world: h,
            camera: None,
        };
        let g = super::super::plan_grid(&[placement], &camera, &frame, Some(0.002), 1 << 30).unwrap();
        let (n, e) = (3.1, 4.2);
        let (east, north) = g.utm_of_world(n, e).unwrap();
        let exact = geo::to_utm_zone(&frame.to_geodetic([n, e, 0.0]), g.zone, g.north).unwrap();
        assert!(
            (east - exact.easting_m).abs() < 1e-4 && (north - exact.northing_m).abs() < 1e-4,
            "{east}, {north} vs {exact:?}"
        );
        let (c, r) = g.pixel_of_utm(east, north);
        let (wn, we) = g.grid.world(c, r);
        assert!((wn - n).abs() < 1e-9 && (we - e).abs() < 1e-9);
        let back = g.geodetic_of_utm(east, north).unwrap();
        let want = frame.to_geodetic([n, e, 0.0]);
        assert!((back.latitude_deg - want.latitude_deg).abs() < 1e-8);
        assert!((back.longitude_deg - want.longitude_deg).abs() < 1e-8);
    }
}
