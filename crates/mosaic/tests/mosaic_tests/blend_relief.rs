//! Ortho-rectification against truth: a textured bottom with a bump a third of the altitude high, seen by
//! three tilted cameras whose images are ray-cast into it here. Blended through the true height map the
//! mosaic must put the texture where it is, to a fraction of a pixel; the same images on the plane of the
//! bottom around the bump (the echosounder's plane) must be off by pixels — so the comparison has teeth.

use inspecsub_mosaic as mosaic;
use mosaic::blend::{BlendConfig, BlendInputs, MemoryImages, MosaicGrid, blend_to_memory};
use mosaic::pose::{CameraPose, plane_homography};
use mosaic::relief::HeightMap;
use mosaic::{ImagePlacement, PlacedCamera};
use nalgebra::{Matrix3, Vector3};
use types::CameraModel;

const BASE_DEPTH: f64 = 10.0;
const CAMERA_DEPTH: f64 = 9.0;
const PIXEL_M: f64 = 0.005;

fn camera() -> CameraModel {
    CameraModel {
        width: 200,
        height: 150,
        fx: 180.0,
        fy: 180.0,
        cx: 99.5,
        cy: 74.5,
        k1: -0.05,
        k2: 0.0,
        offset_m: [0.0; 3],
        ..Default::default()
    }
}

/// The bottom: 0.35 m high Gaussian bump (σ 0.15 m) on a gentle slope; NED depth.
fn depth(n: f64, e: f64) -> f64 {
    BASE_DEPTH + 0.03 * n
        - 0.35 * (-((n - 0.02).powi(2) + (e + 0.03).powi(2)) / (2.0 * 0.15f64.powi(2))).exp()
}

fn hash(i: i64, j: i64) -> f64 {
    let mut h =
        (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h ^= h >> 29;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 32;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth value noise of feature size `cell` m.
fn noise(n: f64, e: f64, cell: f64, seed: i64) -> f64 {
    let (x, y) = (n / cell, e / cell);
    let (i, j) = (x.floor(), y.floor());
    let s = |t: f64| t * t * (3.0 - 2.0 * t);
    let (fx, fy) = (s(x - i), s(y - j));
    let (i, j) = (i as i64 + seed * 7919, j as i64);
    let a = hash(i, j) + fx * (hash(i + 1, j) - hash(i, j));
    let b = hash(i, j + 1) + fx * (hash(i + 1, j + 1) - hash(i, j + 1));
    a + fy * (b - a)
}

/// Albedo (linear DN) at (north, east): blobs of 2–5 cm, several mosaic pixels across.
fn albedo(n: f64, e: f64) -> f64 {
    40.0 + 110.0 * noise(n, e, 0.05, 1) + 70.0 * noise(n, e, 0.02, 2)
}

/// Ray-casts one image: each pixel's ray (distortion removed) marched down from depth `top` (above all of
/// the bottom) to its first crossing of the bottom `depth` and refined by bisection; 2×2 samples a pixel.
fn render(
    cam: &CameraModel,
    pose: &CameraPose,
    depth: &dyn Fn(f64, f64) -> f64,
    albedo: &dyn Fn(f64, f64) -> f64,
    top: f64,
) -> image::GrayImage {
    let c = Vector3::from(pose.centre);
    let mut img = image::GrayImage::new(cam.width, cam.height);
    for v in 0..cam.height {
        for u in 0..cam.width {
            let mut acc = 0.0;
            for (du, dv) in [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)] {
                let (xn, yn) = cam.unproject_normalised(u as f64 + du, v as f64 + dv);
                let ray = pose.r_wc * Vector3::new(xn, yn, 1.0);
                let below = |l: f64| {
                    let p = c + l * ray;
                    p.z - depth(p.x, p.y)
                };
                let (mut a, step) = (((top - c.z) / ray.z).max(0.0), 0.004 / ray.z);
                assert!(below(a) < 0.0);
                while below(a + step) < 0.0 {
                    a += step;
                    assert!(a < 10.0, "ray missed the bottom");
                }
                let mut b = a + step;
                for _ in 0..40 {
                    let m = 0.5 * (a + b);
                    if below(m) < 0.0 { a = m } else { b = m }
                }
                let p = c + 0.5 * (a + b) * ray;
                acc += albedo(p.x, p.y);
            }
            img.put_pixel(u, v, image::Luma([(acc / 4.0).round().clamp(0.0, 255.0) as u8]));
        }
    }
    img
}

fn k_inv(cam: &CameraModel) -> Matrix3<f64> {
    Matrix3::new(cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0)
        .try_inverse()
        .unwrap()
}

/// Normalised cross-correlation of `m` at (x + dx, y + dy) with `t` at (x, y) over a (2r+1)² patch.
fn ncc(m: &[f64], t: &[f64], w: usize, (x, y): (usize, usize), (dx, dy): (isize, isize), r: isize) -> f64 {
    let (mut sa, mut sb, mut saa, mut sbb, mut sab, mut k) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for j in -r..=r {
        for i in -r..=r {
            let a = m[((y as isize + j + dy) as usize) * w + (x as isize + i + dx) as usize];
            let b = t[((y as isize + j) as usize) * w + (x as isize + i) as usize];
            (sa, sb, saa, sbb, sab, k) = (sa + a, sb + b, saa + a * a, sbb + b * b, sab + a * b, k + 1.0);
        }
    }
    let cov = sab - sa * sb / k;
    let va = saa - sa * sa / k;
    let vb = sbb - sb * sb / k;
    cov / (va * vb).sqrt().max(1e-12)
}

/// Displacements (px) of the mosaic's patches from the truth's, on a lattice of fully covered patches
/// (integer search ±`s` px, parabolic refinement).
fn displacements(m: &[f64], t: &[f64], w: usize, h: usize) -> Vec<(usize, usize, f64, f64)> {
    let (r, s) = (10isize, 9isize);
    let mut out = Vec::new();
    let reach = (r + s + 1) as usize;
    for y in (reach..h - reach).step_by(8) {
        'patch: for x in (reach..w - reach).step_by(8) {
            for j in -(r + s)..=(r + s) {
                for i in -(r + s)..=(r + s) {
                    if !m[(y as isize + j) as usize * w + (x as isize + i) as usize].is_finite() {
                        continue 'patch;
                    }
                }
            }
            let (mut best, mut bd) = (f64::MIN, (0, 0));
            for dy in -s..=s {
                for dx in -s..=s {
                    let c = ncc(m, t, w, (x, y), (dx, dy), r);
                    if c > best {
                        (best, bd) = (c, (dx, dy));
                    }
                }
            }
            if best < 0.8 || bd.0.abs() == s || bd.1.abs() == s {
                continue;
            }
            let sub = |lo: f64, mid: f64, hi: f64| {
                let den = lo - 2.0 * mid + hi;
                if den.abs() > 1e-12 {
                    0.5 * (lo - hi) / den
                } else {
                    0.0
                }
            };
            let c = |dx, dy| ncc(m, t, w, (x, y), (dx, dy), r);
            let fx = sub(c(bd.0 - 1, bd.1), best, c(bd.0 + 1, bd.1));
            let fy = sub(c(bd.0, bd.1 - 1), best, c(bd.0, bd.1 + 1));
            out.push((x, y, bd.0 as f64 + fx, bd.1 as f64 + fy));
        }
    }
    out
}

fn rms(d: &[(usize, usize, f64, f64)]) -> f64 {
    (d.iter().map(|p| p.2 * p.2 + p.3 * p.3).sum::<f64>() / d.len().max(1) as f64).sqrt()
}

#[test]
fn an_ortho_mosaic_through_the_true_relief_puts_the_texture_where_it_is() {
    let cam = camera();
    // Three cameras around the bump, 1 m above the base, pitched and rolled a few degrees.
    let poses = [
        CameraPose::from_vehicle(&cam, -0.16, -0.18, CAMERA_DEPTH, 0.06, -0.05, 0.3),
        CameraPose::from_vehicle(&cam, 0.17, 0.12, CAMERA_DEPTH, -0.04, 0.07, -0.2),
        CameraPose::from_vehicle(&cam, -0.05, 0.24, CAMERA_DEPTH, 0.03, 0.04, 1.7),
    ];
    // Nothing is shallower than the bump's top (9.65 m).
    let images: Vec<image::GrayImage> = poses
        .iter()
        .map(|p| render(&cam, p, &depth, &albedo, 9.6))
        .collect();
    let kinv = k_inv(&cam);
    // The plane the images would be laid on without relief: the bottom under each camera, level.
    let placements = |with_camera: bool| -> Vec<ImagePlacement> {
        poses
            .iter()
            .enumerate()
            .map(|(i, p)| ImagePlacement {
                file: format!("img{i}.png").into(),
                time: i as f64,
                image_to_world: plane_homography(p, depth(p.centre[0], p.centre[1]), [0.0, 0.0]) * kinv,
                camera: with_camera.then(|| PlacedCamera {
                    centre: p.centre,
                    r_wc: std::array::from_fn(|k| p.r_wc[(k / 3, k % 3)]),
                }),
            })
            .collect()
    };
    let (w, h) = (200usize, 200usize);
    let grid = MosaicGrid::north_up(0.5, -0.5, PIXEL_M, w, h);
    let map = HeightMap::from_fn(-0.7, -0.7, 0.01, 141, 141, depth).unwrap();
    let config = BlendConfig {
        compensate_lighting: false,
        stretch_percentiles: None,
        ..BlendConfig::default()
    };
    let source = MemoryImages(images);
    let run = |placements: &[ImagePlacement], relief: Option<&HeightMap>| {
        blend_to_memory(
            BlendInputs {
                placements,
                camera: &cam,
                source: &source,
                grid: &grid,
                config: &config,
                flat_field: None,
                relief,
            },
            &|_, _, _| {},
        )
        .unwrap()
    };
    let ortho = run(&placements(true), Some(&map));
    let planar = run(&placements(false), None);
    // A relief with no placed camera changes nothing: the homography path is the same bytes.
    let planar_with_map = run(&placements(false), Some(&map));
    assert_eq!(planar.gray, planar_with_map.gray);
    assert_eq!(planar.labels, planar_with_map.labels);

    let truth: Vec<f64> = (0..w * h)
        .map(|k| {
            let (n, e) = grid.world((k % w) as f64, (k / w) as f64);
            albedo(n, e)
        })
        .collect();
    let lin = |m: &mosaic::blend::BlendedMosaic| -> Vec<f64> {
        m.log
            .iter()
            .map(|&v| {
                if v.is_finite() {
                    (v as f64).exp() - 1.0
                } else {
                    f64::NAN
                }
            })
            .collect()
    };
    let d_ortho = displacements(&lin(&ortho), &truth, w, h);
    let d_planar = displacements(&lin(&planar), &truth, w, h);
    let (r_ortho, r_planar) = (rms(&d_ortho), rms(&d_planar));
    let worst = d_ortho.iter().map(|p| p.2.hypot(p.3)).fold(0.0, f64::max);
    println!(
        "ortho {} patches RMS {r_ortho:.3} px (worst {worst:.2}); planar {} patches RMS {r_planar:.3} px",
        d_ortho.len(),
        d_planar.len()
    );
    assert!(d_ortho.len() >= 150, "{} patches", d_ortho.len());
    assert!(
        r_ortho < 0.15 && worst < 0.5,
        "ortho RMS {r_ortho} px, worst {worst}"
    );
    // The planar mosaic loses patches over the bump (they no longer correlate) and is pixels off on the rest.
    assert!(r_planar > 2.0, "planar RMS {r_planar} px");
    // The ortho mosaic covers the bump: its top is at least as well covered as the base.
    let (col, row) = ((-0.03f64 + 0.5) / PIXEL_M - 0.5, (0.5 - 0.02f64) / PIXEL_M - 0.5);
    assert!(ortho.labels[row.round() as usize * w + col.round() as usize] != mosaic::blend::NO_LABEL);
}

#[test]
fn a_pixel_the_relief_hides_from_the_nearest_camera_comes_from_one_that_sees_it() {
    let cam = CameraModel { k1: 0.0, ..camera() };
    // A bright 0.3 m high block, 0.2 m square, on a textured floor; walls one 1 cm cell wide.
    let map = HeightMap::from_fn(-0.7, -0.7, 0.01, 141, 141, |n, e| {
        if n.abs() < 0.105 && e.abs() < 0.105 {
            9.7
        } else {
            BASE_DEPTH
        }
    })
    .unwrap();
    let depth = |n: f64, e: f64| map.depth_at(n, e);
    let albedo = |n: f64, e: f64| {
        if n.abs() < 0.1 && e.abs() < 0.1 {
            230.0
        } else {
            40.0 + 110.0 * noise(n, e, 0.05, 1) + 60.0 * noise(n, e, 0.02, 2)
        }
    };
    // A over the block sees past its edge only beyond ~6 cm of floor; B, to the north, sees that strip.
    let poses = [
        CameraPose::from_vehicle(&cam, 0.0, 0.0, 9.2, 0.0, 0.0, 0.0),
        CameraPose::from_vehicle(&cam, 0.36, 0.0, 9.2, 0.0, 0.0, 0.0),
    ];
    let images: Vec<image::GrayImage> = poses
        .iter()
        .map(|p| render(&cam, p, &depth, &albedo, 9.65))
        .collect();
    let kinv = k_inv(&cam);
    let placements: Vec<ImagePlacement> = poses
        .iter()
        .enumerate()
        .map(|(i, p)| ImagePlacement {
            file: format!("img{i}.png").into(),
            time: i as f64,
            image_to_world: plane_homography(p, BASE_DEPTH, [0.0, 0.0]) * kinv,
            camera: Some(PlacedCamera {
                centre: p.centre,
                r_wc: std::array::from_fn(|k| p.r_wc[(k / 3, k % 3)]),
            }),
        })
        .collect();
    let (w, h) = (160usize, 200usize);
    let grid = MosaicGrid::north_up(0.6, -0.4, PIXEL_M, w, h);
    let config = BlendConfig {
        compensate_lighting: false,
        stretch_percentiles: None,
        ..BlendConfig::default()
    };
    let source = MemoryImages(images);
    let m = blend_to_memory(
        BlendInputs {
            placements: &placements,
            camera: &cam,
            source: &source,
            grid: &grid,
            config: &config,
            flat_field: None,
            relief: Some(&map),
        },
        &|_, _, _| {},
    )
    .unwrap();
    // The floor strip north of the block that A cannot see: 2–5 cm from the wall, away from the corners.
    let (mut from_b, mut n, mut err) = (0, 0, 0.0);
    for k in 0..w * h {
        let (nn, e) = grid.world((k % w) as f64, (k / w) as f64);
        if (0.125..0.155).contains(&nn) && e.abs() < 0.08 {
            n += 1;
            from_b += usize::from(m.labels[k] == 1);
            err += ((m.log[k] as f64).exp() - 1.0 - albedo(nn, e)).abs();
        }
    }
    let err = err / n as f64;
    assert!(n > 100 && from_b == n, "{from_b} of {n} strip pixels from B");
    assert!(
        err < 8.0,
        "strip off the floor's albedo by {err:.1} DN on average"
    );
    // A is nearer to the strip's centre: without the occlusion test it would win and paint the block
    // (230 DN) over the floor; A does win just north of the strip, where it sees the floor again.
    let (col, row) = (
        ((0.0f64 + 0.4) / PIXEL_M - 0.5).round() as usize,
        ((0.6 - 0.17f64) / PIXEL_M - 0.5).round() as usize,
    );
    assert_eq!(m.labels[row * w + col], 0);
}
