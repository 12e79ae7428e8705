//! What every benchmark's result does: print its table, and with `--json PATH` write itself
//! (the result type's `Serialize` is the JSON layout) and say so.

use std::path::Path;

use anyhow::{Context, Result};
use serde::Serialize;

/// A benchmark's result: its JSON is the type's serialisation, its table is for the terminal.
pub trait Report: Serialize {
    fn print_table(&self);
}

/// Print the table, then write the JSON to `json` (when given) and print "wrote PATH".
pub fn emit<R: Report>(r: &R, json: Option<&Path>) -> Result<()> {
    r.print_table();
    if let Some(p) = json {
        write_json(r, p)?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

/// The result as pretty JSON at `path` (nothing printed).
pub fn write_json<T: Serialize + ?Sized>(r: &T, path: &Path) -> Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(r)?).with_context(|| format!("writing {}", path.display()))
}

/// The CPU's model name from /proc/cpuinfo (empty when unknown).
fn cpu_model() -> Option<String> {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| c.lines().find(|l| l.starts_with("model name")).map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string()))
}

fn parallelism() -> Option<usize> {
    std::thread::available_parallelism().map(|n| n.get()).ok()
}

/// The machine as the planner, control and mission tables name it: "<CPU>, N threads".
pub fn machine() -> String {
    format!("{}, {} threads", cpu_model().unwrap_or_else(|| "unknown CPU".into()), parallelism().unwrap_or(1))
}

/// The machine as the sim, obstacle, bus and VO tables name it: "N cores, <CPU>".
pub fn machine_cores() -> String {
    format!("{} cores, {}", parallelism().unwrap_or(0), cpu_model().unwrap_or_default())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize)]
    struct Tiny {
        a: u32,
        #[serde(rename = "b_pct")]
        b: Option<f64>,
    }

    impl Report for Tiny {
        fn print_table(&self) {}
    }

    #[test]
    fn emit_writes_the_types_layout() {
        let p = std::env::temp_dir().join(format!("vnav-bench-report-{}.json", std::process::id()));
        emit(&Tiny { a: 3, b: None }, Some(&p)).unwrap();
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        assert_eq!(v, serde_json::json!({"a": 3, "b_pct": null}));
        let _ = std::fs::remove_file(&p);
        assert!(emit(&Tiny { a: 1, b: Some(1.0) }, Some(Path::new("/nonexistent-dir/x.json"))).is_err());
    }

    #[test]
    fn machine_names_have_their_two_shapes() {
        assert!(machine().contains(" threads"));
        assert!(machine_cores().contains(" cores, "));
    }
}
