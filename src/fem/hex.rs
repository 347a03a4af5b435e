//! The trilinear hexahedron (Q1) on ξ ∈ [−1, 1]³ with 2×2×2 Gauss quadrature.
//!
//! Node order is VTK's (VTK_HEXAHEDRON = 12): the bottom face ξ₃ = −1 counter-clockwise seen
//! from above, then the top face.

use crate::physics::tensor::outer;
use glam::{DMat3, DVec3};

pub const NODES: usize = 8;
pub const QPS: usize = 8;

/// Reference coordinates of the eight nodes.
pub const NODE_XI: [[f64; 3]; NODES] = [
    [-1.0, -1.0, -1.0],
    [1.0, -1.0, -1.0],
    [1.0, 1.0, -1.0],
    [-1.0, 1.0, -1.0],
    [-1.0, -1.0, 1.0],
    [1.0, -1.0, 1.0],
    [1.0, 1.0, 1.0],
    [-1.0, 1.0, 1.0],
];

/// Gauss points ±1/√3 in each direction (weights 1), in the same order as the nodes.
pub fn gauss_points() -> [DVec3; QPS] {
    let g = 1.0 / 3f64.sqrt();
    NODE_XI.map(|[a, b, c]| DVec3::new(a * g, b * g, c * g))
}

/// Nₐ(ξ) = ⅛ (1 + ξ₁ξ₁ᵃ)(1 + ξ₂ξ₂ᵃ)(1 + ξ₃ξ₃ᵃ).
pub fn shape_values(xi: DVec3) -> [f64; NODES] {
    NODE_XI.map(|[a, b, c]| 0.125 * (1.0 + xi.x * a) * (1.0 + xi.y * b) * (1.0 + xi.z * c))
}

/// ∂Nₐ/∂ξ.
pub fn shape_gradients(xi: DVec3) -> [DVec3; NODES] {
    NODE_XI.map(|[a, b, c]| {
        let (p, q, r) = (1.0 + xi.x * a, 1.0 + xi.y * b, 1.0 + xi.z * c);
        DVec3::new(0.125 * a * q * r, 0.125 * b * p * r, 0.125 * c * p * q)
    })
}

/// Grad u = Σₐ uₐ ⊗ Grad Nₐ, uₐ the element's nodal displacements and Grad Nₐ its shape-function
/// gradients at a point.
pub fn displacement_gradient(u: &[DVec3; NODES], grad_n: &[DVec3; NODES]) -> DMat3 {
    (0..NODES).fold(DMat3::ZERO, |h, a| h + outer(u[a], grad_n[a]))
}
