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

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use serde_json::{Value, json};
use vnav_sim::render::timing::{time_camera, timing_scene};
use vnav_sim::vehicle::Vehicle;
use vnav_sim::{Sim, SimConfig};

pub const SIZES: [(u32, u32); 3] = [(320, 240), (640, 480), (1280, 720)];

pub struct Options {
    pub frames: usize,
    pub physics_steps: u64,
    pub assets: Option<std::path::PathBuf>,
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

fn machine() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| c.lines().find(|l| l.starts_with("model name")).map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string()))
        .unwrap_or_default();
    format!("{} cores, {model}", std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0))
}

pub fn run(opts: &Options) -> Result<Value> {
    let assets = match &opts.assets {
        Some(p) => p.clone(),
        None => {
            let p = Path::new("services/sim/assets");
            if p.is_dir() { p.to_path_buf() } else { vnav_sim::render::asset_dir() }
        }
    };
    let scene = Arc::new(timing_scene(&assets).with_context(|| format!("textures in {}", assets.display()))?);
    let steps_per_s = physics(opts.physics_steps)?;
    let mut r = json!({ "down": {}, "front": {} });
    for (name, front) in [("down", false), ("front", true)] {
        for (w, h) in SIZES {
            let t = time_camera(&scene, front, w, h, opts.frames.max(1))?;
            r[name][format!("{w}x{h}")] = json!({ "ms_p50": t.wall_p(0.5), "ms_p99": t.wall_p(0.99), "cpu_ms_p50": t.cpu_p(0.5) });
        }
    }
    Ok(json!({ "machine": machine(), "physics": { "steps_per_s": steps_per_s }, "render": r }))
}

pub fn print_table(v: &Value) {
    println!("vnav bench sim — {}", v["machine"].as_str().unwrap_or(""));
    let sps = v["physics"]["steps_per_s"].as_f64().unwrap_or(f64::NAN);
    println!("physics: {sps:.0} steps/s ({:.0}× real time at 500 Hz)", sps / 500.0);
    println!("{:<7} {:<10} {:>10} {:>10} {:>12}", "camera", "size", "p50 ms", "p99 ms", "cpu p50 ms");
    for cam in ["down", "front"] {
        for (w, h) in SIZES {
            let e = &v["render"][cam][format!("{w}x{h}")];
            let g = |k: &str| e[k].as_f64().unwrap_or(f64::NAN);
            println!("{:<7} {:<10} {:>10.2} {:>10.2} {:>12.2}", cam, format!("{w}x{h}"), g("ms_p50"), g("ms_p99"), g("cpu_ms_p50"));
        }
    }
}
