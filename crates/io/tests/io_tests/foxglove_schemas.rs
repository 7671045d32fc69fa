//! Foxglove's well-known channels of `log.mcap` and `nav.mcap`, checked with Foxglove's own published
//! schema definitions (the `foxglove-schemas-protobuf` package), not with our copy of them.
//!
//! A Python script reads both files with Foxglove's `mcap` reader; for every `foxglove.*` channel it
//! checks the channel's JSON Schema field by field against Foxglove's protobuf descriptor (same fields,
//! compatible types, enum values that exist), and converts every message to Foxglove's protobuf
//! message with `json_format.ParseDict`, which refuses an unknown field or a value of the wrong type.
//! The decoded messages come back here and are checked against what the dive says: positions against
//! the local frame, covariances in ENU, the image rate, the JPEG against its PNG, the frame tree, the
//! mission's lines.
//!
//! Needs python3 with `mcap` and `foxglove-schemas-protobuf` (`.ci/run` installs both); skipped with a
//! message when they are missing, except under CI. `PYTHON` names another interpreter (a venv).

use crate::common;

use common::info;
use inspecsub_io::log::foxglove::{NavPoint, NavTrack, write_nav_log};
use inspecsub_io::log::{DiveWriter, FoxgloveConfig, WriteConfig};
use serde_json::Value;
use std::path::Path;
use std::process::Command;
use types::*;

const SCRIPT: &str = r#"
import base64, json, sys
from mcap.reader import make_reader
from google.protobuf import json_format, timestamp_pb2
from google.protobuf.descriptor import FieldDescriptor as F
import foxglove_schemas_protobuf as fsp
import importlib

def message_class(schema_name):
    short = schema_name.split(".", 1)[1]
    module = importlib.import_module("foxglove_schemas_protobuf.%s_pb2" % short)
    return getattr(module, short)

NUMBER = {F.TYPE_DOUBLE, F.TYPE_FLOAT}
INTEGER = {F.TYPE_INT32, F.TYPE_INT64, F.TYPE_UINT32, F.TYPE_UINT64, F.TYPE_FIXED32, F.TYPE_FIXED64,
           F.TYPE_SFIXED32, F.TYPE_SFIXED64, F.TYPE_SINT32, F.TYPE_SINT64}

def check_schema(schema, descriptor, where):
    """Our JSON Schema object against Foxglove's descriptor: same fields, compatible types."""
    props = schema["properties"]
    fields = {f.name: f for f in descriptor.fields}
    assert set(props) == set(fields), "%s: schema fields %s, Foxglove's %s" % (where, sorted(props), sorted(fields))
    for name, f in fields.items():
        p, at = props[name], "%s.%s" % (where, name)
        if f.is_repeated:
            assert p.get("type") == "array", at + ": not an array"
            p = p["items"]
        if f.type == F.TYPE_MESSAGE:
            if f.message_type.full_name == "google.protobuf.Timestamp":
                assert p.get("title") == "time" and set(p["properties"]) == {"sec", "nsec"}, at + ": not a {sec, nsec} time"
            else:
                assert p.get("type") == "object", at + ": not an object"
                check_schema(p, f.message_type, at)
        elif f.type == F.TYPE_ENUM:
            values = {v.number for v in f.enum_type.values}
            consts = {o["const"] for o in p["oneOf"]}
            assert consts <= values, "%s: enum values %s not in %s" % (at, consts, values)
        elif f.type == F.TYPE_BYTES:
            assert p.get("type") == "string" and p.get("contentEncoding") == "base64", at + ": bytes not base64"
        elif f.type == F.TYPE_STRING:
            assert p.get("type") == "string", at
        elif f.type in NUMBER:
            assert p.get("type") == "number", at
        elif f.type in INTEGER:
            assert p.get("type") == "integer", at
        else:
            raise AssertionError("%s: unexpected Foxglove field type %d" % (at, f.type))

def to_proto_json(body, descriptor, where):
    """Foxglove's JSON form to protobuf's: {sec, nsec} timestamps become RFC 3339 strings."""
    out = {}
    fields = {f.name: f for f in descriptor.fields}
    for key, value in body.items():
        assert key in fields, "%s: field %r is not in %s" % (where, key, descriptor.full_name)
        f = fields[key]
        if f.type == F.TYPE_MESSAGE and f.message_type.full_name == "google.protobuf.Timestamp":
            assert set(value) == {"sec", "nsec"}, "%s.%s: %r" % (where, key, value)
            assert all(isinstance(value[k], int) for k in value) and 0 <= value["nsec"] < 10**9 and value["sec"] >= 0
            ts = timestamp_pb2.Timestamp(seconds=value["sec"], nanos=value["nsec"])
            out[key] = ts.ToJsonString()
        elif f.type == F.TYPE_MESSAGE:
            if f.is_repeated:
                out[key] = [to_proto_json(v, f.message_type, where + "." + key) for v in value]
            else:
                out[key] = to_proto_json(value, f.message_type, where + "." + key)
        else:
            out[key] = value
    return out

result = {}
for path in sys.argv[1:]:
    topics = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if not schema.name.startswith("foxglove."):
                continue
            cls = message_class(schema.name)
            t = topics.setdefault(channel.topic, {"schema": schema.name, "messages": []})
            if len(t["messages"]) == 0:
                assert schema.encoding == "jsonschema", schema.encoding
                assert channel.message_encoding == "json", channel.message_encoding
                check_schema(json.loads(schema.data), cls.DESCRIPTOR, schema.name)
            body = json.loads(message.data)
            proto = json_format.ParseDict(to_proto_json(body, cls.DESCRIPTOR, channel.topic), cls())
            decoded = json_format.MessageToDict(proto, preserving_proto_field_name=True, use_integers_for_enums=True)
            decoded["log_time"] = message.log_time
            t["messages"].append(decoded)
    result[path] = topics
print(json.dumps(result))
"#;

fn python() -> String {
    std::env::var("PYTHON").unwrap_or_else(|_| "python3".into())
}

fn python_has_foxglove() -> bool {
    Command::new(python())
        .args(["-c", "import mcap, foxglove_schemas_protobuf, google.protobuf"])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// The decoded Foxglove messages of each file, by topic.
fn decode_with_foxglove(files: &[&Path]) -> Value {
    let out = Command::new(python())
        .arg("-c")
        .arg(SCRIPT)
        .args(files)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "Foxglove's schemas refused a message:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

const W: u32 = 64;
const H: u32 = 48;

/// A picture with structure at several scales, so that a wrong or flipped frame shows.
fn picture(k: u32) -> image::GrayImage {
    image::GrayImage::from_fn(W, H, |x, y| {
        let checker = if ((x / 8) + (y / 8) + k).is_multiple_of(2) {
            60
        } else {
            0
        };
        image::Luma([(x * 2 + y + checker) as u8])
    })
}

fn cov(n: f64, e: f64, d: f64, ne: f64) -> Cov3 {
    [[n, ne, 0.0], [ne, e, 0.0], [0.0, 0.0, d]]
}

fn ts_ns(v: &Value) -> u64 {
    // MessageToDict writes the timestamp back as RFC 3339; the log time is beside it.
    v["log_time"].as_u64().unwrap()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Rotates `v` by the quaternion of a decoded `foxglove.Quaternion`.
fn rotate(q: &Value, v: [f64; 3]) -> [f64; 3] {
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        q["w"].as_f64().unwrap_or(0.0),
        q["x"].as_f64().unwrap_or(0.0),
        q["y"].as_f64().unwrap_or(0.0),
        q["z"].as_f64().unwrap_or(0.0),
    ));
    (q * nalgebra::Vector3::from(v)).into()
}

/// A decoded `foxglove.Vector3` (protobuf leaves zero fields out).
fn vec3(v: &Value) -> [f64; 3] {
    ["x", "y", "z"].map(|k| v[k].as_f64().unwrap_or(0.0))
}

fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}

#[test]
fn every_foxglove_channel_decodes_with_foxglove_s_schemas_and_says_what_the_dive_says() {
    if !python_has_foxglove() {
        let ci = std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "0" && v != "false");
        assert!(
            !ci,
            "CI is set but {} cannot import mcap and foxglove_schemas_protobuf \
             (pip install mcap==1.6.0 foxglove-schemas-protobuf)",
            python()
        );
        eprintln!(
            "SKIPPED every_foxglove_channel_decodes_with_foxglove_s_schemas: {} cannot import mcap and \
             foxglove_schemas_protobuf (pip install foxglove-schemas-protobuf; PYTHON=… names a venv)",
            python()
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let dive = dir.path();
    let info = info();
    let frame = geo::LocalFrame::new(info.origin);
    let camera = CameraModel {
        width: W,
        height: H,
        cx: 31.5,
        cy: 23.25,
        k1: -0.1,
        k2: 0.02,
        p1: 0.001,
        p2: -0.002,
        k3: 0.003,
        offset_m: [0.25, -0.05, 0.3],
        ..CameraModel::default()
    };
    inspecsub_io::DiveFolder::new(dive).write_camera(&camera).unwrap();
    std::fs::create_dir_all(dive.join("images")).unwrap();
    let mut w = DiveWriter::create_with(dive, &info, &WriteConfig::default()).unwrap();

    // 5 s of a dive: a picture every 0.25 s (the one at 2.0 s never reached the disk), fixes, the
    // boat, truth, the controller's estimate, the mission and a leak.
    let mut fixes = Vec::new();
    let mut truths = Vec::new();
    for k in 0..20u32 {
        let t = k as f64 * 0.25;
        let file = format!("images/{k:06}.png");
        if k != 8 {
            picture(k).save(dive.join(&file)).unwrap();
        }
        w.write(&Message::Image(ImageEvent {
            time: t,
            file,
            exposure_s: 0.004,
            camera: "down".into(),
        }))
        .unwrap();
        let truth = TruthPose::of_state(
            t,
            [12.0 + t, -30.0 + 0.5 * t, 8.0, 0.05, -0.02, 0.3 + 0.1 * t],
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.1],
        );
        w.write(&Message::TruthPose(truth)).unwrap();
        truths.push(truth);
        w.write(&Message::Control(ControlStatus {
            time: t,
            velocity_setpoint: [0.3, 0.0, 0.0, 0.0],
            velocity_estimate: [0.3, 0.0, 0.0, 0.0],
            force_demand_n: [1.0, 0.0, 0.0, 0.0],
            force_achieved_n: [1.0, 0.0, 0.0, 0.0],
            estimate: [12.1 + t, -30.0 + 0.5 * t, 8.1, 0.3 + 0.1 * t],
            altitude_m: Some(1.5),
        }))
        .unwrap();
        if k % 4 == 0 {
            let fix = VehicleFix {
                time: t,
                x: 12.2 + t,
                y: -29.9 + 0.5 * t,
                z: 8.05,
                covariance: cov(4.0, 1.0, 0.25, 0.5),
            };
            w.write(&Message::VehicleFix(fix.clone())).unwrap();
            fixes.push(fix);
            w.write(&Message::Gps(GpsFix {
                time: t,
                latitude_deg: info.origin.latitude_deg + 1e-5 * t,
                longitude_deg: info.origin.longitude_deg - 2e-5 * t,
                height_m: info.origin.height_m + 1.5,
                covariance: cov(0.09, 0.04, 0.36, 0.0),
            }))
            .unwrap();
            w.write(&Message::SurfaceAttitude(SurfaceAttitude {
                time: t + 0.01,
                roll_rad: 0.02,
                pitch_rad: -0.01,
                yaw_rad: 1.2,
            }))
            .unwrap();
        }
        let (events, abort) = match k {
            3 => (vec!["start KeepDepth#2".to_string()], None),
            15 => (
                vec!["warning: battery low".to_string()],
                Some("battery low".to_string()),
            ),
            _ => (vec![], None),
        };
        w.write(&Message::Mission(MissionStatus {
            time: t,
            mode: "autonomous".into(),
            state: if k < 15 { "running" } else { "aborted" }.into(),
            active: if k < 3 { vec![] } else { vec!["KeepDepth#2".into()] },
            events,
            safety_level: if k < 15 { 0 } else { 2 },
            abort_reason: abort.or_else(|| (k > 15).then(|| "battery low".to_string())),
        }))
        .unwrap();
        w.write(&Message::Housing(HousingStatus {
            time: t,
            housing: "electronics".into(),
            leak: k >= 18,
            temperature_c: 21.0,
            pressure_pa: 101_000.0,
        }))
        .unwrap();
    }
    let summary = w.finish().unwrap();

    // nav.mcap: two tracks along the truth.
    let track = |dy: f64| -> Vec<NavPoint> {
        truths
            .iter()
            .map(|p| NavPoint {
                time: p.time,
                ned: [p.x, p.y + dy, p.z],
                yaw_rad: p.yaw,
                covariance: cov(0.04, 0.01, 0.0025, 0.005),
                velocity_ned: [p.u * p.yaw.cos(), p.u * p.yaw.sin(), 0.0],
            })
            .collect()
    };
    let (filtered, smoothed) = (track(0.1), track(0.0));
    let nav_path = dive.join("nav.mcap");
    let nav = write_nav_log(
        &nav_path,
        &info,
        &[
            NavTrack {
                name: "filtered",
                points: &filtered,
            },
            NavTrack {
                name: "smoothed",
                points: &smoothed,
            },
        ],
    )
    .unwrap();
    assert_eq!(nav.skipped, 0);

    let got = decode_with_foxglove(&[&summary.log, &nav_path]);
    let log = &got[summary.log.to_str().unwrap()];
    let topic = |file: &Value, t: &str| -> Vec<Value> {
        file[t]["messages"]
            .as_array()
            .unwrap_or_else(|| panic!("no topic {t} in {:?}", file.as_object().unwrap().keys()))
            .clone()
    };
    // Every Foxglove channel the writer counted came back through Foxglove's schemas.
    for (t, n) in &summary.foxglove_counts {
        assert_eq!(topic(log, t).len() as u64, *n, "{t}");
    }
    let schemas: Vec<&str> = log
        .as_object()
        .unwrap()
        .values()
        .map(|t| t["schema"].as_str().unwrap())
        .collect();
    for s in [
        "foxglove.LocationFix",
        "foxglove.CompressedImage",
        "foxglove.CameraCalibration",
        "foxglove.FrameTransform",
        "foxglove.PoseInFrame",
        "foxglove.Log",
    ] {
        assert!(schemas.contains(&s), "{s} missing from {schemas:?}");
    }

    // Vehicle fixes: WGS84 of the {W} position, the covariance's north variance in ENU's second slot.
    let vf = topic(log, "/foxglove/vehicle_fix");
    assert_eq!(vf.len(), fixes.len());
    for (m, fix) in vf.iter().zip(&fixes) {
        let g = frame.to_geodetic([fix.x, fix.y, fix.z]);
        assert!((f(&m["latitude"]) - g.latitude_deg).abs() < 1e-12);
        assert!((f(&m["longitude"]) - g.longitude_deg).abs() < 1e-12);
        assert!((f(&m["altitude"]) - g.height_m).abs() < 1e-6);
        let c: Vec<f64> = m["position_covariance"]
            .as_array()
            .unwrap()
            .iter()
            .map(f)
            .collect();
        let expect = [1.0, 0.5, 0.0, 0.5, 4.0, 0.0, 0.0, 0.0, 0.25];
        assert!(c.iter().zip(expect).all(|(a, b)| (a - b).abs() < 1e-4), "{c:?}");
        assert_eq!(m["position_covariance_type"], 3);
        assert_eq!(m["frame_id"], "vehicle");
        let t = (ts_ns(m) as i128 - (info.start_unix_s * 1e9).round() as i128) as f64 * 1e-9;
        assert!((t - fix.time).abs() < 1e-6);
    }
    let gps = topic(log, "/foxglove/gps");
    assert_eq!(gps.len(), 5);
    assert!((f(&gps[2]["latitude"]) - (info.origin.latitude_deg + 1e-5 * 2.0)).abs() < 1e-12);
    assert!((f(&gps[2]["position_covariance"][0]) - 0.04).abs() < 1e-15);

    // Camera frames: 1 Hz by default from pictures every 0.25 s, the missing one skipped.
    let start_ns = (info.start_unix_s * 1e9).round() as i128;
    let frames = topic(log, "/foxglove/camera/down");
    let times: Vec<f64> = frames
        .iter()
        .map(|m| ((ts_ns(m) as i128 - start_ns) as f64 * 1e-9 * 100.0).round() / 100.0)
        .collect();
    assert_eq!(times, [0.0, 1.0, 2.25, 3.25, 4.25]);
    assert_eq!(FoxgloveConfig::default().image_rate_hz, 1.0);
    for (m, t) in frames.iter().zip(&times) {
        assert_eq!(m["format"], "jpeg");
        assert_eq!(m["frame_id"], "camera_down");
        use base64::Engine;
        let jpeg = base64::engine::general_purpose::STANDARD
            .decode(m["data"].as_str().unwrap())
            .unwrap();
        let img = image::load_from_memory_with_format(&jpeg, image::ImageFormat::Jpeg)
            .unwrap()
            .to_luma8();
        let truth = picture((t / 0.25).round() as u32);
        assert_eq!(img.dimensions(), truth.dimensions());
        let mad = img
            .pixels()
            .zip(truth.pixels())
            .map(|(a, b)| (a[0] as f64 - b[0] as f64).abs())
            .sum::<f64>()
            / (W * H) as f64;
        assert!(
            mad < 4.0,
            "JPEG differs from its PNG by {mad} grey levels on average"
        );
    }

    // The calibration beside each frame: camera.toml's pinhole and distortion, at the picture's size.
    let cal = topic(log, "/foxglove/camera/down/calibration");
    assert_eq!(cal.len(), frames.len());
    let c = &cal[0];
    assert_eq!(
        (c["width"].as_u64(), c["height"].as_u64()),
        (Some(W as u64), Some(H as u64))
    );
    assert_eq!(c["frame_id"], "camera_down");
    assert_eq!(c["distortion_model"], "plumb_bob");
    let k: Vec<f64> = c["K"].as_array().unwrap().iter().map(f).collect();
    assert_eq!(
        (k[0], k[2], k[4], k[5], k[8]),
        (camera.fx, camera.cx, camera.fy, camera.cy, 1.0)
    );
    let d: Vec<f64> = c["D"].as_array().unwrap().iter().map(f).collect();
    assert_eq!(d, [camera.k1, camera.k2, camera.p1, camera.p2, camera.k3]);

    // The frame tree: map → world (NED under ENU), world → vehicle_truth / vehicle / boat,
    // vehicle → camera_down at camera.toml's offset.
    let tf = topic(log, "/foxglove/tf");
    let find = |parent: &str, child: &str| -> Vec<&Value> {
        tf.iter()
            .filter(|m| m["parent_frame_id"] == parent && m["child_frame_id"] == child)
            .collect()
    };
    let root = find("map", "world");
    assert!(root.len() >= 5, "map → world once per second: {}", root.len());
    assert!(close(
        rotate(&root[0]["rotation"], [0.0, 0.0, 1.0]),
        [0.0, 0.0, -1.0],
        1e-12
    ));
    let vt = find("world", "vehicle_truth");
    assert_eq!(vt.len(), truths.len());
    for (m, p) in vt.iter().zip(&truths) {
        assert!(close(vec3(&m["translation"]), [p.x, p.y, p.z], 1e-12));
        // The body x axis rotated into {W} points along the yaw, tilted by the pitch.
        let bow = rotate(&m["rotation"], [1.0, 0.0, 0.0]);
        let expect = [
            p.pitch.cos() * p.yaw.cos(),
            p.pitch.cos() * p.yaw.sin(),
            -p.pitch.sin(),
        ];
        assert!(close(bow, expect, 1e-12), "{bow:?} {expect:?}");
    }
    assert_eq!(find("world", "vehicle").len(), 20);
    let boat = find("world", "boat");
    assert_eq!(boat.len(), 5);
    let boat_ned = frame.to_ned(&Geodetic {
        latitude_deg: info.origin.latitude_deg + 1e-5 * 4.0,
        longitude_deg: info.origin.longitude_deg - 2e-5 * 4.0,
        height_m: info.origin.height_m + 1.5,
    });
    assert!(close(vec3(&boat[4]["translation"]), boat_ned, 1e-9));
    let cam = find("vehicle", "camera_down");
    assert_eq!(cam.len(), frames.len());
    assert!(close(vec3(&cam[0]["translation"]), camera.offset_m, 1e-12));
    assert!(close(
        rotate(&cam[0]["rotation"], [0.0, 0.0, 1.0]),
        [0.0, 0.0, 1.0],
        1e-12
    ));
    assert_eq!(topic(log, "/foxglove/vehicle_pose").len(), 20);

    // The Log panel: mission steps at INFO, a warning at WARNING, the abort at ERROR, the leak at
    // FATAL.
    let lines: Vec<(i64, String)> = topic(log, "/foxglove/log")
        .iter()
        .map(|m| {
            (
                m["level"].as_i64().unwrap(),
                m["message"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    let has = |level: i64, text: &str| lines.iter().any(|(l, m)| *l == level && m.contains(text));
    assert!(has(2, "mode autonomous, mission running"), "{lines:?}");
    assert!(has(2, "active: KeepDepth#2"), "{lines:?}");
    assert!(has(2, "start KeepDepth#2"), "{lines:?}");
    assert!(has(3, "warning: battery low"), "{lines:?}");
    assert!(has(4, "mission aborted: battery low"), "{lines:?}");
    assert!(has(4, "safety level 2"), "{lines:?}");
    assert!(has(5, "water in the electronics housing"), "{lines:?}");
    assert_eq!(
        lines
            .iter()
            .filter(|(_, m)| m.contains("mission aborted:"))
            .count(),
        1,
        "the abort is logged once: {lines:?}"
    );

    // nav.mcap: each track on the map with heading, ENU velocity and colour; its frame in the tree.
    let navd = &got[nav_path.to_str().unwrap()];
    for (name, points) in [("filtered", &filtered), ("smoothed", &smoothed)] {
        let fixes = topic(navd, &format!("/foxglove/nav/{name}/fix"));
        assert_eq!(fixes.len(), points.len());
        for (m, p) in fixes.iter().zip(points.iter()) {
            let g = frame.to_geodetic(p.ned);
            assert!((f(&m["latitude"]) - g.latitude_deg).abs() < 1e-12);
            assert!((f(&m["longitude"]) - g.longitude_deg).abs() < 1e-12);
            assert!((f(&m["heading"]) - p.yaw_rad).abs() < 1e-12);
            let v = vec3(&m["velocity"]);
            assert!(
                // Within the turn of the local north 30 m from the origin (~4e-6 rad).
                close(v, [p.velocity_ned[1], p.velocity_ned[0], 0.0], 1e-5),
                "{v:?}"
            );
            assert!((f(&m["position_covariance"][4]) - 0.04).abs() < 1e-6);
            assert_eq!(m["frame_id"], format!("vehicle_{name}"));
            assert!(m["color"].is_object());
        }
        assert_eq!(
            topic(navd, &format!("/foxglove/nav/{name}/pose")).len(),
            points.len()
        );
    }
    let nav_tf = topic(navd, "/foxglove/tf");
    assert_eq!(
        nav_tf
            .iter()
            .filter(|m| m["child_frame_id"] == "vehicle_smoothed")
            .count(),
        smoothed.len()
    );
    assert!(nav_tf.iter().any(|m| m["child_frame_id"] == "world"));
    assert_eq!(nav.bytes, std::fs::metadata(&nav_path).unwrap().len());
    // Written under a temporary name and renamed: nothing else is left in the folder.
    let leftovers: Vec<_> = std::fs::read_dir(dive)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("partial"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn a_picture_that_is_not_an_image_is_an_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = DiveWriter::create(dir.path(), &info()).unwrap();
    std::fs::write(dir.path().join("images/000001.png"), b"not a picture").unwrap();
    let err = w
        .write(&Message::Image(ImageEvent {
            time: 1.0,
            file: "images/000001.png".into(),
            exposure_s: 0.004,
            camera: "down".into(),
        }))
        .unwrap_err()
        .to_string();
    assert!(err.contains("000001.png"), "{err}");
}

#[test]
fn with_the_copies_turned_off_the_log_holds_our_channels_only() {
    let dir = tempfile::tempdir().unwrap();
    let off = FoxgloveConfig {
        enabled: false,
        ..FoxgloveConfig::default()
    };
    let mut w = DiveWriter::create_with_foxglove(dir.path(), &info(), &WriteConfig::default(), &off).unwrap();
    for m in common::every_type(1.0, 3) {
        w.write(&m).unwrap();
    }
    let s = w.finish().unwrap();
    assert!(s.foxglove_counts.is_empty());
    let reader = inspecsub_io::DiveReader::open(dir.path()).unwrap();
    assert!(reader.channels().iter().all(|c| c.known));
}
