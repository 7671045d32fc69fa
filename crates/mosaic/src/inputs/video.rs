//! A video as the input of a mosaic without navigation: an MP4 (H.264) clip decoded in-process (the
//! `mp4` demuxer, Cisco's OpenH264 decoder built from source), its keyframes chosen by the overlap
//! measured between frames, and written as the frames of an `images.csv` that the images-only path
//! ([`super::unnavigated_inputs`]) chains like any folder of stills: no second pipeline.
//!
//! Key decisions:
//! - A frame becomes a keyframe when the overlap with the last keyframe would drop below the target:
//!   every frame is registered to the last keyframe on a downscaled copy (the registration's own pair
//!   API on images of about [`TRACK_SIDE_PX`] px, so the overlap is that of the measured homography,
//!   rotation and scale included, not a translation's), and when the overlap falls under the target
//!   the frame before, the last one still above it, becomes the new keyframe. Consecutive keyframes
//!   then overlap by about the target, which is what the chain and the blend need; a frame that does
//!   not register to the last keyframe at all (blur, a fish) is treated as an overlap of zero.
//! - The keyframes are written as lossless PNGs into a folder beside the mosaic (kept, not a temporary
//!   folder): the pipeline's later stages re-read each frame from its file (colour for the blend, the
//!   features), the products name the frames by their files, and the folder's `images.csv` re-runs
//!   the mosaic with `--images` without decoding again.
//! - Each keyframe keeps its presentation time (seconds from the clip's start, the `time` column),
//!   so that a mosaic's frames can be checked against poses on the clip's clock.

use super::InputError;
use crate::features::{GrayImage, Surf};
use crate::pairs::{footprint, overlap_area};
use crate::register::{PreparedImage, RegisterConfig, register_pair};
use nalgebra::Matrix3;
use openh264::formats::YUVSource;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Longest side of the copies the overlap is tracked on, px: halved down to at most this (128 to 256 px),
/// enough SURF features for a pair registration at a few milliseconds a frame, whatever the video's
/// resolution; the overlap is a fraction of the frame, which the downscaling keeps.
pub const TRACK_SIDE_PX: usize = 256;

/// The overlap targets accepted: below 60 % the chain's pairs thin out on a hazy bottom, above 90 % the
/// keyframes are nearly every frame.
pub const KEYFRAME_OVERLAP_RANGE: (f64, f64) = (0.6, 0.9);

/// The default target overlap between consecutive keyframes.
pub const DEFAULT_KEYFRAME_OVERLAP: f64 = 0.7;

/// One keyframe written.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Keyframe {
    /// Its frame number in the clip (presentation order, from 0).
    pub frame: usize,
    /// Its presentation time, seconds from the clip's start.
    pub time_s: f64,
    /// The PNG written.
    pub file: PathBuf,
    /// The overlap measured with the keyframe before it (fraction of the frame), `None` for the first
    /// and for one that did not register to it.
    pub overlap: Option<f64>,
}

/// The keyframes of a clip and what choosing them cost.
#[derive(Debug, Clone, serde::Serialize)]
pub struct VideoKeyframes {
    /// The `images.csv` listing the keyframes (`file,time`): the input of the images-only path.
    pub images_csv: PathBuf,
    /// The keyframes, in time order.
    pub keyframes: Vec<Keyframe>,
    /// Frames decoded.
    pub frames: usize,
    /// The frames' size, px.
    pub width: u32,
    /// See [`VideoKeyframes::width`].
    pub height: u32,
    /// Wall time demuxing and decoding (YUV to RGB included, the tracking and writing not), s.
    pub decode_s: f64,
    /// Wall time measuring the overlaps, s.
    pub track_s: f64,
    /// Wall time writing the keyframes' PNGs (the last one's included), s.
    pub write_s: f64,
}

/// A decoded frame: its presentation time, its colour and its luma.
struct Frame {
    index: usize,
    time_s: f64,
    rgb: image::RgbImage,
    luma: GrayImage,
}

/// Decodes `video` and writes its keyframes, chosen so that consecutive ones overlap by about
/// `overlap` (a fraction in [`KEYFRAME_OVERLAP_RANGE`]), as PNGs into `dir` (created) with the
/// `images.csv` that lists them; `cfg` is the registration's (its SURF and pair evidence measure the
/// overlaps). The last frame is always a keyframe, so that the mosaic covers the whole clip.
pub fn video_keyframes(
    video: &Path,
    dir: &Path,
    overlap: f64,
    cfg: &RegisterConfig,
) -> Result<VideoKeyframes, InputError> {
    let (lo, hi) = KEYFRAME_OVERLAP_RANGE;
    if !(overlap >= lo && overlap <= hi) {
        return Err(InputError::Format {
            file: video.to_path_buf(),
            reason: format!("a keyframe overlap of {overlap} is outside {lo}..{hi}"),
        });
    }
    let write_err = |file: &Path, e: &dyn std::fmt::Display| InputError::Format {
        file: file.to_path_buf(),
        reason: format!("writing a keyframe: {e}"),
    };
    std::fs::create_dir_all(dir).map_err(|e| write_err(dir, &e))?;
    let mut tracker = Tracker::new(overlap, cfg);
    let mut keyframes: Vec<Keyframe> = Vec::new();
    let mut write = |f: &Frame, overlap: Option<f64>| -> Result<(), InputError> {
        let file = dir.join(format!("keyframe_{:05}.png", f.index));
        f.rgb.save(&file).map_err(|e| write_err(&file, &e))?;
        keyframes.push(Keyframe {
            frame: f.index,
            time_s: f.time_s,
            file,
            overlap,
        });
        Ok(())
    };
    let (mut track_s, mut write_s) = (0.0, 0.0);
    let mut size = (0, 0);
    let (frames, wall_s) = decode(video, &mut |frame| {
        size = frame.rgb.dimensions();
        let t0 = Instant::now();
        let chosen = tracker.push(frame);
        let t1 = Instant::now();
        for (f, o) in &chosen {
            write(f, *o)?;
        }
        track_s += (t1 - t0).as_secs_f64();
        write_s += t1.elapsed().as_secs_f64();
        Ok(())
    })?;
    if let Some((f, o)) = tracker.finish() {
        let t0 = Instant::now();
        write(&f, o)?;
        write_s += t0.elapsed().as_secs_f64();
    }
    if keyframes.is_empty() {
        return Err(InputError::Format {
            file: video.to_path_buf(),
            reason: "the video track has no decodable frame".into(),
        });
    }
    let images_csv = dir.join("images.csv");
    let mut csv = String::from("file,time\n");
    for k in &keyframes {
        let name = k.file.file_name().unwrap_or_default().to_string_lossy();
        csv.push_str(&format!("{name},{}\n", k.time_s));
    }
    std::fs::File::create(&images_csv)
        .and_then(|mut f| f.write_all(csv.as_bytes()))
        .map_err(|e| write_err(&images_csv, &e))?;
    Ok(VideoKeyframes {
        images_csv,
        keyframes,
        frames,
        width: size.0,
        height: size.1,
        decode_s: wall_s - track_s - write_s,
        track_s,
        write_s,
    })
}

/// A frame prepared for the overlap measurement: its downscaled copy's features, and that copy's size.
struct Tracked {
    prepared: PreparedImage,
    width: usize,
    height: usize,
}

/// Chooses the keyframes as the frames arrive: it holds the last keyframe's tracked copy and the frame
/// before the current one (the candidate when the overlap drops).
struct Tracker<'a> {
    target: f64,
    cfg: &'a RegisterConfig,
    detector: Surf,
    key: Option<Tracked>,
    previous: Option<(Frame, Option<f64>)>,
}

impl<'a> Tracker<'a> {
    fn new(target: f64, cfg: &'a RegisterConfig) -> Self {
        Self {
            target,
            cfg,
            detector: Surf::new(cfg.surf.clone()),
            key: None,
            previous: None,
        }
    }

    /// The downscaled, prepared copy of a frame; `None` when it cannot be prepared (a blank frame).
    fn track(&self, f: &Frame) -> Option<Tracked> {
        let mut small = f.luma.clone();
        while small.width().max(small.height()) > TRACK_SIDE_PX {
            small = small.downsample2();
        }
        let prepared = PreparedImage::new(&small, None, &self.detector, self.cfg).ok()?;
        Some(Tracked {
            prepared,
            width: small.width(),
            height: small.height(),
        })
    }

    /// The overlap of `f` with the last keyframe, as a fraction of the frame: the keyframe's footprint
    /// under the measured homography clipped by the frame; 0 when they do not register.
    fn overlap(&self, key: &Tracked, f: &Frame) -> f64 {
        let Some(b) = self.track(f) else {
            return 0.0;
        };
        let seed = self.cfg.seed ^ f.index as u64;
        let Ok(reg) = register_pair(&key.prepared, &b.prepared, None, self.cfg, seed) else {
            return 0.0;
        };
        let frame = footprint(&Matrix3::identity(), b.width, b.height);
        let seen = footprint(&reg.homography, key.width, key.height);
        overlap_area(&seen, &frame) / overlap_area(&frame, &frame)
    }

    /// Takes the next frame; returns the keyframes it decided, with their measured overlaps.
    fn push(&mut self, f: Frame) -> Vec<(Frame, Option<f64>)> {
        let Some(key) = &self.key else {
            return vec![self.make_key(f, None)];
        };
        let o = self.overlap(key, &f);
        if o >= self.target {
            self.previous = Some((f, Some(o)));
            return Vec::new();
        }
        // Below the target: the frame before (still above it) becomes the keyframe, and this frame is
        // measured against it; with no frame between, this one is the keyframe.
        let Some((p, po)) = self.previous.take() else {
            return vec![self.make_key(f, (o > 0.0).then_some(o))];
        };
        let mut out = vec![self.make_key(p, po)];
        let o = self.key.as_ref().map_or(0.0, |key| self.overlap(key, &f));
        if o >= self.target {
            self.previous = Some((f, Some(o)));
        } else {
            out.push(self.make_key(f, (o > 0.0).then_some(o)));
        }
        out
    }

    /// Makes `f` the keyframe and gives it back (a frame that cannot be prepared is still a keyframe:
    /// the chain decides whether it links, and the next frame becomes the keyframe tracked against).
    fn make_key(&mut self, f: Frame, overlap: Option<f64>) -> (Frame, Option<f64>) {
        self.key = self.track(&f);
        (f, overlap)
    }

    /// The last frame, when it is not a keyframe already.
    fn finish(&mut self) -> Option<(Frame, Option<f64>)> {
        self.previous.take()
    }
}

/// Demuxes and decodes `video`, handing each frame to `visit` in presentation order; returns the
/// frames decoded and the wall time spent (visits included).
fn decode(
    video: &Path,
    visit: &mut dyn FnMut(Frame) -> Result<(), InputError>,
) -> Result<(usize, f64), InputError> {
    let t0 = Instant::now();
    let fail = |reason: String| InputError::Format {
        file: video.to_path_buf(),
        reason,
    };
    let file = std::fs::File::open(video).map_err(|source| InputError::Read {
        file: video.to_path_buf(),
        source,
    })?;
    let len = file
        .metadata()
        .map_err(|source| InputError::Read {
            file: video.to_path_buf(),
            source,
        })?
        .len();
    let mut mp4 = mp4::Mp4Reader::read_header(std::io::BufReader::new(file), len)
        .map_err(|e| fail(format!("not a readable MP4 (ISO BMFF) file: {e}")))?;
    let mut tracks: Vec<&mp4::Mp4Track> = mp4
        .tracks()
        .values()
        .filter(|t| matches!(t.track_type(), Ok(mp4::TrackType::Video)))
        .collect();
    tracks.sort_by_key(|t| t.track_id());
    let Some(track) = tracks.first() else {
        return Err(fail("no video track".into()));
    };
    if !matches!(track.media_type(), Ok(mp4::MediaType::H264)) {
        let codec = track
            .box_type()
            .map_or_else(|_| "unknown".to_string(), |b| b.to_string());
        return Err(fail(format!(
            "unsupported video codec `{codec}`: only H.264 (`avc1`) is decoded"
        )));
    }
    let (id, timescale, count) = (track.track_id(), track.timescale().max(1), track.sample_count());
    let avcc = &track
        .trak
        .mdia
        .minf
        .stbl
        .stsd
        .avc1
        .as_ref()
        .ok_or_else(|| fail("the H.264 track has no `avcC` configuration".into()))?
        .avcc;
    let length_size = usize::from(avcc.length_size_minus_one & 3) + 1;
    // The decoder takes Annex B: start codes before the parameter sets and each NAL unit.
    let mut header = Vec::new();
    for nal in avcc
        .sequence_parameter_sets
        .iter()
        .chain(&avcc.picture_parameter_sets)
    {
        header.extend_from_slice(&[0, 0, 0, 1]);
        header.extend_from_slice(&nal.bytes);
    }
    // Presentation times of all samples: decoded pictures come out in presentation order, the k-th the
    // k-th earliest.
    let mut times = Vec::with_capacity(count as usize);
    for s in 1..=count {
        let sample = read_sample(&mut mp4, video, id, s)?;
        times.push(sample_time(&sample, timescale));
    }
    times.sort_by(f64::total_cmp);
    let mut decoder =
        openh264::decoder::Decoder::new().map_err(|e| fail(format!("starting the H.264 decoder: {e}")))?;
    let mut annex_b = header;
    let mut decoded = 0usize;
    let mut emit = |yuv: &openh264::decoder::DecodedYUV<'_>, decoded: &mut usize| {
        let t = times.get(*decoded).copied().unwrap_or(f64::NAN);
        let frame = to_frame(yuv, *decoded, t);
        *decoded += 1;
        visit(frame)
    };
    for s in 1..=count {
        let sample = read_sample(&mut mp4, video, id, s)?;
        let t = sample_time(&sample, timescale);
        let corrupt = |why: String| fail(format!("corrupt sample {s} at t = {t:.3} s: {why}"));
        let mut rest: &[u8] = &sample.bytes;
        while !rest.is_empty() {
            if rest.len() < length_size {
                return Err(corrupt("a NAL unit's length is cut off".into()));
            }
            let n = rest[..length_size]
                .iter()
                .fold(0usize, |n, &b| (n << 8) | usize::from(b));
            if n > rest.len() - length_size {
                return Err(corrupt(format!(
                    "a NAL unit of {n} bytes in {} bytes left",
                    rest.len() - length_size
                )));
            }
            annex_b.extend_from_slice(&[0, 0, 0, 1]);
            annex_b.extend_from_slice(&rest[length_size..length_size + n]);
            rest = &rest[length_size + n..];
        }
        let picture = decoder
            .decode(&annex_b)
            .map_err(|e| corrupt(format!("H.264 decoding failed: {e}")))?;
        if let Some(yuv) = picture {
            emit(&yuv, &mut decoded)?;
        }
        annex_b.clear();
    }
    let rest = decoder
        .flush_remaining()
        .map_err(|e| fail(format!("H.264 decoding failed at the end of the stream: {e}")))?;
    for yuv in &rest {
        emit(yuv, &mut decoded)?;
    }
    Ok((decoded, t0.elapsed().as_secs_f64()))
}

/// Reads sample `s` of track `id`, an error naming it and its time (from the track's mean sample
/// duration: the sample's own is unreadable) when it cannot be read.
fn read_sample<R: std::io::Read + std::io::Seek>(
    mp4: &mut mp4::Mp4Reader<R>,
    video: &Path,
    id: u32,
    s: u32,
) -> Result<mp4::Mp4Sample, InputError> {
    let why = match mp4.read_sample(id, s) {
        Ok(Some(sample)) => return Ok(sample),
        Ok(None) => "missing from the sample table".to_string(),
        Err(e) => format!("cannot be read ({e}): the file is truncated or damaged"),
    };
    let t = mp4.tracks().get(&id).map_or(f64::NAN, |t| {
        t.duration().as_secs_f64() * f64::from(s - 1) / f64::from(t.sample_count().max(1))
    });
    Err(InputError::Format {
        file: video.to_path_buf(),
        reason: format!("corrupt sample {s} at t ≈ {t:.3} s: {why}"),
    })
}

/// A sample's presentation time, s.
fn sample_time(sample: &mp4::Mp4Sample, timescale: u32) -> f64 {
    (sample.start_time as f64 + f64::from(sample.rendering_offset)) / f64::from(timescale)
}

/// A decoded picture as a frame: RGB (the decoder's BT.601 conversion) and the luma, in [0, 1].
fn to_frame(yuv: &openh264::decoder::DecodedYUV<'_>, index: usize, time_s: f64) -> Frame {
    let (w, h) = yuv.dimensions();
    let mut rgb = vec![0u8; w * h * 3];
    yuv.write_rgb8(&mut rgb);
    let stride = yuv.strides().0;
    let y = yuv.y();
    let luma = GrayImage::from_fn(w, h, |x, r| f32::from(y[r * stride + x]) / 255.0);
    Frame {
        index,
        time_s,
        rgb: image::RgbImage::from_raw(w as u32, h as u32, rgb).expect("w·h·3 bytes"),
        luma,
    }
}
