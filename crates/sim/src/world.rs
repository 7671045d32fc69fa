//! The seabed: relief, albedo texture and zebra-mussel colonies, the ground truth every simulated image
//! and the truth orthophoto are drawn from (issue 3 item 1; the Mequinenza bottom of paper §6: "un fondo
//! muy escarpado con muchas rocas", visibility 40–80 cm, mussel colonies to be counted in the mosaic).
//!
//! Key decision: the relief is cached, the fine texture is not. Depth lives on a regular grid (1 cm
//! nodes by default; with the texture's broad layers 10 bytes a node, 90 MB for 30 × 30 m) because ray
//! casting needs thousands of exact, cheap lookups per image and a min/max hierarchy to skip the water
//! column; relief finer than a centimetre does not move a pixel at 1–2 m range. The albedo, which must be
//! sharp to a millimetre (the mosaic is judged at 1 mm/px and a mussel is 1–3 cm), is a procedural
//! function evaluated on demand (only its layers of 3 cm and longer are cached on the relief nodes), and
//! it is band-limited by construction: every query carries the pixel footprint and every layer drops the
//! octaves finer than it, which is what makes a far or oblique view average the grain instead of
//! aliasing it. A user's orthophoto takes the texture's place through a mip pyramid, with the same
//! footprint contract.

mod cache;
mod grid;
mod noise;
mod procedural;
mod raster;
mod truth;

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

pub use grid::RayHit;
pub use raster::{AlbedoRaster, HeightRaster, OrthophotoSpec};
pub use truth::{OrthoView, OrthophotoInfo};

use grid::HeightGrid;

/// A rectangle of {W}, NED metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Area {
    /// Southern edge (smallest north), m.
    pub north_min_m: f64,
    /// Western edge (smallest east), m.
    pub east_min_m: f64,
    /// Extent along north, m.
    pub north_len_m: f64,
    /// Extent along east, m.
    pub east_len_m: f64,
}

impl Area {
    /// The area centred on (north, east) with the given extents.
    pub fn centred(north_m: f64, east_m: f64, north_len_m: f64, east_len_m: f64) -> Self {
        Self {
            north_min_m: north_m - north_len_m / 2.0,
            east_min_m: east_m - east_len_m / 2.0,
            north_len_m,
            east_len_m,
        }
    }

    /// True when (x, y) lies inside.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.north_min_m
            && x <= self.north_min_m + self.north_len_m
            && y >= self.east_min_m
            && y <= self.east_min_m + self.east_len_m
    }
}

/// How the procedural bottom is built. Every field has a default; a TOML `[world]` section may set any
/// subset. The defaults describe Mequinenza (paper §6): 25 m deep, rocky, boulders and ledges of up to
/// ~0.5 m on silty sediment, algae, mussel colonies on the rocks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SeabedConfig {
    /// The modelled rectangle; rays leaving it see open water. Default 30 × 30 m centred on the origin.
    pub area: Area,
    /// Relief grid spacing, m. Default 0.01 (a pixel at 1 m range is ~1.5 mm, so finer relief moves
    /// nothing; memory is 10 bytes per node).
    pub cell_m: f64,
    /// Mean depth of the bottom, m (NED z). Default 25 (inspections were at 20–30 m, paper §6).
    pub base_depth_m: f64,
    /// Relief.
    pub relief: ReliefConfig,
    /// Albedo texture.
    pub texture: TextureConfig,
    /// Zebra-mussel colonies.
    pub mussels: MusselConfig,
    /// Finest texel of the camera's albedo cache, m. Default 0.0005: a pixel of the downward camera
    /// covers 0.68 mm of bottom from the survey's 0.45 m. A 0.7 mm texel was tried: the 600 s mequinenza
    /// dive was no faster (87.9 s against 88.0 s wall; 239 MB against 362 MB peak) and the images were
    /// measurably poorer for the mosaic: on the demo, geometry against truth 15.6 px RMS instead of 13.9,
    /// pairwise transfer error 1.67 px instead of 1.54 (the trilinear blend then leans on the 1.4 mm
    /// level at the image edges).
    pub cache_texel_m: f64,
    /// Memory the camera's albedo cache may hold, MiB. Default 2048 (a 6 × 3 m survey uses ~300);
    /// beyond it texels are recomputed per query: slower, same pictures.
    pub cache_memory_mib: f64,
}

/// Relief of the procedural bottom.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReliefConfig {
    /// Amplitude of the broad undulation of the bottom, m. Default 0.12.
    pub undulation_m: f64,
    /// Wavelength of that undulation, m. Default 4.
    pub undulation_wavelength_m: f64,
    /// Half-height of sediment ripples, m. Default 0.008 (current ripples in silt and fine sand).
    pub ripple_m: f64,
    /// Ripple wavelength, m. Default 0.12.
    pub ripple_wavelength_m: f64,
    /// Direction of ripple crests, degrees clockwise from north. Default 30.
    pub ripple_crest_deg: f64,
    /// Boulders per square metre. Default 0.8.
    pub boulders_per_m2: f64,
    /// Boulder radius range, m; sizes follow a power law p(r) ∝ r⁻² (many small, few large). Default [0.06, 0.6].
    pub boulder_radius_m: [f64; 2],
    /// Tallest boulder or ledge, m. Default 0.5 (paper §6: rocks large relative to the robot).
    pub max_height_m: f64,
    /// Tabular rock ledges per 100 m². Default 6.
    pub ledges_per_100m2: f64,
    /// Roughness of rock surfaces, m (standard amplitude). Default 0.006.
    pub rock_roughness_m: f64,
}

/// Albedo of the procedural bottom (B/W camera: one reflectance in 0..1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TextureConfig {
    /// Mean albedo of the sediment. Default 0.30 (grey silt).
    pub sediment_albedo: f64,
    /// Mean albedo of bare rock. Default 0.48 (limestone, Mequinenza lies on Tertiary limestones and marls).
    pub rock_albedo: f64,
    /// Relative strength of the sediment grain (mm scale). Default 0.25.
    pub grain_contrast: f64,
    /// Fraction of the bottom covered by algae / biofilm patches. Default 0.12.
    pub algae_cover: f64,
    /// Albedo multiplier under algae. Default 0.7.
    pub algae_darkening: f64,
}

/// Zebra-mussel (Dreissena polymorpha) colonies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MusselConfig {
    /// Colonies per square metre. Default 0.4.
    pub colonies_per_m2: f64,
    /// Mussels per colony (uniform range). Default [10, 80].
    pub per_colony: [u32; 2],
    /// Radius of a colony, m (uniform range). Default [0.04, 0.18].
    pub colony_radius_m: [f64; 2],
    /// Shell length, m (uniform range). Default [0.01, 0.03] (adults 1–3 cm).
    pub diameter_m: [f64; 2],
    /// Preference for hard substrate: the probability of keeping a colony on sediment, relative to 1 on
    /// rock. Default 0.15 (zebra mussels attach to hard surfaces).
    pub on_sediment: f64,
    /// Shell albedo (the dark part of the shell). Default 0.07.
    pub shell_albedo: f64,
}

impl Default for SeabedConfig {
    fn default() -> Self {
        Self {
            area: Area::centred(0.0, 0.0, 30.0, 30.0),
            cell_m: 0.01,
            base_depth_m: 25.0,
            relief: ReliefConfig::default(),
            texture: TextureConfig::default(),
            mussels: MusselConfig::default(),
            cache_texel_m: 0.0005,
            cache_memory_mib: 2048.0,
        }
    }
}

impl Default for ReliefConfig {
    fn default() -> Self {
        Self {
            undulation_m: 0.12,
            undulation_wavelength_m: 4.0,
            ripple_m: 0.008,
            ripple_wavelength_m: 0.12,
            ripple_crest_deg: 30.0,
            boulders_per_m2: 0.8,
            boulder_radius_m: [0.06, 0.6],
            max_height_m: 0.5,
            ledges_per_100m2: 6.0,
            rock_roughness_m: 0.006,
        }
    }
}

impl Default for TextureConfig {
    fn default() -> Self {
        Self {
            sediment_albedo: 0.30,
            rock_albedo: 0.48,
            grain_contrast: 0.25,
            algae_cover: 0.12,
            algae_darkening: 0.7,
        }
    }
}

impl Default for MusselConfig {
    fn default() -> Self {
        Self {
            colonies_per_m2: 0.4,
            per_colony: [10, 80],
            colony_radius_m: [0.04, 0.18],
            diameter_m: [0.01, 0.03],
            on_sediment: 0.15,
            shell_albedo: 0.07,
        }
    }
}

impl SeabedConfig {
    /// The rocky, mussel-covered bottom of Mequinenza (the default).
    pub fn mequinenza() -> Self {
        Self::default()
    }

    /// Gentle relief, few rocks and mussels: the easy case.
    pub fn clear() -> Self {
        Self {
            relief: ReliefConfig {
                undulation_m: 0.06,
                boulders_per_m2: 0.03,
                boulder_radius_m: [0.05, 0.25],
                max_height_m: 0.15,
                ledges_per_100m2: 0.0,
                ..ReliefConfig::default()
            },
            mussels: MusselConfig {
                colonies_per_m2: 0.1,
                ..MusselConfig::default()
            },
            ..Self::default()
        }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), WorldError> {
        let bad = |field: &'static str, reason: &str| {
            Err(WorldError::Config {
                field,
                reason: reason.to_string(),
            })
        };
        let finite_pos = |v: f64| v.is_finite() && v > 0.0;
        let finite_nonneg = |v: f64| v.is_finite() && v >= 0.0;
        let a = &self.area;
        if !(a.north_min_m.is_finite() && a.east_min_m.is_finite()) {
            return bad("area", "corner must be finite");
        }
        if !finite_pos(a.north_len_m) || !finite_pos(a.east_len_m) {
            return bad("area", "extents must be positive");
        }
        if !finite_pos(self.cell_m) {
            return bad("cell_m", "must be positive");
        }
        if !self.base_depth_m.is_finite() {
            return bad("base_depth_m", "must be finite");
        }
        if !(finite_pos(self.cache_texel_m) && self.cache_texel_m <= 0.05) {
            return bad("cache_texel_m", "must be in (0, 0.05]");
        }
        if !finite_nonneg(self.cache_memory_mib) {
            return bad("cache_memory_mib", "must be finite and non-negative");
        }
        let r = &self.relief;
        for (f, v) in [
            ("relief.undulation_m", r.undulation_m),
            ("relief.ripple_m", r.ripple_m),
            ("relief.boulders_per_m2", r.boulders_per_m2),
            ("relief.max_height_m", r.max_height_m),
            ("relief.ledges_per_100m2", r.ledges_per_100m2),
            ("relief.rock_roughness_m", r.rock_roughness_m),
        ] {
            if !finite_nonneg(v) {
                return bad(f, "must be finite and non-negative");
            }
        }
        for (f, v) in [
            ("relief.undulation_wavelength_m", r.undulation_wavelength_m),
            ("relief.ripple_wavelength_m", r.ripple_wavelength_m),
        ] {
            if !finite_pos(v) {
                return bad(f, "must be positive");
            }
        }
        if !r.ripple_crest_deg.is_finite() {
            return bad("relief.ripple_crest_deg", "must be finite");
        }
        let range = |f: &'static str, v: [f64; 2], min_pos: bool| {
            if !(v[0].is_finite()
                && v[1].is_finite()
                && v[0] <= v[1]
                && (v[0] > 0.0 || (!min_pos && v[0] >= 0.0)))
            {
                return Err(WorldError::Config {
                    field: f,
                    reason: format!("{v:?} is not a range [min ≤ max] of positive values"),
                });
            }
            Ok(())
        };
        range("relief.boulder_radius_m", r.boulder_radius_m, true)?;
        let t = &self.texture;
        for (f, v) in [
            ("texture.sediment_albedo", t.sediment_albedo),
            ("texture.rock_albedo", t.rock_albedo),
            ("texture.grain_contrast", t.grain_contrast),
            ("texture.algae_cover", t.algae_cover),
            ("texture.algae_darkening", t.algae_darkening),
        ] {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                return bad(f, "must be in [0, 1]");
            }
        }
        let m = &self.mussels;
        if !finite_nonneg(m.colonies_per_m2) {
            return bad("mussels.colonies_per_m2", "must be finite and non-negative");
        }
        if m.per_colony[0] > m.per_colony[1] {
            return bad("mussels.per_colony", "min must not exceed max");
        }
        range("mussels.colony_radius_m", m.colony_radius_m, true)?;
        range("mussels.diameter_m", m.diameter_m, true)?;
        if !(m.on_sediment.is_finite() && (0.0..=1.0).contains(&m.on_sediment)) {
            return bad("mussels.on_sediment", "must be in [0, 1]");
        }
        if !(m.shell_albedo.is_finite() && (0.0..=1.0).contains(&m.shell_albedo)) {
            return bad("mussels.shell_albedo", "must be in [0, 1]");
        }
        let nodes = (a.north_len_m / self.cell_m + 2.0) * (a.east_len_m / self.cell_m + 2.0);
        if nodes > MAX_NODES as f64 {
            return Err(WorldError::TooLarge {
                nodes: nodes as u64,
                max: MAX_NODES as u64,
            });
        }
        Ok(())
    }
}

/// Largest relief grid we build (about 1.5 GB at 5 bytes a node would be unwise on the target machines).
pub const MAX_NODES: usize = 120_000_000;

/// One zebra mussel of the truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Mussel {
    /// North of the shell centre in {W}, m.
    pub x: f64,
    /// East of the shell centre in {W}, m.
    pub y: f64,
    /// Depth of the bottom under it (NED z), m.
    pub z: f64,
    /// Shell length, m.
    pub diameter_m: f64,
    /// Direction of the shell's long axis, radians clockwise from north.
    pub heading_rad: f64,
}

/// Why a seabed could not be built or written.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// A configuration field is out of range.
    #[error("seabed config: field `{field}`: {reason}")]
    Config {
        /// The field, dotted path inside the world section.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The relief grid would be too large.
    #[error(
        "seabed config: area / cell_m gives {nodes} relief nodes, more than {max}; use a coarser cell_m or a smaller area"
    )]
    TooLarge {
        /// Nodes asked for.
        nodes: u64,
        /// The limit.
        max: u64,
    },
    /// An image could not be read or written.
    #[error("{path}: {source}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The decoder's or encoder's error.
        source: image::ImageError,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// An input raster is unusable (wrong size, pixel format, values).
    #[error("{path}: {reason}")]
    Raster {
        /// The file (or `<memory>`).
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A file of the dive folder could not be written (boxed: it names file, line and field, and
    /// would make every `Result` of the seabed as large).
    #[error(transparent)]
    Folder(Box<dive_io::FolderError>),
}

impl From<dive_io::FolderError> for WorldError {
    fn from(e: dive_io::FolderError) -> Self {
        WorldError::Folder(Box::new(e))
    }
}

/// The bottom: relief, albedo and the mussels that are on it.
#[derive(Debug, Clone)]
pub struct Seabed {
    grid: HeightGrid,
    texture: Texture,
    mussels: Vec<Mussel>,
    index: procedural::MusselIndex,
    shell_albedo: f32,
    /// The camera's pyramid of the procedural albedo (none for an orthophoto, which is one already).
    cache: Option<cache::AlbedoCache>,
}

#[derive(Debug, Clone)]
enum Texture {
    Procedural(procedural::ProceduralTexture),
    Raster(raster::MipAlbedo),
}

impl Seabed {
    /// Builds the procedural bottom of `cfg`, the same for the same seed (ChaCha8 streams, one per layer).
    pub fn generate(cfg: &SeabedConfig, seed: u64) -> Result<Self, WorldError> {
        cfg.validate()?;
        let grid = procedural::relief(cfg, seed);
        let mussels = procedural::place_mussels(cfg, &grid, seed);
        let index = procedural::MusselIndex::new(&mussels, &cfg.area);
        let texture = Texture::Procedural(procedural::ProceduralTexture::new(&cfg.texture, seed, &grid));
        let cache = cache::AlbedoCache::new(
            grid.x0,
            grid.y0,
            grid.x1() - grid.x0,
            grid.y1() - grid.y0,
            cfg.cache_texel_m,
            (cfg.cache_memory_mib * 1024.0 * 1024.0) as usize,
        );
        Ok(Self {
            grid,
            texture,
            mussels,
            index,
            shell_albedo: cfg.mussels.shell_albedo as f32,
            cache: Some(cache),
        })
    }

    /// A bottom from a user's orthophoto (8/16-bit grey or colour PNG/TIFF; colour is converted to luma)
    /// and optional height map; no mussel truth.
    pub fn from_orthophoto(spec: &OrthophotoSpec) -> Result<Self, WorldError> {
        let (albedo, height) = raster::load(spec)?;
        Self::from_rasters(albedo, height, spec.bottom_depth_m)
    }

    /// A bottom from in-memory rasters: the albedo, and the depth map (flat at `bottom_depth_m` without one).
    pub fn from_rasters(
        albedo: AlbedoRaster,
        height: Option<HeightRaster>,
        bottom_depth_m: f64,
    ) -> Result<Self, WorldError> {
        let grid = raster::grid_from(&albedo, height.as_ref(), bottom_depth_m)?;
        let area = Area {
            north_min_m: grid.x0,
            east_min_m: grid.y0,
            north_len_m: grid.x1() - grid.x0,
            east_len_m: grid.y1() - grid.y0,
        };
        let texture = Texture::Raster(raster::MipAlbedo::new(albedo)?);
        Ok(Self {
            grid,
            texture,
            mussels: Vec::new(),
            index: procedural::MusselIndex::new(&[], &area),
            shell_albedo: 0.0,
            cache: None,
        })
    }

    /// This bottom with `mussels` on it instead of its own (a user's orthophoto has none; a test places
    /// its own), drawn with albedo `shell_albedo`. Each shell's `z` is taken from the relief under it.
    pub fn with_mussels(mut self, mut mussels: Vec<Mussel>, shell_albedo: f32) -> Self {
        for m in &mut mussels {
            m.z = self.grid.depth_at(m.x, m.y);
        }
        self.index = procedural::MusselIndex::new(&mussels, &self.area());
        self.mussels = mussels;
        self.shell_albedo = shell_albedo;
        self
    }

    /// The modelled rectangle.
    pub fn area(&self) -> Area {
        let g = &self.grid;
        Area {
            north_min_m: g.x0,
            east_min_m: g.y0,
            north_len_m: g.x1() - g.x0,
            east_len_m: g.y1() - g.y0,
        }
    }

    /// (shallowest, deepest) point of the bottom, NED z, m.
    pub fn depth_range(&self) -> (f64, f64) {
        self.grid.depth_range()
    }

    /// Depth of the bottom at (x, y) (NED z, positive down), m; outside the area, the nearest edge's.
    pub fn height_at(&self, x: f64, y: f64) -> f64 {
        self.grid.depth_at(x, y)
    }

    /// Unit normal of the bottom at (x, y), pointing up into the water (negative z).
    pub fn normal_at(&self, x: f64, y: f64) -> Vector3<f64> {
        self.grid.normal_at(x, y)
    }

    /// Albedo at (x, y) in [0, 1], at the texture's finest detail (0.5 mm).
    pub fn albedo_at(&self, x: f64, y: f64) -> f64 {
        self.albedo_filtered(x, y, 0.0005)
    }

    /// Albedo at (x, y) as seen through a pixel whose footprint on the bottom is `footprint_m` across:
    /// detail finer than twice the footprint is averaged out, so sampling at that spacing does not alias.
    /// Exact (the truth); many queries at one footprint go faster through [`Self::albedo_scan`].
    pub fn albedo_filtered(&self, x: f64, y: f64, footprint_m: f64) -> f64 {
        self.albedo_scan(footprint_m).at(x, y)
    }

    /// The exact albedo at one footprint, for many points (orthophoto rows, cache tiles): the same values
    /// as [`Self::albedo_filtered`], several times faster along a scan line.
    pub fn albedo_scan(&self, footprint_m: f64) -> AlbedoScan<'_> {
        let fp = footprint_m.max(1e-5) as f32;
        let texture = match &self.texture {
            Texture::Procedural(t) => ScanTexture::Procedural(t.scan(fp)),
            Texture::Raster(r) => ScanTexture::Raster(r),
        };
        AlbedoScan {
            seabed: self,
            fp,
            texture,
        }
    }

    /// The albedo the camera sees at (x, y) through a footprint `footprint_m`: trilinear in a pyramid of
    /// the exact albedo, filled lazily (see `world::cache`); within a grey level or two of
    /// [`Self::albedo_filtered`] and many times cheaper once the patch has been seen. Deterministic.
    #[inline]
    pub fn albedo_sampled(&self, x: f64, y: f64, footprint_m: f64) -> f64 {
        match &self.cache {
            Some(c) => c.sample(self, x, y, footprint_m) as f64,
            None => self.albedo_filtered(x, y, footprint_m),
        }
    }

    /// Bytes the camera's albedo cache holds now.
    pub fn albedo_cache_bytes(&self) -> usize {
        self.cache.as_ref().map_or(0, |c| c.used_bytes())
    }

    /// The mussels, in {W}.
    pub fn mussels(&self) -> &[Mussel] {
        &self.mussels
    }

    /// Fraction of rock at (x, y) in [0, 1] (0 for an orthophoto bottom).
    pub fn rock_cover_at(&self, x: f64, y: f64) -> f64 {
        self.grid.rock_at(x, y) as f64
    }

    /// The first point where `origin + t·dir`, 0 ≤ t ≤ t_max, meets the bottom (exact against the bilinear
    /// relief; no step size to tune). `dir` need not be unit, t is in its units.
    pub fn intersect_ray(&self, origin: &Vector3<f64>, dir: &Vector3<f64>, t_max: f64) -> Option<RayHit> {
        self.grid.intersect(origin, dir, t_max)
    }

    /// [`Self::intersect_ray`] for a ray that meets nothing before `t_lo` (the same hit, found faster).
    pub fn intersect_ray_after(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        t_lo: f64,
        t_max: f64,
    ) -> Option<RayHit> {
        self.grid.intersect_after(origin, dir, t_lo, t_max)
    }

    /// Depths between which every ray of a downward bundle from `origin` with horizontal slopes
    /// (dx/dz, dy/dz) in `slope_x` × `slope_y` first meets the bottom (see [`HeightGrid::bundle_bounds`]).
    pub fn bundle_depth_bounds(
        &self,
        origin: &Vector3<f64>,
        slope_x: [f64; 2],
        slope_y: [f64; 2],
    ) -> Option<(f64, f64)> {
        self.grid.bundle_bounds(origin, slope_x, slope_y)
    }

    /// The albedo over `view`, north up, as an 8-bit image (value = round(255·albedo)).
    pub fn orthophoto(&self, view: &OrthoView) -> image::GrayImage {
        truth::orthophoto(self, view)
    }

    /// Writes `truth/orthophoto.png`, `truth/orthophoto.json` (its geometry) and `truth/targets.csv`
    /// (`x,y,z,diameter_m` of the mussels inside the view) under `dir`.
    pub fn write_truth(&self, dir: &Path, view: &OrthoView) -> Result<OrthophotoInfo, WorldError> {
        truth::write(self, dir, view)
    }
}

/// The exact albedo at one footprint, point after point (from [`Seabed::albedo_scan`]).
pub struct AlbedoScan<'a> {
    seabed: &'a Seabed,
    fp: f32,
    texture: ScanTexture<'a>,
}

// A scan lives on the stack of one loop; boxing the large variant would allocate on every pointwise query.
#[allow(clippy::large_enum_variant)]
enum ScanTexture<'a> {
    Procedural(procedural::TextureScan<'a>),
    Raster(&'a raster::MipAlbedo),
}

impl AlbedoScan<'_> {
    /// Albedo at (x, y) in [0, 1].
    #[inline]
    pub fn at(&mut self, x: f64, y: f64) -> f64 {
        let sb = self.seabed;
        let base = match &mut self.texture {
            ScanTexture::Procedural(t) => t.albedo(&sb.grid, x, y),
            ScanTexture::Raster(r) => r.sample(x, y, self.fp),
        };
        let a = sb
            .index
            .composite(&sb.mussels, x, y, self.fp, base, sb.shell_albedo);
        a.clamp(0.0, 1.0) as f64
    }
}
