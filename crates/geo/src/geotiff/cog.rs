//! The georeferenced output: a Cloud-Optimised GeoTIFF (COG) of 8-bit grey + alpha, RGB + alpha, or one
//! Float32 band with a nodata value ([`Bands`]), written as rows stream in.
//!
//! What GDAL/QGIS get: a projected CRS by EPSG code (the survey's UTM zone, `ProjectedCSTypeGeoKey`,
//! `GTModelTypeGeoKey` = projected, `GTRasterTypeGeoKey` = PixelIsArea), a north-up geotransform
//! (`ModelPixelScale` + `ModelTiepoint` at the top-left corner), the last band = alpha (`ExtraSamples` =
//! unassociated alpha; 0 outside coverage) after one grey band (`BlackIsZero`) or red, green and blue
//! (`PhotometricInterpretation` RGB), 256×256 tiles compressed with Deflate and the horizontal
//! predictor, and reduced-resolution IFDs (overviews, halving until the image fits one tile) so a large
//! mosaic opens at once.
//!
//! A Float32 raster (a height map, a density) has no alpha: the pixels outside its coverage hold the
//! nodata value, named by GDAL's `GDAL_NODATA` tag in every IFD, and its band's description and unit go
//! in `GDAL_METADATA` (what `gdalinfo` shows as `description` and `unit`). Its tiles use the
//! floating-point predictor (TIFF Technical Note 3, `Predictor` = 3: each row's bytes split into planes,
//! most significant first, then differenced), which a smooth surface compresses far better than raw
//! floats; overviews average the children that hold data, and are nodata where none does.
//!
//! Key decision: the TIFF structure is written here, by hand, with `zlib-rs` for Deflate. The `tiff`
//! crate's encoder writes strips only and places each IFD after its image data, while a COG needs tiles
//! and *all IFDs before all tile data* (with GDAL's "ghost" structural-metadata block after the header,
//! and the smallest overview's tiles first) — the layout that lets a reader fetch the header and any
//! overview with a few range requests. Memory stays bounded: each level keeps one band of tile rows,
//! compressed tiles go to a scratch file beside the output, and `finish` writes header + IFDs and then
//! copies the tiles in COG order. Classic (32-bit offset) TIFF: up to 4 GiB of compressed tiles.
//! Deflate is `zlib-rs` (zlib-ng's algorithms) rather than `flate2`'s default miniz_oxide: it is faster at
//! the same level with smaller streams, and its match finder hashes the same way on every CPU, so the
//! file's bytes still depend on the input alone.

use super::{GeoTiffError, io_err as io, projected_geokeys};
use rayon::prelude::*;
use std::fs::File;
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// What the GeoTIFF describes.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GeoTiffSpec {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// EPSG code of the projected CRS (e.g. 32631 = WGS 84 / UTM zone 31N).
    pub epsg: u32,
    /// Easting of the top-left corner of pixel (0, 0), metres.
    pub origin_easting_m: f64,
    /// Northing of the top-left corner of pixel (0, 0), metres.
    pub origin_northing_m: f64,
    /// Pixel side, metres (square pixels, north-up).
    pub pixel_size_m: f64,
    /// Tile side, pixels (a multiple of 16; 256 is what COG readers expect).
    pub tile_px: u32,
    /// Deflate level 0–9.
    pub deflate_level: u32,
}

/// The bands of a COG's pixel, in file order: 8-bit colour bands with alpha last, or one Float32 band.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Bands {
    /// Grey, alpha.
    #[default]
    GrayAlpha,
    /// Red, green, blue, alpha.
    RgbAlpha,
    /// One 32-bit IEEE float band, a nodata value outside coverage ([`FloatBand`]).
    Float32,
}

impl Bands {
    /// Samples per pixel, alpha included.
    pub fn samples(self) -> usize {
        match self {
            Bands::GrayAlpha => 2,
            Bands::RgbAlpha => 4,
            Bands::Float32 => 1,
        }
    }

    /// Bytes per pixel.
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            Bands::GrayAlpha => 2,
            Bands::RgbAlpha | Bands::Float32 => 4,
        }
    }
}

/// What a Float32 COG's band is: its nodata value and what `gdalinfo` names it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FloatBand {
    /// The value of pixels without data (finite: NaN is not a value every GIS compares equal).
    pub nodata: f32,
    /// The band's description (`gdalinfo`: `description`).
    pub description: String,
    /// The unit of its values (`gdalinfo`: `unit`), e.g. `m` or `1/m2`.
    pub unit: String,
}

impl GeoTiffSpec {
    /// Size of every level: full resolution first, then each overview.
    pub fn level_sizes(&self) -> Vec<(u32, u32)> {
        let mut v = vec![(self.width, self.height)];
        while let Some(&(w, h)) = v.last() {
            if w.max(h) <= self.tile_px {
                break;
            }
            v.push((w.div_ceil(2), h.div_ceil(2)));
        }
        v
    }
}

struct LevelState {
    w: usize,
    h: usize,
    tiles_x: usize,
    /// Rows of the current band of tiles, the samples of a pixel interleaved.
    band: Vec<u8>,
    band_rows: usize,
    rows_done: usize,
    /// A row waiting for its partner to make one row of the next level.
    pending: Option<Vec<u8>>,
    /// (offset in scratch, length) per tile, row-major.
    tiles: Vec<(u64, u32)>,
}

/// Streams a COG: [`CogWriter::write_rows`] top to bottom, then [`CogWriter::finish`].
pub struct CogWriter {
    spec: GeoTiffSpec,
    bands: Bands,
    path: PathBuf,
    scratch_path: PathBuf,
    scratch: BufWriter<File>,
    scratch_len: u64,
    levels: Vec<LevelState>,
    /// The Float32 band's nodata and names; `None` for 8-bit bands.
    float: Option<FloatBand>,
}

impl CogWriter {
    /// Starts writing a grey + alpha `path` (a scratch file `path.tiles` holds the tiles until
    /// [`Self::finish`]).
    pub fn create(path: &Path, spec: GeoTiffSpec) -> Result<Self, GeoTiffError> {
        Self::with_bands(path, spec, Bands::GrayAlpha)
    }

    /// Checks a spec as [`Self::create`] would, without creating a file (a caller that learns the bands
    /// only from its first rows refuses a bad spec before the work that makes them).
    pub fn check(spec: &GeoTiffSpec) -> Result<(), GeoTiffError> {
        if spec.width == 0 || spec.height == 0 {
            return Err(GeoTiffError::Invalid(format!(
                "empty raster {}×{}",
                spec.width, spec.height
            )));
        }
        if spec.tile_px == 0 || !spec.tile_px.is_multiple_of(16) {
            return Err(GeoTiffError::Invalid(format!(
                "tile size {} is not a positive multiple of 16",
                spec.tile_px
            )));
        }
        let finite = [spec.pixel_size_m, spec.origin_easting_m, spec.origin_northing_m]
            .iter()
            .all(|v| v.is_finite());
        if !finite || spec.pixel_size_m <= 0.0 {
            return Err(GeoTiffError::Invalid(
                "origin and pixel size must be finite, pixel size > 0".into(),
            ));
        }
        if !(1024..=32767).contains(&spec.epsg) && !(32601..=32760).contains(&spec.epsg) {
            return Err(GeoTiffError::Invalid(format!(
                "EPSG code {} does not fit a GeoKey",
                spec.epsg
            )));
        }
        Ok(())
    }

    /// Starts writing `path` with the given bands (a scratch file `path.tiles` holds the tiles until
    /// [`Self::finish`]).
    pub fn with_bands(path: &Path, spec: GeoTiffSpec, bands: Bands) -> Result<Self, GeoTiffError> {
        if bands == Bands::Float32 {
            return Err(GeoTiffError::Invalid(
                "a Float32 COG needs its nodata value: CogWriter::float32".into(),
            ));
        }
        Self::open(path, spec, bands, None)
    }

    /// Starts writing a one-band Float32 `path` whose pixels without data hold `band.nodata`
    /// ([`Self::write_f32_rows`]).
    pub fn float32(path: &Path, spec: GeoTiffSpec, band: FloatBand) -> Result<Self, GeoTiffError> {
        if !band.nodata.is_finite() {
            return Err(GeoTiffError::Invalid(format!(
                "nodata {} is not a finite number",
                band.nodata
            )));
        }
        let ascii_ok = |s: &str| {
            s.chars()
                .all(|c| c.is_ascii() && !c.is_ascii_control() && c != '<' && c != '&')
        };
        if !ascii_ok(&band.description) || !ascii_ok(&band.unit) {
            return Err(GeoTiffError::Invalid(
                "a band's description and unit are plain ASCII without '<' or '&'".into(),
            ));
        }
        Self::open(path, spec, Bands::Float32, Some(band))
    }

    fn open(
        path: &Path,
        spec: GeoTiffSpec,
        bands: Bands,
        float: Option<FloatBand>,
    ) -> Result<Self, GeoTiffError> {
        Self::check(&spec)?;
        let mut scratch_path = path.as_os_str().to_owned();
        scratch_path.push(".tiles");
        let scratch_path = PathBuf::from(scratch_path);
        let scratch = BufWriter::new(File::create(&scratch_path).map_err(io(&scratch_path))?);
        let t = spec.tile_px as usize;
        let levels = spec
            .level_sizes()
            .into_iter()
            .map(|(w, h)| LevelState {
                w: w as usize,
                h: h as usize,
                tiles_x: (w as usize).div_ceil(t),
                band: vec![0; t * w as usize * bands.bytes_per_pixel()],
                band_rows: 0,
                rows_done: 0,
                pending: None,
                tiles: Vec::new(),
            })
            .collect();
        Ok(Self {
            spec,
            bands,
            path: path.to_path_buf(),
            scratch_path,
            scratch,
            scratch_len: 0,
            levels,
            float,
        })
    }

    /// Appends `rows` full rows of a Float32 file: `values` is `rows × width`; a value that is not finite
    /// is written as the nodata value.
    pub fn write_f32_rows(&mut self, values: &[f32], rows: usize) -> Result<(), GeoTiffError> {
        let Some(nodata) = self.float.as_ref().map(|f| f.nodata) else {
            return Err(GeoTiffError::Invalid(format!(
                "Float32 rows written to a {:?} file",
                self.bands
            )));
        };
        let w = self.spec.width as usize;
        if values.len() != rows * w {
            return Err(GeoTiffError::Invalid(format!(
                "{rows} rows of width {w} need {} values",
                rows * w
            )));
        }
        if self.levels[0].rows_done + self.levels[0].band_rows + rows > self.levels[0].h {
            return Err(GeoTiffError::Invalid("more rows than the raster's height".into()));
        }
        let mut row = vec![0u8; 4 * w];
        for r in values.chunks_exact(w.max(1)).take(rows) {
            for (px, &v) in row.chunks_exact_mut(4).zip(r) {
                px.copy_from_slice(&(if v.is_finite() { v } else { nodata }).to_le_bytes());
            }
            self.push_row(0, &row)?;
        }
        Ok(())
    }

    /// Appends `rows` full rows of a grey + alpha file: `gray` and `alpha` are `rows × width` each.
    pub fn write_rows(&mut self, gray: &[u8], alpha: &[u8], rows: usize) -> Result<(), GeoTiffError> {
        self.write_pixels(Bands::GrayAlpha, gray, alpha, rows)
    }

    /// Appends `rows` full rows of an RGB + alpha file: `rgb` is `rows × width × 3` (red, green, blue
    /// interleaved), `alpha` is `rows × width`.
    pub fn write_rgb_rows(&mut self, rgb: &[u8], alpha: &[u8], rows: usize) -> Result<(), GeoTiffError> {
        self.write_pixels(Bands::RgbAlpha, rgb, alpha, rows)
    }

    /// Interleaves `colour` (the bands before alpha, interleaved) with `alpha` into the file's rows.
    fn write_pixels(
        &mut self,
        bands: Bands,
        colour: &[u8],
        alpha: &[u8],
        rows: usize,
    ) -> Result<(), GeoTiffError> {
        if bands != self.bands {
            return Err(GeoTiffError::Invalid(format!(
                "{bands:?} rows written to a {:?} file",
                self.bands
            )));
        }
        let w = self.spec.width as usize;
        let c = bands.samples() - 1;
        if colour.len() != rows * w * c || alpha.len() != rows * w {
            return Err(GeoTiffError::Invalid(format!(
                "{rows} rows of width {w} need {} samples per band",
                rows * w
            )));
        }
        if self.levels[0].rows_done + self.levels[0].band_rows + rows > self.levels[0].h {
            return Err(GeoTiffError::Invalid("more rows than the raster's height".into()));
        }
        let mut row = vec![0u8; (c + 1) * w];
        for r in 0..rows {
            for x in 0..w {
                let px = &mut row[(c + 1) * x..(c + 1) * (x + 1)];
                px[..c].copy_from_slice(&colour[(r * w + x) * c..(r * w + x + 1) * c]);
                px[c] = alpha[r * w + x];
            }
            self.push_row(0, &row)?;
        }
        Ok(())
    }

    fn push_row(&mut self, level: usize, row: &[u8]) -> Result<(), GeoTiffError> {
        let t = self.spec.tile_px as usize;
        {
            let l = &mut self.levels[level];
            let w2 = self.bands.bytes_per_pixel() * l.w;
            l.band[l.band_rows * w2..(l.band_rows + 1) * w2].copy_from_slice(row);
            l.band_rows += 1;
        }
        let full = {
            let l = &self.levels[level];
            l.band_rows == t || l.rows_done + l.band_rows == l.h
        };
        if full {
            self.flush_band(level)?;
        }
        if level + 1 < self.levels.len() {
            match self.levels[level].pending.take() {
                None => {
                    let last =
                        self.levels[level].rows_done + self.levels[level].band_rows == self.levels[level].h;
                    if last {
                        let half = self.downsample(row, row, self.levels[level].w);
                        self.push_row(level + 1, &half)?;
                    } else {
                        self.levels[level].pending = Some(row.to_vec());
                    }
                }
                Some(prev) => {
                    let half = self.downsample(&prev, row, self.levels[level].w);
                    self.push_row(level + 1, &half)?;
                }
            }
        }
        Ok(())
    }

    /// One row of the next level from two rows of this one, as the bands say.
    fn downsample(&self, a: &[u8], b: &[u8], w: usize) -> Vec<u8> {
        match &self.float {
            Some(f) => downsample_f32(a, b, w, f.nodata),
            None => downsample(a, b, w, self.bands.samples()),
        }
    }

    fn flush_band(&mut self, level: usize) -> Result<(), GeoTiffError> {
        let t = self.spec.tile_px as usize;
        let (w, tiles_x, rows) = {
            let l = &self.levels[level];
            (l.w, l.tiles_x, l.band_rows)
        };
        // The tiles of a band are compressed in parallel (Deflate is most of the writer's time) and written
        // in tile order, so the file's bytes do not depend on the threads.
        let band = &self.levels[level].band;
        let level_deflate = self.spec.deflate_level.min(9) as i32;
        let c = self.bands.bytes_per_pixel();
        let float = self.bands == Bands::Float32;
        let compressed: Vec<Result<Vec<u8>, GeoTiffError>> = (0..tiles_x)
            .into_par_iter()
            .map(|tx| {
                let mut tile = vec![0u8; t * t * c];
                let x0 = tx * t;
                let cols = t.min(w - x0);
                for r in 0..rows {
                    let src = &band[(r * w + x0) * c..(r * w + x0 + cols) * c];
                    tile[r * t * c..r * t * c + cols * c].copy_from_slice(src);
                }
                if float {
                    let mut planes = vec![0u8; t * c];
                    for row in tile.chunks_exact_mut(t * c) {
                        float_predictor(row, &mut planes);
                    }
                } else {
                    // Horizontal predictor (TIFF Predictor = 2), per sample, right to left within each row.
                    for row in tile.chunks_exact_mut(t * c) {
                        for i in (c..row.len()).rev() {
                            row[i] = row[i].wrapping_sub(row[i - c]);
                        }
                    }
                }
                let mut out = vec![0u8; zlib_rs::compress_bound(tile.len())];
                let (stream, rc) =
                    zlib_rs::compress_slice(&mut out, &tile, zlib_rs::DeflateConfig::new(level_deflate));
                if rc != zlib_rs::ReturnCode::Ok {
                    return Err(GeoTiffError::Invalid(format!("deflate failed: {rc:?}")));
                }
                let len = stream.len();
                out.truncate(len);
                Ok(out)
            })
            .collect();
        for bytes in compressed {
            let bytes = bytes?;
            self.scratch.write_all(&bytes).map_err(io(&self.scratch_path))?;
            let len =
                u32::try_from(bytes.len()).map_err(|_| GeoTiffError::Invalid("tile over 4 GiB".into()))?;
            self.levels[level].tiles.push((self.scratch_len, len));
            self.scratch_len += bytes.len() as u64;
        }
        let l = &mut self.levels[level];
        l.rows_done += l.band_rows;
        l.band_rows = 0;
        Ok(())
    }

    /// Writes the file: header, GDAL's structural metadata, every IFD, then the tiles, smallest overview
    /// first. Removes the scratch file.
    pub fn finish(mut self) -> Result<(), GeoTiffError> {
        // The file is written under a temporary name beside it and renamed when complete, so a write
        // cut short never leaves a file that looks like a whole GeoTIFF.
        let tmp = partial_path(&self.path);
        let written = self.write_file(&tmp);
        if written.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        written
    }

    /// [`Self::finish`]'s work, into `tmp`, renamed onto the file's name at the end.
    fn write_file(&mut self, tmp: &Path) -> Result<(), GeoTiffError> {
        if self.levels[0].rows_done != self.levels[0].h {
            return Err(GeoTiffError::Invalid(format!(
                "only {} of {} rows were written",
                self.levels[0].rows_done, self.levels[0].h
            )));
        }
        for (k, l) in self.levels.iter().enumerate() {
            debug_assert_eq!(l.rows_done, l.h, "level {k}");
        }
        self.scratch.flush().map_err(io(&self.scratch_path))?;
        let ghost_body = "LAYOUT=IFDS_BEFORE_DATA\nBLOCK_ORDER=ROW_MAJOR\nBLOCK_LEADER=SIZE_AS_UINT4\nBLOCK_TRAILER=LAST_4_BYTES_REPEATED\nKNOWN_INCOMPATIBLE_EDITION=NO\n ";
        let ghost = format!(
            "GDAL_STRUCTURAL_METADATA_SIZE={:06} bytes\n{ghost_body}",
            ghost_body.len()
        );

        // Pass 1: the size of every IFD block, to know where the data starts.
        let t = self.spec.tile_px;
        let ifds: Vec<Ifd> = self
            .levels
            .iter()
            .enumerate()
            .map(|(k, l)| self.ifd(k, l.w as u32, l.h as u32, t, l.tiles.len()))
            .collect();
        let mut offset = 8 + ghost.len() as u64;
        offset += offset % 2;
        let mut ifd_offsets = Vec::new();
        for ifd in &ifds {
            ifd_offsets.push(offset);
            offset += ifd.byte_len();
            offset += offset % 2;
        }
        // Tile data, smallest level first; each tile has GDAL's 4-byte size leader and a trailer that
        // repeats its last 4 bytes (lets a reader check a range request got the whole tile).
        let mut tile_offsets: Vec<Vec<u32>> = vec![Vec::new(); self.levels.len()];
        for k in (0..self.levels.len()).rev() {
            for &(_, len) in &self.levels[k].tiles {
                offset += 4;
                let o = u32::try_from(offset + len as u64 + 4)
                    .map(|_| offset as u32)
                    .map_err(|_| {
                        GeoTiffError::Invalid(
                            "mosaic over 4 GiB compressed: BigTIFF is not implemented".into(),
                        )
                    })?;
                tile_offsets[k].push(o);
                offset += len as u64 + 4;
            }
        }
        let p = self.path.clone();
        let out_file = File::create(tmp).map_err(io(tmp))?;
        let mut out = BufWriter::new(out_file);
        out.write_all(b"II").map_err(io(&p))?;
        out.write_all(&42u16.to_le_bytes()).map_err(io(&p))?;
        out.write_all(&(ifd_offsets[0] as u32).to_le_bytes())
            .map_err(io(&p))?;
        out.write_all(ghost.as_bytes()).map_err(io(&p))?;
        let mut pos = 8 + ghost.len() as u64;
        for (k, mut ifd) in ifds.into_iter().enumerate() {
            while pos < ifd_offsets[k] {
                out.write_all(&[0]).map_err(io(&p))?;
                pos += 1;
            }
            let counts: Vec<u32> = self.levels[k].tiles.iter().map(|&(_, l)| l).collect();
            ifd.set_longs(TAG_TILE_OFFSETS, &tile_offsets[k]);
            ifd.set_longs(TAG_TILE_BYTE_COUNTS, &counts);
            let next = ifd_offsets.get(k + 1).copied().unwrap_or(0) as u32;
            let bytes = ifd.encode(ifd_offsets[k] as u32, next);
            out.write_all(&bytes).map_err(io(&p))?;
            pos += bytes.len() as u64;
        }
        let mut scratch = File::open(&self.scratch_path).map_err(io(&self.scratch_path))?;
        let mut buf = Vec::new();
        for k in (0..self.levels.len()).rev() {
            for &(src, len) in &self.levels[k].tiles {
                scratch
                    .seek(SeekFrom::Start(src))
                    .map_err(io(&self.scratch_path))?;
                buf.resize(len as usize, 0);
                scratch.read_exact(&mut buf).map_err(io(&self.scratch_path))?;
                out.write_all(&len.to_le_bytes()).map_err(io(&p))?;
                out.write_all(&buf).map_err(io(&p))?;
                out.write_all(&buf[buf.len() - 4..]).map_err(io(&p))?;
            }
        }
        out.flush().map_err(io(&p))?;
        drop(out);
        std::fs::rename(tmp, &p).map_err(io(&p))?;
        drop(scratch);
        std::fs::remove_file(&self.scratch_path).map_err(io(&self.scratch_path))?;
        Ok(())
    }

    fn ifd(&self, level: usize, w: u32, h: u32, t: u32, tiles: usize) -> Ifd {
        let s = &self.spec;
        let mut ifd = Ifd::default();
        ifd.long(254, if level == 0 { 0 } else { 1 }); // NewSubfileType: 1 = reduced resolution
        ifd.long(256, w);
        ifd.long(257, h);
        let c = self.bands.samples();
        let float = self.float.as_ref();
        ifd.shorts(258, &vec![if float.is_some() { 32 } else { 8 }; c]); // BitsPerSample
        ifd.short(259, 8); // Compression: Adobe Deflate
        let photometric = match self.bands {
            Bands::GrayAlpha | Bands::Float32 => 1, // BlackIsZero
            Bands::RgbAlpha => 2,                   // RGB
        };
        ifd.short(262, photometric); // PhotometricInterpretation
        ifd.short(277, c as u16); // SamplesPerPixel
        ifd.short(284, 1); // PlanarConfiguration: contiguous
        // Predictor: floating point (3) or horizontal differencing (2).
        ifd.short(317, if float.is_some() { 3 } else { 2 });
        ifd.short(322, t as u16); // TileWidth
        ifd.short(323, t as u16); // TileLength
        ifd.set_longs(TAG_TILE_OFFSETS, &vec![0; tiles]);
        ifd.set_longs(TAG_TILE_BYTE_COUNTS, &vec![0; tiles]);
        match float {
            Some(f) => {
                ifd.shorts(339, &[3]); // SampleFormat: IEEE float
                ifd.ascii(TAG_GDAL_NODATA, &format_nodata(f.nodata));
                if level == 0 {
                    ifd.ascii(TAG_GDAL_METADATA, &gdal_metadata(f));
                }
            }
            None => {
                ifd.shorts(338, &[2]); // ExtraSamples: unassociated alpha
                ifd.shorts(339, &vec![1; c]); // SampleFormat: unsigned
            }
        }
        if level == 0 {
            let scale = s.pixel_size_m;
            ifd.doubles(33550, &[scale, scale, 0.0]); // ModelPixelScale
            ifd.doubles(
                33922,
                &[0.0, 0.0, 0.0, s.origin_easting_m, s.origin_northing_m, 0.0],
            ); // ModelTiepoint
            ifd.shorts(34735, &projected_geokeys(s.epsg as u16)); // GeoKeyDirectory
        }
        ifd
    }
}

/// The temporary name a file is written under before it is renamed onto `path`: `.NAME.partial-PID`
/// beside it (the dive folder's rule, `docs/dive-format.md`), in the same file system so the rename is
/// atomic.
pub(crate) fn partial_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map_or_else(|| "file".into(), |n| n.to_string_lossy().into_owned());
    path.with_file_name(format!(".{name}.partial-{}", std::process::id()))
}

/// One 2× box-filtered row pair of `c` samples per pixel (alpha last): each colour sample averaged over
/// the covered children, alpha = any child covered.
fn downsample(a: &[u8], b: &[u8], w: usize, c: usize) -> Vec<u8> {
    let hw = w.div_ceil(2);
    let mut out = vec![0u8; hw * c];
    let mut sum = [0u32; 3];
    for x in 0..hw {
        let (x0, x1) = (2 * x, (2 * x + 1).min(w - 1));
        sum.fill(0);
        let mut n = 0u32;
        for row in [a, b] {
            for xx in [x0, x1] {
                let px = &row[c * xx..c * (xx + 1)];
                if px[c - 1] > 0 {
                    for (s, &v) in sum.iter_mut().zip(&px[..c - 1]) {
                        *s += v as u32;
                    }
                    n += 1;
                }
            }
        }
        if n > 0 {
            let px = &mut out[c * x..c * (x + 1)];
            for (o, s) in px[..c - 1].iter_mut().zip(&sum) {
                *o = ((s + n / 2).checked_div(n).unwrap_or(0)) as u8;
            }
            px[c - 1] = 255;
        }
    }
    out
}

/// Two rows of Float32 pixels (little-endian bytes) → one row of the next level: each pixel the mean of
/// its children that hold data, nodata where none does.
fn downsample_f32(a: &[u8], b: &[u8], w: usize, nodata: f32) -> Vec<u8> {
    let hw = w.div_ceil(2);
    let value = |row: &[u8], x: usize| {
        let v = f32::from_le_bytes([row[4 * x], row[4 * x + 1], row[4 * x + 2], row[4 * x + 3]]);
        (v != nodata && v.is_finite()).then_some(f64::from(v))
    };
    let mut out = vec![0u8; 4 * hw];
    for x in 0..hw {
        let (x0, x1) = (2 * x, (2 * x + 1).min(w - 1));
        let (mut sum, mut n) = (0.0, 0u32);
        for row in [a, b] {
            for xx in [x0, x1] {
                if let Some(v) = value(row, xx) {
                    sum += v;
                    n += 1;
                }
            }
        }
        let v = if n > 0 {
            (sum / f64::from(n)) as f32
        } else {
            nodata
        };
        out[4 * x..4 * x + 4].copy_from_slice(&v.to_le_bytes());
    }
    out
}

/// TIFF's floating-point predictor (Technical Note 3, as libtiff's `fpDiff`) on one tile row of
/// little-endian f32: the bytes regrouped into four planes, most significant byte first, then each
/// byte less its left neighbour across the whole row. `planes` is scratch of the row's length.
fn float_predictor(row: &mut [u8], planes: &mut [u8]) {
    let n = row.len() / 4;
    for k in 0..n {
        for byte in 0..4 {
            planes[(3 - byte) * n + k] = row[4 * k + byte];
        }
    }
    row.copy_from_slice(planes);
    for i in (1..row.len()).rev() {
        row[i] = row[i].wrapping_sub(row[i - 1]);
    }
}

/// The nodata value as GDAL writes it: the shortest text that reads back to the same f32.
fn format_nodata(v: f32) -> String {
    format!("{v}")
}

/// GDAL's `GDAL_METADATA` XML naming band 1's description and unit.
fn gdal_metadata(f: &FloatBand) -> String {
    format!(
        "<GDALMetadata>\n  <Item name=\"DESCRIPTION\" sample=\"0\" role=\"description\">{}</Item>\n  \
         <Item name=\"UNITTYPE\" sample=\"0\" role=\"unittype\">{}</Item>\n</GDALMetadata>",
        f.description, f.unit
    )
}

const TAG_TILE_OFFSETS: u16 = 324;
const TAG_TILE_BYTE_COUNTS: u16 = 325;
/// GDAL's private tag for band metadata (XML).
const TAG_GDAL_METADATA: u16 = 42112;
/// GDAL's private tag for the nodata value (ASCII).
const TAG_GDAL_NODATA: u16 = 42113;

/// A classic TIFF IFD under construction: entries (tag, type, count, payload bytes).
#[derive(Default)]
struct Ifd {
    entries: Vec<(u16, u16, u32, Vec<u8>)>,
}

impl Ifd {
    fn put(&mut self, tag: u16, ty: u16, count: u32, data: Vec<u8>) {
        self.entries.retain(|e| e.0 != tag);
        self.entries.push((tag, ty, count, data));
        self.entries.sort_by_key(|e| e.0);
    }
    fn short(&mut self, tag: u16, v: u16) {
        self.shorts(tag, &[v]);
    }
    fn shorts(&mut self, tag: u16, v: &[u16]) {
        self.put(
            tag,
            3,
            v.len() as u32,
            v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        );
    }
    fn long(&mut self, tag: u16, v: u32) {
        self.set_longs(tag, &[v]);
    }
    fn set_longs(&mut self, tag: u16, v: &[u32]) {
        self.put(
            tag,
            4,
            v.len() as u32,
            v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        );
    }
    /// An ASCII value, NUL-terminated as TIFF requires.
    fn ascii(&mut self, tag: u16, text: &str) {
        let mut bytes = text.as_bytes().to_vec();
        bytes.push(0);
        self.put(tag, 2, bytes.len() as u32, bytes);
    }
    fn doubles(&mut self, tag: u16, v: &[f64]) {
        self.put(
            tag,
            12,
            v.len() as u32,
            v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        );
    }

    /// Entry table plus the out-of-line values (each word-aligned).
    fn byte_len(&self) -> u64 {
        let table = 2 + 12 * self.entries.len() as u64 + 4;
        let extra: u64 = self
            .entries
            .iter()
            .filter(|e| e.3.len() > 4)
            .map(|e| (e.3.len() as u64).next_multiple_of(2))
            .sum();
        table + extra
    }

    fn encode(&self, at: u32, next: u32) -> Vec<u8> {
        let table = 2 + 12 * self.entries.len() as u32 + 4;
        let mut out = Vec::with_capacity(self.byte_len() as usize);
        let mut extra = Vec::new();
        out.extend_from_slice(&(self.entries.len() as u16).to_le_bytes());
        for (tag, ty, count, data) in &self.entries {
            out.extend_from_slice(&tag.to_le_bytes());
            out.extend_from_slice(&ty.to_le_bytes());
            out.extend_from_slice(&count.to_le_bytes());
            if data.len() <= 4 {
                let mut v = data.clone();
                v.resize(4, 0);
                out.extend_from_slice(&v);
            } else {
                let off = at + table + extra.len() as u32;
                out.extend_from_slice(&off.to_le_bytes());
                extra.extend_from_slice(data);
                if extra.len() % 2 == 1 {
                    extra.push(0);
                }
            }
        }
        out.extend_from_slice(&next.to_le_bytes());
        out.extend_from_slice(&extra);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::downsample;

    #[test]
    fn the_overview_averages_each_band_over_the_covered_children_only() {
        // Two rows of two RGBA pixels: three covered, one not (its colour must not count).
        let a = [10, 20, 30, 255, 200, 200, 200, 0];
        let b = [20, 40, 61, 255, 30, 60, 90, 255];
        // (10 + 20 + 30) / 3 = 20, (20 + 40 + 60) / 3 = 40, (30 + 61 + 90) / 3 = 60.33 → 60.
        assert_eq!(downsample(&a, &b, 2, 4), vec![20, 40, 60, 255]);
        // Grey + alpha: the same rule on one band; nothing covered gives 0, 0.
        assert_eq!(downsample(&[9, 255, 4, 255], &[0, 0, 0, 0], 2, 2), vec![7, 255]);
        assert_eq!(downsample(&[9, 0], &[5, 0], 1, 2), vec![0, 0]);
    }
}
