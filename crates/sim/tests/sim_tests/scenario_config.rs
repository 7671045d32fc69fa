//! Bad scenario input gets a clear error naming the file and the field.

use inspecsub_sim as sim;
use sim::{ConfigError, ScenarioConfig};

fn write(name: &str, text: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("inspecsub-simcfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn every_preset_parses_and_validates() {
    for (name, _) in sim::PRESETS {
        let cfg = ScenarioConfig::preset(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(&cfg.name, name);
    }
    let m = ScenarioConfig::preset("mequinenza").unwrap();
    assert!((m.origin.latitude_deg - 41.37).abs() < 0.01 && (m.origin.longitude_deg - 0.30).abs() < 0.01);
    assert!((20.0..=30.0).contains(&m.world.base_depth_m));
    assert!(m.survey.length_m * m.survey.width_m >= 18.0 && (0.5..=0.9).contains(&m.survey.altitude_m));
    assert!(matches!(
        ScenarioConfig::preset("atlantis"),
        Err(ConfigError::UnknownPreset(_))
    ));
}

#[test]
fn an_unknown_key_names_the_file_and_the_key() {
    let p = write(
        "unknown.toml",
        "duration_s = 10.0\n[sensors.dvl]\nrate_hz = 2.0\nbeam_count = 4\n",
    );
    let e = ScenarioConfig::load(&p).unwrap_err().to_string();
    assert!(e.contains("unknown.toml") && e.contains("beam_count"), "{e}");
}

#[test]
fn a_negative_rate_names_the_field() {
    let p = write("negative.toml", "[sensors.depth]\nrate_hz = -10.0\n");
    let e = ScenarioConfig::load(&p).unwrap_err();
    assert!(
        matches!(&e, ConfigError::Invalid { field, .. } if field == "sensors.depth.rate_hz"),
        "{e}"
    );
    assert!(e.to_string().contains("negative.toml"), "{e}");
    let p = write(
        "fault.toml",
        "[[faults]]\nkind = \"silent\"\ntime_s = 3.0\nchannel = \"sonar\"\nduration_s = 1.0\n",
    );
    let e = ScenarioConfig::load(&p).unwrap_err().to_string();
    assert!(e.contains("faults[0].channel") && e.contains("sonar"), "{e}");
}

#[test]
fn an_unreadable_texture_names_the_file_and_the_field() {
    let p = write(
        "ortho.toml",
        "[orthophoto]\nalbedo_path = \"no-such-texture.png\"\nmetres_per_pixel = 0.001\nnorth_m = 0.0\neast_m = 0.0\n",
    );
    let cfg = ScenarioConfig::load(&p).unwrap();
    let out = std::env::temp_dir().join(format!("inspecsub-simcfg-out-{}", std::process::id()));
    let e = sim::run_scenario(&cfg, &out, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no-such-texture.png") && e.contains("orthophoto.albedo_path"),
        "{e}"
    );
}
