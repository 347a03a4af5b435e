//! Cell transport (paper eq. 4, design.md "Cells"): advection–diffusion–reaction of the cell
//! concentration c on the deformed configuration, pulled back to the reference mesh, backward
//! Euler in time, SUPG-stabilised.
//!
//! Strong form on Ω, with (−D∇c + c v)·n = 0 on ∂Ω \ Γi:
//!   paper:        ∂c/∂t = D ∇²c − v·∇c + R
//!   conservative: ∂c/∂t = D ∇²c − ∇·(c v) + R
//!
//! Weak form per element, ∇ = ∇x = F⁻ᵀ Grad and dv = J dV (the pull-back), test function w:
//!   ∫ [(c − cₙ)/Δt w + D ∇c·∇w − c v·∇w − σ_w c w − R w] dv
//!     + ∫ τ (v·∇w) [(c − cₙ)/Δt + v·∇c + σ_s c − R] dv = 0,
//! with σ_w = ∇·v, σ_s = 0 for `paper` and σ_w = 0, σ_s = ∇·v for `conservative`.
//!
//! The advective term of `paper` is integrated by parts: design.md's ∫ (v·∇c) w dv −
//! ∫Γo c (v·n) w da (the outer-surface term by Nanson's formula, da n = J F⁻ᵀ N₀ dA) equals
//! −∫ c v·∇w dv − ∫ c (∇·v) w dv exactly, because the zero-total-flux condition makes the
//! surface terms cancel. The volume form needs no surface quadrature and keeps the discrete
//! mass balance exact: with w = 1, d/dt ∫c dv = inflow through Γi + ∫ c ∇·v dv (paper only) +
//! ∫ R dv.
//!
//! SUPG (design.md): τ = ((2/Δt)² + (2|v|/h)² + 9 (4D/h²)²)^(−1/2) with h the element length
//! along v, h = 2|v| / Σₐ |v·∇Nₐ|.

use crate::fem::hex::NODES;
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// `transport.advection_form`: how the advective term is written.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum AdvectionForm {
    /// −v·∇c as the paper writes it: the diverging fields add ∫ c ∇·v dv of cells.
    #[default]
    Paper,
    /// −∇·(c v): cells change only by the inner-surface inflow and R.
    Conservative,
}

/// The coefficients of the transport equation that do not vary in space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TransportCoefficients {
    /// D, mm²/s.
    pub diffusivity: f64,
    pub form: AdvectionForm,
    pub supg: bool,
}

/// What the weak form reads at one quadrature point of the deformed element.
#[derive(Clone, Copy, Debug)]
pub struct TransportPoint {
    /// Nₐ.
    pub n: [f64; NODES],
    /// ∇x Nₐ = F⁻ᵀ Grad Nₐ.
    pub grad_n: [DVec3; NODES],
    /// J dV, the deformed volume weight.
    pub dv: f64,
    /// v at the point.
    pub v: DVec3,
    /// ∇x·v.
    pub div_v: f64,
}

/// τ of SUPG for a step Δt, speed |v|, streamline length h and diffusivity D.
pub fn supg_tau(dt: f64, speed: f64, h: f64, diffusivity: f64) -> f64 {
    let a = 2.0 / dt;
    let b = 2.0 * speed / h;
    let d = 4.0 * diffusivity / (h * h);
    // 1/√ rather than powf(−0.5): the WGSL twin has no f64 pow on lavapipe.
    1.0 / (a * a + b * b + 9.0 * d * d).sqrt()
}

/// The element length along v, h = 2|v| / Σₐ |v·∇Nₐ|; None where v = 0.
pub fn streamline_length(v: DVec3, grad_n: &[DVec3; NODES]) -> Option<f64> {
    let sum: f64 = grad_n.iter().map(|g| v.dot(*g).abs()).sum();
    (sum > 0.0).then(|| 2.0 * v.length() / sum)
}

/// The (σ_w, σ_s) of the advection form and SUPG's τ at a point.
fn point_parameters(k: &TransportCoefficients, p: &TransportPoint, dt: f64) -> (f64, f64, f64) {
    let (sigma_w, sigma_s) = match k.form {
        AdvectionForm::Paper => (p.div_v, 0.0),
        AdvectionForm::Conservative => (0.0, p.div_v),
    };
    let tau = match streamline_length(p.v, &p.grad_n) {
        Some(h) if k.supg => supg_tau(dt, p.v.length(), h, k.diffusivity),
        _ => 0.0,
    };
    (sigma_w, sigma_s, tau)
}

/// The action Σⱼ Aᵢⱼ cⱼ of one point's contribution to the element matrix on nodal values c,
/// added to `y`, without forming A (the matrix-free form of [`transport_point`]):
///   yᵢ += dv [Nᵢ c/Δt + D ∇Nᵢ·∇c − (v·∇Nᵢ) c − σ_w Nᵢ c + τ (v·∇Nᵢ)(c/Δt + v·∇c + σ_s c)].
pub fn transport_action(
    k: &TransportCoefficients,
    p: &TransportPoint,
    dt: f64,
    c: &[f64; NODES],
    y: &mut [f64; NODES],
) {
    let (sigma_w, sigma_s, tau) = point_parameters(k, p, dt);
    let c_q: f64 = (0..NODES).map(|a| p.n[a] * c[a]).sum();
    let grad_c: DVec3 = (0..NODES).map(|a| p.grad_n[a] * c[a]).sum();
    let v_grad_c = p.v.dot(grad_c);
    let strong = c_q / dt + v_grad_c + sigma_s * c_q;
    for (i, yi) in y.iter_mut().enumerate() {
        let v_grad_i = p.v.dot(p.grad_n[i]);
        let galerkin = p.n[i] * c_q / dt + k.diffusivity * p.grad_n[i].dot(grad_c)
            - v_grad_i * c_q
            - sigma_w * p.n[i] * c_q;
        *yi += p.dv * (galerkin + tau * v_grad_i * strong);
    }
}

/// One point's contribution to the element vector b, added to `rhs`: dv (cₙ/Δt + R)(Nᵢ + τ v·∇Nᵢ).
pub fn transport_load(
    k: &TransportCoefficients,
    p: &TransportPoint,
    dt: f64,
    c_old: f64,
    reaction: f64,
    rhs: &mut [f64; NODES],
) {
    let (_, _, tau) = point_parameters(k, p, dt);
    let source = c_old / dt + reaction;
    for (i, ri) in rhs.iter_mut().enumerate() {
        *ri += p.dv * source * (p.n[i] + tau * p.v.dot(p.grad_n[i]));
    }
}

/// One point's contribution to the element matrix A, added to `a` (row i = test function i,
/// column j), the matrix [`transport_action`] applies:
///   Aᵢⱼ += dv [Nᵢ Nⱼ/Δt + D ∇Nᵢ·∇Nⱼ − (v·∇Nᵢ) Nⱼ − σ_w Nᵢ Nⱼ + τ (v·∇Nᵢ)(Nⱼ/Δt + v·∇Nⱼ + σ_s Nⱼ)].
pub fn transport_matrix(
    k: &TransportCoefficients,
    p: &TransportPoint,
    dt: f64,
    a: &mut [[f64; NODES]; NODES],
) {
    let (sigma_w, sigma_s, tau) = point_parameters(k, p, dt);
    let v_grad: [f64; NODES] = p.grad_n.map(|g| p.v.dot(g));
    for i in 0..NODES {
        for j in 0..NODES {
            let galerkin = p.n[i] * p.n[j] / dt + k.diffusivity * p.grad_n[i].dot(p.grad_n[j])
                - p.n[j] * v_grad[i]
                - sigma_w * p.n[i] * p.n[j];
            // The Petrov–Galerkin test function's part τ v·∇Nᵢ.
            let supg = tau * v_grad[i] * (p.n[j] / dt + v_grad[j] + sigma_s * p.n[j]);
            a[i][j] += p.dv * (galerkin + supg);
        }
    }
}

/// The contributions of one quadrature point to the element matrix A and to the element vector
/// b of A c = b (backward Euler from cₙ, proliferation R at the point), added to `a` (row a =
/// test function a, column b) and `rhs`.
pub fn transport_point(
    k: &TransportCoefficients,
    p: &TransportPoint,
    dt: f64,
    c_old: f64,
    reaction: f64,
    a: &mut [[f64; NODES]; NODES],
    rhs: &mut [f64; NODES],
) {
    transport_matrix(k, p, dt, a);
    transport_load(k, p, dt, c_old, reaction, rhs);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tau_takes_the_limits_of_each_regime() {
        // Advection-dominated: τ → h / (2|v|).
        let t = supg_tau(1e9, 1.0, 0.1, 1e-12);
        assert!((t - 0.05).abs() < 1e-12);
        // Diffusion-dominated: τ → h² / (12 D).
        let t = supg_tau(1e9, 1e-12, 0.1, 1.0);
        assert!((t - 0.01 / 12.0).abs() < 1e-12);
        // Transient: τ → Δt / 2.
        let t = supg_tau(1e-6, 1e-3, 1.0, 1e-3);
        assert!((t - 5e-7).abs() < 1e-15);
    }

    /// A point with every term on: a skewed gradient set, a velocity, a divergence.
    fn some_point() -> TransportPoint {
        let g = crate::fem::hex::NODE_XI
            .map(|[a, b, c]| DVec3::new(a + 0.1 * b, b - 0.2 * c, c + 0.05 * a) * 0.3);
        TransportPoint {
            n: [0.05, 0.1, 0.15, 0.2, 0.1, 0.15, 0.1, 0.15],
            grad_n: g,
            dv: 0.7,
            v: DVec3::new(0.3, -0.1, 0.2),
            div_v: 0.04,
        }
    }

    #[test]
    fn the_action_and_the_load_are_the_matrix_times_c_and_its_right_hand_side() {
        let c = [0.5, 0.7, 1.1, 0.2, 0.9, 0.4, 0.3, 0.8];
        for form in [AdvectionForm::Paper, AdvectionForm::Conservative] {
            for supg in [false, true] {
                let k = TransportCoefficients {
                    diffusivity: 0.1,
                    form,
                    supg,
                };
                let p = some_point();
                let (mut a, mut b) = ([[0.0; NODES]; NODES], [0.0; NODES]);
                transport_point(&k, &p, 0.5, 0.6, 0.1, &mut a, &mut b);
                let (mut y, mut load) = ([0.0; NODES], [0.0; NODES]);
                transport_action(&k, &p, 0.5, &c, &mut y);
                transport_load(&k, &p, 0.5, 0.6, 0.1, &mut load);
                for i in 0..NODES {
                    let ac: f64 = (0..NODES).map(|j| a[i][j] * c[j]).sum();
                    assert!(
                        (y[i] - ac).abs() < 1e-14 * ac.abs().max(1.0),
                        "{form:?} {supg}"
                    );
                    assert!((load[i] - b[i]).abs() < 1e-15, "{form:?} {supg}");
                }
            }
        }
    }

    #[test]
    fn streamline_length_of_a_unit_cube_is_its_edge_along_an_axis() {
        // Unit cube, centre point: ∂Nₐ/∂x = ±¼ in each direction.
        let grad = crate::fem::hex::NODE_XI.map(|[a, b, c]| DVec3::new(a, b, c) * 0.25);
        let h = streamline_length(DVec3::X * 3.0, &grad).unwrap();
        assert!((h - 1.0).abs() < 1e-14);
        // Along the diagonal: Σ|v·∇Nₐ| = 3 for |v| = √3, so h = 2/√3 (not the diagonal √3).
        let h = streamline_length(DVec3::ONE, &grad).unwrap();
        assert!((h - 2.0 / 3f64.sqrt()).abs() < 1e-14);
        assert_eq!(streamline_length(DVec3::ZERO, &grad), None);
    }
}
