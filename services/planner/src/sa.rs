//! Simulated annealing path planner (Sec. 5.1.1, Eq. 5.1-5.3).
//!
//! A solution is a polyline from the start point to the goal point whose
//! interior vertices are cell centres; it is feasible when no segment touches
//! a non-free cell (supercover test of [`OccupancyGrid::segment_clear_grid`]).
//!
//! - Initial solution: a random feasible path: a random via cell joined to
//!   the start and to the goal by walking down the shortest-distance fields
//!   (random among equally short moves). It reaches the goal by construction,
//!   so it is never stuck in a dead end (the seed's feasibility check).
//! - Each iteration picks one of four neighbour operators at random:
//!   **elitism** (a mutation of the best solution found so far), **random**
//!   (a fresh random feasible path), **crossover** (head of the current path
//!   joined to the tail of the elite, or of a random path, where the joining
//!   segment is in line of sight) and **mutation** (move one vertex to a
//!   nearby cell centre or insert one near a segment). Every neighbour is
//!   pulled taut (vertices whose neighbours see each other are dropped), the
//!   line-of-sight smoothing that lets SA reach any-angle lengths.
//! - Geometric cooling T = T0·α^i (Eq. 5.1), T0 = 5000, α = 0.85, from i = 1
//!   until T < `t_final`, `iterations_per_temperature` neighbours at each T.
//! - Acceptance (Eq. 5.2): a shorter neighbour always; a longer one with
//!   probability p = exp(-(NL-CL)/T) (Metropolis, default) or, with
//!   [`Acceptance::Threshold`], only when p exceeds the threshold (the seed's
//!   "greater than 85 %" reading).
//! - Objective (Eq. 5.3): total length L = Σ d_ij in metres.
//! - The best solution seen is kept and, at the end, polished by a greedy
//!   vertex descent (each vertex tried at the 8 neighbouring centres while
//!   that shortens the path): the greedy end of the annealing made explicit.

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::grid::{NEIGHBOURS, Problem, dist, polyline_length};

/// How a longer neighbour is accepted (Eq. 5.2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Acceptance {
    /// Accept when a uniform draw is below p.
    Metropolis,
    /// Accept when p is above this value (seed: 0.85).
    Threshold(f64),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SaConfig {
    /// Initial temperature T0 (Eq. 5.1): 5000.
    pub t0: f64,
    /// Geometric cooling coefficient α (Eq. 5.1): 0.85.
    pub alpha: f64,
    /// Final temperature, where SA has become greedy (metres of length).
    pub t_final: f64,
    /// Neighbours tried at each temperature.
    pub iterations_per_temperature: usize,
    pub acceptance: Acceptance,
    /// Largest vertex move of the mutation operator, in cells.
    pub mutation_radius_cells: usize,
    /// Run the final greedy vertex descent on the best solution.
    pub polish: bool,
    /// Seed of the ChaCha8 generator: same seed, same map → same path.
    pub seed: u64,
}

impl Default for SaConfig {
    fn default() -> Self {
        Self {
            t0: 5000.0,
            alpha: 0.85,
            t_final: 0.01,
            iterations_per_temperature: 25,
            acceptance: Acceptance::Metropolis,
            mutation_radius_cells: 3,
            polish: true,
            seed: 0x5A5A_2024,
        }
    }
}

impl SaConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.t0.is_finite() && self.t0 > 0.0) {
            return Err(format!("t0 must be > 0, got {}", self.t0));
        }
        if !(self.alpha > 0.0 && self.alpha < 1.0) {
            return Err(format!("alpha must be in (0, 1), got {}", self.alpha));
        }
        if !(self.t_final > 0.0 && self.t_final < self.t0) {
            return Err(format!("t_final must be in (0, t0), got {}", self.t_final));
        }
        if self.iterations_per_temperature == 0 {
            return Err("iterations_per_temperature must be >= 1".into());
        }
        if self.mutation_radius_cells == 0 {
            return Err("mutation_radius_cells must be >= 1".into());
        }
        if let Acceptance::Threshold(t) = self.acceptance
            && !(0.0..=1.0).contains(&t)
        {
            return Err(format!("acceptance threshold must be in [0, 1], got {t}"));
        }
        Ok(())
    }

    /// Number of temperatures i = 1..=i_f with T0·α^i >= t_final.
    pub fn temperatures(&self) -> usize {
        ((self.t_final / self.t0).ln() / self.alpha.ln()).floor().max(1.0) as usize
    }
}

/// Counters of one SA run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct SaStats {
    pub iterations: usize,
    pub temperatures: usize,
    pub accepted_better: usize,
    pub accepted_worse: usize,
    /// Length (metres) of the random initial solution.
    pub initial_length_m: f64,
}

/// The operator of one iteration (Sec. 5.1.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Operator {
    Elitism,
    Random,
    Crossover,
    Mutation,
}

struct Annealer<'a, 'p> {
    p: &'a Problem<'p>,
    rng: ChaCha8Rng,
    from_start: Vec<f64>,
    from_goal: Vec<f64>,
    /// Cells reachable from both ends: the via-cell pool of random paths.
    via: Vec<usize>,
    radius: i64,
}

/// Run SA; `None` when the goal cannot be reached. Returns the polyline in
/// grid coordinates and the counters.
pub(crate) fn anneal(p: &Problem, cfg: &SaConfig) -> Option<(Vec<[f64; 2]>, SaStats)> {
    let res = p.grid.resolution();
    if p.start_cell == p.goal_cell {
        return Some((vec![p.start, p.goal], SaStats { initial_length_m: dist(p.start, p.goal) * res, ..Default::default() }));
    }
    let from_start = p.distance_field(p.start_cell);
    if !from_start[p.idx(p.goal_cell)].is_finite() {
        return None;
    }
    let from_goal = p.distance_field(p.goal_cell);
    let via = (0..from_start.len()).filter(|&i| from_start[i].is_finite() && from_goal[i].is_finite()).collect();
    let mut a = Annealer {
        p,
        rng: ChaCha8Rng::seed_from_u64(cfg.seed),
        from_start,
        from_goal,
        via,
        radius: cfg.mutation_radius_cells as i64,
    };

    let mut current = a.random_path();
    let mut cl = polyline_length(&current);
    let mut best = current.clone();
    let mut bl = cl;
    let mut stats = SaStats { initial_length_m: cl * res, ..Default::default() };
    let n_temps = cfg.temperatures();
    stats.temperatures = n_temps;
    for i in 1..=n_temps {
        let t = cfg.t0 * cfg.alpha.powi(i as i32); // Eq. 5.1
        for _ in 0..cfg.iterations_per_temperature {
            stats.iterations += 1;
            let op = match a.rng.random_range(0..4) {
                0 => Operator::Elitism,
                1 => Operator::Random,
                2 => Operator::Crossover,
                _ => Operator::Mutation,
            };
            let Some(neighbour) = a.neighbour(op, &current, &best) else { continue };
            let nl = polyline_length(&neighbour);
            let accept = if nl < cl {
                stats.accepted_better += 1;
                true
            } else {
                // Eq. 5.2, lengths in metres.
                let pr = (-(nl - cl) * res / t).exp();
                let ok = match cfg.acceptance {
                    Acceptance::Metropolis => a.rng.random::<f64>() < pr,
                    Acceptance::Threshold(th) => pr > th,
                };
                if ok {
                    stats.accepted_worse += 1;
                }
                ok
            };
            if accept {
                current = neighbour;
                cl = nl;
                if cl < bl {
                    best.clone_from(&current);
                    bl = cl;
                }
            }
        }
    }
    if cfg.polish {
        best = a.polish(best);
    }
    Some((best, stats))
}

impl Annealer<'_, '_> {
    fn centre(c: (i64, i64)) -> [f64; 2] {
        [c.0 as f64 + 0.5, c.1 as f64 + 0.5]
    }

    /// Walk from `c` down `field` to its zero, random among equally short moves.
    fn descend(&mut self, mut c: (i64, i64), field_is_goal: bool, out: &mut Vec<(i64, i64)>) {
        let p = self.p;
        let cap = p.grid.width() * p.grid.height();
        for _ in 0..cap {
            let field = if field_is_goal { &self.from_goal } else { &self.from_start };
            let d = field[p.idx(c)];
            if d == 0.0 {
                return;
            }
            let mut choices = [(0i64, 0i64); 8];
            let mut n = 0;
            for &m in &NEIGHBOURS {
                if !p.can_move(c, m) {
                    continue;
                }
                let step = if m.0 != 0 && m.1 != 0 { std::f64::consts::SQRT_2 } else { 1.0 };
                let nc = (c.0 + m.0, c.1 + m.1);
                if (field[p.idx(nc)] + step - d).abs() < 1e-6 {
                    choices[n] = nc;
                    n += 1;
                }
            }
            if n == 0 {
                return; // cannot happen on an exact field; stop rather than loop
            }
            c = choices[self.rng.random_range(0..n)];
            out.push(c);
        }
    }

    /// A random feasible path through a random via cell, pulled taut.
    fn random_path(&mut self) -> Vec<[f64; 2]> {
        let p = self.p;
        let m = p.cell_of(self.via[self.rng.random_range(0..self.via.len())]);
        let mut back = vec![m];
        self.descend(m, false, &mut back);
        back.reverse(); // start_cell .. m
        self.descend(m, true, &mut back); // .. goal_cell
        let mut path = Vec::with_capacity(back.len() + 2);
        path.push(p.start);
        path.extend(back.into_iter().map(Self::centre));
        path.push(p.goal);
        self.pull(&path)
    }

    fn neighbour(&mut self, op: Operator, current: &[[f64; 2]], best: &[[f64; 2]]) -> Option<Vec<[f64; 2]>> {
        let child = match op {
            Operator::Elitism => self.mutate(best).unwrap_or_else(|| best.to_vec()),
            Operator::Random => self.random_path(),
            Operator::Crossover => {
                let partner = if current == best { self.random_path() } else { best.to_vec() };
                self.crossover(current, &partner)?
            }
            Operator::Mutation => self.mutate(current)?,
        };
        Some(self.pull(&child))
    }

    /// Head of `a` up to vertex i joined to the tail of `b` from vertex j.
    fn crossover(&mut self, a: &[[f64; 2]], b: &[[f64; 2]]) -> Option<Vec<[f64; 2]>> {
        for _ in 0..8 {
            let (x, y) = if self.rng.random_bool(0.5) { (a, b) } else { (b, a) };
            let i = self.rng.random_range(0..x.len() - 1);
            let j = self.rng.random_range(1..y.len());
            if self.p.clear(x[i], y[j]) {
                let mut c = x[..=i].to_vec();
                c.extend_from_slice(&y[j..]);
                return Some(c);
            }
        }
        None
    }

    /// Move one interior vertex to a nearby centre, or insert a vertex near
    /// a segment; both new segments must be feasible.
    fn mutate(&mut self, path: &[[f64; 2]]) -> Option<Vec<[f64; 2]>> {
        let r = self.radius;
        for _ in 0..8 {
            let dx = self.rng.random_range(-r..=r);
            let dy = self.rng.random_range(-r..=r);
            if path.len() > 2 && self.rng.random_bool(0.6) {
                let k = self.rng.random_range(1..path.len() - 1);
                let c = (path[k][0].floor() as i64 + dx, path[k][1].floor() as i64 + dy);
                if (dx, dy) == (0, 0) || !self.p.grid.is_free(c.0, c.1) {
                    continue;
                }
                let v = Self::centre(c);
                if self.p.clear(path[k - 1], v) && self.p.clear(v, path[k + 1]) {
                    let mut out = path.to_vec();
                    out[k] = v;
                    return Some(out);
                }
            } else {
                let k = self.rng.random_range(0..path.len() - 1);
                let mid = [(path[k][0] + path[k + 1][0]) / 2.0, (path[k][1] + path[k + 1][1]) / 2.0];
                let c = (mid[0].floor() as i64 + dx, mid[1].floor() as i64 + dy);
                if !self.p.grid.is_free(c.0, c.1) {
                    continue;
                }
                let v = Self::centre(c);
                if self.p.clear(path[k], v) && self.p.clear(v, path[k + 1]) {
                    let mut out = path.to_vec();
                    out.insert(k + 1, v);
                    return Some(out);
                }
            }
        }
        None
    }

    /// Line-of-sight smoothing: drop every vertex the path can go around.
    /// Keeps feasibility: a kept segment is either original or was checked.
    fn pull(&self, path: &[[f64; 2]]) -> Vec<[f64; 2]> {
        if path.len() <= 2 {
            return path.to_vec();
        }
        let mut out = vec![path[0]];
        let mut anchor = path[0];
        for i in 1..path.len() - 1 {
            if !self.p.clear(anchor, path[i + 1]) {
                out.push(path[i]);
                anchor = path[i];
            }
        }
        out.push(path[path.len() - 1]);
        out
    }

    /// Greedy vertex descent on the final solution.
    fn polish(&self, mut path: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
        for _ in 0..64 {
            let mut improved = false;
            for k in 1..path.len().saturating_sub(1) {
                let here = dist(path[k - 1], path[k]) + dist(path[k], path[k + 1]);
                let c0 = (path[k][0].floor() as i64, path[k][1].floor() as i64);
                let mut best = (here, path[k]);
                for &m in &NEIGHBOURS {
                    let c = (c0.0 + m.0, c0.1 + m.1);
                    if !self.p.grid.is_free(c.0, c.1) {
                        continue;
                    }
                    let v = Self::centre(c);
                    let l = dist(path[k - 1], v) + dist(v, path[k + 1]);
                    if l < best.0 - 1e-9 && self.p.clear(path[k - 1], v) && self.p.clear(v, path[k + 1]) {
                        best = (l, v);
                    }
                }
                if best.1 != path[k] {
                    path[k] = best.1;
                    improved = true;
                }
            }
            path = self.pull(&path);
            if !improved {
                break;
            }
        }
        path
    }
}
