//! Access control of the secured link, in our own terms: for each peer identity (the common
//! name of its certificate, made by `deploy/certs/make-certs.sh`), the topics it may publish to
//! this host and the topics it may read from this host. Turned into zenoh's own ACL
//! (`access_control`, subjects by `cert_common_names`, default deny), so the check happens in
//! zenoh's routing before a sample reaches the bridge.
//!
//! Each grant is two halves, because zenoh routes a sample only to a peer that declared a
//! matching subscriber:
//! * `publish`: the peer's `put`/`delete` on those topics are let in (ingress), and this host's
//!   subscriber declarations on them are let out to that peer (egress), else it would never
//!   learn that anyone here listens.
//! * `read`: the peer's subscriber declarations on those topics are let in, and this host's
//!   samples on them are let out.
//!
//! Everything else is denied: any message on any other key, every other identity, and every
//! link without a certificate (a plain tcp/ link has no common name, so it matches no subject).
//! Keys are `vnav/*/<topic>` (any vehicle): an identity's rights do not depend on the vehicle.
//!
//! A rule's key must *include* what a peer declares: a peer that subscribes to `health/**`
//! needs `health/*` in its `read`, not `health/vo`. Likewise a `publish` grant must cover this
//! host's import patterns (an import of `mission/*` is a subscription to `mission/**`).

use std::collections::BTreeMap;

use anyhow::{Result, bail};
use serde::Deserialize;
use serde_json::{Value, json};

/// What one identity may do on this host's link (topic names, or prefixes ending in `/*`).
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Grant {
    /// Topics this identity may publish to this host (e.g. the ground's `mission/*`).
    #[serde(default)]
    pub publish: Vec<String>,
    /// Topics this identity may read from this host (e.g. `camera/down/frame`).
    #[serde(default)]
    pub read: Vec<String>,
}

/// `[link.access.<identity>]` tables: identity (certificate common name) → its grant.
pub type Access = BTreeMap<String, Grant>;

/// An identity is a certificate common name as make-certs.sh writes it.
fn valid_identity(id: &str) -> bool {
    !id.is_empty() && id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

/// The zenoh key expression of a topic pattern: `a/b` → `vnav/*/a/b`, `a/*` → `vnav/*/a/**`.
pub fn key_expr(pattern: &str) -> Result<String> {
    let (stem, wild) = match pattern.strip_suffix("/*") {
        Some(s) => (s, true),
        None => (pattern, false),
    };
    let chunk_ok = |c: &str| !c.is_empty() && !c.contains(['*', '$', '#', '?', ' ']);
    if !stem.split('/').all(chunk_ok) {
        bail!("topic pattern {pattern:?} must be a topic name or a prefix ending in /* (e.g. mission/*)");
    }
    Ok(if wild { format!("vnav/*/{stem}/**") } else { format!("vnav/*/{stem}") })
}

/// Refuses grants zenoh would reject later with a less clear message.
pub fn validate(access: &Access) -> Result<()> {
    for (id, g) in access {
        if !valid_identity(id) {
            bail!("link.access: identity {id:?} must be a certificate common name (letters, digits, - or _)");
        }
        for p in g.publish.iter().chain(&g.read) {
            key_expr(p).map_err(|e| anyhow::anyhow!("link.access.{id}: {e}"))?;
        }
    }
    Ok(())
}

/// zenoh's `access_control` section for `access`: enabled, default deny, one subject per
/// identity (its certificate's common name, on TLS links only) and one policy tying it to its
/// rules.
pub fn zenoh_acl(access: &Access) -> Result<Value> {
    validate(access)?;
    let keys = |ps: &[String]| ps.iter().map(|p| key_expr(p)).collect::<Result<Vec<_>>>();
    let mut rules = Vec::new();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for (id, g) in access {
        let mut mine = Vec::new();
        let mut rule = |name: &str, key_exprs: &[String], messages: &[&str], flow: &str| {
            let rid = format!("{id}-{name}");
            rules.push(json!({
                "id": rid, "key_exprs": key_exprs, "messages": messages, "flows": [flow], "permission": "allow",
            }));
            mine.push(rid);
        };
        if !g.publish.is_empty() {
            let k = keys(&g.publish)?;
            rule("publish", &k, &["put", "delete"], "ingress");
            rule("publish-route", &k, &["declare_subscriber"], "egress");
        }
        if !g.read.is_empty() {
            let k = keys(&g.read)?;
            rule("read", &k, &["declare_subscriber"], "ingress");
            rule("read-data", &k, &["put", "delete"], "egress");
        }
        if mine.is_empty() {
            continue; // no rights: the same as an unknown identity
        }
        subjects.push(json!({ "id": id, "cert_common_names": [id], "link_protocols": ["tls"] }));
        policies.push(json!({ "id": id, "rules": mine, "subjects": [id] }));
    }
    Ok(json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grant(publish: &[&str], read: &[&str]) -> Grant {
        Grant { publish: publish.iter().map(|s| s.to_string()).collect(), read: read.iter().map(|s| s.to_string()).collect() }
    }

    #[test]
    fn topic_patterns_become_key_expressions() {
        assert_eq!(key_expr("mission/command").unwrap(), "vnav/*/mission/command");
        assert_eq!(key_expr("health/*").unwrap(), "vnav/*/health/**");
        for bad in ["", "/vo", "vo/", "a/**", "a/*/b", "$*", "a b"] {
            assert!(key_expr(bad).is_err(), "{bad:?} accepted");
        }
    }

    #[test]
    fn grants_become_allow_rules_in_both_directions() {
        let access: Access = [
            ("ground".to_string(), grant(&["mission/*"], &["camera/down/frame"])),
            ("monitor".to_string(), grant(&[], &["camera/down/frame", "health/*"])),
        ]
        .into();
        let acl = zenoh_acl(&access).unwrap();
        assert_eq!(acl["enabled"], true);
        assert_eq!(acl["default_permission"], "deny");
        let rule = |id: &str| acl["rules"].as_array().unwrap().iter().find(|r| r["id"] == id).cloned();
        let r = rule("ground-publish").unwrap();
        assert_eq!(r["key_exprs"], json!(["vnav/*/mission/**"]));
        assert_eq!(r["messages"], json!(["put", "delete"]));
        assert_eq!(r["flows"], json!(["ingress"]));
        assert_eq!(r["permission"], "allow");
        assert_eq!(rule("ground-publish-route").unwrap()["flows"], json!(["egress"]));
        assert_eq!(rule("ground-read").unwrap()["messages"], json!(["declare_subscriber"]));
        assert_eq!(rule("ground-read-data").unwrap()["flows"], json!(["egress"]));
        // The monitor publishes nothing: no publish rule at all, so default deny holds.
        assert!(rule("monitor-publish").is_none());
        assert_eq!(rule("monitor-read").unwrap()["key_exprs"], json!(["vnav/*/camera/down/frame", "vnav/*/health/**"]));
        let subj = &acl["subjects"][1];
        assert_eq!(subj["id"], "monitor");
        assert_eq!(subj["cert_common_names"], json!(["monitor"]));
        assert_eq!(subj["link_protocols"], json!(["tls"]));
        assert_eq!(acl["policies"][0]["rules"], json!(["ground-publish", "ground-publish-route", "ground-read", "ground-read-data"]));
        assert_eq!(acl["policies"][1]["subjects"], json!(["monitor"]));
    }

    #[test]
    fn an_identity_without_rights_is_left_out() {
        let access: Access = [("nobody".to_string(), Grant::default())].into();
        let acl = zenoh_acl(&access).unwrap();
        assert!(acl["subjects"].as_array().unwrap().is_empty());
        assert!(acl["rules"].as_array().unwrap().is_empty());
    }

    #[test]
    fn bad_identities_and_topics_are_refused() {
        let e = zenoh_acl(&[("ground station".to_string(), grant(&["vo/pose"], &[]))].into()).unwrap_err();
        assert!(e.to_string().contains("identity \"ground station\""), "{e}");
        let e = zenoh_acl(&[("ground".to_string(), grant(&["mission/**"], &[]))].into()).unwrap_err();
        assert!(e.to_string().contains("link.access.ground") && e.to_string().contains("mission/**"), "{e}");
    }
}
