//! Times one camera of `vnav bench sim` alone (the same world, flight and loop:
//! `vnav_sim::render::timing`), for profiling the renderer without building the `vnav` tool:
//!
//! ```text
//! cargo run --release -p vnav-sim --example render_frames -- [down|front] [WxH] [frames]
//! perf record target/release/examples/render_frames front 640x480 300
//! ```

use std::sync::Arc;

use vnav_sim::render::asset_dir;
use vnav_sim::render::timing::{time_camera, timing_scene};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: render_frames [down|front] [WxH] [frames]";
    let front = match args.first().map(String::as_str) {
        None | Some("down") => false,
        Some("front") => true,
        Some(_) => return Err(usage.into()),
    };
    let (w, h) = match args.get(1) {
        None => (640, 480),
        Some(s) => {
            let (a, b) = s.split_once('x').ok_or(usage)?;
            (a.parse()?, b.parse()?)
        }
    };
    let frames = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(200);
    let scene = Arc::new(timing_scene(&asset_dir())?);
    let t = time_camera(&scene, front, w, h, frames)?;
    println!(
        "{} {w}x{h}: wall p50 {:.3} ms, p99 {:.3} ms; cpu p50 {:.3} ms; {:.0} pixels ray cast per frame",
        if front { "front" } else { "down" },
        t.wall_p(0.5),
        t.wall_p(0.99),
        t.cpu_p(0.5),
        t.ray_cast_pixels
    );
    Ok(())
}
