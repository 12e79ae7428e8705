//! What the planners share: the start/goal problem on a grid, 8-connected
//! moves between cell centres, and the shortest-distance field that SA uses
//! to build random feasible paths.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::map::OccupancyGrid;

pub(crate) const NEIGHBOURS: [(i64, i64); 8] = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)];

/// A planning problem in grid coordinates (cells, fractional).
pub(crate) struct Problem<'a> {
    pub grid: &'a OccupancyGrid,
    pub start: [f64; 2],
    pub goal: [f64; 2],
    pub start_cell: (i64, i64),
    pub goal_cell: (i64, i64),
}

impl<'a> Problem<'a> {
    pub fn new(grid: &'a OccupancyGrid, start: [f64; 2], goal: [f64; 2]) -> Self {
        Self {
            grid,
            start,
            goal,
            start_cell: (start[0].floor() as i64, start[1].floor() as i64),
            goal_cell: (goal[0].floor() as i64, goal[1].floor() as i64),
        }
    }

    #[inline]
    pub fn idx(&self, c: (i64, i64)) -> usize {
        c.1 as usize * self.grid.width() + c.0 as usize
    }

    #[inline]
    pub fn cell_of(&self, i: usize) -> (i64, i64) {
        ((i % self.grid.width()) as i64, (i / self.grid.width()) as i64)
    }

    /// Where a node sits: the start and goal cells are the exact start and
    /// goal points, every other cell its centre.
    #[inline]
    pub fn pos(&self, c: (i64, i64)) -> [f64; 2] {
        if c == self.start_cell {
            self.start
        } else if c == self.goal_cell {
            self.goal
        } else {
            [c.0 as f64 + 0.5, c.1 as f64 + 0.5]
        }
    }

    #[inline]
    pub fn clear(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        self.grid.segment_clear_grid(a, b)
    }

    /// 8-connected move between centres; a diagonal needs both side cells
    /// free (no corner cutting), which is what the supercover test says too.
    #[inline]
    pub fn can_move(&self, c: (i64, i64), d: (i64, i64)) -> bool {
        let g = self.grid;
        let n = (c.0 + d.0, c.1 + d.1);
        if !g.is_free(n.0, n.1) {
            return false;
        }
        d.0 == 0 || d.1 == 0 || (g.is_free(c.0 + d.0, c.1) && g.is_free(c.0, c.1 + d.1))
    }

    /// Shortest 8-connected distances (cells) from `from` to every cell.
    pub fn distance_field(&self, from: (i64, i64)) -> Vec<f64> {
        let n = self.grid.width() * self.grid.height();
        let mut dist = vec![f64::INFINITY; n];
        let mut heap = BinaryHeap::new();
        dist[self.idx(from)] = 0.0;
        heap.push(MinItem(0.0, self.idx(from)));
        while let Some(MinItem(d, i)) = heap.pop() {
            if d > dist[i] {
                continue;
            }
            let c = self.cell_of(i);
            for &m in &NEIGHBOURS {
                if !self.can_move(c, m) {
                    continue;
                }
                let step = if m.0 != 0 && m.1 != 0 { std::f64::consts::SQRT_2 } else { 1.0 };
                let j = self.idx((c.0 + m.0, c.1 + m.1));
                let nd = d + step;
                if nd < dist[j] {
                    dist[j] = nd;
                    heap.push(MinItem(nd, j));
                }
            }
        }
        dist
    }
}

pub(crate) fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

pub(crate) fn polyline_length(p: &[[f64; 2]]) -> f64 {
    p.windows(2).map(|w| dist(w[0], w[1])).sum()
}

/// Min-heap item on an f64 key.
#[derive(Clone, Copy)]
pub(crate) struct MinItem(pub f64, pub usize);
impl PartialEq for MinItem {
    fn eq(&self, o: &Self) -> bool {
        self.0 == o.0
    }
}
impl Eq for MinItem {}
impl PartialOrd for MinItem {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for MinItem {
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.partial_cmp(&self.0).unwrap_or(Ordering::Equal)
    }
}
