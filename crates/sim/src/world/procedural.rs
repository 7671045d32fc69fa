//! The procedural Mequinenza-like bottom: relief stamped on the grid, mussels placed on it, and the albedo
//! as a function of (x, y, footprint).
//!
//! Relief is built in layers, each from its own ChaCha8 stream so that changing one layer's parameters
//! does not reshuffle the others: a broad undulation; tabular rock ledges with steep faces; boulders (a
//! power law of sizes, rounded tops, lobed outlines, partly buried); centimetre roughness on rock;
//! sinuous current ripples on sediment. Rock cover is kept per node (where a rock won the height max, or
//! where the slope is too steep for silt to stay) and drives the texture and where mussels settle.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;

use super::grid::HeightGrid;
use super::noise::{Fbm, Lattice, band_weight, fbm, smoothstep};
use super::{Area, Mussel, SeabedConfig, TextureConfig};

/// One ChaCha8 stream per layer of the world.
fn stream(seed: u64, layer: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(layer);
    r
}

/// A 32-bit noise seed per layer.
fn noise_seed(seed: u64, layer: u64) -> u32 {
    stream(seed, 1000 + layer).random::<u32>()
}

const LAYER_LEDGES: u64 = 1;
const LAYER_BOULDERS: u64 = 2;
const LAYER_MUSSELS: u64 = 3;

/// A Poisson-like count with mean `mean`: the integer part plus one with the fractional probability.
fn count(rng: &mut ChaCha8Rng, mean: f64) -> usize {
    let base = mean.floor();
    base as usize + usize::from(rng.random::<f64>() < mean - base)
}

/// Builds the relief grid of `cfg`.
pub fn relief(cfg: &SeabedConfig, seed: u64) -> HeightGrid {
    let a = cfg.area;
    let cell = cfg.cell_m;
    let ni = (a.north_len_m / cell).ceil() as usize + 1;
    let nj = (a.east_len_m / cell).ceil() as usize + 1;
    let (x0, y0) = (a.north_min_m, a.east_min_m);
    let r = &cfg.relief;
    let und_seed = noise_seed(seed, 1);
    let und = |x: f64, y: f64| -> f32 {
        (r.undulation_m as f32) * 2.0 * fbm(x, y, r.undulation_wavelength_m as f32, 3, 0.45, 0.0, und_seed)
    };

    // Elevation above the base (up positive) and rock cover, per node.
    let mut elev = vec![0f32; ni * nj];
    elev.par_chunks_mut(nj).enumerate().for_each(|(i, row)| {
        let x = x0 + i as f64 * cell;
        for (j, e) in row.iter_mut().enumerate() {
            *e = und(x, y0 + j as f64 * cell);
        }
    });
    let mut rock = vec![0u8; ni * nj];
    let node_box = |cx: f64, cy: f64, half: f64| {
        let i0 = (((cx - half - x0) / cell).floor().max(0.0)) as usize;
        let i1 = ((((cx + half - x0) / cell).ceil()).max(0.0) as usize).min(ni - 1);
        let j0 = (((cy - half - y0) / cell).floor().max(0.0)) as usize;
        let j1 = ((((cy + half - y0) / cell).ceil()).max(0.0) as usize).min(nj - 1);
        (i0, i1, j0, j1)
    };

    // Tabular ledges: a capsule-shaped slab with a noisy outline and a steep face.
    let mut rng = stream(seed, LAYER_LEDGES);
    let edge_seed = noise_seed(seed, 2);
    let n_ledges = count(
        &mut rng,
        r.ledges_per_100m2 * a.north_len_m * a.east_len_m / 100.0,
    );
    for _ in 0..n_ledges {
        let cx = x0 + rng.random::<f64>() * a.north_len_m;
        let cy = y0 + rng.random::<f64>() * a.east_len_m;
        let th = rng.random::<f64>() * std::f64::consts::PI;
        let half_len = rng.random_range(0.5..2.0);
        let half_w = rng.random_range(0.2..0.8);
        let h = rng.random_range(0.3..1.0) * r.max_height_m;
        let face = rng.random_range(0.015..0.06);
        let tilt = rng.random_range(-0.15..0.15);
        let (c, s) = (th.cos(), th.sin());
        let (i0, i1, j0, j1) = node_box(cx, cy, half_len + 1.3 * half_w + face);
        for i in i0..=i1 {
            let x = x0 + i as f64 * cell;
            for j in j0..=j1 {
                let y = y0 + j as f64 * cell;
                let (dx, dy) = (x - cx, y - cy);
                let u = dx * c + dy * s;
                let v = -dx * s + dy * c;
                let du = (u.abs() - half_len).max(0.0);
                let dist = (du * du + v * v).sqrt();
                let sd = dist - half_w + half_w * 0.3 * fbm(x, y, 0.5, 3, 0.5, 0.0, edge_seed) as f64;
                let step = 1.0 - smoothstep(-face as f32, face as f32, sd as f32);
                if step <= 0.0 {
                    continue;
                }
                let top = h * (1.0 + tilt * u / half_len);
                let e = und(x, y) + (top as f32) * step;
                let k = i * nj + j;
                if e > elev[k] {
                    elev[k] = e;
                }
                rock[k] = rock[k].max((255.0 * smoothstep(0.0, 0.4, step)) as u8);
            }
        }
    }

    // Boulders: power law of radii (exponent −2), lobed elliptical outline, rounded top, 10 % buried.
    let mut rng = stream(seed, LAYER_BOULDERS);
    let n_boulders = count(&mut rng, r.boulders_per_m2 * a.north_len_m * a.east_len_m);
    let (rmin, rmax) = (r.boulder_radius_m[0], r.boulder_radius_m[1]);
    let alpha = 2.0f64;
    let (p0, p1) = (rmin.powf(1.0 - alpha), rmax.powf(1.0 - alpha));
    for _ in 0..n_boulders {
        let cx = x0 + rng.random::<f64>() * a.north_len_m;
        let cy = y0 + rng.random::<f64>() * a.east_len_m;
        let u01: f64 = rng.random();
        let rad = (p0 + u01 * (p1 - p0)).powf(1.0 / (1.0 - alpha));
        let h = (rad * rng.random_range(0.45..0.85)).min(r.max_height_m);
        let rb = rad * rng.random_range(0.65..1.0);
        let th = rng.random::<f64>() * std::f64::consts::PI;
        let tau = std::f64::consts::TAU;
        let (ph3, ph5) = (rng.random::<f64>() * tau, rng.random::<f64>() * tau);
        let (c, s) = (th.cos(), th.sin());
        let ground = {
            let ci = (((cx - x0) / cell).round() as usize).min(ni - 1);
            let cj = (((cy - y0) / cell).round() as usize).min(nj - 1);
            elev[ci * nj + cj] as f64
        };
        let (i0, i1, j0, j1) = node_box(cx, cy, rad * 1.2);
        for i in i0..=i1 {
            let x = x0 + i as f64 * cell;
            for j in j0..=j1 {
                let y = y0 + j as f64 * cell;
                let (dx, dy) = (x - cx, y - cy);
                let u = (dx * c + dy * s) / rad;
                let v = (-dx * s + dy * c) / rb;
                let phi = v.atan2(u);
                let lobe = 1.0 + 0.10 * (3.0 * phi + ph3).sin() + 0.06 * (5.0 * phi + ph5).sin();
                let q = (u * u + v * v).sqrt() / lobe;
                if q >= 1.0 {
                    continue;
                }
                let dome = h * (1.0 - q.powf(2.2)).powf(0.55);
                let e = (ground + dome - 0.1 * h) as f32;
                let k = i * nj + j;
                if e > elev[k] {
                    elev[k] = e;
                    rock[k] = 255;
                }
            }
        }
    }

    // Roughness on rock, ripples on sediment.
    let rough_seed = noise_seed(seed, 3);
    let warp_seed = noise_seed(seed, 4);
    let patch_seed = noise_seed(seed, 5);
    let crest = r.ripple_crest_deg.to_radians();
    let (kx, ky) = (-(crest.sin()), crest.cos()); // wave vector ⟂ crests
    let k_ripple = std::f64::consts::TAU / r.ripple_wavelength_m;
    elev.par_chunks_mut(nj)
        .zip(rock.par_chunks(nj))
        .enumerate()
        .for_each(|(i, (row, rrow))| {
            let x = x0 + i as f64 * cell;
            for (j, e) in row.iter_mut().enumerate() {
                let y = y0 + j as f64 * cell;
                let rk = rrow[j] as f32 / 255.0;
                if rk > 0.0 && r.rock_roughness_m > 0.0 {
                    *e += rk * 3.0 * r.rock_roughness_m as f32 * fbm(x, y, 0.16, 4, 0.55, 0.0, rough_seed);
                }
                if rk < 1.0 && r.ripple_m > 0.0 {
                    let warp = 2.5 * fbm(x, y, 1.5, 2, 0.5, 0.0, warp_seed) as f64;
                    let ph = k_ripple * (x * kx + y * ky) + warp;
                    // Current ripples are asymmetric: a second harmonic steepens the lee side.
                    let wave = ph.sin() + 0.25 * (2.0 * ph).sin();
                    let patch = smoothstep(-0.15, 0.25, fbm(x, y, 3.0, 2, 0.5, 0.0, patch_seed));
                    *e += (1.0 - rk) * patch * (r.ripple_m * wave) as f32;
                }
            }
        });

    // Silt does not stay on slopes steeper than ~30°: mark them rock.
    let slope_rock: Vec<u8> = (0..ni)
        .into_par_iter()
        .flat_map_iter(|i| {
            let elev = &elev;
            (0..nj).map(move |j| {
                let (im, ip) = (i.saturating_sub(1), (i + 1).min(ni - 1));
                let (jm, jp) = (j.saturating_sub(1), (j + 1).min(nj - 1));
                let gx = (elev[ip * nj + j] - elev[im * nj + j]) / ((ip - im).max(1) as f32 * cell as f32);
                let gy = (elev[i * nj + jp] - elev[i * nj + jm]) / ((jp - jm).max(1) as f32 * cell as f32);
                let slope = (gx * gx + gy * gy).sqrt();
                (255.0 * smoothstep(0.45, 0.9, slope)) as u8
            })
        })
        .collect();
    for (r, s) in rock.iter_mut().zip(&slope_rock) {
        *r = (*r).max(*s);
    }

    let base = cfg.base_depth_m as f32;
    let depth: Vec<f32> = elev.par_iter().map(|e| base - e).collect();
    HeightGrid::new(x0, y0, cell, ni, nj, depth, rock)
}

/// Places the mussel colonies (preferring rock) and the shells in them.
pub fn place_mussels(cfg: &SeabedConfig, grid: &HeightGrid, seed: u64) -> Vec<Mussel> {
    let m = &cfg.mussels;
    let a = cfg.area;
    let mut rng = stream(seed, LAYER_MUSSELS);
    let n_col = count(&mut rng, m.colonies_per_m2 * a.north_len_m * a.east_len_m);
    let mut out = Vec::new();
    for _ in 0..n_col {
        // Rejection sampling of the colony centre by substrate.
        let mut centre = None;
        for _ in 0..30 {
            let cx = a.north_min_m + rng.random::<f64>() * a.north_len_m;
            let cy = a.east_min_m + rng.random::<f64>() * a.east_len_m;
            let keep = m.on_sediment + (1.0 - m.on_sediment) * grid.rock_at(cx, cy) as f64;
            if rng.random::<f64>() < keep {
                centre = Some((cx, cy));
                break;
            }
        }
        let Some((cx, cy)) = centre else { continue };
        let radius = rng.random_range(m.colony_radius_m[0]..=m.colony_radius_m[1]);
        let n = rng.random_range(m.per_colony[0]..=m.per_colony[1]);
        let spread = Normal::new(0.0, radius / 2.0).expect("positive sigma");
        let first = out.len();
        for _ in 0..n {
            let d = rng.random_range(m.diameter_m[0]..=m.diameter_m[1]);
            for _ in 0..12 {
                let (ox, oy): (f64, f64) = (spread.sample(&mut rng), spread.sample(&mut rng));
                if ox.hypot(oy) > 1.2 * radius {
                    continue;
                }
                let (x, y) = (cx + ox, cy + oy);
                if !a.contains(x, y) {
                    continue;
                }
                // Shells clump and overlap a little, but not more than about half.
                let free = out[first..]
                    .iter()
                    .all(|o: &Mussel| (o.x - x).hypot(o.y - y) >= 0.5 * (o.diameter_m + d));
                if free {
                    let heading_rad = rng.random::<f64>() * std::f64::consts::TAU;
                    out.push(Mussel {
                        x,
                        y,
                        z: grid.depth_at(x, y),
                        diameter_m: d,
                        heading_rad,
                    });
                    break;
                }
            }
        }
    }
    out
}

/// Bins of mussels for constant-time lookup during shading.
#[derive(Debug, Clone)]
pub struct MusselIndex {
    x0: f64,
    y0: f64,
    bin: f64,
    nbi: usize,
    nbj: usize,
    start: Vec<u32>,
    items: Vec<u32>,
}

/// Reach of a shell beyond its half-length, m, for the widest footprint that still resolves it.
const MUSSEL_MARGIN_M: f64 = 0.01;

impl MusselIndex {
    /// Bins `mussels` over `area` (5 cm bins); each mussel is entered in every bin its disc touches.
    pub fn new(mussels: &[Mussel], area: &Area) -> Self {
        let bin = 0.05;
        let nbi = (area.north_len_m / bin).ceil() as usize + 1;
        let nbj = (area.east_len_m / bin).ceil() as usize + 1;
        let (x0, y0) = (area.north_min_m, area.east_min_m);
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); if mussels.is_empty() { 0 } else { nbi * nbj }];
        for (k, m) in mussels.iter().enumerate() {
            let reach = 0.5 * m.diameter_m + MUSSEL_MARGIN_M;
            let bi0 = (((m.x - reach - x0) / bin).floor().max(0.0) as usize).min(nbi - 1);
            let bi1 = (((m.x + reach - x0) / bin).floor().max(0.0) as usize).min(nbi - 1);
            let bj0 = (((m.y - reach - y0) / bin).floor().max(0.0) as usize).min(nbj - 1);
            let bj1 = (((m.y + reach - y0) / bin).floor().max(0.0) as usize).min(nbj - 1);
            for bi in bi0..=bi1 {
                for bj in bj0..=bj1 {
                    lists[bi * nbj + bj].push(k as u32);
                }
            }
        }
        let mut start = Vec::with_capacity(lists.len() + 1);
        let mut items = Vec::new();
        start.push(0);
        for l in &lists {
            items.extend_from_slice(l);
            start.push(items.len() as u32);
        }
        Self {
            x0,
            y0,
            bin,
            nbi,
            nbj,
            start,
            items,
        }
    }

    /// `base` albedo with the shells over (x, y) painted on it.
    #[inline]
    pub fn composite(
        &self,
        mussels: &[Mussel],
        x: f64,
        y: f64,
        fp: f32,
        base: f32,
        shell_albedo: f32,
    ) -> f32 {
        if self.items.is_empty() {
            return base;
        }
        let bi = ((x - self.x0) / self.bin).floor();
        let bj = ((y - self.y0) / self.bin).floor();
        if bi < 0.0 || bj < 0.0 || bi >= self.nbi as f64 || bj >= self.nbj as f64 {
            return base;
        }
        let b = bi as usize * self.nbj + bj as usize;
        let mut a = base;
        for &k in &self.items[self.start[b] as usize..self.start[b + 1] as usize] {
            let m = &mussels[k as usize];
            a = shell(m, x, y, fp, a, shell_albedo);
        }
        a
    }
}

/// One shell over albedo `under`: a slightly tapered ellipse (length = diameter, width 0.55 of it), dark,
/// with the light zigzag bands that give the species its name, edge antialiased over the footprint.
#[inline]
fn shell(m: &Mussel, x: f64, y: f64, fp: f32, under: f32, shell_albedo: f32) -> f32 {
    let (dx, dy) = ((x - m.x) as f32, (y - m.y) as f32);
    let half = 0.5 * m.diameter_m as f32;
    if dx.abs() > half + 0.01 || dy.abs() > half + 0.01 {
        return under;
    }
    let (s, c) = (m.heading_rad as f32).sin_cos();
    let u = (dx * c + dy * s) / half; // along the shell, −1..1
    let v = -dx * s + dy * c;
    let bw = 0.55 * half * (1.0 - 0.3 * u.clamp(-1.0, 1.0)); // D-shape: wider at the hinge end
    let vq = v / bw;
    let q = (u * u + vq * vq).sqrt();
    let sd = (q - 1.0) * bw; // ≈ signed distance to the outline, m
    let cover = (0.5 - sd / fp.max(1e-5)).clamp(0.0, 1.0);
    // A faint dark halo (shadowed gap, byssus) just outside the shell.
    let halo = 0.25 * (1.0 - smoothstep(0.0, 0.25 * half, sd)) * (sd > 0.0) as u8 as f32;
    if cover <= 0.0 {
        return under * (1.0 - halo);
    }
    let stripe_w = band_weight(0.6 * half, fp);
    let zig = (u * 5.5 + 1.6 * (vq * 3.0).sin()).sin();
    let shell = shell_albedo + 0.06 + 0.07 * stripe_w * zig;
    under + cover * (shell - under)
}

/// The procedural albedo: sediment with grain and patchiness, mottled and cracked rock, algae patches.
///
/// Layers whose wavelengths are 3 cm or longer (sediment patchiness, rock mottling, the algae mask) are
/// evaluated once per relief node and read back bilinearly: at a 1 cm node spacing that is exact to well
/// under a grey level, and it halves the cost of a texture query. The millimetre layers (grain, specks,
/// fine rock texture, cracks, algae fibres, the rock outline) are evaluated per query, band-limited by the
/// footprint.
#[derive(Debug, Clone)]
pub struct ProceduralTexture {
    cfg: TextureConfig,
    seeds: [u32; 8],
    /// Per node: sediment albedo before the mm grain, ×65535.
    sed_base: Vec<u16>,
    /// Per node: rock albedo before the fine texture, ×65535.
    rock_base: Vec<u16>,
    /// Per node: algae cover in 0..=255.
    algae: Vec<u8>,
}

impl ProceduralTexture {
    /// Seeds the layers, finds the algae threshold that covers the configured fraction, and evaluates
    /// the broad layers on the nodes of `grid`.
    pub fn new(cfg: &TextureConfig, seed: u64, grid: &HeightGrid) -> Self {
        let seeds: [u32; 8] = std::array::from_fn(|k| noise_seed(seed, 100 + k as u64));
        // The threshold is the (1 − cover) quantile of the algae field, measured on a sample of it, so the
        // configured cover holds whatever the noise's distribution.
        let mut sample: Vec<f32> = (0..4096)
            .map(|k| {
                let (x, y) = ((k % 64) as f64 * 0.37, (k / 64) as f64 * 0.41);
                fbm(x, y, ALGAE_WAVELENGTH_M, 3, 0.5, 0.0, seeds[6])
            })
            .collect();
        sample.sort_by(f32::total_cmp);
        let q = ((1.0 - cfg.algae_cover) * (sample.len() - 1) as f64).round() as usize;
        let thr = if cfg.algae_cover <= 0.0 {
            f32::INFINITY
        } else {
            sample[q]
        };
        let (ni, nj) = (grid.ni, grid.nj);
        let n = ni * nj;
        let (mut sed_base, mut rock_base, mut algae) = (vec![0u16; n], vec![0u16; n], vec![0u8; n]);
        let to16 = |a: f32| (a.clamp(0.0, 1.0) * 65535.0).round() as u16;
        sed_base
            .par_chunks_mut(nj)
            .zip(rock_base.par_chunks_mut(nj))
            .zip(algae.par_chunks_mut(nj))
            .enumerate()
            .for_each(|(i, ((sr, rr), ar))| {
                let x = grid.x0 + i as f64 * grid.cell;
                for j in 0..nj {
                    let y = grid.y0 + j as f64 * grid.cell;
                    let patch = fbm(x, y, 0.7, 2, 0.5, 0.0, seeds[1]);
                    sr[j] = to16(cfg.sediment_albedo as f32 * (1.0 + 0.25 * patch));
                    let mottle = fbm(x, y, 0.25, 3, 0.55, 0.0, seeds[4]);
                    rr[j] = to16(cfg.rock_albedo as f32 * (1.0 + 0.3 * mottle));
                    if thr.is_finite() {
                        let al = fbm(x, y, ALGAE_WAVELENGTH_M, 3, 0.5, 0.0, seeds[6]);
                        ar[j] = (255.0 * smoothstep(thr - 0.05, thr + 0.05, al)).round() as u8;
                    }
                }
            });
        Self {
            cfg: cfg.clone(),
            seeds,
            sed_base,
            rock_base,
            algae,
        }
    }

    /// The fine layers at footprint `fp` (m), ready to evaluate many points (see [`TextureScan`]).
    pub fn scan(&self, fp: f32) -> TextureScan<'_> {
        let s = &self.seeds;
        TextureScan {
            tex: self,
            rock_edge: Fbm::new(0.04, 3, 0.5, fp, s[0]),
            grain: Fbm::new(0.006, 3, 0.7, fp, s[2]),
            speck: Lattice::new(0.004, 0.004, s[3]),
            speck_w: band_weight(0.004, fp),
            fine: Fbm::new(0.012, 3, 0.6, fp, s[5]),
            crack: Lattice::new(0.3, 0.3, s[7]),
            crack_w: band_weight(0.006, fp),
            fibre: Lattice::new(0.012, 0.004, s[3] ^ 0x5bd1),
            fibre_w: band_weight(0.008, fp),
        }
    }
}

/// The procedural albedo at one footprint, evaluated point by point. Each noise layer keeps the corner
/// gradients of its last lattice cell, so a scan line (the rows of an orthophoto or of a texture cache
/// tile) runs several times faster than independent queries, with exactly the same values.
pub struct TextureScan<'a> {
    tex: &'a ProceduralTexture,
    rock_edge: Fbm,
    grain: Fbm,
    speck: Lattice,
    speck_w: f32,
    fine: Fbm,
    crack: Lattice,
    crack_w: f32,
    fibre: Lattice,
    fibre_w: f32,
}

impl TextureScan<'_> {
    /// Albedo at (x, y).
    #[inline]
    pub fn albedo(&mut self, grid: &HeightGrid, x: f64, y: f64) -> f32 {
        let tex = self.tex;
        let t = &tex.cfg;
        let (k, fs, fr) = grid.cell_of(x, y);
        let nj = grid.nj;
        let w = [(1.0 - fs) * (1.0 - fr), fs * (1.0 - fr), (1.0 - fs) * fr, fs * fr];
        let idx = [k, k + nj, k + 1, k + nj + 1];
        let lerp16 =
            |v: &[u16]| -> f32 { (0..4).map(|q| w[q] * v[idx[q]] as f32).sum::<f32>() * (1.0 / 65535.0) };
        // The rock cover through the same cell and weights (one lookup of the cell, not two).
        let rock0 = if grid.rock.is_empty() {
            0.0
        } else {
            (0..4).map(|q| w[q] * grid.rock[idx[q]] as f32).sum::<f32>() * (1.0 / 255.0)
        };
        let rock = if rock0 > 0.0 {
            smoothstep(0.3, 0.7, rock0 + 0.25 * self.rock_edge.at(x, y))
        } else {
            0.0
        };
        let mut a = 0.0;
        if rock < 1.0 {
            let grain = self.grain.at(x, y);
            // Sparse bright specks: shell fragments and quartz grains of ~2 mm.
            let speck = if self.speck_w > 0.0 {
                smoothstep(0.55, 0.8, self.speck.at(x, y)) * self.speck_w
            } else {
                0.0
            };
            a = lerp16(&tex.sed_base) * (1.0 + 1.6 * t.grain_contrast as f32 * grain) + 0.25 * speck;
        }
        if rock > 0.0 {
            let fine = self.fine.at(x, y);
            // Thin cracks along the zero lines of a noise field, only where a second field allows.
            let crack = if self.crack_w > 0.0 {
                let ridge = self.crack.at(x, y).abs();
                (1.0 - smoothstep(0.0, 0.03, ridge)) * self.crack_w
            } else {
                0.0
            };
            let rk = lerp16(&tex.rock_base) * (1.0 + 0.25 * fine) * (1.0 - 0.45 * crack);
            a += rock * (rk - a);
        }
        let m = (0..4).map(|q| w[q] * tex.algae[idx[q]] as f32).sum::<f32>() * (1.0 / 255.0);
        if m > 0.0 {
            let fib = if self.fibre_w > 0.0 {
                self.fibre.at(x, y) * self.fibre_w
            } else {
                0.0
            };
            let tex = t.algae_darkening as f32 * (1.0 + 0.3 * fib);
            a += 0.9 * m * (a * tex - a);
        }
        a.clamp(0.01, 0.95)
    }
}

/// Wavelength of the algae patch field, m.
const ALGAE_WAVELENGTH_M: f32 = 0.6;
