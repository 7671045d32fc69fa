//! The seabed against its own specification and its truth files: relief within the configured bounds,
//! mussels on rock and in the truth table, band-limited albedo, a truth orthophoto that reloads as the
//! same bottom, bad configuration rejected by name.

use inspecsub_sim::world::{Area, OrthoView, OrthophotoSpec, Seabed, SeabedConfig, WorldError};

fn cfg() -> SeabedConfig {
    SeabedConfig {
        area: Area::centred(2.0, -1.0, 4.0, 3.0),
        ..SeabedConfig::mequinenza()
    }
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("inspecsub-world-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn relief_is_rocky_but_bounded_by_the_configuration() {
    let c = cfg();
    let sb = Seabed::generate(&c, 1).unwrap();
    let (lo, hi) = sb.depth_range();
    let r = &c.relief;
    // Shallowest: a boulder (or ledge) on an undulation crest; deepest: a trough minus a ripple.
    let up = r.max_height_m * 1.2 + 2.0 * r.undulation_m + 4.0 * r.rock_roughness_m;
    let down = 2.0 * r.undulation_m + 1.3 * r.ripple_m;
    assert!(
        lo > c.base_depth_m - up && hi < c.base_depth_m + down,
        "depths {lo}..{hi}"
    );
    // Rocky: relief of at least 0.15 m over 12 m², and a sizeable fraction of rock.
    assert!(hi - lo > 0.15, "relief only {:.3} m", hi - lo);
    let mut rock = 0.0;
    let n = 100;
    for i in 0..n {
        for j in 0..n {
            rock += sb.rock_cover_at(0.0 + 4.0 * i as f64 / n as f64, -2.5 + 3.0 * j as f64 / n as f64);
        }
    }
    let rock = rock / (n * n) as f64;
    assert!(rock > 0.05 && rock < 0.8, "rock cover {rock}");
}

#[test]
fn normals_agree_with_finite_differences_of_the_height() {
    let sb = Seabed::generate(&cfg(), 2).unwrap();
    let h = 0.01;
    let mut checked = 0;
    for k in 0..200 {
        let (x, y) = (0.3 + 0.017 * k as f64, -2.2 + 0.013 * k as f64);
        let gx = (sb.height_at(x + h, y) - sb.height_at(x - h, y)) / (2.0 * h);
        let gy = (sb.height_at(x, y + h) - sb.height_at(x, y - h)) / (2.0 * h);
        let n = sb.normal_at(x, y);
        assert!(n.z < 0.0 && (n.norm() - 1.0).abs() < 1e-9);
        // Only where the surface is smooth at the 2 cm scale (not on a boulder's rim).
        if gx.hypot(gy) < 0.3 {
            let (ex, ey) = (-n.x / n.z, -n.y / n.z);
            assert!(
                (ex - gx).abs() < 0.12 && (ey - gy).abs() < 0.12,
                "({ex},{ey}) vs ({gx},{gy}) at {x},{y}"
            );
            checked += 1;
        }
    }
    assert!(checked > 100);
}

#[test]
fn mussels_settle_on_rock_and_have_the_configured_sizes() {
    let c = SeabedConfig {
        area: Area::centred(0.0, 0.0, 6.0, 6.0),
        ..SeabedConfig::mequinenza()
    };
    let sb = Seabed::generate(&c, 3).unwrap();
    let m = sb.mussels();
    assert!(m.len() > 200, "{} mussels", m.len());
    let [dmin, dmax] = c.mussels.diameter_m;
    assert!(m.iter().all(|m| m.diameter_m >= dmin && m.diameter_m <= dmax));
    assert!(
        m.iter()
            .all(|m| (m.z - sb.height_at(m.x, m.y)).abs() < 1e-9 && c.area.contains(m.x, m.y))
    );
    let on_rock = m.iter().map(|m| sb.rock_cover_at(m.x, m.y)).sum::<f64>() / m.len() as f64;
    let mut area_rock = 0.0;
    for i in 0..120 {
        for j in 0..120 {
            area_rock += sb.rock_cover_at(-3.0 + i as f64 * 0.05, -3.0 + j as f64 * 0.05);
        }
    }
    area_rock /= 120.0 * 120.0;
    assert!(
        on_rock > 1.5 * area_rock,
        "rock under mussels {on_rock:.2}, rock over the area {area_rock:.2}"
    );
    // Each shell is dark in the albedo at its centre.
    let dark = m.iter().filter(|m| sb.albedo_at(m.x, m.y) < 0.2).count();
    assert!(dark as f64 > 0.95 * m.len() as f64, "{dark} of {} dark", m.len());
}

#[test]
fn albedo_is_band_limited_by_the_footprint() {
    let sb = Seabed::generate(&cfg(), 4).unwrap();
    let (mut fine, mut coarse) = (Vec::new(), Vec::new());
    for k in 0..20_000 {
        let (x, y) = (0.5 + (k % 200) as f64 * 0.0007, -1.8 + (k / 200) as f64 * 0.0007);
        fine.push(sb.albedo_filtered(x, y, 0.0005));
        coarse.push(sb.albedo_filtered(x, y, 0.02));
    }
    let stats = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        let d = v.windows(2).map(|w| (w[1] - w[0]).abs()).sum::<f64>() / (v.len() - 1) as f64;
        (m, d)
    };
    let ((mf, df), (mc, dc)) = (stats(&fine), stats(&coarse));
    // Same mean (filtering removes detail, not brightness), far less pixel-to-pixel variation.
    assert!((mf - mc).abs() < 0.03, "means {mf} vs {mc}");
    assert!(
        dc < 0.4 * df,
        "neighbour differences {dc} (coarse) vs {df} (fine)"
    );
}

#[test]
fn the_camera_albedo_cache_agrees_with_the_truth_and_not_with_its_budget() {
    // The same bottom with a cache and with none (every texel recomputed per query).
    let sb = Seabed::generate(&cfg(), 6).unwrap();
    let bare = Seabed::generate(
        &SeabedConfig {
            cache_memory_mib: 0.0,
            ..cfg()
        },
        6,
    )
    .unwrap();
    let (mut diff, mut scan_diff, n) = (0.0, 0.0f64, 6000);
    let mut scan = sb.albedo_scan(0.0008);
    for k in 0..n {
        // A 12 × 9 cm patch with mussels and rock edges, footprints from 0.3 to 2.5 mm.
        let (x, y) = (
            2.43 + (k % 97) as f64 * 0.00123,
            -0.61 + (k / 97) as f64 * 0.00147,
        );
        let fp = 0.0003 + 0.0022 * ((k * 7919) % 1000) as f64 / 1000.0;
        let cached = sb.albedo_sampled(x, y, fp);
        assert_eq!(
            cached,
            bare.albedo_sampled(x, y, fp),
            "at ({x}, {y}), footprint {fp}"
        );
        diff += (cached - sb.albedo_filtered(x, y, fp)).abs();
        scan_diff = scan_diff.max((scan.at(x, y) - sb.albedo_filtered(x, y, 0.0008)).abs());
    }
    assert!(sb.albedo_cache_bytes() > 0 && bare.albedo_cache_bytes() == 0);
    // Trilinear filtering differs from the exact band limit by well under a grey level on average.
    let mean = diff / n as f64;
    eprintln!("mean abs diff {mean}");
    assert!(mean < 0.004, "mean |cached − exact| = {mean}");
    assert_eq!(scan_diff, 0.0, "a scan gives the pointwise values");
}

#[test]
fn the_truth_orthophoto_reloads_as_the_same_bottom() {
    let sb = Seabed::generate(&cfg(), 5).unwrap();
    let dir = temp_dir("truth");
    let view = OrthoView {
        area: Area::centred(2.0, -1.0, 1.0, 0.8),
        metres_per_pixel: 0.002,
    };
    let info = sb.write_truth(&dir, &view).unwrap();
    assert_eq!((info.width, info.height), (400, 500));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth/orthophoto.json")).unwrap()).unwrap();
    assert_eq!(json["width"], 400);
    // targets.csv: exactly the mussels inside the view.
    let csv = std::fs::read_to_string(dir.join("truth/targets.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("x,y,z,diameter_m"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    let inside: Vec<_> = sb
        .mussels()
        .iter()
        .filter(|m| view.area.contains(m.x, m.y))
        .collect();
    assert_eq!(rows.len(), inside.len());
    for (row, m) in rows.iter().zip(&inside) {
        assert!(
            (row[0] - m.x).abs() < 1e-4
                && (row[1] - m.y).abs() < 1e-4
                && (row[3] - m.diameter_m).abs() < 1e-4
        );
    }
    // Reload the orthophoto as a user's bottom: same albedo at pixel centres, to quantisation.
    let user = Seabed::from_orthophoto(&OrthophotoSpec {
        albedo_path: dir.join("truth/orthophoto.png"),
        metres_per_pixel: info.metres_per_pixel,
        north_m: info.north_m,
        east_m: info.east_m,
        height_path: None,
        height_metres_per_pixel: None,
        height_origin_m: None,
        height_scale_m: 1.0,
        bottom_depth_m: 25.0,
    })
    .unwrap();
    for k in 0..500 {
        let (r, c) = ((k * 7) % info.height, (k * 13) % info.width);
        let x = info.north_m - r as f64 * info.metres_per_pixel;
        let y = info.east_m + c as f64 * info.metres_per_pixel;
        let a = sb.albedo_filtered(x, y, info.metres_per_pixel);
        let b = user.albedo_filtered(x, y, info.metres_per_pixel);
        assert!((a - b).abs() <= 0.5 / 255.0 + 1e-6, "({x},{y}): {a} vs {b}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_configuration_and_unreadable_rasters_are_named() {
    let mut c = cfg();
    c.cell_m = -0.01;
    let e = Seabed::generate(&c, 1).unwrap_err();
    assert!(matches!(e, WorldError::Config { field: "cell_m", .. }), "{e}");
    let mut c = cfg();
    c.mussels.diameter_m = [0.03, 0.01];
    assert!(
        Seabed::generate(&c, 1)
            .unwrap_err()
            .to_string()
            .contains("mussels.diameter_m")
    );
    let mut c = cfg();
    c.area.north_len_m = 1e5;
    assert!(matches!(
        Seabed::generate(&c, 1),
        Err(WorldError::TooLarge { .. })
    ));
    let toml_err =
        toml::from_str::<SeabedConfig>("cell_m = 0.01\n[relief]\nboulder_count = 3\n").unwrap_err();
    assert!(toml_err.to_string().contains("boulder_count"), "{toml_err}");
    let dir = temp_dir("bad");
    let junk = dir.join("junk.png");
    std::fs::write(&junk, b"not a png").unwrap();
    let spec = |p: std::path::PathBuf| OrthophotoSpec {
        albedo_path: p,
        metres_per_pixel: 0.001,
        north_m: 0.0,
        east_m: 0.0,
        height_path: None,
        height_metres_per_pixel: None,
        height_origin_m: None,
        height_scale_m: 1.0,
        bottom_depth_m: 25.0,
    };
    let e = Seabed::from_orthophoto(&spec(junk.clone())).unwrap_err();
    assert!(e.to_string().contains("junk.png"), "{e}");
    let e = Seabed::from_orthophoto(&spec(dir.join("missing.tif"))).unwrap_err();
    assert!(e.to_string().contains("missing.tif"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
