//! `vnav bench sim` built from this crate alone (the same code, `services/vnav/src/bench_sim.rs`),
//! for a quick release measurement without the `vnav` tool's heavier dependencies:
//!
//! ```text
//! cargo run --release -p vnav-sim --no-default-features --example bench_sim -- [--frames N] [--json PATH]
//! ```

#[path = "../../vnav/src/bench_sim.rs"]
mod bench_sim;

fn main() -> anyhow::Result<()> {
    let mut frames = 200;
    let mut json: Option<std::path::PathBuf> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--frames" => frames = args.next().and_then(|v| v.parse().ok()).unwrap_or(frames),
            "--json" => json = args.next().map(Into::into),
            _ => anyhow::bail!("usage: bench_sim [--frames N] [--json PATH]"),
        }
    }
    let r = bench_sim::run(&bench_sim::Options { frames, physics_steps: 500_000, assets: None })?;
    bench_sim::print_table(&r);
    if let Some(p) = json {
        std::fs::write(&p, serde_json::to_string_pretty(&r)?)?;
        println!("wrote {}", p.display());
    }
    Ok(())
}
