//! Config files: TOML under `deploy/`, read with a clear error naming the file.

use std::path::Path;

use anyhow::{Context, Result};
use serde::de::DeserializeOwned;

/// Reads and parses a TOML file; the error says which file and where.
pub fn load_toml<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read config file {}", path.display()))?;
    toml::from_str(&text).with_context(|| format!("bad config file {}", path.display()))
}

/// The environment variable holding overrides of a service's config: a TOML inline table
/// (`step_on = "pose", pose_timeout_ms = 2000`) that the launcher writes from a deploy file's
/// `set = { … }`. A setup that changes two keys of a service (the lock-step clock of
/// `vnav fly --lockstep`) then needs no copy of its whole config file.
pub const OVERRIDES_ENV: &str = "VNAV_CONFIG_SET";

/// The config from `path` (or the defaults when there is none) with `overrides` merged over it
/// table by table; the error names the file or the overrides.
pub fn load_with_overrides<T: DeserializeOwned + Default>(path: Option<&Path>, overrides: Option<&str>) -> Result<T> {
    let Some(o) = overrides.filter(|o| !o.trim().is_empty()) else {
        return match path {
            Some(p) => load_toml(p),
            None => Ok(T::default()),
        };
    };
    let over = parse_overrides(o)?;
    let mut base = match path {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("cannot read config file {}", p.display()))?;
            toml::from_str::<toml::Table>(&text).with_context(|| format!("bad config file {}", p.display()))?
        }
        None => toml::Table::new(),
    };
    vnav_common::toml_merge::merge(&mut base, &over);
    let what = path.map_or("the defaults".to_string(), |p| p.display().to_string());
    toml::Value::Table(base).try_into().with_context(|| format!("config {what} with overrides {o:?}"))
}

/// `a = 1, b = { c = 2 }`: the inside of an inline table.
pub fn parse_overrides(o: &str) -> Result<toml::Table> {
    let mut t: toml::Table = toml::from_str(&format!("set = {{ {o} }}")).with_context(|| format!("bad config overrides {OVERRIDES_ENV}={o:?}"))?;
    match t.remove("set") {
        Some(toml::Value::Table(t)) => Ok(t),
        _ => anyhow::bail!("bad config overrides {OVERRIDES_ENV}={o:?}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Deserialize, Debug, PartialEq)]
    struct C {
        rate_hz: f64,
    }

    #[test]
    fn missing_and_malformed_files_name_the_file() {
        let dir = std::env::temp_dir().join(format!("vnav-config-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let missing = dir.join("missing.toml");
        let err = load_toml::<C>(&missing).unwrap_err();
        assert!(format!("{err:#}").contains("missing.toml"), "{err:#}");

        let bad = dir.join("bad.toml");
        std::fs::write(&bad, "rate_hz = \"fast\"").unwrap();
        let err = load_toml::<C>(&bad).unwrap_err();
        assert!(format!("{err:#}").contains("bad.toml"), "{err:#}");

        let good = dir.join("good.toml");
        std::fs::write(&good, "rate_hz = 50.0").unwrap();
        assert_eq!(load_toml::<C>(&good).unwrap(), C { rate_hz: 50.0 });
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[derive(serde::Deserialize, Debug, PartialEq, Default)]
    #[serde(default, deny_unknown_fields)]
    struct Nested {
        rate_hz: f64,
        mode: String,
        pid: Gains,
    }
    #[derive(serde::Deserialize, Debug, PartialEq, Default)]
    #[serde(default)]
    struct Gains {
        kp: f64,
        ki: f64,
    }

    #[test]
    fn overrides_merge_over_the_file_table_by_table() {
        let dir = std::env::temp_dir().join(format!("vnav-config-over-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("c.toml");
        std::fs::write(&f, "rate_hz = 50.0\nmode = \"tick\"\n[pid]\nkp = 2.0\nki = 0.5\n").unwrap();
        let c: Nested = load_with_overrides(Some(&f), Some("mode = \"pose\", pid = { ki = 0.1 }")).unwrap();
        assert_eq!(c, Nested { rate_hz: 50.0, mode: "pose".into(), pid: Gains { kp: 2.0, ki: 0.1 } });
        // No file: overrides over the defaults.
        let c: Nested = load_with_overrides(None, Some("rate_hz = 10.0")).unwrap();
        assert_eq!(c.rate_hz, 10.0);
        // A key the config does not have is an error naming the overrides.
        let e = load_with_overrides::<Nested>(Some(&f), Some("rate = 1")).unwrap_err();
        assert!(format!("{e:#}").contains("overrides"), "{e:#}");
        let e = load_with_overrides::<Nested>(Some(&f), Some("not toml")).unwrap_err();
        assert!(format!("{e:#}").contains(OVERRIDES_ENV), "{e:#}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
