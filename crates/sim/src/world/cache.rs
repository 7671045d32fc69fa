//! A lazily filled mip pyramid of the procedural albedo, for the camera.
//!
//! The procedural texture costs a few hundred nanoseconds a query, and a dive asks for it half a million
//! times an image while each patch of bottom is seen in five to ten images. So the camera reads the
//! albedo from a pyramid of texels instead: level `l` holds the exact procedural albedo (mussels included)
//! at spacing `h·2^l`, band-limited to that spacing (footprint = spacing, which drops every component
//! finer than the level can carry), and a query of footprint `fp` blends bilinear samples of the two
//! levels around it — the trilinear filtering of every real-time renderer. Tiles of 64 × 64 texels are
//! computed the first time a ray lands in them, each with one scan over its rows (see
//! `procedural::TextureScan`), so the cost follows the area the dive sees, not the area modelled.
//!
//! Determinism: a texel is a pure function of (level, row, column). Which thread fills a tile, in which
//! order, or whether a tile is kept at all (past the memory budget texels are computed on the fly and
//! dropped) changes the time a query takes, never its value.

use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};

use super::Seabed;

/// Texel intervals per tile side; a tile stores (TILE + 1)² texels so a bilinear sample never straddles
/// two tiles.
const TILE: usize = 64;
/// Coarsest texel spacing kept, m (beyond it a pixel's footprint is clamped to it).
const COARSEST_M: f64 = 0.07;

struct Level {
    texel_m: f64,
    /// 1 / texel_m.
    inv_texel: f64,
    /// Texels along north and east (nodes, from the area's south-west corner).
    ni: usize,
    nj: usize,
    /// Tiles along east.
    tiles_j: usize,
    /// The last node's and the last cell's index along north and east (ni − 1, ni − 2, …), for the
    /// lookups' clamping.
    last_node_i: f64,
    last_node_j: f64,
    last_cell_i: i32,
    last_cell_j: i32,
    tiles: Vec<OnceLock<Box<[u16]>>>,
}

/// The pyramid (see the module doc).
pub struct AlbedoCache {
    x0: f64,
    y0: f64,
    north_len_m: f64,
    east_len_m: f64,
    levels: Vec<Level>,
    budget_bytes: usize,
    used_bytes: AtomicUsize,
}

impl std::fmt::Debug for AlbedoCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AlbedoCache")
            .field("texel_m", &self.levels.first().map(|l| l.texel_m))
            .field("levels", &self.levels.len())
            .field("used_bytes", &self.used_bytes.load(Ordering::Relaxed))
            .field("budget_bytes", &self.budget_bytes)
            .finish()
    }
}

impl Clone for AlbedoCache {
    /// A clone starts empty: the texels are a pure function of the bottom, so nothing is lost.
    fn clone(&self) -> Self {
        Self::new(
            self.x0,
            self.y0,
            self.north_len_m,
            self.east_len_m,
            self.levels[0].texel_m,
            self.budget_bytes,
        )
    }
}

impl AlbedoCache {
    /// An empty pyramid over the rectangle from (x0, y0) spanning `north_len_m` × `east_len_m`, finest
    /// spacing `texel_m`, keeping at most `budget_bytes` of texels.
    pub fn new(
        x0: f64,
        y0: f64,
        north_len_m: f64,
        east_len_m: f64,
        texel_m: f64,
        budget_bytes: usize,
    ) -> Self {
        let mut levels = Vec::new();
        let mut h = texel_m;
        loop {
            let ni = (north_len_m / h).ceil() as usize + 2;
            let nj = (east_len_m / h).ceil() as usize + 2;
            let (ti, tj) = ((ni - 1).div_ceil(TILE), (nj - 1).div_ceil(TILE));
            levels.push(Level {
                texel_m: h,
                inv_texel: 1.0 / h,
                ni,
                nj,
                tiles_j: tj,
                last_node_i: (ni - 1) as f64,
                last_node_j: (nj - 1) as f64,
                last_cell_i: (ni - 2) as i32,
                last_cell_j: (nj - 2) as i32,
                tiles: (0..ti * tj).map(|_| OnceLock::new()).collect(),
            });
            if h * 2.0 > COARSEST_M || (ti == 1 && tj == 1) {
                break;
            }
            h *= 2.0;
        }
        Self {
            x0,
            y0,
            north_len_m,
            east_len_m,
            levels,
            budget_bytes,
            used_bytes: AtomicUsize::new(0),
        }
    }

    /// Bytes of texels held.
    pub fn used_bytes(&self) -> usize {
        self.used_bytes.load(Ordering::Relaxed)
    }

    /// The albedo at (x, y) through a footprint `fp` (m), for `seabed` (the bottom this cache was made
    /// for).
    #[inline]
    pub fn sample(&self, seabed: &Seabed, x: f64, y: f64, fp: f64) -> f32 {
        let ratio = fp * self.levels[0].inv_texel;
        if ratio <= 1.0 {
            return self.bilinear(seabed, 0, x, y);
        }
        // Level k below the footprint and the blend towards k + 1, linear in the footprint inside the
        // octave: k from the float's exponent, not a log2 call.
        let k = ((ratio.to_bits() >> 52) as i64 - 1023) as usize;
        let top = self.levels.len() - 1;
        if k >= top {
            return self.bilinear(seabed, top, x, y);
        }
        let t = (ratio / (1u64 << k) as f64 - 1.0) as f32;
        let a = self.bilinear(seabed, k, x, y);
        let b = self.bilinear(seabed, k + 1, x, y);
        a + t * (b - a)
    }

    #[inline]
    fn bilinear(&self, seabed: &Seabed, l: usize, x: f64, y: f64) -> f32 {
        let lv = &self.levels[l];
        let inv = lv.inv_texel;
        // `max`/`min` rather than `clamp` drop a NaN to 0; the cell index through i32, whose conversions
        // are single instructions (f64 ↔ usize are a dozen each on x86-64, and this runs twice a pixel).
        let gi = ((x - self.x0) * inv).max(0.0).min(lv.last_node_i);
        let gj = ((y - self.y0) * inv).max(0.0).min(lv.last_node_j);
        let (ci, cj) = ((gi as i32).min(lv.last_cell_i), (gj as i32).min(lv.last_cell_j));
        let (s, r) = ((gi - ci as f64) as f32, (gj - cj as f64) as f32);
        let (i, j) = (ci as usize, cj as usize);
        let (ti, tj) = (i / TILE, j / TILE);
        let (li, lj) = (i - ti * TILE, j - tj * TILE);
        let slot = &lv.tiles[ti * lv.tiles_j + tj];
        let tile = match slot.get() {
            Some(t) => t,
            None => match self.fill(seabed, l, ti, tj) {
                Some(t) => t,
                None => {
                    // Over budget: the same texels, computed for this query only.
                    let v = |di: usize, dj: usize| self.texel(seabed, l, i + di, j + dj);
                    return lerp2(v(0, 0), v(1, 0), v(0, 1), v(1, 1), s, r);
                }
            },
        };
        let n = TILE + 1;
        let k = li * n + lj;
        let q = |k: usize| tile[k] as f32 * (1.0 / 65535.0);
        lerp2(q(k), q(k + n), q(k + 1), q(k + n + 1), s, r)
    }

    /// Computes tile (ti, tj) of level l and keeps it, unless the budget is spent.
    #[cold]
    fn fill(&self, seabed: &Seabed, l: usize, ti: usize, tj: usize) -> Option<&[u16]> {
        let lv = &self.levels[l];
        let slot = &lv.tiles[ti * lv.tiles_j + tj];
        let n = TILE + 1;
        let bytes = n * n * std::mem::size_of::<u16>();
        if self.used_bytes.fetch_add(bytes, Ordering::Relaxed) + bytes > self.budget_bytes {
            self.used_bytes.fetch_sub(bytes, Ordering::Relaxed);
            return slot.get().map(|t| &t[..]);
        }
        let mut filled_here = false;
        let tile = slot.get_or_init(|| {
            filled_here = true;
            let mut scan = seabed.albedo_scan(lv.texel_m);
            let mut v = vec![0u16; n * n];
            for di in 0..n {
                let i = (ti * TILE + di).min(lv.ni - 1);
                for dj in 0..n {
                    let j = (tj * TILE + dj).min(lv.nj - 1);
                    let (x, y) = self.texel_xy(l, i, j);
                    v[di * n + dj] = quantise(scan.at(x, y));
                }
            }
            v.into_boxed_slice()
        });
        if !filled_here {
            // Another thread filled it first: give the bytes back.
            self.used_bytes.fetch_sub(bytes, Ordering::Relaxed);
        }
        Some(&tile[..])
    }

    /// The position of texel (i, j) of level l.
    #[inline]
    fn texel_xy(&self, l: usize, i: usize, j: usize) -> (f64, f64) {
        let h = self.levels[l].texel_m;
        (self.x0 + i as f64 * h, self.y0 + j as f64 * h)
    }

    /// Texel (i, j) of level l computed on its own (the value a tile holds).
    fn texel(&self, seabed: &Seabed, l: usize, i: usize, j: usize) -> f32 {
        let lv = &self.levels[l];
        let (x, y) = self.texel_xy(l, i.min(lv.ni - 1), j.min(lv.nj - 1));
        quantise(seabed.albedo_scan(lv.texel_m).at(x, y)) as f32 * (1.0 / 65535.0)
    }
}

#[inline]
fn quantise(a: f64) -> u16 {
    // Half-up by truncation of a non-negative value (`round` is a library call on baseline x86-64).
    (a.clamp(0.0, 1.0) * 65535.0 + 0.5) as u16
}

/// Bilinear blend of the corners (0,0), (1,0), (0,1), (1,1) at offsets s (first index), r (second).
#[inline]
fn lerp2(v00: f32, v10: f32, v01: f32, v11: f32, s: f32, r: f32) -> f32 {
    let a = v00 + s * (v10 - v00);
    let b = v01 + s * (v11 - v01);
    a + r * (b - a)
}
