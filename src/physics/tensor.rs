//! Small 3×3 tensor helpers that glam does not name.

use glam::{DMat3, DVec3};

/// a ⊗ b, the matrix with entries aᵢ bⱼ.
pub fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// A : B = Σᵢⱼ Aᵢⱼ Bᵢⱼ.
pub fn ddot(a: &DMat3, b: &DMat3) -> f64 {
    a.x_axis.dot(b.x_axis) + a.y_axis.dot(b.y_axis) + a.z_axis.dot(b.z_axis)
}

/// tr A.
pub fn trace(a: &DMat3) -> f64 {
    a.x_axis.x + a.y_axis.y + a.z_axis.z
}

/// det(I + H) − 1 evaluated from H without cancellation:
/// tr H + ½((tr H)² − tr H²) + det H.
pub fn det_one_plus_minus_one(h: &DMat3) -> f64 {
    let tr = trace(h);
    let tr_h2 = ddot(h, &h.transpose());
    tr + 0.5 * (tr * tr - tr_h2) + h.determinant()
}

/// Entry (i, j) of a column-major glam matrix.
pub fn entry(a: &DMat3, i: usize, j: usize) -> f64 {
    a.col(j)[i]
}
