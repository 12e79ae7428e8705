//! `vnav-vo`: the visual odometry service. Subscribes `camera/down/frame`
//! (latest frame, pixels read in place) and `vehicle/state` (altitude for ζ,
//! IMU attitude for fusion), publishes `vo/pose` for every processed frame.
//! Config: `deploy/config/vo.toml` (see `vnav_vo::service`).

use std::time::Instant;

use anyhow::{Context, Result, bail};
use opencv::core::Mat;
use opencv::prelude::*;
use vnav_bus::node::Input;
use vnav_bus::{Event, Flow, Node};
use vnav_schemas::messages::{Euler as MsgEuler, Stamp, VoPose, VoQuality, VoStatus as MsgStatus};
use vnav_schemas::frame::{LumaWeights, to_gray};
use vnav_schemas::{PixelFormat, topics};
use vnav_vo::service::{ServiceConfig, StateSample, VoService};
use vnav_vo::{CameraModel, GrayImage, VoStatus};

/// The service's inputs.
#[derive(Clone, Copy)]
enum In {
    Frame,
    State,
}

fn main() -> Result<()> {
    let mut node = Node::init("vo")?;
    let cfg: ServiceConfig = node.config()?;
    let Some(calib_path) = &cfg.calibration else { bail!("no `calibration` (OpenCV YAML path) in the vo config") };
    let text = std::fs::read_to_string(calib_path).with_context(|| format!("cannot read the calibration {}", calib_path.display()))?;
    let camera = CameraModel::from_opencv_yaml(&text).with_context(|| format!("calibration {}", calib_path.display()))?;
    if let Some(n) = cfg.opencv_threads {
        opencv::core::set_num_threads(n)?;
    }
    let vo_cfg = cfg.vo_config()?;
    tracing::info!("mode {}, calibration {} ({}×{}, fx {:.1})", cfg.mode, calib_path.display(), camera.width, camera.height, camera.fx);
    let mut service = VoService::new(vo_cfg, camera, cfg.altitude)?.with_min_altitude(cfg.min_altitude_m.unwrap_or(0.3));

    let frames = node.subscribe_frames(&topics::CAMERA_DOWN)?;
    let state = node.subscribe(&topics::VEHICLE_STATE)?;
    let poses = node.publisher(&topics::VO_POSE)?;
    tracing::info!("subscribed camera/down/frame and vehicle/state, publishing vo/pose");
    // Restarted mid-flight (kill -9, a crash): resume from the last pose published, not the
    // origin, and go on counting (consumers see one stream).
    let checkpoint = node.checkpoint_path("pose");
    let (mut seq, mut checkpoint_failed) = (0u64, false);
    if let Some(last) = vnav_bus::checkpoint::load::<VoPose>(&checkpoint).filter(|p| p.status != MsgStatus::Lost) {
        let a = last.attitude;
        service.resume_from(last.position, vnav_vo::Euler::new(a.roll, a.pitch, a.yaw));
        seq = last.stamp.seq;
        tracing::info!("restart {}: resuming from the last pose {:?} (seq {seq})", node.restarts(), last.position);
    }
    // Converted frames: raw colour to gray bytes, JPEG decoded by OpenCV.
    let (mut gray, mut decoded) = (Vec::new(), Mat::default());
    let mut last_reason = None;
    node.run(&[(In::Frame, &frames as &dyn Input), (In::State, &state)], None, |event, _status| {
        match event {
            Event::Input(In::Frame) => {
                // Every frame in order (the subscriber buffer holds at most two):
                // chaining homographies needs consecutive frames, and a replay
                // "as fast as subscribers take" then gives the recorded trajectory.
                while let Some(f) = frames.recv()? {
                let h = *f.header();
                let t0 = Instant::now();
                let (w, hh, stride) = (h.width as usize, h.height as usize, h.stride as usize);
                let (est, note) = match h.format {
                    PixelFormat::Gray8 => service.on_frame(&GrayImage::new(f.pixels(), w, hh, stride)?, h.stamp_ns)?,
                    PixelFormat::Bgr8 | PixelFormat::Rgb8 => {
                        // OpenCV's BGR2GRAY rounding, so a colour camera gives the VO the same luma.
                        to_gray(&h, f.pixels(), LumaWeights::BT601_Q15, &mut gray)?;
                        service.on_frame(&GrayImage::packed(&gray, w, hh)?, h.stamp_ns)?
                    }
                    PixelFormat::Jpeg => {
                        decode_jpeg(f.pixels(), &mut decoded)?;
                        let data = decoded.data_bytes()?;
                        service.on_frame(&GrayImage::packed(data, decoded.cols() as usize, decoded.rows() as usize)?, h.stamp_ns)?
                    }
                };
                if let Some(n) = note {
                    tracing::info!("{n}");
                }
                // Why frames fail, once per change of reason (a run of failures is one line).
                if est.reason != last_reason {
                    if let Some(r) = est.reason {
                        tracing::info!(frame = h.seq, matches = est.quality.matches, inliers = est.quality.inliers, "VO {:?}: {r:?}", est.status);
                    } else {
                        tracing::info!(frame = h.seq, "VO Ok again");
                    }
                    last_reason = est.reason;
                }
                seq += 1;
                let msg = VoPose {
                    stamp: Stamp { seq, stamp_ns: h.stamp_ns },
                    frame_seq: h.seq,
                    position: est.position_ned,
                    attitude: MsgEuler { roll: est.attitude.roll, pitch: est.attitude.pitch, yaw: est.attitude.yaw },
                    velocity: est.velocity_body,
                    quality: VoQuality { matches: est.quality.matches, inliers: est.quality.inliers, reprojection_error_px: est.quality.reprojection_error_px },
                    status: match est.status {
                        VoStatus::Ok => MsgStatus::Ok,
                        VoStatus::Degraded => MsgStatus::Degraded,
                        VoStatus::Lost => MsgStatus::Lost,
                    },
                    // Frame → pose: a new keyframe's detection comes after the publish.
                    processing_ms: t0.elapsed().as_secs_f64() * 1e3,
                };
                poses.publish(&msg)?;
                service.finish()?;
                if let Err(e) = vnav_bus::checkpoint::save(&checkpoint, &msg)
                    && !checkpoint_failed
                {
                    checkpoint_failed = true; // said once: a restart would start from the origin
                    tracing::warn!("checkpoint not written: {e:#}");
                }
                }
            }
            Event::Input(In::State) => {
                while let Some(s) = state.recv()? {
                    let a = s.attitude;
                    service.on_state(&StateSample {
                        attitude: vnav_vo::Euler::new(a.roll, a.pitch, a.yaw),
                        altitude_sonar_m: s.altitude_sonar_m,
                        altitude_baro_m: s.altitude_baro_m,
                        landed: s.armed_landed_from_link().is_some_and(|(_, landed)| landed),
                    });
                }
            }
            Event::Tick => {}
        }
        Ok(Flow::Continue)
    })?;
    Ok(())
}

/// A JPEG frame decoded to 8-bit gray (the VO works on luma).
fn decode_jpeg(px: &[u8], out: &mut Mat) -> Result<()> {
    use opencv::imgcodecs;
    let buf = opencv::core::Vector::<u8>::from_slice(px);
    *out = imgcodecs::imdecode(&buf, imgcodecs::IMREAD_GRAYSCALE)?;
    if out.empty() {
        bail!("JPEG frame does not decode");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use opencv::core::Mat;
    use opencv::imgproc;
    use opencv::prelude::*;
    use vnav_schemas::frame::{LumaWeights, to_gray};
    use vnav_schemas::{CameraId, FrameHeader, PixelFormat};

    /// The colour path gives the VO exactly the gray image OpenCV's `cvtColor` gave it.
    #[test]
    fn colour_frames_convert_as_opencv_does() {
        let (w, h) = (257usize, 129usize);
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut px: Vec<u8> = (0..3 * w * h)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state >> 24) as u8
            })
            .collect();
        px[..6].copy_from_slice(&[255, 255, 255, 0, 0, 0]);
        for (format, code) in [(PixelFormat::Bgr8, imgproc::COLOR_BGR2GRAY), (PixelFormat::Rgb8, imgproc::COLOR_RGB2GRAY)] {
            let m = Mat::new_rows_cols_with_data(h as i32, (3 * w) as i32, &px).unwrap().reshape(3, h as i32).unwrap().try_clone().unwrap();
            let mut want = Mat::default();
            imgproc::cvt_color_def(&m, &mut want, code).unwrap();
            let mut got = Vec::new();
            to_gray(&FrameHeader::raw(0, 0, CameraId::Down, format, w as u32, h as u32), &px, LumaWeights::BT601_Q15, &mut got).unwrap();
            assert_eq!(got.as_slice(), want.data_bytes().unwrap(), "{format:?}");
        }
    }
}
