//! Tangential growth of the cortex (paper eqs. 1a, 1b, design.md section 1).

use super::tensor::outer;
use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

/// The growth law g(f): the in-plane stretch of Fg as a function of f = max(1, c / c_cr).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GrowthLaw {
    /// g = 1 / (2 − f), the paper's eq. 1a; singular at f = 2.
    Paper,
    /// g = f.
    Linear,
    /// g = √f, the form in the authors' published code.
    Sqrt,
}

/// f(c) = max(1, c / c_cr) (paper eq. 1b): growth starts once the cells exceed their initial
/// concentration c_cr.
pub fn growth_factor(c: f64, c_cr: f64) -> f64 {
    (c / c_cr).max(1.0)
}

/// g(f) for the chosen law. Callers keep f below `growth.f_max` < 2, so the paper law is finite.
pub fn growth_stretch(law: GrowthLaw, f: f64) -> f64 {
    match law {
        GrowthLaw::Paper => 1.0 / (2.0 - f),
        GrowthLaw::Linear => f,
        GrowthLaw::Sqrt => f.sqrt(),
    }
}

/// The unit normal N of the concentric ellipsoid through X, ∇ρ/|∇ρ| with
/// ρ(X) = √((X₁/α)² + (X₂/β)² + (X₃/γ)²): N ∝ (X₁/α², X₂/β², X₃/γ²). Radial on the sphere.
pub fn ellipsoidal_normal(axes: DVec3, x: DVec3) -> DVec3 {
    (x / (axes * axes)).normalize()
}

/// Fg = g (I − N⊗N) + N⊗N at one point: in-plane stretch g about the unit normal N.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TangentialGrowth {
    pub g: f64,
    pub normal: DVec3,
}

impl TangentialGrowth {
    /// Fg⁻¹ = (1/g)(I − N⊗N) + N⊗N, symmetric.
    pub fn inverse(&self) -> DMat3 {
        let nn = outer(self.normal, self.normal);
        (DMat3::IDENTITY - nn) * (1.0 / self.g) + nn
    }

    /// Fg⁻¹ − I = (1/g − 1)(I − N⊗N), formed without cancellation.
    pub fn inverse_minus_identity(&self) -> DMat3 {
        let nn = outer(self.normal, self.normal);
        (DMat3::IDENTITY - nn) * ((1.0 - self.g) / self.g)
    }

    /// Jg = det Fg = g².
    pub fn jacobian(&self) -> f64 {
        self.g * self.g
    }

    /// Jg − 1 = (g − 1)(g + 1).
    pub fn jacobian_minus_1(&self) -> f64 {
        (self.g - 1.0) * (self.g + 1.0)
    }
}
