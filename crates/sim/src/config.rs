//! The scenario: one TOML file (or a shipped preset) that says everything a simulated dive depends on.
//!
//! Every section has defaults (those of the Mequinenza dive, paper §6), so a file sets only what differs;
//! unknown keys are refused, and every value is checked before anything runs, with the file and the dotted
//! field named in the error.

use crate::boat::BoatConfig;
use crate::camera::RenderConfig;
use crate::sensors::{
    CompassConfig, DepthConfig, DvlConfig, EchosounderConfig, FaultConfig, HousingConfig, SILENCEABLE,
};
use crate::surface::{GpsConfig, MruConfig, UsblConfig};
use crate::survey::SurveyConfig;
use crate::vehicle::VehicleConfig;
use crate::world::{OrthophotoSpec, SeabedConfig};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use types::{CameraModel, Geodetic};

/// Geodetic anchor of {W}.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OriginConfig {
    /// Latitude, degrees north.
    pub latitude_deg: f64,
    /// Longitude, degrees east.
    pub longitude_deg: f64,
    /// Ellipsoidal height of the water surface, m.
    pub height_m: f64,
}

impl Default for OriginConfig {
    fn default() -> Self {
        // Mequinenza reservoir ("mar de Aragón"), the paper's §6 site; the surface at ~121 m above sea level
        // plus a ~50 m geoid undulation.
        Self {
            latitude_deg: 41.37,
            longitude_deg: 0.30,
            height_m: 171.0,
        }
    }
}

impl From<OriginConfig> for Geodetic {
    fn from(o: OriginConfig) -> Self {
        Geodetic {
            latitude_deg: o.latitude_deg,
            longitude_deg: o.longitude_deg,
            height_m: o.height_m,
        }
    }
}

/// The water.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WaterConfig {
    /// True mean sound speed, m/s (fresh water at ~12 °C: 1482 m/s).
    pub sound_speed_m_s: f64,
    /// Current in {W} (north, east, down), m/s; felt by the dynamic vehicle.
    pub current_ned_m_s: [f64; 3],
}

impl Default for WaterConfig {
    fn default() -> Self {
        Self {
            sound_speed_m_s: 1482.0,
            current_ned_m_s: [0.02, 0.01, 0.0],
        }
    }
}

/// All the sensors.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorsConfig {
    /// DVL.
    pub dvl: DvlConfig,
    /// Pressure depth.
    pub depth: DepthConfig,
    /// FOG compass.
    pub compass: CompassConfig,
    /// Echosounder.
    pub echosounder: EchosounderConfig,
    /// Housing sensors.
    pub housing: HousingConfig,
    /// DGPS of the surface unit.
    pub gps: GpsConfig,
    /// MRU of the surface unit.
    pub mru: MruConfig,
    /// USBL of the surface unit.
    pub usbl: UsblConfig,
}

/// The downward camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Take pictures at all.
    pub enabled: bool,
    /// Frame rate, Hz. Default 2 (issue 3).
    pub rate_hz: f64,
    /// Intrinsics and mounting, written to `DIVE/camera.toml`.
    pub model: CameraModel,
    /// Lights, water and sensor of the renderer.
    pub render: RenderConfig,
    /// Images rendered in parallel per batch (memory: one image each). 0: four per thread.
    pub batch: usize,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            rate_hz: 2.0,
            model: CameraModel::ictineu_downward(),
            render: RenderConfig::default(),
            batch: 0,
        }
    }
}

/// The truth files written beside the dive.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TruthConfig {
    /// Pixel size of the truth orthophoto, m. Default 0.001.
    pub orthophoto_m_per_px: f64,
    /// Margin around the survey rectangle (and its turns) covered by the orthophoto, m. Default 0.5, about
    /// half a camera footprint.
    pub margin_m: f64,
    /// Write the UTM GeoTIFF orthophoto at all (it is the slowest truth file); the {W} preview and the
    /// targets are always written.
    pub orthophoto: bool,
}

impl Default for TruthConfig {
    fn default() -> Self {
        Self {
            orthophoto_m_per_px: 0.001,
            margin_m: 0.5,
            orthophoto: true,
        }
    }
}

/// A complete simulated dive.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScenarioConfig {
    /// Short name (the preset's).
    pub name: String,
    /// Free text for the dive's description.
    pub description: String,
    /// Seed of every random stream.
    pub seed: u64,
    /// Length of the dive, s.
    pub duration_s: f64,
    /// Simulation tick, s.
    pub tick_s: f64,
    /// UTC of dive-clock zero, Unix seconds.
    pub start_unix_s: f64,
    /// Origin of {W}.
    pub origin: OriginConfig,
    /// The water.
    pub water: WaterConfig,
    /// The procedural bottom.
    pub world: SeabedConfig,
    /// A user's orthophoto (+ height map) instead of the procedural bottom.
    pub orthophoto: Option<OrthophotoSpec>,
    /// The boat and its sea.
    pub boat: BoatConfig,
    /// The vehicle's dynamics (used when the control stack flies it; the survey flyer is kinematic).
    pub vehicle: VehicleConfig,
    /// The sensors.
    pub sensors: SensorsConfig,
    /// The survey the vehicle flies.
    pub survey: SurveyConfig,
    /// The camera.
    pub camera: CameraConfig,
    /// Faults injected at chosen times.
    pub faults: Vec<FaultConfig>,
    /// Truth files.
    pub truth: TruthConfig,
}

impl Default for ScenarioConfig {
    fn default() -> Self {
        Self {
            name: "custom".into(),
            description: String::new(),
            seed: 1,
            duration_s: 600.0,
            tick_s: 0.01,
            // 2011-07-14 10:00:00 UTC.
            start_unix_s: 1_310_637_600.0,
            origin: OriginConfig::default(),
            water: WaterConfig::default(),
            world: SeabedConfig::default(),
            orthophoto: None,
            boat: BoatConfig::default(),
            vehicle: VehicleConfig::default(),
            sensors: SensorsConfig::default(),
            survey: SurveyConfig::default(),
            camera: CameraConfig::default(),
            faults: Vec::new(),
            truth: TruthConfig::default(),
        }
    }
}

/// Why a scenario could not be loaded or is invalid.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not valid TOML for a scenario (unknown key, wrong type, syntax).
    #[error("{source_name}: {message}")]
    Parse {
        /// File name or `preset NAME`.
        source_name: String,
        /// The parser's message, with line, column and key.
        message: String,
    },
    /// A value is out of range.
    #[error("{source_name}: field `{field}`: {reason}")]
    Invalid {
        /// File name or `preset NAME`.
        source_name: String,
        /// Dotted field path.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// No preset of that name.
    #[error("unknown preset `{0}` (known: {known})", known = PRESETS.iter().map(|p| p.0).collect::<Vec<_>>().join(", "))]
    UnknownPreset(String),
}

/// The shipped presets: name and TOML text.
pub const PRESETS: &[(&str, &str)] = &[
    ("mequinenza", include_str!("../presets/mequinenza.toml")),
    ("clear", include_str!("../presets/clear.toml")),
    ("test", include_str!("../presets/test.toml")),
];

impl ScenarioConfig {
    /// A shipped preset, validated.
    pub fn preset(name: &str) -> Result<Self, ConfigError> {
        let text = PRESETS
            .iter()
            .find(|p| p.0 == name)
            .ok_or_else(|| ConfigError::UnknownPreset(name.to_string()))?
            .1;
        Self::from_toml_str(text, &format!("preset `{name}`"))
    }

    /// Reads and validates a scenario file. Relative paths inside it (an orthophoto) are taken relative to
    /// the file's folder.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let mut cfg = Self::from_toml_str(&text, &path.display().to_string())?;
        if let (Some(spec), Some(dir)) = (cfg.orthophoto.as_mut(), path.parent()) {
            for p in std::iter::once(&mut spec.albedo_path).chain(spec.height_path.as_mut()) {
                if p.is_relative() {
                    *p = dir.join(&*p);
                }
            }
        }
        Ok(cfg)
    }

    /// Parses and validates a scenario from TOML text; `source_name` names it in errors.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Self, ConfigError> {
        let cfg: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            source_name: source_name.to_string(),
            message: e.to_string(),
        })?;
        cfg.validate(source_name)?;
        Ok(cfg)
    }

    /// The scenario as TOML (what `simulate` stores beside the dive).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Checks every value, naming the first bad field.
    pub fn validate(&self, source_name: &str) -> Result<(), ConfigError> {
        let err = |field: &str, reason: &str| ConfigError::Invalid {
            source_name: source_name.to_string(),
            field: field.to_string(),
            reason: reason.to_string(),
        };
        let positive = |field: &str, v: f64| {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(err(field, "must be a positive number"))
            }
        };
        let non_negative = |field: &str, v: f64| {
            if v >= 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(err(field, "must be a non-negative number"))
            }
        };
        let probability = |field: &str, v: f64| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(err(field, "must be a probability in [0, 1]"))
            }
        };
        positive("duration_s", self.duration_s)?;
        positive("tick_s", self.tick_s)?;
        if self.tick_s > 0.1 {
            return Err(err("tick_s", "must be at most 0.1 s"));
        }
        if !self.start_unix_s.is_finite() {
            return Err(err("start_unix_s", "must be finite"));
        }
        if !(-84.0..=84.0).contains(&self.origin.latitude_deg)
            || !(-180.0..=180.0).contains(&self.origin.longitude_deg)
            || !self.origin.height_m.is_finite()
        {
            return Err(err(
                "origin",
                "latitude must be within ±84° (UTM), longitude within ±180°, height finite",
            ));
        }
        positive("water.sound_speed_m_s", self.water.sound_speed_m_s)?;
        if self.water.current_ned_m_s.iter().any(|c| !c.is_finite()) {
            return Err(err("water.current_ned_m_s", "must be finite"));
        }
        if self.orthophoto.is_none() {
            self.world.validate().map_err(|e| err("world", &e.to_string()))?;
        }
        // Boat.
        let b = &self.boat;
        non_negative("boat.watch_circle_m", b.watch_circle_m)?;
        positive("boat.drift_period_s", b.drift_period_s)?;
        for (f, v) in [
            ("boat.sea.roll_deg", b.sea.roll_deg),
            ("boat.sea.pitch_deg", b.sea.pitch_deg),
            ("boat.sea.yaw_deg", b.sea.yaw_deg),
            ("boat.sea.heave_m", b.sea.heave_m),
            ("boat.wind_wander_deg", b.wind_wander_deg),
        ] {
            non_negative(f, v)?;
        }
        positive("boat.sea.peak_period_s", b.sea.peak_period_s)?;
        if b.sea.components == 0 {
            return Err(err("boat.sea.components", "must be at least 1"));
        }
        self.vehicle
            .validate()
            .map_err(|(f, r)| err(&format!("vehicle.{f}"), &r))?;
        self.survey
            .validate()
            .map_err(|(f, r)| err(&format!("survey.{f}"), &r))?;
        // Sensors.
        let s = &self.sensors;
        for (f, v) in [
            ("sensors.dvl.rate_hz", s.dvl.rate_hz),
            ("sensors.depth.rate_hz", s.depth.rate_hz),
            ("sensors.compass.rate_hz", s.compass.rate_hz),
            ("sensors.echosounder.rate_hz", s.echosounder.rate_hz),
            ("sensors.housing.rate_hz", s.housing.rate_hz),
            ("sensors.gps.rate_hz", s.gps.rate_hz),
            ("sensors.mru.rate_hz", s.mru.rate_hz),
            ("sensors.usbl.ping_interval_s", s.usbl.ping_interval_s),
            ("sensors.dvl.max_range_m", s.dvl.max_range_m),
            ("sensors.echosounder.max_range_m", s.echosounder.max_range_m),
            ("sensors.echosounder.beam_width_deg", s.echosounder.beam_width_deg),
            ("sensors.usbl.max_range_m", s.usbl.max_range_m),
            (
                "sensors.usbl.nominal_sound_speed_m_s",
                s.usbl.nominal_sound_speed_m_s,
            ),
            ("sensors.dvl.no_lock_variance", s.dvl.no_lock_variance),
            (
                "sensors.housing.warmup_time_constant_s",
                s.housing.warmup_time_constant_s,
            ),
        ] {
            positive(f, v)?;
        }
        if !(s.dvl.beam_angle_deg > 0.0 && s.dvl.beam_angle_deg < 60.0) {
            return Err(err(
                "sensors.dvl.beam_angle_deg",
                "must be within (0, 60) degrees",
            ));
        }
        for (f, v) in [
            ("sensors.dvl.beam_sigma_m_s", s.dvl.beam_sigma_m_s),
            ("sensors.dvl.beam_sigma_fraction", s.dvl.beam_sigma_fraction),
            ("sensors.dvl.min_range_m", s.dvl.min_range_m),
            ("sensors.depth.sigma_m", s.depth.sigma_m),
            ("sensors.compass.sigma_deg", s.compass.sigma_deg),
            (
                "sensors.compass.random_walk_deg_per_sqrt_h",
                s.compass.random_walk_deg_per_sqrt_h,
            ),
            ("sensors.echosounder.sigma_m", s.echosounder.sigma_m),
            ("sensors.echosounder.sigma_fraction", s.echosounder.sigma_fraction),
            ("sensors.echosounder.min_range_m", s.echosounder.min_range_m),
            (
                "sensors.housing.temperature_sigma_c",
                s.housing.temperature_sigma_c,
            ),
            ("sensors.housing.pressure_sigma_pa", s.housing.pressure_sigma_pa),
            ("sensors.gps.sigma_horizontal_m", s.gps.sigma_horizontal_m),
            ("sensors.gps.sigma_vertical_m", s.gps.sigma_vertical_m),
            ("sensors.gps.correlation_time_s", s.gps.correlation_time_s),
            ("sensors.mru.sigma_deg[0]", s.mru.sigma_deg[0]),
            ("sensors.mru.sigma_deg[1]", s.mru.sigma_deg[1]),
            ("sensors.mru.sigma_deg[2]", s.mru.sigma_deg[2]),
            ("sensors.usbl.ping_jitter_s", s.usbl.ping_jitter_s),
            ("sensors.usbl.turnaround_s", s.usbl.turnaround_s),
            ("sensors.usbl.range_sigma_m", s.usbl.range_sigma_m),
            ("sensors.usbl.range_sigma_per_m", s.usbl.range_sigma_per_m),
            ("sensors.usbl.angle_sigma_deg", s.usbl.angle_sigma_deg),
            (
                "sensors.usbl.angle_sigma_per_100m_deg",
                s.usbl.angle_sigma_per_100m_deg,
            ),
        ] {
            non_negative(f, v)?;
        }
        if s.usbl.ping_jitter_s >= s.usbl.ping_interval_s {
            return Err(err(
                "sensors.usbl.ping_jitter_s",
                "must be smaller than ping_interval_s",
            ));
        }
        if s.usbl.lever_arm_m.iter().any(|v| !v.is_finite()) {
            return Err(err("sensors.usbl.lever_arm_m", "must be finite"));
        }
        if !s.depth.bias_m.is_finite() || !s.compass.drift_deg_per_h.is_finite() {
            return Err(err("sensors.depth.bias_m", "biases and drifts must be finite"));
        }
        probability("sensors.usbl.dropout_probability", s.usbl.dropout_probability)?;
        probability("sensors.usbl.outlier_probability", s.usbl.outlier_probability)?;
        if s.housing.housings.is_empty() {
            return Err(err("sensors.housing.housings", "must name at least one housing"));
        }
        // Camera.
        positive("camera.rate_hz", self.camera.rate_hz)?;
        let m = &self.camera.model;
        if m.width == 0 || m.height == 0 || !crate::positive(m.fx) || !crate::positive(m.fy) {
            return Err(err("camera.model", "width, height, fx and fy must be positive"));
        }
        self.camera
            .render
            .validate()
            .map_err(|e| err("camera.render", &e.to_string()))?;
        positive("truth.orthophoto_m_per_px", self.truth.orthophoto_m_per_px)?;
        non_negative("truth.margin_m", self.truth.margin_m)?;
        // Faults.
        for (i, f) in self.faults.iter().enumerate() {
            non_negative(&format!("faults[{i}].time_s"), f.time_s())?;
            match f {
                FaultConfig::Leak {
                    housing,
                    pressure_rise_pa_per_s,
                    ..
                } => {
                    self.known_housing(housing, source_name, &format!("faults[{i}].housing"))?;
                    non_negative(
                        &format!("faults[{i}].pressure_rise_pa_per_s"),
                        *pressure_rise_pa_per_s,
                    )?;
                }
                FaultConfig::Overheat {
                    housing,
                    rate_c_per_s,
                    ..
                } => {
                    self.known_housing(housing, source_name, &format!("faults[{i}].housing"))?;
                    if !rate_c_per_s.is_finite() {
                        return Err(err(&format!("faults[{i}].rate_c_per_s"), "must be finite"));
                    }
                }
                FaultConfig::Silent {
                    channel, duration_s, ..
                } => {
                    if !SILENCEABLE.contains(&channel.as_str()) {
                        return Err(err(
                            &format!("faults[{i}].channel"),
                            &format!("unknown channel `{channel}` (one of {})", SILENCEABLE.join(", ")),
                        ));
                    }
                    positive(&format!("faults[{i}].duration_s"), *duration_s)?;
                }
            }
        }
        Ok(())
    }

    /// `name` is one of the housings the sensors model; otherwise the error names `field` of `source_name`.
    fn known_housing(&self, name: &str, source_name: &str, field: &str) -> Result<(), ConfigError> {
        if self.sensors.housing.housings.iter().any(|h| h == name) {
            Ok(())
        } else {
            Err(ConfigError::Invalid {
                source_name: source_name.to_string(),
                field: field.to_string(),
                reason: format!(
                    "unknown housing `{name}` (one of {})",
                    self.sensors.housing.housings.join(", ")
                ),
            })
        }
    }
}
