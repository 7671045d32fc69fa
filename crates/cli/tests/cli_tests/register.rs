//! `inspecsub register` against a known homography: B is A's texture seen through H, so the printed
//! homography must map A's corners where H does; the `--pairs` mode reads paths relative to the CSV and
//! reports an unreadable image on its own line, naming it, with exit code 1.

use std::path::Path;
use std::process::Command;

fn inspecsub(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_inspecsub"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Smooth value noise: a hash on the integer lattice, bilinear between lattice points, summed over octaves
/// (blob-like structure at every scale, the kind SURF finds).
fn texture(x: f64, y: f64) -> f64 {
    let lattice =
        |i: i64, j: i64, o: u64| (testkit::lattice_hash(i, j, o) >> 11) as f64 / (1u64 << 53) as f64;
    let mut v = 0.0;
    for (o, cell) in [(1u64, 24.0), (2, 11.0), (3, 5.0)] {
        let (u, w) = (x / cell, y / cell);
        let (i, j) = (u.floor(), w.floor());
        let (fx, fy) = (u - i, w - j);
        let (fx, fy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
        let (i, j) = (i as i64, j as i64);
        let top = lattice(i, j, o) * (1.0 - fx) + lattice(i + 1, j, o) * fx;
        let bot = lattice(i, j + 1, o) * (1.0 - fx) + lattice(i + 1, j + 1, o) * fx;
        v += (top * (1.0 - fy) + bot * fy) / o as f64;
    }
    v / 1.83
}

fn apply(h: &[f64; 9], p: [f64; 2]) -> [f64; 2] {
    let w = h[6] * p[0] + h[7] * p[1] + h[8];
    [
        (h[0] * p[0] + h[1] * p[1] + h[2]) / w,
        (h[3] * p[0] + h[4] * p[1] + h[5]) / w,
    ]
}

fn inverse(m: &[f64; 9]) -> [f64; 9] {
    let c = |r0: usize, c0: usize, r1: usize, c1: usize| {
        m[r0 * 3 + c0] * m[r1 * 3 + c1] - m[r0 * 3 + c1] * m[r1 * 3 + c0]
    };
    let adj = [
        c(1, 1, 2, 2),
        -c(0, 1, 2, 2),
        c(0, 1, 1, 2),
        -c(1, 0, 2, 2),
        c(0, 0, 2, 2),
        -c(0, 0, 1, 2),
        c(1, 0, 2, 1),
        -c(0, 0, 2, 1),
        c(0, 0, 1, 1),
    ];
    let det = m[0] * adj[0] + m[1] * adj[3] + m[2] * adj[6];
    adj.map(|v| v / det)
}

/// Writes an 8-bit PNG whose pixel (x, y) is the texture at `map(x, y)`.
fn write_view(path: &Path, w: u32, h: u32, map: impl Fn(f64, f64) -> [f64; 2]) {
    let img = image::GrayImage::from_fn(w, h, |x, y| {
        let p = map(x as f64, y as f64);
        image::Luma([(40.0 + 180.0 * texture(p[0], p[1])).round().clamp(0.0, 255.0) as u8])
    });
    img.save(path).unwrap();
}

#[test]
fn register_recovers_a_known_homography_and_reports_failures_per_pair() {
    let dir = std::env::temp_dir().join(format!("inspecsub-register-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("img")).unwrap();
    let (w, h) = (480u32, 360u32);
    // A → B: a 6° rotation, a shift of a third of the frame, 3% zoom and a little perspective.
    let (s, c) = 6f64.to_radians().sin_cos();
    let truth = [
        1.03 * c,
        -1.03 * s,
        -150.0,
        1.03 * s,
        1.03 * c,
        30.0,
        2e-5,
        -3e-5,
        1.0,
    ];
    let inv = inverse(&truth);
    write_view(&dir.join("img/a.png"), w, h, |x, y| [x, y]);
    write_view(&dir.join("img/b.png"), w, h, |x, y| apply(&inv, [x, y]));
    let (a, b) = (dir.join("img/a.png"), dir.join("img/b.png"));
    let (code, stdout, stderr) = inspecsub(&["register", a.to_str().unwrap(), b.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).expect("one JSON object");
    let hm: Vec<f64> = v["homography"]
        .as_array()
        .expect("a homography")
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let hm: [f64; 9] = hm.try_into().unwrap();
    // Transfer error over the overlap (A's pixels that land in B), where the data constrain H.
    let mut err = Vec::new();
    for y in (0..h).step_by(8) {
        for x in (0..w).step_by(8) {
            let p = [x as f64, y as f64];
            let t = apply(&truth, p);
            if t[0] >= 0.0 && t[1] >= 0.0 && t[0] <= (w - 1) as f64 && t[1] <= (h - 1) as f64 {
                let e = apply(&hm, p);
                err.push((e[0] - t[0]).hypot(e[1] - t[1]));
            }
        }
    }
    let rms = (err.iter().map(|e| e * e).sum::<f64>() / err.len() as f64).sqrt();
    let max = err.iter().copied().fold(0.0, f64::max);
    eprintln!("transfer error over the overlap: RMS {rms:.3} px, max {max:.3} px");
    assert!(rms <= 0.3 && max <= 0.6, "RMS {rms} px, max {max} px\n{stdout}");
    let (inliers, matches) = (v["inliers"].as_u64().unwrap(), v["matches"].as_u64().unwrap());
    assert!(inliers >= 30 && inliers <= matches, "{stdout}");

    // The pairs mode: paths relative to the CSV, one line per pair, an unreadable image named.
    std::fs::write(dir.join("img/broken.png"), b"not a png").unwrap();
    std::fs::write(
        dir.join("pairs.csv"),
        "a,b\nimg/a.png,img/b.png\nimg/a.png,img/broken.png\n",
    )
    .unwrap();
    let csv = dir.join("pairs.csv");
    let (code, stdout, stderr) = inspecsub(&["register", "--pairs", csv.to_str().unwrap(), "--json"]);
    assert_eq!(code, 1, "{stdout}{stderr}");
    let lines: Vec<serde_json::Value> = stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 2, "{stdout}");
    assert!(lines[0]["homography"].is_array(), "{stdout}");
    assert!(lines[1]["homography"].is_null(), "{stdout}");
    assert!(
        lines[1]["error"].as_str().unwrap().contains("broken.png"),
        "{stdout}"
    );
    assert!(stderr.contains("cannot be read"), "{stderr}");

    // A CSV without the `b` column is bad input, named.
    std::fs::write(dir.join("bad.csv"), "a,c\nimg/a.png,img/b.png\n").unwrap();
    let (code, _, stderr) = inspecsub(&["register", "--pairs", dir.join("bad.csv").to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(stderr.contains("no column `b`"), "{stderr}");
    let (code, ..) = inspecsub(&["register", a.to_str().unwrap()]);
    assert_eq!(code, 2, "one image is bad usage");
    std::fs::remove_dir_all(&dir).ok();
}
