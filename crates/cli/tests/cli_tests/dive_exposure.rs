//! `inspecsub dive` with automatic exposure: each image event in the dive log carries the exposure its
//! frame was taken with (the frames' highlights sit at the metering target), not the configured one.

use std::process::Command;

use dive_io::DiveReader;
use types::Message;

#[test]
fn closed_loop_image_events_log_the_exposure_each_frame_was_taken_with() {
    let dir = std::env::temp_dir().join(format!("inspecsub-dive-exposure-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut cfg = sim::config::ScenarioConfig::preset("test").unwrap();
    cfg.faults.clear();
    cfg.truth.orthophoto = false;
    cfg.camera.render.sensor.auto_exposure = true;
    let configured = cfg.camera.render.sensor.exposure_s;
    let target = cfg.camera.render.sensor.auto_exposure_target_dn;
    let world = dir.join("world.toml");
    std::fs::write(&world, toml::to_string(&cfg).unwrap()).unwrap();
    let mission = dir.join("exposure.mcl");
    std::fs::write(
        &mission,
        "mission \"exposure\" {\n    StartCamera(rate_hz = 2)\n    AchieveAltitudeDist(altitude_m = 0.45)\n}\n",
    )
    .unwrap();
    let out = dir.join("dive");
    // Starting 0.55 m over the 20 m bottom: the camera (0.25 m below the vehicle) is close enough that the
    // configured exposure would clip the lit bottom.
    let status = Command::new(env!("CARGO_BIN_EXE_inspecsub"))
        .arg("dive")
        .arg(&mission)
        .arg("--sim")
        .arg(&world)
        .args([
            "--mode",
            "autonomous",
            "--start",
            "0,0,19.45,0",
            "--duration",
            "8",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let (mut frames, mut shortened) = (0, 0);
    for m in DiveReader::open(&out).unwrap().messages().unwrap() {
        let Message::Image(e) = m.unwrap() else { continue };
        frames += 1;
        assert!(e.exposure_s > 0.0 && e.exposure_s <= configured, "{e:?}");
        if e.exposure_s < configured * 0.999 {
            shortened += 1;
            let img = image::open(out.join(&e.file)).unwrap().to_luma8();
            let mut v = img.as_raw().clone();
            v.sort_unstable();
            let p99 = v[(v.len() - 1) * 99 / 100] as f64;
            assert!(
                (p99 - target).abs() < 12.0,
                "{}: p99 {p99} DN at {} s",
                e.file,
                e.exposure_s
            );
        }
    }
    assert!(
        frames >= 8 && shortened * 2 >= frames,
        "{shortened} of {frames} frames shortened"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
