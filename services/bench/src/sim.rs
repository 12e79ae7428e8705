//! `vnav bench sim`: the simulator's costs on one core.
//!
//! * physics: RK4 steps per second of the F450 hovering in Hold (autopilot, motors, Appendix A
//!   state equations, sensors: everything `Sim::step` does);
//! * render: time per frame of the downward and frontal cameras (their presets: lens
//!   distortion, noise, exposure drift) at 320×240, 640×480 and 1280×720, p50 and p99 over
//!   `--frames` frames (after 5 warm-up frames), single thread, flying over a textured ground
//!   with a person panel, a box, a pillar, a tree and a wall ahead. Times are wall-clock
//!   around the render call; the table also shows the on-CPU time (thread CPU clock), which is what
//!   the frame costs when the machine is shared. The world, the flight and the timing loop
//!   are `vnav_sim::render::timing` (shared with `services/sim/examples/render_frames.rs`).
//!
//! JSON (`--json PATH`): `{"machine": …, "physics": {"steps_per_s": …}, "render": {"down":
//! {"320x240": {"ms_p50": …, "ms_p99": …, "cpu_ms_p50": …}, …}, "front": {…}}}`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use serde::Serialize;
use vnav_sim::render::timing::{time_camera, timing_scene};
use vnav_sim::vehicle::Vehicle;
use vnav_sim::{Sim, SimConfig};

use crate::report::{self, Report};

pub const SIZES: [(u32, u32); 3] = [(320, 240), (640, 480), (1280, 720)];

/// `vnav bench sim`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Frames timed per camera and size (after 5 warm-up frames).
    #[arg(long, default_value_t = 200)]
    pub frames: usize,
    /// Texture folder (default services/sim/assets).
    #[arg(long)]
    pub assets: Option<PathBuf>,
}

pub fn main(a: &Args) -> Result<()> {
    let r = run(&Options { frames: a.frames, physics_steps: 500_000, assets: a.assets.clone() })?;
    report::emit(&r, a.json.as_deref())
}

pub struct Options {
    pub frames: usize,
    pub physics_steps: u64,
    pub assets: Option<PathBuf>,
}

/// The JSON layout of the module docs.
#[derive(Debug, Serialize)]
pub struct SimBench {
    pub machine: String,
    pub physics: Physics,
    pub render: Render,
}

#[derive(Debug, Serialize)]
pub struct Physics {
    pub steps_per_s: f64,
}

/// Per camera, per size (`"640x480"`).
#[derive(Debug, Default, Serialize)]
pub struct Render {
    pub down: BTreeMap<String, FrameTimes>,
    pub front: BTreeMap<String, FrameTimes>,
}

#[derive(Debug, Serialize)]
pub struct FrameTimes {
    pub cpu_ms_p50: f64,
    pub ms_p50: f64,
    pub ms_p99: f64,
}

fn physics(steps: u64) -> Result<f64> {
    let cfg = SimConfig { start_position: [0.0, 0.0, -3.0], ..SimConfig::default() };
    let mut sim = Sim::new(Vehicle::f450(), cfg, 1)?;
    sim.run_for(0.2); // warm-up
    let t0 = Instant::now();
    for _ in 0..steps {
        sim.step();
    }
    let s = t0.elapsed().as_secs_f64();
    // Keep the result alive.
    anyhow::ensure!(sim.state().position.z.is_finite(), "physics diverged");
    Ok(steps as f64 / s)
}

pub fn run(opts: &Options) -> Result<SimBench> {
    let assets = match &opts.assets {
        Some(p) => p.clone(),
        None => {
            let p = Path::new("services/sim/assets");
            if p.is_dir() { p.to_path_buf() } else { vnav_sim::render::asset_dir() }
        }
    };
    let scene = Arc::new(timing_scene(&assets).with_context(|| format!("textures in {}", assets.display()))?);
    let steps_per_s = physics(opts.physics_steps)?;
    let mut render = Render::default();
    for (front, of) in [(false, &mut render.down), (true, &mut render.front)] {
        for (w, h) in SIZES {
            let t = time_camera(&scene, front, w, h, opts.frames.max(1))?;
            of.insert(format!("{w}x{h}"), FrameTimes { ms_p50: t.wall_p(0.5), ms_p99: t.wall_p(0.99), cpu_ms_p50: t.cpu_p(0.5) });
        }
    }
    Ok(SimBench { machine: report::machine_cores(), physics: Physics { steps_per_s }, render })
}

impl Report for SimBench {
    fn print_table(&self) {
        println!("vnav bench sim — {}", self.machine);
        let sps = self.physics.steps_per_s;
        println!("physics: {sps:.0} steps/s ({:.0}× real time at 500 Hz)", sps / 500.0);
        println!("{:<7} {:<10} {:>10} {:>10} {:>12}", "camera", "size", "p50 ms", "p99 ms", "cpu p50 ms");
        for (cam, of) in [("down", &self.render.down), ("front", &self.render.front)] {
            for (w, h) in SIZES {
                let size = format!("{w}x{h}");
                let (p50, p99, cpu) = of.get(&size).map_or((f64::NAN, f64::NAN, f64::NAN), |e| (e.ms_p50, e.ms_p99, e.cpu_ms_p50));
                println!("{:<7} {:<10} {:>10.2} {:>10.2} {:>12.2}", cam, size, p50, p99, cpu);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_json_has_the_documented_layout() {
        let mut render = Render::default();
        render.down.insert("320x240".into(), FrameTimes { cpu_ms_p50: 1.0, ms_p50: 1.5, ms_p99: 2.0 });
        let v = serde_json::to_value(SimBench { machine: "m".into(), physics: Physics { steps_per_s: 1e5 }, render }).unwrap();
        let keys = |v: &serde_json::Value| v.as_object().unwrap().keys().cloned().collect::<Vec<_>>();
        assert_eq!(keys(&v), ["machine", "physics", "render"]);
        assert_eq!(keys(&v["physics"]), ["steps_per_s"]);
        assert_eq!(keys(&v["render"]), ["down", "front"]);
        assert_eq!(keys(&v["render"]["down"]["320x240"]), ["cpu_ms_p50", "ms_p50", "ms_p99"]);
        assert_eq!(v["render"]["down"]["320x240"]["ms_p99"], 2.0);
    }
}
