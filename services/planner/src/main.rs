//! `vnav-planner`: the planner service.
//!
//! Inputs: `mission/plan` (what to fly), `obstacle/state` (detections to add
//! to the map), the pose (`vo/pose` or `sim/truth`, see `pose_source`).
//! Output: `planner/path`.
//!
//! - A mission with a map plans from its start (or, without one, the current
//!   pose) through its waypoints (if any) to its goal with the configured
//!   planner (`sa` | `optimal`), one leg per target, joined into one path.
//! - A mission without a map but with waypoints is passed through as the
//!   path (`planner = "waypoints"`), yaw filled in where it is 0 with the leg
//!   heading.
//! - Altitude: `altitude_m > 0` sets z = −altitude_m on every planned
//!   waypoint; otherwise z is interpolated from the start's to the goal's z.
//! - Replanning: an `obstacle/state` with `detected` projects the obstacle
//!   into the map as one cell `detection_ahead_m` (1 m: the seed's detection
//!   range is 0.9-1.2 m, Sec. 5.4) ahead of the current pose along its
//!   heading, the cell the UAV would enter next. When that adds an occupied
//!   cell, the planner replans from the current pose to the mission's goal.
//!   The UAV is then usually inside the new cell's safety boundary, so the
//!   replan starts from the nearest free cell centre (within
//!   `escape_radius_m`) and the path is prefixed with the current position:
//!   "step out of the boundary, then go round". Intermediate mission
//!   waypoints the pose came within 1 m of are dropped from the replan.
//! - A bad map file, a blocked start/goal or an unreachable goal: one error
//!   line (also the heartbeat's `last_error`), nothing published, the
//!   service goes on with its previous map and path.

use std::time::Duration;

use anyhow::{Context, Result, anyhow, bail};
use serde::{Deserialize, Serialize};
use vnav_bus::clock::monotonic_ns;
use vnav_bus::{Event, Flow, Node};
use vnav_planner::{Cell, OccupancyGrid, Planner, PlannerConfig, PlannerKind, SaConfig};
use vnav_schemas::{MissionPlan, PlannerPath, Stamp, Waypoint, topics};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
enum PoseSource {
    #[default]
    #[serde(rename = "vo/pose")]
    VoPose,
    #[serde(rename = "sim/truth")]
    SimTruth,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct ServiceConfig {
    /// `sa` (the seed's simulated annealing) or `optimal` (Theta*).
    planner: PlannerKind,
    /// Safety distance around obstacles (m), Sec. 5.1.1: 1 m.
    safety_distance_m: f64,
    /// Where the current position comes from.
    pose_source: PoseSource,
    /// A detection becomes the cell this far ahead of the pose (m).
    detection_ahead_m: f64,
    /// Largest distance to a free cell when the replan start is blocked (m).
    escape_radius_m: f64,
    /// Simulated annealing parameters (Eq. 5.1-5.3).
    sa: SaConfig,
}

impl Default for ServiceConfig {
    fn default() -> Self {
        Self {
            planner: PlannerKind::Sa,
            safety_distance_m: vnav_planner::map::DEFAULT_SAFETY_DISTANCE_M,
            pose_source: PoseSource::VoPose,
            detection_ahead_m: 1.0,
            escape_radius_m: 3.0,
            sa: SaConfig::default(),
        }
    }
}

/// The mission being flown: its planner and the request to replan.
struct Active {
    mission_id: u64,
    planner: Planner,
    /// Targets still to reach after the start (waypoints, then the goal).
    targets: Vec<[f64; 3]>,
    z_fixed: Option<f64>,
}

struct Service {
    cfg: ServiceConfig,
    active: Option<Active>,
    pose: Option<([f64; 3], f64)>,
    path_id: u64,
    seq: u64,
}

fn kind_name(k: PlannerKind) -> &'static str {
    match k {
        PlannerKind::Sa => "sa",
        PlannerKind::Optimal => "optimal",
    }
}

fn heading(a: &Waypoint, b: &Waypoint) -> f64 {
    (b.y - a.y).atan2(b.x - a.x)
}

/// Horizontal polyline length (Eq. 5.3).
fn length(wps: &[Waypoint]) -> f64 {
    wps.windows(2).map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y)).sum()
}

/// The nearest free cell centre to `p` within `radius` (metres), or `p` itself when free.
fn escape_point(map: &OccupancyGrid, p: [f64; 2], radius: f64) -> Option<[f64; 2]> {
    let c = map.world_to_cell(p)?;
    if map.cell(c) == Some(Cell::Free) {
        return Some(p);
    }
    let r = (radius / map.resolution()).ceil() as i64;
    let mut best: Option<(f64, [f64; 2])> = None;
    for dy in -r..=r {
        for dx in -r..=r {
            let (ix, iy) = (c.0 as i64 + dx, c.1 as i64 + dy);
            if ix < 0 || iy < 0 || !map.is_free(ix, iy) {
                continue;
            }
            let q = map.cell_centre((ix as usize, iy as usize));
            let d = (q[0] - p[0]).hypot(q[1] - p[1]);
            if d <= radius && best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, q));
            }
        }
    }
    best.map(|(_, q)| q)
}

impl Service {
    /// A new pose; intermediate targets within 1 m are reached and dropped,
    /// so a replan does not fly back to them.
    fn on_pose(&mut self, p: [f64; 3], yaw: f64) {
        self.pose = Some((p, yaw));
        if let Some(a) = self.active.as_mut() {
            while a.targets.len() > 1 && (a.targets[0][0] - p[0]).hypot(a.targets[0][1] - p[1]) < 1.0 {
                a.targets.remove(0);
            }
        }
    }

    fn planner_config(&self) -> PlannerConfig {
        PlannerConfig { sa: self.cfg.sa.clone() }
    }

    fn stamp(&mut self) -> Stamp {
        self.seq += 1;
        Stamp { seq: self.seq, stamp_ns: monotonic_ns() }
    }

    fn pass_through(&mut self, m: &MissionPlan) -> PlannerPath {
        let mut wps = m.waypoints.clone();
        if m.altitude_m > 0.0 {
            wps.iter_mut().for_each(|w| w.z = -m.altitude_m);
        }
        for k in 0..wps.len() {
            if wps[k].yaw == 0.0 && wps.len() > 1 {
                let (a, b) = if k == 0 { (0, 1) } else { (k - 1, k) };
                wps[k].yaw = heading(&wps[a], &wps[b]);
            }
        }
        self.path_id += 1;
        PlannerPath {
            stamp: self.stamp(),
            path_id: self.path_id,
            mission_id: m.mission_id,
            length_m: length(&wps),
            waypoints: wps,
            planner: "waypoints".into(),
        }
    }

    /// Plan `from` through the active mission's targets.
    fn plan_active(&mut self, from: [f64; 3], prefix: Option<[f64; 3]>) -> Result<PlannerPath> {
        let kind = self.cfg.planner;
        let a = self.active.as_mut().ok_or_else(|| anyhow!("no mission to plan"))?;
        let mut out: Vec<Waypoint> = Vec::new();
        if let Some(p) = prefix {
            out.push(Waypoint { x: p[0], y: p[1], z: a.z_fixed.unwrap_or(p[2]), yaw: 0.0 });
        }
        let mut cur = from;
        for (k, t) in a.targets.iter().enumerate() {
            let (s, g) = match a.z_fixed {
                Some(z) => ([cur[0], cur[1], z], [t[0], t[1], z]),
                None => (cur, *t),
            };
            let leg = a
                .planner
                .plan(s, g, kind)
                .with_context(|| format!("mission {}: leg {} ({:.1}, {:.1}) → ({:.1}, {:.1})", a.mission_id, k + 1, s[0], s[1], g[0], g[1]))?;
            let skip = usize::from(!out.is_empty());
            out.extend(leg.waypoints.iter().skip(skip).map(|w| Waypoint { x: w.x, y: w.y, z: w.z, yaw: w.psi }));
            cur = *t;
        }
        // The prefix (current position) faces the first leg.
        if prefix.is_some() && out.len() > 1 {
            out[0].yaw = heading(&out[0], &out[1]);
        }
        self.path_id += 1;
        let mission_id = a.mission_id;
        Ok(PlannerPath {
            stamp: self.stamp(),
            path_id: self.path_id,
            mission_id,
            length_m: length(&out),
            waypoints: out,
            planner: kind_name(kind).into(),
        })
    }

    fn on_mission(&mut self, m: &MissionPlan) -> Result<Option<PlannerPath>> {
        let Some(map_ref) = &m.map else {
            if m.waypoints.is_empty() {
                bail!("mission {}: neither a map nor waypoints", m.mission_id);
            }
            self.active = None;
            return Ok(Some(self.pass_through(m)));
        };
        let map = OccupancyGrid::load(&map_ref.yaml_path, self.cfg.safety_distance_m)
            .with_context(|| format!("mission {}: map {}", m.mission_id, map_ref.yaml_path))?;
        let start = match (&m.start, self.pose) {
            (Some(s), _) => [s.x, s.y, s.z],
            (None, Some((p, _))) => p,
            (None, None) => bail!("mission {}: no start and no pose yet", m.mission_id),
        };
        let mut targets: Vec<[f64; 3]> = m.waypoints.iter().map(|w| [w.x, w.y, w.z]).collect();
        if let Some(g) = &m.goal {
            targets.push([g.x, g.y, g.z]);
        }
        if targets.is_empty() {
            bail!("mission {}: a map but no goal or waypoints", m.mission_id);
        }
        let (ne, last) = (|p: &[f64; 3]| [p[0], p[1]], targets.len() - 1);
        let via: Vec<[f64; 2]> = targets[..last].iter().map(ne).collect();
        vnav_planner::validate_mission(&map, Some(ne(&start)), &via, Some(ne(&targets[last])))
            .with_context(|| format!("mission {}: map {}", m.mission_id, map_ref.yaml_path))?;
        let planner = Planner::new(map, self.planner_config())?;
        let previous = self.active.replace(Active {
            mission_id: m.mission_id,
            planner,
            targets,
            z_fixed: (m.altitude_m > 0.0).then_some(-m.altitude_m),
        });
        match self.plan_active(start, None) {
            Ok(p) => Ok(Some(p)),
            Err(e) => {
                self.active = previous; // keep flying the old mission
                Err(e)
            }
        }
    }

    /// A detection: mark the cell ahead; replan when the map changed.
    fn on_detection(&mut self) -> Result<Option<PlannerPath>> {
        let (Some((p, yaw)), Some(a)) = (self.pose, self.active.as_mut()) else {
            return Ok(None);
        };
        let d = self.cfg.detection_ahead_m;
        let cell = [p[0] + d * yaw.cos(), p[1] + d * yaw.sin()];
        if a.planner.add_occupied_points(&[cell]) == 0 {
            return Ok(None);
        }
        tracing::info!("obstacle at ({:.1}, {:.1}): replanning from ({:.1}, {:.1})", cell[0], cell[1], p[0], p[1]);
        let start = escape_point(a.planner.map(), [p[0], p[1]], self.cfg.escape_radius_m)
            .ok_or_else(|| anyhow!("replan: no free cell within {} m of ({:.1}, {:.1})", self.cfg.escape_radius_m, p[0], p[1]))?;
        let prefix = (start != [p[0], p[1]]).then_some(p);
        self.plan_active([start[0], start[1], p[2]], prefix).map(Some)
    }
}

fn main() -> Result<()> {
    let mut node = Node::init("planner")?;
    let cfg: ServiceConfig = node.config()?;
    cfg.sa.validate().map_err(|e| anyhow!("bad [sa] config: {e}"))?;
    let missions = node.subscribe(&topics::MISSION_PLAN)?;
    let obstacles = node.subscribe(&topics::OBSTACLE_STATE)?;
    let vo = node.subscribe(&topics::VO_POSE)?;
    let truth = node.subscribe(&topics::SIM_TRUTH)?;
    let paths = node.publisher(&topics::PLANNER_PATH)?;
    tracing::info!("planner {} (safety {} m), pose from {:?}", kind_name(cfg.planner), cfg.safety_distance_m, cfg.pose_source);
    let source = cfg.pose_source;
    let mut svc = Service { cfg, active: None, pose: None, path_id: 0, seq: 0 };
    // Restarted mid-flight: the controller flies the path already published. The mission
    // (a state topic) comes again and is planned again to rebuild the state for replans, but
    // not published: the path published is the one being flown, as it was, at once (same id:
    // the controller keeps flying it; a new one would start the flight over from its first
    // waypoint), so that the topic holds it for a controller that restarts later.
    let checkpoint = node.checkpoint_path("path");
    let mut resumed = vnav_bus::checkpoint::load::<PlannerPath>(&checkpoint);
    if let Some(p) = &resumed {
        (svc.path_id, svc.seq) = (p.path_id, p.stamp.seq);
        tracing::info!("restart {}: mission {}: path {} again, as flown", node.restarts(), p.mission_id, p.path_id);
        paths.publish(p)?;
    }
    let publish = |p: PlannerPath, status: &mut vnav_bus::node::Status| -> Result<()> {
        tracing::info!("path {} ({}): {} waypoints, {:.2} m", p.path_id, p.planner, p.waypoints.len(), p.length_m);
        paths.publish(&p)?;
        if let Err(e) = vnav_bus::checkpoint::save(&checkpoint, &p) {
            tracing::warn!("checkpoint not written: {e:#}");
        }
        status.last_error = None;
        Ok(())
    };
    node.run(&[&missions, &obstacles, &vo, &truth], Some(Duration::from_secs(1)), |event, status| {
        match event {
            Event::Input(0) => {
                if let Some(m) = missions.latest()?
                    && let Some(p) = svc.on_mission(&m)?
                {
                    match resumed.take() {
                        Some(r) if r.mission_id == m.mission_id => {
                            tracing::info!("mission {}: flying on with path {}", m.mission_id, r.path_id);
                        }
                        _ => publish(p, status)?,
                    }
                }
            }
            Event::Input(1) => {
                let mut detected = false;
                while let Some(o) = obstacles.recv()? {
                    detected |= o.detected;
                }
                if detected && let Some(p) = svc.on_detection()? {
                    publish(p, status)?;
                }
            }
            Event::Input(2) => {
                if let Some(v) = vo.latest()?
                    && source == PoseSource::VoPose
                {
                    svc.on_pose(v.position, v.attitude.yaw);
                }
            }
            Event::Input(3) => {
                if let Some(t) = truth.latest()?
                    && source == PoseSource::SimTruth
                {
                    svc.on_pose(t.position, t.attitude.yaw);
                }
            }
            _ => {}
        }
        Ok(Flow::Continue)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escape_point_finds_the_nearest_free_cell() {
        // 1 m cells, obstacle at column 5: columns 4-6 are occupied/safety.
        let mut rows = vec![".........."; 5];
        rows[2] = ".....#....";
        let map = OccupancyGrid::from_ascii(&rows.join("\n"), 1.0, 1.0).unwrap();
        // (4.5, 2.5) is in the safety ring of (5, 2); the nearest free centre is 1 m west or a corner.
        let q = escape_point(&map, [4.5, 2.5], 3.0).unwrap();
        assert!(map.world_to_cell(q).and_then(|c| map.cell(c)) == Some(Cell::Free));
        assert!(((q[0] - 4.5).hypot(q[1] - 2.5) - 1.0).abs() < 1e-9, "{q:?}");
        // A free point is its own escape.
        assert_eq!(escape_point(&map, [0.5, 0.5], 3.0), Some([0.5, 0.5]));
    }

    #[test]
    fn pass_through_fills_heading_and_altitude() {
        let mut s = Service { cfg: ServiceConfig::default(), active: None, pose: None, path_id: 0, seq: 0 };
        let m = MissionPlan {
            waypoints: vec![Waypoint { x: 0.0, y: 0.0, z: 0.0, yaw: 0.0 }, Waypoint { x: 0.0, y: 3.0, z: 0.0, yaw: 0.0 }],
            altitude_m: 1.5,
            ..Default::default()
        };
        let p = s.on_mission(&m).unwrap().unwrap();
        assert_eq!(p.planner, "waypoints");
        assert!((p.length_m - 3.0).abs() < 1e-12);
        assert!(p.waypoints.iter().all(|w| w.z == -1.5));
        assert!((p.waypoints[1].yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }
}
