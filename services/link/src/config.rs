//! The bridge's TOML config (a `[link]` table under `deploy/`) and the zenoh
//! config made from it. Multicast scouting is always off: nothing may leave
//! the host unless an explicit endpoint says so.
//!
//! The secured link: `[link.tls]` gives this host's identity (a certificate
//! of our CA, `deploy/certs/make-certs.sh`) and turns on mutual TLS: every endpoint must then
//! be `tls/`, and a peer without a certificate of the same CA cannot connect at all.
//! `[link.access.<identity>]` tables say what each identity may publish to / read from this
//! host ([`crate::access`]); with them zenoh's ACL is on and denies everything else.

use std::path::PathBuf;

use anyhow::{Result, bail};
use serde::Deserialize;

use crate::access::{self, Access};
use crate::qos::{Congestion, PriorityName, Qos, QosOverride};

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
    /// Access control by certificate identity (needs `tls`); absent = no ACL.
    #[serde(default)]
    pub access: Option<Access>,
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
    /// The topic's zenoh QoS on the link, when not its class's default ([`crate::qos`]):
    /// `priority = "real-time"`, `congestion_control = "drop" | "block"`, `express = true`.
    #[serde(default)]
    pub priority: Option<PriorityName>,
    #[serde(default)]
    pub congestion_control: Option<Congestion>,
    #[serde(default)]
    pub express: Option<bool>,
    /// Send each message over this many zenoh sessions, each its own connection across the
    /// link (1-4; more than 1 needs `connect` endpoints). The receiving bridge delivers the
    /// first copy and drops the others ([`crate::paths::Duplicates`]). Why: TCP delivers in
    /// order, so a segment lost on the radio holds every message behind it until it is
    /// resent, 60-200 ms at a 5 % loss; a second connection loses its segments at other
    /// times. For the setpoints the drone flies by (`controller/command`).
    #[serde(default = "one")]
    pub paths: u32,
}

impl Export {
    /// The downscale factor for a frame `width` pixels wide.
    pub fn factor_for(&self, width: u32) -> u32 {
        let fit = self.max_width.map(|m| width.div_ceil(m.max(1))).unwrap_or(1);
        self.downscale.max(fit).max(1)
    }

    /// The QoS this export is sent with: its class's default and this export's overrides.
    pub fn qos(&self, class: vnav_schemas::TopicClass) -> Qos {
        Qos::of(class, &QosOverride { priority: self.priority, congestion_control: self.congestion_control, express: self.express })
    }

    /// An export of `topic` with every option at its default.
    pub fn of(topic: &str) -> Export {
        Export {
            topic: topic.into(),
            downscale: 1,
            jpeg_quality: None,
            max_rate_hz: 0.0,
            max_width: None,
            priority: None,
            congestion_control: None,
            express: None,
            paths: 1,
        }
    }
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Tls {
    /// The CA every peer's certificate must be signed by (`ca.pem`).
    pub root_ca_certificate: PathBuf,
    /// This host's certificate (`<role>.pem`, CN = the role) and its key (`<role>.key`).
    pub certificate: PathBuf,
    pub private_key: PathBuf,
    /// When connecting, check that the listener's certificate names the host connected to
    /// (its SANs: make-certs.sh `drone=IP:…`). Off only for a listener whose address is not
    /// known when the certificates are made.
    #[serde(default = "yes")]
    pub verify_name: bool,
}

impl Tls {
    /// Each file must be there and readable: one line naming the missing one (zenoh would
    /// only fail later, when the listener or the first connection is made).
    pub fn check_files(&self) -> Result<()> {
        for (key, path) in
            [("root_ca_certificate", &self.root_ca_certificate), ("certificate", &self.certificate), ("private_key", &self.private_key)]
        {
            if let Err(e) = std::fs::File::open(path) {
                bail!("link.tls.{key}: cannot read {}: {e} (make the certificates with deploy/certs/make-certs.sh)", path.display());
            }
        }
        Ok(())
    }
}

/// Most sessions one export may be sent over (`Export::paths`).
pub const MAX_PATHS: u32 = 4;

fn default_mode() -> String {
    "peer".into()
}
fn one() -> u32 {
    1
}
fn yes() -> bool {
    true
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig { mode: default_mode(), listen: vec![], connect: vec![], export: vec![], import: vec![], tls: None, ground_link: None, access: None }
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
            if !(1..=MAX_PATHS).contains(&e.paths) {
                bail!("export {}: paths must be 1-{MAX_PATHS}", e.topic);
            }
            if e.paths > 1 && self.connect.is_empty() {
                bail!("export {}: paths = {} needs connect endpoints (each path is a connection this host makes)", e.topic, e.paths);
            }
            if self.import.iter().any(|i| patterns_overlap(i, &e.topic)) {
                bail!("topic {} is both exported and imported: the bridge would echo it back", e.topic);
            }
        }
        if self.tls.is_some() {
            // A plain endpoint beside the TLS ones would be a way in without a certificate.
            if let Some(ep) = self.listen.iter().chain(&self.connect).find(|ep| !ep.starts_with("tls/")) {
                bail!("endpoint {ep:?}: with [link.tls] every listen/connect endpoint must be tls/…");
            }
        }
        if let Some(a) = &self.access {
            if self.tls.is_none() {
                bail!("[link.access] needs [link.tls]: identities are the peers' certificate names");
            }
            access::validate(a)?;
        }
        Ok(())
    }

    /// The zenoh config: mode, explicit endpoints, multicast scouting off,
    /// shared memory off (the link is a network path), mutual TLS and the ACL when configured.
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
            t.check_files()?;
            let p = |p: &PathBuf| serde_json::to_string(&p.display().to_string()).unwrap();
            set(&mut c, "transport/link/tls/root_ca_certificate", p(&t.root_ca_certificate))?;
            set(&mut c, "transport/link/tls/listen_certificate", p(&t.certificate))?;
            set(&mut c, "transport/link/tls/listen_private_key", p(&t.private_key))?;
            set(&mut c, "transport/link/tls/connect_certificate", p(&t.certificate))?;
            set(&mut c, "transport/link/tls/connect_private_key", p(&t.private_key))?;
            set(&mut c, "transport/link/tls/enable_mtls", "true".into())?;
            set(&mut c, "transport/link/tls/verify_name_on_connect", t.verify_name.to_string())?;
        }
        if let Some(a) = &self.access {
            set(&mut c, "access_control", access::zenoh_acl(a)?.to_string())?;
        }
        Ok(c)
    }

    /// The most paths any export is sent over (1 when none asks for more).
    pub fn paths(&self) -> u32 {
        self.export.iter().map(|e| e.paths).max().unwrap_or(1).max(1)
    }

    /// The zenoh config of an extra path: this config's identity, TLS, access control and
    /// connect endpoints, listening on nothing (the first session holds the listen endpoints).
    pub fn extra_path_config(&self) -> Result<zenoh::Config> {
        LinkConfig { listen: vec![], ground_link: None, ..self.clone() }.zenoh_config()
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
        c.export.push(Export::of("health/vo"));
        assert!(c.validate().is_err());
        c.import.clear();
        c.export[0].jpeg_quality = Some(0);
        assert!(c.validate().is_err());
        c.export[0].jpeg_quality = None;
        c.mode = "satellite".into();
        assert!(c.validate().is_err());
    }

    #[test]
    fn paths_need_connect_endpoints_and_stay_within_bounds() {
        let f: BridgeFile = toml::from_str("[link]\nconnect = [\"tcp/10.0.0.1:7447\"]\nlisten = [\"tcp/0.0.0.0:7448\"]\n[[link.export]]\ntopic = \"controller/command\"\npaths = 2\n[[link.export]]\ntopic = \"vo/pose\"\n").unwrap();
        f.link.validate().unwrap();
        assert_eq!((f.link.paths(), f.link.export[1].paths), (2, 1));
        assert_eq!(LinkConfig::default().paths(), 1);
        // An extra path connects like the first and listens on nothing (the port is the first's).
        let extra = f.link.extra_path_config().unwrap();
        assert_eq!(extra.get_json("listen/endpoints").unwrap(), "[]");
        assert!(extra.get_json("connect/endpoints").unwrap().contains("tcp/10.0.0.1:7447"));
        let mut listen_only = f.link.clone();
        listen_only.connect.clear();
        let e = listen_only.validate().unwrap_err().to_string();
        assert!(e.contains("paths = 2 needs connect endpoints"), "{e}");
        let mut many = f.link.clone();
        many.export[0].paths = MAX_PATHS + 1;
        assert!(many.validate().is_err());
        many.export[0].paths = 0;
        assert!(many.validate().is_err());
    }

    /// A secured drone's `[link]` with its three (dummy) certificate files in `dir`.
    fn secured(dir: &std::path::Path) -> LinkConfig {
        std::fs::create_dir_all(dir).unwrap();
        for f in ["ca.pem", "drone.pem", "drone.key"] {
            std::fs::write(dir.join(f), "x").unwrap();
        }
        let d = dir.display();
        let f: BridgeFile = toml::from_str(&format!(
            r#"
            [link]
            listen = ["tls/127.0.0.1:7448"]
            import = ["mission/*"]
            [link.tls]
            root_ca_certificate = "{d}/ca.pem"
            certificate = "{d}/drone.pem"
            private_key = "{d}/drone.key"
            [link.access.ground]
            publish = ["mission/*"]
            read = ["camera/down/frame", "health/*"]
            [link.access.monitor]
            read = ["camera/down/frame"]
            "#
        ))
        .unwrap();
        f.link
    }

    fn tmp(tag: &str) -> PathBuf {
        std::env::temp_dir().join(format!("vnav-link-config-{tag}-{}", std::process::id()))
    }

    #[test]
    fn tls_and_access_become_zenoh_mtls_and_acl() {
        let dir = tmp("ok");
        let link = secured(&dir);
        assert!(link.tls.as_ref().unwrap().verify_name, "name verification is on by default");
        let c = link.zenoh_config().unwrap();
        let get = |k: &str| serde_json::from_str::<serde_json::Value>(&c.get_json(k).unwrap()).unwrap();
        assert_eq!(get("transport/link/tls/enable_mtls"), true);
        assert_eq!(get("transport/link/tls/verify_name_on_connect"), true);
        assert_eq!(get("transport/link/tls/root_ca_certificate"), format!("{}/ca.pem", dir.display()));
        assert_eq!(get("transport/link/tls/connect_certificate"), format!("{}/drone.pem", dir.display()));
        assert_eq!(get("transport/link/tls/listen_private_key"), format!("{}/drone.key", dir.display()));
        // zenoh parsed our ACL into its own types: the values survive the round trip.
        assert_eq!(get("access_control/enabled"), true);
        assert_eq!(get("access_control/default_permission"), "deny");
        let subjects = get("access_control/subjects");
        let names: Vec<&str> = subjects.as_array().unwrap().iter().map(|s| s["cert_common_names"][0].as_str().unwrap()).collect();
        assert_eq!(names, ["ground", "monitor"]);
        let rules = get("access_control/rules");
        let ground_publish = rules.as_array().unwrap().iter().find(|r| r["id"] == "ground-publish").unwrap();
        assert_eq!(ground_publish["key_exprs"][0], "vnav/*/mission/**");
        assert!(rules.as_array().unwrap().iter().all(|r| r["id"] != "monitor-publish"));
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn a_missing_certificate_is_named_in_one_line() {
        let dir = tmp("missing");
        let link = secured(&dir);
        std::fs::remove_file(dir.join("drone.key")).unwrap();
        let e = link.zenoh_config().unwrap_err().to_string();
        assert!(e.starts_with("link.tls.private_key: cannot read ") && e.contains("drone.key"), "{e}");
        assert!(e.contains("make-certs.sh") && !e.contains('\n'), "{e}");
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn a_secured_link_refuses_plain_endpoints_and_access_without_tls() {
        let dir = tmp("plain");
        let mut link = secured(&dir);
        link.connect.push("tcp/10.0.0.2:7447".into());
        let e = link.validate().unwrap_err().to_string();
        assert!(e.contains("tcp/10.0.0.2:7447") && e.contains("tls/"), "{e}");
        link.connect.clear();
        link.tls = None;
        link.listen = vec!["tcp/127.0.0.1:7447".into()];
        assert!(link.validate().unwrap_err().to_string().contains("[link.access] needs [link.tls]"));
        let bad: Result<BridgeFile, _> = toml::from_str("[link.access.ground]\npublish = [\"mission/*\"]\nwrite = [\"vo/pose\"]\n");
        assert!(bad.unwrap_err().to_string().contains("unknown field `write`"));
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn the_secured_deploy_examples_are_valid() {
        for (name, text) in [
            ("secure-drone", include_str!("../../../deploy/link/secure-drone.toml")),
            ("secure-ground", include_str!("../../../deploy/link/secure-ground.toml")),
            ("secure-monitor", include_str!("../../../deploy/link/secure-monitor.toml")),
            ("ground-seed", include_str!("../../../deploy/link/ground-seed.toml")),
        ] {
            let f: BridgeFile = toml::from_str(text).unwrap_or_else(|e| panic!("{name}: {e}"));
            f.link.validate().unwrap_or_else(|e| panic!("{name}: {e}"));
            assert!(f.link.tls.is_some(), "{name} has no [link.tls]");
            if name == "secure-monitor" {
                continue; // a client: no access control of its own, nothing imported
            }
            let access = f.link.access.as_ref().expect("a secured example has access control");
            // What this host imports, the peer's grant must let it publish (see crate::access).
            let publisher = if name == "secure-drone" { "ground" } else { "drone" };
            for i in &f.link.import {
                assert!(access[publisher].publish.iter().any(|p| patterns_overlap(p, i) && (p == i || p.ends_with("/*"))), "{name}: import {i} not granted to {publisher}");
            }
            access::zenoh_acl(access).unwrap();
        }
    }

    #[test]
    fn max_width_picks_the_factor_per_frame() {
        let e = Export { jpeg_quality: Some(80), max_width: Some(320), ..Export::of("camera/down/frame") };
        assert_eq!((e.factor_for(640), e.factor_for(320), e.factor_for(1280), e.factor_for(700)), (2, 1, 4, 3));
        assert_eq!(Export { downscale: 2, ..e.clone() }.factor_for(320), 2, "downscale is a minimum");
        assert_eq!(Export { max_width: None, ..e }.factor_for(640), 1);
    }

    #[test]
    fn an_export_may_set_its_topics_qos() {
        use zenoh::qos::{CongestionControl, Priority};
        let f: BridgeFile = toml::from_str(
            "[link]\n[[link.export]]\ntopic = \"vehicle/state\"\npriority = \"data-high\"\ncongestion_control = \"drop\"\n[[link.export]]\ntopic = \"vo/pose\"\n",
        )
        .unwrap();
        let q = f.link.export[0].qos(vnav_schemas::TopicClass::State);
        assert_eq!((q.priority, q.congestion_control, q.express), (Priority::DataHigh, CongestionControl::Drop, false));
        assert_eq!(f.link.export[1].qos(vnav_schemas::TopicClass::State).priority, Priority::Data, "the class default");
        assert!(toml::from_str::<BridgeFile>("[link]\n[[link.export]]\ntopic = \"vo/pose\"\ncongestion_control = \"sometimes\"\n").is_err());
        // The shipped seed's split: the ground sends the controller's setpoints at real-time priority.
        let ground: BridgeFile = toml::from_str(include_str!("../../../deploy/link/ground-seed.toml")).unwrap();
        let cmd = ground.link.export.iter().find(|e| e.topic == "controller/command").unwrap();
        let q = cmd.qos(vnav_schemas::TopicClass::Command);
        assert_eq!((q.priority, q.congestion_control, q.express), (Priority::RealTime, CongestionControl::Block, true));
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
