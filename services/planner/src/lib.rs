//! vnav planner: paths on occupancy grids (Sec. 5.1.1).
//!
//! - [`map`]: the ROS map_server grid (YAML + PGM) with free, occupied,
//!   unknown and safety-boundary cells (Fig. 5.1), 1 m safety distance by default.
//! - [`sa`]: simulated annealing, the seed's planner (Eq. 5.1-5.3).
//! - [`optimal`]: Theta*, the yardstick and a selectable planner.
//! - [`Planner`]: one planning step with state: map + request → [`Path`].
//! - [`service`]: the `vnav-planner` service without the bus: missions, detections and
//!   poses in, `planner/path` out ([`service::PlannerService`]).
//!
//! Decisions where the seed is silent:
//! - Map axes: map x = north, map y = east (world NED); see [`map`].
//! - Unknown cells (between the ROS thresholds) are obstacles and get a
//!   safety boundary too; outside the map is never feasible; the map edge
//!   itself gets no boundary (a map drawn with walls shows them as occupied).
//! - A path is feasible when no segment touches (supercover, closed squares)
//!   an occupied, unknown or safety cell. Every point of the path is then at
//!   least the safety distance from every obstacle cell.
//! - Waypoints: the start, the turning points, the goal. The altitude z is
//!   interpolated along the path length from the start's z to the goal's z.
//!   ψ of waypoint k is the heading (NED yaw, atan2(east, north)) of the leg
//!   that reaches it, i.e. the leg flown next once k is the target, so the
//!   front camera looks along the path; the start gets the first leg's
//!   heading, so the drone turns on the spot before it leaves.
//! - Replanning: [`Planner::add_occupied_points`] / [`Planner::add_occupied_cells`]
//!   then [`Planner::replan`] from the current position to the last goal.

pub mod map;
pub mod optimal;
pub mod sa;
pub mod service;

mod grid;

use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

pub use map::{Cell, CellIndex, MapError, MapMetadata, OccupancyGrid, validate_mission};
pub use sa::{Acceptance, SaConfig, SaStats};

use grid::{Problem, polyline_length};

/// Which planner to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PlannerKind {
    /// Simulated annealing (Sec. 5.1.1).
    #[default]
    Sa,
    /// Theta* any-angle search.
    Optimal,
}

impl PlannerKind {
    /// The name in configs and in `planner/path`: `sa` or `optimal`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Sa => "sa",
            Self::Optimal => "optimal",
        }
    }
}

impl std::str::FromStr for PlannerKind {
    type Err = PlanError;
    fn from_str(s: &str) -> Result<Self, PlanError> {
        match s {
            "sa" => Ok(Self::Sa),
            "optimal" | "theta" | "theta*" => Ok(Self::Optimal),
            other => Err(PlanError::Config(format!("unknown planner '{other}' (sa | optimal)"))),
        }
    }
}

/// One waypoint in world NED metres; `psi` in radians (see crate docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Waypoint {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub psi: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Path {
    pub waypoints: Vec<Waypoint>,
    /// Horizontal length (Eq. 5.3), metres.
    pub length_m: f64,
    pub kind: PlannerKind,
    pub planning_time: Duration,
    /// SA counters (`None` for Theta*).
    pub sa_stats: Option<SaStats>,
}

#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("{which} point ({x}, {y}) is not a number")]
    NotANumber { which: &'static str, x: f64, y: f64 },
    /// `extent`: the map's north min, max and east min, max (m).
    #[error("{which} point ({x:.2}, {y:.2}) is outside the map (north {:.2}..{:.2}, east {:.2}..{:.2})", .extent[0], .extent[1], .extent[2], .extent[3])]
    OutsideMap { which: &'static str, x: f64, y: f64, extent: [f64; 4] },
    #[error("{which} point ({x:.2}, {y:.2}) {}", blocked_words(*.cell, *.safety_m))]
    Blocked { which: &'static str, x: f64, y: f64, cell: Cell, safety_m: f64 },
    #[error("goal ({x:.2}, {y:.2}) cannot be reached from the start")]
    Unreachable { x: f64, y: f64 },
    #[error("no previous request to replan")]
    NothingToReplan,
    #[error("bad planner configuration: {0}")]
    Config(String),
}

/// Why a point of a mission cannot be flown to, in words an operator reads.
fn blocked_words(cell: Cell, safety_m: f64) -> String {
    match cell {
        Cell::Safety => format!("is within the {safety_m} m safety distance of an obstacle"),
        Cell::Unknown => "is in an unknown part of the map".into(),
        other => format!("is in an obstacle ({other:?} cell)"),
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default)]
pub struct PlannerConfig {
    pub sa: SaConfig,
}

/// Plan on `map` from `start` to `goal` (NED `[x, y, z]`, metres).
pub fn plan(
    map: &OccupancyGrid,
    start: [f64; 3],
    goal: [f64; 3],
    kind: PlannerKind,
    config: &PlannerConfig,
) -> Result<Path, PlanError> {
    config.sa.validate().map_err(PlanError::Config)?;
    let t0 = Instant::now();
    map::validate_mission(map, Some([start[0], start[1]]), &[], Some([goal[0], goal[1]]))?;
    let problem = Problem::new(map, map.world_to_grid([start[0], start[1]]), map.world_to_grid([goal[0], goal[1]]));
    let unreachable = || PlanError::Unreachable { x: goal[0], y: goal[1] };
    let (poly, sa_stats) = match kind {
        PlannerKind::Sa => {
            let (p, s) = sa::anneal(&problem, &config.sa).ok_or_else(unreachable)?;
            (p, Some(s))
        }
        PlannerKind::Optimal => (optimal::theta_star(&problem).ok_or_else(unreachable)?, None),
    };
    let world: Vec<[f64; 2]> = poly.iter().map(|g| map.grid_to_world(*g)).collect();
    let length_m = polyline_length(&world);
    Ok(Path {
        waypoints: to_waypoints(&world, start[2], goal[2]),
        length_m,
        kind,
        planning_time: t0.elapsed(),
        sa_stats,
    })
}

/// Attach z (interpolated along the length) and ψ (heading of the leg that
/// reaches each waypoint; the start takes the first leg's) to a polyline.
pub fn to_waypoints(world: &[[f64; 2]], z_start: f64, z_goal: f64) -> Vec<Waypoint> {
    let total = polyline_length(world);
    let heading = |a: [f64; 2], b: [f64; 2]| (b[1] - a[1]).atan2(b[0] - a[0]);
    let mut s = 0.0;
    let mut out = Vec::with_capacity(world.len());
    for (k, p) in world.iter().enumerate() {
        if k > 0 {
            s += grid::dist(world[k - 1], *p);
        }
        let psi = match (k, world.len()) {
            (_, 0 | 1) => 0.0,
            (0, _) => heading(world[0], world[1]),
            _ => heading(world[k - 1], *p),
        };
        let frac = if total > 0.0 { s / total } else { 1.0 };
        out.push(Waypoint { x: p[0], y: p[1], z: z_start + (z_goal - z_start) * frac, psi });
    }
    out
}

/// The planner as a step with state: the map it plans on and the last request.
#[derive(Debug, Clone)]
pub struct Planner {
    map: OccupancyGrid,
    config: PlannerConfig,
    last: Option<([f64; 3], [f64; 3], PlannerKind)>,
}

impl Planner {
    pub fn new(map: OccupancyGrid, config: PlannerConfig) -> Result<Self, PlanError> {
        config.sa.validate().map_err(PlanError::Config)?;
        Ok(Self { map, config, last: None })
    }

    pub fn map(&self) -> &OccupancyGrid {
        &self.map
    }

    /// Replace the map (a mission update); the last request is kept.
    pub fn set_map(&mut self, map: OccupancyGrid) {
        self.map = map;
    }

    pub fn plan(&mut self, start: [f64; 3], goal: [f64; 3], kind: PlannerKind) -> Result<Path, PlanError> {
        self.last = Some((start, goal, kind));
        plan(&self.map, start, goal, kind, &self.config)
    }

    /// Mark grid cells occupied; returns how many changed.
    pub fn add_occupied_cells(&mut self, cells: &[CellIndex]) -> usize {
        self.map.add_occupied_cells(cells)
    }

    /// Mark the cells of world points `(north, east)` occupied (detected obstacles).
    pub fn add_occupied_points(&mut self, points: &[[f64; 2]]) -> usize {
        self.map.add_occupied_points(points)
    }

    /// Plan again from `from` (the current position) to the last goal with
    /// the last planner kind.
    pub fn replan(&mut self, from: [f64; 3]) -> Result<Path, PlanError> {
        let (_, goal, kind) = self.last.ok_or(PlanError::NothingToReplan)?;
        self.plan(from, goal, kind)
    }

    /// Length of the Theta* path from `start` to `goal` on the current map: the
    /// yardstick reported next to SA's length.
    pub fn optimal_length(&self, start: [f64; 3], goal: [f64; 3]) -> Result<f64, PlanError> {
        plan(&self.map, start, goal, PlannerKind::Optimal, &self.config).map(|p| p.length_m)
    }
}
