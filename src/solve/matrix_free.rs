//! The matrix-free linear solve inside Newton: Krylov iterations on the backend's tangent
//! product K(u) v, preconditioned by what the backend evaluates without assembling K — its
//! diagonal (Jacobi) or its nodal 3 × 3 blocks (block Jacobi). CG for the symmetric
//! `consistent` tangent, stopping at negative curvature (past a bifurcation K is indefinite:
//! the iterate so far, or the preconditioned gradient on the first iteration, is still a descent
//! direction for the energy line search); restarted GMRES for the nonsymmetric `paper` form.

use super::krylov::{dot, gmres, norm};
use super::linear::LinearOutcome;
use crate::backend::{Backend, StateError};
use crate::fem::dofs::DIM;
use crate::physics::mechanics::StressForm;
use glam::DMat3;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KrylovMethod {
    Cg,
    Gmres,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preconditioner {
    Jacobi,
    BlockJacobi,
}

/// Iterations a solve may take (CG; GMRES restarts every `GMRES_RESTART`).
const MAX_ITERATIONS: usize = 4000;
const GMRES_RESTART: usize = 60;

pub struct MatrixFree {
    pub method: KrylovMethod,
    pub preconditioner: Preconditioner,
}

/// M⁻¹ for the current u.
enum Inverse {
    Diagonal(Vec<f64>),
    /// Per free dof: its node's block row restricted to the free dofs, as (free index, value).
    Blocks(Vec<Vec<(usize, f64)>>),
}

impl Inverse {
    fn apply(&self, r: &[f64], z: &mut [f64]) {
        match self {
            Inverse::Diagonal(d) => {
                for ((zi, ri), di) in z.iter_mut().zip(r).zip(d) {
                    *zi = ri * di;
                }
            }
            Inverse::Blocks(rows) => {
                for (zi, row) in z.iter_mut().zip(rows) {
                    *zi = row.iter().map(|&(j, b)| b * r[j]).sum();
                }
            }
        }
    }
}

impl MatrixFree {
    /// CG for `consistent`, GMRES for `paper`; block Jacobi.
    pub fn for_form(form: StressForm) -> Self {
        MatrixFree {
            method: match form {
                StressForm::Consistent => KrylovMethod::Cg,
                StressForm::Paper => KrylovMethod::Gmres,
            },
            preconditioner: Preconditioner::BlockJacobi,
        }
    }

    fn inverse(&self, backend: &mut dyn Backend, u: &[f64]) -> Result<Inverse, StateError> {
        let n = u.len();
        match self.preconditioner {
            Preconditioner::Jacobi => {
                let mut d = vec![0.0; n];
                backend.diagonal(u, &mut d)?;
                Ok(Inverse::Diagonal(
                    d.iter()
                        .map(|&x| if x != 0.0 { 1.0 / x.abs() } else { 1.0 })
                        .collect(),
                ))
            }
            Preconditioner::BlockJacobi => {
                let dofs = &backend.problem().dofs;
                let n_nodes = dofs.n_dofs() / DIM;
                let dof_of_free = dofs.dof_of_free().to_vec();
                let free: Vec<Option<usize>> = (0..dofs.n_dofs()).map(|d| dofs.free(d)).collect();
                let mut blocks = vec![0.0; 9 * n_nodes];
                backend.block_diagonal(u, &mut blocks)?;
                let rows = dof_of_free
                    .iter()
                    .map(|&dof| {
                        let (node, i) = (dof as usize / DIM, dof as usize % DIM);
                        // The block over the node's free components, identity elsewhere.
                        let b = &blocks[9 * node..9 * node + 9];
                        let mut m = DMat3::from_cols_slice(b);
                        for c in 0..DIM {
                            if free[DIM * node + c].is_none() {
                                for k in 0..DIM {
                                    m.col_mut(c)[k] = if k == c { 1.0 } else { 0.0 };
                                    m.col_mut(k)[c] = if k == c { 1.0 } else { 0.0 };
                                }
                            }
                        }
                        let inv = m.inverse();
                        (0..DIM)
                            .filter_map(|j| free[DIM * node + j].map(|f| (f, inv.col(j)[i])))
                            .collect()
                    })
                    .collect();
                Ok(Inverse::Blocks(rows))
            }
        }
    }

    /// x ≈ K(u)⁻¹ b to relative residual `rtol` (x starts at zero).
    pub fn solve(
        &mut self,
        backend: &mut dyn Backend,
        u: &[f64],
        b: &[f64],
        x: &mut [f64],
        rtol: f64,
    ) -> Result<LinearOutcome, String> {
        let m = self.inverse(backend, u).map_err(|e| e.to_string())?;
        x.fill(0.0);
        let mut failure = None;
        let outcome = match self.method {
            KrylovMethod::Cg => cg(backend, u, &m, b, x, rtol),
            KrylovMethod::Gmres => {
                let mut z = vec![0.0; b.len()];
                let out = gmres(
                    |v, y| {
                        if let Err(e) = backend.apply_tangent(u, v, y) {
                            failure = Some(e);
                            y.fill(0.0);
                        }
                    },
                    |r| {
                        m.apply(r, &mut z);
                        r.copy_from_slice(&z);
                    },
                    b,
                    x,
                    rtol,
                    MAX_ITERATIONS,
                    GMRES_RESTART,
                );
                Ok((out.iterations, out.converged, out.relative_residual))
            }
        };
        if let Some(e) = failure {
            return Err(e.to_string());
        }
        let (iterations, converged, relative) = outcome.map_err(|e| e.to_string())?;
        // An unconverged solve that still reduced the residual is an inexact Newton step.
        if !converged && (relative.is_nan() || relative >= 0.5) {
            return Err(format!(
                "{:?} stopped at relative residual {relative:.2e} after {iterations} iterations",
                self.method
            ));
        }
        Ok(LinearOutcome {
            iterations,
            refactored: false,
        })
    }
}

/// Preconditioned CG (Saad alg. 9.1) with a negative-curvature exit. Returns (iterations,
/// converged or stopped at negative curvature, relative residual).
fn cg(
    backend: &mut dyn Backend,
    u: &[f64],
    m: &Inverse,
    b: &[f64],
    x: &mut [f64],
    rtol: f64,
) -> Result<(usize, bool, f64), StateError> {
    let n = b.len();
    let b_norm = norm(b);
    if b_norm == 0.0 {
        return Ok((0, true, 0.0));
    }
    let mut r = b.to_vec();
    let mut z = vec![0.0; n];
    m.apply(&r, &mut z);
    let mut p = z.clone();
    let mut q = vec![0.0; n];
    let mut rz = dot(&r, &z);
    for k in 0..MAX_ITERATIONS {
        backend.apply_tangent(u, &p, &mut q)?;
        let pq = dot(&p, &q);
        if pq <= 0.0 {
            if k == 0 {
                // The preconditioned gradient: a descent direction, scaled to the first step.
                x.copy_from_slice(&z);
            }
            return Ok((k + 1, true, norm(&r) / b_norm));
        }
        let alpha = rz / pq;
        for i in 0..n {
            x[i] += alpha * p[i];
            r[i] -= alpha * q[i];
        }
        let rel = norm(&r) / b_norm;
        if rel <= rtol {
            return Ok((k + 1, true, rel));
        }
        m.apply(&r, &mut z);
        let rz_next = dot(&r, &z);
        let beta = rz_next / rz;
        rz = rz_next;
        for i in 0..n {
            p[i] = z[i] + beta * p[i];
        }
    }
    Ok((MAX_ITERATIONS, false, norm(&r) / b_norm))
}
