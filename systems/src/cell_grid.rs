//! The one cell grid of the code: a uniform grid over the bounding box of a set of points, the
//! points sorted by cell (a counting sort: cells x-fastest, then the one of y and z with fewer
//! cells, then the other; index order within a cell). The contact list ([`crate::neighbour`]), the Coulomb cut-off list
//! ([`crate::electrostatics`]), the cell-order renumbering and the overlap check of the run
//! health all search it.
//!
//! A point's neighbours within one cell edge lie in the 27 cells around its own (9 in a flat
//! grid). Each row of three cells along x is one contiguous run of the sorted order, so a search
//! visits at most 9 runs.
//!
//! The slowest axis is the longer one so that a range of consecutive indices (a chunk of the
//! parallel loops, after the renumbering in cell order) is a stack of a few thin layers across
//! the bed, not a part of one thick layer: in a tall 3D slab (4 x 32 x 1 mm) a layer across y
//! holds about 500 particles, one across z about 2700, so with y slowest most neighbours of a
//! particle lie within its own chunk. A flat grid (one cell along z) is ordered x, then y
//! either way.

use glam::DVec3;
use std::ops::Range;

/// A uniform cell grid with the points sorted by cell.
pub struct CellGrid {
    origin: DVec3,
    inv_cell: f64,
    dims: [usize; 3],
    /// The axis of the outer loop of the cell order: 1 (y) or 2 (z), the one with more cells
    /// (y when they tie); the other of the two is the middle one.
    slow: usize,
    /// `order[cell_start[c]..cell_start[c + 1]]` are the points of cell c.
    cell_start: Vec<u32>,
    /// The point indices in cell order.
    order: Vec<u32>,
}

impl CellGrid {
    /// Bins `position` into cells of edge at least `cell` \[m\] (enlarged by factors of 1.5 while
    /// the bounding box would need more than 8 n + 64 cells, e.g. after a particle escaped).
    pub fn new(position: &[DVec3], cell: f64) -> Self {
        let n = position.len();
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        for x in position {
            lo = lo.min(*x);
            hi = hi.max(*x);
        }
        if n == 0 {
            (lo, hi) = (DVec3::ZERO, DVec3::ZERO);
        }
        let extent = hi - lo;
        let mut cell = cell.max(1e-300);
        let count = |c: f64| -> [usize; 3] {
            [0, 1, 2].map(|k| ((extent[k] / c).floor() as usize + 1).max(1))
        };
        let mut dims = count(cell);
        while dims[0] * dims[1] * dims[2] > 8 * n + 64 {
            cell *= 1.5;
            dims = count(cell);
        }
        let mut grid = CellGrid {
            origin: lo,
            inv_cell: 1.0 / cell,
            dims,
            slow: if dims[1] >= dims[2] { 1 } else { 2 },
            cell_start: vec![0; dims[0] * dims[1] * dims[2] + 1],
            order: vec![0; n],
        };
        let cells: Vec<usize> = position
            .iter()
            .map(|x| grid.cell_of(grid.coords(*x)))
            .collect();
        for &c in &cells {
            grid.cell_start[c + 1] += 1;
        }
        for c in 0..grid.cell_start.len() - 1 {
            grid.cell_start[c + 1] += grid.cell_start[c];
        }
        let mut fill = grid.cell_start.clone();
        for (i, &c) in cells.iter().enumerate() {
            grid.order[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        grid
    }

    /// The point indices in cell order.
    pub fn order(&self) -> &[u32] {
        &self.order
    }

    /// The point indices in cell order, consuming the grid.
    pub fn cell_order(self) -> Vec<u32> {
        self.order
    }

    fn coords(&self, x: DVec3) -> [usize; 3] {
        let r = (x - self.origin) * self.inv_cell;
        [0, 1, 2].map(|k| (r[k].max(0.0) as usize).min(self.dims[k] - 1))
    }

    fn cell_of(&self, c: [usize; 3]) -> usize {
        let (slow, middle) = (self.slow, 3 - self.slow);
        (c[slow] * self.dims[middle] + c[middle]) * self.dims[0] + c[0]
    }

    /// Calls `f(slots)` for the runs of sorted positions (indices into [`CellGrid::order`]) of
    /// the cells around `x`, one run per row of cells along x, rows in ascending order.
    pub fn for_each_near_run(&self, x: DVec3, mut f: impl FnMut(Range<usize>)) {
        let c = self.coords(x);
        let range = |k: usize| c[k].saturating_sub(1)..=(c[k] + 1).min(self.dims[k] - 1);
        let (slow, middle) = (self.slow, 3 - self.slow);
        for cs in range(slow) {
            for cm in range(middle) {
                let mut cell = [0; 3];
                (cell[slow], cell[middle]) = (cs, cm);
                let row = self.cell_of(cell);
                let (first, last) = (
                    row + c[0].saturating_sub(1),
                    row + (c[0] + 1).min(self.dims[0] - 1),
                );
                f(self.cell_start[first] as usize..self.cell_start[last + 1] as usize);
            }
        }
    }

    /// Calls `f(j)` for every point j in the cells around `x`.
    pub fn for_each_near(&self, x: DVec3, mut f: impl FnMut(usize)) {
        self.for_each_near_run(x, |run| {
            for &j in &self.order[run] {
                f(j as usize);
            }
        });
    }

    /// Calls `f(slots)` for the parts after `slot` of the runs around `x` (the later partners
    /// of the point at sorted position `slot`, for a half list in sorted order).
    pub fn for_each_later_run(&self, x: DVec3, slot: usize, mut f: impl FnMut(Range<usize>)) {
        self.for_each_near_run(x, |run| {
            let start = run.start.max(slot + 1);
            if start < run.end {
                f(start..run.end);
            }
        });
    }
}
