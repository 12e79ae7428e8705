//! Size expansion of the object of interest (Sec. 4.1.1-4.1.2): the growing
//! matches (Eq. 4.2), their convex hulls (Eq. 4.3) and areas (Eq. 4.4), the
//! ratios (Eq. 4.5-4.6), the collision state (Eq. 4.7), the outer points and
//! the collision-free zones (Eq. 4.8-4.9), and the "very close" test
//! (Sec. 5.3). Pure functions on points; image coordinates (x right, y down).

use serde::{Deserialize, Serialize};

use crate::roi::Roi;

/// A pixel position (full-image coordinates).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Point2 {
    pub x: f64,
    pub y: f64,
}

impl Point2 {
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }
}

/// A keypoint's position and size (diameter, px): the `(x, y, s)` of Eq. 4.1.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SizedPoint {
    pub x: f64,
    pub y: f64,
    pub size: f64,
}

impl SizedPoint {
    pub const fn new(x: f64, y: f64, size: f64) -> Self {
        Self { x, y, size }
    }
    pub fn point(&self) -> Point2 {
        Point2::new(self.x, self.y)
    }
}

/// A filtered match `mkp`: the keypoint in the earlier frame (`mkp_1`) and
/// in the current frame (`mkp_2`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct KeypointMatch {
    pub previous: SizedPoint,
    pub current: SizedPoint,
}

impl KeypointMatch {
    /// `Size(mkp_2) / Size(mkp_1)`, the term of Eq. 4.5.
    pub fn size_ratio(&self) -> f64 {
        self.current.size / self.previous.size
    }
}

/// Eq. 4.2: keep the matches whose keypoint size grew from the earlier to
/// the current frame.
pub fn growing_matches(matches: &[KeypointMatch]) -> Vec<KeypointMatch> {
    matches
        .iter()
        .copied()
        .filter(|m| m.previous.size > 0.0 && m.current.size > m.previous.size)
        .collect()
}

/// Eq. 4.3: the convex hull of the points (Andrew's monotone chain),
/// counter-clockwise in a y-up sense (clockwise on screen), starting at the
/// lowest-x point, without collinear vertices. Fewer than 3 distinct points
/// give those points.
pub fn convex_hull(points: &[Point2]) -> Vec<Point2> {
    let mut p: Vec<Point2> = points.iter().copied().filter(|q| q.x.is_finite() && q.y.is_finite()).collect();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: Point2, a: Point2, b: Point2| (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x);
    let mut hull: Vec<Point2> = Vec::with_capacity(2 * p.len());
    for &q in &p {
        while hull.len() >= 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0 {
            hull.pop();
        }
        hull.push(q);
    }
    let lower = hull.len() + 1;
    for &q in p.iter().rev().skip(1) {
        while hull.len() >= lower && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0 {
            hull.pop();
        }
        hull.push(q);
    }
    hull.pop();
    hull
}

/// Eq. 4.4: the area of a simple polygon by the shoelace formula,
/// `½|Σ (x_i·y_{i+1} − x_{i+1}·y_i)|` with the polygon closed back to its
/// first vertex. Fewer than 3 vertices have area 0.
pub fn shoelace_area(polygon: &[Point2]) -> f64 {
    if polygon.len() < 3 {
        return 0.0;
    }
    let n = polygon.len();
    let twice: f64 = (0..n)
        .map(|i| {
            let (a, b) = (polygon[i], polygon[(i + 1) % n]);
            a.x * b.y - b.x * a.y
        })
        .sum();
    0.5 * twice.abs()
}

/// How the keypoint-size ratios of the matches are averaged.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SizeAverage {
    /// Eq. 4.5 as written: the plain mean.
    Mean,
    /// Mean after dropping this fraction of the sorted ratios at each end
    /// (0 = mean, → 0.5 = median): robust to wrong matches.
    Trimmed(f64),
}

/// Eq. 4.5: `ratio(mkp) = 1/N Σ Size(mkp_2(i)) / Size(mkp_1(i))` (or its
/// trimmed mean). `None` without matches.
pub fn ratio_mkp(matches: &[KeypointMatch], average: SizeAverage) -> Option<f64> {
    let mut r: Vec<f64> = matches.iter().map(KeypointMatch::size_ratio).filter(|r| r.is_finite()).collect();
    if r.is_empty() {
        return None;
    }
    match average {
        SizeAverage::Mean => Some(r.iter().sum::<f64>() / r.len() as f64),
        SizeAverage::Trimmed(f) => {
            r.sort_by(f64::total_cmp);
            Some(trimmed_mean_sorted(&r, f))
        }
    }
}

/// Mean of a sorted slice after dropping `frac` of it at each end; the
/// median when that would leave nothing.
pub fn trimmed_mean_sorted(sorted: &[f64], frac: f64) -> f64 {
    let n = sorted.len();
    let cut = ((n as f64) * frac.clamp(0.0, 0.5)).floor() as usize;
    if 2 * cut >= n {
        return if n % 2 == 1 {
            sorted[n / 2]
        } else {
            0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
        };
    }
    let kept = &sorted[cut..n - cut];
    kept.iter().sum::<f64>() / kept.len() as f64
}

/// Eq. 4.6: `ratio(C) = Size(C_2) / Size(C_1)` of the two hulls' areas.
/// `None` when the earlier hull is degenerate (area ≤ 1 px²).
pub fn ratio_c(hull_previous: &[Point2], hull_current: &[Point2]) -> Option<f64> {
    let a1 = shoelace_area(hull_previous);
    (a1 > 1.0).then(|| shoelace_area(hull_current) / a1)
}

/// The ratio thresholds of Eq. 4.7 and Sec. 5.3.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Thresholds {
    /// Eq. 4.7: `ratio(mkp) ≥ mkp` …
    pub mkp: f64,
    /// … and `ratio(C) ≥ c` (1.2 and 1.7 in the seed).
    pub c: f64,
    /// Sec. 5.3: very close (hover) when `ratio(mkp) > very_close_mkp` …
    pub very_close_mkp: f64,
    /// … and `ratio(C) > very_close_c` (1.5 and 2 in the seed).
    pub very_close_c: f64,
}

impl Thresholds {
    /// The seed's empirical values (Eq. 4.7, Sec. 5.3).
    pub const SEED: Thresholds = Thresholds {
        mkp: 1.2,
        c: 1.7,
        very_close_mkp: 1.5,
        very_close_c: 2.0,
    };
}

impl Default for Thresholds {
    fn default() -> Self {
        Self::SEED
    }
}

/// Eq. 4.7: the collision state.
pub fn collision_state(ratio_mkp: f64, ratio_c: f64, t: &Thresholds) -> bool {
    ratio_mkp >= t.mkp && ratio_c >= t.c
}

/// Sec. 5.3: the obstacle is very close (< 50 cm in the seed): hover.
pub fn very_close(ratio_mkp: f64, ratio_c: f64, t: &Thresholds) -> bool {
    ratio_mkp > t.very_close_mkp && ratio_c > t.very_close_c
}

/// The extreme outer points of the obstacle (Fig. 4.10): minimum x (`left`),
/// maximum x (`right`), minimum y (`up`), maximum y (`down`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OuterPoints {
    pub left: Point2,
    pub right: Point2,
    pub up: Point2,
    pub down: Point2,
}

/// `P_l, P_r, P_u, P_d` of the points (a hull or any set). `None` if empty.
pub fn outer_points(points: &[Point2]) -> Option<OuterPoints> {
    let first = *points.first()?;
    let mut o = OuterPoints {
        left: first,
        right: first,
        up: first,
        down: first,
    };
    for &p in &points[1..] {
        if p.x < o.left.x {
            o.left = p;
        }
        if p.x > o.right.x {
            o.right = p;
        }
        if p.y < o.up.y {
            o.up = p;
        }
        if p.y > o.down.y {
            o.down = p;
        }
    }
    Some(o)
}

/// An axis-aligned rectangle in full-image pixels (`x0 ≤ x1`, `y0 ≤ y1`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rect {
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
}

impl Rect {
    pub fn width(&self) -> f64 {
        self.x1 - self.x0
    }
    pub fn height(&self) -> f64 {
        self.y1 - self.y0
    }
}

/// The collision-free zones τ (Eq. 4.8-4.9): four rectangles around the
/// obstacle inside the ROI, and their sizes (`τ_l`, `τ_r` are widths,
/// `τ_u`, `τ_d` heights, pixels).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FreeZones {
    pub left: Rect,
    pub right: Rect,
    pub up: Rect,
    pub down: Rect,
    pub tau_l: f64,
    pub tau_r: f64,
    pub tau_u: f64,
    pub tau_d: f64,
}

/// Eq. 4.9: Zone_L spans the ROI's left edge to `P_l.x`, Zone_R `P_r.x` to
/// its right edge, both between `P_u.y` and `P_d.y`; Zone_U spans the ROI's
/// top to `P_u.y`, Zone_D `P_d.y` to its bottom, both between `P_l.x` and
/// `P_r.x`. The seed's 0 and `ROI_w`/`ROI_h` are the ROI's edges, here in
/// full-image coordinates. Outer points outside the ROI (the obstacle
/// overflowing it) clamp the zone to zero size.
pub fn free_zones(o: &OuterPoints, roi: &Roi) -> FreeZones {
    let (rx0, ry0, rx1, ry1) = (roi.x as f64, roi.y as f64, roi.x_end() as f64, roi.y_end() as f64);
    let cx = |x: f64| x.clamp(rx0, rx1);
    let cy = |y: f64| y.clamp(ry0, ry1);
    let (l, r, u, d) = (cx(o.left.x), cx(o.right.x), cy(o.up.y), cy(o.down.y));
    let left = Rect { x0: rx0, y0: u, x1: l, y1: d };
    let right = Rect { x0: r, y0: u, x1: rx1, y1: d };
    let up = Rect { x0: l, y0: ry0, x1: r, y1: u };
    let down = Rect { x0: l, y0: d, x1: r, y1: ry1 };
    FreeZones {
        left,
        right,
        up,
        down,
        tau_l: left.width(),
        tau_r: right.width(),
        tau_u: up.height(),
        tau_d: down.height(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(x: f64, y: f64) -> Point2 {
        Point2::new(x, y)
    }

    #[test]
    fn shoelace_known_areas() {
        assert_eq!(shoelace_area(&[p(0.0, 0.0), p(4.0, 0.0), p(4.0, 3.0), p(0.0, 3.0)]), 12.0);
        // Orientation does not matter.
        assert_eq!(shoelace_area(&[p(0.0, 0.0), p(0.0, 3.0), p(4.0, 3.0), p(4.0, 0.0)]), 12.0);
        // Right triangle with legs 6 and 5: 15.
        assert_eq!(shoelace_area(&[p(1.0, 1.0), p(7.0, 1.0), p(1.0, 6.0)]), 15.0);
        // A non-convex L-shape: 3×3 square minus a 2×2 corner = 5.
        let l = [p(0.0, 0.0), p(3.0, 0.0), p(3.0, 1.0), p(1.0, 1.0), p(1.0, 3.0), p(0.0, 3.0)];
        assert_eq!(shoelace_area(&l), 5.0);
        // Regular hexagon of circumradius 2: 3√3/2 · 4.
        let hex: Vec<Point2> = (0..6)
            .map(|i| i as f64 * std::f64::consts::PI / 3.0)
            .map(|a| p(2.0 * a.cos(), 2.0 * a.sin()))
            .collect();
        assert!((shoelace_area(&hex) - 6.0 * 3f64.sqrt()).abs() < 1e-12);
        assert_eq!(shoelace_area(&[p(0.0, 0.0), p(1.0, 1.0)]), 0.0);
    }

    #[test]
    fn hull_drops_interior_and_collinear_points() {
        let pts = [
            p(0.0, 0.0),
            p(10.0, 0.0),
            p(5.0, 0.0),
            p(10.0, 10.0),
            p(0.0, 10.0),
            p(5.0, 5.0),
            p(3.0, 7.0),
            p(0.0, 5.0),
            p(10.0, 10.0),
        ];
        let h = convex_hull(&pts);
        assert_eq!(h.len(), 4, "{h:?}");
        for c in [p(0.0, 0.0), p(10.0, 0.0), p(10.0, 10.0), p(0.0, 10.0)] {
            assert!(h.contains(&c));
        }
        assert_eq!(shoelace_area(&h), 100.0);
        assert_eq!(convex_hull(&[p(1.0, 1.0), p(1.0, 1.0)]).len(), 1);
    }

    #[test]
    fn ratios_of_a_known_expansion() {
        // Five keypoints on a 20×10 rectangle plus its centre, scaled by 1.5
        // about (100, 50); sizes grow 4 → 6 (ratio 1.5) except one 4 → 5.
        let prev = [p(90.0, 45.0), p(110.0, 45.0), p(110.0, 55.0), p(90.0, 55.0), p(100.0, 50.0)];
        let m: Vec<KeypointMatch> = prev
            .iter()
            .enumerate()
            .map(|(i, q)| KeypointMatch {
                previous: SizedPoint::new(q.x, q.y, 4.0),
                current: SizedPoint::new(100.0 + 1.5 * (q.x - 100.0), 50.0 + 1.5 * (q.y - 50.0), if i == 4 { 5.0 } else { 6.0 }),
            })
            .collect();
        // Eq. 4.5: (4·1.5 + 1.25)/5 = 1.45.
        assert!((ratio_mkp(&m, SizeAverage::Mean).unwrap() - 1.45).abs() < 1e-12);
        // Trimmed 20 %: drops 1.25 and one 1.5 → 1.5.
        assert!((ratio_mkp(&m, SizeAverage::Trimmed(0.2)).unwrap() - 1.5).abs() < 1e-12);
        let h1 = convex_hull(&m.iter().map(|k| k.previous.point()).collect::<Vec<_>>());
        let h2 = convex_hull(&m.iter().map(|k| k.current.point()).collect::<Vec<_>>());
        assert_eq!(shoelace_area(&h1), 200.0);
        assert_eq!(shoelace_area(&h2), 450.0);
        // Eq. 4.6: 1.5² = 2.25; Eq. 4.7 fires, and so does very-close (1.45 < 1.5 does not).
        let rc = ratio_c(&h1, &h2).unwrap();
        assert!((rc - 2.25).abs() < 1e-12);
        assert!(collision_state(1.45, rc, &Thresholds::SEED));
        assert!(!very_close(1.45, rc, &Thresholds::SEED));
        assert!(very_close(1.5001, 2.01, &Thresholds::SEED));
        assert!(!collision_state(1.19, 2.0, &Thresholds::SEED));
        assert!(!collision_state(1.3, 1.69, &Thresholds::SEED));
    }

    #[test]
    fn growing_filter_eq_4_2() {
        let k = |s1: f64, s2: f64| KeypointMatch {
            previous: SizedPoint::new(0.0, 0.0, s1),
            current: SizedPoint::new(0.0, 0.0, s2),
        };
        let g = growing_matches(&[k(2.0, 3.0), k(3.0, 3.0), k(3.0, 2.0), k(0.0, 1.0), k(1.0, 1.1)]);
        assert_eq!(g.len(), 2);
        assert_eq!(g[1].current.size, 1.1);
    }

    #[test]
    fn free_zones_of_a_known_placement() {
        // ROI 100..300 × 50..200; obstacle hull spanning x 150..220, y 80..170.
        let roi = Roi {
            x: 100,
            y: 50,
            width: 200,
            height: 150,
        };
        let hull = convex_hull(&[p(150.0, 120.0), p(220.0, 100.0), p(180.0, 80.0), p(190.0, 170.0), p(170.0, 130.0)]);
        let o = outer_points(&hull).unwrap();
        assert_eq!(
            (o.left, o.right, o.up, o.down),
            (p(150.0, 120.0), p(220.0, 100.0), p(180.0, 80.0), p(190.0, 170.0))
        );
        let z = free_zones(&o, &roi);
        assert_eq!((z.tau_l, z.tau_r, z.tau_u, z.tau_d), (50.0, 80.0, 30.0, 30.0));
        assert_eq!(
            z.left,
            Rect {
                x0: 100.0,
                y0: 80.0,
                x1: 150.0,
                y1: 170.0
            }
        );
        assert_eq!(
            z.right,
            Rect {
                x0: 220.0,
                y0: 80.0,
                x1: 300.0,
                y1: 170.0
            }
        );
        assert_eq!(
            z.up,
            Rect {
                x0: 150.0,
                y0: 50.0,
                x1: 220.0,
                y1: 80.0
            }
        );
        assert_eq!(
            z.down,
            Rect {
                x0: 150.0,
                y0: 170.0,
                x1: 220.0,
                y1: 200.0
            }
        );
        // An obstacle overflowing the ROI on the left leaves no left zone.
        let o2 = OuterPoints { left: p(90.0, 100.0), ..o };
        assert_eq!(free_zones(&o2, &roi).tau_l, 0.0);
    }
}
