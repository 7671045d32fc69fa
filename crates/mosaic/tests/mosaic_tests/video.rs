//! A video without navigation (`mosaic::inputs::video_keyframes`, then the images-only path). The
//! shared Sparus clip is H.265 (`hev1`), which is refused by name; its frames (decoded from it by
//! another decoder) are encoded here as an H.264 MP4 at the clip's 5 frames a second (OpenH264's
//! encoder, the `mp4` writer), and that MP4 decodes back to the same pictures at their times, its
//! keyframes, chosen by the measured overlap, give one piece that turns as the clip's camera poses
//! did; a truncated, damaged or foreign file is refused with a message naming it and what failed.

use crate::unnavigated::{assert_one_piece_with_every_frame, assert_turns_as_the_poses};
use inspecsub_mosaic as mosaic;
use mosaic::inputs::{CameraSource, Scale, unnavigated_inputs, video_keyframes};
use mosaic::pairs::{footprint, overlap_area};
use mosaic::pipeline::{MosaicConfig, Quiet};
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("inspecsub-video-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn sparus() -> Option<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/underwater/sparus");
    if root.join("sparus_snippet.mp4").is_file() {
        Some(root)
    } else {
        eprintln!("SKIPPED: {} is absent", root.display());
        None
    }
}

/// The clip's frame rate.
const FPS: u32 = 5;

/// Writes `frames` (PNG files, one size) as an H.264 MP4 at [`FPS`] frames a second to `out`: OpenH264's
/// encoder (near-lossless bitrate, no frame skipped), its Annex B stream split into the parameter sets
/// (`avcC`) and length-prefixed samples.
fn write_h264_mp4(frames: &[PathBuf], out: &Path) {
    use openh264::encoder::{BitRate, Encoder, EncoderConfig, FrameRate};
    use openh264::formats::{RgbSliceU8, YUVBuffer};
    let first = image::open(&frames[0]).unwrap().to_rgb8();
    let (w, h) = first.dimensions();
    let config = EncoderConfig::new()
        .bitrate(BitRate::from_bps(8_000_000))
        .max_frame_rate(FrameRate::from_hz(FPS as f32))
        .skip_frames(false);
    let mut encoder = Encoder::with_api_config(openh264::OpenH264API::from_source(), config).unwrap();
    let (mut sps, mut pps) = (Vec::new(), Vec::new());
    let mut samples = Vec::new();
    for f in frames {
        let rgb = image::open(f).unwrap().to_rgb8();
        let yuv = YUVBuffer::from_rgb8_source(RgbSliceU8::new(rgb.as_raw(), (w as usize, h as usize)));
        let stream = encoder.encode(&yuv).unwrap().to_vec();
        let (mut sample, mut sync) = (Vec::new(), false);
        for nal in openh264::nal_units(&stream) {
            let body = &nal[nal.iter().position(|&b| b == 1).unwrap() + 1..];
            match body[0] & 0x1f {
                7 => sps = body.to_vec(),
                8 => pps = body.to_vec(),
                t => {
                    sync |= t == 5;
                    sample.extend_from_slice(&(body.len() as u32).to_be_bytes());
                    sample.extend_from_slice(body);
                }
            }
        }
        samples.push((sample, sync));
    }
    let brand = |s: &str| s.parse::<mp4::FourCC>().unwrap();
    let file = std::io::BufWriter::new(std::fs::File::create(out).unwrap());
    let timescale = 1000;
    let mut mp4 = mp4::Mp4Writer::write_start(
        file,
        &mp4::Mp4Config {
            major_brand: brand("isom"),
            minor_version: 512,
            compatible_brands: vec![brand("isom"), brand("iso2"), brand("avc1"), brand("mp41")],
            timescale,
        },
    )
    .unwrap();
    mp4.add_track(&mp4::TrackConfig {
        track_type: mp4::TrackType::Video,
        timescale,
        language: "und".into(),
        media_conf: mp4::MediaConfig::AvcConfig(mp4::AvcConfig {
            width: w as u16,
            height: h as u16,
            seq_param_set: sps,
            pic_param_set: pps,
        }),
    })
    .unwrap();
    let step = timescale / FPS;
    for (k, (bytes, is_sync)) in samples.into_iter().enumerate() {
        let sample = mp4::Mp4Sample {
            start_time: u64::from(step) * k as u64,
            duration: step,
            rendering_offset: 0,
            is_sync,
            bytes: mp4::Bytes::from(bytes),
        };
        mp4.write_sample(1, &sample).unwrap();
    }
    mp4.write_end().unwrap();
}

/// The Sparus frames as an H.264 MP4 in `work`.
fn sparus_h264(root: &Path, work: &Path) -> PathBuf {
    let frames: Vec<PathBuf> = (0..22)
        .map(|k| root.join(format!("frames/frame_{k:04}.png")))
        .collect();
    let out = work.join("sparus_h264.mp4");
    write_h264_mp4(&frames, &out);
    out
}

/// Mean absolute difference of two RGB images of one size, grey levels.
fn mean_abs_diff(a: &image::RgbImage, b: &image::RgbImage) -> f64 {
    assert_eq!(a.dimensions(), b.dimensions());
    let s: u64 = a
        .as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(&x, &y)| u64::from(x.abs_diff(y)))
        .sum();
    s as f64 / a.as_raw().len() as f64
}

#[test]
fn sparus_video_keyframes_give_one_piece_that_turns_as_the_camera_did() {
    let Some(root) = sparus() else { return };
    let config = MosaicConfig::default();
    let work = tmp("sparus");
    let target = mosaic::inputs::DEFAULT_KEYFRAME_OVERLAP;
    let video = video_keyframes(
        &sparus_h264(&root, &work),
        &work.join("keyframes"),
        target,
        &config.register,
    )
    .unwrap();
    let n = video.keyframes.len();
    println!(
        "sparus video: {} frames of {}×{} decoded in {:.3} s ({:.2} ms a frame), overlaps tracked in {:.3} s; \
         {n} keyframes {:?}",
        video.frames,
        video.width,
        video.height,
        video.decode_s,
        1e3 * video.decode_s / video.frames as f64,
        video.track_s,
        video
            .keyframes
            .iter()
            .map(|k| (k.frame, k.overlap.map(|o| (100.0 * o).round())))
            .collect::<Vec<_>>()
    );
    assert_eq!(video.frames, 22, "the clip's 22 frames decoded");
    // Keyframes, not every frame; the first and the last, so the mosaic covers the clip.
    assert!(n >= 2 && n < video.frames, "{n} keyframes of {}", video.frames);
    assert_eq!(video.keyframes[0].frame, 0);
    assert_eq!(video.keyframes[n - 1].frame, video.frames - 1);
    for k in &video.keyframes {
        // Its time on the clip's clock, and the picture the frame had before it was encoded.
        assert!((k.time_s - k.frame as f64 / f64::from(FPS)).abs() < 1e-9, "{k:?}");
        let ours = image::open(&k.file).unwrap().to_rgb8();
        let theirs = image::open(root.join(format!("frames/frame_{:04}.png", k.frame)))
            .unwrap()
            .to_rgb8();
        // The 4:2:0 chroma and the 8-bit round trip through YUV cost a few grey levels; a wrong
        // plane, stride or colour matrix costs tens.
        let d = mean_abs_diff(&ours, &theirs);
        assert!(d < 4.0, "keyframe {}: {d:.2} grey levels off the frame", k.frame);
    }
    // A keyframe with frames between it and the one before overlaps that one by at least the target
    // (the frame after it fell below).
    for w in video.keyframes.windows(2) {
        let o = w[1].overlap.expect("registered to the keyframe before");
        assert!(
            o < 1.0 && (w[1].frame == w[0].frame + 1 || o >= target),
            "{:?}",
            w[1]
        );
    }
    let (inputs, _) = unnavigated_inputs(
        &video.images_csv,
        CameraSource::FieldOfView(42.0),
        Scale::Pixels,
        &config.register,
        &|_, _| {},
    )
    .unwrap();
    let products = mosaic::pipeline::run(&inputs, &config, &work.join("mosaic.tif"), &mut Quiet).unwrap();
    assert_one_piece_with_every_frame("sparus video", &products, n);
    // Each keyframe's time is its `time` in the images.csv.
    let time_of = |p: &mosaic::ImagePlacement| {
        inputs
            .poses
            .iter()
            .find(|q| q.file == p.file)
            .map(|q| q.time)
            .unwrap()
    };
    assert_turns_as_the_poses("sparus video", &root, &products, &inputs, &time_of);
    // The overlaps the keyframes were chosen by (on small copies, before any adjustment) are those of
    // the finished mosaic's placements.
    let camera = products
        .registration
        .camera
        .clone()
        .unwrap_or(inputs.camera.clone());
    let (w, h) = (camera.width as usize, camera.height as usize);
    for (k, pair) in video.keyframes.windows(2).zip(products.placements.windows(2)) {
        let (a, b) = (
            footprint(&pair[0].image_to_world, w, h),
            footprint(&pair[1].image_to_world, w, h),
        );
        let placed = overlap_area(&a, &b) / overlap_area(&b, &b);
        let tracked = k[1].overlap.unwrap();
        println!(
            "keyframes {} → {}: overlap {:.1} % tracked, {:.1} % in the mosaic",
            k[0].frame,
            k[1].frame,
            100.0 * tracked,
            100.0 * placed
        );
        assert!(
            (placed - tracked).abs() < 0.1,
            "{tracked:.3} tracked, {placed:.3} placed"
        );
    }
    let _ = std::fs::remove_dir_all(&work);
}

/// The error `video_keyframes` gives for `file`, as text.
fn refusal(file: &Path, work: &Path) -> String {
    let e = video_keyframes(
        file,
        &work.join("keyframes"),
        0.7,
        &MosaicConfig::default().register,
    )
    .expect_err("refused");
    let text = e.to_string();
    println!("{}: {text}", file.display());
    assert!(
        text.contains(&file.display().to_string()),
        "the message names the file: {text}"
    );
    text
}

#[test]
fn a_foreign_truncated_or_damaged_video_is_refused_by_name() {
    let Some(root) = sparus() else { return };
    let work = tmp("bad");
    // The shared clip itself: H.265.
    let text = refusal(&root.join("sparus_snippet.mp4"), &work);
    assert!(text.contains("unsupported video codec `hev1`"), "{text}");
    // A PNG named as a video.
    let png = work.join("frame.mp4");
    std::fs::copy(root.join("frames/frame_0000.png"), &png).unwrap();
    assert!(refusal(&png, &work).contains("not a readable MP4"));
    // A recording cut short before its index (`moov`, written last) was.
    let good = std::fs::read(sparus_h264(&root, &work)).unwrap();
    let cut = work.join("cut.mp4");
    std::fs::write(&cut, &good[..good.len() / 2]).unwrap();
    assert!(refusal(&cut, &work).contains("not a readable MP4"));
    // A recording cut short whose index survived: the samples past the cut are not there.
    let moov = (0..good.len() - 8)
        .rev()
        .find(|&i| &good[i..i + 4] == b"moov")
        .unwrap();
    let mdat = good.windows(4).position(|w| w == b"mdat").unwrap();
    let mut short = [&good[..moov / 2], &good[moov - 4..]].concat();
    // The media box's size (32-bit in this writer's files) made that of what is left of it.
    let size = u32::try_from(moov / 2 - (mdat - 4)).unwrap();
    short[mdat - 4..mdat].copy_from_slice(&size.to_be_bytes());
    let damaged = work.join("damaged.mp4");
    std::fs::write(&damaged, short).unwrap();
    let text = refusal(&damaged, &work);
    assert!(text.contains("corrupt sample") && text.contains(" s: "), "{text}");
    // A target overlap outside the range.
    let e = video_keyframes(&cut, &work.join("k"), 0.95, &MosaicConfig::default().register).unwrap_err();
    assert!(e.to_string().contains("outside 0.6..0.9"), "{e}");
    let _ = std::fs::remove_dir_all(&work);
}
