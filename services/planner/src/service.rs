//! What the `vnav-planner` service does between the bus and [`Planner`], with no bus, no
//! clock and no file reads, so it is testable: missions in, `planner/path` out.
//!
//! Inputs (one method each, times passed in):
//! - [`PlannerService::on_mission`]: `mission/plan` with its map already loaded
//!   ([`load_mission_map`], the one piece of I/O, called by the main).
//! - [`PlannerService::on_detection`]: an `obstacle/state` that reports a detection.
//! - [`PlannerService::on_pose`]: `vo/pose` or `sim/truth`; only the configured
//!   [`PoseSource`] is used.
//! - [`PlannerService::resume`]: the checkpoint of a restarted service.
//!
//! Outputs: a [`PlannerPath`] to publish (also the checkpoint: the last path published),
//! [`MissionOutput::FlyingOn`] when a restarted service keeps the path it published, and a
//! [`Replan`] whose `Display` is the log line of a replan.
//!
//! Behaviour:
//! - A mission with a map plans from its start (or, without one, the current pose) through
//!   its waypoints (if any) to its goal with the configured planner (`sa` | `optimal`), one
//!   leg per target, joined into one path.
//! - A mission without a map but with waypoints is passed through as the path
//!   (`planner = "waypoints"`), yaw filled in where it is 0 with the leg heading.
//! - Altitude: `altitude_m > 0` sets z = −altitude_m on every planned waypoint; otherwise z
//!   is interpolated from the start's to the goal's z.
//! - Replanning: a detection projects the obstacle into the map as one cell
//!   `detection_ahead_m` (1 m: the seed's detection range is 0.9-1.2 m, Sec. 5.4) ahead of
//!   the current pose along its heading, the cell the UAV would enter next. When that adds
//!   an occupied cell, the planner replans from the current pose to the mission's goal. The
//!   UAV is then usually inside the new cell's safety boundary, so the replan starts from the
//!   nearest free cell centre (within `escape_radius_m`) and the path is prefixed with the
//!   current position: "step out of the boundary, then go round". Intermediate mission
//!   waypoints the pose came within 1 m of are dropped from the replan.
//! - A bad map file, a blocked start/goal or an unreachable goal: an error, no path, and the
//!   service goes on with its previous map and path.
//! - Restarted mid-flight ([`PlannerService::resume`]): the controller flies the path
//!   already published. The mission (a state topic) comes again and is planned again to
//!   rebuild the state for replans, but not published: the path published is the one being
//!   flown (same id: the controller keeps flying it; a new one would start the flight over
//!   from its first waypoint).

use serde::{Deserialize, Serialize};
use vnav_schemas::{self as schemas, MissionPlan, PlannerPath, Stamp};

use crate::map::DEFAULT_SAFETY_DISTANCE_M;
use crate::{Cell, MapError, OccupancyGrid, PlanError, Planner, PlannerConfig, PlannerKind, SaConfig};

/// Where the current position comes from (`pose_source`).
pub use vnav_schemas::PoseSource;

/// The service's TOML config (`deploy/config/planner.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServiceConfig {
    /// `sa` (the seed's simulated annealing) or `optimal` (Theta*).
    pub planner: PlannerKind,
    /// Safety distance around obstacles (m), Sec. 5.1.1: 1 m.
    pub safety_distance_m: f64,
    /// Where the current position comes from.
    pub pose_source: PoseSource,
    /// A detection becomes the cell this far ahead of the pose (m).
    pub detection_ahead_m: f64,
    /// Largest distance to a free cell when the replan start is blocked (m).
    pub escape_radius_m: f64,
    /// Simulated annealing parameters (Eq. 5.1-5.3).
    pub sa: SaConfig,
}

impl Default for ServiceConfig {
    fn default() -> Self {
        Self {
            planner: PlannerKind::Sa,
            safety_distance_m: DEFAULT_SAFETY_DISTANCE_M,
            pose_source: PoseSource::VoPose,
            detection_ahead_m: 1.0,
            escape_radius_m: 3.0,
            sa: SaConfig::default(),
        }
    }
}

/// Why a mission or a replan gives no path. Displayed with its sources (`{:#}` of
/// `anyhow`), this is the service's one error line and the heartbeat's `last_error`.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error("bad [sa] config: {0}")]
    Config(String),
    #[error("mission {mission_id}: neither a map nor waypoints")]
    NothingToFly { mission_id: u64 },
    /// The map file could not be read or parsed.
    #[error("mission {mission_id}: map {path}")]
    Map { mission_id: u64, path: String, source: MapError },
    /// [`PlannerService::on_mission`] was given a mission with a map but no grid.
    #[error("mission {mission_id}: map {path} was not loaded")]
    MapNotLoaded { mission_id: u64, path: String },
    #[error("mission {mission_id}: no start and no pose yet")]
    NoStart { mission_id: u64 },
    #[error("mission {mission_id}: a map but no goal or waypoints")]
    NoTarget { mission_id: u64 },
    /// A start, waypoint or goal outside the map or on a blocked cell.
    #[error("mission {mission_id}: map {path}")]
    Mission { mission_id: u64, path: String, source: Box<PlanError> },
    /// A leg (1-based) the planner found no path for.
    #[error("mission {mission_id}: leg {leg} ({:.1}, {:.1}) → ({:.1}, {:.1})", .from[0], .from[1], .to[0], .to[1])]
    Leg { mission_id: u64, leg: usize, from: [f64; 3], to: [f64; 3], source: Box<PlanError> },
    #[error(transparent)]
    Planner(#[from] PlanError),
    /// The replan start is blocked and no free cell is within `radius_m`.
    #[error("replan: no free cell within {radius_m} m of ({:.1}, {:.1})", .at[0], .at[1])]
    NoEscape { radius_m: f64, at: [f64; 2] },
}

/// Read the map of `m` (YAML + PGM), `None` for a mission without one. The service's only
/// file access: the main calls it and hands the grid to [`PlannerService::on_mission`].
pub fn load_mission_map(m: &MissionPlan, safety_distance_m: f64) -> Result<Option<OccupancyGrid>, ServiceError> {
    let Some(map_ref) = &m.map else { return Ok(None) };
    OccupancyGrid::load(&map_ref.yaml_path, safety_distance_m).map(Some).map_err(|source| ServiceError::Map {
        mission_id: m.mission_id,
        path: map_ref.yaml_path.clone(),
        source,
    })
}

/// What a mission gives.
#[derive(Debug, Clone, PartialEq)]
pub enum MissionOutput {
    /// Publish this path (and checkpoint it).
    Path(PlannerPath),
    /// The mission of a resumed service: its path `path_id` (already published) is flown on.
    FlyingOn { mission_id: u64, path_id: u64 },
}

/// A detection that added an occupied cell, and the replan round it.
#[derive(Debug)]
pub struct Replan {
    /// The cell entered into the map, world (north, east).
    pub cell: [f64; 2],
    /// The pose the replan starts from.
    pub from: [f64; 3],
    /// The path to publish, or why there is none.
    pub path: Result<PlannerPath, ServiceError>,
}

impl std::fmt::Display for Replan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "obstacle at ({:.1}, {:.1}): replanning from ({:.1}, {:.1})", self.cell[0], self.cell[1], self.from[0], self.from[1])
    }
}

/// The mission being flown: its planner and what is left to fly.
struct Active {
    mission_id: u64,
    planner: Planner,
    /// Targets still to reach after the start (waypoints, then the goal).
    targets: Vec<[f64; 3]>,
    z_fixed: Option<f64>,
}

/// The planner service's state between messages.
pub struct PlannerService {
    cfg: ServiceConfig,
    active: Option<Active>,
    pose: Option<([f64; 3], f64)>,
    path_id: u64,
    seq: u64,
    /// `(mission_id, path_id)` of the path a restarted service published again.
    resumed: Option<(u64, u64)>,
}

impl PlannerService {
    pub fn new(cfg: ServiceConfig) -> Result<Self, ServiceError> {
        cfg.sa.validate().map_err(ServiceError::Config)?;
        Ok(Self { cfg, active: None, pose: None, path_id: 0, seq: 0, resumed: None })
    }

    pub fn config(&self) -> &ServiceConfig {
        &self.cfg
    }

    /// The mission being planned for, if any (not a pass-through one).
    pub fn mission_id(&self) -> Option<u64> {
        self.active.as_ref().map(|a| a.mission_id)
    }

    /// Targets of the active mission still ahead (waypoints, then the goal).
    pub fn targets(&self) -> &[[f64; 3]] {
        self.active.as_ref().map_or(&[], |a| &a.targets)
    }

    /// The map the active mission is planned on, detections included.
    pub fn map(&self) -> Option<&OccupancyGrid> {
        self.active.as_ref().map(|a| a.planner.map())
    }

    /// A restarted service: `checkpoint` is the last path it published (publish it again).
    /// Path ids and sequence numbers go on from it, and the first mission planned, when it is
    /// the checkpoint's, gives [`MissionOutput::FlyingOn`] instead of a new path.
    pub fn resume(&mut self, checkpoint: &PlannerPath) {
        (self.path_id, self.seq) = (checkpoint.path_id, checkpoint.stamp.seq);
        self.resumed = Some((checkpoint.mission_id, checkpoint.path_id));
    }

    /// A new pose from `source` (ignored unless it is the configured one); intermediate
    /// targets within 1 m are reached and dropped, so a replan does not fly back to them.
    pub fn on_pose(&mut self, source: PoseSource, p: [f64; 3], yaw: f64) {
        if source != self.cfg.pose_source {
            return;
        }
        self.pose = Some((p, yaw));
        if let Some(a) = self.active.as_mut() {
            while a.targets.len() > 1 && (a.targets[0][0] - p[0]).hypot(a.targets[0][1] - p[1]) < 1.0 {
                a.targets.remove(0);
            }
        }
    }

    /// A `mission/plan`, with `map` its grid from [`load_mission_map`]. On an error the
    /// previous mission stays the active one.
    pub fn on_mission(&mut self, m: &MissionPlan, map: Option<OccupancyGrid>, now_ns: u64) -> Result<MissionOutput, ServiceError> {
        let path = self.plan_mission(m, map, now_ns)?;
        Ok(match self.resumed.take() {
            Some((mission_id, path_id)) if mission_id == m.mission_id => MissionOutput::FlyingOn { mission_id, path_id },
            _ => MissionOutput::Path(path),
        })
    }

    /// A detection: mark the cell ahead; replan when the map changed. `None` without a pose,
    /// without a mission planned on a map, or when the cell was already occupied.
    pub fn on_detection(&mut self, now_ns: u64) -> Option<Replan> {
        let (Some((p, yaw)), Some(a)) = (self.pose, self.active.as_mut()) else {
            return None;
        };
        let d = self.cfg.detection_ahead_m;
        let cell = [p[0] + d * yaw.cos(), p[1] + d * yaw.sin()];
        if a.planner.add_occupied_points(&[cell]) == 0 {
            return None;
        }
        let radius_m = self.cfg.escape_radius_m;
        let path = match escape_point(a.planner.map(), [p[0], p[1]], radius_m) {
            None => Err(ServiceError::NoEscape { radius_m, at: [p[0], p[1]] }),
            Some(start) => {
                let prefix = (start != [p[0], p[1]]).then_some(p);
                let (kind, mission_id) = (self.cfg.planner, a.mission_id);
                plan_targets(a, kind, [start[0], start[1], p[2]], prefix).map(|wps| self.path(mission_id, wps, kind.name(), now_ns))
            }
        };
        Some(Replan { cell, from: p, path })
    }

    fn plan_mission(&mut self, m: &MissionPlan, map: Option<OccupancyGrid>, now_ns: u64) -> Result<PlannerPath, ServiceError> {
        let mission_id = m.mission_id;
        let Some(map_ref) = &m.map else {
            if m.waypoints.is_empty() {
                return Err(ServiceError::NothingToFly { mission_id });
            }
            self.active = None;
            let wps = pass_through(m);
            return Ok(self.path(mission_id, wps, "waypoints", now_ns));
        };
        let map = map.ok_or_else(|| ServiceError::MapNotLoaded { mission_id, path: map_ref.yaml_path.clone() })?;
        let start = match (&m.start, self.pose) {
            (Some(s), _) => [s.x, s.y, s.z],
            (None, Some((p, _))) => p,
            (None, None) => return Err(ServiceError::NoStart { mission_id }),
        };
        let mut targets: Vec<[f64; 3]> = m.waypoints.iter().map(|w| [w.x, w.y, w.z]).collect();
        if let Some(g) = &m.goal {
            targets.push([g.x, g.y, g.z]);
        }
        if targets.is_empty() {
            return Err(ServiceError::NoTarget { mission_id });
        }
        let (ne, last) = (|p: &[f64; 3]| [p[0], p[1]], targets.len() - 1);
        let via: Vec<[f64; 2]> = targets[..last].iter().map(ne).collect();
        crate::validate_mission(&map, Some(ne(&start)), &via, Some(ne(&targets[last])))
            .map_err(|e| ServiceError::Mission { mission_id, path: map_ref.yaml_path.clone(), source: Box::new(e) })?;
        let planner = Planner::new(map, PlannerConfig { sa: self.cfg.sa.clone() })?;
        let mut active = Active { mission_id, planner, targets, z_fixed: (m.altitude_m > 0.0).then_some(-m.altitude_m) };
        let kind = self.cfg.planner;
        // On an error the old mission is kept and flown on.
        let wps = plan_targets(&mut active, kind, start, None)?;
        self.active = Some(active);
        Ok(self.path(mission_id, wps, kind.name(), now_ns))
    }

    /// The next path message: a new path id and sequence number.
    fn path(&mut self, mission_id: u64, waypoints: Vec<schemas::Waypoint>, planner: &str, now_ns: u64) -> PlannerPath {
        self.path_id += 1;
        self.seq += 1;
        PlannerPath {
            stamp: Stamp { seq: self.seq, stamp_ns: now_ns },
            path_id: self.path_id,
            mission_id,
            length_m: length(&waypoints),
            waypoints,
            planner: planner.into(),
        }
    }
}

/// Plan `from` through the targets of `a`, one leg each, after `prefix` (the current
/// position, when the plan starts off it).
fn plan_targets(a: &mut Active, kind: PlannerKind, from: [f64; 3], prefix: Option<[f64; 3]>) -> Result<Vec<schemas::Waypoint>, ServiceError> {
    let mut out: Vec<schemas::Waypoint> = Vec::new();
    if let Some(p) = prefix {
        out.push(schemas::Waypoint { x: p[0], y: p[1], z: a.z_fixed.unwrap_or(p[2]), yaw: 0.0 });
    }
    let mut cur = from;
    for (k, t) in a.targets.iter().enumerate() {
        let (s, g) = match a.z_fixed {
            Some(z) => ([cur[0], cur[1], z], [t[0], t[1], z]),
            None => (cur, *t),
        };
        let leg = a.planner.plan(s, g, kind).map_err(|e| ServiceError::Leg { mission_id: a.mission_id, leg: k + 1, from: s, to: g, source: Box::new(e) })?;
        let skip = usize::from(!out.is_empty());
        out.extend(leg.waypoints.iter().skip(skip).map(|w| schemas::Waypoint { x: w.x, y: w.y, z: w.z, yaw: w.psi }));
        cur = *t;
    }
    // The prefix (current position) faces the first leg.
    if prefix.is_some() && out.len() > 1 {
        out[0].yaw = heading(&out[0], &out[1]);
    }
    Ok(out)
}

/// The waypoints of a mission without a map: altitude applied, zero yaws filled in with the
/// heading of the leg that reaches them (the first with the first leg's).
fn pass_through(m: &MissionPlan) -> Vec<schemas::Waypoint> {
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
    wps
}

fn heading(a: &schemas::Waypoint, b: &schemas::Waypoint) -> f64 {
    (b.y - a.y).atan2(b.x - a.x)
}

/// Horizontal polyline length (Eq. 5.3).
fn length(wps: &[schemas::Waypoint]) -> f64 {
    wps.windows(2).map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y)).sum()
}

/// The nearest free cell centre to `p` within `radius` (metres), or `p` itself when free.
pub fn escape_point(map: &OccupancyGrid, p: [f64; 2], radius: f64) -> Option<[f64; 2]> {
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

#[cfg(test)]
mod tests;
