//! Columns a later version added to a dive file (`targets.csv`'s and `density.csv`'s map columns): a
//! file written before them still reads, a file written now round-trips them, and a bad value in one is
//! rejected naming the file, line and column like any other.

use inspecsub_io::DiveFolder;
use inspecsub_io::folder::{DensityRow, TargetRow};

fn folder(name: &str) -> DiveFolder {
    let dir = std::env::temp_dir().join(format!("io-added-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    DiveFolder::create(dir).unwrap()
}

#[test]
fn an_older_targets_csv_reads_with_the_map_columns_unknown() {
    let dive = folder("old");
    std::fs::write(
        dive.targets_csv(),
        "x,y,diameter_m,contrast,width_m,heading_deg,snr\n1.5,-2.25,0.0200,0.300,0.0100,45.0,12.0\n",
    )
    .unwrap();
    let rows = dive.read_targets().unwrap();
    assert_eq!(rows.len(), 1);
    assert_eq!((rows[0].x, rows[0].y, rows[0].epsg), (1.5, -2.25, 0));
    assert!(rows[0].easting_m.is_nan() && rows[0].latitude_deg.is_nan());
    std::fs::write(dive.density_csv(), "x,y,mussels_per_m2\n0.25,0.25,4\n").unwrap();
    let cells = dive.read_density().unwrap();
    assert_eq!(cells[0].mussels_per_m2, 4.0);
    assert!(cells[0].northing_m.is_nan());
    // A column that was always there is still required.
    std::fs::write(
        dive.targets_csv(),
        "x,diameter_m,contrast,width_m,heading_deg,snr\n1,0.02,0.3,0.01,4,5\n",
    )
    .unwrap();
    let e = dive.read_targets().unwrap_err().to_string();
    assert!(e.contains("missing required column `y`"), "{e}");
    let _ = std::fs::remove_dir_all(dive.root());
}

#[test]
fn the_map_columns_round_trip_and_a_bad_one_names_its_cell() {
    let dive = folder("new");
    let row = TargetRow {
        x: 1.25,
        y: -0.5,
        easting_m: 275_123.456_7,
        northing_m: 4_582_987.654_3,
        latitude_deg: 41.370_012_345,
        longitude_deg: 0.300_098_765,
        epsg: 32631,
        diameter_m: 0.021,
        contrast: 0.3,
        width_m: 0.01,
        heading_deg: 12.5,
        snr: 9.5,
    };
    dive.write_targets(&[row]).unwrap();
    assert_eq!(dive.read_targets().unwrap(), vec![row]);
    let cell = DensityRow {
        x: 0.25,
        y: 0.75,
        easting_m: 275_000.125,
        northing_m: 4_583_000.5,
        latitude_deg: 41.37,
        longitude_deg: 0.3,
        epsg: 32631,
        mussels_per_m2: 8.0,
    };
    dive.write_density(&[cell]).unwrap();
    assert_eq!(dive.read_density().unwrap(), vec![cell]);
    let text = std::fs::read_to_string(dive.targets_csv())
        .unwrap()
        .replace("275123.4567", "east");
    std::fs::write(dive.targets_csv(), text).unwrap();
    let e = dive.read_targets().unwrap_err().to_string();
    assert!(
        e.contains("line 2, column 3 (`easting_m`): `east` is not a number"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(dive.root());
}
