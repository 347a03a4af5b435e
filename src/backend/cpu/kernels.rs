//! Element kernels of the growth mechanics on hexahedra (design.md section 1). For Q1:
//! residual rₐ = Σ_q P(F_q) Grad Nₐ dV_q, tangent Kₐᵦ = Σ_q Grad Nₐ · A_q · Grad Nᵦ dV_q with
//! A = ∂P/∂F, its action on a vector, and the energy Σ_q ψ(F_q) dV_q. The F-bar element's
//! kernels are in `fbar`; the public functions here dispatch on the element kind.

use super::fbar;
use crate::backend::StateError;
use crate::fem::ElementKind;
use crate::fem::geometry::QuadraturePoint;
use crate::fem::hex::{NODES, displacement_gradient};
use crate::physics::growth::TangentialGrowth;
use crate::physics::material::{ElasticState, NeoHookean};
use crate::physics::mechanics::{
    StressForm, elastic_state, energy_density, first_piola, first_piola_increment,
};
use crate::physics::tensor::outer;
use glam::{DMat3, DVec3};

/// Everything an element kernel reads besides the element's own data.
#[derive(Clone, Copy)]
pub struct Constitutive<'a> {
    pub form: StressForm,
    pub element: ElementKind,
    pub material: &'a NeoHookean,
}

/// One element's quadrature points, growth and nodal displacements.
pub struct ElementData<'a> {
    pub index: usize,
    pub points: &'a [QuadraturePoint],
    pub growth: &'a [TangentialGrowth],
    pub u: [DVec3; NODES],
}

pub(super) fn state<'a>(
    el: &'a ElementData,
    q: usize,
) -> Result<(ElasticState, &'a TangentialGrowth), StateError> {
    let h = displacement_gradient(&el.u, &el.points[q].grad_n);
    let growth = &el.growth[q];
    elastic_state(&h, growth)
        .map(|s| (s, growth))
        .map_err(|inv| StateError::Inverted {
            element: el.index,
            je: inv.je,
        })
}

pub fn element_residual(c: Constitutive, el: &ElementData) -> Result<[DVec3; NODES], StateError> {
    match c.element {
        ElementKind::Q1 => q1_residual(c, el),
        ElementKind::Fbar => fbar::residual(c, el),
    }
}

pub fn element_energy(c: Constitutive, el: &ElementData) -> Result<f64, StateError> {
    match c.element {
        ElementKind::Q1 => q1_energy(c, el),
        ElementKind::Fbar => fbar::energy(c, el),
    }
}

/// y = Kₑ v without forming Kₑ.
pub fn element_tangent_product(
    c: Constitutive,
    el: &ElementData,
    v: &[DVec3; NODES],
) -> Result<[DVec3; NODES], StateError> {
    match c.element {
        ElementKind::Q1 => q1_tangent_product(c, el, v),
        ElementKind::Fbar => fbar::tangent_product(c, el, v),
    }
}

/// The 24 × 24 element tangent, row-major in (3a + i, 3b + j): ∂rₐᵢ/∂uᵦⱼ.
pub fn element_tangent(
    c: Constitutive,
    el: &ElementData,
) -> Result<Box<[[f64; 24]; 24]>, StateError> {
    match c.element {
        ElementKind::Q1 => q1_tangent(c, el),
        ElementKind::Fbar => fbar::tangent(c, el),
    }
}

fn q1_residual(c: Constitutive, el: &ElementData) -> Result<[DVec3; NODES], StateError> {
    let mut r = [DVec3::ZERO; NODES];
    for (q, qp) in el.points.iter().enumerate() {
        let (s, growth) = state(el, q)?;
        let p = first_piola(c.form, c.material, &s, growth) * qp.dv;
        for (ra, ga) in r.iter_mut().zip(&qp.grad_n) {
            *ra += p * *ga;
        }
    }
    Ok(r)
}

fn q1_energy(c: Constitutive, el: &ElementData) -> Result<f64, StateError> {
    let mut e = 0.0;
    for (q, qp) in el.points.iter().enumerate() {
        let (s, growth) = state(el, q)?;
        e += energy_density(c.form, c.material, &s, growth) * qp.dv;
    }
    Ok(e)
}

/// Q1: dF = Σᵦ vᵦ ⊗ Grad Nᵦ, yₐ = Σ_q dP Grad Nₐ dV_q.
fn q1_tangent_product(
    c: Constitutive,
    el: &ElementData,
    v: &[DVec3; NODES],
) -> Result<[DVec3; NODES], StateError> {
    let mut y = [DVec3::ZERO; NODES];
    for (q, qp) in el.points.iter().enumerate() {
        let (s, growth) = state(el, q)?;
        let df = displacement_gradient(v, &qp.grad_n);
        let dp = first_piola_increment(c.form, c.material, &s, growth, &df) * qp.dv;
        for (ya, ga) in y.iter_mut().zip(&qp.grad_n) {
            *ya += dp * *ga;
        }
    }
    Ok(y)
}

fn q1_tangent(c: Constitutive, el: &ElementData) -> Result<Box<[[f64; 24]; 24]>, StateError> {
    let mut k = Box::new([[0.0; 24]; 24]);
    for (q, qp) in el.points.iter().enumerate() {
        let (s, growth) = state(el, q)?;
        // A[j][L] = ∂P/∂F_jL, the stress increment for dF = e_j ⊗ e_L.
        let mut a_jl = [[DMat3::ZERO; 3]; 3];
        for (j, row) in a_jl.iter_mut().enumerate() {
            for (l, entry) in row.iter_mut().enumerate() {
                let df = outer(DVec3::AXES[j], DVec3::AXES[l]);
                *entry = first_piola_increment(c.form, c.material, &s, growth, &df) * qp.dv;
            }
        }
        for b in 0..NODES {
            let gb = qp.grad_n[b];
            for j in 0..3 {
                // M = Σ_L A[j][L] (Grad Nᵦ)_L, then K(aᵢ, bⱼ) = (M Grad Nₐ)ᵢ.
                let m = a_jl[j][0] * gb.x + a_jl[j][1] * gb.y + a_jl[j][2] * gb.z;
                for a in 0..NODES {
                    let col = m * qp.grad_n[a];
                    k[3 * a][3 * b + j] += col.x;
                    k[3 * a + 1][3 * b + j] += col.y;
                    k[3 * a + 2][3 * b + j] += col.z;
                }
            }
        }
    }
    Ok(k)
}
