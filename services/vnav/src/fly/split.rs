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

use anyhow::{Result, bail};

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

/// Both sides as one deploy (see the module docs). The vehicle name is the drone's.
pub fn merge(drone: DeployFile, ground: DeployFile, split: &Split) -> Result<DeployFile> {
    if drone.services.iter().filter(|s| is_bridge(s)).count() != 1 || ground.services.iter().filter(|s| is_bridge(s)).count() != 1 {
        bail!("each side of a split needs exactly one vnav-bridge (drone {:?}, ground {:?})", drone.deploy.name, ground.deploy.name);
    }
    let endpoint = format!("tcp/{}:{}", split.drone_address, split.port);
    let connect = split.via.as_ref().map(|v| format!("tcp/{v}")).unwrap_or_else(|| endpoint.clone());
    let mut merged = DeployFile { deploy: drone.deploy.clone(), services: Vec::new() };
    merged.deploy.name = format!("{} + {}", drone.deploy.name, ground.deploy.name);
    for (side, d) in [("drone", drone), ("ground", ground)] {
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

    fn load(name: &str) -> DeployFile {
        DeployFile::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy").join(name)).unwrap()
    }

    #[test]
    fn the_seed_split_merges_into_two_hosts_that_meet() {
        let split = Split { ground: "deploy/ground-seed.toml".into(), netns: None, drone_address: "10.1.2.3".into(), port: 7555, via: None };
        let d = merge(load("drone-seed.toml"), load("ground-seed.toml"), &split).unwrap();
        let names: Vec<&str> = d.services.iter().map(|s| s.name.as_str()).collect();
        assert!(names.contains(&"drone-sim") && names.contains(&"drone-gateway") && names.contains(&"ground-vo") && names.contains(&"ground-controller"), "{names:?}");
        assert!(!names.contains(&"drone-vo"), "VO runs on the ground in the seed's split");
        let by = |n: &str| d.services.iter().find(|s| s.name == n).unwrap();
        assert_eq!(by("drone-bridge").set["link"]["listen"].as_array().unwrap()[0].as_str(), Some("tcp/10.1.2.3:7555"));
        assert_eq!(by("ground-bridge").set["link"]["connect"].as_array().unwrap()[0].as_str(), Some("tcp/10.1.2.3:7555"));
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
        let split = Split { ground: "deploy/ground-monitor.toml".into(), netns: None, drone_address: "127.0.0.1".into(), port: 7556, via: Some("127.0.0.1:17447".into()) };
        let d = merge(load("drone-onboard.toml"), load("ground-monitor.toml"), &split).unwrap();
        let by = |n: &str| d.services.iter().find(|s| s.name == n).unwrap();
        assert_eq!(by("ground-bridge").set["link"]["connect"].as_array().unwrap()[0].as_str(), Some("tcp/127.0.0.1:17447"), "through the relay");
        assert_eq!(by("drone-bridge").set["link"]["listen"].as_array().unwrap()[0].as_str(), Some("tcp/127.0.0.1:7556"));
        let ground: Vec<&str> = d.services.iter().filter(|s| s.name.starts_with("ground-")).map(|s| s.name.as_str()).collect();
        assert_eq!(ground, ["ground-bridge"]);
        let mut no_bridge = load("ground-monitor.toml");
        no_bridge.services.clear();
        assert!(merge(load("drone-onboard.toml"), no_bridge, &split).is_err());
        assert!(Split::parse_netns("a,b").is_ok());
        assert!(Split::parse_netns("a").is_err() && Split::parse_netns("a,").is_err() && Split::parse_netns("a,b,c").is_err());
    }
}
