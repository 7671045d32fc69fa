//! The GeoKey directory (GeoTIFF 1.1, `GeoKeyDirectoryTag`): written for a projected CRS, looked up key by
//! key when read.

/// `GTModelTypeGeoKey`: projected, geographic or geocentric.
pub(crate) const MODEL_TYPE: u16 = 1024;
/// `GTRasterTypeGeoKey`: 1 = PixelIsArea, 2 = PixelIsPoint.
pub(crate) const RASTER_TYPE: u16 = 1025;
/// `GeographicTypeGeoKey`: the EPSG code of a geographic CRS.
pub(crate) const GEOGRAPHIC_TYPE: u16 = 2048;
/// `ProjectedCSTypeGeoKey`: the EPSG code of a projected CRS.
pub(crate) const PROJECTED_CS_TYPE: u16 = 3072;
/// `ProjLinearUnitsGeoKey`: 9001 = metre.
const PROJ_LINEAR_UNITS: u16 = 3076;

/// `GTRasterTypeGeoKey` value of a raster whose tie points name pixel centres.
pub(crate) const PIXEL_IS_POINT: u16 = 2;

/// The GeoKey directory of a projected CRS by EPSG code: version 1.1.0, four keys sorted by id —
/// model type projected, pixels as areas, the CRS, metres.
pub fn projected_geokeys(epsg: u16) -> [u16; 20] {
    [
        1,
        1,
        0,
        4,
        MODEL_TYPE,
        0,
        1,
        1,
        RASTER_TYPE,
        0,
        1,
        1,
        PROJECTED_CS_TYPE,
        0,
        1,
        epsg,
        PROJ_LINEAR_UNITS,
        0,
        1,
        9001,
    ]
}

/// The value of key `id` in a directory, when it is stored in the directory itself (location 0) rather
/// than in the double or ASCII parameter tags.
pub(crate) fn lookup(directory: &[u16], id: u16) -> Option<u16> {
    directory
        .get(4..)
        .unwrap_or(&[])
        .chunks_exact(4)
        .find(|k| k[0] == id && k[1] == 0)
        .map(|k| k[3])
}
