//! Checkpoints: the last state a service published, kept on the host so that a service the
//! launcher restarts (after a crash or kill -9) resumes where it was instead of from its
//! initial state (the VO from the vehicle's pose, not from the origin). The bus cannot hold
//! this: a state topic's last sample lives in its publisher's shared memory and dies with it.
//!
//! A checkpoint is one message in the bus's wire format (envelope + bincode), written to a
//! temporary file and renamed over the old one, so a kill mid-write leaves the previous
//! checkpoint whole. Files live under `$VNAV_CHECKPOINT_DIR` (default
//! `<temp dir>/vnav-checkpoints`)/`<vehicle>/<service>.<what>`: one set per vehicle.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use vnav_schemas::Message;

/// Where checkpoints of `vehicle`'s services are.
pub fn dir(vehicle: &str) -> PathBuf {
    let base = std::env::var_os("VNAV_CHECKPOINT_DIR").map(PathBuf::from).unwrap_or_else(|| std::env::temp_dir().join("vnav-checkpoints"));
    base.join(vehicle)
}

/// Writes `msg` atomically to `path` (creating its directory).
pub fn save<M: Message>(path: &Path, msg: &M) -> Result<()> {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, vnav_schemas::encode(msg, 0)).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
}

/// The message saved at `path`; `None` when there is none or it does not decode (a
/// checkpoint of another schema version is as good as none).
pub fn load<M: Message>(path: &Path) -> Option<M> {
    let bytes = std::fs::read(path).ok()?;
    vnav_schemas::decode::<M>(&bytes).ok().map(|(_, m)| m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use vnav_schemas::{Stamp, VoPose};

    #[test]
    fn a_checkpoint_round_trips_and_garbage_is_none() {
        let d = std::env::temp_dir().join(format!("vnav-checkpoint-test-{}", std::process::id()));
        let p = d.join("vo.pose");
        assert!(load::<VoPose>(&p).is_none());
        let pose = VoPose { stamp: Stamp { seq: 41, stamp_ns: 7 }, position: [1.0, -2.0, -1.5], ..Default::default() };
        save(&p, &pose).unwrap();
        save(&p, &VoPose { stamp: Stamp { seq: 42, stamp_ns: 8 }, ..pose.clone() }).unwrap();
        assert_eq!(load::<VoPose>(&p).map(|p| p.stamp.seq), Some(42));
        std::fs::write(&p, b"torn").unwrap();
        assert!(load::<VoPose>(&p).is_none());
        let _ = std::fs::remove_dir_all(&d);
    }
}
