//! The linear solve inside Newton on an assembled tangent: a sparse factorisation, kept and
//! reused as the preconditioner of GMRES on later tangents (later Newton iterations, later time
//! steps) until GMRES needs too many iterations with it; then it is refreshed. One
//! factorisation thus serves many solves, which is where the time goes on the CPU.
//!
//! The factor is always a symmetric LBLᵀ (f32, nested dissection). For the nonsymmetric `paper`
//! tangent it is the factor of the symmetric part (K + Kᵀ)/2: the skew part comes from growth
//! alone, is small, and GMRES on K itself absorbs it in a few iterations, at a fraction of the
//! cost of a sparse LU.

use super::matrix_free::MatrixFree;
use super::newton::symmetry_of;
use crate::backend::{Backend, MechanicsProblem, SparseMatrix};
use crate::fem::ordering::nested_dissection;
use crate::linalg::HostSpace;
use crate::linalg::direct::{DirectSolver, FactorError, Symmetry};
use crate::linalg::gmres::{Gmres, Orthogonalisation};
use crate::linalg::operator::HostFn;

/// GMRES iterations beyond which the next solve refactors first.
const REFRESH_ABOVE: usize = 20;
/// GMRES iterations allowed with a stale factorisation before refactoring on the spot.
const MAX_STALE: usize = 30;

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinearOutcome {
    pub iterations: usize,
    pub refactored: bool,
    /// CG stopped at negative curvature (the tangent is indefinite).
    pub negative_curvature: bool,
    /// Wall seconds of the solve spent forming its preconditioner: the assembly and a
    /// factorisation, Chebyshev's λ_max, the multigrid levels.
    pub setup_seconds: f64,
}

/// The linear solve of a Newton iteration: on the assembled tangent (`solver.linear =
/// "direct"`) or matrix-free (`"krylov"`).
pub enum LinearSolver {
    Direct(Box<ReusedFactorization>),
    MatrixFree(MatrixFree),
}

impl LinearSolver {
    /// The reused factorisation for the tangents of `problem`.
    pub fn direct(problem: &MechanicsProblem) -> Self {
        LinearSolver::Direct(Box::new(ReusedFactorization::new(problem)))
    }

    /// The reused factorisation, its symbolic analysis done (`DirectSolver::analyse`).
    pub fn analysed_direct(problem: &MechanicsProblem) -> Result<Self, FactorError> {
        let mut f = ReusedFactorization::new(problem);
        f.direct.analyse(problem.pattern())?;
        Ok(LinearSolver::Direct(Box::new(f)))
    }

    /// Entries of the direct path's factor, once analysed (none on the matrix-free path).
    pub fn factor_entries(&self) -> Option<usize> {
        match self {
            LinearSolver::Direct(f) => f.direct.factor_entries(),
            LinearSolver::MatrixFree(_) => None,
        }
    }

    /// Krylov on tangent products, the method and preconditioner chosen for the stress form.
    pub fn matrix_free(problem: &MechanicsProblem) -> Self {
        LinearSolver::MatrixFree(MatrixFree::for_form(problem.form))
    }

    /// In words (summary.json's `linear_solver`): "direct", or "krylov (<method>, <preconditioner>)".
    pub fn describe(&self) -> String {
        match self {
            LinearSolver::Direct(_) => "direct".into(),
            LinearSolver::MatrixFree(m) => m.describe(),
        }
    }

    pub fn factorizations(&self) -> usize {
        match self {
            LinearSolver::Direct(f) => f.factorizations(),
            LinearSolver::MatrixFree(_) => 0,
        }
    }

    /// After a rejected step: the next direct solve refactors, the next multigrid-preconditioned
    /// one sets its V-cycle up afresh.
    pub fn invalidate(&mut self) {
        match self {
            LinearSolver::Direct(f) => f.invalidate(),
            LinearSolver::MatrixFree(m) => m.invalidate(),
        }
    }

    /// δ ≈ K(u)⁻¹ b to relative residual `rtol`.
    pub fn solve(
        &mut self,
        backend: &mut dyn Backend,
        u: &[f64],
        b: &[f64],
        x: &mut [f64],
        rtol: f64,
    ) -> Result<LinearOutcome, String> {
        match self {
            LinearSolver::Direct(f) => {
                let assembly = std::time::Instant::now();
                let beyond = backend
                    .tangent_beyond_assembly(u)
                    .map_err(|e| e.to_string())?;
                let k = match backend.assemble_tangent(u) {
                    Some(k) => k.map_err(|e| e.to_string())?,
                    None => {
                        return Err(format!(
                            "the {} backend assembles no tangent: set solver.linear = \"krylov\"",
                            backend.name()
                        ));
                    }
                };
                let assembly_seconds = assembly.elapsed().as_secs_f64();
                let outcome = f.solve(k, &beyond, b, x, rtol).map_err(|e| e.to_string())?;
                Ok(LinearOutcome {
                    setup_seconds: assembly_seconds + outcome.setup_seconds,
                    ..outcome
                })
            }
            LinearSolver::MatrixFree(m) => m.solve(backend, u, b, x, rtol),
        }
    }
}

pub struct ReusedFactorization {
    direct: DirectSolver,
    refresh: bool,
    /// For a nonsymmetric tangent: the transpose map of its pattern and room for (K + Kᵀ)/2.
    symmetric_part: Option<(Vec<u32>, SparseMatrix)>,
}

impl ReusedFactorization {
    /// For the tangents of a problem: LBLᵀ in nested-dissection order, of K itself for the
    /// symmetric `consistent` form, of (K + Kᵀ)/2 for `paper`.
    pub fn new(problem: &MechanicsProblem) -> Self {
        let ordering = nested_dissection(&problem.mesh, &problem.dofs);
        let symmetric_part = (symmetry_of(problem.form) == Symmetry::General).then(|| {
            (
                problem.pattern().transpose_positions(),
                SparseMatrix::zeros(problem.pattern().clone()),
            )
        });
        ReusedFactorization {
            direct: DirectSolver::new(Symmetry::Symmetric, Some(ordering)),
            refresh: true,
            symmetric_part,
        }
    }

    /// Factors K, or its symmetric part.
    fn factor(&mut self, a: &SparseMatrix) -> Result<(), FactorError> {
        match &mut self.symmetric_part {
            None => self.direct.factor(a),
            Some((transpose, sym)) => {
                for (k, v) in sym.values.iter_mut().enumerate() {
                    *v = 0.5 * (a.values[k] + a.values[transpose[k] as usize]);
                }
                self.direct.factor(sym)
            }
        }
    }

    pub fn factorizations(&self) -> usize {
        self.direct.factorizations
    }

    /// Forces a fresh factorisation at the next solve (after a rejected step, say).
    pub fn invalidate(&mut self) {
        self.refresh = true;
    }

    /// x = A⁻¹ b to relative residual `rtol`, A the assembled matrix plus the entries
    /// `beyond` (which the factor leaves out).
    pub fn solve(
        &mut self,
        a: &SparseMatrix,
        beyond: &[(u32, u32, f64)],
        b: &[f64],
        x: &mut [f64],
        rtol: f64,
    ) -> Result<LinearOutcome, FactorError> {
        let mut refactored = false;
        let mut setup_seconds = 0.0;
        if self.refresh || !self.direct.is_factored() {
            self.timed_factor(a, &mut setup_seconds)?;
            refactored = true;
        }
        let rhs = b.to_vec();
        loop {
            let mut solution = vec![0.0; x.len()];
            let direct = &self.direct;
            let max_iter = if refactored { 4 * MAX_STALE } else { MAX_STALE };
            let space = &mut HostSpace::new(rhs.len());
            let mut gmres = Gmres::new(space, MAX_STALE, Orthogonalisation::ModifiedGramSchmidt);
            let Ok(outcome) = gmres.solve(
                space,
                &mut HostFn(|v: &[f64], y: &mut [f64]| {
                    a.mul_vec(v, y);
                    for &(row, col, value) in beyond {
                        y[row as usize] += value * v[col as usize];
                    }
                }),
                &mut HostFn(|r: &[f64], z: &mut [f64]| {
                    z.copy_from_slice(r);
                    direct.solve_in_place(z)
                }),
                &rhs,
                &mut solution,
                rtol,
                max_iter,
            );
            x.copy_from_slice(&solution);
            if outcome.converged() && x.iter().all(|v| v.is_finite()) {
                self.refresh = outcome.iterations > REFRESH_ABOVE;
                return Ok(LinearOutcome {
                    iterations: outcome.iterations,
                    refactored,
                    negative_curvature: false,
                    setup_seconds,
                });
            }
            if refactored {
                return Err(FactorError(format!(
                    "GMRES preconditioned by a fresh factorisation stopped at relative residual {:.2e} after {} iterations (singular tangent?)",
                    outcome.relative_residual, outcome.iterations
                )));
            }
            self.timed_factor(a, &mut setup_seconds)?;
            refactored = true;
        }
    }

    /// `factor`, its wall time added to `seconds`.
    fn timed_factor(&mut self, a: &SparseMatrix, seconds: &mut f64) -> Result<(), FactorError> {
        let start = std::time::Instant::now();
        let factored = self.factor(a);
        *seconds += start.elapsed().as_secs_f64();
        factored
    }
}
