//! The dashboard's state: every message from the link (raw bytes, envelope included, as
//! the bridge sends them) becomes an update for the browsers, a JSON event or a camera
//! frame, and is folded into a snapshot that a browser gets when it connects. Pure: no
//! I/O, the clock is passed in.

use std::collections::BTreeMap;

use anyhow::{Result, bail};
use serde_json::{Value, json};
use vnav_schemas::frame::decode_frame;
use vnav_schemas::{
    CameraId, ControllerCommand, Health, ObstacleState, PixelFormat, PlannerPath, SimTruth, VehicleState, VoPose, decode,
};

/// One camera frame for the browsers: its JPEG as it came over the link (or encoded here
/// when it came raw).
#[derive(Clone, Debug, PartialEq)]
pub struct FrameOut {
    pub camera: CameraId,
    pub seq: u64,
    pub jpeg: Vec<u8>,
}

impl FrameOut {
    /// The WebSocket binary message: camera (1 byte: 0 down, 1 front), seq (u64 LE), JPEG.
    pub fn to_ws(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(9 + self.jpeg.len());
        out.push(self.camera as u8);
        out.extend_from_slice(&self.seq.to_le_bytes());
        out.extend_from_slice(&self.jpeg);
        out
    }
}

#[derive(Clone, Debug, PartialEq)]
pub enum Update {
    Json(Value),
    Frame(FrameOut),
}

/// Link quality of one topic: what arrived since the last report and when the last did.
#[derive(Clone, Debug, Default)]
struct TopicStats {
    count: u64,
    dropped: u64,
    window_count: u64,
    window_bytes: u64,
    last_rx_ns: Option<u64>,
    /// The last report's figures, for the snapshot.
    report: Value,
}

/// A track for the trajectory plot: NED points, thinned to ≥ [`TRACK_STEP_M`] apart and
/// capped (the oldest half is thinned further when full).
#[derive(Clone, Debug, Default)]
struct Track {
    points: Vec<[f64; 3]>,
}

/// Points closer than this to the last kept one add nothing to the plot.
const TRACK_STEP_M: f64 = 0.02;

impl Track {
    fn push(&mut self, p: [f64; 3], cap: usize) -> bool {
        if let Some(l) = self.points.last()
            && (0..3).map(|i| (l[i] - p[i]).powi(2)).sum::<f64>().sqrt() < TRACK_STEP_M
        {
            return false;
        }
        if self.points.len() >= cap {
            // Keep every other point of the older half: the shape stays, the size halves.
            let half = self.points.len() / 2;
            let older: Vec<_> = self.points[..half].iter().step_by(2).copied().collect();
            self.points.splice(..half, older);
        }
        self.points.push(p);
        true
    }
}

pub struct Dashboard {
    trail_points: usize,
    jpeg_quality: u8,
    vo: Track,
    truth: Track,
    last: BTreeMap<&'static str, Value>,
    health: BTreeMap<String, Value>,
    stats: BTreeMap<String, TopicStats>,
    last_report_ns: Option<u64>,
    /// The path the planner published last (for "Start needs a plan").
    pub plan_seen: Option<(u64, u64)>,
}

fn round(v: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    (v * k).round() / k
}

fn p3(p: [f64; 3]) -> [f64; 3] {
    p.map(|v| round(v, 3))
}

fn px(p: &[f32; 2]) -> [f64; 2] {
    [round(p[0] as f64, 1), round(p[1] as f64, 1)]
}

impl Dashboard {
    pub fn new(trail_points: usize, jpeg_quality: u8) -> Self {
        Dashboard {
            trail_points: trail_points.max(2),
            jpeg_quality,
            vo: Track::default(),
            truth: Track::default(),
            last: BTreeMap::new(),
            health: BTreeMap::new(),
            stats: BTreeMap::new(),
            last_report_ns: None,
            plan_seen: None,
        }
    }

    /// One message from the link on `topic`: the update for the browsers, if any. A message
    /// that does not decode is an error (counted in the topic's link figures).
    pub fn on_message(&mut self, topic: &str, bytes: &[u8], now_ns: u64) -> Result<Option<Update>> {
        let st = self.stats.entry(topic.to_string()).or_default();
        st.count += 1;
        st.window_count += 1;
        st.window_bytes += bytes.len() as u64;
        st.last_rx_ns = Some(now_ns);
        let r = self.decode(topic, bytes);
        if r.is_err() {
            self.stats.get_mut(topic).expect("inserted above").dropped += 1;
        }
        r
    }

    fn decode(&mut self, topic: &str, bytes: &[u8]) -> Result<Option<Update>> {
        let cap = self.trail_points;
        let ev = match topic {
            "camera/down/frame" | "camera/front/frame" => return self.frame(bytes).map(|f| Some(Update::Frame(f))),
            "vehicle/state" => {
                let (_, s) = decode::<VehicleState>(bytes)?;
                json!({
                    "type": "vehicle", "armed": s.armed, "landed": s.landed, "mode": format!("{:?}", s.mode),
                    "autopilot": format!("{:?}", s.autopilot), "connected": s.link.connected,
                    "altitude_m": s.altitude_sonar_m.or(s.altitude_baro_m).map(|a| round(a, 3)),
                    "attitude": [round(s.attitude.roll, 4), round(s.attitude.pitch, 4), round(s.attitude.yaw, 4)],
                    "battery_v": round(s.battery_voltage, 2), "battery_pct": s.battery_remaining_pct,
                })
            }
            "vo/pose" => {
                let (_, p) = decode::<VoPose>(bytes)?;
                self.vo.push(p.position, cap);
                json!({
                    "type": "pose", "seq": p.stamp.seq, "frame_seq": p.frame_seq, "p": p3(p.position),
                    "yaw": round(p.attitude.yaw, 4), "status": format!("{:?}", p.status),
                    "inliers": p.quality.inliers, "matches": p.quality.matches, "ms": round(p.processing_ms, 2),
                })
            }
            "sim/truth" => {
                let (_, t) = decode::<SimTruth>(bytes)?;
                self.truth.push(t.position, cap);
                json!({ "type": "truth", "p": p3(t.position), "yaw": round(t.attitude.yaw, 4) })
            }
            "planner/path" => {
                let (_, p) = decode::<PlannerPath>(bytes)?;
                self.plan_seen = Some((p.mission_id, p.path_id));
                json!({
                    "type": "plan", "path_id": p.path_id, "mission_id": p.mission_id, "planner": p.planner,
                    "length_m": round(p.length_m, 3),
                    "waypoints": p.waypoints.iter().map(|w| p3([w.x, w.y, w.z])).collect::<Vec<_>>(),
                })
            }
            "obstacle/state" => {
                let (_, o) = decode::<ObstacleState>(bytes)?;
                obstacle_json(&o)
            }
            "controller/command" => {
                let (_, c) = decode::<ControllerCommand>(bytes)?;
                json!({
                    "type": "command", "mode": format!("{:?}", c.mode), "waypoint": c.waypoint_index,
                    "nav": { "roll": round(c.nav.roll, 4), "pitch": round(c.nav.pitch, 4), "yaw": round(c.nav.yaw, 4), "climb_rate": round(c.nav.climb_rate, 3) },
                })
            }
            t if t.starts_with("health/") => {
                let (_, h) = decode::<Health>(bytes)?;
                let ev = health_json(&h);
                self.health.insert(h.service.clone(), ev.clone());
                return Ok(Some(Update::Json(ev)));
            }
            // Our own missions and commands coming back, or topics the dashboard does not draw:
            // counted in the link figures only.
            _ => return Ok(None),
        };
        if let Some(kind) = ev["type"].as_str() {
            let key: &'static str = match kind {
                "vehicle" => "vehicle",
                "pose" => "pose",
                "truth" => "truth",
                "plan" => "plan",
                "obstacle" => "obstacle",
                _ => "command",
            };
            self.last.insert(key, ev.clone());
        }
        Ok(Some(Update::Json(ev)))
    }

    fn frame(&self, bytes: &[u8]) -> Result<FrameOut> {
        let (_, h, pixels) = decode_frame(bytes)?;
        let jpeg = if h.format == PixelFormat::Jpeg {
            pixels.to_vec()
        } else {
            // A raw frame (the link export has no jpeg_quality): encode it once here, with
            // the bridge's own encoder, rather than in every browser's connection.
            let msg = vnav_link::compress::to_jpeg_message(&h, pixels, self.jpeg_quality, 0)?;
            let (_, _, jpeg) = decode_frame(&msg)?;
            jpeg.to_vec()
        };
        if jpeg.len() < 4 || jpeg[..2] != [0xff, 0xd8] {
            bail!("frame {} says JPEG but is not one", h.seq);
        }
        Ok(FrameOut { camera: h.camera, seq: h.seq, jpeg })
    }

    /// Link quality per topic since the last report: messages/s, kbit/s, age of the last
    /// message, and the totals received and refused. `None` until a second has passed.
    pub fn link_report(&mut self, now_ns: u64) -> Option<Value> {
        let since = *self.last_report_ns.get_or_insert(now_ns);
        let dt = now_ns.saturating_sub(since) as f64 * 1e-9;
        if dt < 0.5 {
            return None;
        }
        self.last_report_ns = Some(now_ns);
        let mut topics = serde_json::Map::new();
        for (name, st) in &mut self.stats {
            st.report = json!({
                "rate_hz": round(st.window_count as f64 / dt, 1),
                "kbit_s": round(st.window_bytes as f64 * 8.0 / 1000.0 / dt, 1),
                "age_ms": st.last_rx_ns.map(|t| now_ns.saturating_sub(t) / 1_000_000),
                "count": st.count,
                "dropped": st.dropped,
            });
            st.window_count = 0;
            st.window_bytes = 0;
            topics.insert(name.clone(), st.report.clone());
        }
        Some(json!({ "type": "link", "topics": topics }))
    }

    /// Everything a browser that connects now needs to draw: the tracks so far, the last of
    /// each state topic, every service's health and the last link report.
    pub fn snapshot(&self) -> Value {
        // A topic heard before the first report has no figures yet: left out, not null.
        let link: serde_json::Map<String, Value> =
            self.stats.iter().filter(|(_, s)| !s.report.is_null()).map(|(k, s)| (k.clone(), s.report.clone())).collect();
        json!({
            "type": "snapshot",
            "tracks": {
                "vo": self.vo.points.iter().map(|p| p3(*p)).collect::<Vec<_>>(),
                "truth": self.truth.points.iter().map(|p| p3(*p)).collect::<Vec<_>>(),
            },
            "last": self.last,
            "health": self.health,
            "link": link,
        })
    }
}

fn health_json(h: &Health) -> Value {
    json!({
        "type": "health", "service": h.service, "pid": h.pid, "state": format!("{:?}", h.state),
        "loop_hz": round(h.loop_hz, 1), "restarts": h.restarts, "last_error": h.last_error,
        "dropped": h.dropped_messages, "seq": h.stamp.seq,
    })
}

/// The detector's state for the overlay on the front image (Eq. 4.5-4.9): both hulls,
/// the outer points and the four free zones τ, in the pixels of the detector's image.
fn obstacle_json(o: &ObstacleState) -> Value {
    json!({
        "type": "obstacle", "frame_seq": o.frame_seq, "detected": o.detected, "cannot_see": o.cannot_see,
        "very_close": o.very_close, "ratio_mkp": round(o.ratio_mkp, 3), "ratio_c": round(o.ratio_c, 3),
        "hull_previous": o.hull_previous.iter().map(px).collect::<Vec<_>>(),
        "hull_current": o.hull_current.iter().map(px).collect::<Vec<_>>(),
        "outer": { "left": px(&o.outer.left), "right": px(&o.outer.right), "up": px(&o.outer.up), "down": px(&o.outer.down) },
        "free_zones": { "left": o.free_zones.left, "right": o.free_zones.right, "up": o.free_zones.up, "down": o.free_zones.down },
        "w": o.image_width, "h": o.image_height, "ms": round(o.processing_ms, 2),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use vnav_schemas::frame::{FrameHeader, encode_frame};
    use vnav_schemas::{FreeZones, OuterPoints, ServiceState, Stamp, Waypoint, encode};

    fn dash() -> Dashboard {
        Dashboard::new(100, 70)
    }

    #[test]
    fn a_pose_becomes_a_pose_event_and_a_track_point() {
        let mut d = dash();
        let pose = VoPose { stamp: Stamp { seq: 7, stamp_ns: 1 }, frame_seq: 6, position: [1.23456, -2.0, -1.5], ..Default::default() };
        let u = d.on_message("vo/pose", &encode(&pose, 0), 10).unwrap().unwrap();
        let Update::Json(v) = u else { panic!("{u:?}") };
        assert_eq!(v["type"], "pose");
        assert_eq!(v["seq"], 7);
        assert_eq!(v["p"], json!([1.235, -2.0, -1.5]));
        assert_eq!(v["status"], "Ok");
        // A second pose 1 cm away is an event but no new track point.
        let near = VoPose { position: [1.24, -2.0, -1.5], ..pose.clone() };
        d.on_message("vo/pose", &encode(&near, 0), 11).unwrap();
        let s = d.snapshot();
        assert_eq!(s["tracks"]["vo"].as_array().unwrap().len(), 1);
        assert_eq!(s["last"]["pose"]["p"], json!([1.24, -2.0, -1.5]));
    }

    #[test]
    fn tracks_stay_capped_and_keep_their_ends() {
        let mut t = Track::default();
        for i in 0..1000 {
            t.push([i as f64 * 0.1, 0.0, 0.0], 50);
        }
        assert!(t.points.len() <= 50, "{}", t.points.len());
        assert_eq!(t.points[0], [0.0, 0.0, 0.0]);
        assert_eq!(t.points.last().unwrap()[0], 99.9);
    }

    #[test]
    fn health_plan_obstacle_and_vehicle_events() {
        let mut d = dash();
        let h = Health { service: "vo".into(), state: ServiceState::Running, restarts: 2, loop_hz: 29.96, ..Default::default() };
        let Update::Json(v) = d.on_message("health/vo", &encode(&h, 0), 0).unwrap().unwrap() else { panic!() };
        assert_eq!((v["service"].as_str(), v["restarts"].as_u64(), v["state"].as_str()), (Some("vo"), Some(2), Some("Running")));
        assert_eq!(v["loop_hz"], 30.0);

        let path = PlannerPath { path_id: 3, mission_id: 9, waypoints: vec![Waypoint { x: 1.0, y: 2.0, z: -1.5, yaw: 0.0 }], ..Default::default() };
        d.on_message("planner/path", &encode(&path, 0), 0).unwrap();
        assert_eq!(d.plan_seen, Some((9, 3)));

        let o = ObstacleState {
            detected: true,
            hull_current: vec![[10.0, 20.0], [30.0, 20.0], [20.0, 40.0]],
            outer: OuterPoints { left: [10.0, 30.0], right: [30.0, 30.0], up: [20.0, 20.0], down: [20.0, 40.0] },
            free_zones: FreeZones { left: 10.0, right: 290.0, up: 20.0, down: 200.0 },
            image_width: 320,
            image_height: 240,
            ..Default::default()
        };
        let Update::Json(v) = d.on_message("obstacle/state", &encode(&o, 0), 0).unwrap().unwrap() else { panic!() };
        assert_eq!(v["hull_current"], json!([[10.0, 20.0], [30.0, 20.0], [20.0, 40.0]]));
        assert_eq!(v["free_zones"]["right"], 290.0);
        assert_eq!((v["w"].as_u64(), v["h"].as_u64()), (Some(320), Some(240)));

        let s = VehicleState { armed: true, altitude_sonar_m: Some(1.4999), ..Default::default() };
        let Update::Json(v) = d.on_message("vehicle/state", &encode(&s, 0), 0).unwrap().unwrap() else { panic!() };
        assert_eq!((v["armed"].as_bool(), v["altitude_m"].as_f64()), (Some(true), Some(1.5)));

        let snap = d.snapshot();
        assert_eq!(snap["health"]["vo"]["restarts"], 2);
        assert_eq!(snap["last"]["plan"]["path_id"], 3);
        assert_eq!(snap["last"]["vehicle"]["armed"], true);
    }

    #[test]
    fn frames_go_out_as_jpeg_whether_they_came_raw_or_compressed() {
        let mut d = dash();
        let h = FrameHeader::raw(42, 0, CameraId::Front, PixelFormat::Gray8, 16, 8);
        let raw = encode_frame(&h, &[128u8; 128], 0);
        let Update::Frame(f) = d.on_message("camera/front/frame", &raw, 0).unwrap().unwrap() else { panic!() };
        assert_eq!((f.camera, f.seq), (CameraId::Front, 42));
        assert_eq!(&f.jpeg[..2], &[0xff, 0xd8]);
        let ws = f.to_ws();
        assert_eq!(ws[0], 1);
        assert_eq!(u64::from_le_bytes(ws[1..9].try_into().unwrap()), 42);
        assert_eq!(&ws[9..], &f.jpeg[..]);

        // As the bridge sends it: JPEG inside the frame message, passed through untouched.
        let jpeg_msg = vnav_link::compress::to_jpeg_message(&h, &[50u8; 128], 80, 0).unwrap();
        let (_, _, inner) = decode_frame(&jpeg_msg).unwrap();
        let Update::Frame(g) = d.on_message("camera/front/frame", &jpeg_msg, 0).unwrap().unwrap() else { panic!() };
        assert_eq!(g.jpeg, inner);
    }

    #[test]
    fn garbage_is_an_error_counted_in_the_link_report() {
        let mut d = dash();
        assert!(d.on_message("vo/pose", b"not a vnav message at all", 0).is_err());
        // A pose sent on the health topic: wrong schema.
        let pose = encode(&VoPose::default(), 0);
        assert!(d.on_message("health/vo", &pose, 0).is_err());
        // A frame whose header says JPEG but whose bytes are not.
        let mut h = FrameHeader::raw(1, 0, CameraId::Down, PixelFormat::Gray8, 4, 4);
        h.format = PixelFormat::Jpeg;
        h.stride = 0;
        assert!(d.on_message("camera/down/frame", &encode_frame(&h, b"nope", 0), 0).is_err());
        d.on_message("vo/pose", &pose, 1_000_000_000).unwrap();

        assert!(d.link_report(0).is_none(), "the first call starts the window");
        let r = d.link_report(2_000_000_000).unwrap();
        let vo = &r["topics"]["vo/pose"];
        assert_eq!((vo["count"].as_u64(), vo["dropped"].as_u64()), (Some(2), Some(1)));
        assert_eq!(vo["rate_hz"], 1.0);
        assert_eq!(vo["age_ms"], 1000);
        assert_eq!(r["topics"]["health/vo"]["dropped"], 1);
        // The next window starts empty.
        let r = d.link_report(3_000_000_000).unwrap();
        assert_eq!(r["topics"]["vo/pose"]["rate_hz"], 0.0);
        assert_eq!(r["topics"]["vo/pose"]["age_ms"], 2000);
    }

    #[test]
    fn a_topic_heard_before_the_first_link_report_is_not_in_the_snapshot_link_table() {
        let mut d = dash();
        d.on_message("vo/pose", &encode(&VoPose::default(), 0), 0).unwrap();
        // A browser that connects now: no null rows (the page would read null.age_ms).
        let s = d.snapshot();
        assert!(s["link"].as_object().is_some_and(|l| l.values().all(|r| !r.is_null())), "{}", s["link"]);
        assert!(s["link"].get("vo/pose").is_none());
        assert!(d.link_report(0).is_none());
        d.link_report(1_000_000_000).unwrap();
        assert_eq!(d.snapshot()["link"]["vo/pose"]["count"], 1);
    }
}
