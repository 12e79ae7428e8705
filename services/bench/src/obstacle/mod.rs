//! `vnav bench obstacle`: the obstacle detector (vnav-obstacle) in lock-step
//! simulation with the simulator's frontal camera (vnav-sim `FrontCamera`,
//! no bus), the seed's two scenarios of Sec. 4.2 / Table 4.1:
//! - **flight**: the vehicle flies straight at 0.5-2 m/s towards an obstacle
//!   in its path (the detector gets the true forward speed, as from
//!   `vehicle/state`);
//! - **hover**: the vehicle hovers and the obstacle comes at it at 0.5-2 m/s
//!   (the scene is rebuilt each frame with the obstacle moved; the detector
//!   gets speed 0 and assumes its configured 1 m/s approach).
//!
//! Obstacles: people (0.5-0.7 × 1.7-1.9 m panels with the astronaut photo),
//! boxes, pillars, trees and walls (photos or tiled textures, random sizes,
//! tints, placement), and textureless walls; indoor (hall light, gravel floor,
//! textured back wall) and outdoor (sun, grass, sky, far trees). Each
//! approach starts 2.4-3.0 m from the obstacle's surface and ends at 0.4 m (hover:
//! at 0.4 m and 0.5 s to contact, so its whole scoring window is flown);
//! 640×360 at 30 Hz with the simulator's AR.Drone-like frontal lens (92°
//! diagonal, barrel distortion), sensor noise, exposure drift and a small
//! attitude wobble.
//!
//! Scoring (per encounter):
//! - the headline, `detection_rate_pct`, measures the distance to the obstacle's nearest
//!   part the vehicle's bare body (0.52 × 0.13 m, the controller's `uav_width_m` ×
//!   `uav_height_m`) would strike flying on: the obstacle "situated in the UAV path" of
//!   Table 4.1. Beside it, `detection_rate_pct_envelope` measures it to the nearest part
//!   inside the controller's safety envelope (the body grown by Eq. 5.11's 20 cm each side,
//!   what the avoidance keeps clear): for a tree whose crown hangs into that band but above
//!   the body, the crown, which the envelope meets before the body meets the trunk. Every
//!   other rate (per type, per environment, the table, the failures) is scored on the
//!   envelope;
//! - textured, flight: success when the first detection happens with the
//!   surface between 0.5 and 1.2 m (the target); earlier is "early",
//!   none before 0.5 m "missed";
//! - textured, hover: the detector cannot know the obstacle's speed, so it
//!   keeps the time to contact instead (1 m at the assumed 1 m/s): success
//!   when the first detection's true time to contact is 0.5-1.2 s, i.e. the
//!   same window at the assumed speed;
//! - textureless walls: success when the detector says "cannot see" (or
//!   detects) before 0.5 m: the controller slows down;
//! - the free zones: at the first detection, the lateral and the vertical
//!   zone Algorithm 7 picks are judged against the obstacle's drawn parts
//!   (rays through the lens model): "clears" when under 10 % of the zone sees
//!   the obstacle, "passes" when the obstacle ends inside the ROI on that
//!   side (the zone's outer 8 px strip sees under 10 % of it), so steering
//!   that way leads past it (walls wider than the view are not counted);
//! - negatives (objects passing 1.0-2.0 m beside the path, static scenes
//!   while hovering, sideways flight, forward flight with nothing within 6 m):
//!   a false alarm is a run of detected frames (one alarm per onset), per 10
//!   minutes of this obstacle-free flight.
//!
//! Timing: a separate single-threaded pass (OpenCV on one thread) over
//! rendered approaches, per `process` call, with the ROI and with the whole
//! image; CPU time of the calling thread and wall time.

mod rays;
mod report;
mod scene;
mod score;
mod worker;

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{Context, Result};
use vnav_obstacle::ObstacleConfig;

pub use report::{Failure, NegativeFigures, ObstacleBench, Quantiles, TableRow, TypeFigures};
use score::{Encounter, Scenario, Timing, figures};
use worker::{Worker, time_frames};

/// `vnav bench obstacle`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[arg(long, default_value_t = 1000)]
    pub encounters: usize,
    /// Obstacle-free segments of 4 s.
    #[arg(long, default_value_t = 160)]
    pub negatives: usize,
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Detector config TOML (vnav_obstacle::ObstacleConfig; default: the library's defaults, as deploy/config/obstacle.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Trace single runs instead (e.g. `518,673,n3-5`: encounters, and negatives after `n`), one line per evaluated frame.
    #[arg(long)]
    pub replay: Option<String>,
}

pub fn main(a: &Args) -> Result<()> {
    let config = crate::eval_obstacle::detector_config(a.config.as_deref())?;
    if let Some(spec) = &a.replay {
        for line in replay(spec, a.seed, config)? {
            println!("{line}");
        }
        return Ok(());
    }
    let r = run(&Options { encounters: a.encounters, negatives: a.negatives, threads: a.threads, seed: a.seed, config })?;
    crate::report::emit(&r, a.json.as_deref())
}

pub struct Options {
    /// Approach encounters (textured and textureless, both scenarios).
    pub encounters: usize,
    /// Negative segments of 4 s each.
    pub negatives: usize,
    pub threads: usize,
    pub seed: u64,
    /// The detector's config (`--config`; the library's defaults otherwise).
    pub config: ObstacleConfig,
}

pub(super) const W: u32 = 640;
pub(super) const H: u32 = 360;
pub(super) const FPS: f64 = 30.0;
pub(super) const END_M: f64 = 0.4;

pub fn run(o: &Options) -> Result<ObstacleBench> {
    opencv::core::set_num_threads(1)?;
    let cfg = o.config;
    let started = std::time::Instant::now();

    // 1. Encounters and negatives, spread over the worker threads.
    let next = AtomicUsize::new(0);
    let total = o.encounters + o.negatives;
    let results: Vec<(Vec<Encounter>, Vec<(&'static str, usize, f64)>)> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..o.threads.max(1))
            .map(|t| {
                let next = &next;
                s.spawn(move || -> Result<_> {
                    opencv::core::set_num_threads(1)?;
                    let mut w = Worker::new(o.seed.wrapping_add(t as u64))?;
                    let (mut enc, mut neg) = (Vec::new(), Vec::new());
                    loop {
                        let j = next.fetch_add(1, Ordering::Relaxed);
                        if j >= total {
                            break;
                        }
                        if j < o.encounters {
                            enc.push(w.approach(j as u64, o.seed, cfg, None, false)?);
                        } else {
                            neg.push(w.negative((j - o.encounters) as u64, o.seed, cfg, false)?);
                        }
                        if (j + 1) % 100 == 0 {
                            eprintln!("  {}/{total} runs, {:.0} s", j + 1, started.elapsed().as_secs_f64());
                        }
                    }
                    Ok((enc, neg))
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().map_err(|_| anyhow::anyhow!("worker panicked"))?).collect::<Result<Vec<_>>>()
    })?;
    let mut enc: Vec<Encounter> = results.iter().flat_map(|r| r.0.iter().cloned()).collect();
    enc.sort_by(|a, b| (a.kind, a.indoor, a.scenario == Scenario::Hover).cmp(&(b.kind, b.indoor, b.scenario == Scenario::Hover)));
    let neg: Vec<_> = results.iter().flat_map(|r| r.1.iter().copied()).collect();

    // 2. Timing, one thread: frames of a few approaches, ROI and whole image.
    let mut w = Worker::new(o.seed ^ 77)?;
    let mut runs = Vec::new();
    for i in [0u64, 1, 2, 3, 4, 10, 11, 12, 13, 14] {
        let mut frames = Vec::new();
        w.approach(i, o.seed ^ 0x55, cfg, Some(&mut frames), false)?;
        runs.push(frames);
    }
    let (cpu_roi, wall_roi) = time_frames(&w, cfg, &runs)?;
    let whole = ObstacleConfig { roi_fov_deg: 179.0, ..cfg };
    let (cpu_full, wall_full) = time_frames(&w, whole, &runs)?;

    // 3. Figures.
    let t = Timing { cpu_roi, wall_roi, cpu_full, wall_full };
    Ok(ObstacleBench {
        machine: crate::report::machine_cores(),
        image: format!("{W}x{H} @ {FPS} Hz"),
        seed: o.seed,
        elapsed_s: started.elapsed().as_secs_f64(),
        ..figures(&enc, &neg, &t)
    })
}

/// Replays single runs of `vnav bench obstacle` with a per-frame trace on
/// stderr: `spec` lists encounter indices (`17`), negative segments (`n17`)
/// and ranges (`100-120`, `n0-40`), comma-separated. The runs are those of
/// the full benchmark with the same `seed` (each run seeds its own camera).
/// Returns the summary line of each run.
pub fn replay(spec: &str, seed: u64, cfg: ObstacleConfig) -> Result<Vec<String>> {
    opencv::core::set_num_threads(1)?;
    let mut w = Worker::new(seed)?;
    let mut out = Vec::new();
    for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let (neg, range) = match item.strip_prefix('n') {
            Some(r) => (true, r),
            None => (false, item),
        };
        let parse = |s: &str| s.parse::<u64>().with_context(|| format!("bad run `{item}` in `{spec}`"));
        let (a, b) = match range.split_once('-') {
            Some((a, b)) => (parse(a)?, parse(b)?),
            None => (parse(range)?, parse(range)?),
        };
        for i in a..=b {
            let line = if neg {
                let (what, alarms, s) = w.negative(i, seed, cfg, true)?;
                format!("n{i} {what}: {alarms} alarms in {s} s")
            } else {
                eprintln!("encounter {i}:");
                let e = w.approach(i, seed, cfg, None, true)?;
                format!(
                    "{i} {} {} {:?} {:.2} m/s: {} first {:?} (body {:?}) cannot_see {}/{} max_scale {:.3}",
                    e.type_name(),
                    if e.indoor { "indoor" } else { "outdoor" },
                    e.scenario,
                    e.speed,
                    if e.success() { "ok" } else if e.early() { "EARLY" } else { "MISSED" },
                    e.first,
                    e.first_body,
                    e.cannot_see,
                    e.evaluated,
                    e.max_scale
                )
            };
            eprintln!("{line}");
            out.push(line);
        }
    }
    Ok(out)
}
