//! The scaled Jacobian of a hexahedron (Verdict's definition): at each corner, the determinant
//! of the three unit edge vectors leaving it; the element's value is the minimum over corners.
//! 1 for a cube, ≤ 0 for an inverted corner.

use super::Mesh;

/// The three neighbours of each corner, ordered so that a right-handed element gives det > 0.
const CORNER_EDGES: [[usize; 3]; 8] = [
    [1, 3, 4],
    [2, 0, 5],
    [3, 1, 6],
    [0, 2, 7],
    [7, 5, 0],
    [4, 6, 1],
    [5, 7, 2],
    [6, 4, 3],
];

pub fn scaled_jacobian(x: &[glam::DVec3; 8]) -> f64 {
    CORNER_EDGES
        .iter()
        .enumerate()
        .map(|(c, [a, b, d])| {
            let e1 = (x[*a] - x[c]).normalize();
            let e2 = (x[*b] - x[c]).normalize();
            let e3 = (x[*d] - x[c]).normalize();
            e1.dot(e2.cross(e3))
        })
        .fold(f64::INFINITY, f64::min)
}

/// (min, max) of the scaled Jacobian over all elements.
pub fn scaled_jacobian_range(mesh: &Mesh) -> (f64, f64) {
    (0..mesh.n_elements())
        .map(|e| scaled_jacobian(&mesh.element_coordinates(e)))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), q| {
            (lo.min(q), hi.max(q))
        })
}
