//! Preconditioned conjugate gradients (Saad, Iterative Methods for Sparse Linear Systems, alg.
//! 9.1) from x = 0, with the exits a Newton method needs from it:
//! - pᵀAp ≤ 0 (negative curvature: past a bifurcation the tangent is indefinite): the iterate so
//!   far is a descent direction for the energy, and on the first iteration M⁻¹b is;
//! - rᵀM⁻¹r ≤ 0: the preconditioner is not positive definite, CG cannot use it;
//! - a non-finite pᵀAp, rᵀr or rᵀM⁻¹r: the iterate is the last finite one.
//!
//! Per iteration: one product, one preconditioner application, three dot products in three
//! synchronisations (rᵀr is judged before the preconditioner runs, so the last iteration does
//! not apply it).

use super::operator::{LinearOperator, Preconditioner};
use super::outcome::{KrylovOutcome, KrylovStop};
use super::space::VectorSpace;

/// Solves A x = b to ‖r‖ ≤ rtol ‖b‖ within `max_iterations`; x is overwritten. Its vectors are
/// made for this solve (`Cg` keeps them across solves).
pub fn cg<S, A, M>(
    space: &mut S,
    a: &mut A,
    m: &mut M,
    b: &S::Vector,
    x: &mut S::Vector,
    rtol: f64,
    max_iterations: usize,
) -> Result<KrylovOutcome, A::Error>
where
    S: VectorSpace,
    A: LinearOperator<S>,
    M: Preconditioner<S>,
    A::Error: From<M::Error>,
{
    Cg::new(space).solve(space, a, m, b, x, rtol, max_iterations)
}

/// CG's vectors r, z, p and q, made once and kept across solves (on a device, buffers made and
/// bound once).
pub struct Cg<S: VectorSpace> {
    r: S::Vector,
    z: S::Vector,
    p: S::Vector,
    q: S::Vector,
}

impl<S: VectorSpace> Cg<S> {
    pub fn new(space: &mut S) -> Self {
        Cg {
            r: space.zeros(),
            z: space.zeros(),
            p: space.zeros(),
            q: space.zeros(),
        }
    }

    /// Solves A x = b to ‖r‖ ≤ rtol ‖b‖ within `max_iterations`; x is overwritten.
    #[allow(clippy::too_many_arguments)]
    pub fn solve<A, M>(
        &mut self,
        space: &mut S,
        a: &mut A,
        m: &mut M,
        b: &S::Vector,
        x: &mut S::Vector,
        rtol: f64,
        max_iterations: usize,
    ) -> Result<KrylovOutcome, A::Error>
    where
        A: LinearOperator<S>,
        M: Preconditioner<S>,
        A::Error: From<M::Error>,
    {
        let Cg { r, z, p, q } = self;
        space.clear(x);
        let b_norm = space.norm(b);
        if b_norm == 0.0 {
            return Ok(KrylovOutcome::zero_rhs());
        }
        if !b_norm.is_finite() {
            return Ok(KrylovOutcome::new(KrylovStop::NonFinite, 0, f64::NAN));
        }
        space.copy(b, r);
        m.apply(space, r, z)?;
        let mut rz = space.dot(r, z);
        if let Some(stop) = KrylovStop::preconditioner_breakdown(rz) {
            return Ok(KrylovOutcome::new(stop, 0, 1.0));
        }
        space.copy(z, p);
        let mut relative = 1.0;
        for k in 0..max_iterations {
            a.apply(space, p, q)?;
            let pq = space.dot(p, q);
            if !pq.is_finite() {
                return Ok(KrylovOutcome::new(KrylovStop::NonFinite, k + 1, relative));
            }
            if pq <= 0.0 {
                if k == 0 {
                    space.copy(z, x);
                }
                return Ok(KrylovOutcome::new(
                    KrylovStop::NegativeCurvature,
                    k + 1,
                    relative,
                ));
            }
            let alpha = rz / pq;
            space.axpy(alpha, p, x);
            space.axpy(-alpha, q, r);
            relative = space.norm(r) / b_norm;
            if !relative.is_finite() {
                return Ok(KrylovOutcome::new(KrylovStop::NonFinite, k + 1, relative));
            }
            if relative <= rtol {
                return Ok(KrylovOutcome::new(KrylovStop::Converged, k + 1, relative));
            }
            m.apply(space, r, z)?;
            let rz_next = space.dot(r, z);
            if let Some(stop) = KrylovStop::preconditioner_breakdown(rz_next) {
                return Ok(KrylovOutcome::new(stop, k + 1, relative));
            }
            let beta = rz_next / rz;
            rz = rz_next;
            space.xpay(z, beta, p);
        }
        Ok(KrylovOutcome::new(
            KrylovStop::IterationLimit,
            max_iterations,
            relative,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::HostSpace;
    use crate::linalg::operator::HostFn;

    /// The 1D Laplacian, 2 on the diagonal and −1 beside it, scaled by `sign`.
    fn laplacian(sign: f64) -> impl FnMut(&[f64], &mut [f64]) {
        move |x, y| {
            let n = x.len();
            for i in 0..n {
                let left = if i > 0 { x[i - 1] } else { 0.0 };
                let right = if i + 1 < n { x[i + 1] } else { 0.0 };
                y[i] = sign * (2.0 * x[i] - left - right);
            }
        }
    }

    fn solve(
        a: impl FnMut(&[f64], &mut [f64]),
        m: impl FnMut(&[f64], &mut [f64]),
        n: usize,
    ) -> (KrylovOutcome, Vec<f64>) {
        let b: Vec<f64> = (0..n).map(|i| 1.0 + (i as f64).sin()).collect();
        let mut x = vec![0.0; n];
        let Ok(out) = cg(
            &mut HostSpace::new(n),
            &mut HostFn(a),
            &mut HostFn(m),
            &b,
            &mut x,
            1e-10,
            1000,
        );
        (out, x)
    }

    fn copy(r: &[f64], z: &mut [f64]) {
        z.copy_from_slice(r)
    }

    #[test]
    fn cg_converges_on_a_positive_definite_system_in_at_most_n_iterations() {
        let (out, x) = solve(laplacian(1.0), copy, 30);
        assert_eq!(out.stop, KrylovStop::Converged, "{out:?}");
        assert!(out.iterations <= 30 + 2, "{out:?}");
        let mut ax = vec![0.0; 30];
        laplacian(1.0)(&x, &mut ax);
        let b: Vec<f64> = (0..30).map(|i| 1.0 + (i as f64).sin()).collect();
        let err = ax
            .iter()
            .zip(&b)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-8, "residual {err}");
    }

    #[test]
    fn a_negative_definite_operator_stops_at_once_with_the_preconditioned_rhs() {
        let (out, x) = solve(laplacian(-1.0), copy, 10);
        assert_eq!(out.stop, KrylovStop::NegativeCurvature, "{out:?}");
        assert_eq!(out.iterations, 1);
        assert!(out.converged());
        assert!((x[0] - 1.0).abs() < 1e-15, "x = M⁻¹b: {x:?}");
    }

    #[test]
    fn a_negative_preconditioner_stops_before_any_product() {
        let (out, _) = solve(
            laplacian(1.0),
            |r, z| z.iter_mut().zip(r).for_each(|(z, r)| *z = -r),
            10,
        );
        assert_eq!(out.stop, KrylovStop::IndefinitePreconditioner, "{out:?}");
        assert_eq!(out.iterations, 0);
    }

    /// NaN in the product or in the preconditioner ends the solve as `NonFinite` with a finite
    /// iterate, where pᵀAp = NaN once passed the curvature test and reported an indefinite
    /// preconditioner later.
    #[test]
    fn a_nan_in_the_product_or_the_preconditioner_stops_the_solve() {
        let mut products = 0;
        let nan_product = move |x: &[f64], y: &mut [f64]| {
            products += 1;
            laplacian(1.0)(x, y);
            if products == 3 {
                y[2] = f64::NAN;
            }
        };
        let (out, x) = solve(nan_product, copy, 20);
        assert_eq!(out.stop, KrylovStop::NonFinite, "{out:?}");
        assert_eq!(out.iterations, 3);
        assert!(x.iter().all(|v| v.is_finite()), "{x:?}");

        let mut applications = 0;
        let nan_preconditioner = move |r: &[f64], z: &mut [f64]| {
            applications += 1;
            z.copy_from_slice(r);
            if applications == 2 {
                z[0] = f64::INFINITY;
            }
        };
        let (out, _) = solve(laplacian(1.0), nan_preconditioner, 20);
        assert_eq!(out.stop, KrylovStop::NonFinite, "{out:?}");
        assert!(!out.converged());
    }
}
