//! What `vnav fly` records of a flight and the summary it prints: pure bookkeeping over the
//! messages seen (no bus here), so it is tested on hand-made tracks.

use serde::Serialize;
use vnav_sim::render::world::{ObstacleSpec, ShapeSpec};
use vnav_schemas::ControlMode;

/// An obstacle's footprint for the clearance check and the plot (NED metres).
#[derive(Debug, Clone, PartialEq)]
pub enum Footprint {
    /// Centre, half extents along the obstacle's local north and east, yaw (rad).
    Rect { centre: [f64; 2], half: [f64; 2], yaw: f64, top: f64 },
    Circle { centre: [f64; 2], radius: f64, top: f64 },
}

/// Panels and walls are thin: they get this thickness (m).
const PANEL_THICKNESS: f64 = 0.05;

impl Footprint {
    pub fn of(o: &ObstacleSpec) -> Footprint {
        let centre = [o.position[0], o.position[1]];
        // Heights are above the base (NED: the base's z, normally the ground at 0).
        let base_alt = -o.position[2];
        let yaw = o.yaw_deg.to_radians();
        match &o.shape {
            ShapeSpec::Panel { width, height } | ShapeSpec::Wall { width, height } | ShapeSpec::TexturelessWall { width, height } => {
                Footprint::Rect { centre, half: [PANEL_THICKNESS / 2.0, width / 2.0], yaw, top: base_alt + height }
            }
            ShapeSpec::Box { length, width, height } => Footprint::Rect { centre, half: [length / 2.0, width / 2.0], yaw, top: base_alt + height },
            ShapeSpec::Pillar { radius, height } => Footprint::Circle { centre, radius: *radius, top: base_alt + height },
            // The crown is the wide part; flying under it is not planned for.
            ShapeSpec::Tree { height, crown_radius, .. } => Footprint::Circle { centre, radius: *crown_radius, top: base_alt + height },
        }
    }

    /// Horizontal distance from `p` (north, east) to the footprint (0 inside), or None when
    /// `altitude` is above the obstacle.
    pub fn clearance(&self, p: [f64; 2], altitude: f64) -> Option<f64> {
        match *self {
            Footprint::Rect { centre, half, yaw, top } => {
                if altitude > top {
                    return None;
                }
                let (dn, de) = (p[0] - centre[0], p[1] - centre[1]);
                let (s, c) = yaw.sin_cos();
                // Into the obstacle's local frame (rotated by yaw about down).
                let ln = c * dn + s * de;
                let le = -s * dn + c * de;
                let qn = (ln.abs() - half[0]).max(0.0);
                let qe = (le.abs() - half[1]).max(0.0);
                Some(qn.hypot(qe))
            }
            Footprint::Circle { centre, radius, top } => {
                (altitude <= top).then(|| ((p[0] - centre[0]).hypot(p[1] - centre[1]) - radius).max(0.0))
            }
        }
    }

    /// Outline for the plot: (north, east) points.
    pub fn outline(&self) -> Vec<[f64; 2]> {
        match *self {
            Footprint::Rect { centre, half, yaw, .. } => {
                let (s, c) = yaw.sin_cos();
                [[1.0, 1.0], [1.0, -1.0], [-1.0, -1.0], [-1.0, 1.0], [1.0, 1.0]]
                    .iter()
                    .map(|k| {
                        let (n, e) = (k[0] * half[0], k[1] * half[1]);
                        [centre[0] + c * n - s * e, centre[1] + s * n + c * e]
                    })
                    .collect()
            }
            Footprint::Circle { centre, radius, .. } => (0..=24)
                .map(|i| {
                    let a = i as f64 / 24.0 * std::f64::consts::TAU;
                    [centre[0] + radius * a.cos(), centre[1] + radius * a.sin()]
                })
                .collect(),
        }
    }
}

/// One sample of a track: time (ns, the data's stamp) and NED position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackPoint {
    pub t_ns: u64,
    pub p: [f64; 3],
}

/// Detections closer together than this are one encounter (s).
const ENCOUNTER_GAP_S: f64 = 1.5;
/// An obstacle the UAV passed this close to (m) was met.
pub const NEAR_M: f64 = 2.0;
/// Airborne above this altitude (m).
pub const AIRBORNE_M: f64 = 0.3;

#[derive(Debug, Default)]
pub struct FlightLog {
    pub truth: Vec<TrackPoint>,
    pub vo: Vec<TrackPoint>,
    /// Every planned path (north, east, down), in order.
    pub plans: Vec<Vec<[f64; 3]>>,
    /// Stamps of `obstacle/state` detections.
    detections: Vec<u64>,
    /// Every evaluated frontal frame (stamp, CSV row after `t_s`), for `obstacle.csv`.
    obstacle_frames: Vec<(u64, String)>,
    /// Controller entered Avoid at these stamps.
    avoid_starts: Vec<u64>,
    in_avoid: bool,
    /// Frames of VO degraded / lost.
    pub vo_degraded: u64,
    pub vo_lost: u64,
    /// Camera exposure → controller command (ms), real time only.
    pub latencies_ms: Vec<f64>,
    /// CLOCK_MONOTONIC when the mission was started and when the vehicle was down again.
    pub flying_since_ns: Option<u64>,
    pub flying_until_ns: Option<u64>,
    /// What happened when (stamp, event, detail): new paths, detections, controller mode
    /// or waypoint changes, written as `events.csv` beside the tracks so a failed flight
    /// can be read afterwards.
    events: Vec<(u64, &'static str, String)>,
    last_mode: Option<(ControlMode, u32)>,
}

impl FlightLog {
    pub fn truth(&mut self, t_ns: u64, p: [f64; 3]) {
        self.truth.push(TrackPoint { t_ns, p });
    }
    pub fn vo(&mut self, t_ns: u64, p: [f64; 3], degraded: bool, lost: bool) {
        self.vo_degraded += degraded as u64;
        self.vo_lost += lost as u64;
        if !lost {
            self.vo.push(TrackPoint { t_ns, p });
        }
    }
    /// The latencies exposure → setpoint on the wire of the flight, from the gateway's tap
    /// (`exposure_ns,wire_ns` rows, CLOCK_MONOTONIC): the rows sent while flying whose stamp
    /// is a camera instant (a `sim/truth` stamp, which every frame of that instant carries).
    /// A command the controller stepped on its clock (no fresh pose: hovering on the altitude
    /// sensor) carries the time of the step instead; it came from no frame, and its ~0.2 ms
    /// would only pull the figure down.
    pub fn latencies_from_tap(&mut self, path: &std::path::Path) -> anyhow::Result<()> {
        use anyhow::Context;
        let text = std::fs::read_to_string(path).with_context(|| format!("reading the gateway's latency log {}", path.display()))?;
        let (from, until) = (self.flying_since_ns.unwrap_or(0), self.flying_until_ns.unwrap_or(u64::MAX));
        let instants: std::collections::HashSet<u64> = self.truth.iter().map(|t| t.t_ns).collect();
        for (i, line) in text.lines().enumerate() {
            let mut f = line.split(',').map(str::parse::<u64>);
            let (Some(Ok(exposure)), Some(Ok(wire)), None) = (f.next(), f.next(), f.next()) else {
                anyhow::bail!("{}:{}: not `exposure_ns,wire_ns`: {line:?}", path.display(), i + 1);
            };
            if (from..=until).contains(&wire) && exposure <= wire && instants.contains(&exposure) {
                self.latencies_ms.push((wire - exposure) as f64 * 1e-6);
            }
        }
        Ok(())
    }
    /// A new path, at the data time of the latest truth sample: a path's own stamp is the
    /// planner's wall clock, which a lock-step simulation's data time does not follow.
    pub fn plan(&mut self, w: Vec<[f64; 3]>) {
        let t_ns = self.truth.last().map_or(0, |q| q.t_ns);
        let detail = w.iter().map(|p| format!("({:.2} {:.2})", p[0], p[1])).collect::<Vec<_>>().join(" ");
        self.events.push((t_ns, "path", detail));
        self.plans.push(w);
    }
    pub fn detection(&mut self, t_ns: u64, detail: String) {
        self.events.push((t_ns, "detection", detail));
        self.detections.push(t_ns);
    }
    /// One `obstacle/state` (detection or not) for `obstacle.csv`.
    pub fn obstacle_frame(&mut self, s: &vnav_schemas::ObstacleState) {
        let z = &s.free_zones;
        let row = format!(
            "{},{},{:.4},{:.4},{},{:.0},{:.0},{:.0},{:.0},{:.2}",
            s.detected as u8, s.cannot_see as u8, s.ratio_mkp, s.ratio_c, s.very_close as u8, z.left, z.right, z.up, z.down, s.processing_ms
        );
        self.obstacle_frames.push((s.stamp.stamp_ns, row));
    }

    /// Every evaluated frontal frame as CSV, the columns of `vnav eval obstacle` with the
    /// time on the tracks' time base: what the detector saw between its detections.
    pub fn obstacle_csv(&self) -> String {
        let t0 = self.truth.first().map_or(0, |q| q.t_ns);
        let mut s = String::from("t_s,detected,cannot_see,ratio_mkp,ratio_c,very_close,free_l_px,free_r_px,free_u_px,free_d_px,processing_ms\n");
        for (t, row) in &self.obstacle_frames {
            s.push_str(&format!("{:.3},{row}\n", (*t as f64 - t0 as f64) * 1e-9));
        }
        s
    }

    pub fn controller_mode(&mut self, t_ns: u64, mode: ControlMode, waypoint: u32) {
        if self.last_mode != Some((mode, waypoint)) {
            self.events.push((t_ns, "controller", format!("{mode:?} waypoint {waypoint}")));
            self.last_mode = Some((mode, waypoint));
        }
        let avoiding = mode == ControlMode::Avoid;
        if avoiding && !self.in_avoid {
            self.avoid_starts.push(t_ns);
        }
        self.in_avoid = avoiding;
    }

    /// Detections grouped into encounters.
    pub fn encounters(&self) -> usize {
        let mut n = 0;
        let mut last: Option<u64> = None;
        for &t in &self.detections {
            if last.is_none_or(|l| (t.saturating_sub(l)) as f64 * 1e-9 > ENCOUNTER_GAP_S) {
                n += 1;
            }
            last = Some(t);
        }
        n
    }

    /// The tracks as CSV: `source,t_s,north,east,down` (truth and VO; t from the first sample).
    pub fn to_csv(&self) -> String {
        let t0 = self.truth.first().map_or(0, |q| q.t_ns);
        let mut s = String::from("source,t_s,north,east,down\n");
        for (name, track) in [("truth", &self.truth), ("vo", &self.vo)] {
            for q in track.iter() {
                let t = (q.t_ns as f64 - t0 as f64) * 1e-9;
                s.push_str(&format!("{name},{t:.3},{:.4},{:.4},{:.4}\n", q.p[0], q.p[1], q.p[2]));
            }
        }
        s
    }

    /// The events as CSV: `t_s,event,detail` (t on the tracks' time base).
    pub fn events_csv(&self) -> String {
        let t0 = self.truth.first().map_or(0, |q| q.t_ns);
        let mut s = String::from("t_s,event,detail\n");
        for (t, e, d) in &self.events {
            s.push_str(&format!("{:.3},{e},{d}\n", (*t as f64 - t0 as f64) * 1e-9));
        }
        s
    }

    /// The airborne part of the truth track.
    fn airborne(&self) -> Vec<TrackPoint> {
        let first = self.truth.iter().position(|q| -q.p[2] > AIRBORNE_M);
        let last = self.truth.iter().rposition(|q| -q.p[2] > AIRBORNE_M);
        match (first, last) {
            (Some(a), Some(b)) => self.truth[a..=b].to_vec(),
            _ => Vec::new(),
        }
    }

    pub fn summary(&self, goal: [f64; 2], tolerance: f64, radius: f64, obstacles: &[Footprint], landed: bool) -> Summary {
        let air = self.airborne();
        let distance: f64 = air.windows(2).map(|w| dist3(w[0].p, w[1].p)).sum();
        let flight_s = match (air.first(), air.last()) {
            (Some(a), Some(b)) => (b.t_ns - a.t_ns) as f64 * 1e-9,
            _ => 0.0,
        };
        let end = self.truth.last().map(|q| q.p);
        let final_error = end.map(|p| (p[0] - goal[0]).hypot(p[1] - goal[1]));
        // The VO estimate against the truth at the VO's last sample.
        let vo_error = self.vo.last().and_then(|v| {
            let t = self.truth.iter().min_by_key(|q| q.t_ns.abs_diff(v.t_ns))?;
            Some(((v.p[0] - t.p[0]).hypot(v.p[1] - t.p[1]), (v.p[2] - t.p[2]).abs()))
        });
        // Per obstacle: the closest the UAV came (while not above it).
        let closest: Vec<Option<f64>> = obstacles
            .iter()
            .map(|o| air.iter().filter_map(|q| o.clearance([q.p[0], q.p[1]], -q.p[2])).fold(None, |m: Option<f64>, c| Some(m.map_or(c, |m| m.min(c)))))
            .collect();
        let min_clearance = closest.iter().flatten().copied().fold(None, |m: Option<f64>, c| Some(m.map_or(c, |m| m.min(c))));
        let near: Vec<f64> = closest.iter().flatten().copied().filter(|c| *c < NEAR_M).collect();
        let hit = near.iter().filter(|c| **c < radius).count();
        let collided = hit > 0;
        let encounters = self.encounters();
        let reached = final_error.is_some_and(|e| e <= tolerance);
        Summary {
            success: landed && reached && !collided && !air.is_empty(),
            landed,
            distance_m: distance,
            flight_time_s: flight_s,
            final_error_m: final_error,
            vo_final_error_xy_m: vo_error.map(|e| e.0),
            vo_final_error_z_m: vo_error.map(|e| e.1),
            vo_final_error_pct: vo_error.filter(|_| distance > 0.0).map(|e| 100.0 * e.0 / distance),
            obstacles_near: near.len(),
            obstacles_hit: hit,
            detections: encounters,
            avoidance_manoeuvres: self.avoid_starts.len(),
            min_clearance_m: min_clearance,
            closest_m: closest,
            collided,
            replans: self.plans.len().saturating_sub(1),
            vo_degraded_frames: self.vo_degraded,
            vo_lost_frames: self.vo_lost,
            latency_ms_p50: (!self.latencies_ms.is_empty()).then(|| vnav_common::stats::quantile(&self.latencies_ms, 0.5)),
            latency_ms_p99: (!self.latencies_ms.is_empty()).then(|| vnav_common::stats::quantile(&self.latencies_ms, 0.99)),
        }
    }
}

fn dist3(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The figures `vnav fly` prints and writes (`--json`).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Summary {
    pub success: bool,
    pub landed: bool,
    pub distance_m: f64,
    pub flight_time_s: f64,
    /// Landing point (truth) to the goal, horizontal.
    pub final_error_m: Option<f64>,
    /// VO's estimate against the truth at the end.
    pub vo_final_error_xy_m: Option<f64>,
    pub vo_final_error_z_m: Option<f64>,
    pub vo_final_error_pct: Option<f64>,
    /// Obstacles the UAV passed within [`NEAR_M`] of (met), and of those the ones it touched
    /// (closer than its radius); met − hit were avoided.
    pub obstacles_near: usize,
    pub obstacles_hit: usize,
    /// Encounters seen by the obstacle detector (detections ≤ 1.5 s apart are one).
    pub detections: usize,
    pub avoidance_manoeuvres: usize,
    /// Closest horizontal approach of the truth to any obstacle below the UAV's altitude.
    pub min_clearance_m: Option<f64>,
    /// Per obstacle of the scenario, in its order: the closest the UAV came (None: it was
    /// always above it, or did not fly).
    pub closest_m: Vec<Option<f64>>,
    pub collided: bool,
    pub replans: usize,
    pub vo_degraded_frames: u64,
    pub vo_lost_frames: u64,
    /// Camera exposure → controller command on the bus (the gateway sends its setpoint in
    /// the same loop turn); real-time flights only.
    pub latency_ms_p50: Option<f64>,
    pub latency_ms_p99: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn box_at(n: f64, e: f64, yaw_deg: f64) -> Footprint {
        let o: ObstacleSpec = toml::from_str(&format!("kind = 'box'\nlength = 2.0\nwidth = 1.0\nheight = 2.0\nposition = [{n}, {e}, 0.0]\nyaw_deg = {yaw_deg}\n")).unwrap();
        Footprint::of(&o)
    }

    #[test]
    fn obstacle_csv_has_one_row_per_evaluated_frame_on_the_tracks_time_base() {
        let mut log = FlightLog::default();
        log.truth.push(TrackPoint { t_ns: 1_000_000_000, p: [0.0; 3] });
        let mut o = vnav_schemas::ObstacleState { detected: true, ratio_mkp: 1.25, ratio_c: 1.8, ..Default::default() };
        o.stamp.stamp_ns = 1_500_000_000;
        o.free_zones.left = 12.0;
        log.obstacle_frame(&o);
        o.detected = false;
        o.cannot_see = true;
        o.stamp.stamp_ns = 1_600_000_000;
        log.obstacle_frame(&o);
        let csv = log.obstacle_csv();
        let rows: Vec<&str> = csv.lines().collect();
        assert_eq!(rows.len(), 3, "{csv}");
        assert!(rows[0].starts_with("t_s,detected,cannot_see,ratio_mkp,ratio_c"));
        assert!(rows[1].starts_with("0.500,1,0,1.2500,1.8000,0,12,"), "{}", rows[1]);
        assert!(rows[2].starts_with("0.600,0,1,"), "{}", rows[2]);
    }

    #[test]
    fn clearance_to_rotated_boxes_and_pillars() {
        let b = box_at(5.0, 0.0, 0.0);
        // 2 m along north, 1 m along east: 1.5 m east of the centre is 1 m clear.
        assert!((b.clearance([5.0, 1.5], 1.0).unwrap() - 1.0).abs() < 1e-12);
        assert!((b.clearance([7.0, 0.0], 1.0).unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(b.clearance([5.2, 0.1], 1.0), Some(0.0), "inside");
        assert_eq!(b.clearance([5.0, 1.5], 2.5), None, "above it");
        // Turned 90°: the long side now runs east.
        let r = box_at(5.0, 0.0, 90.0);
        assert!((r.clearance([5.0, 1.5], 1.0).unwrap() - 0.5).abs() < 1e-9);
        let o: ObstacleSpec = toml::from_str("kind = 'pillar'\nradius = 0.5\nheight = 3.0\nposition = [0.0, 0.0, 0.0]\n").unwrap();
        let p = Footprint::of(&o);
        assert!((p.clearance([3.0, 4.0], 1.0).unwrap() - 4.5).abs() < 1e-12);
        assert_eq!(p.outline().len(), 25);
    }

    #[test]
    fn summary_of_a_straight_flight_past_a_box() {
        let mut log = FlightLog::default();
        let s = 1_000_000_000u64;
        // On the ground, up, 10 m north at 1.5 m, down.
        log.truth(0, [0.0, 0.0, 0.0]);
        for i in 0..=10 {
            log.truth((i + 1) * s, [i as f64, 0.0, -1.5]);
            log.vo((i + 1) * s, [i as f64 * 1.01, 0.0, -1.5], false, false);
        }
        log.truth(12 * s, [10.0, 0.0, 0.0]);
        log.detection(4 * s, "first".into());
        log.detection(4 * s + 100_000_000, "second".into());
        log.detection(9 * s, "third".into());
        log.controller_mode(4 * s, ControlMode::Avoid, 1);
        log.controller_mode(4 * s + 1, ControlMode::Avoid, 1);
        log.controller_mode(5 * s, ControlMode::Track, 2);
        let obstacles = [box_at(5.0, 2.0, 0.0)];
        let sm = log.summary([10.0, 0.2], 0.5, 0.3, &obstacles, true);
        assert!(sm.success, "{sm:?}");
        assert!((sm.distance_m - 10.0).abs() < 1e-9, "the airborne part only");
        assert!((sm.flight_time_s - 10.0).abs() < 1e-9);
        assert!((sm.final_error_m.unwrap() - 0.2).abs() < 1e-9);
        assert!((sm.vo_final_error_xy_m.unwrap() - 0.1).abs() < 1e-9);
        assert!((sm.vo_final_error_pct.unwrap() - 1.0).abs() < 1e-9);
        assert_eq!(sm.detections, 2, "two encounters 5 s apart");
        assert_eq!((sm.obstacles_near, sm.obstacles_hit), (1, 0));
        assert_eq!(sm.avoidance_manoeuvres, 1);
        // Events on the tracks' time base (the first truth sample at 0), a mode only when it changes.
        let events = log.events_csv();
        assert_eq!(events.lines().filter(|l| l.contains(",controller,")).count(), 2, "{events}");
        assert!(events.contains("4.000,controller,Avoid waypoint 1") && events.contains("4.100,detection,second"), "{events}");
        assert!((sm.min_clearance_m.unwrap() - 1.5).abs() < 1e-9);
        // A box on the path is a collision, and a landing far from the goal a failure.
        let sm = log.summary([10.0, 0.0], 0.5, 0.3, &[box_at(5.0, 0.0, 0.0)], true);
        assert!(sm.collided && !sm.success);
        assert_eq!((sm.obstacles_near, sm.obstacles_hit), (1, 1));
        assert!(!log.summary([0.0, 0.0], 0.5, 0.3, &[], true).success);
        assert!(!log.summary([10.0, 0.0], 0.5, 0.3, &[], false).success, "not landed");
    }
}

#[cfg(test)]
mod latency_tests {
    use super::*;

    #[test]
    fn the_tap_counts_setpoints_of_camera_instants_while_flying() {
        let mut log = FlightLog::default();
        for t in [1_000_000_000u64, 1_033_000_000, 1_066_000_000] {
            log.truth(t, [0.0; 3]);
        }
        log.flying_since_ns = Some(1_010_000_000);
        log.flying_until_ns = Some(1_100_000_000);
        let path = std::env::temp_dir().join(format!("vnav-tap-{}.csv", std::process::id()));
        let rows = [
            "1000000000,1005000000", // before the start: not counted
            "1033000000,1050000000", // 17 ms
            "1051000000,1051200000", // a clock-stepped command (no camera instant): not counted
            "1066000000,1090000000", // 24 ms
            "1066000000,1200000000", // after the vehicle was down: not counted
        ];
        std::fs::write(&path, rows.join("\n")).unwrap();
        log.latencies_from_tap(&path).unwrap();
        assert_eq!(log.latencies_ms.len(), 2, "{:?}", log.latencies_ms);
        assert!((log.latencies_ms[0] - 17.0).abs() < 1e-9 && (log.latencies_ms[1] - 24.0).abs() < 1e-9);
        std::fs::write(&path, "12,not a number\n").unwrap();
        assert!(log.latencies_from_tap(&path).is_err());
        let _ = std::fs::remove_file(&path);
    }
}

#[cfg(test)]
mod hall_tests {
    use super::*;

    #[test]
    fn the_hall_obstacles_are_where_the_map_says() {
        let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../deploy/scenarios/hall.toml")).unwrap();
        let s = vnav_sim::scenario::Scenario::from_toml_str(&text).unwrap();
        let f: Vec<Footprint> = s.world.obstacles.iter().map(Footprint::of).collect();
        // The block (north 4.5..8.5, east -4.5..3.5) is 4.5 m north of the take-off point.
        assert!((f[0].clearance([0.0, 0.0], 1.5).unwrap() - 4.5).abs() < 1e-9);
        // The person at (6, 5), 0.6 m wide along east: 2 m east of their centre is 1.7 m clear.
        assert!((f[1].clearance([6.0, 7.0], 1.5).unwrap() - 1.7).abs() < 1e-9);
    }
}
