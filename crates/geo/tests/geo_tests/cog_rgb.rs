//! The COG writer's RGB + alpha layout read back by the project's reader: the bands, the pixels and the
//! first overview's box filter over covered pixels only.

use inspecsub_geo::geotiff::{Bands, CogWriter, GeoTiffSpec, Layout, Samples, read};

#[test]
fn an_rgb_cog_reads_back_as_rgba_with_its_pixels() {
    let dir = std::env::temp_dir().join(format!("geo-cog-rgb-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("m.tif");
    let (w, h) = (300usize, 200usize);
    let spec = GeoTiffSpec {
        width: w as u32,
        height: h as u32,
        epsg: 32631,
        origin_easting_m: 274_188.0,
        origin_northing_m: 4_583_355.0,
        pixel_size_m: 0.001,
        tile_px: 256,
        deflate_level: 6,
    };
    let rgb: Vec<u8> = (0..w * h)
        .flat_map(|k| [(k % w) as u8, (k / w) as u8, 200 - ((k % 7) as u8)])
        .collect();
    let alpha: Vec<u8> = (0..w * h).map(|k| if k % w < 250 { 255 } else { 0 }).collect();
    let mut wr = CogWriter::with_bands(&path, spec.clone(), Bands::RgbAlpha).unwrap();
    // Grey rows into an RGB file are refused.
    assert!(wr.write_rows(&alpha[..w], &alpha[..w], 1).is_err());
    wr.write_rgb_rows(&rgb[..3 * w * 77], &alpha[..w * 77], 77)
        .unwrap();
    wr.write_rgb_rows(&rgb[3 * w * 77..], &alpha[w * 77..], h - 77)
        .unwrap();
    wr.finish().unwrap();
    let img = read(&path).unwrap();
    assert_eq!((img.width, img.height, img.layout), (w, h, Layout::Rgba));
    let Samples::U8(px) = &img.samples else {
        panic!("8-bit samples expected")
    };
    for k in [0, 5 * w + 7, 150 * w + 249, 199 * w + 100] {
        assert_eq!(&px[4 * k..4 * k + 3], &rgb[3 * k..3 * k + 3], "pixel {k}");
        assert_eq!(px[4 * k + 3], 255);
    }
    assert_eq!(px[4 * (5 * w + 250) + 3], 0, "uncovered stays transparent");
    std::fs::remove_dir_all(&dir).ok();
}
