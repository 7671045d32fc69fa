//! The dive folder's typed files: what is written reads back, a bad cell is reported by file, line,
//! column and field, and nothing half-written carries a file's name.

use inspecsub_io::folder::{
    AtomicFile, CsvRow, NavRow, TargetViewRow, TieRow, TruthPoseRow, TruthTargetRow, optional,
};
use inspecsub_io::{DiveFolder, FolderError};
use std::io::Write;

fn nav_row(t: f64) -> NavRow {
    NavRow {
        time: t,
        x: 1.25,
        y: -3.5,
        z: 24.125,
        yaw_deg: 359.9,
        u: 0.3,
        v: -0.01,
        w: 0.0,
        r_deg_s: 1.5,
        latitude_deg: 41.123456789,
        longitude_deg: 0.987654321,
        std_x: 0.12,
        std_y: 0.13,
        std_z: 0.02,
        std_yaw_deg: 0.5,
    }
}

#[test]
fn nav_csv_reads_back_what_the_navigator_wrote_with_its_number_formatting() {
    let dir = tempfile::tempdir().unwrap();
    let dive = DiveFolder::open(dir.path()).unwrap();
    let rows = vec![nav_row(0.1), nav_row(0.2)];
    dive.write_nav(&rows).unwrap();
    let text = std::fs::read_to_string(dive.nav_csv()).unwrap();
    assert_eq!(
        text.lines().next().unwrap(),
        "time,x,y,z,yaw,u,v,w,r,latitude,longitude,std_x,std_y,std_z,std_yaw"
    );
    assert_eq!(
        text.lines().nth(1).unwrap(),
        "0.100000,1.2500,-3.5000,24.1250,359.900,0.3000,-0.0100,0.0000,1.5000,41.123456789,0.987654321,\
         0.1200,0.1300,0.0200,0.5000"
    );
    assert_eq!(dive.read_nav().unwrap(), rows);
}

#[test]
fn a_bad_cell_names_the_file_line_column_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let dive = DiveFolder::open(dir.path()).unwrap();
    dive.write_nav(&[nav_row(0.1), nav_row(0.2)]).unwrap();
    let text = std::fs::read_to_string(dive.nav_csv()).unwrap();
    let bad = text
        .replacen("359.900", "north", 2)
        .replacen("north", "359.900", 1);
    std::fs::write(dive.nav_csv(), bad).unwrap();
    let e = dive.read_nav().unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(&e, FolderError::BadValue { line: 3, column: 5, field, .. } if field == "yaw"),
        "{msg}"
    );
    assert!(
        msg.contains("nav.csv") && msg.contains("`north` is not a number"),
        "{msg}"
    );

    std::fs::write(dive.nav_csv(), "time,x,y\n0,1,2\n").unwrap();
    let msg = dive.read_nav().unwrap_err().to_string();
    assert!(msg.contains("line 1: missing required column `z`"), "{msg}");

    std::fs::write(dive.nav_csv(), text.replacen("1.2500", "inf", 1)).unwrap();
    let msg = dive.read_nav().unwrap_err().to_string();
    assert!(
        msg.contains("line 2, column 2 (`x`): `inf` is not finite"),
        "{msg}"
    );
}

#[test]
fn columns_are_found_by_name_in_any_order() {
    let dir = tempfile::tempdir().unwrap();
    let dive = DiveFolder::open(dir.path()).unwrap();
    std::fs::write(
        dive.ties_csv(),
        "# tie points\nviews, rms_px, north_m, east_m, down_m, extra\n3, 0.5, 1, 2, 25, x\n",
    )
    .unwrap();
    assert_eq!(
        dive.read_ties().unwrap(),
        vec![TieRow {
            north_m: 1.0,
            east_m: 2.0,
            down_m: 25.0,
            views: 3,
            rms_px: 0.5,
        }]
    );
}

#[test]
fn truth_files_round_trip_and_an_absent_one_is_none() {
    let dir = tempfile::tempdir().unwrap();
    let dive = DiveFolder::open(dir.path()).unwrap();
    assert!(optional(dive.read_truth_targets()).unwrap().is_none());

    let pose = TruthPoseRow::of_state(
        1.5,
        [1.0, 2.0, 20.0, 0.01, -0.02, 3.0],
        [0.3, 0.0, 0.01, 0.0, 0.0, 0.1],
    );
    let mut w = dive.create_truth_trajectory().unwrap();
    w.write(&pose).unwrap();
    assert!(
        !dive.truth_trajectory_csv().exists(),
        "only a finished file carries its name"
    );
    w.finish().unwrap();
    assert_eq!(
        std::fs::read_to_string(dive.truth_trajectory_csv()).unwrap(),
        "time,x,y,z,roll,pitch,yaw,u,v,w,r\n1.500,1.00000,2.00000,20.00000,0.010000,-0.020000,3.000000,\
         0.30000,0.00000,0.01000,0.100000\n"
    );
    assert_eq!(dive.read_truth_trajectory().unwrap(), vec![pose]);

    let target = TruthTargetRow {
        x: 1.0,
        y: 2.0,
        z: 25.0,
        diameter_m: 0.02,
    };
    dive.write_truth_targets(&[target]).unwrap();
    assert_eq!(optional(dive.read_truth_targets()).unwrap(), Some(vec![target]));

    let view = TargetViewRow {
        image: DiveFolder::image_name(42),
        time: 4.2,
        target: 0,
        col: 100.25,
        row: 50.5,
        range_m: 1.5,
        visible_fraction: 1.0,
    };
    dive.write_target_views(std::slice::from_ref(&view)).unwrap();
    assert_eq!(dive.read_target_views().unwrap(), vec![view]);
    let mut line = Vec::new();
    dive.read_target_views().unwrap()[0].write(&mut line).unwrap();
    assert_eq!(
        String::from_utf8(line).unwrap(),
        "images/000042.png,4.200,0,100.25,50.50,1.5000,1.000\n"
    );
}

#[test]
fn camera_toml_round_trips_and_a_bad_one_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let dive = DiveFolder::open(dir.path()).unwrap();
    let cam = types::CameraModel::ictineu_downward();
    dive.write_camera(&cam).unwrap();
    assert_eq!(
        std::fs::read_to_string(dive.camera_toml()).unwrap(),
        toml::to_string(&cam).unwrap()
    );
    assert_eq!(dive.camera().unwrap(), cam);
    std::fs::write(dive.camera_toml(), "width = \"wide\"\n").unwrap();
    let msg = dive.camera().unwrap_err().to_string();
    assert!(msg.contains("camera.toml") && msg.contains("width"), "{msg}");
}

#[test]
fn an_abandoned_write_leaves_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("truth").join("partial.csv");
    {
        let mut f = AtomicFile::create(&path).unwrap();
        f.write_all(b"half a line").unwrap();
    }
    assert!(!path.exists());
    assert_eq!(std::fs::read_dir(dir.path().join("truth")).unwrap().count(), 0);
}

#[test]
fn open_refuses_a_missing_folder() {
    let dir = tempfile::tempdir().unwrap();
    let e = DiveFolder::open(dir.path().join("nope")).unwrap_err();
    assert!(e.to_string().contains("not a dive folder"), "{e}");
}
