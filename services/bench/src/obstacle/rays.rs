//! Ray geometry: which pixels of a frame see the obstacle, through the lens model it was
//! rendered with, and how the free zones of a detection (Algorithm 7) lead past it.

use nalgebra::Vector3;
use vnav_obstacle::{Detection, Rect};
use vnav_sim::render::{CameraPose, Obstacle, PinholeCamera, obstacle::Shape};

/// Whether a world ray `origin + t·dir` (t > 5 cm) hits one of the obstacle's
/// rendered parts: the truth the free zones are judged against, taken from the
/// very shapes the frontal camera draws (cuboid sides, the tree's trunk and
/// crown, pillar caps), not from a bounding box.
pub(super) fn ray_hits(o: &Obstacle, origin: &Vector3<f64>, dir: &Vector3<f64>) -> bool {
    pub(super) const NEAR: f64 = 0.05;
    // Smallest root > NEAR of a·t² + b·t + c = 0 (both roots, for the caller's range test).
    let roots = |a: f64, b: f64, c: f64| -> [Option<f64>; 2] {
        let disc = b * b - 4.0 * a * c;
        if a.abs() < 1e-12 || disc < 0.0 {
            return [None, None];
        }
        let q = disc.sqrt();
        let ok = |t: f64| (t > NEAR).then_some(t);
        [ok((-b - q) / (2.0 * a)), ok((-b + q) / (2.0 * a))]
    };
    o.parts.iter().any(|part| match part.shape {
        Shape::Quad { centre, eu, ev, half_u, half_v, normal, .. } => {
            let den = normal.dot(dir);
            if den.abs() < 1e-12 {
                return false;
            }
            let t = normal.dot(&(centre - origin)) / den;
            let p = origin + dir * t - centre;
            t > NEAR && p.dot(&eu).abs() <= half_u && p.dot(&ev).abs() <= half_v
        }
        Shape::Cylinder { centre_ne, radius, z_top, z_bottom } => {
            let (ox, oy) = (origin.x - centre_ne[0], origin.y - centre_ne[1]);
            roots(dir.x * dir.x + dir.y * dir.y, 2.0 * (ox * dir.x + oy * dir.y), ox * ox + oy * oy - radius * radius)
                .into_iter()
                .flatten()
                .any(|t| (z_top..=z_bottom).contains(&(origin.z + t * dir.z)))
        }
        Shape::Disk { centre, radius } => {
            if dir.z.abs() < 1e-12 {
                return false;
            }
            let t = (centre.z - origin.z) / dir.z;
            let p = origin + dir * t - centre;
            t > NEAR && p.x * p.x + p.y * p.y <= radius * radius
        }
        Shape::Ellipsoid { centre, radii } => {
            let (oc, d) = ((origin - centre).component_div(&radii), dir.component_div(&radii));
            roots(d.dot(&d), 2.0 * oc.dot(&d), oc.dot(&oc) - 1.0).into_iter().any(|t| t.is_some())
        }
    })
}

/// Fraction of a full-image rectangle's pixels (sampled every 2 px) whose
/// ray, through the lens model the frame was rendered with (barrel
/// distortion included), hits the obstacle. `None` for an empty rectangle.
pub(super) fn covered_fraction(model: &PinholeCamera, pose: &CameraPose, o: &Obstacle, rect: &Rect) -> Option<f64> {
    let (mut n, mut hit) = (0usize, 0usize);
    let mut v = rect.y0 + 1.0;
    while v < rect.y1 {
        let mut u = rect.x0 + 1.0;
        while u < rect.x1 {
            if let Some((x, y)) = model.pixel_to_normalised(u, v) {
                n += 1;
                let dir = pose.world_from_camera * Vector3::new(x, y, 1.0);
                hit += usize::from(ray_hits(o, &pose.position, &dir));
            }
            u += 2.0;
        }
        v += 2.0;
    }
    (n > 0).then(|| hit as f64 / n as f64)
}

/// How the free zones of the first detection lead past the obstacle, each
/// for the zone Algorithm 7 picks (process 1: the wider of τ_l, τ_r; process
/// 2: the wider of τ_u, τ_d; the next waypoint straight ahead, so ties go
/// left / down as in the controller's `choose_lateral` / `choose_vertical`):
/// - `clears`: the zone is non-empty and under 10 % of it sees the obstacle
///   (the hull of keypoints lies inside the obstacle's outline, so a thin
///   strip of it is expected at the zone's inner edge);
/// - `passable`: the obstacle ends inside the ROI on that side, i.e. the
///   zone's outer 8 px strip at the ROI's edge is non-empty and under 10 % of
///   it sees the obstacle: steering that way leads past it even when the
///   hull did not reach the outline.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct ZoneTruth {
    pub(super) clears: (bool, bool),
    pub(super) passable: (bool, bool),
}

pub(super) fn zone_truth(d: &Detection, model: &PinholeCamera, pose: &CameraPose, o: &Obstacle) -> Option<ZoneTruth> {
    pub(super) const STRIP: f64 = 8.0;
    let z = d.free_zones?;
    let free = |r: Rect| covered_fraction(model, pose, o, &r).is_some_and(|f| f < 0.1);
    // The picked zone and its outer strip.
    let pick = |a: (f64, Rect, Rect), b: (f64, Rect, Rect)| -> (bool, bool) {
        let (tau, rect, strip) = if b.0 > a.0 { b } else { a };
        (tau > 0.0 && free(rect), tau > 0.0 && free(strip))
    };
    let (l, r, u, dn) = (z.left, z.right, z.up, z.down);
    let lat = pick(
        (z.tau_l, l, Rect { x1: (l.x0 + STRIP).min(l.x1), ..l }),
        (z.tau_r, r, Rect { x0: (r.x1 - STRIP).max(r.x0), ..r }),
    );
    let vert = pick(
        (z.tau_d, dn, Rect { y0: (dn.y1 - STRIP).max(dn.y0), ..dn }),
        (z.tau_u, u, Rect { y1: (u.y0 + STRIP).min(u.y1), ..u }),
    );
    Some(ZoneTruth { clears: (lat.0, vert.0), passable: (lat.1, vert.1) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::obstacle::worker::Worker;
    use vnav_sim::render::{BodyPose, Surface};

    fn flat() -> Surface {
        Surface::Flat { rgb: [128, 128, 128] }
    }

    /// The free-zone truth against hand geometry: a 1 m panel 2 m ahead seen
    /// through the distorted lens.
    #[test]
    fn covered_fraction_follows_the_projected_outline() {
        let w = Worker::new(1).unwrap();
        let model = w.cam.model();
        let pose = w.cam.camera_pose(&BodyPose::from_euler(Vector3::new(0.0, 0.0, -1.2), 0.0, 0.0, 0.0));
        let panel = Obstacle::panel(Vector3::new(2.0, 0.3, 0.0), 0.0, 1.0, 3.0, flat());
        // The panel's left and right edges at camera height, in distorted pixels.
        let (ul, v) = model.project_world(&pose, &Vector3::new(2.0, -0.2, -1.2)).unwrap();
        let (ur, _) = model.project_world(&pose, &Vector3::new(2.0, 0.8, -1.2)).unwrap();
        assert!(ul < ur && ur - ul > 100.0, "{ul} {ur}");
        let rect = |x0: f64, x1: f64| Rect { x0, y0: v - 10.0, x1, y1: v + 10.0 };
        let f = |r: Rect| covered_fraction(model, &pose, &panel, &r).unwrap();
        assert_eq!(f(rect(ul + 2.0, ur - 2.0)), 1.0);
        assert_eq!(f(rect(ur + 2.0, ur + 40.0)), 0.0);
        assert_eq!(f(rect(ul - 40.0, ul - 2.0)), 0.0);
        let half = f(rect(ul - 50.0, ul + 50.0));
        assert!((half - 0.5).abs() < 0.05, "{half}");
        // An empty rectangle has no fraction.
        assert!(covered_fraction(model, &pose, &panel, &rect(ul, ul)).is_none());
    }

    #[test]
    fn rays_hit_cuboid_sides_tree_crowns_not_beside_trunks() {
        let o = Vector3::new(0.0, 0.0, -1.0);
        // A box 2-3 m north, east 1-2 m: a ray to its west side hits it.
        let b = Obstacle::cuboid(Vector3::new(2.5, 1.5, 0.0), 0.0, 1.0, 1.0, 2.0, flat());
        assert!(ray_hits(&b, &o, &Vector3::new(2.5, 1.2, 0.0)));
        assert!(!ray_hits(&b, &o, &Vector3::new(2.5, 0.5, 0.0)));
        // Tree 3 m north, crown radius 1, crown from 2 m up (height 3, half height 0.9).
        let t = Obstacle::tree(Vector3::new(3.0, 0.0, 0.0), 3.0, 0.1, 1.0, flat(), flat());
        assert!(!ray_hits(&t, &o, &Vector3::new(3.0, 0.5, 0.0)), "beside the trunk under the crown");
        assert!(ray_hits(&t, &o, &Vector3::new(3.0, 0.0, 0.0)), "the trunk");
        assert!(ray_hits(&t, &o, &Vector3::new(3.0, 0.5, -1.1)), "the crown");
        // Behind the camera does not count.
        assert!(!ray_hits(&t, &o, &Vector3::new(-3.0, 0.0, 0.0)));
    }
}
