use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vnav_planner::*;

fn cfg() -> PlannerConfig {
    PlannerConfig::default()
}

/// Distance from point to the closed unit square of cell (ix, iy) (grid units).
fn point_square_dist(p: [f64; 2], ix: usize, iy: usize) -> f64 {
    let dx = (ix as f64 - p[0]).max(p[0] - (ix as f64 + 1.0)).max(0.0);
    let dy = (iy as f64 - p[1]).max(p[1] - (iy as f64 + 1.0)).max(0.0);
    dx.hypot(dy)
}

/// Independent check of a path: dense samples, every sample inside the map,
/// in a free cell, and at least the safety distance from every obstacle square.
fn assert_path_safe(map: &OccupancyGrid, path: &Path) {
    let res = map.resolution();
    let d_safe = map.safety_distance() / res;
    let mut obstacles = Vec::new();
    for iy in 0..map.height() {
        for ix in 0..map.width() {
            if matches!(map.base_cell((ix, iy)), Some(Cell::Occupied | Cell::Unknown)) {
                obstacles.push((ix, iy));
            }
        }
    }
    for w in path.waypoints.windows(2) {
        let a = map.world_to_grid([w[0].x, w[0].y]);
        let b = map.world_to_grid([w[1].x, w[1].y]);
        let n = ((a[0] - b[0]).hypot(a[1] - b[1]) * 50.0).ceil() as usize + 1;
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let p = [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t];
            assert!(p[0] >= 0.0 && p[1] >= 0.0 && p[0] <= map.width() as f64 && p[1] <= map.height() as f64);
            let c = (p[0].floor() as usize, p[1].floor() as usize);
            assert_eq!(map.cell(c), Some(Cell::Free), "sample {p:?} of {w:?} in a non-free cell");
            for &(ix, iy) in &obstacles {
                assert!(point_square_dist(p, ix, iy) >= d_safe - 1e-9, "sample {p:?} too close to obstacle {ix},{iy}");
            }
        }
    }
}

#[test]
fn empty_map_gives_the_straight_line() {
    let map = OccupancyGrid::new(20, 20, 1.0, [0.0, 0.0], 1.0).unwrap();
    let (s, g) = ([1.5, 2.5, -2.0], [17.25, 12.75, -2.0]);
    let straight = (15.75f64).hypot(10.25);
    for kind in [PlannerKind::Sa, PlannerKind::Optimal] {
        let p = plan(&map, s, g, kind, &cfg()).unwrap();
        assert!((p.length_m - straight).abs() < 1e-9, "{kind:?} {}", p.length_m);
        assert_eq!(p.waypoints.len(), 2);
        let psi = (10.25f64).atan2(15.75);
        assert!((p.waypoints[0].psi - psi).abs() < 1e-12 && (p.waypoints[1].psi - psi).abs() < 1e-12);
    }
}

/// A wall at x = 10 with a 5-cell opening (y = 3..=7). With the 1 m safety
/// ring only cells x = 9..=11, y = 4..=6 stay free in the opening, so the
/// shortest path over cell centres from (2.5, 1.5) to (17.5, 1.5) bends at
/// (9.5, 4.5) and (11.5, 4.5): L = √(7² + 3²) + 2 + √(6² + 3²).
fn wall_with_gap() -> OccupancyGrid {
    let mut rows = Vec::new();
    for y in (0..12).rev() {
        let row: String = (0..20).map(|x| if x == 10 && !(3..=7).contains(&y) { '#' } else { '.' }).collect();
        rows.push(row);
    }
    OccupancyGrid::from_ascii(&rows.join("\n"), 1.0, 1.0).unwrap()
}

#[test]
fn wall_with_gap_known_optimum() {
    let map = wall_with_gap();
    assert_eq!(map.cell((9, 3)), Some(Cell::Safety));
    assert_eq!(map.cell((9, 4)), Some(Cell::Free));
    assert_eq!(map.cell((10, 3)), Some(Cell::Safety));
    let optimum = 58f64.sqrt() + 2.0 + 45f64.sqrt();
    let (s, g) = ([2.5, 1.5, -1.0], [17.5, 1.5, -1.0]);
    let opt = plan(&map, s, g, PlannerKind::Optimal, &cfg()).unwrap();
    assert!(opt.length_m >= optimum - 1e-9 && opt.length_m <= optimum * 1.01, "theta* {}", opt.length_m);
    for seed in 0..5 {
        let mut c = cfg();
        c.sa.seed = seed;
        let p = plan(&map, s, g, PlannerKind::Sa, &c).unwrap();
        assert!(p.length_m >= optimum - 1e-9 && p.length_m <= optimum * 1.02, "sa {} vs {optimum}", p.length_m);
        assert_path_safe(&map, &p);
    }
}

#[test]
fn sa_is_deterministic_from_its_seed() {
    let map = wall_with_gap();
    let a = plan(&map, [2.5, 10.5, 0.0], [17.5, 1.5, 0.0], PlannerKind::Sa, &cfg()).unwrap();
    let b = plan(&map, [2.5, 10.5, 0.0], [17.5, 1.5, 0.0], PlannerKind::Sa, &cfg()).unwrap();
    assert_eq!(a.waypoints, b.waypoints);
    assert_eq!(a.sa_stats, b.sa_stats);
    let st = a.sa_stats.unwrap();
    // Eq. 5.1: T0·α^i >= t_final for i = 1..=i_f.
    assert_eq!(st.temperatures, ((0.01f64 / 5000.0).ln() / 0.85f64.ln()).floor() as usize);
    assert_eq!(st.iterations, st.temperatures * 25);
}

fn random_map(rng: &mut ChaCha8Rng, w: usize, h: usize) -> OccupancyGrid {
    let mut map = OccupancyGrid::new(w, h, 1.0, [0.0, 0.0], 1.0).unwrap();
    let n = rng.random_range(3..12);
    let mut cells = Vec::new();
    for _ in 0..n {
        let (x0, y0) = (rng.random_range(0..w), rng.random_range(0..h));
        let (rw, rh) = (rng.random_range(1..w / 3), rng.random_range(1..h / 3));
        for x in x0..(x0 + rw).min(w) {
            for y in y0..(y0 + rh).min(h) {
                cells.push((x, y));
            }
        }
    }
    map.add_occupied_cells(&cells);
    map
}

fn random_free(rng: &mut ChaCha8Rng, map: &OccupancyGrid) -> Option<[f64; 3]> {
    for _ in 0..200 {
        let p = [rng.random_range(0.0..map.width() as f64), rng.random_range(0.0..map.height() as f64)];
        if map.cell(map.world_to_cell(p)?) == Some(Cell::Free) {
            return Some([p[0], p[1], -1.5]);
        }
    }
    None
}

#[test]
fn sa_never_crosses_occupied_or_safety_cells_on_random_maps() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut ratios = Vec::new();
    let mut c = cfg();
    c.sa.iterations_per_temperature = 12; // keep the debug-build test fast
    for _ in 0..60 {
        let map = random_map(&mut rng, 30, 30);
        let (Some(s), Some(g)) = (random_free(&mut rng, &map), random_free(&mut rng, &map)) else { continue };
        let sa = plan(&map, s, g, PlannerKind::Sa, &c);
        let opt = plan(&map, s, g, PlannerKind::Optimal, &c);
        match (sa, opt) {
            (Ok(sa), Ok(opt)) => {
                assert_path_safe(&map, &sa);
                assert_path_safe(&map, &opt);
                let w0 = sa.waypoints[0];
                let wl = sa.waypoints.last().unwrap();
                assert_eq!([w0.x, w0.y, w0.z], s);
                assert_eq!([wl.x, wl.y, wl.z], g);
                ratios.push(sa.length_m / opt.length_m.max(1e-9));
            }
            (Err(PlanError::Unreachable { .. }), Err(PlanError::Unreachable { .. })) => {}
            (a, b) => panic!("planners disagree: {a:?} / {b:?}"),
        }
    }
    assert!(ratios.len() > 30);
    ratios.sort_by(f64::total_cmp);
    let median = ratios[ratios.len() / 2];
    let max = *ratios.last().unwrap();
    eprintln!("SA/Theta* over {} maps: median {median:.4}, max {max:.4}", ratios.len());
    assert!(median <= 1.02, "median ratio {median}");
    assert!(max <= 1.10, "max ratio {max}");
}

#[test]
fn blocked_and_unreachable_requests_are_errors() {
    let map = wall_with_gap();
    let e = plan(&map, [9.5, 3.5, 0.0], [17.5, 1.5, 0.0], PlannerKind::Sa, &cfg()).unwrap_err();
    assert!(matches!(e, PlanError::Blocked { which: "start", cell: Cell::Safety, .. }), "{e}");
    let e = plan(&map, [2.5, 1.5, 0.0], [10.5, 0.5, 0.0], PlannerKind::Optimal, &cfg()).unwrap_err();
    assert!(matches!(e, PlanError::Blocked { which: "goal", cell: Cell::Occupied, .. }), "{e}");
    let e = plan(&map, [-0.5, 1.5, 0.0], [10.5, 0.5, 0.0], PlannerKind::Sa, &cfg()).unwrap_err();
    assert!(matches!(e, PlanError::OutsideMap { which: "start", .. }), "{e}");
    // Close the gap: the far side is unreachable for both planners.
    let mut closed = map.clone();
    closed.add_occupied_cells(&[(10, 5)]);
    for kind in [PlannerKind::Sa, PlannerKind::Optimal] {
        let e = plan(&closed, [2.5, 1.5, 0.0], [17.5, 1.5, 0.0], kind, &cfg()).unwrap_err();
        assert!(matches!(e, PlanError::Unreachable { .. }), "{e}");
    }
    let mut bad = cfg();
    bad.sa.alpha = 1.5;
    assert!(matches!(plan(&map, [2.5, 1.5, 0.0], [17.5, 1.5, 0.0], PlannerKind::Sa, &bad), Err(PlanError::Config(_))));
}

#[test]
fn replanning_after_new_obstacles_takes_the_other_gap() {
    // Wall at x = 10 with openings around y = 5 and y = 15.
    let mut rows = Vec::new();
    for y in (0..21).rev() {
        let row: String =
            (0..20).map(|x| if x == 10 && !(3..=7).contains(&y) && !(13..=17).contains(&y) { '#' } else { '.' }).collect();
        rows.push(row);
    }
    let map = OccupancyGrid::from_ascii(&rows.join("\n"), 1.0, 1.0).unwrap();
    let mut planner = Planner::new(map, cfg()).unwrap();
    assert!(matches!(planner.replan([0.5, 0.5, 0.0]), Err(PlanError::NothingToReplan)));
    let first = planner.plan([2.5, 5.5, -1.0], [17.5, 5.5, -1.0], PlannerKind::Sa).unwrap();
    assert!((first.length_m - 15.0).abs() < 1e-9);
    // An obstacle detected in the lower opening.
    assert_eq!(planner.add_occupied_points(&[[10.5, 5.5]]), 1);
    let second = planner.replan([2.5, 5.5, -1.0]).unwrap();
    assert!(second.waypoints.iter().any(|w| w.y > 12.0), "must go through the upper gap");
    assert!(second.length_m > 20.0);
    assert_path_safe(planner.map(), &second);
}

#[test]
fn waypoint_heading_and_altitude() {
    let wps = to_waypoints(&[[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]], -1.0, -2.4);
    // First leg north (ψ = 0), second east (ψ = π/2); the start takes the first leg's.
    assert_eq!(wps[0].psi, 0.0);
    assert_eq!(wps[1].psi, 0.0);
    assert!((wps[2].psi - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    // z interpolated along length: 3 of 7 m at the corner.
    assert!((wps[1].z - (-1.0 - 1.4 * 3.0 / 7.0)).abs() < 1e-12);
    assert_eq!(wps[2].z, -2.4);
}

#[test]
fn safety_ring_depends_on_resolution() {
    let mut m = OccupancyGrid::new(11, 11, 1.0, [0.0, 0.0], 1.0).unwrap();
    m.add_occupied_cells(&[(5, 5)]);
    let count = |m: &OccupancyGrid| {
        (0..11).flat_map(|x| (0..11).map(move |y| (x, y))).filter(|&c| m.cell(c) == Some(Cell::Safety)).count()
    };
    assert_eq!(count(&m), 8);
    let mut half = OccupancyGrid::new(11, 11, 0.5, [0.0, 0.0], 1.0).unwrap();
    half.add_occupied_cells(&[(5, 5)]);
    assert_eq!(count(&half), 24); // |dx|, |dy| <= 2 cells (gap <= 0.71 m < 1 m), 3 cells is 1 m away
    assert_eq!(half.cell((7, 7)), Some(Cell::Safety));
    assert_eq!(half.cell((8, 5)), Some(Cell::Free));
}

#[test]
fn world_cell_conversion_respects_origin_and_resolution() {
    let m = OccupancyGrid::new(10, 8, 0.5, [-2.0, 3.0], 1.0).unwrap();
    assert_eq!(m.world_to_cell([-2.0, 3.0]), Some((0, 0)));
    assert_eq!(m.world_to_cell([-0.76, 4.26]), Some((2, 2)));
    assert_eq!(m.world_to_cell([-2.01, 3.0]), None);
    assert_eq!(m.world_to_cell([3.0, 3.0]), None); // x = 3 is the far edge (10 × 0.5 from -2)
    assert_eq!(m.cell_centre((2, 2)), [-0.75, 4.25]);
}

fn pgm(w: usize, h: usize, px: &[u8]) -> Vec<u8> {
    let mut v = format!("P5\n# test\n{w} {h}\n255\n").into_bytes();
    v.extend_from_slice(px);
    v
}

#[test]
fn parses_ros_yaml_and_pgm_with_row_zero_on_top() {
    let yaml = "image: m.pgm\nresolution: 0.5\norigin: [1.0, 2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n";
    // 3 × 2: top row: occupied, free, unknown; bottom row: free, free, occupied.
    let m = OccupancyGrid::from_yaml_and_pgm(yaml, &pgm(3, 2, &[0, 254, 205, 254, 254, 0]), 0.0).unwrap();
    assert_eq!((m.width(), m.height(), m.resolution(), m.origin()), (3, 2, 0.5, [1.0, 2.0]));
    assert_eq!(m.cell((0, 1)), Some(Cell::Occupied));
    assert_eq!(m.cell((1, 1)), Some(Cell::Free));
    assert_eq!(m.cell((2, 1)), Some(Cell::Unknown));
    assert_eq!(m.cell((2, 0)), Some(Cell::Occupied));
    assert_eq!(m.cell((0, 0)), Some(Cell::Free));
    // negate: 1 flips the meaning of the pixel values.
    let neg = yaml.replace("negate: 0", "negate: 1");
    let n = OccupancyGrid::from_yaml_and_pgm(&neg, &pgm(3, 2, &[0, 254, 205, 254, 254, 0]), 0.0).unwrap();
    assert_eq!(n.cell((0, 1)), Some(Cell::Free));
    assert_eq!(n.cell((1, 1)), Some(Cell::Occupied));
}

#[test]
fn map_round_trip_through_pgm_yaml() {
    let m = OccupancyGrid::from_ascii("..#..\n.?#..\n.....\n##...", 1.0, 1.0).unwrap();
    let (yaml, bytes) = m.to_pgm_yaml("round.pgm").unwrap();
    let back = OccupancyGrid::from_yaml_and_pgm(&yaml, &bytes, 1.0).unwrap();
    assert_eq!(back, m);
    assert!(yaml.contains("image: round.pgm"));

    let dir = std::env::temp_dir().join(format!("vnav-planner-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("round.yaml"), &yaml).unwrap();
    std::fs::write(dir.join("round.pgm"), &bytes).unwrap();
    let loaded = OccupancyGrid::load(dir.join("round.yaml"), 1.0).unwrap();
    assert_eq!(loaded, m);
    std::fs::remove_file(dir.join("round.pgm")).unwrap();
    let e = OccupancyGrid::load(dir.join("round.yaml"), 1.0).unwrap_err();
    assert!(matches!(e, MapError::Io { ref path, .. } if path.ends_with("round.pgm")), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_maps_are_clear_errors() {
    let good = "image: m.pgm\nresolution: 1.0\norigin: [0.0, 0.0, 0.0]\n";
    let px = pgm(2, 2, &[254; 4]);
    assert!(OccupancyGrid::from_yaml_and_pgm(good, &px, 1.0).is_ok());
    let e = OccupancyGrid::load("/nonexistent/vnav/map.yaml", 1.0).unwrap_err();
    assert!(matches!(e, MapError::Io { .. }));
    let e = OccupancyGrid::from_yaml_and_pgm("image: m.pgm\norigin: [0, 0, 0]\n", &px, 1.0).unwrap_err();
    assert!(matches!(e, MapError::Yaml(ref s) if s.contains("resolution")), "{e}");
    let e = OccupancyGrid::from_yaml_and_pgm(": : :\n- [", &px, 1.0).unwrap_err();
    assert!(matches!(e, MapError::Yaml(_)));
    let e = OccupancyGrid::from_yaml_and_pgm(&good.replace("1.0", "-1.0"), &px, 1.0).unwrap_err();
    assert!(matches!(e, MapError::Invalid(_)), "{e}");
    let e = OccupancyGrid::from_yaml_and_pgm(&format!("{good}mode: raw\n"), &px, 1.0).unwrap_err();
    assert!(matches!(e, MapError::Invalid(ref s) if s.contains("raw")));
    let e = OccupancyGrid::from_yaml_and_pgm(good, b"not an image at all", 1.0).unwrap_err();
    assert!(matches!(e, MapError::Image(_)), "{e}");
    let e = OccupancyGrid::from_yaml_and_pgm(good, &pgm(4, 4, &[254; 10]), 1.0).unwrap_err();
    assert!(
        matches!(e, MapError::SizeMismatch { width: 4, height: 4, expected_bytes: 16, actual_bytes: 10 }),
        "{e}"
    );
}

#[test]
fn supercover_blocks_corner_cutting() {
    // Two obstacles touching diagonally at a corner; no safety margin.
    let m = OccupancyGrid::from_ascii("...\n.#.\n..#", 1.0, 0.0).unwrap();
    // grid: (1,1) and (2,0) occupied. A segment through the corner (2,1)
    // between them touches both, so it is blocked.
    assert!(!m.segment_clear_grid([1.5, 0.5], [2.5, 1.5]));
    assert!(m.segment_clear_grid([0.5, 2.5], [2.5, 2.5]));
    // Running exactly along a grid line next to an obstacle touches it.
    assert!(!m.segment_clear_grid([0.0, 1.0], [3.0, 1.0]));
    assert!(!m.segment_clear_grid([0.0, 2.0], [2.9, 2.0]));
    assert!(m.segment_clear_grid([2.0, 2.0], [2.9, 2.0]));
    assert!(!m.segment_clear_grid([0.5, 2.5], [3.5, 2.5])); // leaves the map
}

/// Release-build measurement of SA's length ratio to Theta* and its planning time on
/// random 50 × 50 maps (run with
/// `cargo test --release -p vnav-planner -- --ignored --nocapture`).
#[test]
#[ignore]
fn measure_50x50() {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let (mut ratios, mut times) = (Vec::new(), Vec::new());
    while ratios.len() < 100 {
        let map = random_map(&mut rng, 50, 50);
        let (Some(s), Some(g)) = (random_free(&mut rng, &map), random_free(&mut rng, &map)) else { continue };
        let (Ok(sa), Ok(opt)) =
            (plan(&map, s, g, PlannerKind::Sa, &cfg()), plan(&map, s, g, PlannerKind::Optimal, &cfg()))
        else {
            continue;
        };
        ratios.push(sa.length_m / opt.length_m.max(1e-9));
        times.push(sa.planning_time.as_secs_f64() * 1e3);
    }
    ratios.sort_by(f64::total_cmp);
    times.sort_by(f64::total_cmp);
    let rank = vnav_common::stats::rounded_rank_sorted;
    eprintln!(
        "ratio min {:.4} median {:.4} max {:.4}; time p50 {:.1} ms p99 {:.1} ms",
        ratios[0],
        rank(&ratios, 0.5),
        ratios[99],
        rank(&times, 0.5),
        rank(&times, 0.99)
    );
}
