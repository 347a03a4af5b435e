//! Where the deformed outer surface passes through itself. The paper's model has no contact
//! (`mechanics.contact` off): the walls of a fold that meet go on into each other, no element
//! inverts, and the energy keeps falling as they do (ellipsoid-radial-07 at n = 24: none
//! through step 10, 361 crossing triangle pairs after the first fold, step 11). A state with
//! crossings is not a physical one, so each step counts them; with contact on, a Newton trial
//! state with more of them than the step's start is refused (`solve::contact`).
//!
//! The count is of pairs of the surface's triangles (`OuterSurface::triangles`) that share no
//! corner and of which one has an edge through the other's interior. Candidates are the pairs
//! whose bounding boxes share a cell of a `CellGrid`; a pair is tested once, in the cell that
//! holds the low corner of the overlap of their boxes.

use super::cell_grid::CellGrid;
use super::surface::OuterSurface;
use glam::DVec3;
use rayon::prelude::*;

/// Crossing pairs of triangles of `surface`.
pub fn self_intersections(surface: &OuterSurface) -> usize {
    let triangles: Vec<[usize; 3]> = surface.triangles().collect();
    let corners = |t: &[usize; 3]| t.map(|i| surface.points[i]);
    let boxes: Vec<(DVec3, DVec3)> = triangles
        .iter()
        .map(|t| {
            let [a, b, c] = corners(t);
            (a.min(b).min(c), a.max(b).max(c))
        })
        .collect();
    let grid = CellGrid::new(&boxes);
    // Cell by cell in parallel: with contact on, every trial state of a line search is tested.
    let cells: Vec<_> = grid.cells().collect();
    cells
        .par_iter()
        .map(|&(key, members)| {
            let mut count = 0;
            for (n, &a) in members.iter().enumerate() {
                for &b in &members[n + 1..] {
                    let (ta, tb) = (&triangles[a], &triangles[b]);
                    if ta.iter().any(|i| tb.contains(i)) {
                        continue;
                    }
                    let ((lo_a, hi_a), (lo_b, hi_b)) = (boxes[a], boxes[b]);
                    let (lo, hi) = (lo_a.max(lo_b), hi_a.min(hi_b));
                    if lo.cmpgt(hi).any() || grid.index(lo) != *key {
                        continue;
                    }
                    if crosses(corners(ta), corners(tb)) || crosses(corners(tb), corners(ta)) {
                        count += 1;
                    }
                }
            }
            count
        })
        .sum()
}

/// Whether an edge of triangle `a` passes through the interior of triangle `b`.
fn crosses(a: [DVec3; 3], b: [DVec3; 3]) -> bool {
    (0..3).any(|i| segment_through_triangle(a[i], a[(i + 1) % 3], b))
}

/// Möller–Trumbore on the segment p → q: its interior meets the triangle's interior (touching
/// and coplanar contact are not crossings).
fn segment_through_triangle(p: DVec3, q: DVec3, [a, b, c]: [DVec3; 3]) -> bool {
    const INSIDE: f64 = 1e-9;
    let (d, e1, e2) = (q - p, b - a, c - a);
    let h = d.cross(e2);
    let det = e1.dot(h);
    if det.abs() <= 1e-14 * e1.length() * e2.length() * d.length() {
        return false;
    }
    let s = p - a;
    let u = s.dot(h) / det;
    let r = s.cross(e1);
    let v = d.dot(r) / det;
    let t = e2.dot(r) / det;
    u > INSIDE && v > INSIDE && u + v < 1.0 - INSIDE && t > INSIDE && t < 1.0 - INSIDE
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A surface of the given quadrilaterals (corners as points).
    fn surface(quads: &[[DVec3; 4]]) -> OuterSurface {
        let points: Vec<DVec3> = quads.iter().flatten().copied().collect();
        OuterSurface {
            quads: (0..quads.len())
                .map(|k| [4 * k, 4 * k + 1, 4 * k + 2, 4 * k + 3])
                .collect(),
            nodes: (0..points.len()).collect(),
            points,
        }
    }

    fn square(centre: DVec3, e1: DVec3, e2: DVec3) -> [DVec3; 4] {
        [
            centre - e1 - e2,
            centre + e1 - e2,
            centre + e1 + e2,
            centre - e1 + e2,
        ]
    }

    #[test]
    fn a_wall_through_a_floor_crosses_and_one_beside_it_does_not() {
        let floor = square(DVec3::ZERO, DVec3::X, DVec3::Y);
        // Upright, through the floor's middle along x = 0.1.
        let through = square(DVec3::new(0.1, 0.0, 0.0), 0.5 * DVec3::Y, 0.5 * DVec3::Z);
        let crossing = self_intersections(&surface(&[floor, through]));
        // Each of the wall's two triangles meets the floor triangle on either side of its
        // diagonal somewhere along x = 0.1, |y| < 0.5.
        assert!(crossing >= 2, "{crossing}");
        let beside = square(DVec3::new(3.0, 0.0, 0.0), 0.5 * DVec3::Y, 0.5 * DVec3::Z);
        assert_eq!(self_intersections(&surface(&[floor, beside])), 0);
        // Standing on the floor (touching, not through) is not a crossing.
        let standing = square(DVec3::new(0.1, 0.0, 0.5), 0.5 * DVec3::Y, 0.5 * DVec3::Z);
        assert_eq!(self_intersections(&surface(&[floor, standing])), 0);
    }

    #[test]
    fn a_shell_does_not_cross_itself_until_its_cap_is_folded_through_it() {
        use crate::mesh::shell::{ShellSpec, hemi_ellipsoid_shell};
        let spec = ShellSpec {
            outer_radius: 20.0,
            inner_radius: 10.0,
            axes: [1.0, 0.75, 1.0],
            cortex_fraction: 0.1,
            n: 8,
            cortex_layers: 1,
            subcortex_layers: 2,
            grading: 1.0,
        };
        let mesh = hemi_ellipsoid_shell(&spec);
        let u = vec![0.0; 3 * mesh.n_nodes()];
        let outer = OuterSurface::deformed(&mesh, &u);
        assert_eq!(self_intersections(&outer), 0);
        // The cap beyond x₁ = 0.6 Ro folded back through the plane and widened 1.5×: its rim
        // lies outside the rest of the surface, its pole inside, so it passes through it.
        let fold = 0.6 * spec.outer_radius;
        let mut folded = outer.clone();
        for p in &mut folded.points {
            if p.x > fold {
                *p = DVec3::new(2.0 * fold - p.x, 1.5 * p.y, 1.5 * p.z);
            }
        }
        assert!(self_intersections(&folded) > 0);
    }
}
