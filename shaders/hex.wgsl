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
