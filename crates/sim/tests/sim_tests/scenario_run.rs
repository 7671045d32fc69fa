//! Running whole scenarios: the dive folder opens, every channel is there at its rate, faults appear at
//! their times, and the same seed gives the same bytes.

use dive_io::DiveReader;
use inspecsub_sim as sim;
use sim::ScenarioConfig;
use std::collections::BTreeMap;
use std::path::Path;
use types::Message;

fn run(cfg: &ScenarioConfig, dir: &Path) -> sim::RunSummary {
    sim::run_scenario(cfg, dir, &mut |_| {}).expect("scenario runs")
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("inspecsub-sim-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn the_test_preset_writes_a_dive_with_every_channel_at_its_rate() {
    let cfg = ScenarioConfig::preset("test").unwrap();
    let dir = tmp("channels");
    let summary = run(&cfg, &dir);
    let reader = DiveReader::open(&dir).unwrap();
    assert!(reader.info().simulated);
    let mut by: BTreeMap<String, Vec<Message>> = BTreeMap::new();
    let mut last = f64::NEG_INFINITY;
    for m in reader.messages().unwrap() {
        let m = m.unwrap();
        assert!(m.time() >= last - 1e-12, "time order");
        last = m.time();
        by.entry(m.channel().to_string()).or_default().push(m);
    }
    let d = cfg.duration_s;
    let s = &cfg.sensors;
    let expect = |ch: &str, rate: f64, per: usize| {
        let n = by.get(ch).map_or(0, Vec::len);
        let want = ((d * rate).floor() as usize + 1) * per;
        assert_eq!(n, want, "{ch}: {n} messages, want {want}");
    };
    expect("dvl", s.dvl.rate_hz, 1);
    expect("depth", s.depth.rate_hz, 1);
    expect("heading", s.compass.rate_hz, 1);
    expect("altitude", s.echosounder.rate_hz, 1);
    expect("gps", s.gps.rate_hz, 1);
    expect("surface_attitude", s.mru.rate_hz, 1);
    expect("housing", s.housing.rate_hz, s.housing.housings.len());
    expect("image", cfg.camera.rate_hz, 1);
    let pings = by.get("usbl").map_or(0, Vec::len);
    assert!((3..=9).contains(&pings), "usbl {pings}");
    assert!(by.get("vehicle_fix").map_or(0, Vec::len) >= pings - 1);
    assert!(by.get("truth_pose").map_or(0, Vec::len) >= by["depth"].len());
    assert!(by.get("truth_boat").is_some_and(|v| !v.is_empty()));
    // Images exist and are of the configured size.
    assert_eq!(summary.images as usize, by["image"].len());
    for m in &by["image"] {
        let Message::Image(e) = m else { unreachable!() };
        let img = image::open(dir.join(&e.file)).unwrap();
        assert_eq!(
            (img.width(), img.height()),
            (cfg.camera.model.width, cfg.camera.model.height)
        );
    }
    assert!(dir.join("camera.toml").exists() && dir.join("truth/trajectory.csv").exists());
    assert!(dir.join("truth/targets.csv").exists());
    // The truth GeoTIFF is in the UTM zone of the site (31N at 0.30° E), at its pixel size.
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth/orthophoto_utm.json")).unwrap())
            .unwrap();
    assert_eq!(info["epsg"], 32631);
    let tif = image::open(dir.join("truth/orthophoto_utm.tif")).unwrap();
    assert_eq!(tif.width() as u64, info["width"].as_u64().unwrap());
    let px = cfg.truth.orthophoto_m_per_px;
    let covered = tif.width() as f64 * px * tif.height() as f64 * px;
    assert!(
        covered >= cfg.survey.length_m * cfg.survey.width_m,
        "covers {covered} m²"
    );
    // The truth GeoTIFF is in the UTM zone of the site (31N at 0.30° E), at its pixel size.
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth/orthophoto_utm.json")).unwrap())
            .unwrap();
    assert_eq!(info["epsg"], 32631);
    let tif = image::open(dir.join("truth/orthophoto_utm.tif")).unwrap();
    assert_eq!(tif.width() as u64, info["width"].as_u64().unwrap());
    let px = cfg.truth.orthophoto_m_per_px;
    let covered = tif.width() as f64 * px * tif.height() as f64 * px;
    assert!(
        covered >= cfg.survey.length_m * cfg.survey.width_m,
        "covers {covered} m²"
    );
    let cam: types::CameraModel =
        toml::from_str(&std::fs::read_to_string(dir.join("camera.toml")).unwrap()).unwrap();
    assert_eq!(cam, cfg.camera.model);
    // The leak injected at 5 s trips the batteries' detector then and not before.
    for m in &by["housing"] {
        let Message::Housing(h) = m else { unreachable!() };
        assert_eq!(h.leak, h.housing == "batteries" && h.time >= 5.0, "{h:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn dir_bytes(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(
                    p.strip_prefix(dir).unwrap().display().to_string(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

#[test]
fn one_seed_gives_the_same_bytes_and_two_seeds_differ() {
    let mut cfg = ScenarioConfig::preset("test").unwrap();
    cfg.duration_s = 3.0;
    let (a, b, c) = (tmp("det-a"), tmp("det-b"), tmp("det-c"));
    run(&cfg, &a);
    run(&cfg, &b);
    cfg.seed = 2;
    run(&cfg, &c);
    let (fa, fb, fc) = (dir_bytes(&a), dir_bytes(&b), dir_bytes(&c));
    assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>());
    for (k, v) in &fa {
        assert!(v == &fb[k], "{k} differs between two runs of one seed");
    }
    assert_ne!(fa["log.mcap"], fc["log.mcap"]);
    assert_ne!(fa["images/000001.png"], fc["images/000001.png"]);
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn image_events_log_the_exposure_automatic_exposure_chose() {
    let mut cfg = ScenarioConfig::preset("test").unwrap();
    // Low enough (the camera ~0.25 m from the bottom) that the configured exposure clips the lit bottom.
    cfg.survey.altitude_m = 0.5;
    cfg.duration_s = 5.0;
    cfg.truth.orthophoto = false;
    cfg.camera.render.sensor.auto_exposure = true;
    let configured = cfg.camera.render.sensor.exposure_s;
    let target = cfg.camera.render.sensor.auto_exposure_target_dn;
    let dir = tmp("auto-exposure");
    run(&cfg, &dir);
    let (mut shortened, mut frames) = (0, 0);
    for m in DiveReader::open(&dir).unwrap().messages().unwrap() {
        let Message::Image(e) = m.unwrap() else { continue };
        frames += 1;
        assert!(e.exposure_s > 0.0 && e.exposure_s <= configured, "{e:?}");
        let img = image::open(dir.join(&e.file)).unwrap().to_luma8();
        let mut v = img.as_raw().clone();
        v.sort_unstable();
        let p99 = v[(v.len() - 1) * 99 / 100] as f64;
        if e.exposure_s < configured * 0.999 {
            shortened += 1;
            // A shortened frame holds its highlights at the target (metered before noise).
            assert!(
                (p99 - target).abs() < 12.0,
                "{}: p99 {p99} DN at {} s",
                e.file,
                e.exposure_s
            );
        } else {
            assert!(
                p99 < target + 12.0,
                "{}: p99 {p99} DN at the full exposure",
                e.file
            );
        }
    }
    assert!(
        frames >= 8 && shortened * 2 >= frames,
        "{shortened} of {frames} frames shortened"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
