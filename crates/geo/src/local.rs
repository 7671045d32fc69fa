//! WGS84 ↔ local NED.

use types::Geodetic;

/// The local North-East-Down frame {W} tangent to the ellipsoid at a geodetic origin.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalFrame {
    origin: Geodetic,
}

impl LocalFrame {
    /// The frame around `origin`.
    pub fn new(origin: Geodetic) -> Self {
        Self { origin }
    }

    /// Its origin.
    pub fn origin(&self) -> Geodetic {
        self.origin
    }

    /// NED coordinates (m) of a geodetic position.
    pub fn to_ned(&self, g: &Geodetic) -> [f64; 3] {
        let _ = g;
        todo!()
    }

    /// Geodetic position of NED coordinates (m).
    pub fn to_geodetic(&self, ned: [f64; 3]) -> Geodetic {
        let _ = ned;
        todo!()
    }
}
