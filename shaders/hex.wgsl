// The trilinear hexahedron with 2×2×2 Gauss points; twin of `fem::geometry::ReferenceGeometry`,
// evaluated on the fly from the nodal coordinates (no stored quadrature data) so that a kernel
// reads 24 coordinates per element instead of 200 geometry values.

struct QuadraturePoint {
    grad_n: array<Vec3, 8>,
    dv: f64,
}

// Grad Nₐ = J⁻ᵀ ∂Nₐ/∂ξ and dV = det J (weights 1) at Gauss point q, with J = Σₐ Xₐ ⊗ ∂Nₐ/∂ξ.
// `dn_dxi` holds ∂Nₐ/∂ξ at each Gauss point, computed on the host.
fn quadrature_point(x: array<Vec3, 8>, q: u32) -> QuadraturePoint {
    var dn: array<Vec3, 8>;
    var jac = ZERO3;
    for (var a = 0u; a < 8u; a++) {
        let k = 24u * q + 3u * a;
        dn[a] = Vec3(dn_dxi[k], dn_dxi[k + 1u], dn_dxi[k + 2u]);
        jac += outer(x[a], dn[a]);
    }
    let jit = inverse_transpose(jac);
    var p: QuadraturePoint;
    p.dv = determinant3(jac);
    for (var a = 0u; a < 8u; a++) {
        p.grad_n[a] = jit * dn[a];
    }
    return p;
}

// Grad u = Σₐ uₐ ⊗ Grad Nₐ.
fn displacement_gradient(u: array<Vec3, 8>, grad_n: array<Vec3, 8>) -> Mat3 {
    var h = ZERO3;
    for (var a = 0u; a < 8u; a++) {
        h += outer(u[a], grad_n[a]);
    }
    return h;
}

// N_b(ξ) = ⅛ (1 + ξ₁ξ₁ᵇ)(1 + ξ₂ξ₂ᵇ)(1 + ξ₃ξ₃ᵇ), corners in VTK order; twin of `fem::hex::shape_values`.
fn shape_value(xi: Vec3, b: u32) -> f64 {
    let s = Vec3(select(-1.0lf, 1.0lf, ((b + 1u) & 2u) != 0u),
                 select(-1.0lf, 1.0lf, (b & 2u) != 0u),
                 select(-1.0lf, 1.0lf, b >= 4u));
    return 0.125lf * (1.0lf + xi.x * s.x) * (1.0lf + xi.y * s.y) * (1.0lf + xi.z * s.z);
}
