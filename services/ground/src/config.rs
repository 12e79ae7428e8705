//! `deploy/config/ground.toml`: where the dashboard listens, how it joins the link (a
//! `[link]` table in the bridge's own format, TLS included, turned into zenoh's config by
//! vnav-link), and the limits of what it sends each browser.

use std::path::PathBuf;

use anyhow::{Result, bail};
use serde::Deserialize;
use vnav_link::LinkConfig;

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct GroundConfig {
    /// The dashboard's HTTP address (`host:port`; port 0 picks a free one, printed at start).
    pub http: String,
    /// Camera frames sent to each browser, per camera, at most this often (Hz).
    pub frame_rate_hz: f64,
    /// JPEG quality when a frame arrives raw (a link export without `jpeg_quality`).
    pub jpeg_quality: u8,
    /// Safety distance around obstacles used to check a start or goal (Sec. 5.1.1: 1 m,
    /// the planner's default `safety_distance_m`).
    pub safety_distance_m: f64,
    /// Altitude of a map mission when the operator gives none (m).
    pub default_altitude_m: f64,
    /// The maps the dashboard offers (`*.yaml` in this folder).
    pub maps_dir: PathBuf,
    /// Points kept per track (VO, truth) for the trajectory plot.
    pub trail_points: usize,
    /// The zenoh side: mode, endpoints, TLS. The ground station only subscribes and, on an
    /// operator's action, publishes `mission/plan` and `mission/command`: no export/import.
    pub link: LinkConfig,
}

impl Default for GroundConfig {
    fn default() -> Self {
        GroundConfig {
            http: "127.0.0.1:8080".into(),
            frame_rate_hz: 10.0,
            jpeg_quality: 70,
            safety_distance_m: vnav_planner::map::DEFAULT_SAFETY_DISTANCE_M,
            default_altitude_m: 1.5,
            maps_dir: PathBuf::from("deploy/maps"),
            trail_points: 5000,
            // A peer that keeps trying the all-in-one bridge on loopback: the dashboard may
            // be opened before the vehicle is up.
            link: LinkConfig { mode: "peer".into(), connect: vec!["tcp/127.0.0.1:7447".into()], ..Default::default() },
        }
    }
}

impl GroundConfig {
    pub fn validate(&self) -> Result<()> {
        if !(self.frame_rate_hz.is_finite() && self.frame_rate_hz > 0.0 && self.frame_rate_hz <= 60.0) {
            bail!("frame_rate_hz must be in (0, 60], got {}", self.frame_rate_hz);
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            bail!("jpeg_quality must be 1-100, got {}", self.jpeg_quality);
        }
        if !(self.safety_distance_m.is_finite() && self.safety_distance_m >= 0.0) {
            bail!("safety_distance_m must be ≥ 0, got {}", self.safety_distance_m);
        }
        if !(self.default_altitude_m.is_finite() && self.default_altitude_m > 0.0) {
            bail!("default_altitude_m must be > 0, got {}", self.default_altitude_m);
        }
        if self.trail_points < 2 {
            bail!("trail_points must be ≥ 2");
        }
        if !self.link.export.is_empty() || !self.link.import.is_empty() {
            bail!("the ground station's [link] has no export/import: it subscribes to vnav/<vehicle>/** and publishes missions itself");
        }
        if self.link.connect.is_empty() && self.link.listen.is_empty() {
            bail!("[link] needs a connect or listen endpoint (multicast scouting is off)");
        }
        self.link.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_config_parses_and_validates() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../deploy/config/ground.toml");
        let c: GroundConfig = vnav_bus::config::load_toml(std::path::Path::new(path)).unwrap();
        c.validate().unwrap();
        c.link.zenoh_config().unwrap();
        GroundConfig::default().validate().unwrap();
    }

    #[test]
    fn bad_values_are_refused_with_the_key_named() {
        let bad = |f: fn(&mut GroundConfig)| {
            let mut c = GroundConfig::default();
            f(&mut c);
            c.validate().unwrap_err().to_string()
        };
        assert!(bad(|c| c.frame_rate_hz = 0.0).contains("frame_rate_hz"));
        assert!(bad(|c| c.jpeg_quality = 0).contains("jpeg_quality"));
        assert!(bad(|c| c.link.import = vec!["vo/pose".into()]).contains("export/import"));
        assert!(bad(|c| c.link.connect.clear()).contains("endpoint"));
        assert!(bad(|c| c.link.mode = "satellite".into()).contains("mode"));
        assert!(toml::from_str::<GroundConfig>("htp = \"x\"").is_err(), "unknown keys are refused");
    }
}
