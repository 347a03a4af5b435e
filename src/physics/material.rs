//! Compressible neo-Hookean material (paper eq. 2b, design.md section 1).

use super::log::ln_1p;
use super::tensor::{ddot, trace};
use glam::DMat3;

/// Lamé parameters λ, μ in Pa.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NeoHookean {
    pub lambda: f64,
    pub mu: f64,
}

/// The elastic deformation Fe at a point with what every formula below needs of it.
#[derive(Clone, Copy, Debug)]
pub struct ElasticState {
    pub fe: DMat3,
    /// He = Fe − I, formed without cancellation (see `mechanics::elastic_state`).
    pub he: DMat3,
    /// Fe⁻ᵀ.
    pub fe_inv_t: DMat3,
    /// Je − 1, carried separately so that W and Pe keep their digits near Je = 1.
    pub je_minus_1: f64,
}

impl ElasticState {
    /// Fe = I.
    pub const IDENTITY: ElasticState = ElasticState {
        fe: DMat3::IDENTITY,
        he: DMat3::ZERO,
        fe_inv_t: DMat3::IDENTITY,
        je_minus_1: 0.0,
    };

    pub fn je(&self) -> f64 {
        1.0 + self.je_minus_1
    }
}

impl NeoHookean {
    /// From Young's modulus E and Poisson's ratio ν.
    pub fn from_young_poisson(e: f64, nu: f64) -> Self {
        NeoHookean {
            lambda: e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)),
            mu: e / (2.0 * (1.0 + nu)),
        }
    }

    /// ν = λ / (2 (λ + μ)).
    pub fn poisson_ratio(&self) -> f64 {
        self.lambda / (2.0 * (self.lambda + self.mu))
    }

    /// W(Fe) = λ/4 (Je² − 1) − (λ/2 + μ) ln Je + μ/2 (Fe:Fe − 3)   (paper eq. 2b,
    /// with det FeᵀFe = Je²). Fe:Fe − 3 = 2 tr He + He:He and ln Je = log1p(Je − 1).
    pub fn strain_energy(&self, s: &ElasticState) -> f64 {
        let jm1 = s.je_minus_1;
        let je2_minus_1 = jm1 * (jm1 + 2.0);
        let ln_je = ln_1p(jm1);
        self.lambda / 4.0 * je2_minus_1 - (self.lambda / 2.0 + self.mu) * ln_je
            + self.mu / 2.0 * (2.0 * trace(&s.he) + ddot(&s.he, &s.he))
    }

    /// Pe = ∂W/∂Fe = μ (Fe − Fe⁻ᵀ) + λ/2 (Je² − 1) Fe⁻ᵀ   (paper eq. 3a).
    pub fn stress(&self, s: &ElasticState) -> DMat3 {
        let jm1 = s.je_minus_1;
        let je2_minus_1 = jm1 * (jm1 + 2.0);
        (s.fe - s.fe_inv_t) * self.mu + s.fe_inv_t * (self.lambda / 2.0 * je2_minus_1)
    }

    /// dPe = μ dFe + λ Je² (Fe⁻ᵀ:dFe) Fe⁻ᵀ − (λ/2 (Je² − 1) − μ) Fe⁻ᵀ dFeᵀ Fe⁻ᵀ,
    /// the linearisation of `stress` in the direction dFe.
    pub fn stress_increment(&self, s: &ElasticState, dfe: &DMat3) -> DMat3 {
        let jm1 = s.je_minus_1;
        let je2 = (1.0 + jm1) * (1.0 + jm1);
        let je2_minus_1 = jm1 * (jm1 + 2.0);
        let fit = s.fe_inv_t;
        let vol = ddot(&fit, dfe);
        *dfe * self.mu + fit * (self.lambda * je2 * vol)
            - fit * dfe.transpose() * fit * (self.lambda / 2.0 * je2_minus_1 - self.mu)
    }
}
