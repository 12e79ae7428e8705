//! The bridge's TOML config (a `[link]` table under `deploy/`) and the zenoh
//! config made from it. Multicast scouting is always off: nothing may leave
//! the host unless an explicit endpoint says so.

use std::path::PathBuf;

use anyhow::{Result, bail};
use serde::Deserialize;

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    /// zenoh mode: "peer", "client" or "router".
    #[serde(default = "default_mode")]
    pub mode: String,
    #[serde(default)]
    pub listen: Vec<String>,
    #[serde(default)]
    pub connect: Vec<String>,
    /// Topics this host sends over the link.
    #[serde(default)]
    pub export: Vec<Export>,
    /// Topics this host takes from the link and publishes locally (a
    /// trailing `/*` takes every topic below, e.g. `health/*`).
    #[serde(default)]
    pub import: Vec<String>,
    /// Mutual TLS for the link (issue: secured link).
    #[serde(default)]
    pub tls: Option<Tls>,
    /// The ground station's heartbeat: sent (ground) or watched (vehicle), see
    /// [`crate::ground_link`].
    #[serde(default)]
    pub ground_link: Option<crate::ground_link::GroundLinkConfig>,
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Export {
    /// A topic name, or a prefix ending in `/*` (e.g. `health/*`).
    pub topic: String,
    /// Frames only: divide width and height by this before sending.
    #[serde(default = "one")]
    pub downscale: u32,
    /// Frames only: JPEG quality 1-100; absent means raw pixels.
    #[serde(default)]
    pub jpeg_quality: Option<u8>,
    /// At most this many messages per second over the link (0 = all).
    #[serde(default)]
    pub max_rate_hz: f64,
    /// Frames only: downscale further (by an integer factor) until the width is at most
    /// this, so one link config serves a 640 px and a 320 px camera alike.
    #[serde(default)]
    pub max_width: Option<u32>,
}

impl Export {
    /// The downscale factor for a frame `width` pixels wide.
    pub fn factor_for(&self, width: u32) -> u32 {
        let fit = self.max_width.map(|m| width.div_ceil(m.max(1))).unwrap_or(1);
        self.downscale.max(fit).max(1)
    }
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Tls {
    pub root_ca_certificate: PathBuf,
    pub certificate: PathBuf,
    pub private_key: PathBuf,
}

fn default_mode() -> String {
    "peer".into()
}
fn one() -> u32 {
    1
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig { mode: default_mode(), listen: vec![], connect: vec![], export: vec![], import: vec![], tls: None, ground_link: None }
    }
}

/// The file a bridge reads: `vehicle` and the `[link]` table.
#[derive(Clone, Debug, Deserialize, Default)]
pub struct BridgeFile {
    pub link: LinkConfig,
}

impl LinkConfig {
    /// Refuses configs that would loop or that zenoh would reject later
    /// with a less clear message.
    pub fn validate(&self) -> Result<()> {
        if !["peer", "client", "router"].contains(&self.mode.as_str()) {
            bail!("link mode {:?} must be peer, client or router", self.mode);
        }
        if let Some(g) = &self.ground_link {
            g.validate()?;
        }
        for e in &self.export {
            if e.downscale == 0 {
                bail!("export {}: downscale must be ≥ 1", e.topic);
            }
            if e.max_width.is_some_and(|w| w < 16) {
                bail!("export {}: max_width must be ≥ 16", e.topic);
            }
            if let Some(q) = e.jpeg_quality {
                if !(1..=100).contains(&q) {
                    bail!("export {}: jpeg_quality must be 1-100", e.topic);
                }
            }
            if self.import.iter().any(|i| patterns_overlap(i, &e.topic)) {
                bail!("topic {} is both exported and imported: the bridge would echo it back", e.topic);
            }
        }
        Ok(())
    }

    /// The zenoh config: mode, explicit endpoints, multicast scouting off,
    /// shared memory off (the link is a network path), TLS when configured.
    pub fn zenoh_config(&self) -> Result<zenoh::Config> {
        self.validate()?;
        let mut c = zenoh::Config::default();
        let set = |c: &mut zenoh::Config, k: &str, v: String| -> Result<()> {
            c.insert_json5(k, &v).map_err(|e| anyhow::anyhow!("zenoh config {k} = {v}: {e}"))
        };
        set(&mut c, "mode", format!("{:?}", self.mode))?;
        set(&mut c, "scouting/multicast/enabled", "false".into())?;
        set(&mut c, "listen/endpoints", serde_json::to_string(&self.listen)?)?;
        set(&mut c, "connect/endpoints", serde_json::to_string(&self.connect)?)?;
        if let Some(t) = &self.tls {
            let p = |p: &PathBuf| serde_json::to_string(&p.display().to_string()).unwrap();
            set(&mut c, "transport/link/tls/root_ca_certificate", p(&t.root_ca_certificate))?;
            set(&mut c, "transport/link/tls/listen_certificate", p(&t.certificate))?;
            set(&mut c, "transport/link/tls/listen_private_key", p(&t.private_key))?;
            set(&mut c, "transport/link/tls/connect_certificate", p(&t.certificate))?;
            set(&mut c, "transport/link/tls/connect_private_key", p(&t.private_key))?;
            set(&mut c, "transport/link/tls/enable_mtls", "true".into())?;
        }
        Ok(c)
    }
}

/// A client config for monitoring tools: connect to `endpoints`, nothing else.
pub fn client_config(endpoints: &[String]) -> Result<zenoh::Config> {
    LinkConfig { mode: "client".into(), connect: endpoints.to_vec(), ..Default::default() }.zenoh_config()
}

/// Whether topic pattern `a` and `b` (each a name or a `prefix/*`) can name the same topic.
pub fn patterns_overlap(a: &str, b: &str) -> bool {
    let stem = |p: &str| p.strip_suffix("/*").map(|s| (s.to_string(), true)).unwrap_or((p.to_string(), false));
    let ((sa, wa), (sb, wb)) = (stem(a), stem(b));
    match (wa, wb) {
        (false, false) => sa == sb,
        (true, false) => sb.starts_with(&format!("{sa}/")),
        (false, true) => sa.starts_with(&format!("{sb}/")),
        (true, true) => sa.starts_with(&sb) || sb.starts_with(&sa),
    }
}

/// Whether `topic` matches `pattern` (a name or a `prefix/*`).
pub fn matches(pattern: &str, topic: &str) -> bool {
    match pattern.strip_suffix("/*") {
        Some(stem) => topic.strip_prefix(stem).is_some_and(|r| r.starts_with('/')),
        None => pattern == topic,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_validates() {
        let f: BridgeFile = toml::from_str(
            r#"
            [link]
            mode = "peer"
            listen = ["tcp/127.0.0.1:7447"]
            import = ["mission/*", "controller/command"]
            [[link.export]]
            topic = "camera/down/frame"
            downscale = 2
            jpeg_quality = 70
            max_rate_hz = 15
            [[link.export]]
            topic = "health/*"
            "#,
        )
        .unwrap();
        f.link.validate().unwrap();
        assert_eq!(f.link.export[0].downscale, 2);
        assert_eq!(f.link.export[1].downscale, 1);
        f.link.zenoh_config().unwrap();
    }

    #[test]
    fn refuses_echo_and_bad_values() {
        let mut c = LinkConfig { import: vec!["health/*".into()], ..Default::default() };
        c.export.push(Export { topic: "health/vo".into(), downscale: 1, jpeg_quality: None, max_rate_hz: 0.0, max_width: None });
        assert!(c.validate().is_err());
        c.import.clear();
        c.export[0].jpeg_quality = Some(0);
        assert!(c.validate().is_err());
        c.export[0].jpeg_quality = None;
        c.mode = "satellite".into();
        assert!(c.validate().is_err());
    }

    #[test]
    fn max_width_picks_the_factor_per_frame() {
        let e = Export { topic: "camera/down/frame".into(), downscale: 1, jpeg_quality: Some(80), max_rate_hz: 0.0, max_width: Some(320) };
        assert_eq!((e.factor_for(640), e.factor_for(320), e.factor_for(1280), e.factor_for(700)), (2, 1, 4, 3));
        assert_eq!(Export { downscale: 2, ..e.clone() }.factor_for(320), 2, "downscale is a minimum");
        assert_eq!(Export { max_width: None, ..e }.factor_for(640), 1);
    }

    #[test]
    fn pattern_matching() {
        assert!(matches("health/*", "health/vo"));
        assert!(!matches("health/*", "healthy/vo"));
        assert!(!matches("health/*", "health"));
        assert!(matches("vo/pose", "vo/pose"));
        assert!(patterns_overlap("mission/*", "mission/plan"));
        assert!(!patterns_overlap("mission/*", "vo/pose"));
    }
}
