//! A uniform grid of cubic cells over axis-aligned boxes, each cell listing every box that
//! overlaps it: the broad phase of the self-intersection count (`self_intersection`) and of the
//! contact pairs (`solve::contact`). Cells are hashed, so the grid costs memory only where
//! there are boxes.

use glam::DVec3;
use std::collections::HashMap;

/// A cell's coordinates: [i, j, m] spans [i w, (i + 1) w) × [j w, (j + 1) w) × [m w, (m + 1) w),
/// w the cells' width.
pub type Cell = [i64; 3];

pub struct CellGrid {
    /// The cells' width.
    width: f64,
    cells: HashMap<Cell, Vec<usize>>,
}

impl CellGrid {
    /// Cells as wide as the widest box, so that a box overlaps at most two cells each way
    /// (any width is correct; this one keeps both the cells' lists and their number short).
    pub fn new(boxes: &[(DVec3, DVec3)]) -> Self {
        let widest = boxes
            .iter()
            .map(|(lo, hi)| (*hi - *lo).max_element())
            .fold(0.0, f64::max);
        let mut grid = CellGrid {
            // Boxes that are all points (a collapsed surface) share cells of any width.
            width: if widest > 0.0 { widest } else { 1.0 },
            cells: HashMap::new(),
        };
        for (k, &(lo, hi)) in boxes.iter().enumerate() {
            for at in grid.cells_of(lo, hi) {
                grid.cells.entry(at).or_default().push(k);
            }
        }
        grid
    }

    /// The cell that holds the point p.
    pub fn index(&self, p: DVec3) -> Cell {
        (p / self.width).floor().as_i64vec3().to_array()
    }

    fn cells_of(&self, lo: DVec3, hi: DVec3) -> Vec<Cell> {
        let (l, h) = (self.index(lo), self.index(hi));
        let mut cells = Vec::new();
        for i in l[0]..=h[0] {
            for j in l[1]..=h[1] {
                for m in l[2]..=h[2] {
                    cells.push([i, j, m]);
                }
            }
        }
        cells
    }

    /// The boxes that may overlap the box (lo, hi): those that share a cell with it, each once,
    /// in increasing order.
    pub fn near(&self, lo: DVec3, hi: DVec3) -> Vec<usize> {
        let mut found: Vec<usize> = self
            .cells_of(lo, hi)
            .iter()
            .filter_map(|at| self.cells.get(at))
            .flatten()
            .copied()
            .collect();
        found.sort_unstable();
        found.dedup();
        found
    }

    /// Each occupied cell with the boxes that overlap it.
    pub fn cells(&self) -> impl Iterator<Item = (&Cell, &[usize])> {
        self.cells.iter().map(|(at, boxes)| (at, boxes.as_slice()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn overlap(a: (DVec3, DVec3), b: (DVec3, DVec3)) -> bool {
        !(a.0.max(b.0)).cmpgt(a.1.min(b.1)).any()
    }

    /// Boxes of several sizes scattered by a fixed linear congruential sequence.
    fn boxes(count: usize) -> Vec<(DVec3, DVec3)> {
        let mut state = 12345u64;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..count)
            .map(|_| {
                let lo = DVec3::new(next(), next(), next()) * 10.0 - 5.0;
                let size = DVec3::new(next(), next(), next()) * 1.5;
                (lo, lo + size)
            })
            .collect()
    }

    #[test]
    fn near_holds_every_box_that_overlaps_the_query() {
        let boxes = boxes(300);
        let grid = CellGrid::new(&boxes);
        let mut hits = 0;
        for (k, &query) in boxes.iter().enumerate() {
            let near = grid.near(query.0, query.1);
            assert!(near.windows(2).all(|w| w[0] < w[1]), "sorted, each once");
            for (l, &other) in boxes.iter().enumerate() {
                if overlap(query, other) {
                    assert!(
                        near.contains(&l),
                        "box {l} overlaps box {k} but is not near it"
                    );
                    hits += usize::from(l != k);
                }
            }
        }
        assert!(
            hits > boxes.len() / 2,
            "the boxes overlap one another: {hits}"
        );
    }

    #[test]
    fn a_box_is_listed_in_each_cell_it_overlaps_and_no_other() {
        let boxes = boxes(50);
        let grid = CellGrid::new(&boxes);
        for (at, members) in grid.cells() {
            let cell_lo = DVec3::new(at[0] as f64, at[1] as f64, at[2] as f64) * grid.width;
            let cell = (cell_lo, cell_lo + DVec3::splat(grid.width));
            for &k in members {
                assert!(overlap(boxes[k], cell), "box {k} listed in cell {at:?}");
            }
        }
        let listed: usize = grid.cells().map(|(_, m)| m.len()).sum();
        assert!(
            listed <= 8 * boxes.len(),
            "at most two cells each way: {listed}"
        );
    }

    #[test]
    fn boxes_that_are_points_share_a_cell() {
        let p = DVec3::new(0.5, -2.0, 3.0);
        let grid = CellGrid::new(&[(p, p), (p, p)]);
        assert_eq!(grid.near(p, p), vec![0, 1]);
    }
}
