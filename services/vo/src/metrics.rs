//! Trajectory figures of the benchmark (Sec. 3.5's tables, plus ATE):
//! distance flown, final position error (m and % of the distance), ATE RMSE,
//! mean horizontal (xy) and vertical (z) drift. Time percentiles are
//! [`vnav_common::stats::rounded_rank`].
//!
//! Estimate and truth are paired samples (same instants). The lock-step
//! simulation benchmark compares them in the common world frame as they are
//! ([`Alignment::None`]: the VO's world is the simulator's when the flight
//! starts at yaw 0 above the origin). A recorded sequence has its own world
//! frame (EuRoC's is z-up), so [`Alignment::Rigid`] first fits the rigid
//! transform truth ≈ R·est + t (Horn/Umeyama without scale: a metric
//! monocular VO must not be forgiven a scale error), as the usual ATE tools
//! do.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::VoError;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Alignment {
    None,
    Rigid,
}

/// Figures of one estimated trajectory against its truth.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TrajectoryFigures {
    pub frames: usize,
    /// Length of the true path (m).
    pub distance_m: f64,
    pub final_error_m: f64,
    pub final_error_pct: f64,
    pub ate_rmse_m: f64,
    pub mean_xy_drift_m: f64,
    pub mean_z_drift_m: f64,
    pub max_error_m: f64,
}

/// Rigid transform (R, t) minimising Σ‖truth − (R·est + t)‖² (Umeyama 1991
/// without scale), det R = +1.
pub fn rigid_alignment(est: &[[f64; 3]], truth: &[[f64; 3]]) -> Result<(Matrix3<f64>, Vector3<f64>), VoError> {
    if est.len() != truth.len() || est.len() < 3 {
        return Err(VoError::TooFewPoints { needed: 3, got: est.len().min(truth.len()) });
    }
    let n = est.len() as f64;
    let me: Vector3<f64> = est.iter().map(|p| Vector3::from(*p)).sum::<Vector3<f64>>() / n;
    let mt: Vector3<f64> = truth.iter().map(|p| Vector3::from(*p)).sum::<Vector3<f64>>() / n;
    let mut c = Matrix3::zeros();
    for (e, t) in est.iter().zip(truth) {
        c += (Vector3::from(*t) - mt) * (Vector3::from(*e) - me).transpose();
    }
    let svd = c.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = u * d * vt;
    Ok((r, mt - r * me))
}

/// The figures of `est` against `truth` (paired samples, at least 2).
pub fn trajectory_figures(est: &[[f64; 3]], truth: &[[f64; 3]], alignment: Alignment) -> Result<TrajectoryFigures, VoError> {
    if est.len() != truth.len() {
        return Err(VoError::InvalidInput(format!("{} estimates for {} truth samples", est.len(), truth.len())));
    }
    if est.len() < 2 {
        return Err(VoError::TooFewPoints { needed: 2, got: est.len() });
    }
    let aligned: Vec<Vector3<f64>> = match alignment {
        Alignment::None => est.iter().map(|p| Vector3::from(*p)).collect(),
        Alignment::Rigid => {
            let (r, t) = rigid_alignment(est, truth)?;
            est.iter().map(|p| r * Vector3::from(*p) + t).collect()
        }
    };
    let n = est.len();
    let mut f = TrajectoryFigures { frames: n, ..Default::default() };
    let (mut sq, mut xy, mut z) = (0.0, 0.0, 0.0);
    for (i, (e, t)) in aligned.iter().zip(truth).enumerate() {
        let t = Vector3::from(*t);
        let d = e - t;
        sq += d.norm_squared();
        xy += d.xy().norm();
        z += d.z.abs();
        f.max_error_m = f.max_error_m.max(d.norm());
        if i > 0 {
            f.distance_m += (t - Vector3::from(truth[i - 1])).norm();
        }
    }
    f.ate_rmse_m = (sq / n as f64).sqrt();
    f.mean_xy_drift_m = xy / n as f64;
    f.mean_z_drift_m = z / n as f64;
    f.final_error_m = (aligned[n - 1] - Vector3::from(truth[n - 1])).norm();
    f.final_error_pct = if f.distance_m > 0.0 { 100.0 * f.final_error_m / f.distance_m } else { 0.0 };
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::euler::rot_z;

    #[test]
    fn figures_of_a_known_offset() {
        // Truth: 3 m straight north; estimate: z off by 0.1 m throughout
        // and 0.3 m east at the end.
        let truth = [[0.0, 0.0, -2.0], [1.0, 0.0, -2.0], [2.0, 0.0, -2.0], [3.0, 0.0, -2.0]];
        let est = [[0.0, 0.0, -2.1], [1.0, 0.0, -2.1], [2.0, 0.0, -2.1], [3.0, 0.3, -2.1]];
        let f = trajectory_figures(&est, &truth, Alignment::None).unwrap();
        assert_eq!(f.distance_m, 3.0);
        let fe = (0.3f64 * 0.3 + 0.01).sqrt();
        assert!((f.final_error_m - fe).abs() < 1e-12);
        assert!((f.final_error_pct - 100.0 * fe / 3.0).abs() < 1e-9);
        assert!((f.ate_rmse_m - ((3.0 * 0.01 + 0.09 + 0.01) / 4.0f64).sqrt()).abs() < 1e-12);
        assert!((f.mean_xy_drift_m - 0.075).abs() < 1e-12);
        assert!((f.mean_z_drift_m - 0.1).abs() < 1e-12);
    }

    #[test]
    fn rigid_alignment_removes_a_rotation_and_translation_exactly() {
        let truth: Vec<[f64; 3]> = (0..20).map(|i| { let s = i as f64 * 0.3; [s.cos() * 3.0, s.sin() * 2.0, -1.0 - 0.1 * s] }).collect();
        let r = rot_z(0.7);
        let t = Vector3::new(4.0, -1.0, 0.5);
        // est = Rᵀ(truth − t): truth = R·est + t.
        let est: Vec<[f64; 3]> = truth.iter().map(|p| (r.transpose() * (Vector3::from(*p) - t)).into()).collect();
        let (rr, tt) = rigid_alignment(&est, &truth).unwrap();
        assert!((rr - r).norm() < 1e-9 && (tt - t).norm() < 1e-9);
        let f = trajectory_figures(&est, &truth, Alignment::Rigid).unwrap();
        assert!(f.ate_rmse_m < 1e-9 && f.final_error_m < 1e-9);
        let g = trajectory_figures(&est, &truth, Alignment::None).unwrap();
        assert!(g.ate_rmse_m > 1.0);
    }

    #[test]
    fn percentiles_and_bad_input() {
        // The VO's time percentiles: index round((n−1)·q) of the sorted values.
        use vnav_common::stats::rounded_rank;
        assert_eq!(rounded_rank(&[5.0, 1.0, 3.0, 2.0, 4.0], 0.5), 3.0);
        assert_eq!(rounded_rank(&[5.0, 1.0, 3.0], 1.0), 5.0);
        assert!(rounded_rank(&[], 0.5).is_nan());
        assert!(trajectory_figures(&[[0.0; 3]], &[[0.0; 3]], Alignment::None).is_err());
        assert!(trajectory_figures(&[[0.0; 3]; 3], &[[0.0; 3]; 2], Alignment::None).is_err());
    }
}
