//! Growth mechanics at a quadrature point: F = Fe Fg and the two stress forms of design.md.

use super::growth::TangentialGrowth;
use super::material::{ElasticState, NeoHookean};
use super::tensor::det_one_plus_minus_one;
use glam::DMat3;
use serde::{Deserialize, Serialize};

/// Which first Piola–Kirchhoff stress balances Div P = 0 (`mechanics.formulation`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum StressForm {
    /// P = Jg Pe(Fe) Fg⁻ᵀ, E = ∫ Jg W(Fe) dV: variational, symmetric tangent.
    #[default]
    Consistent,
    /// P = Pe(Fe), E = ∫ W(Fe) dV, as the paper writes it (eq. 3a); nonsymmetric tangent.
    Paper,
}

/// Elastic state where det Fe ≤ 0: the deformation has inverted an element.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inverted {
    pub je: f64,
}

/// Fe = F Fg⁻¹ with F = I + H (eq. 2a), and Je − 1 = ((J − 1) − (Jg − 1)) / Jg.
pub fn elastic_state(h: &DMat3, growth: &TangentialGrowth) -> Result<ElasticState, Inverted> {
    elastic_state_with_jacobian(h, det_one_plus_minus_one(h), growth)
}

/// As [`elastic_state`] for an F = I + H whose J − 1 is known already (F-bar sets det F̄ = J₀).
pub fn elastic_state_with_jacobian(
    h: &DMat3,
    j_minus_1: f64,
    growth: &TangentialGrowth,
) -> Result<ElasticState, Inverted> {
    let fg_inv = growth.inverse();
    let je_minus_1 = (j_minus_1 - growth.jacobian_minus_1()) / growth.jacobian();
    if je_minus_1.is_nan() || je_minus_1 <= -1.0 {
        return Err(Inverted {
            je: 1.0 + je_minus_1,
        });
    }
    // He = Fe − I = (Fg⁻¹ − I) + H Fg⁻¹.
    let he = growth.inverse_minus_identity() + *h * fg_inv;
    let fe = DMat3::IDENTITY + he;
    Ok(ElasticState {
        fe,
        he,
        fe_inv_t: fe.inverse().transpose(),
        je_minus_1,
    })
}

/// The F-bar deformation gradient (de Souza Neto et al. 1996, in its mean-dilatation variant):
/// F̄ = (J̄ / J)^{1/3} F with J̄ the element's mean dilatation, so that det F̄ = J̄ is constant in
/// the element and the volumetric response is not over-constrained (no volumetric locking of
/// Q1 as ν → 0.5). Returns H̄ = F̄ − I and α = (J̄ / J)^{1/3}, from H = F − I, J − 1 and J̄ − 1.
pub fn volume_averaged_gradient(h: &DMat3, j_minus_1: f64, j_bar_minus_1: f64) -> (DMat3, f64) {
    let alpha = ((1.0 + j_bar_minus_1) / (1.0 + j_minus_1)).cbrt();
    (*h * alpha + DMat3::IDENTITY * (alpha - 1.0), alpha)
}

/// The total first Piola–Kirchhoff stress P at a point, for either stress form.
pub fn first_piola(
    form: StressForm,
    material: &NeoHookean,
    state: &ElasticState,
    growth: &TangentialGrowth,
) -> DMat3 {
    let pe = material.stress(state);
    match form {
        StressForm::Consistent => pe * growth.inverse() * growth.jacobian(),
        StressForm::Paper => pe,
    }
}

/// dP in the direction dF = Grad δu: dFe = dF Fg⁻¹, then dP = Jg dPe Fg⁻ᵀ or dPe.
pub fn first_piola_increment(
    form: StressForm,
    material: &NeoHookean,
    state: &ElasticState,
    growth: &TangentialGrowth,
    df: &DMat3,
) -> DMat3 {
    let fg_inv = growth.inverse();
    let dpe = material.stress_increment(state, &(*df * fg_inv));
    match form {
        StressForm::Consistent => dpe * fg_inv * growth.jacobian(),
        StressForm::Paper => dpe,
    }
}

/// The energy density per reference volume: Jg W(Fe) (`consistent`) or W(Fe) (`paper`, eq. 14).
pub fn energy_density(
    form: StressForm,
    material: &NeoHookean,
    state: &ElasticState,
    growth: &TangentialGrowth,
) -> f64 {
    let w = material.strain_energy(state);
    match form {
        StressForm::Consistent => growth.jacobian() * w,
        StressForm::Paper => w,
    }
}
