//! The EuRoC MAV dataset layout (Burri et al., IJRR 2016), parsed from and
//! written to strings (no file I/O here):
//!
//! ```text
//! <folder>/mav0/cam0/data.csv                      #timestamp [ns],filename
//! <folder>/mav0/cam0/data/<timestamp>.png
//! <folder>/mav0/imu0/data.csv                      #timestamp [ns],w_x,w_y,w_z [rad/s],a_x,a_y,a_z [m/s²]
//! <folder>/mav0/state_groundtruth_estimate0/data.csv
//!        #timestamp,p_x,p_y,p_z [m],q_w,q_x,q_y,q_z[,v...,b_w...,b_a...]
//! ```
//!
//! Lines starting with `#` and blank lines are skipped; fields may carry
//! spaces; extra columns are ignored. A malformed line is an error naming
//! its line number (a silently dropped line would shift the association
//! of frames and truth).
//!
//! Also: a complementary attitude filter on `imu0` samples, for the fused
//! configuration when a sequence has no attitude of its own (assumes the
//! IMU axes are the body FRD axes, as a flight controller's are).

use nalgebra::{UnitQuaternion, Vector3};

use crate::VoError;
use crate::euler::{Euler, wrap_pi};

/// One camera frame of `cam0/data.csv`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CamEntry {
    pub stamp_ns: u64,
    /// File name relative to `cam0/data/`.
    pub file: String,
}

/// One sample of `imu0/data.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuEntry {
    pub stamp_ns: u64,
    /// Angular rate (rad/s).
    pub gyro: [f64; 3],
    /// Specific force (m/s²).
    pub accel: [f64; 3],
}

/// One sample of `state_groundtruth_estimate0/data.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthEntry {
    pub stamp_ns: u64,
    pub position: [f64; 3],
    /// Body → world rotation as (w, x, y, z).
    pub quaternion: [f64; 4],
}

impl TruthEntry {
    pub fn attitude(&self) -> UnitQuaternion<f64> {
        let [w, x, y, z] = self.quaternion;
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z))
    }
}

fn rows(text: &str) -> impl Iterator<Item = (usize, Vec<&str>)> {
    text.lines().enumerate().filter_map(|(i, l)| {
        let l = l.trim();
        if l.is_empty() || l.starts_with('#') { None } else { Some((i + 1, l.split(',').map(str::trim).collect())) }
    })
}

fn num<T: std::str::FromStr>(line: usize, field: &str, what: &str) -> Result<T, VoError> {
    field.parse().map_err(|_| VoError::InvalidInput(format!("line {line}: {what} `{field}` is not a number")))
}

fn floats(line: usize, f: &[&str], n: usize, what: &str) -> Result<Vec<f64>, VoError> {
    if f.len() < n {
        return Err(VoError::InvalidInput(format!("line {line}: {what} needs {n} fields, has {}", f.len())));
    }
    let v: Vec<f64> = f[..n].iter().map(|s| num::<f64>(line, s, what)).collect::<Result<_, _>>()?;
    if v.iter().any(|x| !x.is_finite()) {
        return Err(VoError::InvalidInput(format!("line {line}: {what} is not finite")));
    }
    Ok(v)
}

/// Parses `cam0/data.csv`; entries come back sorted by time.
pub fn parse_cam_csv(text: &str) -> Result<Vec<CamEntry>, VoError> {
    let mut out = Vec::new();
    for (line, f) in rows(text) {
        if f.len() < 2 || f[1].is_empty() {
            return Err(VoError::InvalidInput(format!("line {line}: expected `timestamp,filename`")));
        }
        out.push(CamEntry { stamp_ns: num(line, f[0], "timestamp")?, file: f[1].to_string() });
    }
    out.sort_by_key(|e| e.stamp_ns);
    Ok(out)
}

/// Parses `imu0/data.csv`.
pub fn parse_imu_csv(text: &str) -> Result<Vec<ImuEntry>, VoError> {
    let mut out = Vec::new();
    for (line, f) in rows(text) {
        let stamp_ns = num(line, f[0], "timestamp")?;
        let v = floats(line, &f[1..], 6, "imu sample")?;
        out.push(ImuEntry { stamp_ns, gyro: [v[0], v[1], v[2]], accel: [v[3], v[4], v[5]] });
    }
    out.sort_by_key(|e| e.stamp_ns);
    Ok(out)
}

/// Parses `state_groundtruth_estimate0/data.csv`.
pub fn parse_truth_csv(text: &str) -> Result<Vec<TruthEntry>, VoError> {
    let mut out = Vec::new();
    for (line, f) in rows(text) {
        let stamp_ns = num(line, f[0], "timestamp")?;
        let v = floats(line, &f[1..], 7, "ground truth")?;
        let qn = (v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]).sqrt();
        if qn < 1e-9 {
            return Err(VoError::InvalidInput(format!("line {line}: zero quaternion")));
        }
        out.push(TruthEntry { stamp_ns, position: [v[0], v[1], v[2]], quaternion: [v[3], v[4], v[5], v[6]] });
    }
    out.sort_by_key(|e| e.stamp_ns);
    Ok(out)
}

/// `cam0/data.csv` text for these frames.
pub fn write_cam_csv(entries: &[CamEntry]) -> String {
    let mut s = String::from("#timestamp [ns],filename\n");
    for e in entries {
        s.push_str(&format!("{},{}\n", e.stamp_ns, e.file));
    }
    s
}

/// `state_groundtruth_estimate0/data.csv` text (position + quaternion only).
pub fn write_truth_csv(entries: &[TruthEntry]) -> String {
    let mut s = String::from("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []\n");
    for e in entries {
        let p = e.position;
        let q = e.quaternion;
        s.push_str(&format!("{},{},{},{},{},{},{},{}\n", e.stamp_ns, p[0], p[1], p[2], q[0], q[1], q[2], q[3]));
    }
    s
}

/// `imu0/data.csv` text.
pub fn write_imu_csv(entries: &[ImuEntry]) -> String {
    let mut s = String::from("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n");
    for e in entries {
        let (g, a) = (e.gyro, e.accel);
        s.push_str(&format!("{},{},{},{},{},{},{}\n", e.stamp_ns, g[0], g[1], g[2], a[0], a[1], a[2]));
    }
    s
}

/// Ground-truth position at `t_ns`, linearly interpolated; `None` outside
/// the truth's time span (no extrapolation).
pub fn truth_position_at(truth: &[TruthEntry], t_ns: u64) -> Option<[f64; 3]> {
    let i = truth.partition_point(|e| e.stamp_ns < t_ns);
    if i < truth.len() && truth[i].stamp_ns == t_ns {
        return Some(truth[i].position);
    }
    if i == 0 || i >= truth.len() {
        return None;
    }
    let (a, b) = (&truth[i - 1], &truth[i]);
    let s = (t_ns - a.stamp_ns) as f64 / (b.stamp_ns - a.stamp_ns) as f64;
    Some(std::array::from_fn(|k| a.position[k] + s * (b.position[k] - a.position[k])))
}

/// Complementary attitude filter (Mahony-style without the integral term):
/// gyro integration, roll/pitch pulled towards the gravity direction of the
/// accelerometer with gain `k_acc` (1/s). Yaw is gyro only: no
/// magnetometer in the EuRoC layout, so it starts at 0 (the VO's own
/// convention, world x = initial heading).
#[derive(Debug, Clone)]
pub struct AttitudeFilter {
    q: UnitQuaternion<f64>,
    last_ns: Option<u64>,
    pub k_acc: f64,
}

impl Default for AttitudeFilter {
    fn default() -> Self {
        Self { q: UnitQuaternion::identity(), last_ns: None, k_acc: 1.0 }
    }
}

impl AttitudeFilter {
    /// Feeds one IMU sample (body FRD axes; specific force ≈ −g when still).
    pub fn update(&mut self, s: &ImuEntry) {
        let a = Vector3::from(s.accel);
        let Some(last) = self.last_ns else {
            // First sample: level from the accelerometer, yaw 0.
            if a.norm() > 1.0 {
                let roll = (-a.y).atan2(-a.z);
                let pitch = a.x.atan2((a.y * a.y + a.z * a.z).sqrt());
                self.q = UnitQuaternion::from_euler_angles(roll, pitch, 0.0);
            }
            self.last_ns = Some(s.stamp_ns);
            return;
        };
        let dt = s.stamp_ns.saturating_sub(last) as f64 * 1e-9;
        self.last_ns = Some(s.stamp_ns);
        if !(dt > 0.0 && dt < 0.5) {
            return;
        }
        let mut w = Vector3::from(s.gyro);
        let an = a.norm();
        if an > 0.5 * 9.81 && an < 1.5 * 9.81 {
            // The specific force of a still vehicle points up: measured "up"
            // in the body against the predicted one (world −z seen from the
            // body); the cross product is the rate that closes the gap.
            let up_meas = a / an;
            let up_pred = self.q.inverse() * Vector3::new(0.0, 0.0, -1.0);
            w += self.k_acc * up_meas.cross(&up_pred);
        }
        self.q *= UnitQuaternion::from_scaled_axis(w * dt);
    }

    /// Roll, pitch, yaw (Eq. 3.25-3.27).
    pub fn euler(&self) -> Euler {
        let (r, p, y) = self.q.euler_angles();
        Euler::new(r, p, wrap_pi(y))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_euroc_files_and_round_trips() {
        let cam = "#timestamp [ns],filename\n1403636579763555584,1403636579763555584.png\n\n1403636579713555456, 1403636579713555456.png\n";
        let c = parse_cam_csv(cam).unwrap();
        assert_eq!(c.len(), 2);
        assert_eq!(c[0].stamp_ns, 1403636579713555456, "sorted by time");
        assert_eq!(c[0].file, "1403636579713555456.png");
        assert_eq!(parse_cam_csv(&write_cam_csv(&c)).unwrap(), c);

        let gt = "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1]\n\
                  1403636580838555648,4.688319,-1.786938,0.783338,0.534108,-0.153029,-0.827383,-0.082152,-0.027876\n";
        let t = parse_truth_csv(gt).unwrap();
        assert_eq!(t[0].position, [4.688319, -1.786938, 0.783338]);
        assert_eq!(t[0].quaternion, [0.534108, -0.153029, -0.827383, -0.082152]);
        assert_eq!(parse_truth_csv(&write_truth_csv(&t)).unwrap(), t);

        let imu = "#timestamp [ns],w_x,w_y,w_z,a_x,a_y,a_z\n1403636579758555392,-0.099134701513277898,0.14032447186034408,0.02932742112834027,8.1476917083333333,-0.37592158333333331,-2.4026292499999999\n";
        let i = parse_imu_csv(imu).unwrap();
        assert_eq!(i[0].accel[0], 8.1476917083333333);
        assert_eq!(parse_imu_csv(&write_imu_csv(&i)).unwrap(), i);
    }

    #[test]
    fn malformed_lines_are_errors_with_their_line_number() {
        let e = parse_cam_csv("#h\n12,a.png\nxx,b.png\n").unwrap_err().to_string();
        assert!(e.contains("line 3"), "{e}");
        assert!(parse_truth_csv("1,0,0,0,1,0,0\n").is_err(), "too few fields");
        assert!(parse_truth_csv("1,0,0,0,0,0,0,0\n").is_err(), "zero quaternion");
        assert!(parse_imu_csv("1,0,0,0,0,0,NaN\n").is_err());
    }

    #[test]
    fn truth_is_interpolated_inside_its_span_only() {
        let t = [
            TruthEntry { stamp_ns: 100, position: [0.0, 0.0, -1.0], quaternion: [1.0, 0.0, 0.0, 0.0] },
            TruthEntry { stamp_ns: 200, position: [1.0, 2.0, -2.0], quaternion: [1.0, 0.0, 0.0, 0.0] },
        ];
        assert_eq!(truth_position_at(&t, 125), Some([0.25, 0.5, -1.25]));
        assert_eq!(truth_position_at(&t, 200), Some([1.0, 2.0, -2.0]));
        assert_eq!(truth_position_at(&t, 99), None);
        assert_eq!(truth_position_at(&t, 201), None);
    }

    #[test]
    fn attitude_filter_finds_the_tilt_and_integrates_yaw() {
        // Still, rolled by 10°: specific force = R_bw·(0, 0, −g).
        let roll = 10f64.to_radians();
        let g = 9.81;
        let acc = [0.0, -g * roll.sin(), -g * roll.cos()];
        let mut f = AttitudeFilter::default();
        // Yawing at 0.5 rad/s about body z (≈ world down at this tilt) for 2 s.
        for k in 0..=400u64 {
            f.update(&ImuEntry { stamp_ns: k * 5_000_000, gyro: [0.0, 0.0, 0.0], accel: acc });
        }
        let e = f.euler();
        assert!((e.roll - roll).abs() < 1e-3, "{e:?}");
        assert!(e.pitch.abs() < 1e-3 && e.yaw.abs() < 1e-3, "{e:?}");
        let mut f = AttitudeFilter::default();
        for k in 0..=400u64 {
            f.update(&ImuEntry { stamp_ns: k * 5_000_000, gyro: [0.0, 0.0, 0.5], accel: [0.0, 0.0, -g] });
        }
        assert!((f.euler().yaw - 1.0).abs() < 1e-3, "{:?}", f.euler());
    }
}
