//! Restarted GMRES with right preconditioning (Saad, Iterative Methods for Sparse Linear
//! Systems, alg. 9.5), keeping the preconditioned basis Zⱼ = M⁻¹Vⱼ (so x += Z y needs no further
//! preconditioner application), the small least-squares problem solved by Givens rotations.
//! The Arnoldi step orthogonalises by modified Gram–Schmidt (one synchronisation per basis
//! vector) or by classical Gram–Schmidt applied twice (as stable, and each pass is one batch of
//! dot products: what a device wants).
//!
//! A non-finite Hessenberg entry (the operator or the preconditioner made NaN or ∞) stops the
//! solve with x as the last restart left it.

use super::operator::{LinearOperator, Preconditioner};
use super::outcome::{KrylovOutcome, KrylovStop};
use super::space::VectorSpace;

/// The restart length sulcus's GMRES solves use: 60 basis vectors.
pub const RESTART: usize = 60;

/// How the Arnoldi step orthogonalises w = A M⁻¹ Vₖ against V₀ … Vₖ.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Orthogonalisation {
    /// hᵢ = w · Vᵢ, w ← w − hᵢ Vᵢ, one basis vector after another.
    ModifiedGramSchmidt,
    /// h = Vᵀw, w ← w − V h, twice (CGS2).
    ClassicalTwice,
}

/// GMRES(`restart`) with `orthogonalisation`, and its vectors: the basis V₀ … V_m, the
/// preconditioned Z₀ … Z_{m−1} and w, made once and kept across solves (on a device, buffers
/// made and bound once).
pub struct Gmres<S: VectorSpace> {
    pub restart: usize,
    pub orthogonalisation: Orthogonalisation,
    basis: Vec<S::Vector>,
    preconditioned: Vec<S::Vector>,
    w: S::Vector,
}

impl<S: VectorSpace> Gmres<S> {
    pub fn new(space: &mut S, restart: usize, orthogonalisation: Orthogonalisation) -> Self {
        let restart = restart.max(1);
        Gmres {
            restart,
            orthogonalisation,
            basis: (0..=restart).map(|_| space.zeros()).collect(),
            preconditioned: (0..restart).map(|_| space.zeros()).collect(),
            w: space.zeros(),
        }
    }

    /// Solves A x = b from the x given, until ‖b − A x‖ ≤ rtol ‖b‖ or `max_iterations`.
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
        let b_norm = space.norm(b);
        if b_norm == 0.0 {
            space.clear(x);
            return Ok(KrylovOutcome::zero_rhs());
        }
        if !b_norm.is_finite() {
            return Ok(KrylovOutcome::new(KrylovStop::NonFinite, 0, f64::NAN));
        }
        let orthogonalisation = self.orthogonalisation;
        let (basis, preconditioned, w) = (&mut self.basis, &mut self.preconditioned, &mut self.w);
        let mut iterations = 0;
        loop {
            // V₀ = (b − A x)/β.
            a.apply(space, x, w)?;
            space.xpay(b, -1.0, w);
            let beta = space.norm(w);
            let relative = beta / b_norm;
            if !relative.is_finite() {
                return Ok(KrylovOutcome::new(
                    KrylovStop::NonFinite,
                    iterations,
                    relative,
                ));
            }
            if relative <= rtol || iterations >= max_iterations {
                let stop = match relative <= rtol {
                    true => KrylovStop::Converged,
                    false => KrylovStop::IterationLimit,
                };
                return Ok(KrylovOutcome::new(stop, iterations, relative));
            }
            space.copy(w, &mut basis[0]);
            space.scale(1.0 / beta, &mut basis[0]);
            let steps = self.restart.min(max_iterations - iterations);
            let mut hessenberg = Hessenberg::new(steps, beta);
            let mut k = 0;
            while k < steps {
                m.apply(space, &basis[k], &mut preconditioned[k])?;
                a.apply(space, &preconditioned[k], w)?;
                let column = orthogonalise(orthogonalisation, space, &basis[..=k], w);
                if !column.iter().all(|h| h.is_finite()) {
                    let relative = hessenberg.residual(k) / b_norm;
                    return Ok(KrylovOutcome::new(
                        KrylovStop::NonFinite,
                        iterations,
                        relative,
                    ));
                }
                let next = column[k + 1];
                hessenberg.push(k, &column);
                if next > 0.0 {
                    space.copy(w, &mut basis[k + 1]);
                    space.scale(1.0 / next, &mut basis[k + 1]);
                }
                k += 1;
                iterations += 1;
                if hessenberg.residual(k) / b_norm <= rtol || next == 0.0 {
                    break;
                }
            }
            // x += Z y with H y = g (upper triangular, k × k).
            for (yi, zi) in hessenberg.solution(k).iter().zip(preconditioned.iter()) {
                space.axpy(*yi, zi, x);
            }
        }
    }
}

/// Orthogonalises w against `basis` in place; returns the Hessenberg column
/// (h₀ₖ … hₖₖ, ‖w‖).
fn orthogonalise<S: VectorSpace>(
    orthogonalisation: Orthogonalisation,
    space: &mut S,
    basis: &[S::Vector],
    w: &mut S::Vector,
) -> Vec<f64> {
    let mut column = match orthogonalisation {
        Orthogonalisation::ModifiedGramSchmidt => {
            let mut h = Vec::with_capacity(basis.len() + 1);
            for v in basis {
                let hi = space.dot(w, v);
                space.axpy(-hi, v, w);
                h.push(hi);
            }
            h
        }
        Orthogonalisation::ClassicalTwice => {
            let mut h = vec![0.0; basis.len()];
            for _ in 0..2 {
                let pairs: Vec<_> = basis.iter().map(|v| (v, &*w)).collect();
                let pass = space.dots(&pairs);
                for (v, p) in basis.iter().zip(&pass) {
                    space.axpy(-p, v, w);
                }
                h.iter_mut().zip(&pass).for_each(|(hi, p)| *hi += p);
            }
            h
        }
    };
    column.push(space.norm(w));
    column
}

/// The Hessenberg matrix of one restart cycle, reduced to upper triangular form by Givens
/// rotations as its columns arrive, and the rotated right-hand side g (β e₁ at first), whose
/// entry k is the residual norm after k steps.
pub struct Hessenberg {
    h: Vec<Vec<f64>>,
    cs: Vec<f64>,
    sn: Vec<f64>,
    g: Vec<f64>,
}

impl Hessenberg {
    /// For `steps` columns and ‖r₀‖ = beta.
    pub fn new(steps: usize, beta: f64) -> Self {
        let mut g = vec![0.0; steps + 1];
        g[0] = beta;
        Hessenberg {
            h: vec![vec![0.0; steps]; steps + 1],
            cs: vec![0.0; steps],
            sn: vec![0.0; steps],
            g,
        }
    }

    /// Takes column k (h₀ₖ … hₖ₊₁,ₖ): applies the earlier rotations to it, makes the rotation
    /// that zeroes hₖ₊₁,ₖ and applies it to g.
    pub fn push(&mut self, k: usize, column: &[f64]) {
        let (h, cs, sn, g) = (&mut self.h, &mut self.cs, &mut self.sn, &mut self.g);
        for (i, &value) in column.iter().enumerate() {
            h[i][k] = value;
        }
        for i in 0..k {
            let t = cs[i] * h[i][k] + sn[i] * h[i + 1][k];
            h[i + 1][k] = -sn[i] * h[i][k] + cs[i] * h[i + 1][k];
            h[i][k] = t;
        }
        let denom = h[k][k].hypot(h[k + 1][k]);
        (cs[k], sn[k]) = if denom == 0.0 {
            (1.0, 0.0)
        } else {
            (h[k][k] / denom, h[k + 1][k] / denom)
        };
        h[k][k] = denom;
        h[k + 1][k] = 0.0;
        g[k + 1] = -sn[k] * g[k];
        g[k] *= cs[k];
    }

    /// The residual norm after k steps, |gₖ|.
    pub fn residual(&self, k: usize) -> f64 {
        self.g[k].abs()
    }

    /// y with H y = g over the leading k × k triangle.
    pub fn solution(&self, k: usize) -> Vec<f64> {
        let (h, g) = (&self.h, &self.g);
        let mut y = vec![0.0; k];
        for i in (0..k).rev() {
            let s: f64 = (i + 1..k).map(|j| h[i][j] * y[j]).sum();
            y[i] = (g[i] - s) / h[i][i];
        }
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::operator::HostFn;
    use crate::linalg::{HostSpace, KrylovStop};

    /// 4 on the diagonal, −1.5 below, −0.5 above.
    fn nonsymmetric(x: &[f64], y: &mut [f64]) {
        let n = x.len();
        for i in 0..n {
            y[i] = 4.0 * x[i]
                - if i > 0 { 1.5 * x[i - 1] } else { 0.0 }
                - if i + 1 < n { 0.5 * x[i + 1] } else { 0.0 };
        }
    }

    fn copy(r: &[f64], z: &mut [f64]) {
        z.copy_from_slice(r)
    }

    /// A nonsymmetric tridiagonal system with a known solution, no preconditioner, restarts, by
    /// both orthogonalisations.
    #[test]
    fn gmres_solves_a_nonsymmetric_system_through_restarts() {
        let n = 200;
        let exact: Vec<f64> = (0..n).map(|i| (i as f64 * 0.1).sin()).collect();
        let mut b = vec![0.0; n];
        nonsymmetric(&exact, &mut b);
        for orthogonalisation in [
            Orthogonalisation::ModifiedGramSchmidt,
            Orthogonalisation::ClassicalTwice,
        ] {
            let mut x = vec![0.0; n];
            let space = &mut HostSpace::new(n);
            let Ok(out) = Gmres::new(space, 10, orthogonalisation).solve(
                space,
                &mut HostFn(nonsymmetric),
                &mut HostFn(copy),
                &b,
                &mut x,
                1e-12,
                500,
            );
            assert_eq!(out.stop, KrylovStop::Converged, "{out:?}");
            assert!(out.iterations > 10, "needs restarts: {out:?}");
            let err = (x.iter().zip(&exact))
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(err < 1e-10, "{orthogonalisation:?}: error {err}");
        }
    }

    #[test]
    fn an_exact_preconditioner_converges_in_one_iteration() {
        let d: Vec<f64> = (1..=50).map(|i| i as f64).collect();
        let b: Vec<f64> = (0..50).map(|i| (i as f64).cos()).collect();
        let mut x = vec![0.0; 50];
        let space = &mut HostSpace::new(50);
        let Ok(out) = Gmres::new(space, 10, Orthogonalisation::ModifiedGramSchmidt).solve(
            space,
            &mut HostFn(|x: &[f64], y: &mut [f64]| {
                y.iter_mut()
                    .zip(x)
                    .zip(&d)
                    .for_each(|((yi, xi), di)| *yi = di * xi)
            }),
            &mut HostFn(|r: &[f64], z: &mut [f64]| {
                z.iter_mut()
                    .zip(r)
                    .zip(&d)
                    .for_each(|((zi, ri), di)| *zi = ri / di)
            }),
            &b,
            &mut x,
            1e-13,
            10,
        );
        assert_eq!(out.iterations, 1);
        assert!(out.converged());
    }

    /// An operator that turns NaN after a few products: the solve stops with `NonFinite` and a
    /// finite iterate, where it once lost a basis vector and indexed past the basis.
    #[test]
    fn a_nan_from_the_operator_stops_the_solve() {
        let n = 40;
        let b = vec![1.0; n];
        for orthogonalisation in [
            Orthogonalisation::ModifiedGramSchmidt,
            Orthogonalisation::ClassicalTwice,
        ] {
            let mut products = 0;
            let mut x = vec![0.0; n];
            let space = &mut HostSpace::new(n);
            let Ok(out) = Gmres::new(space, 5, orthogonalisation).solve(
                space,
                &mut HostFn(|x: &[f64], y: &mut [f64]| {
                    products += 1;
                    nonsymmetric(x, y);
                    if products > 8 {
                        y[3] = f64::NAN;
                    }
                }),
                &mut HostFn(copy),
                &b,
                &mut x,
                1e-14,
                100,
            );
            assert_eq!(out.stop, KrylovStop::NonFinite, "{out:?}");
            assert!(out.iterations < 10, "{out:?}");
            assert!(x.iter().all(|v| v.is_finite()));
        }
    }
}
