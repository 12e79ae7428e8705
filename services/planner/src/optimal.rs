//! Theta* (any-angle A*, Nash et al. 2007) on the same grid and with the same
//! feasibility rule as SA: the yardstick for SA's length and a selectable
//! planner. Nodes are cell centres (the start and goal cells are the exact
//! start and goal points); a node's parent may be any node in line of sight.

use std::collections::BinaryHeap;

use crate::grid::{MinItem, NEIGHBOURS, Problem, dist};

/// Returns the polyline (grid coordinates, start..goal) or `None` when the
/// goal cannot be reached.
pub(crate) fn theta_star(p: &Problem) -> Option<Vec<[f64; 2]>> {
    let n = p.grid.width() * p.grid.height();
    let mut g = vec![f64::INFINITY; n];
    let mut parent = vec![usize::MAX; n];
    let mut closed = vec![false; n];
    let mut open = BinaryHeap::new();
    let s = p.idx(p.start_cell);
    let goal = p.idx(p.goal_cell);
    g[s] = 0.0;
    parent[s] = s;
    open.push(MinItem(dist(p.start, p.goal), s));
    while let Some(MinItem(_, i)) = open.pop() {
        if closed[i] {
            continue;
        }
        if i == goal {
            let mut out = vec![p.pos(p.cell_of(i))];
            let mut k = i;
            while parent[k] != k {
                k = parent[k];
                out.push(p.pos(p.cell_of(k)));
            }
            out.reverse();
            return Some(out);
        }
        closed[i] = true;
        let c = p.cell_of(i);
        let pc = p.pos(c);
        let par = parent[i];
        let ppar = p.pos(p.cell_of(par));
        for &m in &NEIGHBOURS {
            if !p.can_move(c, m) {
                continue;
            }
            let nc = (c.0 + m.0, c.1 + m.1);
            let j = p.idx(nc);
            if closed[j] {
                continue;
            }
            let pn = p.pos(nc);
            // Path 2: straight from the parent when in line of sight.
            let (cand_parent, cand_g) = if par != i && p.clear(ppar, pn) {
                (par, g[par] + dist(ppar, pn))
            } else if p.clear(pc, pn) {
                (i, g[i] + dist(pc, pn))
            } else {
                continue;
            };
            if cand_g < g[j] - 1e-12 {
                g[j] = cand_g;
                parent[j] = cand_parent;
                open.push(MinItem(cand_g + dist(pn, p.goal), j));
            }
        }
    }
    None
}
