//! `inspecsub mosaic --images DIR` without `--nav` on the Skerki frames: one mosaic of every frame in
//! a local engineering frame, in pixels (no scale given) and in metres (`--gsd`), said so in
//! `mosaic.json` and in the GeoTIFF; a bad control file stops it with the file, line and column.

use std::path::Path;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_inspecsub");

#[test]
fn skerki_mosaics_in_a_local_frame_in_pixels_or_metres() {
    let skerki = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/underwater/skerki");
    if !skerki.is_dir() {
        eprintln!("SKIPPED: {} is absent", skerki.display());
        return;
    }
    let tmp = std::env::temp_dir().join(format!("inspecsub-cli-unnav-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    for (name, extra, unit, pixel) in [
        ("px", vec![], "pixel of the first frame", 1.0),
        (
            "m",
            vec!["--gsd", "0.004", "--resolution", "0.008"],
            "metre",
            0.008,
        ),
    ] {
        std::fs::create_dir_all(tmp.join(name)).unwrap();
        let tif = tmp.join(name).join("mosaic.tif");
        let o = Command::new(BIN)
            .args(["mosaic", "--images"])
            .arg(&skerki)
            .arg("--out")
            .arg(&tif)
            .args(&extra)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{err}");
        assert!(err.contains("local engineering frame"), "{err}");
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(tif.with_extension("json")).unwrap()).unwrap();
        assert_eq!(json["local_frame"]["units"], unit, "{}", json["local_frame"]);
        assert_eq!(json["images"].as_array().unwrap().len(), 6);
        assert_eq!(json["blend"]["images_used"], 6);
        let back = geo::geotiff::read(&tif).unwrap();
        let t = back.georef.transform.0;
        assert!(back.georef.crs.is_none(), "{:?}", back.georef.crs);
        // No layer in map coordinates the mosaic does not have.
        for layer in ["mosaic-footprints.geojson", "mosaic-dsm.tif", "mosaic-ties.ply"] {
            assert!(
                !tmp.join(name).join(layer).exists(),
                "{layer} written without a georeference"
            );
        }
        assert!(
            (t[1] - pixel).abs() < 1e-9 * pixel.max(1.0) && (t[5] + pixel).abs() < 1e-9 * pixel.max(1.0),
            "{t:?}"
        );
    }
    // A control point in an image the sequence does not have.
    let gcps = tmp.join("gcps.csv");
    std::fs::write(
        &gcps,
        "image,x,y,easting,northing\nimg_1.tif,10,20,0,0\nimg_7.tif,1,2,3,4\n",
    )
    .unwrap();
    let o = Command::new(BIN)
        .args(["mosaic", "--images"])
        .arg(&skerki)
        .arg("--gcps")
        .arg(&gcps)
        .arg("--out")
        .arg(tmp.join("px").join("g.tif"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("gcps.csv: line 3, column 1 (`image`)") && err.contains("img_7.tif"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&tmp);
}
