//! Frame sources: a V4L2 camera through OpenCV videoio, a video file
//! through OpenCV `VideoCapture`, and an image folder in the EuRoC layout. Each is an
//! iterator of `Result<SourceFrame, SourceError>`: a frame that cannot be read or decoded
//! is one `Err` item (the caller logs it and goes on; the next item is the next frame),
//! and the iterator ends at the end of the file or sequence. A source that cannot carry on
//! (a camera unplugged) yields a fatal error ([`SourceError::is_fatal`]) and then ends.
//!
//! Timestamps (`SourceFrame::stamp_ns`):
//! - EuRoC folder: the `data.csv` timestamps (the sequence's own clock);
//! - video file: the decoder's presentation time (`CAP_PROP_POS_MSEC`), or frame index /
//!   frame rate when the container gives none (the file's own clock, from 0);
//! - V4L2 camera: the driver's buffer timestamp (`CAP_PROP_POS_MSEC`, CLOCK_MONOTONIC on
//!   Linux) when it is within the last second of the monotonic clock, else the monotonic
//!   clock when `read` returned. These are already monotonic-clock stamps
//!   ([`StampClock::Monotonic`]); file stamps are mapped onto that clock by
//!   [`crate::pacing::StampMap`].

use std::path::{Path, PathBuf};

use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};

use crate::euroc::{EurocError, EurocSequence, FrameEntry};
use crate::image::{Image, PixelFormat};

#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error("{0}")]
    NotFound(String),
    #[error("cannot open {what}: {why}")]
    Open { what: String, why: String },
    #[error("frame {index} of {what} skipped: {why}")]
    BadFrame { index: u64, what: String, why: String },
    #[error("{what} failed: {why}")]
    Failed { what: String, why: String },
    #[error(transparent)]
    Euroc(#[from] EurocError),
}

impl SourceError {
    /// True when the source cannot go on (the stream ends after this error).
    pub fn is_fatal(&self) -> bool {
        !matches!(self, SourceError::BadFrame { .. })
    }
}

/// Which clock a source's stamps are on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StampClock {
    /// CLOCK_MONOTONIC already (a live camera).
    Monotonic,
    /// The recording's own clock (file, sequence): to be mapped.
    Recording,
}

/// One frame from a source.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceFrame {
    /// Position in the source (0-based; skipped frames keep their index).
    pub index: u64,
    /// Exposure time (ns) on [`SourceFrame::clock`].
    pub stamp_ns: u64,
    pub clock: StampClock,
    pub image: Image,
}

/// Where frames come from, parsed from a config string (see [`SourceSpec::parse`]).
#[derive(Debug, Clone, PartialEq)]
pub enum SourceSpec {
    /// V4L2 device: a path (`/dev/video0`) or an index (`0`).
    Device(String),
    /// A video file OpenCV can decode.
    Video(PathBuf),
    /// A folder in the EuRoC layout, with the camera folder name (`cam0`).
    Euroc { folder: PathBuf, camera: String },
}

impl SourceSpec {
    /// `/dev/video*` or a bare number: a camera; a directory: an EuRoC folder; anything
    /// else: a video file. `euroc:<folder>[#camN]`, `video:<file>` and `device:<dev>`
    /// force the kind.
    pub fn parse(s: &str) -> SourceSpec {
        let s = s.trim();
        if let Some(d) = s.strip_prefix("device:") {
            return SourceSpec::Device(d.to_string());
        }
        if let Some(f) = s.strip_prefix("video:") {
            return SourceSpec::Video(PathBuf::from(f));
        }
        if let Some(f) = s.strip_prefix("euroc:") {
            let (folder, camera) = f.split_once('#').unwrap_or((f, "cam0"));
            return SourceSpec::Euroc { folder: PathBuf::from(folder), camera: camera.to_string() };
        }
        if s.starts_with("/dev/video") || (!s.is_empty() && s.chars().all(|c| c.is_ascii_digit())) {
            return SourceSpec::Device(s.to_string());
        }
        if Path::new(s).is_dir() {
            return SourceSpec::Euroc { folder: PathBuf::from(s), camera: "cam0".into() };
        }
        SourceSpec::Video(PathBuf::from(s))
    }
}

/// A source of frames.
pub trait FrameSource: Iterator<Item = Result<SourceFrame, SourceError>> {
    /// What it reads, for log lines.
    fn describe(&self) -> String;
    /// True for a camera: it paces itself, its stamps are monotonic.
    fn is_live(&self) -> bool;
}

/// Settings a camera device takes (ignored by files).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DeviceSettings {
    pub width: Option<u32>,
    pub height: Option<u32>,
    pub fps: Option<f64>,
}

/// Opens the source `spec` yielding images in `format`.
pub fn open(spec: &SourceSpec, format: PixelFormat, device: DeviceSettings) -> Result<Box<dyn FrameSource + Send>, SourceError> {
    Ok(match spec {
        SourceSpec::Device(d) => Box::new(DeviceSource::open(d, format, device)?),
        SourceSpec::Video(p) => Box::new(VideoSource::open(p, format)?),
        SourceSpec::Euroc { folder, camera } => Box::new(EurocSource::open(folder, camera, format)?),
    })
}

fn cv_err(e: opencv::Error) -> String {
    e.message
}

// ---------------------------------------------------------------- EuRoC folder

/// Frames listed in an EuRoC `data.csv`, decoded one by one.
pub struct EurocSource {
    what: String,
    frames: std::vec::IntoIter<FrameEntry>,
    next_index: u64,
    format: PixelFormat,
}

impl EurocSource {
    pub fn open(folder: &Path, camera: &str, format: PixelFormat) -> Result<Self, SourceError> {
        let seq = EurocSequence::open_camera(folder, camera)?;
        Ok(Self::from_sequence(&seq, format))
    }

    pub fn from_sequence(seq: &EurocSequence, format: PixelFormat) -> Self {
        EurocSource { what: seq.cam_dir.display().to_string(), frames: seq.frames.clone().into_iter(), next_index: 0, format }
    }

    /// Frames left.
    pub fn remaining(&self) -> usize {
        self.frames.len()
    }
}

impl Iterator for EurocSource {
    type Item = Result<SourceFrame, SourceError>;
    fn next(&mut self) -> Option<Self::Item> {
        let e = self.frames.next()?;
        let index = self.next_index;
        self.next_index += 1;
        let bad = |why: String| SourceError::BadFrame { index, what: e.path.display().to_string(), why };
        let bytes = match std::fs::read(&e.path) {
            Ok(b) => b,
            Err(err) => return Some(Err(bad(err.to_string()))),
        };
        Some(match Image::decode(&bytes, self.format) {
            Ok(image) => Ok(SourceFrame { index, stamp_ns: e.stamp_ns, clock: StampClock::Recording, image }),
            Err(why) => Err(bad(why)),
        })
    }
}

impl FrameSource for EurocSource {
    fn describe(&self) -> String {
        format!("EuRoC sequence {}", self.what)
    }
    fn is_live(&self) -> bool {
        false
    }
}

// ---------------------------------------------------------------- video file

/// Consecutive failed reads after which a video is taken to have ended.
const VIDEO_MAX_FAILURES: u32 = 10;

pub struct VideoSource {
    what: String,
    cap: VideoCapture,
    format: PixelFormat,
    index: u64,
    frame_count: Option<u64>,
    period_ns: u64,
    last_stamp: Option<u64>,
    /// A good frame read past a bad one.
    pending: Option<(u64, Mat)>,
    done: bool,
}

impl VideoSource {
    pub fn open(path: &Path, format: PixelFormat) -> Result<Self, SourceError> {
        let what = format!("video file {}", path.display());
        if !path.is_file() {
            return Err(SourceError::NotFound(format!("{what} does not exist")));
        }
        let name = path.to_str().ok_or_else(|| SourceError::Open { what: what.clone(), why: "path is not UTF-8".into() })?;
        let cap = VideoCapture::from_file(name, videoio::CAP_ANY).map_err(|e| SourceError::Open { what: what.clone(), why: cv_err(e) })?;
        if !cap.is_opened().unwrap_or(false) {
            return Err(SourceError::Open { what, why: "no OpenCV backend decodes it (not a video, or an unsupported codec)".into() });
        }
        let fps = cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0);
        let n = cap.get(videoio::CAP_PROP_FRAME_COUNT).unwrap_or(0.0);
        // Without a frame rate in the container, assume 30 Hz (said in the log by the caller).
        let fps = if fps.is_finite() && fps > 0.0 && fps < 10_000.0 { fps } else { 30.0 };
        Ok(VideoSource {
            what,
            cap,
            format,
            index: 0,
            frame_count: (n.is_finite() && n > 0.0).then_some(n as u64),
            period_ns: (1e9 / fps).round() as u64,
            last_stamp: None,
            pending: None,
            done: false,
        })
    }

    /// Frame rate the file declares (or 30 Hz).
    pub fn fps(&self) -> f64 {
        1e9 / self.period_ns as f64
    }

    /// Frame slots the container declares (AVI counts dropped/null frames too, so fewer
    /// may decode).
    pub fn frame_count(&self) -> Option<u64> {
        self.frame_count
    }

    /// The stamp of the frame just read: the decoder's presentation time when it moves
    /// forward, else the previous stamp plus one frame period.
    fn stamp(&mut self) -> u64 {
        let pts = self.cap.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(-1.0);
        let from_index = self.index * self.period_ns;
        let t = if pts.is_finite() && pts >= 0.0 { (pts * 1e6).round() as u64 } else { from_index };
        let t = match self.last_stamp {
            Some(p) if t <= p => p + self.period_ns,
            _ => t,
        };
        self.last_stamp = Some(t);
        t
    }
}

impl VideoSource {
    /// Reads the next decodable frame: `(index, mat)`.
    fn read(&mut self) -> Option<(u64, Mat)> {
        let mut m = Mat::default();
        let ok = self.cap.read(&mut m).unwrap_or(false) && !m.empty();
        let index = self.index;
        self.index += 1;
        ok.then_some((index, m))
    }

    fn frame(&mut self, index: u64, m: Mat) -> Result<SourceFrame, SourceError> {
        let stamp_ns = self.stamp();
        match Image::from_mat(&m, self.format) {
            Ok(image) => Ok(SourceFrame { index, stamp_ns, clock: StampClock::Recording, image }),
            Err(why) => Err(SourceError::BadFrame { index, what: self.what.clone(), why }),
        }
    }
}

impl Iterator for VideoSource {
    type Item = Result<SourceFrame, SourceError>;
    fn next(&mut self) -> Option<Self::Item> {
        if let Some((index, m)) = self.pending.take() {
            return Some(self.frame(index, m));
        }
        if self.done {
            return None;
        }
        if let Some((index, m)) = self.read() {
            return Some(self.frame(index, m));
        }
        // A failed read is the end of the file, unless a later read succeeds: then the
        // frame in between did not decode (one error item, the good frame next).
        let failed = self.index - 1;
        for _ in 1..VIDEO_MAX_FAILURES {
            if let Some(good) = self.read() {
                self.pending = Some(good);
                return Some(Err(SourceError::BadFrame { index: failed, what: self.what.clone(), why: "the decoder returned no image".into() }));
            }
        }
        self.done = true;
        None
    }
}

impl FrameSource for VideoSource {
    fn describe(&self) -> String {
        self.what.clone()
    }
    fn is_live(&self) -> bool {
        false
    }
}

// ---------------------------------------------------------------- V4L2 device

/// Consecutive failed reads (≈ 1 s at 30 Hz) after which the camera is taken as lost.
const DEVICE_MAX_FAILURES: u32 = 30;

pub struct DeviceSource {
    what: String,
    cap: VideoCapture,
    format: PixelFormat,
    index: u64,
    failures: u32,
    last_stamp: Option<u64>,
    lost: bool,
}

/// `/dev/videoN` or `N` → (path, index).
pub fn device_path(dev: &str) -> Result<(PathBuf, i32), SourceError> {
    let dev = dev.trim();
    let (path, tail) = if let Ok(i) = dev.parse::<i32>() {
        (PathBuf::from(format!("/dev/video{i}")), i.to_string())
    } else {
        (PathBuf::from(dev), dev.trim_start_matches("/dev/video").to_string())
    };
    let index = tail
        .parse::<i32>()
        .map_err(|_| SourceError::Open { what: format!("camera {dev}"), why: "a camera is /dev/videoN or its number N".into() })?;
    Ok((path, index))
}

impl DeviceSource {
    pub fn open(dev: &str, format: PixelFormat, settings: DeviceSettings) -> Result<Self, SourceError> {
        let (path, index) = device_path(dev)?;
        let what = format!("camera {}", path.display());
        if !path.exists() {
            return Err(SourceError::NotFound(format!("{what} does not exist (no camera plugged in, or another device number)")));
        }
        let mut cap =
            VideoCapture::new(index, videoio::CAP_V4L2).map_err(|e| SourceError::Open { what: what.clone(), why: cv_err(e) })?;
        if !cap.is_opened().unwrap_or(false) {
            return Err(SourceError::Open { what, why: "V4L2 refused it (busy, no permission, or not a capture device)".into() });
        }
        if let Some(w) = settings.width {
            let _ = cap.set(videoio::CAP_PROP_FRAME_WIDTH, w as f64);
        }
        if let Some(h) = settings.height {
            let _ = cap.set(videoio::CAP_PROP_FRAME_HEIGHT, h as f64);
        }
        if let Some(f) = settings.fps {
            let _ = cap.set(videoio::CAP_PROP_FPS, f);
        }
        Ok(DeviceSource { what, cap, format, index: 0, failures: 0, last_stamp: None, lost: false })
    }
}

/// The V4L2 buffer time (ms on CLOCK_MONOTONIC) when plausible, else `now`.
pub fn device_stamp(buffer_ms: f64, now_ns: u64, last: Option<u64>) -> u64 {
    let b = if buffer_ms.is_finite() && buffer_ms > 0.0 { (buffer_ms * 1e6) as u64 } else { 0 };
    let t = if b <= now_ns && now_ns - b < 1_000_000_000 { b } else { now_ns };
    match last {
        Some(p) if t <= p => p + 1,
        _ => t,
    }
}

impl Iterator for DeviceSource {
    type Item = Result<SourceFrame, SourceError>;
    fn next(&mut self) -> Option<Self::Item> {
        if self.lost {
            return None;
        }
        let mut m = Mat::default();
        let ok = self.cap.read(&mut m).unwrap_or(false) && !m.empty();
        let now = vnav_bus::clock::monotonic_ns();
        let index = self.index;
        self.index += 1;
        if !ok {
            self.failures += 1;
            if self.failures >= DEVICE_MAX_FAILURES {
                self.lost = true;
                return Some(Err(SourceError::Failed { what: self.what.clone(), why: format!("{} reads in a row returned no image (unplugged?)", self.failures) }));
            }
            return Some(Err(SourceError::BadFrame { index, what: self.what.clone(), why: "the camera returned no image".into() }));
        }
        self.failures = 0;
        let stamp_ns = device_stamp(self.cap.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(0.0), now, self.last_stamp);
        self.last_stamp = Some(stamp_ns);
        Some(match Image::from_mat(&m, self.format) {
            Ok(image) => Ok(SourceFrame { index, stamp_ns, clock: StampClock::Monotonic, image }),
            Err(why) => Err(SourceError::BadFrame { index, what: self.what.clone(), why }),
        })
    }
}

impl FrameSource for DeviceSource {
    fn describe(&self) -> String {
        self.what.clone()
    }
    fn is_live(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::euroc::EurocWriter;

    fn testdata(p: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("testdata").join(p)
    }

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("vnav-camera-src-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn parses_source_strings() {
        assert_eq!(SourceSpec::parse("/dev/video2"), SourceSpec::Device("/dev/video2".into()));
        assert_eq!(SourceSpec::parse("0"), SourceSpec::Device("0".into()));
        assert_eq!(SourceSpec::parse("flight.mp4"), SourceSpec::Video("flight.mp4".into()));
        let d = std::env::temp_dir();
        assert_eq!(SourceSpec::parse(d.to_str().unwrap()), SourceSpec::Euroc { folder: d.clone(), camera: "cam0".into() });
        assert_eq!(SourceSpec::parse("euroc:/x/MH_01#cam1"), SourceSpec::Euroc { folder: "/x/MH_01".into(), camera: "cam1".into() });
        assert_eq!(device_path("3").unwrap(), (PathBuf::from("/dev/video3"), 3));
        assert!(device_path("/dev/videoX").is_err());
    }

    #[test]
    fn missing_inputs_are_one_clear_error() {
        let e = open(&SourceSpec::Device("/dev/video97".into()), PixelFormat::Gray8, DeviceSettings::default()).err().unwrap();
        assert!(e.is_fatal());
        assert_eq!(e.to_string(), "camera /dev/video97 does not exist (no camera plugged in, or another device number)");
        let e = open(&SourceSpec::Video("/nonexistent/x.avi".into()), PixelFormat::Gray8, DeviceSettings::default()).err().unwrap();
        assert_eq!(e.to_string(), "video file /nonexistent/x.avi does not exist");
        let d = temp_dir("notvideo");
        std::fs::write(d.join("x.avi"), b"this is not a video").unwrap();
        let e = open(&SourceSpec::Video(d.join("x.avi")), PixelFormat::Gray8, DeviceSettings::default()).err().unwrap();
        assert!(e.to_string().starts_with("cannot open video file"), "{e}");
        let e = open(&SourceSpec::Euroc { folder: d.clone(), camera: "cam0".into() }, PixelFormat::Gray8, DeviceSettings::default()).err().unwrap();
        assert!(e.to_string().contains("is not an EuRoC sequence"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn video_file_frames_and_timestamps() {
        let v = VideoSource::open(&testdata("tree.avi"), PixelFormat::Bgr8).unwrap();
        let (fps, slots) = (v.fps(), v.frame_count().unwrap());
        // tree.avi: 444 slots at 15 Hz, most of them null (repeat) frames.
        assert!((fps - 15.0).abs() < 0.01 && slots == 444, "fps {fps}, {slots} slots");
        let frames: Vec<SourceFrame> = v.map(|f| f.unwrap()).collect();
        assert!(frames.len() > 20, "{} frames", frames.len());
        let (w, h) = (frames[0].image.width, frames[0].image.height);
        for (i, f) in frames.iter().enumerate() {
            assert_eq!(f.index, i as u64, "no frame skipped");
            assert_eq!(f.clock, StampClock::Recording);
            assert_eq!((f.image.width, f.image.height, f.image.format), (w, h, PixelFormat::Bgr8));
            assert_eq!(f.image.data.len(), (w * h * 3) as usize);
        }
        // Presentation times: from 0, increasing, on multiples of the 1/15 s slot (±1 ms),
        // the last one near the end of the 444 slots (29.6 s) — not index / fps.
        assert_eq!(frames[0].stamp_ns, 0);
        let slot = 1e9 / fps;
        for p in frames.windows(2) {
            assert!(p[1].stamp_ns > p[0].stamp_ns);
        }
        for f in &frames {
            let k = (f.stamp_ns as f64 / slot).round();
            assert!((f.stamp_ns as f64 - k * slot).abs() < 1e6, "{} ns is not on a slot", f.stamp_ns);
        }
        let last = frames.last().unwrap().stamp_ns as f64 * 1e-9;
        assert!(last > 25.0 && last < slots as f64 / fps, "last frame at {last} s");
        // The images move (a video, not one frame repeated), and gray = BGR's luma.
        assert_ne!(frames[0].image, frames[frames.len() - 1].image);
        let g = VideoSource::open(&testdata("tree.avi"), PixelFormat::Gray8).unwrap().next().unwrap().unwrap();
        let bgr = &frames[0].image.data;
        let luma = (0.114 * bgr[0] as f64 + 0.587 * bgr[1] as f64 + 0.299 * bgr[2] as f64).round() as i32;
        assert!((g.image.data[0] as i32 - luma).abs() <= 1);
    }

    #[test]
    fn euroc_folder_skips_a_corrupt_frame_and_keeps_timestamps() {
        let root = temp_dir("euroc");
        let mut w = EurocWriter::create(&root).unwrap();
        let mut written = Vec::new();
        for k in 0..5u64 {
            let data: Vec<u8> = (0..16 * 12).map(|i| ((i as u64 * 3 + k * 50) % 256) as u8).collect();
            let img = Image::new(16, 12, PixelFormat::Gray8, data).unwrap();
            let t = 1_000_000_000 + k * 33_333_333;
            let path = w.write_frame(t, &img).unwrap();
            written.push((t, img, path));
        }
        w.finish().unwrap();
        // Frame 2 corrupt (truncated PNG), frame 3 missing.
        let png = std::fs::read(&written[2].2).unwrap();
        std::fs::write(&written[2].2, &png[..png.len() / 2]).unwrap();
        std::fs::remove_file(&written[3].2).unwrap();
        let src = EurocSource::open(&root, "cam0", PixelFormat::Gray8).unwrap();
        assert_eq!(src.remaining(), 5);
        let items: Vec<_> = src.collect();
        assert_eq!(items.len(), 5);
        for k in [0usize, 1, 4] {
            let f = items[k].as_ref().unwrap();
            assert_eq!((f.index, f.stamp_ns), (k as u64, written[k].0));
            assert_eq!(f.image, written[k].1);
        }
        for k in [2usize, 3] {
            let e = items[k].as_ref().unwrap_err();
            assert!(!e.is_fatal());
            let msg = e.to_string();
            assert!(msg.starts_with(&format!("frame {k} of ")) && msg.contains(&format!("{}.png", written[k].0)), "{msg}");
        }
        // Colour out of a gray PNG: replicated channels.
        let f = EurocSource::open(&root, "cam0", PixelFormat::Bgr8).unwrap().next().unwrap().unwrap();
        assert_eq!(&f.image.data[3..6], &[written[0].1.data[1]; 3]);
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn device_stamps_prefer_the_driver_clock() {
        let now = 50_000_000_000u64;
        assert_eq!(device_stamp(49_990.0, now, None), 49_990_000_000); // 10 ms old buffer
        assert_eq!(device_stamp(0.0, now, None), now); // no buffer time
        assert_eq!(device_stamp(1.7e12, now, None), now); // wall clock, not monotonic
        assert_eq!(device_stamp(49_990.0, now, Some(49_995_000_000)), 49_995_000_001); // never backwards
    }
}
