//! vnav-camera: camera ingest and camera calibration (Appendix B.2).
//!
//! Modules, one job each:
//! - [`image`]: the 8-bit gray/BGR image the sources yield (OpenCV Mat ↔ packed bytes, PNG);
//! - [`euroc`]: the EuRoC layout read ([`euroc::EurocSequence::open`]: frames, IMU, ground
//!   truth, calibration) and written ([`euroc::EurocWriter`]) — shared with `vnav eval vo`,
//!   `vnav eval obstacle` and `vnav sim export`;
//! - [`calib`]: a camera's calibration in OpenCV's calibration YAML (via FileStorage);
//! - [`source`]: frame sources: V4L2 camera, video file, EuRoC folder; a bad frame is one
//!   `Err` item and the stream goes on;
//! - [`pacing`]: recorded stamps → monotonic stamps, real-time schedule, the lock-step
//!   consumer gate;
//! - [`calibration`]: chessboard corners + `calibrateCamera`, and Zhang's closed form of
//!   Eq. B.14-B.20;
//! - [`config`]: the service's TOML.
//!
//! The binary `vnav-camera` (src/main.rs) wires a source to `camera/down/frame` or
//! `camera/front/frame`.
//!
//! Decisions where the seed is silent (what a user of a real drone expects):
//! - Exposure stamps: a camera's are the driver's buffer time on CLOCK_MONOTONIC (see
//!   [`source`]); a file's recorded stamps are shifted onto the monotonic clock at the
//!   first frame (`t₀ + (s − s₀)`), keeping recorded intervals whatever the pacing
//!   ([`pacing::StampMap`]).
//! - Frame `seq` is the frame's index in the source: a skipped (undecodable) frame leaves
//!   a gap, so consumers see the loss.
//! - An undecodable frame is one error line and skipped; a missing device or file at start
//!   is one error line and exit status 1 (the launcher's restart policy decides); a camera
//!   that returns nothing for ~1 s is taken as lost (exit 1); a file's end is a clean exit 0.
//! - Colour conversion is OpenCV's (BT.601 luma for gray), so what VO sees from a file
//!   equals what it would see from `cv::imread(.., IMREAD_GRAYSCALE)`.
//! - Calibration needs ≥ 3 views with the whole board found (Eq. B.16's unique solution);
//!   views without the board are listed and skipped, not fatal.

pub mod calib;
pub mod calibration;
pub mod config;
pub mod euroc;
pub mod image;
pub mod pacing;
pub mod source;

pub use calib::{CalibError, CameraCalibration};
pub use calibration::{Board, CalibrationError, CalibrationReport, calibrate};
pub use config::{CameraServiceConfig, CameraSide};
pub use euroc::{EurocError, EurocSequence, EurocWriter, FrameEntry, GroundTruthRow, ImuRow};
pub use image::{Image, PixelFormat};
pub use pacing::{ConsumerGate, Gate, PacingConfig, PacingMode, RealTimePacer, StampMap};
pub use source::{FrameSource, SourceError, SourceFrame, SourceSpec, StampClock};
