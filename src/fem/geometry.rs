//! Reference-configuration geometry of every element at every quadrature point: the shape
//! function gradients Grad Nₐ = J⁻ᵀ ∂Nₐ/∂ξ, the weighted volume det J · w, and the point X.
//! Computed once per mesh; every residual, tangent and energy evaluation reads it.

use super::hex::{self, NODES, QPS};
use crate::mesh::Mesh;
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// One quadrature point of one element.
#[derive(Clone, Copy, Debug)]
pub struct QuadraturePoint {
    pub grad_n: [DVec3; NODES],
    pub dv: f64,
    pub x: DVec3,
}

/// All quadrature points, element-major: element e owns `points[QPS·e .. QPS·(e+1)]`.
pub struct ReferenceGeometry {
    pub points: Vec<QuadraturePoint>,
}

/// An element whose isoparametric map is not invertible at a quadrature point.
#[derive(Debug, Clone, Copy)]
pub struct DegenerateElement {
    pub element: usize,
    pub det_j: f64,
}

impl std::fmt::Display for DegenerateElement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "degenerate element {} (det J = {:.3e})",
            self.element, self.det_j
        )
    }
}

impl ReferenceGeometry {
    pub fn new(mesh: &Mesh) -> Result<Self, DegenerateElement> {
        let xi = hex::gauss_points();
        let dn_dxi: Vec<[DVec3; NODES]> = xi.iter().map(|&p| hex::shape_gradients(p)).collect();
        let n_of_xi: Vec<[f64; NODES]> = xi.iter().map(|&p| hex::shape_values(p)).collect();
        let points: Result<Vec<Vec<QuadraturePoint>>, DegenerateElement> = (0..mesh.n_elements())
            .into_par_iter()
            .map(|e| {
                let x = mesh.element_coordinates(e);
                (0..QPS)
                    .map(|q| {
                        // J = ∂X/∂ξ, column k = Σₐ Xₐ ∂Nₐ/∂ξₖ.
                        let mut jac = DMat3::ZERO;
                        let mut xq = DVec3::ZERO;
                        for a in 0..NODES {
                            jac += crate::physics::tensor::outer(x[a], dn_dxi[q][a]);
                            xq += x[a] * n_of_xi[q][a];
                        }
                        let det_j = jac.determinant();
                        if det_j.is_nan() || det_j <= 0.0 {
                            return Err(DegenerateElement { element: e, det_j });
                        }
                        let jit = jac.inverse().transpose();
                        Ok(QuadraturePoint {
                            grad_n: dn_dxi[q].map(|g| jit * g),
                            dv: det_j,
                            x: xq,
                        })
                    })
                    .collect()
            })
            .collect();
        Ok(ReferenceGeometry {
            points: points?.into_iter().flatten().collect(),
        })
    }

    pub fn element(&self, e: usize) -> &[QuadraturePoint] {
        &self.points[QPS * e..QPS * (e + 1)]
    }
}

/// A nodal field at every quadrature point, element-major: Σₐ Nₐ(ξ_q) φₐ.
pub fn interpolate_to_points(mesh: &Mesh, nodal: &[f64]) -> Vec<f64> {
    let shape = hex::gauss_points().map(hex::shape_values);
    mesh.elements
        .iter()
        .flat_map(|nodes| {
            let values = nodes.map(|n| nodal[n as usize]);
            shape.map(|n| (0..NODES).map(|a| n[a] * values[a]).sum::<f64>())
        })
        .collect()
}
