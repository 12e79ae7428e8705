//! Obstacle avoidance (Algorithms 7-8, Sec. 5.3).
//!
//! On a frontal obstacle with its collision-free zones τ = (τ_l, τ_r, τ_u, τ_d)
//! (pixels, Eq. 4.8-4.9):
//! 1. pick the lateral and the vertical side (Algorithm 7): none when both
//!    zones of a pair are 0; towards the next waypoint when they are equal
//!    (left when the waypoint is straight ahead, the seed's `else`); the
//!    wider one otherwise. Both pairs run in parallel, so the manoeuvre can
//!    be left/right, up/down or both;
//! 2. new waypoint off the path: the hull's edge on that side, in metres at
//!    the assumed obstacle range (pinhole: (u − c_x)/f_x · R), plus the
//!    safety margins Safety_lr = w/2 + 20 cm, Safety_ud = h/2 + 20 cm (Eq. 5.11);
//! 3. PID on that offset (Eq. 5.12-5.13, Algorithm 8) gives the lateral and
//!    vertical speeds, clamped; forward speed is held at `creep_speed`
//!    (default 0: brake) until the offset is reached within μ = 10 cm
//!    (Eq. 5.10): the seed kept a constant forward pitch, which at 2 m/s and
//!    a 0.9-1.2 m detection range leaves no time to side-step;
//! 4. Algorithm 7 loops over the frames: while the obstacle is still in view
//!    each new frame can push the offset waypoint further out (never back
//!    in, never to the other side), because the first estimate assumed a
//!    range (`assumed_range_m`) the obstacle may not be at;
//! 5. then two waypoints go into the follower: past the obstacle at the
//!    offset (`pass_distance` ahead), and back on the original leg
//!    (`rejoin_ahead` further along it), and tracking resumes.
//!
//! Beyond the seed, because an obstacle first seen 0.7-0.9 m ahead at
//! 1.8-2 m/s leaves 0.45-0.65 m before the hull touches it (the UAV's own
//! half-width is 0.26 m) and the inner attitude loop needs ~0.2 s to tilt:
//! - braking and side-stepping use their own, harder limits: tilt up to
//!   `max_tilt_rad` (0.6 rad, the simulated autopilot's limit, against
//!   0.35 rad for tracking), an attitude slew of `slew_attitude_rad_s`, a
//!   stiff velocity loop (`velocity`, saturating at full tilt for all but
//!   the last ~0.3 m/s) and stiff Eq. 5.12 gains κ (kp 10, clamp 2 m/s), so
//!   the UAV brakes and slides at once with all the tilt it has;
//! - "very close" (ratio(C) > 2 and ratio(mkp) > 1.5, Sec. 5.3) hovers as
//!   the seed says when no side-step is under way; during one it only keeps
//!   the forward speed at zero and the side-step goes on: hovering there
//!   would stop the sideways motion and leave the UAV in front of the
//!   obstacle while it is still drifting towards it.
//!
//! No free zone at all → hover. A descent that would go below
//! `min_altitude` is not taken (up instead when τ_u > 0).

use serde::{Deserialize, Serialize};

use crate::pid::{Pid, PidGains};
use crate::waypoint::{Waypoint, to_local};

/// Collision-free zones τ in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FreeZones {
    pub left: f64,
    pub right: f64,
    pub up: f64,
    pub down: f64,
}

/// Obstacle hull bounds in pixels (u to the right, v down).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HullBounds {
    pub left: f64,
    pub right: f64,
    pub top: f64,
    pub bottom: f64,
}

/// What the obstacle service says (`obstacle/state`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ObstacleState {
    pub detected: bool,
    pub very_close: bool,
    /// The front camera cannot see (too few features): fly slowly.
    pub cannot_see: bool,
    pub zones: FreeZones,
    /// When absent, derived from the zones and the image size.
    pub hull: Option<HullBounds>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Lateral {
    Left,
    Right,
    None,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Vertical {
    Up,
    Down,
    None,
}

/// Algorithm 7, process 1. `wp_right` = next waypoint's lateral offset in
/// the heading frame (y_w − y_d, right +).
pub fn choose_lateral(z: &FreeZones, wp_right: f64) -> Lateral {
    if z.left <= 0.0 && z.right <= 0.0 {
        Lateral::None
    } else if z.left == z.right {
        if wp_right > 0.0 { Lateral::Right } else { Lateral::Left }
    } else if z.right > z.left {
        Lateral::Right
    } else {
        Lateral::Left
    }
}

/// Algorithm 7, process 2. `wp_above` = next waypoint's altitude − UAV altitude.
pub fn choose_vertical(z: &FreeZones, wp_above: f64) -> Vertical {
    if z.up <= 0.0 && z.down <= 0.0 {
        Vertical::None
    } else if z.up == z.down {
        if wp_above > 0.0 { Vertical::Up } else { Vertical::Down }
    } else if z.up > z.down {
        Vertical::Up
    } else {
        Vertical::Down
    }
}

/// Front camera pinhole parameters (Appendix B), pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrontCamera {
    pub width: f64,
    pub height: f64,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AvoidanceConfig {
    /// UAV width w and height h (m), Eq. 5.11.
    pub uav_width_m: f64,
    pub uav_height_m: f64,
    /// The 20 cm of Eq. 5.11.
    pub margin_m: f64,
    pub camera: FrontCamera,
    /// Range at which hull pixels are turned into metres (Sec. 5.4: 0.9-1.2 m).
    pub assumed_range_m: f64,
    /// Eq. 5.12 gains κ and the lateral speed clamp (m/s).
    pub lateral: PidGains,
    /// Eq. 5.13 gains ι and the vertical speed clamp (m/s).
    pub vertical: PidGains,
    /// Forward speed while side-stepping (m/s).
    pub creep_speed: f64,
    /// μ of Eq. 5.10 (m): offset reached.
    pub reached_m: f64,
    /// Pass waypoint this far ahead of the side-step point (m).
    pub pass_distance_m: f64,
    /// Rejoin the leg this far beyond the pass point (m).
    pub rejoin_ahead_m: f64,
    pub min_altitude_m: f64,
    /// Give up a side-step that has not converged after this long (s).
    pub timeout_s: f64,
    /// Largest tilt while braking and side-stepping (rad); the tracking
    /// limit (`max_tilt`, `pid.max_tilt`) is for comfort, this one for
    /// stopping short of an obstacle seen 0.9-1.2 m ahead.
    pub max_tilt_rad: f64,
    /// Attitude slew limit while braking / side-stepping (rad/s): the
    /// general one (`slew.attitude_rad_s`) would spend 0.2 s reaching full
    /// tilt, 0.4 m at 2 m/s.
    pub slew_attitude_rad_s: f64,
    /// Velocity loop while braking / side-stepping: velocity error (m/s) →
    /// acceleration (m/s²); its `limit` is raised to g·tan(max_tilt_rad).
    pub velocity: PidGains,
}

impl Default for AvoidanceConfig {
    fn default() -> Self {
        Self {
            uav_width_m: 0.52,
            uav_height_m: 0.13,
            margin_m: 0.20,
            // 640×480, ~92° horizontal field of view.
            camera: FrontCamera { width: 640.0, height: 480.0, fx: 310.0, fy: 310.0, cx: 320.0, cy: 240.0 },
            assumed_range_m: 1.0,
            lateral: PidGains { kp: 10.0, ki: 0.2, kd: 0.1, limit: 2.0, i_limit: 0.5 },
            vertical: PidGains { kp: 1.8, ki: 0.2, kd: 0.05, limit: 1.0, i_limit: 0.5 },
            creep_speed: 0.0,
            reached_m: 0.10,
            pass_distance_m: 2.0,
            rejoin_ahead_m: 1.0,
            min_altitude_m: 0.5,
            timeout_s: 8.0,
            max_tilt_rad: 0.6,
            slew_attitude_rad_s: 30.0,
            velocity: PidGains { kp: 20.0, ki: 0.3, kd: 0.0, limit: 20.0, i_limit: 1.0 },
        }
    }
}

impl AvoidanceConfig {
    /// Eq. 5.11.
    pub fn safety_lr(&self) -> f64 {
        self.uav_width_m / 2.0 + self.margin_m
    }
    pub fn safety_ud(&self) -> f64 {
        self.uav_height_m / 2.0 + self.margin_m
    }

    fn hull(&self, o: &ObstacleState) -> HullBounds {
        o.hull.unwrap_or(HullBounds {
            left: o.zones.left,
            right: self.camera.width - o.zones.right,
            top: o.zones.up,
            bottom: self.camera.height - o.zones.down,
        })
    }

    /// Side-step (right +, up +) in metres for the chosen sides.
    pub fn offsets(&self, o: &ObstacleState, lat: Lateral, vert: Vertical) -> (f64, f64) {
        let h = self.hull(o);
        let (c, r) = (&self.camera, self.assumed_range_m);
        let y = match lat {
            Lateral::Right => ((h.right - c.cx) / c.fx * r).max(0.0) + self.safety_lr(),
            Lateral::Left => -(((c.cx - h.left) / c.fx * r).max(0.0) + self.safety_lr()),
            Lateral::None => 0.0,
        };
        let z = match vert {
            Vertical::Up => ((c.cy - h.top) / c.fy * r).max(0.0) + self.safety_ud(),
            Vertical::Down => -(((h.bottom - c.cy) / c.fy * r).max(0.0) + self.safety_ud()),
            Vertical::None => 0.0,
        };
        (y, z)
    }
}

/// A side-step in progress.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Manoeuvre {
    pub lateral: Lateral,
    pub vertical: Vertical,
    /// World NED point where the detour starts (the side-stepped position).
    pub target: [f64; 3],
    /// Heading of the frame the side-step is measured in.
    pub frame_yaw: f64,
    pub elapsed: f64,
}

/// Set-points of one avoidance step, heading frame of the manoeuvre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AvoidCommand {
    pub forward_speed: f64,
    pub lateral_speed: f64,
    pub climb_rate: f64,
}

/// The outcome of a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AvoidStep {
    /// Side-stepping: velocity set-points.
    Manoeuvring(AvoidCommand),
    /// Offset reached: fly these waypoints (pass, rejoin), then the path.
    Done { pass: Waypoint, rejoin: Option<Waypoint> },
    /// Did not converge in time.
    TimedOut,
}

#[derive(Debug, Clone)]
pub struct Avoidance {
    pub cfg: AvoidanceConfig,
    active: Option<Manoeuvre>,
    lat: Pid,
    vert: Pid,
}

impl Avoidance {
    pub fn new(cfg: AvoidanceConfig) -> Self {
        Self { cfg, active: None, lat: Pid::new(cfg.lateral), vert: Pid::new(cfg.vertical) }
    }

    pub fn active(&self) -> Option<&Manoeuvre> {
        self.active.as_ref()
    }

    pub fn cancel(&mut self) {
        self.active = None;
        self.lat.reset();
        self.vert.reset();
    }

    /// Start a side-step for obstacle `o` seen from `position`/`yaw`, with
    /// `next_wp` the waypoint being flown to. Returns the chosen sides, or
    /// `None` when there is no way round (hover).
    pub fn start(&mut self, o: &ObstacleState, position: [f64; 3], yaw: f64, next_wp: &Waypoint) -> Option<Manoeuvre> {
        let (_, wp_right) = to_local(next_wp.x - position[0], next_wp.y - position[1], -yaw);
        let altitude = -position[2];
        let lat = choose_lateral(&o.zones, wp_right);
        let mut vert = choose_vertical(&o.zones, -next_wp.z - altitude);
        let (_, mut dz) = self.cfg.offsets(o, lat, vert);
        if vert == Vertical::Down && altitude + dz < self.cfg.min_altitude_m {
            vert = if o.zones.up > 0.0 { Vertical::Up } else { Vertical::None };
        }
        if lat == Lateral::None && vert == Vertical::None {
            return None;
        }
        let (dy, dz2) = self.cfg.offsets(o, lat, vert);
        dz = dz2;
        let (s, c) = yaw.sin_cos();
        // Right in NED for heading ψ is (−sin ψ, cos ψ).
        let target = [position[0] - s * dy, position[1] + c * dy, position[2] - dz];
        self.lat.reset();
        self.vert.reset();
        let m = Manoeuvre { lateral: lat, vertical: vert, target, frame_yaw: yaw, elapsed: 0.0 };
        self.active = Some(m);
        Some(m)
    }

    /// Algorithm 7 runs every frame while the obstacle is in view: a new
    /// observation during the side-step moves the offset waypoint further
    /// out when it shows more of the obstacle (never back in, never to the
    /// other side, so the manoeuvre cannot dither). The single estimate at
    /// the first detection uses the assumed range; later ones correct it.
    pub fn refine(&mut self, o: &ObstacleState, position: [f64; 3]) {
        let Some(m) = self.active else { return };
        let (dy, dz) = self.cfg.offsets(o, m.lateral, m.vertical);
        let (s, c) = m.frame_yaw.sin_cos();
        let (_, cur_lat) = to_local(position[0] - m.target[0], position[1] - m.target[1], -m.frame_yaw);
        // Lateral: current position + new offset, compared with the target (both in the frame).
        let more_lat = match m.lateral {
            Lateral::Right => (cur_lat + dy).max(0.0),
            Lateral::Left => (cur_lat + dy).min(0.0),
            Lateral::None => 0.0,
        };
        let up_now = position[2] - m.target[2];
        let more_up = match m.vertical {
            Vertical::Up => (dz - up_now).max(0.0),
            Vertical::Down => (dz - up_now).min(0.0),
            Vertical::None => 0.0,
        };
        if let Some(a) = self.active.as_mut() {
            a.target = [a.target[0] - s * more_lat, a.target[1] + c * more_lat, a.target[2] - more_up];
        }
    }

    /// Algorithm 8 for one step. `leg` is the original (from, to) leg for the
    /// rejoin waypoint. `None` when no manoeuvre is active.
    pub fn step(&mut self, position: [f64; 3], dt: f64, leg: Option<(Waypoint, Waypoint)>) -> Option<AvoidStep> {
        let m = self.active.as_mut()?;
        m.elapsed += dt;
        let (_, err_lat) = to_local(m.target[0] - position[0], m.target[1] - position[1], -m.frame_yaw);
        let err_up = position[2] - m.target[2];
        if err_lat.abs() <= self.cfg.reached_m && err_up.abs() <= self.cfg.reached_m {
            let (s, c) = m.frame_yaw.sin_cos();
            let d = self.cfg.pass_distance_m;
            let pass = Waypoint { x: m.target[0] + c * d, y: m.target[1] + s * d, z: m.target[2], psi: m.frame_yaw };
            let rejoin = leg.and_then(|(a, b)| {
                let (lx, ly) = (b.x - a.x, b.y - a.y);
                let len = lx.hypot(ly);
                if len < 1e-6 {
                    return None;
                }
                let (ux, uy) = (lx / len, ly / len);
                let s_along = (pass.x - a.x) * ux + (pass.y - a.y) * uy + self.cfg.rejoin_ahead_m;
                (s_along < len).then(|| Waypoint {
                    x: a.x + ux * s_along,
                    y: a.y + uy * s_along,
                    z: a.z + (b.z - a.z) * (s_along / len).clamp(0.0, 1.0),
                    psi: uy.atan2(ux),
                })
            });
            self.cancel();
            return Some(AvoidStep::Done { pass, rejoin });
        }
        if m.elapsed > self.cfg.timeout_s {
            self.cancel();
            return Some(AvoidStep::TimedOut);
        }
        // Eq. 5.12 / 5.13 with Algorithm 8's clamping (inside Pid).
        let lateral_speed = if m.lateral == Lateral::None { 0.0 } else { self.lat.update(err_lat, dt) };
        let climb_rate = if m.vertical == Vertical::None { 0.0 } else { self.vert.update(err_up, dt) };
        // Lateral-only manoeuvres still hold the (unchanged) altitude, and vice versa.
        let climb_rate = if m.vertical == Vertical::None { (err_up * self.cfg.vertical.kp).clamp(-0.5, 0.5) } else { climb_rate };
        let lateral_speed =
            if m.lateral == Lateral::None { (err_lat * self.cfg.lateral.kp).clamp(-0.5, 0.5) } else { lateral_speed };
        Some(AvoidStep::Manoeuvring(AvoidCommand { forward_speed: self.cfg.creep_speed, lateral_speed, climb_rate }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn zones(l: f64, r: f64, u: f64, d: f64) -> FreeZones {
        FreeZones { left: l, right: r, up: u, down: d }
    }

    #[test]
    fn algorithm_7_side_choice() {
        // Wider zone wins.
        assert_eq!(choose_lateral(&zones(100.0, 200.0, 0.0, 0.0), -3.0), Lateral::Right);
        assert_eq!(choose_lateral(&zones(200.0, 100.0, 0.0, 0.0), 3.0), Lateral::Left);
        // Equal zones: towards the next waypoint; straight ahead → the seed's else (left).
        assert_eq!(choose_lateral(&zones(150.0, 150.0, 0.0, 0.0), 1.0), Lateral::Right);
        assert_eq!(choose_lateral(&zones(150.0, 150.0, 0.0, 0.0), -1.0), Lateral::Left);
        assert_eq!(choose_lateral(&zones(150.0, 150.0, 0.0, 0.0), 0.0), Lateral::Left);
        // No zone on either side.
        assert_eq!(choose_lateral(&zones(0.0, 0.0, 50.0, 0.0), 1.0), Lateral::None);
        // Only one side free.
        assert_eq!(choose_lateral(&zones(0.0, 10.0, 0.0, 0.0), -1.0), Lateral::Right);
        // Vertical: same rules.
        assert_eq!(choose_vertical(&zones(0.0, 0.0, 80.0, 40.0), -1.0), Vertical::Up);
        assert_eq!(choose_vertical(&zones(0.0, 0.0, 40.0, 80.0), 1.0), Vertical::Down);
        assert_eq!(choose_vertical(&zones(0.0, 0.0, 60.0, 60.0), 0.5), Vertical::Up);
        assert_eq!(choose_vertical(&zones(0.0, 0.0, 60.0, 60.0), -0.5), Vertical::Down);
        assert_eq!(choose_vertical(&zones(0.0, 0.0, 60.0, 60.0), 0.0), Vertical::Down);
        assert_eq!(choose_vertical(&zones(9.0, 9.0, 0.0, 0.0), 0.0), Vertical::None);
    }

    #[test]
    fn eq_5_11_offsets_from_the_hull() {
        let cfg = AvoidanceConfig::default();
        assert!((cfg.safety_lr() - (0.26 + 0.2)).abs() < 1e-12);
        assert!((cfg.safety_ud() - (0.065 + 0.2)).abs() < 1e-12);
        // Hull from u = 200 to 400 px at 1 m: right edge 80 px → 80/310 m.
        let o = ObstacleState {
            detected: true,
            zones: zones(200.0, 240.0, 0.0, 0.0),
            hull: None,
            ..Default::default()
        };
        let (dy, dz) = cfg.offsets(&o, Lateral::Right, Vertical::None);
        assert!((dy - (80.0 / 310.0 + 0.46)).abs() < 1e-12 && dz == 0.0);
        let (dy, _) = cfg.offsets(&o, Lateral::Left, Vertical::None);
        assert!((dy + (120.0 / 310.0 + 0.46)).abs() < 1e-12);
    }

    #[test]
    fn side_step_goes_right_then_hands_over_waypoints() {
        let mut a = Avoidance::new(AvoidanceConfig::default());
        let o = ObstacleState { detected: true, zones: zones(100.0, 220.0, 0.0, 0.0), ..Default::default() };
        let wp = Waypoint { x: 10.0, y: 0.0, z: -1.5, psi: 0.0 };
        let m = a.start(&o, [0.0, 0.0, -1.5], 0.0, &wp).unwrap();
        assert_eq!((m.lateral, m.vertical), (Lateral::Right, Vertical::None));
        assert!(m.target[1] > 0.46 && m.target[0] == 0.0); // east = right when facing north
        let Some(AvoidStep::Manoeuvring(c)) = a.step([0.0, 0.0, -1.5], 0.02, None) else { panic!() };
        assert!(c.lateral_speed > 0.0 && c.forward_speed == 0.0 && c.climb_rate.abs() < 1e-12);
        let leg = (Waypoint { x: 0.0, y: 0.0, z: -1.5, psi: 0.0 }, wp);
        let Some(AvoidStep::Done { pass, rejoin }) = a.step([0.0, m.target[1] - 0.05, -1.5], 0.02, Some(leg)) else {
            panic!()
        };
        assert!((pass.x - 2.0).abs() < 1e-12 && (pass.y - m.target[1]).abs() < 1e-12);
        let r = rejoin.unwrap();
        assert!((r.x - 3.0).abs() < 1e-12 && r.y.abs() < 1e-12);
        assert!(a.active().is_none());
    }

    #[test]
    fn later_frames_widen_the_offset_but_never_narrow_or_flip_it() {
        let mut a = Avoidance::new(AvoidanceConfig::default());
        let wp = Waypoint { x: 10.0, y: 0.0, z: -1.5, psi: 0.0 };
        let seen = |left: f64, right: f64| ObstacleState { detected: true, zones: zones(left, right, 0.0, 0.0), ..Default::default() };
        // Hull right edge at 640 − 240 = 400 px: 80/310 m + 0.46 m to the right.
        let m = a.start(&seen(200.0, 240.0), [0.0, 0.0, -1.5], 0.0, &wp).unwrap();
        let y0 = m.target[1];
        // 0.1 m further right, the hull's right edge now at 440 px: target = 0.1 + 120/310 + 0.46.
        a.refine(&seen(100.0, 200.0), [0.0, 0.1, -1.5]);
        let y1 = a.active().unwrap().target[1];
        assert!((y1 - (0.1 + 120.0 / 310.0 + 0.46)).abs() < 1e-9 && y1 > y0, "{y0} → {y1}");
        // A smaller hull moves nothing.
        a.refine(&seen(300.0, 330.0), [0.0, 0.2, -1.5]);
        assert_eq!(a.active().unwrap().target[1], y1);
        // One where the left zone is now the wider does not flip the side:
        // the right edge (630 px) still sets the target.
        a.refine(&seen(400.0, 10.0), [0.0, 0.2, -1.5]);
        let m = a.active().unwrap();
        assert_eq!(m.lateral, Lateral::Right);
        assert!((m.target[1] - (0.2 + 310.0 / 310.0 + 0.46)).abs() < 1e-9, "{:?}", m.target);
    }

    #[test]
    fn no_descent_below_min_altitude_and_no_way_round() {
        let mut a = Avoidance::new(AvoidanceConfig::default());
        let wp = Waypoint { x: 10.0, y: 0.0, z: -0.6, psi: 0.0 };
        let o = ObstacleState { detected: true, zones: zones(0.0, 0.0, 50.0, 200.0), ..Default::default() };
        let m = a.start(&o, [0.0, 0.0, -0.6], 0.0, &wp).unwrap();
        assert_eq!(m.vertical, Vertical::Up);
        let none = ObstacleState { detected: true, zones: zones(0.0, 0.0, 0.0, 0.0), ..Default::default() };
        assert!(a.start(&none, [0.0, 0.0, -2.0], 0.0, &wp).is_none());
    }
}
