//! Development harness for tuning: the same code as `vnav bench control`
//! (services/vnav/src/bench_control.rs) without the vnav tool's heavy
//! dependencies. `cargo run --release -p vnav-controller --example sim_bench [encounters] [config.toml]`.
#[path = "../../vnav/src/bench_control.rs"]
#[allow(dead_code)]
mod bench_control;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(200);
    let cfg = bench_control::load_config(args.next().as_deref().map(std::path::Path::new))?;
    if std::env::var("DUMP").is_ok() {
        let mut t = toml::Table::new();
        t.insert("controller".into(), toml::Value::try_from(&cfg)?);
        println!("{}", toml::to_string(&t)?);
        return Ok(());
    }
    let only = std::env::var("ONLY").ok();
    let t = std::time::Instant::now();
    if only.as_deref() != Some("avoid") {
        for (name, wps, len) in bench_control::missions::all() {
            for kind in [vnav_controller::ControllerKind::Fuzzy, vnav_controller::ControllerKind::Pid] {
                let f = bench_control::fly_mission(kind, &cfg, &wps, 1)?;
                println!("{name:<12} {len:>6.1} {kind:?}: {f:?}");
            }
        }
    }
    if n > 0 {
        let a = bench_control::bench_avoidance(&cfg, vnav_controller::ControllerKind::Pid, n, 1)?;
        println!("{a:?}");
    }
    eprintln!("{:.1} s", t.elapsed().as_secs_f64());
    Ok(())
}
