//! Element kernels of the F-bar hexahedron in its variational, mean-dilatation form: the energy
//! is E = Σ_q ψ(F̄_q) dV_q with F̄ = α F, α = (J̄ / J)^{1/3}, J̄ = Σ_q J_q dV_q / V the element's
//! mean dilatation (`physics::mechanics::volume_averaged_gradient`); the residual and tangent
//! are E's first and second derivatives, so the `consistent` tangent stays symmetric, and a
//! homogeneous deformation stays exact on distorted elements (the patch test). With Ŝ = P̂(F̄)
//! the stress of the chosen form and mₐ = ∂ ln J̄ / ∂uₐ = Σ_p J_p F_p⁻ᵀ Grad Nₐ(p) dV_p / (V J̄),
//! δF̄ = α [δF + ⅓ (δ ln J̄ − F⁻ᵀ:δF) F], so
//!
//!   rₐ = Σ_q α [Ŝ Grad Nₐ + β wₐ] dV_q,   β = ⅓ Ŝ:F,   wₐ = mₐ − F⁻ᵀ Grad Nₐ.
//!
//! The tangent is the derivative of rₐ in a direction Δu (`tangent_product`, matrix-free); the
//! element matrix (`tangent`) is the same derivative written out in closed form, and the tests
//! hold the two, and finite differences, equal.

use super::kernels::{Constitutive, ElementData};
use crate::backend::StateError;
use crate::fem::hex::displacement_gradient;
use crate::fem::hex::{NODES, QPS};
use crate::physics::material::ElasticState;
use crate::physics::mechanics::{
    elastic_state_with_jacobian, energy_density, first_piola, first_piola_increment,
    volume_averaged_gradient,
};
use crate::physics::tensor::{ddot, det_one_plus_minus_one, entry, outer};
use glam::{DMat3, DVec3};

/// One quadrature point's deformation: F, F⁻ᵀ, J − 1.
#[derive(Clone, Copy)]
struct Kinematics {
    f: DMat3,
    f_inv_t: DMat3,
    j_minus_1: f64,
}

/// The element's mean dilatation J̄ − 1 and mₐ = ∂ ln J̄ / ∂uₐ, with the points' kinematics.
struct Dilatation {
    j_bar_minus_1: f64,
    m: [DVec3; NODES],
    points: [Kinematics; QPS],
}

fn dilatation(el: &ElementData) -> Result<Dilatation, StateError> {
    let mut points = [Kinematics {
        f: DMat3::IDENTITY,
        f_inv_t: DMat3::IDENTITY,
        j_minus_1: 0.0,
    }; QPS];
    let (mut volume, mut excess) = (0.0, 0.0);
    let mut m = [DVec3::ZERO; NODES];
    for (q, qp) in el.points.iter().enumerate() {
        let h = displacement_gradient(&el.u, &qp.grad_n);
        let j_minus_1 = det_one_plus_minus_one(&h);
        if j_minus_1.is_nan() || j_minus_1 <= -1.0 {
            return Err(StateError::Inverted {
                element: el.index,
                je: 1.0 + j_minus_1,
            });
        }
        let f = DMat3::IDENTITY + h;
        let f_inv_t = f.inverse().transpose();
        points[q] = Kinematics {
            f,
            f_inv_t,
            j_minus_1,
        };
        volume += qp.dv;
        excess += j_minus_1 * qp.dv;
        for (ma, g) in m.iter_mut().zip(&qp.grad_n) {
            *ma += f_inv_t * *g * ((1.0 + j_minus_1) * qp.dv);
        }
    }
    let j_bar_minus_1 = excess / volume;
    let scale = 1.0 / (volume * (1.0 + j_bar_minus_1));
    Ok(Dilatation {
        j_bar_minus_1,
        m: m.map(|v| v * scale),
        points,
    })
}

/// α and the elastic state at F̄ for quadrature point q.
fn modified(el: &ElementData, d: &Dilatation, q: usize) -> Result<(f64, ElasticState), StateError> {
    let k = &d.points[q];
    let (h_bar, alpha) =
        volume_averaged_gradient(&(k.f - DMat3::IDENTITY), k.j_minus_1, d.j_bar_minus_1);
    // det F̄ = J̄ exactly.
    let state =
        elastic_state_with_jacobian(&h_bar, d.j_bar_minus_1, &el.growth[q]).map_err(|inv| {
            StateError::Inverted {
                element: el.index,
                je: inv.je,
            }
        })?;
    Ok((alpha, state))
}

pub fn energy(c: Constitutive, el: &ElementData) -> Result<f64, StateError> {
    let d = dilatation(el)?;
    let mut e = 0.0;
    for (q, qp) in el.points.iter().enumerate() {
        let (_, state) = modified(el, &d, q)?;
        e += energy_density(c.form, c.material, &state, &el.growth[q]) * qp.dv;
    }
    Ok(e)
}

pub fn residual(c: Constitutive, el: &ElementData) -> Result<[DVec3; NODES], StateError> {
    let d = dilatation(el)?;
    let mut r = [DVec3::ZERO; NODES];
    for (q, qp) in el.points.iter().enumerate() {
        let (alpha, state) = modified(el, &d, q)?;
        let k = &d.points[q];
        let s = first_piola(c.form, c.material, &state, &el.growth[q]);
        let beta = ddot(&s, &k.f) / 3.0;
        for ((ra, m), g) in r.iter_mut().zip(&d.m).zip(&qp.grad_n) {
            let w = *m - k.f_inv_t * *g;
            *ra += (s * *g + w * beta) * (alpha * qp.dv);
        }
    }
    Ok(r)
}

/// What every tangent product of one element shares: the dilatation and, at each point,
/// α, the elastic state at F̄, Ŝ and β.
struct Prepared<'a> {
    c: Constitutive<'a>,
    el: &'a ElementData<'a>,
    d: Dilatation,
    volume: f64,
    points: [(f64, ElasticState, DMat3, f64); QPS],
}

fn prepare<'a>(c: Constitutive<'a>, el: &'a ElementData<'a>) -> Result<Prepared<'a>, StateError> {
    let d = dilatation(el)?;
    let mut points = [(0.0, ElasticState::IDENTITY, DMat3::ZERO, 0.0); QPS];
    for (q, point) in points.iter_mut().enumerate() {
        let (alpha, state) = modified(el, &d, q)?;
        let s = first_piola(c.form, c.material, &state, &el.growth[q]);
        *point = (alpha, state, s, ddot(&s, &d.points[q].f) / 3.0);
    }
    let volume = el.points.iter().map(|p| p.dv).sum();
    Ok(Prepared {
        c,
        el,
        d,
        volume,
        points,
    })
}

impl Prepared<'_> {
    /// Δr for the direction Δu = v. With ΔF = Σᵦ vᵦ ⊗ Grad Nᵦ at each point,
    /// Δ ln J̄ = Σᵦ mᵦ·vᵦ, γ = ⅓ (Δ ln J̄ − F⁻ᵀ:ΔF), ΔF̄ = α (ΔF + γ F), ΔŜ = dP̂[ΔF̄],
    /// Δβ = ⅓ (ΔŜ:F + Ŝ:ΔF), Δwₐ = Δmₐ + F⁻ᵀ ΔFᵀ F⁻ᵀ Grad Nₐ and
    /// Δmₐ = −Δ ln J̄ mₐ + Σ_p J_p [(F_p⁻ᵀ:ΔF_p) F_p⁻ᵀ − F_p⁻ᵀ ΔF_pᵀ F_p⁻ᵀ] Grad Nₐ(p) dV_p / (V J̄):
    /// Δrₐ = Σ_q [αγ (Ŝ Grad Nₐ + β wₐ) + α (ΔŜ Grad Nₐ + Δβ wₐ + β Δwₐ)] dV_q.
    fn apply(&self, v: &[DVec3; NODES]) -> [DVec3; NODES] {
        let (el, d) = (self.el, &self.d);
        let d_ln_j_bar: f64 = d.m.iter().zip(v).map(|(m, v)| m.dot(*v)).sum();
        let df: [DMat3; QPS] =
            std::array::from_fn(|q| displacement_gradient(v, &el.points[q].grad_n));
        let scale = 1.0 / (self.volume * (1.0 + d.j_bar_minus_1));
        // F⁻ᵀ ΔFᵀ F⁻ᵀ at each point, used twice.
        let f_terms: [DMat3; QPS] = std::array::from_fn(|q| {
            let k = &d.points[q];
            k.f_inv_t * df[q].transpose() * k.f_inv_t
        });
        let mut dm = d.m.map(|m| -m * d_ln_j_bar);
        for (q, qp) in el.points.iter().enumerate() {
            let k = &d.points[q];
            let t = (k.f_inv_t * ddot(&k.f_inv_t, &df[q]) - f_terms[q])
                * ((1.0 + k.j_minus_1) * qp.dv * scale);
            for (dma, g) in dm.iter_mut().zip(&qp.grad_n) {
                *dma += t * *g;
            }
        }
        let mut y = [DVec3::ZERO; NODES];
        for (q, qp) in el.points.iter().enumerate() {
            let k = &d.points[q];
            let (alpha, state, s, beta) = &self.points[q];
            let gamma = (d_ln_j_bar - ddot(&k.f_inv_t, &df[q])) / 3.0;
            let df_bar = (df[q] + k.f * gamma) * *alpha;
            let ds =
                first_piola_increment(self.c.form, self.c.material, state, &el.growth[q], &df_bar);
            let dbeta = (ddot(&ds, &k.f) + ddot(s, &df[q])) / 3.0;
            for a in 0..NODES {
                let g = qp.grad_n[a];
                let w = d.m[a] - k.f_inv_t * g;
                let dw = dm[a] + f_terms[q] * g;
                let value = (*s * g + w * *beta) * gamma + ds * g + w * dbeta + dw * *beta;
                y[a] += value * (alpha * qp.dv);
            }
        }
        y
    }
}

/// y = Kₑ v.
pub fn tangent_product(
    c: Constitutive,
    el: &ElementData,
    v: &[DVec3; NODES],
) -> Result<[DVec3; NODES], StateError> {
    Ok(prepare(c, el)?.apply(v))
}

/// The element matrix in closed form. For the unit direction (b, j), γ = ⅓ wᵦⱼ and
/// ΔF̄ = α (eⱼ ⊗ Grad Nᵦ + γ F), so with A = ∂P̂/∂F at F̄, hₐ = F⁻ᵀ Grad Nₐ and
/// uₐ = ⅓ (Ŝ Grad Nₐ + β wₐ + α (A:F) Grad Nₐ), δβᵦ = ⅓ (α Z Grad Nᵦ + ⅓ α (A:F):F wᵦ + Ŝ Grad Nᵦ)
/// (Z_jL = (A:(eⱼ ⊗ e_L)):F), the 3 × 3 block of nodes a, b is
///
///   Kₐᵦ = Σ_q α dV [uₐ ⊗ wᵦ + wₐ ⊗ δβᵦ + β hᵦ ⊗ hₐ + α Σ_L (Grad Nᵦ)_L (A:(· ⊗ e_L)) Grad Nₐ]
///       + B [Σ_p c_p (hₐ ⊗ hᵦ − hᵦ ⊗ hₐ)(p) − mₐ ⊗ mᵦ],
///
/// B = Σ_q α β dV, c_p = J_p dV_p / (V J̄); the last line is Σ_q α β Δmₐ dV_q.
pub fn tangent(c: Constitutive, el: &ElementData) -> Result<Box<[[f64; 24]; 24]>, StateError> {
    let prepared = prepare(c, el)?;
    let d = &prepared.d;
    let scale = 1.0 / (prepared.volume * (1.0 + d.j_bar_minus_1));
    let mut k = Box::new([[0.0; 24]; 24]);
    let add_outer = |k: &mut [[f64; 24]; 24], a: usize, b: usize, x: DVec3, y: DVec3| {
        for (i, xi) in x.to_array().iter().enumerate() {
            for (j, yj) in y.to_array().iter().enumerate() {
                k[3 * a + i][3 * b + j] += xi * yj;
            }
        }
    };
    let mut big_b = 0.0;
    let mut rotation = Box::new([[0.0; 24]; 24]);
    for (q, qp) in el.points.iter().enumerate() {
        let kin = &d.points[q];
        let (alpha, state, s, beta) = &prepared.points[q];
        let (alpha, beta) = (*alpha, *beta);
        let growth = &el.growth[q];
        // M[j][L] = A:(eⱼ ⊗ e_L), weighted by α² dV for the Q1-like block.
        let mut m_jl = [[DMat3::ZERO; 3]; 3];
        for (j, row) in m_jl.iter_mut().enumerate() {
            for (l, entry) in row.iter_mut().enumerate() {
                let df = outer(DVec3::AXES[j], DVec3::AXES[l]);
                *entry = first_piola_increment(c.form, c.material, state, growth, &df);
            }
        }
        let mut af = DMat3::ZERO;
        let mut z = DMat3::ZERO;
        for (j, row) in m_jl.iter().enumerate() {
            for (l, m) in row.iter().enumerate() {
                af += *m * entry(&kin.f, j, l);
                z.col_mut(l)[j] = ddot(m, &kin.f);
            }
        }
        let af_f = ddot(&af, &kin.f);
        let h: [DVec3; NODES] = qp.grad_n.map(|g| kin.f_inv_t * g);
        let w: [DVec3; NODES] = std::array::from_fn(|a| d.m[a] - h[a]);
        let u: [DVec3; NODES] = std::array::from_fn(|a| {
            (*s * qp.grad_n[a] + w[a] * beta + af * qp.grad_n[a] * alpha) / 3.0
        });
        let dbeta: [DVec3; NODES] = std::array::from_fn(|b| {
            let g = qp.grad_n[b];
            (z * g * alpha + w[b] * (alpha * af_f / 3.0) + *s * g) / 3.0
        });
        let weight = alpha * qp.dv;
        let cp = (1.0 + kin.j_minus_1) * qp.dv * scale;
        for b in 0..NODES {
            let gb = qp.grad_n[b];
            for j in 0..3 {
                let mj =
                    (m_jl[j][0] * gb.x + m_jl[j][1] * gb.y + m_jl[j][2] * gb.z) * (alpha * weight);
                for a in 0..NODES {
                    let col = mj * qp.grad_n[a];
                    k[3 * a][3 * b + j] += col.x;
                    k[3 * a + 1][3 * b + j] += col.y;
                    k[3 * a + 2][3 * b + j] += col.z;
                }
            }
            for a in 0..NODES {
                add_outer(&mut k, a, b, u[a] * weight, w[b]);
                add_outer(&mut k, a, b, w[a] * weight, dbeta[b]);
                add_outer(&mut k, a, b, h[b] * (weight * beta), h[a]);
                add_outer(&mut rotation, a, b, h[a] * cp, h[b]);
                add_outer(&mut rotation, a, b, -h[b] * cp, h[a]);
            }
        }
        big_b += weight * beta;
    }
    for a in 0..NODES {
        for b in 0..NODES {
            add_outer(&mut rotation, a, b, -d.m[a], d.m[b]);
        }
    }
    for (row, rrow) in k.iter_mut().zip(rotation.iter()) {
        for (kij, rij) in row.iter_mut().zip(rrow) {
            *kij += big_b * rij;
        }
    }
    Ok(k)
}
