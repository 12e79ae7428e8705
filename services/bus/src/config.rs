//! Config files: TOML under `deploy/`, read with a clear error naming the file.

use std::path::Path;

use anyhow::{Context, Result};
use serde::de::DeserializeOwned;

/// Reads and parses a TOML file; the error says which file and where.
pub fn load_toml<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read config file {}", path.display()))?;
    toml::from_str(&text).with_context(|| format!("bad config file {}", path.display()))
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
}
