//! The Chebyshev polynomial preconditioner and smoother: which part of the spectrum of D⁻¹K it
//! damps (`ChebyshevPolynomial`), and the recurrence that applies it over a vector space
//! (`Chebyshev`, Saad alg. 12.1).
//!
//! The high-frequency modes the smoother must damp before a coarse level can correct the rest
//! span, in D⁻¹K (D the nodal blocks), from the dilatational ones near λ_max down to the shear
//! ones near λ_max μ/(λ + 2μ): the ratio of the shear to the P-wave modulus. At ν = 0.3 that is
//! λ_max/3.5; at ν = 0.49 it is λ_max/51. A polynomial fitted to [λ_max/30, λ_max] leaves the
//! shear modes of a nearly incompressible solid undamped, and the V-cycle's iteration counts
//! then grow with the mesh (BENCHMARKS.md, "The smoother's interval").

use super::operator::{LinearOperator, Preconditioner};
use super::space::VectorSpace;
use crate::physics::material::NeoHookean;

/// The polynomial's degree (it applies D⁻¹ `degree` times and K `degree` − 1 times) and the
/// interval [λ_max / range, λ_max] of D⁻¹K it fits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChebyshevPolynomial {
    pub degree: usize,
    pub range: f64,
}

/// How far below the shear modes' eigenvalue λ_max μ/(λ + 2μ) the interval reaches …
const SHEAR_MARGIN: f64 = 20.0;
/// … and the degree at range 30 (the degree grows as range^(1/4) from there).
const DEGREE_AT_30: f64 = 4.0;
/// The highest degree a case may ask for, or a range give.
pub const MAX_DEGREE: usize = 64;

impl ChebyshevPolynomial {
    /// For `material`: range 20 (λ + 2μ)/μ, the interval reaching well below the shear modes
    /// (70 at ν = 0.3, 1020 at ν = 0.49), and the degree `with_range` gives it (5 and 10).
    /// Both factors are measured, not derived: at ν = 0.49 a range of 300 leaves the V-cycle's
    /// iteration counts growing with the mesh, degree 8 over range 1000 smooths too weakly and
    /// degree 13 costs more than it saves (BENCHMARKS.md, "The smoother's interval").
    pub fn for_material(material: &NeoHookean) -> Self {
        let p_over_s = (material.lambda + 2.0 * material.mu) / material.mu;
        Self::with_range(SHEAR_MARGIN * p_over_s)
    }

    /// Over [λ_max / range, λ_max], of degree 4 (range / 30)^(1/4) rounded, within
    /// 2..=MAX_DEGREE.
    pub fn with_range(range: f64) -> Self {
        let degree = (DEGREE_AT_30 * (range / 30.0).powf(0.25)).round() as usize;
        ChebyshevPolynomial {
            degree: degree.clamp(2, MAX_DEGREE),
            range,
        }
    }

    /// "degree 10 over [λ_max/1022, λ_max]", say.
    pub fn describe(&self) -> String {
        let range = match self.range >= 100.0 {
            true => format!("{:.0}", self.range),
            false => format!("{}", (10.0 * self.range).round() / 10.0),
        };
        format!("degree {} over [λ_max/{range}, λ_max]", self.degree)
    }

    /// The recurrence for λ_max of D⁻¹K: the interval's centre θ, and per step the factors
    /// (ρ'ρ, 2ρ'/δ) of d ← ρ'ρ d + (2ρ'/δ) D⁻¹(r − K z), from d = D⁻¹r/θ; δ is the interval's
    /// half-width, σ = θ/δ, ρ = 1/σ at first and ρ' = 1/(2σ − ρ).
    pub fn steps(&self, lambda_max: f64) -> (f64, Vec<(f64, f64)>) {
        let lambda_min = lambda_max / self.range;
        let theta = 0.5 * (lambda_max + lambda_min);
        let delta = 0.5 * (lambda_max - lambda_min);
        let sigma = theta / delta;
        let mut rho = 1.0 / sigma;
        let steps = (1..self.degree)
            .map(|_| {
                let rho_next = 1.0 / (2.0 * sigma - rho);
                let step = (rho_next * rho, 2.0 * rho_next / delta);
                rho = rho_next;
                step
            })
            .collect();
        (theta, steps)
    }
}

/// z = p(D⁻¹K) D⁻¹ r: the polynomial for one λ_max of D⁻¹K, with its work vectors. Saad alg.
/// 12.1 on D⁻¹K z = D⁻¹r from z = 0 over [λ_min, λ_max]: d = D⁻¹r/θ, z = d, then per step
/// d ← ρ'ρ d + (2ρ'/δ) D⁻¹(r − K z), z ← z + d. A fixed polynomial, so M⁻¹ is symmetric where
/// K and D are, and CG can use it.
pub struct Chebyshev<S: VectorSpace> {
    polynomial: ChebyshevPolynomial,
    lambda_max: f64,
    theta: f64,
    steps: Vec<(f64, f64)>,
    d: S::Vector,
    residual: S::Vector,
    scaled: S::Vector,
}

impl<S: VectorSpace> Chebyshev<S> {
    pub fn new(space: &mut S, polynomial: ChebyshevPolynomial, lambda_max: f64) -> Self {
        let (theta, steps) = polynomial.steps(lambda_max);
        Chebyshev {
            polynomial,
            lambda_max,
            theta,
            steps,
            d: space.zeros(),
            residual: space.zeros(),
            scaled: space.zeros(),
        }
    }

    /// The same vectors for another polynomial or λ_max.
    pub fn set(&mut self, polynomial: ChebyshevPolynomial, lambda_max: f64) {
        (self.theta, self.steps) = polynomial.steps(lambda_max);
        (self.polynomial, self.lambda_max) = (polynomial, lambda_max);
    }

    pub fn polynomial(&self) -> ChebyshevPolynomial {
        self.polynomial
    }

    pub fn lambda_max(&self) -> f64 {
        self.lambda_max
    }

    /// z = p(D⁻¹K) D⁻¹ r.
    pub fn apply<K, D>(
        &mut self,
        space: &mut S,
        k: &mut K,
        d_inv: &mut D,
        r: &S::Vector,
        z: &mut S::Vector,
    ) -> Result<(), K::Error>
    where
        K: LinearOperator<S>,
        D: Preconditioner<S>,
        K::Error: From<D::Error>,
    {
        let (d, residual, scaled) = (&mut self.d, &mut self.residual, &mut self.scaled);
        d_inv.apply(space, r, d)?;
        space.scale(1.0 / self.theta, d);
        space.copy(d, z);
        for &(keep, add) in &self.steps {
            k.apply(space, z, residual)?;
            space.xpay(r, -1.0, residual);
            d_inv.apply(space, residual, scaled)?;
            space.axpby(add, scaled, keep, d);
            space.axpy(1.0, d, z);
        }
        Ok(())
    }
}

/// The Chebyshev polynomial as a preconditioner: z = p(D⁻¹K) D⁻¹ r with its K and D⁻¹.
pub struct ChebyshevPreconditioner<'a, S: VectorSpace, K, D> {
    pub chebyshev: &'a mut Chebyshev<S>,
    pub k: K,
    pub d_inv: D,
}

impl<S, K, D> Preconditioner<S> for ChebyshevPreconditioner<'_, S, K, D>
where
    S: VectorSpace,
    K: LinearOperator<S>,
    D: Preconditioner<S>,
    K::Error: From<D::Error>,
{
    type Error = K::Error;
    fn apply(&mut self, space: &mut S, r: &S::Vector, z: &mut S::Vector) -> Result<(), K::Error> {
        self.chebyshev
            .apply(space, &mut self.k, &mut self.d_inv, r, z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn material(nu: f64) -> NeoHookean {
        NeoHookean::from_young_poisson(1.0, nu)
    }

    #[test]
    fn a_compressible_solid_gets_a_short_interval_and_a_low_degree() {
        let p = ChebyshevPolynomial::for_material(&material(0.3));
        // (λ + 2μ)/μ = 2(1 − ν)/(1 − 2ν) = 3.5.
        assert!((p.range - 70.0).abs() < 1e-9, "{p:?}");
        assert_eq!(p.degree, 5);
        assert_eq!(ChebyshevPolynomial::with_range(30.0).degree, 4);
        assert_eq!(ChebyshevPolynomial::with_range(1e12).degree, MAX_DEGREE);
    }

    #[test]
    fn nearly_incompressible_solids_reach_below_their_shear_modes() {
        let p = ChebyshevPolynomial::for_material(&material(0.49));
        // (λ + 2μ)/μ = 2(1 − ν)/(1 − 2ν) = 51.
        assert!((p.range - 1020.0).abs() < 1e-9, "{p:?}");
        assert_eq!(p.degree, 10);
    }

    /// The steps applied to a scalar D⁻¹K = x (D = 1) give z = p(x) r with an error factor
    /// 1 − x p(x) that stays within the Chebyshev bound 1/T_k(σ) over the interval, and reaches
    /// it.
    #[test]
    fn the_steps_damp_the_interval_by_the_chebyshev_bound() {
        for p in [
            ChebyshevPolynomial::with_range(30.0),
            ChebyshevPolynomial::for_material(&material(0.49)),
        ] {
            let lambda_max = 2.5;
            let (theta, steps) = p.steps(lambda_max);
            let error = |x: f64| {
                let mut d = 1.0 / theta;
                let mut z = d;
                for &(keep, add) in &steps {
                    d = keep * d + add * (1.0 - x * z);
                    z += d;
                }
                1.0 - x * z
            };
            let (lo, hi) = (lambda_max / p.range, lambda_max);
            let sigma = (hi + lo) / (hi - lo);
            let bound = 1.0 / (p.degree as f64 * sigma.acosh()).cosh();
            let worst = (0..=1000)
                .map(|i| error(lo + (hi - lo) * i as f64 / 1000.0).abs())
                .fold(0.0, f64::max);
            assert!(worst <= bound * (1.0 + 1e-9), "{p:?}: {worst} > {bound}");
            assert!(worst > 0.9 * bound, "{p:?}: {worst} well below {bound}");
        }
    }
}
