//! Messages for the dive-log tests: one of every type, with values that are hard to round-trip.
#![allow(dead_code)]

use types::*;

pub fn info() -> DiveInfo {
    DiveInfo {
        origin: Geodetic {
            latitude_deg: 41.354_321_987_654_3,
            longitude_deg: 0.141_592_653_589_793,
            height_m: 95.25,
        },
        start_unix_s: 1_338_465_600.123_456_7,
        description: "Mequinenza reservoir, \"zebra mussel\" survey, line 3".into(),
        simulated: true,
    }
}

/// Awkward f64 values: shortest-repr edge cases, subnormals, extremes, negative zero.
pub const AWKWARD: [f64; 8] = [
    0.1 + 0.2,
    -0.0,
    5e-324,
    1.797_693_134_862_315_7e308,
    std::f64::consts::PI,
    -2.225_073_858_507_201e-308,
    123_456_789.123_456_78,
    1.0 / 3.0,
];

fn a(i: usize) -> f64 {
    AWKWARD[i % AWKWARD.len()]
}

fn cov(i: usize) -> Cov3 {
    std::array::from_fn(|r| std::array::from_fn(|c| a(i + 3 * r + c)))
}

/// Message `k` of every type at time `t` (one per channel, in `Message::CHANNELS` order).
pub fn every_type(t: f64, k: usize) -> Vec<Message> {
    let all = vec![
        Message::Dvl(DvlVelocity {
            time: t,
            u: a(k),
            v: a(k + 1),
            w: a(k + 2),
            covariance: cov(k),
            bottom_lock: k.is_multiple_of(2),
            // One beam without bottom in turn, so the empty cell is exercised.
            beam_range_m: std::array::from_fn(|b| (b != k % 3).then(|| a(k + 7 + b).abs())),
        }),
        Message::Depth(Depth {
            time: t,
            depth_m: a(k + 3),
            variance_m2: a(k + 4),
        }),
        Message::Heading(Heading {
            time: t,
            yaw_rad: a(k + 5),
            variance_rad2: a(k + 6),
        }),
        Message::Altitude(Altitude {
            time: t,
            altitude_m: a(k + 7),
            variance_m2: a(k),
        }),
        Message::Usbl(UsblRaw {
            time: t,
            ping_time: t - 0.037,
            slant_range_m: a(k + 1),
            bearing_rad: a(k + 2),
            elevation_rad: a(k + 3),
        }),
        Message::SurfaceAttitude(SurfaceAttitude {
            time: t,
            roll_rad: a(k + 4),
            pitch_rad: a(k + 5),
            yaw_rad: a(k + 6),
        }),
        Message::Gps(GpsFix {
            time: t,
            latitude_deg: 41.0 + a(k) * 1e-9,
            longitude_deg: a(k + 7),
            height_m: a(k + 1),
            covariance: cov(k + 2),
        }),
        Message::VehicleFix(VehicleFix {
            time: t,
            x: a(k + 3),
            y: a(k + 4),
            z: a(k + 5),
            covariance: cov(k + 6),
        }),
        Message::Image(ImageEvent {
            time: t,
            file: format!("images/{k:06}.png"),
            exposure_s: a(k + 7),
            camera: "down".into(),
        }),
        Message::Thrusters(ThrusterSetpoints {
            time: t,
            setpoints: std::array::from_fn(|i| a(k + i)),
        }),
        Message::Housing(HousingStatus {
            time: t,
            housing: "electronics, \"main\"".into(),
            leak: k.is_multiple_of(3),
            temperature_c: a(k + 2),
            pressure_pa: a(k + 3),
        }),
        Message::TruthPose(truth(t, k)),
        Message::TruthBoat(truth(t, k + 5)),
        Message::Mission(MissionStatus {
            time: t,
            mode: "semi-autonomous".into(),
            state: format!("line {k}"),
            active: vec!["KeepDepth".into(), "Teleoperation".into()],
            events: if k.is_multiple_of(4) {
                vec!["altitude_low".into()]
            } else {
                vec![]
            },
            safety_level: (k % 3) as u8,
            abort_reason: k.is_multiple_of(5).then(|| "leak, \"electronics\"".to_string()),
        }),
        Message::Control(ControlStatus {
            time: t,
            velocity_setpoint: std::array::from_fn(|i| a(k + i)),
            velocity_estimate: std::array::from_fn(|i| a(k + i + 1)),
            force_demand_n: std::array::from_fn(|i| a(k + i + 2)),
            force_achieved_n: std::array::from_fn(|i| a(k + i + 3)),
            estimate: std::array::from_fn(|i| a(k + i + 4)),
            altitude_m: k.is_multiple_of(2).then(|| a(k + 5)),
        }),
    ];
    assert_eq!(
        all.len(),
        Message::CHANNELS.len(),
        "a message type is missing from tests/common"
    );
    all
}

fn truth(t: f64, k: usize) -> TruthPose {
    TruthPose {
        time: t,
        x: a(k),
        y: a(k + 1),
        z: a(k + 2),
        roll: a(k + 3),
        pitch: a(k + 4),
        yaw: a(k + 5),
        u: a(k + 6),
        v: a(k + 7),
        w: a(k + 8),
        r: a(k + 9),
    }
}

pub fn depth(t: f64, d: f64) -> Message {
    Message::Depth(Depth {
        time: t,
        depth_m: d,
        variance_m2: 0.0004,
    })
}

pub fn heading(t: f64, yaw: f64) -> Message {
    Message::Heading(Heading {
        time: t,
        yaw_rad: yaw,
        variance_rad2: 1e-6,
    })
}

/// Bitwise equality of two messages: the JSON of an f64 is its shortest round-trip text, unique
/// to its bits (so -0.0 and 0.0 differ), and every field is in the JSON.
pub fn same_bits(x: &Message, y: &Message) -> bool {
    x.channel() == y.channel() && x.to_json().unwrap() == y.to_json().unwrap()
}
