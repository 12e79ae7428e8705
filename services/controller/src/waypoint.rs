//! Waypoint follower (Algorithms 5-6, Sec. 5.1.3): local frame (Eq. 5.6),
//! reached test (Eq. 5.7), navigation directions (Table 5.8), early
//! switching, skipping a missed waypoint (Fig. 5.19b), landing after the last.

use serde::{Deserialize, Serialize};
use vnav_common::angle::wrap_pi;

/// A reference waypoint in world NED metres, ψ in rad.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Waypoint {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub psi: f64,
}

/// The 13 navigation directions of Table 5.8.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Direction {
    /// Forward: pitch −.
    F,
    /// Backward: pitch +.
    B,
    /// Slide-left: roll −.
    SL,
    /// Slide-right: roll +.
    SR,
    /// Turn-left: yaw −.
    TL,
    /// Turn-right: yaw +.
    TR,
    FL,
    FR,
    BL,
    BR,
    /// Hover: pitch = roll = 0.
    H,
    /// Upward: throttle +.
    U,
    /// Downward: throttle −.
    D,
}

/// Algorithm 6's three parallel processes: planar, vertical, turn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct NavDirections {
    /// One of F, B, SL, SR, FL, FR, BL, BR, or H when x and y are in tolerance.
    pub planar: Direction,
    /// U or D, `None` in tolerance.
    pub vertical: Option<Direction>,
    /// TR or TL, `None` in tolerance.
    pub turn: Option<Direction>,
}

/// Tolerances of Eq. 5.7.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Tolerance {
    /// Horizontal radius (m): 0.25.
    pub radius_m: f64,
    /// Altitude band (m); Eq. 5.7 has none, Eq. 5.10 has μ_z: 0.25.
    pub altitude_m: f64,
    /// Fraction of the waypoint's ψ: 0.10.
    pub yaw_fraction: f64,
    /// Floor of the yaw band (rad): 10 % of ψ = 0 would be no band at all.
    pub yaw_min_rad: f64,
    /// The last waypoint: descent starts only inside this radius (m), so
    /// the UAV lands on the point rather than anywhere in the 25 cm circle.
    pub landing_radius_m: f64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Self { radius_m: 0.25, altitude_m: 0.25, yaw_fraction: 0.10, yaw_min_rad: 0.05, landing_radius_m: 0.08 }
    }
}

impl Tolerance {
    pub fn yaw_band(&self, psi_ref: f64) -> f64 {
        (self.yaw_fraction * wrap_pi(psi_ref).abs()).max(self.yaw_min_rad)
    }
}

/// Eq. 5.6: rotate the displacement (dx, dy) by ψ.
/// x_l = dx cos ψ − dy sin ψ, y_l = dx sin ψ + dy cos ψ.
/// With ψ = −(UAV yaw) it turns an NED displacement into the heading
/// frame (x forward, y right) that Table 5.8's pitch/roll signs refer to.
pub fn to_local(dx: f64, dy: f64, psi: f64) -> (f64, f64) {
    let (s, c) = psi.sin_cos();
    (dx * c - dy * s, dx * s + dy * c)
}

/// Algorithm 6's "(ref ± toler) − curr": zero inside the band, else the
/// distance to the band's near edge.
pub fn deadband(err: f64, tol: f64) -> f64 {
    if err > tol {
        err - tol
    } else if err < -tol {
        err + tol
    } else {
        0.0
    }
}

/// Errors of one step in the heading frame: forward, right, altitude (up), yaw.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PoseError {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub psi: f64,
}

/// Algorithm 6 on deadbanded errors (already in the heading frame; z = altitude error, up +).
pub fn navigation_direction(err: &PoseError) -> NavDirections {
    use Direction::*;
    let (x, y) = (err.x, err.y);
    let planar = if x > 0.0 && y == 0.0 {
        F
    } else if x > 0.0 && y > 0.0 {
        FR
    } else if x > 0.0 && y < 0.0 {
        FL
    } else if x < 0.0 && y == 0.0 {
        B
    } else if x < 0.0 && y > 0.0 {
        BR
    } else if x < 0.0 && y < 0.0 {
        BL
    } else if y > 0.0 {
        SR
    } else if y < 0.0 {
        SL
    } else {
        H
    };
    let vertical = if err.z > 0.0 {
        Some(U)
    } else if err.z < 0.0 {
        Some(D)
    } else {
        None
    };
    let turn = if err.psi > 0.0 {
        Some(TR)
    } else if err.psi < 0.0 {
        Some(TL)
    } else {
        None
    };
    NavDirections { planar, vertical, turn }
}

/// The UAV state the follower needs (NED position, yaw).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowerPose {
    pub position: [f64; 3],
    pub yaw: f64,
}

/// Raw errors to `wp` in the heading frame (Eq. 5.5-5.6).
pub fn raw_error(wp: &Waypoint, pose: &FollowerPose) -> PoseError {
    let (x, y) = to_local(wp.x - pose.position[0], wp.y - pose.position[1], -pose.yaw);
    PoseError { x, y, z: pose.position[2] - wp.z, psi: wrap_pi(wp.psi - pose.yaw) }
}

/// Eq. 5.7: inside the 25 cm circle, the altitude band and ±10 % of ψ.
pub fn is_reference_achieved(wp: &Waypoint, pose: &FollowerPose, tol: &Tolerance) -> bool {
    let e = raw_error(wp, pose);
    e.x.hypot(e.y) <= tol.radius_m && e.z.abs() <= tol.altitude_m && e.psi.abs() <= tol.yaw_band(wp.psi)
}

/// What the follower wants this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FollowerState {
    /// Fly to waypoint `index`.
    Tracking { index: usize },
    /// Last waypoint reached and settled: hold it and descend.
    Landing,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowerOutput {
    pub state: FollowerState,
    /// The reference of this step (the last waypoint while landing).
    pub target: Waypoint,
    /// Raw errors to the target (heading frame), what the controllers act on.
    pub error: PoseError,
    /// Deadbanded errors of Algorithm 6 and the directions they give.
    pub banded: PoseError,
    pub directions: NavDirections,
}

/// Algorithm 5's loop as a step: keeps the current waypoint index.
#[derive(Debug, Clone)]
pub struct WaypointFollower {
    waypoints: Vec<Waypoint>,
    current: usize,
    tol: Tolerance,
    /// Speed (m/s) below which the last waypoint counts as settled for landing.
    settle_speed: f64,
    landing: bool,
}

impl WaypointFollower {
    pub fn new(waypoints: Vec<Waypoint>, tol: Tolerance, settle_speed: f64) -> Self {
        Self { waypoints, current: 0, tol, settle_speed, landing: false }
    }

    pub fn waypoints(&self) -> &[Waypoint] {
        &self.waypoints
    }
    pub fn current_index(&self) -> usize {
        self.current
    }
    pub fn is_landing(&self) -> bool {
        self.landing
    }

    /// Insert waypoints before the current one (avoidance detour); they
    /// become the next targets.
    pub fn insert_before_current(&mut self, wps: &[Waypoint]) {
        if self.landing || self.waypoints.is_empty() {
            return;
        }
        let at = self.current.min(self.waypoints.len());
        self.waypoints.splice(at..at, wps.iter().copied());
    }

    /// The leg being flown: (from, to) of the current target, if any.
    pub fn current_leg(&self) -> Option<(Waypoint, Waypoint)> {
        let to = *self.waypoints.get(self.current)?;
        let from = if self.current > 0 { self.waypoints[self.current - 1] } else { to };
        Some((from, to))
    }

    /// Missed waypoint (Fig. 5.19b): the UAV is beyond waypoint k along its
    /// leg (positive projection of wp_k → UAV on wp_{k−1} → wp_k), so it goes
    /// on to k+1 instead of flying back. Never for the last waypoint.
    fn passed(&self, k: usize, pose: &FollowerPose) -> bool {
        if k == 0 || k + 1 >= self.waypoints.len() {
            return false;
        }
        let (a, b) = (self.waypoints[k - 1], self.waypoints[k]);
        let (lx, ly) = (b.x - a.x, b.y - a.y);
        if lx.hypot(ly) < 1e-6 {
            return false;
        }
        (pose.position[0] - b.x) * lx + (pose.position[1] - b.y) * ly > 0.0
    }

    /// One step of Algorithm 5; `None` when there are no waypoints.
    pub fn update(&mut self, pose: &FollowerPose, horizontal_speed: f64) -> Option<FollowerOutput> {
        let n = self.waypoints.len();
        if n == 0 {
            return None;
        }
        // Early switching: advance as soon as the reference is achieved
        // (Eq. 5.7) or was passed; the last one needs to be settled too.
        while !self.landing {
            let wp = self.waypoints[self.current];
            let last = self.current + 1 == n;
            let achieved = is_reference_achieved(&wp, pose, &self.tol);
            if last {
                let e = raw_error(&wp, pose);
                if achieved && horizontal_speed <= self.settle_speed && e.x.hypot(e.y) <= self.tol.landing_radius_m {
                    self.landing = true;
                }
                break;
            }
            if achieved || self.passed(self.current, pose) {
                self.current += 1;
            } else {
                break;
            }
        }
        let target = self.waypoints[self.current.min(n - 1)];
        let error = raw_error(&target, pose);
        let banded = PoseError {
            x: deadband(error.x, self.tol.radius_m),
            y: deadband(error.y, self.tol.radius_m),
            z: deadband(error.z, self.tol.altitude_m),
            psi: deadband(error.psi, self.tol.yaw_band(target.psi)),
        };
        let state = if self.landing { FollowerState::Landing } else { FollowerState::Tracking { index: self.current } };
        Some(FollowerOutput { state, target, error, banded, directions: navigation_direction(&banded) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use Direction::*;

    #[test]
    fn algorithm_6_every_sign_combination() {
        let s = [-1.0, 0.0, 1.0];
        for &x in &s {
            for &y in &s {
                for &z in &s {
                    for &p in &s {
                        let d = navigation_direction(&PoseError { x, y, z, psi: p });
                        let planar = match (x as i32, y as i32) {
                            (1, 0) => F,
                            (1, 1) => FR,
                            (1, -1) => FL,
                            (-1, 0) => B,
                            (-1, 1) => BR,
                            (-1, -1) => BL,
                            (0, 1) => SR,
                            (0, -1) => SL,
                            _ => H,
                        };
                        assert_eq!(d.planar, planar, "{x} {y}");
                        assert_eq!(d.vertical, [Some(D), None, Some(U)][(z + 1.0) as usize]);
                        assert_eq!(d.turn, [Some(TL), None, Some(TR)][(p + 1.0) as usize]);
                    }
                }
            }
        }
    }

    #[test]
    fn seed_examples_fig_5_15() {
        // (a) waypoint straight ahead, same y, z and ψ → F only.
        let pose = FollowerPose { position: [0.0, 0.0, -1.0], yaw: 0.0 };
        let mut f = WaypointFollower::new(
            vec![Waypoint { x: 0.0, y: 0.0, z: -1.0, psi: 0.0 }, Waypoint { x: 3.0, y: 0.0, z: -1.0, psi: 0.0 }],
            Tolerance::default(),
            0.3,
        );
        let o = f.update(&pose, 0.0).unwrap();
        assert_eq!(o.state, FollowerState::Tracking { index: 1 }); // wp0 achieved → switched
        assert_eq!(o.directions, NavDirections { planar: F, vertical: None, turn: None });
        // (b) waypoint ahead, left (y −), higher, ψ smaller → FL + U + TL.
        let wp = Waypoint { x: 2.0, y: -2.0, z: -2.0, psi: -0.5 };
        let e = raw_error(&wp, &pose);
        let tol = Tolerance::default();
        let b = PoseError {
            x: deadband(e.x, tol.radius_m),
            y: deadband(e.y, tol.radius_m),
            z: deadband(e.z, tol.altitude_m),
            psi: deadband(e.psi, tol.yaw_band(wp.psi)),
        };
        assert_eq!(navigation_direction(&b), NavDirections { planar: FL, vertical: Some(U), turn: Some(TL) });
    }

    #[test]
    fn local_frame_eq_5_6_and_heading_frame() {
        // Eq. 5.6 with ψ = 90°: (1, 0) → (0, 1).
        let (x, y) = to_local(1.0, 0.0, std::f64::consts::FRAC_PI_2);
        assert!(x.abs() < 1e-12 && (y - 1.0).abs() < 1e-12);
        // UAV facing east (yaw 90°), waypoint 2 m east → 2 m ahead; 1 m north → 1 m to the left.
        let pose = FollowerPose { position: [0.0, 0.0, 0.0], yaw: std::f64::consts::FRAC_PI_2 };
        let e = raw_error(&Waypoint { x: 1.0, y: 2.0, z: 0.0, psi: std::f64::consts::FRAC_PI_2 }, &pose);
        assert!((e.x - 2.0).abs() < 1e-12 && (e.y + 1.0).abs() < 1e-12);
    }

    #[test]
    fn reached_within_25cm_and_10_percent_yaw() {
        let tol = Tolerance::default();
        let wp = Waypoint { x: 1.0, y: 1.0, z: -1.0, psi: 1.0 };
        let at = |x, y, yaw| FollowerPose { position: [x, y, -1.0], yaw };
        assert!(is_reference_achieved(&wp, &at(1.2, 1.1, 1.0), &tol)); // 22 cm
        assert!(!is_reference_achieved(&wp, &at(1.2, 1.2, 1.0), &tol)); // 28 cm
        assert!(is_reference_achieved(&wp, &at(1.0, 1.0, 1.09), &tol)); // 9 % off
        assert!(!is_reference_achieved(&wp, &at(1.0, 1.0, 1.11), &tol)); // 11 % off
        assert!(!is_reference_achieved(&wp, &FollowerPose { position: [1.0, 1.0, -1.4], yaw: 1.0 }, &tol));
    }

    #[test]
    fn missed_waypoint_is_skipped_not_flown_back_to() {
        let wps = vec![
            Waypoint { x: 0.0, y: 0.0, z: -1.0, psi: 0.0 },
            Waypoint { x: 5.0, y: 0.0, z: -1.0, psi: 0.0 },
            Waypoint { x: 5.0, y: 5.0, z: -1.0, psi: std::f64::consts::FRAC_PI_2 },
        ];
        let mut f = WaypointFollower::new(wps, Tolerance::default(), 0.3);
        // Far from the first waypoint: fly to it (the first one has no leg to be "beyond").
        let o = f.update(&FollowerPose { position: [2.0, 0.0, -1.0], yaw: 0.0 }, 1.0).unwrap();
        assert_eq!(o.state, FollowerState::Tracking { index: 0 });
        let o = f.update(&FollowerPose { position: [0.1, 0.0, -1.0], yaw: 0.0 }, 1.0).unwrap();
        assert_eq!(o.state, FollowerState::Tracking { index: 1 });
        // Pushed beyond wp1 (x = 5.6, 0.8 m to the side): look for wp2, no backward manoeuvre.
        let o = f.update(&FollowerPose { position: [5.6, -0.8, -1.0], yaw: 0.0 }, 1.0).unwrap();
        assert_eq!(o.state, FollowerState::Tracking { index: 2 });
        // The last waypoint is never skipped; it needs the UAV to settle, then landing.
        let o = f.update(&FollowerPose { position: [5.1, 5.1, -1.0], yaw: 1.6 }, 0.8).unwrap();
        assert_eq!(o.state, FollowerState::Tracking { index: 2 });
        // Slow but 14 cm off: not yet (landing radius 8 cm).
        let o = f.update(&FollowerPose { position: [5.1, 5.1, -1.0], yaw: 1.6 }, 0.1).unwrap();
        assert_eq!(o.state, FollowerState::Tracking { index: 2 });
        let o = f.update(&FollowerPose { position: [5.05, 5.05, -1.0], yaw: 1.6 }, 0.1).unwrap();
        assert_eq!(o.state, FollowerState::Landing);
    }

    #[test]
    fn deadband_is_alg_6_tolerance_edge() {
        assert_eq!(deadband(0.2, 0.25), 0.0);
        assert!((deadband(1.0, 0.25) - 0.75).abs() < 1e-12);
        assert!((deadband(-1.0, 0.25) + 0.75).abs() < 1e-12);
    }
}
