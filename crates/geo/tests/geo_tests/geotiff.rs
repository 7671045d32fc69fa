//! The GeoTIFF reader on a real AUV frame (JPEG-compressed RGB, rotated affine) and on what the writers
//! write.

use inspecsub_geo::geotiff::{
    CogWriter, Crs, GeoTiffSpec, Layout, NorthUp, Samples, read, read_header, write_gray_strips,
};
use std::path::{Path, PathBuf};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("geo-geotiff-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn a_real_auv_frame_reads_with_the_geotransform_and_epsg_gdal_prints() {
    // ACFR's Tasmanian survey: 1360 × 1024 RGB, JPEG in strips, a ModelTransformation turned by the
    // vehicle's heading, WGS 84 / UTM zone 55S.
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/underwater/acfr/dataset1-a/1.tif");
    if !path.exists() {
        eprintln!("{} is not here: the real-frame check did not run", path.display());
        return;
    }
    let img = read(&path).unwrap();
    assert_eq!((img.width, img.height, img.layout), (1360, 1024, Layout::Rgb));
    assert_eq!(img.georef.crs, Some(Crs::Projected(32755)));
    // The header alone gives the same size and georeference.
    assert_eq!(read_header(&path).unwrap(), (1360, 1024, img.georef));
    // `gdalinfo 1.tif`: GeoTransform.
    let gdal = [
        522962.7819218864,
        3.936907151312385e-06,
        0.001184530219513454,
        5178950.545964685,
        0.001184530219513454,
        -3.936907151312385e-06,
    ];
    for (k, (got, want)) in img.georef.transform.0.iter().zip(gdal).enumerate() {
        assert!(
            (got - want).abs() <= 1e-9 * want.abs().max(1.0),
            "coefficient {k}: {got} vs {want}"
        );
    }
    assert_eq!(
        img.georef.transform.north_up_pixel_m(),
        None,
        "a rotated frame is not north-up"
    );
    let Samples::U8(px) = &img.samples else {
        panic!("8-bit samples expected");
    };
    assert_eq!(px.len(), 1360 * 1024 * 3);
    // A decoded photograph, not a blank: its samples spread over the range.
    let (lo, hi) = px.iter().fold((255u8, 0u8), |(l, h), &v| (l.min(v), h.max(v)));
    assert!(hi - lo > 100, "samples {lo}..{hi}");
}

#[test]
fn a_cog_reads_back_with_its_grey_alpha_and_north_up_georeference() {
    let dir = scratch("cog");
    let path = dir.join("m.tif");
    let (w, h) = (300u32, 200u32);
    let spec = GeoTiffSpec {
        width: w,
        height: h,
        epsg: 32631,
        origin_easting_m: 274_188.194_7,
        origin_northing_m: 4_583_355.583_8,
        pixel_size_m: 0.0007,
        tile_px: 256,
        deflate_level: 6,
    };
    let gray: Vec<u8> = (0..w * h).map(|k| ((k % w) as u8).wrapping_mul(3)).collect();
    let alpha: Vec<u8> = (0..w * h).map(|k| if k % w < 250 { 255 } else { 0 }).collect();
    let mut wr = CogWriter::create(&path, spec.clone()).unwrap();
    wr.write_rows(&gray, &alpha, h as usize).unwrap();
    wr.finish().unwrap();
    let img = read(&path).unwrap();
    assert_eq!((img.width, img.height, img.layout), (300, 200, Layout::GrayAlpha));
    assert_eq!(img.georef.crs, Some(Crs::Projected(32631)));
    assert_eq!(img.georef.transform.north_up_pixel_m(), Some(0.0007));
    let (e, n) = img.georef.transform.apply(0.0, 0.0);
    assert_eq!((e, n), (spec.origin_easting_m, spec.origin_northing_m));
    let Samples::U8(px) = &img.samples else {
        panic!("8-bit samples expected");
    };
    let k = 5 * 300 + 7;
    assert_eq!((px[2 * k], px[2 * k + 1]), (gray[k], 255));
    assert_eq!(px[2 * (5 * 300 + 250) + 1], 0);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_strip_raster_reads_back_grey_with_its_corner() {
    let dir = scratch("strip");
    let path = dir.join("t.tif");
    let pixels: Vec<u8> = (0..40 * 30).map(|k| (k % 251) as u8).collect();
    let place = NorthUp {
        epsg: 32756,
        origin_easting_m: 500_000.0,
        origin_northing_m: 6_000_000.0,
        pixel_size_m: 0.002,
    };
    write_gray_strips(&path, 40, 30, &pixels, &place).unwrap();
    let img = read(&path).unwrap();
    assert_eq!((img.width, img.height, img.layout), (40, 30, Layout::Gray));
    assert_eq!(img.georef.crs, Some(Crs::Projected(32756)));
    assert_eq!(img.georef.transform.apply(10.0, 0.0), (500_000.02, 6_000_000.0));
    assert_eq!(img.samples, Samples::U8(pixels));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_missing_file_and_a_file_without_georeference_name_themselves() {
    let dir = scratch("bad");
    let err = read(&dir.join("none.tif")).unwrap_err().to_string();
    assert!(err.contains("none.tif"), "{err}");
    let plain = dir.join("plain.tif");
    let file = std::fs::File::create(&plain).unwrap();
    let mut enc = tiff::encoder::TiffEncoder::new(file).unwrap();
    enc.write_image::<tiff::encoder::colortype::RGB16>(4, 3, &[7u16; 36])
        .unwrap();
    let err = read(&plain).unwrap_err().to_string();
    assert!(
        err.contains("plain.tif") && err.contains("ModelPixelScale"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_pixel_is_point_rotated_rgba16_raster_gets_gdal_s_corner_geotransform() {
    use tiff::tags::Tag;
    let dir = scratch("point");
    let path = dir.join("r.tif");
    let file = std::fs::File::create(&path).unwrap();
    let mut enc = tiff::encoder::TiffEncoder::new(file).unwrap();
    let mut img = enc.new_image::<tiff::encoder::colortype::RGBA16>(4, 3).unwrap();
    // 30° rotation, 1 cm pixels; the map point of pixel (0, 0)'s centre is (1000, 2000).
    let (c, s) = (0.01 * 30f64.to_radians().cos(), 0.01 * 30f64.to_radians().sin());
    let m = [
        c, s, 0.0, 1000.0, s, -c, 0.0, 2000.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0,
    ];
    img.encoder()
        .write_tag(Tag::ModelTransformationTag, &m[..])
        .unwrap();
    // Geographic WGS 84, PixelIsPoint.
    let keys: [u16; 12] = [1, 1, 0, 2, 1025, 0, 1, 2, 2048, 0, 1, 4326];
    img.encoder()
        .write_tag(Tag::GeoKeyDirectoryTag, &keys[..])
        .unwrap();
    img.write_data(&[513u16; 48]).unwrap();
    let r = read(&path).unwrap();
    assert_eq!(
        (r.layout, r.georef.crs),
        (Layout::Rgba, Some(Crs::Geographic(4326)))
    );
    assert_eq!(r.samples, Samples::U16(vec![513; 48]));
    let (x, y) = r.georef.transform.apply(0.5, 0.5);
    assert!((x - 1000.0).abs() < 1e-9 && (y - 2000.0).abs() < 1e-9, "{x} {y}");
    std::fs::remove_dir_all(&dir).ok();
}
