//! The MAVLink 2 signing key file (`signing_key_path`), as the gateway and the simulator's
//! autopilot both read it: the raw 32 bytes, or 64 hex digits (whitespace ignored).

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum SigningKeyError {
    #[error("signing key {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("signing key: expected 32 raw bytes or 64 hex digits")]
    Length,
    #[error("signing key: not hexadecimal")]
    NotHex,
}

/// Parses a key file's contents.
pub fn parse(bytes: &[u8]) -> Result<[u8; 32], SigningKeyError> {
    if let Ok(k) = <[u8; 32]>::try_from(bytes) {
        return Ok(k);
    }
    let hex: Vec<u8> = bytes.iter().copied().filter(|b| !b.is_ascii_whitespace()).collect();
    if hex.len() != 64 {
        return Err(SigningKeyError::Length);
    }
    let mut k = [0u8; 32];
    for (k, pair) in k.iter_mut().zip(hex.chunks(2)) {
        let s = std::str::from_utf8(pair).map_err(|_| SigningKeyError::NotHex)?;
        *k = u8::from_str_radix(s, 16).map_err(|_| SigningKeyError::NotHex)?;
    }
    Ok(k)
}

/// Reads and parses the key file at `path`.
pub fn load(path: &Path) -> Result<[u8; 32], SigningKeyError> {
    let bytes = std::fs::read(path).map_err(|source| SigningKeyError::Read { path: path.to_path_buf(), source })?;
    parse(&bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_and_hex_keys() {
        let raw: Vec<u8> = (0u8..32).collect();
        assert_eq!(parse(&raw).unwrap().to_vec(), raw);
        let hex: String = raw.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(parse(format!("  {}\n{}\n", &hex[..30], &hex[30..]).as_bytes()).unwrap().to_vec(), raw);
        assert!(matches!(parse(b"abc"), Err(SigningKeyError::Length)));
        let bad = "zz".repeat(32);
        assert!(matches!(parse(bad.as_bytes()), Err(SigningKeyError::NotHex)));
        assert!(matches!(load(Path::new("/nonexistent/key")), Err(SigningKeyError::Read { .. })));
    }
}
