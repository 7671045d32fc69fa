//! WGS84 ↔ UTM by Karney's (2011) 6th-order Krüger series.
//!
//! Why by hand: of the Rust crates, `geographiclib-rs` implements geodesics only, and `utm` uses Snyder's
//! truncated series with GRS80's flattening and a rounded e², which is off by centimetres towards the zone
//! edges; `proj` binds the C library. Karney's series ("Transverse Mercator with an accuracy of a few
//! nanometers", J. Geodesy 85, 2011, eqs. 7–11, 35–36) is accurate to 5 nm within 3900 km of the central
//! meridian, short, and checked here against his published test set.

use crate::{GeoError, check_finite};
use serde::{Deserialize, Serialize};
use types::Geodetic;

/// WGS84 semi-major axis, m.
pub(crate) const WGS84_A: f64 = 6_378_137.0;
/// WGS84 flattening.
pub(crate) const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// UTM central scale factor.
const K0: f64 = 0.9996;
const FALSE_EASTING_M: f64 = 500_000.0;
const FALSE_NORTHING_SOUTH_M: f64 = 10_000_000.0;
/// Largest distance from the central meridian (unscaled x) at which Karney's series keeps its 5 nm
/// accuracy; far beyond any zone's edge (about 340 km at the equator), so a forced neighbour zone works.
const MAX_X_M: f64 = 3_900_000.0;

/// A UTM coordinate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Utm {
    /// Zone, 1–60.
    pub zone: u8,
    /// True for the northern hemisphere (false northing 0), false for the southern (10 000 km).
    pub north: bool,
    /// Easting, m, with the 500 km false easting.
    pub easting_m: f64,
    /// Northing, m, with the hemisphere's false northing.
    pub northing_m: f64,
}

impl Utm {
    /// The EPSG code of this coordinate's zone and hemisphere.
    pub fn epsg_code(&self) -> u32 {
        epsg_code(self.zone, self.north)
    }
}

/// The EPSG code of a WGS84 UTM zone: 326zz north, 327zz south.
pub fn epsg_code(zone: u8, north: bool) -> u32 {
    (if north { 32600 } else { 32700 }) + u32::from(zone)
}

/// The central meridian of a zone, degrees.
pub fn central_meridian_deg(zone: u8) -> f64 {
    6.0 * f64::from(zone) - 183.0
}

/// Longitude wrapped into [-180, 180).
fn wrap_deg(lon: f64) -> f64 {
    (lon + 180.0).rem_euclid(360.0) - 180.0
}

fn check_zone(zone: u8) -> Result<(), GeoError> {
    if (1..=60).contains(&zone) {
        Ok(())
    } else {
        Err(GeoError::InvalidZone(zone))
    }
}

fn check_latitude(lat: f64, min: f64, max: f64) -> Result<(), GeoError> {
    if (min..=max).contains(&lat) {
        Ok(())
    } else {
        Err(GeoError::LatitudeOutOfRange {
            field: "latitude_deg",
            value: lat,
            min,
            max,
        })
    }
}

/// The standard zone of a position, with the Norway (32V) and Svalbard (31X–37X) exceptions.
pub fn standard_zone(g: &Geodetic) -> Result<u8, GeoError> {
    check_finite(g.latitude_deg, "latitude_deg")?;
    check_finite(g.longitude_deg, "longitude_deg")?;
    check_latitude(g.latitude_deg, -80.0, 84.0)?;
    let (lat, lon) = (g.latitude_deg, wrap_deg(g.longitude_deg));
    if (56.0..64.0).contains(&lat) && (3.0..12.0).contains(&lon) {
        return Ok(32);
    }
    if lat >= 72.0 && (0.0..42.0).contains(&lon) {
        return Ok(match lon {
            l if l < 9.0 => 31,
            l if l < 21.0 => 33,
            l if l < 33.0 => 35,
            _ => 37,
        });
    }
    // `as` saturates and the value lies in 0..=60 by construction of `wrap_deg`.
    Ok((((lon + 180.0) / 6.0).floor() as u8 + 1).min(60))
}

/// UTM in the standard zone of the position (hemisphere from the sign of the latitude; latitude −80° to 84°).
pub fn to_utm(g: &Geodetic) -> Result<Utm, GeoError> {
    let zone = standard_zone(g)?;
    to_utm_zone(g, zone, g.latitude_deg >= 0.0)
}

/// UTM in a forced zone and hemisphere. Any latitude is accepted; the point must lie within 3900 km of the
/// zone's central meridian, where the projection keeps its nanometre accuracy.
pub fn to_utm_zone(g: &Geodetic, zone: u8, north: bool) -> Result<Utm, GeoError> {
    check_finite(g.latitude_deg, "latitude_deg")?;
    check_finite(g.longitude_deg, "longitude_deg")?;
    check_zone(zone)?;
    check_latitude(g.latitude_deg, -90.0, 90.0)?;
    let dlon = wrap_deg(g.longitude_deg - central_meridian_deg(zone));
    let too_far = GeoError::TooFarFromMeridian {
        field: "longitude_deg",
        value: g.longitude_deg,
        zone,
    };
    if dlon.abs() >= 90.0 {
        return Err(too_far);
    }
    let (x, y) = TM.forward(g.latitude_deg.to_radians(), dlon.to_radians());
    if x.abs() > MAX_X_M {
        return Err(too_far);
    }
    Ok(Utm {
        zone,
        north,
        easting_m: FALSE_EASTING_M + K0 * x,
        northing_m: K0 * y + if north { 0.0 } else { FALSE_NORTHING_SOUTH_M },
    })
}

/// The geodetic position of a UTM coordinate; height 0.
pub fn from_utm(u: &Utm) -> Result<Geodetic, GeoError> {
    check_zone(u.zone)?;
    check_finite(u.easting_m, "easting_m")?;
    check_finite(u.northing_m, "northing_m")?;
    let x = (u.easting_m - FALSE_EASTING_M) / K0;
    let y = (u.northing_m - if u.north { 0.0 } else { FALSE_NORTHING_SOUTH_M }) / K0;
    if x.abs() > MAX_X_M {
        return Err(GeoError::Invalid {
            field: "easting_m",
            value: u.easting_m,
            reason: "more than 3900 km from the central meridian",
        });
    }
    // The meridian quadrant is 10 002 km: beyond it the northing names no point of the hemisphere's side.
    if y.abs() > 10_002_000.0 {
        return Err(GeoError::Invalid {
            field: "northing_m",
            value: u.northing_m,
            reason: "beyond the pole",
        });
    }
    let (lat, dlon) = TM.inverse(x, y);
    Ok(Geodetic {
        latitude_deg: lat.to_degrees(),
        longitude_deg: wrap_deg(dlon.to_degrees() + central_meridian_deg(u.zone)),
        height_m: 0.0,
    })
}

/// The transverse Mercator projection of WGS84 with unit scale and no false origin.
struct TransverseMercator {
    /// First eccentricity.
    e: f64,
    /// Rectifying radius A (Karney eq. 14), m.
    rect_radius: f64,
    /// Krüger α (forward) and β (inverse) coefficients (Karney eqs. 35–36), index j−1.
    alpha: [f64; 6],
    beta: [f64; 6],
}

static TM: std::sync::LazyLock<TransverseMercator> = std::sync::LazyLock::new(TransverseMercator::wgs84);

impl TransverseMercator {
    fn wgs84() -> Self {
        let f = WGS84_F;
        let n = f / (2.0 - f);
        let (n2, n3) = (n * n, n * n * n);
        let (n4, n5, n6) = (n3 * n, n3 * n2, n3 * n3);
        let e2 = f * (2.0 - f);
        Self {
            e: e2.sqrt(),
            rect_radius: WGS84_A / (1.0 + n) * (1.0 + n2 / 4.0 + n4 / 64.0 + n6 / 256.0),
            alpha: [
                n / 2.0 - 2.0 * n2 / 3.0 + 5.0 * n3 / 16.0 + 41.0 * n4 / 180.0 - 127.0 * n5 / 288.0
                    + 7891.0 * n6 / 37800.0,
                13.0 * n2 / 48.0 - 3.0 * n3 / 5.0 + 557.0 * n4 / 1440.0 + 281.0 * n5 / 630.0
                    - 1983433.0 * n6 / 1935360.0,
                61.0 * n3 / 240.0 - 103.0 * n4 / 140.0 + 15061.0 * n5 / 26880.0 + 167603.0 * n6 / 181440.0,
                49561.0 * n4 / 161280.0 - 179.0 * n5 / 168.0 + 6601661.0 * n6 / 7257600.0,
                34729.0 * n5 / 80640.0 - 3418889.0 * n6 / 1995840.0,
                212378941.0 * n6 / 319334400.0,
            ],
            beta: [
                n / 2.0 - 2.0 * n2 / 3.0 + 37.0 * n3 / 96.0 - n4 / 360.0 - 81.0 * n5 / 512.0
                    + 96199.0 * n6 / 604800.0,
                n2 / 48.0 + n3 / 15.0 - 437.0 * n4 / 1440.0 + 46.0 * n5 / 105.0 - 1118711.0 * n6 / 3870720.0,
                17.0 * n3 / 480.0 - 37.0 * n4 / 840.0 - 209.0 * n5 / 4480.0 + 5569.0 * n6 / 90720.0,
                4397.0 * n4 / 161280.0 - 11.0 * n5 / 504.0 - 830251.0 * n6 / 7257600.0,
                4583.0 * n5 / 161280.0 - 108847.0 * n6 / 3991680.0,
                20648693.0 * n6 / 638668800.0,
            ],
        }
    }

    /// (x east, y north), m, of latitude `phi` and longitude `lam` from the central meridian (radians,
    /// |lam| ≤ 90°).
    fn forward(&self, phi: f64, lam: f64) -> (f64, f64) {
        let (xi_p, eta_p) = if phi.abs() >= std::f64::consts::FRAC_PI_2 {
            (phi.signum() * std::f64::consts::FRAC_PI_2, 0.0)
        } else {
            let tau_p = conformal_tau(phi.tan(), self.e);
            let (sl, cl) = lam.sin_cos();
            (tau_p.atan2(cl), (sl / tau_p.hypot(cl)).asinh())
        };
        let (mut xi, mut eta) = (xi_p, eta_p);
        for (j, a) in self.alpha.iter().enumerate() {
            let k = 2.0 * (j + 1) as f64;
            let (s, c) = (k * xi_p).sin_cos();
            xi += a * s * (k * eta_p).cosh();
            eta += a * c * (k * eta_p).sinh();
        }
        (self.rect_radius * eta, self.rect_radius * xi)
    }

    /// (latitude, longitude from the central meridian), radians, of (x east, y north), m.
    fn inverse(&self, x: f64, y: f64) -> (f64, f64) {
        let (xi, eta) = (y / self.rect_radius, x / self.rect_radius);
        let (mut xi_p, mut eta_p) = (xi, eta);
        for (j, b) in self.beta.iter().enumerate() {
            let k = 2.0 * (j + 1) as f64;
            let (s, c) = (k * xi).sin_cos();
            xi_p -= b * s * (k * eta).cosh();
            eta_p -= b * c * (k * eta).sinh();
        }
        let s = eta_p.sinh();
        let c = xi_p.cos().max(0.0);
        let r = s.hypot(c);
        if r == 0.0 {
            return (xi_p.signum() * std::f64::consts::FRAC_PI_2, 0.0);
        }
        let tau = geodetic_tau(xi_p.sin() / r, self.e);
        (tau.atan(), s.atan2(c))
    }
}

/// tan of the conformal latitude from tan of the geodetic latitude (Karney eqs. 7–9).
fn conformal_tau(tau: f64, e: f64) -> f64 {
    let tau1 = tau.hypot(1.0);
    let sig = (e * (e * tau / tau1).atanh()).sinh();
    sig.hypot(1.0) * tau - sig * tau1
}

/// tan of the geodetic latitude from tan of the conformal latitude, by Newton's method (Karney eqs. 19–21);
/// converges to machine precision in 2–3 steps.
fn geodetic_tau(tau_p: f64, e: f64) -> f64 {
    let e2m = 1.0 - e * e;
    let mut tau = tau_p / e2m;
    for _ in 0..8 {
        let tau_pi = conformal_tau(tau, e);
        let d = (tau_p - tau_pi) * (1.0 + e2m * tau * tau) / (e2m * tau.hypot(1.0) * tau_pi.hypot(1.0));
        tau += d;
        if d.abs() <= 4.0 * f64::EPSILON * tau.abs().max(1.0) {
            break;
        }
    }
    tau
}

#[cfg(test)]
// The reference values keep every published digit, beyond what an f64 holds, so they read as printed.
#[allow(clippy::excessive_precision)]
mod tests {
    use super::*;

    /// Lines of Karney's transverse Mercator test set, `TMcoords.dat` (C. F. F. Karney, "Test data for the
    /// transverse Mercator projection", 2009, Zenodo record 32470; computed with 80-digit arithmetic, easting
    /// and northing accurate to 0.1 pm): WGS84, central meridian 0°, k0 = 0.9996, no false origin. Columns:
    /// latitude°, longitude°, x m, y m. Taken from the first 258 lines of the file (as reprinted in
    /// PyGeodesy's `test/testTMcoords.py`), keeping every point less than 1000 km from the meridian.
    const TM_COORDS: &[[f64; 4]] = &[
        [
            70.175453699652,
            22.865350231728,
            847598.2665137468857,
            7947180.9624403351564,
        ],
        [
            27.203894742072,
            7.440229319956,
            738062.0477794809553,
            3031007.0741158638797,
        ],
        [
            42.701376407719,
            7.572738186139,
            620365.9050898417601,
            4755542.0265620241836,
        ],
        [
            40.552052236608,
            3.10605643618,
            263004.7709889716198,
            4493669.7624508701848,
        ],
        [
            58.582623413754,
            16.755557927357,
            967777.1585538550834,
            6615684.2665918122107,
        ],
        [
            79.584190378868,
            16.367006094695,
            326141.9757557496954,
            8881325.164542603823,
        ],
        [
            79.932747307768,
            25.363621893141,
            479854.3734451901139,
            8980501.3898956884036,
        ],
        [
            20.166741997072,
            3.143947731274,
            328652.2771294843991,
            2233043.9588736710395,
        ],
        [
            68.071020468737,
            19.392822879186,
            796987.2811043724991,
            7677446.3576754183788,
        ],
        [
            84.986930137199,
            2.067177857261,
            20163.0752214330146,
            9438635.9888499043815,
        ],
        [
            19.376879758731,
            0.344604702538,
            36187.3424147238117,
            2142565.3248023055831,
        ],
        [
            78.691869858364,
            27.591736411927,
            582511.6088260822781,
            8876047.2170705300021,
        ],
        [
            40.893022388204,
            10.668803645636,
            899441.3504769787009,
            4582046.4305161929187,
        ],
        [
            43.977935890852,
            5.672541129169,
            454986.2188972515956,
            4885087.8878842827264,
        ],
        [
            33.028801664026,
            0.765842683855,
            71519.4504575306802,
            3654740.4448518867014,
        ],
        [
            9.916090592983,
            2.895277339837,
            317518.4555464869534,
            1097517.5837454216348,
        ],
        [
            38.617487254111,
            4.099838486616,
            356983.618539634654,
            4282309.0489941972154,
        ],
        [
            57.367533447896,
            8.260865981663,
            496148.2537306291007,
            6388503.3650426645438,
        ],
        [
            43.570988154502,
            7.46449391571,
            602838.450710449767,
            4851370.6372051615015,
        ],
        [
            19.427290417638,
            7.268247299591,
            764616.6650506681717,
            2164299.3379453227242,
        ],
        [
            60.295380699684,
            11.763096536191,
            647913.8897442235616,
            6742382.2282168677249,
        ],
        [
            49.495348846691,
            6.087551111735,
            440696.5100700030027,
            5500355.8262971466109,
        ],
        [
            80.297265209749,
            33.816371631992,
            601728.1497271233657,
            9095352.0481485300158,
        ],
        [
            35.434073450488,
            1.762794707137,
            160012.1869587518858,
            3922609.2532306700222,
        ],
        [
            33.054056916574,
            7.787458413753,
            727939.4383912861907,
            3684363.2368099898959,
        ],
        [
            44.971340061426,
            9.009304223525,
            710421.7058868297322,
            5019406.0759277693493,
        ],
        [
            62.763886473774,
            10.960144152175,
            557642.6277821351813,
            7006911.2516444447618,
        ],
        [
            70.063902088267,
            23.705255280431,
            882126.661735638301,
            7947612.3695055354723,
        ],
        [
            55.753535712331,
            3.471798114123,
            217855.5460780085389,
            6184108.1225681774287,
        ],
        [
            58.542492989325,
            0.162592684741,
            9464.9343875445955,
            6489121.6249442771542,
        ],
        [
            33.182473524247,
            8.216951902375,
            767067.394002692496,
            3701745.8572961374759,
        ],
        [
            65.513347930022,
            9.039528600078,
            416934.2892077992663,
            7295683.4517048496437,
        ],
        [
            19.753508884702,
            1.603846135125,
            168047.3369803282036,
            2185000.046530304967,
        ],
        [
            29.526119573162,
            6.49306920517,
            629892.8222431609312,
            3283914.9104510948801,
        ],
        [
            54.922706739174,
            9.260818037311,
            592653.5538208670326,
            6125529.8100517279554,
        ],
        [
            61.982810332428,
            13.299659317104,
            693459.6718213818294,
            6943779.9910315244271,
        ],
        [
            65.699838958157,
            21.104724677749,
            954378.415174206079,
            7449110.6698066379025,
        ],
        [
            69.499593633291,
            1.928335626092,
            75358.2619616238705,
            7711258.6622510055509,
        ],
        [
            47.143647786825,
            9.512189225272,
            720971.7937060109688,
            5265195.1215547760107,
        ],
        [
            8.920166746304,
            5.101512904759,
            561561.4939374572189,
            989910.2362210683617,
        ],
        [
            3.58204121273,
            1.137286307295,
            126314.1916179008865,
            396006.6879211498981,
        ],
        [
            31.750313985725,
            4.2481669819,
            402511.3467124300447,
            3520621.5619106356485,
        ],
        [
            42.622496157528,
            8.193605260546,
            672108.8979047416191,
            4751554.6570537128986,
        ],
        [
            49.811296434482,
            10.925010729071,
            785205.4501960671258,
            5575158.4230962316151,
        ],
    ];

    /// Ground distance, m, between two nearby geodetic positions (local sphere of radius a is plenty for
    /// sub-millimetre differences).
    fn ground_error_m(a: &Geodetic, b: &Geodetic) -> f64 {
        let dn = (a.latitude_deg - b.latitude_deg).to_radians() * WGS84_A;
        let de = wrap_deg(a.longitude_deg - b.longitude_deg).to_radians()
            * WGS84_A
            * a.latitude_deg.to_radians().cos();
        dn.hypot(de)
    }

    fn geo(lat: f64, lon: f64) -> Geodetic {
        Geodetic {
            latitude_deg: lat,
            longitude_deg: lon,
            height_m: 0.0,
        }
    }

    /// Every test point, moved into `zone` and mirrored into the four quadrants around its central meridian
    /// (the projection is symmetric in both), against its published coordinates.
    fn check_zone_against_karney(zone: u8) -> (f64, f64) {
        let cm = central_meridian_deg(zone);
        let (mut worst_fwd, mut worst_inv) = (0.0f64, 0.0f64);
        for &[lat, lon, x, y] in TM_COORDS {
            for (east, north) in [(true, true), (false, true), (true, false), (false, false)] {
                let g = geo(if north { lat } else { -lat }, cm + if east { lon } else { -lon });
                let e = 500_000.0 + if east { x } else { -x };
                let n = if north { y } else { 10_000_000.0 - y };
                let u = to_utm_zone(&g, zone, north).unwrap();
                assert_eq!((u.zone, u.north), (zone, north));
                let err = (u.easting_m - e).hypot(u.northing_m - n);
                assert!(err <= 1e-3, "zone {zone} {g:?}: {u:?} vs ({e}, {n}): {err} m");
                worst_fwd = worst_fwd.max(err);
                let back = from_utm(&Utm {
                    zone,
                    north,
                    easting_m: e,
                    northing_m: n,
                })
                .unwrap();
                let err = ground_error_m(&back, &g);
                assert!(
                    err <= 1e-3,
                    "zone {zone} ({e}, {n}) -> {back:?} vs {g:?}: {err} m"
                );
                worst_inv = worst_inv.max(err);
            }
        }
        (worst_fwd, worst_inv)
    }

    #[test]
    fn karneys_test_points_within_a_millimetre_in_every_zone_and_hemisphere() {
        let (mut fwd, mut inv) = (0.0f64, 0.0f64);
        for zone in 1..=60 {
            let (f, i) = check_zone_against_karney(zone);
            fwd = fwd.max(f);
            inv = inv.max(i);
        }
        // The measured worst case is printed for the record (`cargo test -p inspecsub-geo -- --nocapture`).
        println!("TMcoords, 60 zones × 4 quadrants: forward max {fwd:.3e} m, inverse max {inv:.3e} m");
        assert!(
            fwd < 1e-6 && inv < 1e-6,
            "series should be nanometre-accurate: {fwd} {inv}"
        );
    }

    /// Outputs of GeographicLib's `GeoConvert -u -s -p 9` (standard zone, nanometre digits), as quoted in
    /// the tests of the UTMUPS Swift port of GeographicLib (`UTMTests.swift`), and the GeoConvert manual's
    /// own example (33.3°N 44.4°E = 38n 444140.54 3684706.36).
    #[test]
    fn geoconvert_examples_with_false_origins() {
        let cases = [
            (
                (-31.93980, 115.96650),
                (50, false, 402314.322464520, 6465770.872261507),
            ),
            (
                (47.6514, 106.8216),
                (48, true, 636793.955125689, 5279163.338930206),
            ),
        ];
        for ((lat, lon), (zone, north, e, n)) in cases {
            let u = to_utm(&geo(lat, lon)).unwrap();
            assert_eq!((u.zone, u.north), (zone, north));
            let err = (u.easting_m - e).hypot(u.northing_m - n);
            assert!(err < 1e-6, "{lat} {lon}: {u:?}, {err} m");
        }
        let u = to_utm(&geo(33.3, 44.4)).unwrap();
        assert_eq!((u.zone, u.north, u.epsg_code()), (38, true, 32638));
        assert!((u.easting_m - 444140.54).abs() < 0.005 && (u.northing_m - 3684706.36).abs() < 0.005);
        let inverse = [
            (
                (38, true, 444140.54, 3684706.36),
                (33.30000003988349, 44.39999994689769),
            ),
            (
                (50, false, 402357.0, 6465717.0),
                (-31.94028962404897, 115.96694602276638),
            ),
        ];
        for ((zone, north, e, n), (lat, lon)) in inverse {
            let g = from_utm(&Utm {
                zone,
                north,
                easting_m: e,
                northing_m: n,
            })
            .unwrap();
            let err = ground_error_m(&g, &geo(lat, lon));
            assert!(err < 1e-6, "{zone} {e} {n}: {g:?}, {err} m");
        }
    }

    #[test]
    fn standard_zones_follow_the_grid_and_its_exceptions() {
        let zone = |lat, lon| standard_zone(&geo(lat, lon)).unwrap();
        assert_eq!(zone(41.37, 0.27), 31); // Mequinenza reservoir
        assert_eq!(zone(0.0, -180.0), 1);
        assert_eq!(zone(0.0, 180.0), 1); // 180°E is 180°W
        assert_eq!(zone(0.0, 179.999), 60);
        assert_eq!(zone(0.0, -0.001), 30);
        assert_eq!(zone(0.0, 0.0), 31);
        assert_eq!(zone(60.0, 5.0), 32); // Norway: 32V widened west
        assert_eq!(zone(60.0, 2.9), 31);
        assert_eq!(zone(64.0, 5.0), 31); // above band V
        assert_eq!(zone(78.0, 8.9), 31); // Svalbard
        assert_eq!(zone(78.0, 9.0), 33);
        assert_eq!(zone(78.0, 20.9), 33);
        assert_eq!(zone(78.0, 21.0), 35);
        assert_eq!(zone(78.0, 33.0), 37);
        assert_eq!(zone(78.0, 42.0), 38);
        assert_eq!(zone(71.9, 8.0), 32);
    }

    #[test]
    fn epsg_codes() {
        assert_eq!(epsg_code(31, true), 32631);
        assert_eq!(epsg_code(1, false), 32701);
        assert_eq!(epsg_code(60, false), 32760);
    }

    #[test]
    fn bad_input_is_refused_naming_the_field() {
        assert_eq!(
            to_utm(&geo(f64::NAN, 0.0)).unwrap_err(),
            GeoError::NonFinite {
                field: "latitude_deg"
            }
        );
        assert!(matches!(
            to_utm(&geo(85.0, 0.0)),
            Err(GeoError::LatitudeOutOfRange {
                field: "latitude_deg",
                ..
            })
        ));
        assert!(matches!(
            to_utm(&geo(-80.5, 0.0)),
            Err(GeoError::LatitudeOutOfRange { .. })
        ));
        assert_eq!(
            to_utm_zone(&geo(0.0, 0.0), 0, true).unwrap_err(),
            GeoError::InvalidZone(0)
        );
        assert_eq!(
            to_utm_zone(&geo(0.0, 0.0), 61, true).unwrap_err(),
            GeoError::InvalidZone(61)
        );
        assert!(matches!(
            to_utm_zone(&geo(0.0, 60.0), 31, true),
            Err(GeoError::TooFarFromMeridian { zone: 31, .. })
        ));
        let u = Utm {
            zone: 31,
            north: true,
            easting_m: f64::INFINITY,
            northing_m: 0.0,
        };
        assert_eq!(
            from_utm(&u).unwrap_err(),
            GeoError::NonFinite { field: "easting_m" }
        );
        let u = Utm {
            zone: 31,
            north: true,
            easting_m: 500_000.0,
            northing_m: 20e6,
        };
        assert!(matches!(
            from_utm(&u),
            Err(GeoError::Invalid {
                field: "northing_m",
                ..
            })
        ));
    }

    #[test]
    fn a_forced_neighbour_zone_and_the_poles_work() {
        // A point on the 6°E zone boundary, in both zones; the round trip returns it.
        let g = geo(41.0, 6.0);
        for zone in [31, 32] {
            let u = to_utm_zone(&g, zone, true).unwrap();
            assert!(ground_error_m(&from_utm(&u).unwrap(), &g) < 1e-9);
        }
        let pole = to_utm_zone(&geo(90.0, 17.0), 33, true).unwrap();
        assert!((pole.easting_m - 500_000.0).abs() < 1e-6);
        // The northing of the pole is k0 times the meridian quadrant, 10 001 965.729 m for WGS84.
        assert!(
            (pole.northing_m - 0.9996 * 10_001_965.729_3).abs() < 1e-3,
            "{pole:?}"
        );
    }

    mod properties {
        use super::*;
        use proptest::prelude::*;

        proptest! {
            #[test]
            fn utm_to_wgs84_to_utm_round_trips(
                zone in 1u8..=60,
                north in any::<bool>(),
                x in -600_000.0f64..600_000.0,
                y in 0.0f64..9_300_000.0,
            ) {
                let u = Utm {
                    zone,
                    north,
                    easting_m: 500_000.0 + x,
                    northing_m: if north { y } else { 10_000_000.0 - y },
                };
                let g = from_utm(&u).unwrap();
                let back = to_utm_zone(&g, zone, north).unwrap();
                let err = (back.easting_m - u.easting_m).hypot(back.northing_m - u.northing_m);
                prop_assert!(err < 1e-6, "{u:?} -> {g:?} -> {back:?}: {err} m");
            }
        }
    }
}
