//! `vnav fly … --setup deploy/drone-<x>.toml --ground deploy/ground-<x>.toml`: a mission flown
//! by two hosts, the drone and the ground PC, each with its own bus and bridge, meeting over the
//! zenoh link (the seed's split, or the on-board one).
//!
//! Both deploy files become one launch: the drone's services on a bus domain of their own
//! (`VNAV_HOST` = `<this process's VNAV_HOST or vnav>-drone`), the ground's on this process's
//! domain, where `vnav fly` itself watches and sends the mission from, as the ground station
//! does. With `--netns DRONE,GROUND` each side runs in its network namespace (`ip netns exec`),
//! so everything between them crosses a real network path (the tests' veth pair with netem).
//! The bridges' endpoints are set to meet: the drone's listens on the drone's address, the
//! ground's connects to it (and listens nowhere: the monitors of a test attach to the buses).

use std::path::Path;

use anyhow::{Context, Result, bail};

use crate::launch::{DeployFile, ServiceSpec, resolve_command};

/// The two hosts of a split flight.
#[derive(Debug, Clone, PartialEq)]
pub struct Split {
    /// The ground PC's deploy file (relative to the project root, or absolute).
    pub ground: std::path::PathBuf,
    /// Network namespaces (drone, ground).
    pub netns: Option<(String, String)>,
    /// The drone's address as the ground reaches it.
    pub drone_address: String,
    /// The link's port on the drone.
    pub port: u16,
    /// Where the ground's bridge connects instead of the drone's address (`HOST:PORT`: a relay
    /// on the ground host, e.g. the tests' delay proxy where the kernel has no tc netem).
    pub via: Option<String>,
    /// The secured link's certificates from this directory instead of the link configs' own
    /// (each side keeps its identity: `<dir>/ca.pem` and `<dir>/<role>.pem`/`.key` with the
    /// role file names of its `[link.tls]`).
    pub certs: Option<std::path::PathBuf>,
}

impl Split {
    /// `--netns DRONE,GROUND`.
    pub fn parse_netns(s: &str) -> Result<(String, String)> {
        match s.split_once(',') {
            Some((a, b)) if !a.is_empty() && !b.is_empty() && !b.contains(',') => Ok((a.to_string(), b.to_string())),
            _ => bail!("--netns takes DRONE,GROUND (two network namespace names), got {s:?}"),
        }
    }
}

/// The drone side's bus domain.
pub fn drone_host() -> String {
    format!("{}-drone", std::env::var("VNAV_HOST").unwrap_or_else(|_| "vnav".into()))
}

fn is_bridge(s: &ServiceSpec) -> bool {
    s.command == "vnav-bridge" || s.command.ends_with("/vnav-bridge")
}

fn endpoints(list: Vec<String>) -> toml::Value {
    toml::Value::Array(list.into_iter().map(toml::Value::String).collect())
}

/// The `[link.tls]` table of a bridge's link config (`root`-relative), if it has one.
fn link_tls(bridge: &ServiceSpec, root: &Path) -> Result<Option<toml::Table>> {
    let Some(config) = &bridge.config else { return Ok(None) };
    link_tls_of(&root.join(config))
}

/// The `[link.tls]` table of the link config at `path`, if it has one.
pub fn link_tls_of(path: &Path) -> Result<Option<toml::Table>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("the bridge's link config {}", path.display()))?;
    let file: toml::Table = toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    Ok(file.get("link").and_then(|l| l.get("tls")).and_then(|t| t.as_table()).cloned())
}

/// `tls` with its three files taken from `dir`, same file names (so the same identity).
pub fn tls_from(mut tls: toml::Table, dir: &Path) -> Result<toml::Table> {
    for key in ["root_ca_certificate", "certificate", "private_key"] {
        let name = tls.get(key).and_then(|v| v.as_str()).and_then(|p| Path::new(p).file_name()).map(|n| n.to_owned());
        let Some(name) = name else { bail!("link.tls.{key} is missing or not a file path") };
        tls.insert(key.into(), toml::Value::String(dir.join(name).to_string_lossy().into_owned()));
    }
    Ok(tls)
}

/// Both sides as one deploy (see the module docs). The vehicle name is the drone's. A side
/// whose link config has `[link.tls]` (the secured link, as shipped) meets on `tls/`
/// endpoints; both sides must agree.
pub fn merge(drone: DeployFile, ground: DeployFile, split: &Split, root: &Path) -> Result<DeployFile> {
    let bridge = |d: &DeployFile| -> Result<ServiceSpec> {
        let mut b = d.services.iter().filter(|s| is_bridge(s));
        match (b.next(), b.next()) {
            (Some(s), None) => Ok(s.clone()),
            _ => bail!("each side of a split needs exactly one vnav-bridge ({:?} has {})", d.deploy.name, d.services.iter().filter(|s| is_bridge(s)).count()),
        }
    };
    let tls = [link_tls(&bridge(&drone)?, root)?, link_tls(&bridge(&ground)?, root)?];
    let secured = match &tls {
        [Some(_), Some(_)] => true,
        [None, None] => false,
        _ => bail!("one side of the split has [link.tls] and the other not: both link configs must be secured or neither"),
    };
    if split.certs.is_some() && !secured {
        bail!("--certs needs secured link configs ([link.tls])");
    }
    let scheme = if secured { "tls" } else { "tcp" };
    let endpoint = format!("{scheme}/{}:{}", split.drone_address, split.port);
    let connect = split.via.as_ref().map(|v| format!("{scheme}/{v}")).unwrap_or_else(|| endpoint.clone());
    let [drone_tls, ground_tls] = tls;
    let mut merged = DeployFile { deploy: drone.deploy.clone(), services: Vec::new() };
    merged.deploy.name = format!("{} + {}", drone.deploy.name, ground.deploy.name);
    for (side, d, tls) in [("drone", drone, drone_tls), ("ground", ground, ground_tls)] {
        for mut s in d.services {
            s.name = format!("{side}-{}", s.name);
            if side == "drone" {
                s.env.insert("VNAV_HOST".into(), drone_host());
            }
            if is_bridge(&s) {
                let mut link = toml::Table::new();
                if side == "drone" {
                    link.insert("listen".into(), endpoints(vec![endpoint.clone()]));
                } else {
                    link.insert("connect".into(), endpoints(vec![connect.clone()]));
                    link.insert("listen".into(), endpoints(vec![]));
                }
                if let (Some(dir), Some(tls)) = (&split.certs, &tls) {
                    link.insert("tls".into(), toml::Value::Table(tls_from(tls.clone(), &root.join(dir))?));
                }
                s.set.insert("link".into(), toml::Value::Table(link));
            }
            merged.services.push(s);
        }
    }
    Ok(merged)
}

/// Runs each side's services in its network namespace: `ip netns exec NS <binary> <args>`.
/// (After [`super::mission::derive_setup`], which finds the services by their binaries.)
pub fn into_netns(mut d: DeployFile, netns: &(String, String)) -> DeployFile {
    for s in &mut d.services {
        let ns = if s.name.starts_with("drone-") { &netns.0 } else { &netns.1 };
        let binary = resolve_command(&s.command).to_string_lossy().into_owned();
        let mut args = vec!["netns".to_string(), "exec".into(), ns.clone(), binary];
        args.append(&mut s.args);
        s.args = args;
        s.command = "ip".into();
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> std::path::PathBuf {
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
    }

    fn load(name: &str) -> DeployFile {
        DeployFile::load(&root().join("deploy").join(name)).unwrap()
    }

    #[test]
    fn the_seed_split_merges_into_two_hosts_that_meet() {
        let split = Split { ground: "deploy/ground-seed.toml".into(), netns: None, drone_address: "10.1.2.3".into(), port: 7555, via: None, certs: None };
        let d = merge(load("drone-seed.toml"), load("ground-seed.toml"), &split, &root()).unwrap();
        let names: Vec<&str> = d.services.iter().map(|s| s.name.as_str()).collect();
        assert!(names.contains(&"drone-sim") && names.contains(&"drone-gateway") && names.contains(&"ground-vo") && names.contains(&"ground-controller"), "{names:?}");
        assert!(!names.contains(&"drone-vo"), "VO runs on the ground in the seed's split");
        let by = |n: &str| d.services.iter().find(|s| s.name == n).unwrap();
        // The shipped link configs are the secured ones: the sides meet on tls/, with their files.
        assert_eq!(by("drone-bridge").set["link"]["listen"].as_array().unwrap()[0].as_str(), Some("tls/10.1.2.3:7555"));
        assert_eq!(by("ground-bridge").set["link"]["connect"].as_array().unwrap()[0].as_str(), Some("tls/10.1.2.3:7555"));
        assert!(by("ground-bridge").set["link"].get("tls").is_none(), "no --certs: the config's own files");
        assert_eq!(by("drone-gateway").env["VNAV_HOST"], drone_host());
        assert!(!by("ground-vo").env.contains_key("VNAV_HOST"), "the ground is this process's domain");
        let w = into_netns(d, &("nsd".into(), "nsg".into()));
        let sim = w.services.iter().find(|s| s.name == "drone-sim").unwrap();
        assert_eq!((sim.command.as_str(), &sim.args[..3]), ("ip", &["netns".to_string(), "exec".into(), "nsd".into()][..]));
        assert!(sim.args[3].ends_with("vnav-sim") && sim.args[4] == "--scenario");
        assert_eq!(w.services.iter().find(|s| s.name == "ground-vo").unwrap().args[2], "nsg");
    }

    #[test]
    fn the_onboard_split_keeps_the_processing_on_the_drone_and_bad_input_is_refused() {
        let split = Split {
            ground: "deploy/ground-monitor.toml".into(),
            netns: None,
            drone_address: "127.0.0.1".into(),
            port: 7556,
            via: Some("127.0.0.1:17447".into()),
            certs: Some("/tmp/c".into()),
        };
        let d = merge(load("drone-onboard.toml"), load("ground-monitor.toml"), &split, &root()).unwrap();
        let by = |n: &str| d.services.iter().find(|s| s.name == n).unwrap();
        assert_eq!(by("ground-bridge").set["link"]["connect"].as_array().unwrap()[0].as_str(), Some("tls/127.0.0.1:17447"), "through the relay");
        assert_eq!(by("drone-bridge").set["link"]["listen"].as_array().unwrap()[0].as_str(), Some("tls/127.0.0.1:7556"));
        // --certs: each side keeps its identity, from the given directory.
        let tls = |n: &str, k: &str| by(n).set["link"]["tls"][k].as_str().unwrap().to_string();
        assert_eq!((tls("drone-bridge", "certificate"), tls("drone-bridge", "private_key")), ("/tmp/c/drone.pem".into(), "/tmp/c/drone.key".into()));
        assert_eq!((tls("ground-bridge", "certificate"), tls("ground-bridge", "root_ca_certificate")), ("/tmp/c/ground.pem".into(), "/tmp/c/ca.pem".into()));
        let ground: Vec<&str> = d.services.iter().filter(|s| s.name.starts_with("ground-")).map(|s| s.name.as_str()).collect();
        assert_eq!(ground, ["ground-bridge"]);
        let mut no_bridge = load("ground-monitor.toml");
        no_bridge.services.clear();
        assert!(merge(load("drone-onboard.toml"), no_bridge, &split, &root()).is_err());
        // A secured drone and a plain ground cannot meet.
        let mut plain = load("ground-monitor.toml");
        plain.services[0].config = Some("deploy/link/sim.toml".into());
        let e = merge(load("drone-onboard.toml"), plain, &split, &root()).unwrap_err().to_string();
        assert!(e.contains("[link.tls]"), "{e}");
        assert!(Split::parse_netns("a,b").is_ok());
        assert!(Split::parse_netns("a").is_err() && Split::parse_netns("a,").is_err() && Split::parse_netns("a,b,c").is_err());
    }
}
