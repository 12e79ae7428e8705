//! `vnav bench sim`: the simulator's costs on one core.
//!
//! * physics: RK4 steps per second of the F450 hovering in Hold (autopilot, motors, Appendix A
//!   state equations, sensors: everything `Sim::step` does);
//! * render: time per frame of the downward and frontal cameras (their presets: lens
//!   distortion, noise, exposure drift) at 320×240, 640×480 and 1280×720, p50 and p99 over
//!   `--frames` frames (after 5 warm-up frames), single thread, flying over a textured ground
//!   with a person panel, a box, a pillar, a tree and a wall ahead. Times are wall-clock
//!   around the render call; the table also shows the on-CPU time (thread CPU clock), which is what
//!   the frame costs when the machine is shared.
//!
//! JSON (`--json PATH`): `{"machine": …, "physics": {"steps_per_s": …}, "render": {"down":
//! {"320x240": {"ms_p50": …, "ms_p99": …, "cpu_ms_p50": …}, …}, "front": {…}}}`.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use serde_json::{Value, json};
use vnav_sim::render::{BodyPose, CameraConfig, DownCamera, FrontCamera, Scene, World};
use vnav_sim::vehicle::Vehicle;
use vnav_sim::{Sim, SimConfig};

pub const SIZES: [(u32, u32); 3] = [(320, 240), (640, 480), (1280, 720)];

const WORLD: &str = r#"
[ground]
texture = "grass.png"
m_per_px = 0.004
[[obstacles]]
kind = "panel"
width = 0.6
height = 1.8
position = [4.0, -0.5, 0.0]
texture = "astronaut.png"
[[obstacles]]
kind = "box"
length = 1.0
width = 1.0
height = 1.0
position = [6.0, 1.5, 0.0]
texture = "coffee.png"
[[obstacles]]
kind = "pillar"
radius = 0.3
height = 3.0
position = [8.0, 0.5, 0.0]
texture = "brick.png"
m_per_px = 0.004
[[obstacles]]
kind = "tree"
height = 4.0
trunk_radius = 0.15
crown_radius = 1.2
position = [12.0, -2.5, 0.0]
texture = "grass.png"
m_per_px = 0.005
tint = [0.55, 0.9, 0.45]
[[obstacles]]
kind = "wall"
width = 20.0
height = 4.0
position = [20.0, 0.0, 0.0]
texture = "brick.png"
m_per_px = 0.005
"#;

pub struct Options {
    pub frames: usize,
    pub physics_steps: u64,
    pub assets: Option<std::path::PathBuf>,
}

/// Time this thread has spent on a CPU (ns): CLOCK_THREAD_CPUTIME_ID, exact to the ns (the
/// machine may be shared, so wall time alone overstates the renderer's cost).
fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime only writes into the struct we own.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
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

fn render(scene: &Arc<Scene>, front: bool, w: u32, h: u32, frames: usize) -> Result<Value> {
    let mut cfg = if front { CameraConfig::front_default() } else { CameraConfig::down_default() };
    cfg.width = w;
    cfg.height = h;
    let mut down;
    let mut fr;
    let cam: &mut vnav_sim::render::CameraRenderer = if front {
        fr = FrontCamera::new(&cfg, scene.clone())?;
        &mut fr.0
    } else {
        down = DownCamera::new(&cfg, scene.clone())?;
        &mut down.0
    };
    let stride = cam.min_stride();
    let mut out = vec![0u8; cam.frame_len(stride)];
    let (mut wall, mut cpu) = (Vec::with_capacity(frames), Vec::with_capacity(frames));
    for i in 0..frames + 5 {
        // Flying north at 2 m/s, 30 Hz, 1.5 m up, with a little wobble.
        let t = i as f64 / 30.0;
        let body = BodyPose::from_euler(
            nalgebra::Vector3::new(2.0 * t, 0.3 * (0.5 * t).sin(), -1.5 - 0.2 * (0.3 * t).sin()),
            0.03 * (1.1 * t).sin(),
            -0.05 + 0.02 * (0.7 * t).cos(),
            0.1 * (0.2 * t).sin(),
        );
        let pose = cam.camera_pose(&body);
        let (t0, c0) = (Instant::now(), thread_cpu_ns());
        cam.render(&pose, &mut out, stride)?;
        let (dw, dc) = (t0.elapsed().as_secs_f64() * 1e3, (thread_cpu_ns() - c0) as f64 * 1e-6);
        if i >= 5 {
            wall.push(dw);
            cpu.push(dc);
        }
    }
    std::hint::black_box(&out);
    wall.sort_by(f64::total_cmp);
    cpu.sort_by(f64::total_cmp);
    Ok(json!({ "ms_p50": percentile(&wall, 0.5), "ms_p99": percentile(&wall, 0.99), "cpu_ms_p50": percentile(&cpu, 0.5) }))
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
    let world = World::from_toml(WORLD)?;
    let scene = Arc::new(Scene::from_world(&world, &assets).with_context(|| format!("textures in {}", assets.display()))?);
    let steps_per_s = physics(opts.physics_steps)?;
    let mut r = json!({ "down": {}, "front": {} });
    for (name, front) in [("down", false), ("front", true)] {
        for (w, h) in SIZES {
            r[name][format!("{w}x{h}")] = render(&scene, front, w, h, opts.frames.max(1))?;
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
