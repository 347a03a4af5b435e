//! The matrix-free linear solve inside Newton: Krylov iterations on the backend's tangent
//! product K(u) v, preconditioned by what the backend evaluates without assembling K — its
//! diagonal (Jacobi), its nodal 3 × 3 blocks (block Jacobi), or a Chebyshev polynomial in the
//! block-Jacobi-scaled tangent (Chebyshev–Jacobi). CG for the symmetric
//! `consistent` tangent, stopping at negative curvature (past a bifurcation K is indefinite:
//! the iterate so far, or the preconditioned gradient on the first iteration, is still a descent
//! direction for the energy line search); restarted GMRES for the nonsymmetric `paper` form.

use super::linear::LinearOutcome;
use super::multigrid::{CoarseOperator, Multigrid};
use crate::backend::levels::MultigridLevels;
use crate::backend::{Backend, DeviceSolve, StateError};
use crate::linalg::cg::cg;
use crate::linalg::chebyshev::{Chebyshev, ChebyshevPolynomial};
use crate::linalg::gmres::{Gmres, Orthogonalisation, RESTART};
use crate::linalg::jacobi::Inverse;
use crate::linalg::lanczos;
use crate::linalg::{
    HostSpace, KrylovMethod, KrylovOutcome, LinearOperator, Preconditioner as Precondition,
};
use crate::physics::mechanics::StressForm;
use std::cell::RefCell;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preconditioner {
    Jacobi,
    BlockJacobi,
    /// A Chebyshev polynomial (`MatrixFree::polynomial`) in D⁻¹K, D the nodal blocks.
    Chebyshev,
    /// A geometric multigrid V-cycle (`solve::multigrid`), given by `MatrixFree::multigrid`.
    Multigrid,
}

/// Lanczos steps (tangent products) of the λ_max estimate, and the margin put on it.
pub(crate) const LANCZOS_STEPS: usize = 8;
pub(crate) const LAMBDA_MARGIN: f64 = 1.15;

/// Iterations a solve may take (CG; GMRES restarts every `gmres::RESTART`).
const MAX_ITERATIONS: usize = 4000;

pub struct MatrixFree {
    pub method: KrylovMethod,
    pub preconditioner: Preconditioner,
    /// The polynomial of `Chebyshev`; none: `ChebyshevPolynomial::for_material` of the problem
    /// solved.
    pub polynomial: Option<ChebyshevPolynomial>,
    multigrid: Option<Box<Multigrid>>,
}

/// The preconditioner of one solve: fixed at u, or the V-cycle set up at u.
enum Active<'a> {
    Fixed(Preconditioning),
    Multigrid(&'a mut Multigrid),
}

impl Active<'_> {
    fn apply(
        &mut self,
        backend: &mut dyn Backend,
        u: &[f64],
        r: &Vec<f64>,
        z: &mut Vec<f64>,
    ) -> Result<(), StateError> {
        match self {
            Active::Fixed(m) => m.apply(backend, u, r, z),
            Active::Multigrid(mg) => mg.apply(backend, u, r, z),
        }
    }
}

/// K(u) over host vectors of free dofs: the backend's tangent product, or the product
/// preconditioners apply where `rounded` (`Backend::apply_preconditioner_tangent`).
pub(crate) struct Tangent<'a> {
    pub backend: &'a mut dyn Backend,
    pub u: &'a [f64],
    pub rounded: bool,
}

impl LinearOperator<HostSpace> for Tangent<'_> {
    type Error = StateError;
    fn apply(
        &mut self,
        _: &mut HostSpace,
        x: &Vec<f64>,
        y: &mut Vec<f64>,
    ) -> Result<(), StateError> {
        match self.rounded {
            true => self.backend.apply_preconditioner_tangent(self.u, x, y),
            false => self.backend.apply_tangent(self.u, x, y),
        }
    }
}

/// The tangent and the preconditioner of one Krylov solve, which share the backend (Chebyshev
/// and the V-cycle apply tangent products too).
struct Shared<'b, 'a> {
    backend: std::cell::RefCell<&'b mut dyn Backend>,
    u: &'a [f64],
    preconditioner: std::cell::RefCell<Active<'a>>,
}

struct SharedTangent<'s, 'b, 'a>(&'s Shared<'b, 'a>);

impl LinearOperator<HostSpace> for SharedTangent<'_, '_, '_> {
    type Error = StateError;
    fn apply(
        &mut self,
        _: &mut HostSpace,
        x: &Vec<f64>,
        y: &mut Vec<f64>,
    ) -> Result<(), StateError> {
        self.0.backend.borrow_mut().apply_tangent(self.0.u, x, y)
    }
}

struct SharedPreconditioner<'s, 'b, 'a>(&'s Shared<'b, 'a>);

impl Precondition<HostSpace> for SharedPreconditioner<'_, '_, '_> {
    type Error = StateError;
    fn apply(
        &mut self,
        _: &mut HostSpace,
        r: &Vec<f64>,
        z: &mut Vec<f64>,
    ) -> Result<(), StateError> {
        let mut backend = self.0.backend.borrow_mut();
        (self.0.preconditioner.borrow_mut()).apply(*backend, self.0.u, r, z)
    }
}

/// M⁻¹ for the current u.
pub(crate) enum Preconditioning {
    Plain(Inverse),
    /// Its products by K itself (`Backend::apply_tangent`), as its device twin's.
    Chebyshev {
        inner: Inverse,
        polynomial: Chebyshev<HostSpace>,
    },
}

impl Preconditioning {
    /// The Chebyshev polynomial and its λ_max of D⁻¹K, where this is one.
    pub(crate) fn chebyshev(&self) -> Option<(ChebyshevPolynomial, f64)> {
        match self {
            Preconditioning::Plain(_) => None,
            Preconditioning::Chebyshev { polynomial, .. } => {
                Some((polynomial.polynomial(), polynomial.lambda_max()))
            }
        }
    }

    /// z = M⁻¹ r: (block) Jacobi, or the Chebyshev polynomial in the (block-)Jacobi-scaled
    /// tangent (`linalg::chebyshev`).
    pub(crate) fn apply(
        &mut self,
        backend: &mut dyn Backend,
        u: &[f64],
        r: &Vec<f64>,
        z: &mut Vec<f64>,
    ) -> Result<(), StateError> {
        match self {
            Preconditioning::Plain(m) => {
                m.apply(r, z);
                Ok(())
            }
            Preconditioning::Chebyshev { inner, polynomial } => {
                let mut k = Tangent {
                    backend,
                    u,
                    rounded: false,
                };
                let mut space = HostSpace::new(r.len());
                polynomial.apply(&mut space, &mut k, &mut &*inner, r, z)
            }
        }
    }
}

/// The diagonal of K(u): its nodal blocks' diagonals at the free dofs.
pub fn tangent_diagonal(
    backend: &mut dyn Backend,
    u: &[f64],
    d: &mut [f64],
) -> Result<(), StateError> {
    let dofs = &backend.problem().dofs;
    let mut blocks = vec![0.0; 3 * dofs.n_dofs()];
    backend.block_diagonal(u, &mut blocks)?;
    for (f, &dof) in backend.problem().dofs.dof_of_free().iter().enumerate() {
        let (node, i) = (dof as usize / 3, dof as usize % 3);
        d[f] = blocks[9 * node + 4 * i];
    }
    Ok(())
}

/// z = D⁻¹ r, D the nodal 3 × 3 blocks of K at u (block Jacobi).
pub(crate) fn block_jacobi(
    backend: &mut dyn Backend,
    u: &[f64],
    r: &[f64],
    z: &mut [f64],
) -> Result<(), StateError> {
    MatrixFree::inverse(Preconditioner::BlockJacobi, backend, u)?.apply(r, z);
    Ok(())
}

/// λ_max of D⁻¹K, with a margin, by `LANCZOS_STEPS` steps of Lanczos (`linalg::lanczos`).
fn largest_eigenvalue(
    backend: &mut dyn Backend,
    u: &[f64],
    inner: &Inverse,
) -> Result<f64, StateError> {
    let n = u.len();
    let mut k = Tangent {
        backend,
        u,
        rounded: false,
    };
    let start = lanczos::start(n);
    let largest = lanczos::largest_eigenvalue(
        &mut HostSpace::new(n),
        &mut k,
        &mut &*inner,
        start,
        LANCZOS_STEPS,
    )?;
    Ok(LAMBDA_MARGIN * largest)
}

/// The Chebyshev polynomial in the nodal-block-Jacobi-scaled tangent at u, λ_max estimated
/// here (the Chebyshev preconditioner; the V-cycle fits its smoothers itself).
fn chebyshev_jacobi(
    backend: &mut dyn Backend,
    u: &[f64],
    polynomial: ChebyshevPolynomial,
) -> Result<Preconditioning, StateError> {
    let inner = MatrixFree::inverse(Preconditioner::BlockJacobi, backend, u)?;
    let lambda_max = largest_eigenvalue(backend, u, &inner)?;
    Ok(Preconditioning::Chebyshev {
        polynomial: Chebyshev::new(&mut HostSpace::new(u.len()), polynomial, lambda_max),
        inner,
    })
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
            polynomial: None,
            multigrid: None,
        }
    }

    /// "krylov (cg, multigrid over 3 levels, galerkin, degree 10 over [λ_max/1022, λ_max])",
    /// say.
    pub fn describe(&self) -> String {
        let method = match self.method {
            KrylovMethod::Cg => "cg",
            KrylovMethod::Gmres => "gmres",
        };
        let preconditioner = match self.preconditioner {
            Preconditioner::Jacobi => "jacobi".to_string(),
            Preconditioner::BlockJacobi => "block_jacobi".into(),
            Preconditioner::Chebyshev => match self.polynomial {
                Some(p) => format!("chebyshev, {}", p.describe()),
                None => "chebyshev".into(),
            },
            Preconditioner::Multigrid => {
                let mg = self.multigrid.as_ref().expect("multigrid");
                let operator = match mg.operator() {
                    CoarseOperator::Galerkin => "galerkin",
                    CoarseOperator::Rediscretised => "rediscretised",
                };
                let levels = mg.levels();
                let smoother = mg.polynomial().describe();
                let reuse = match mg.setup_every() {
                    1 => String::new(),
                    k => format!(", set up every {k} solves"),
                };
                format!("multigrid over {levels} levels, {operator}, {smoother}{reuse}")
            }
        };
        format!("krylov ({method}, {preconditioner})")
    }

    /// After a rejected step: the next solve sets its V-cycle up afresh.
    pub fn invalidate(&mut self) {
        if let Some(mg) = self.multigrid.as_deref_mut() {
            mg.renew();
        }
    }

    /// The V-cycle's set-ups so far (0 without multigrid).
    pub fn multigrid_setups(&self) -> usize {
        self.multigrid.as_ref().map_or(0, |m| m.setups())
    }

    /// The multigrid levels (1 without multigrid).
    pub fn levels(&self) -> usize {
        self.multigrid.as_ref().map_or(1, |m| m.levels())
    }

    /// Preconditioned by the V-cycle of `multigrid`.
    pub fn multigrid(mut self, multigrid: Multigrid) -> Self {
        self.preconditioner = Preconditioner::Multigrid;
        self.multigrid = Some(Box::new(multigrid));
        self
    }

    pub(crate) fn inverse(
        kind: Preconditioner,
        backend: &mut dyn Backend,
        u: &[f64],
    ) -> Result<Inverse, StateError> {
        let n = u.len();
        match kind {
            Preconditioner::Jacobi => {
                let mut d = vec![0.0; n];
                tangent_diagonal(backend, u, &mut d)?;
                Ok(Inverse::Diagonal(
                    d.iter()
                        .map(|&x| if x != 0.0 { 1.0 / x.abs() } else { 1.0 })
                        .collect(),
                ))
            }
            Preconditioner::BlockJacobi => {
                let mut blocks = vec![0.0; 3 * backend.problem().dofs.n_dofs()];
                backend.block_diagonal(u, &mut blocks)?;
                Ok(Inverse::blocks(&backend.problem().dofs, &blocks, None))
            }
            Preconditioner::Chebyshev | Preconditioner::Multigrid => {
                unreachable!("Chebyshev and multigrid wrap block Jacobi")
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
        // Chebyshev's λ_max and the multigrid levels come from the host, for the device too.
        let setup = std::time::Instant::now();
        let chebyshev = match self.preconditioner {
            Preconditioner::Chebyshev => {
                let polynomial = self.polynomial.unwrap_or_else(|| {
                    ChebyshevPolynomial::for_material(&backend.problem().material)
                });
                Some(chebyshev_jacobi(backend, u, polynomial).map_err(|e| e.to_string())?)
            }
            _ => None,
        };
        if let Some(mg) = self.multigrid.as_deref_mut() {
            mg.prepare(backend, u).map_err(|e| e.to_string())?;
        }
        let mut setup_seconds = setup.elapsed().as_secs_f64();
        let request = DeviceSolve {
            method: self.method,
            u,
            shift: None,
            b,
            rtol,
            max_iterations: MAX_ITERATIONS,
            block_jacobi: self.preconditioner != Preconditioner::Jacobi,
            chebyshev: chebyshev.as_ref().and_then(Preconditioning::chebyshev),
            multigrid: self.multigrid.as_deref().map(|m| m as &dyn MultigridLevels),
            extra: None,
            mask: None,
        };
        if let Some(outcome) = backend.device_krylov(&request, x) {
            let out = outcome.map_err(|e| e.to_string())?;
            return self.conclude(backend, u, b, x, rtol, (out, setup_seconds));
        }
        let setup = std::time::Instant::now();
        let m = match (self.multigrid.as_deref_mut(), chebyshev) {
            (Some(mg), _) => Active::Multigrid(mg),
            (None, Some(chebyshev)) => Active::Fixed(chebyshev),
            (None, None) => Active::Fixed(
                Self::inverse(self.preconditioner, backend, u)
                    .map(Preconditioning::Plain)
                    .map_err(|e| e.to_string())?,
            ),
        };
        setup_seconds += setup.elapsed().as_secs_f64();
        let n = b.len();
        let (rhs, mut solution) = (b.to_vec(), vec![0.0; n]);
        let shared = Shared {
            backend: RefCell::new(&mut *backend),
            u,
            preconditioner: RefCell::new(m),
        };
        let (mut a, mut m) = (SharedTangent(&shared), SharedPreconditioner(&shared));
        let space = &mut HostSpace::new(n);
        let outcome = match self.method {
            KrylovMethod::Cg => cg(
                space,
                &mut a,
                &mut m,
                &rhs,
                &mut solution,
                rtol,
                MAX_ITERATIONS,
            ),
            KrylovMethod::Gmres => {
                Gmres::new(space, RESTART, Orthogonalisation::ModifiedGramSchmidt).solve(
                    space,
                    &mut a,
                    &mut m,
                    &rhs,
                    &mut solution,
                    rtol,
                    MAX_ITERATIONS,
                )
            }
        };
        x.copy_from_slice(&solution);
        let out = outcome.map_err(|e| e.to_string())?;
        self.conclude(backend, u, b, x, rtol, (out, setup_seconds))
    }

    /// Accepts the solve; where CG found its preconditioner indefinite, solves again under block
    /// Jacobi. That happens after a fold snaps through: a coarser level's re-discretised tangent
    /// turns indefinite before the fine one does, and so does the V-cycle (rᵀVr < 0 at once and
    /// CG would run to its iteration limit). `out` comes with the seconds its preconditioner's
    /// set-up took.
    fn conclude(
        &mut self,
        backend: &mut dyn Backend,
        u: &[f64],
        b: &[f64],
        x: &mut [f64],
        rtol: f64,
        (out, setup_seconds): (KrylovOutcome, f64),
    ) -> Result<LinearOutcome, String> {
        if out.preconditioner_indefinite() && self.preconditioner != Preconditioner::BlockJacobi {
            let mut fallback = MatrixFree {
                method: self.method,
                preconditioner: Preconditioner::BlockJacobi,
                polynomial: None,
                multigrid: None,
            };
            let again = fallback.solve(backend, u, b, x, rtol)?;
            return Ok(LinearOutcome {
                iterations: out.iterations + again.iterations,
                setup_seconds: setup_seconds + again.setup_seconds,
                ..again
            });
        }
        self.accept(out, setup_seconds)
    }

    /// An unconverged solve that still reduced the residual is an inexact Newton step; one that
    /// met a non-finite value is a failure.
    fn accept(&self, out: KrylovOutcome, setup_seconds: f64) -> Result<LinearOutcome, String> {
        let (iterations, relative) = (out.iterations, out.relative_residual);
        if out.non_finite() {
            return Err(format!(
                "{:?} met a non-finite value (NaN or ∞ in a product or the preconditioner) after {iterations} iterations",
                self.method
            ));
        }
        if !out.converged() && (relative.is_nan() || relative >= 0.5) {
            return Err(format!(
                "{:?} stopped at relative residual {relative:.2e} after {iterations} iterations",
                self.method
            ));
        }
        Ok(LinearOutcome {
            iterations,
            refactored: false,
            negative_curvature: out.negative_curvature(),
            setup_seconds,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::MechanicsProblem;
    use crate::backend::cpu::CpuBackend;
    use crate::mesh::shell::{ShellSpec, hemi_ellipsoid_shell};
    use crate::physics::material::NeoHookean;

    /// λ_max of D⁻¹K at a grown state: the dense matrix's eigenvalues, against eight and
    /// sixty Lanczos steps.
    #[test]
    fn lanczos_estimates_the_largest_eigenvalue_of_the_block_jacobi_scaled_tangent() {
        let spec = ShellSpec {
            outer_radius: 20.0,
            inner_radius: 10.0,
            axes: [1.0, 0.75, 1.0],
            cortex_fraction: 0.1,
            n: 4,
            cortex_layers: 1,
            subcortex_layers: 2,
            grading: 1.0,
        };
        let material = NeoHookean {
            lambda: 8.2e4,
            mu: 1.67e3,
        };
        let problem = MechanicsProblem::with_standard_constraints(
            hemi_ellipsoid_shell(&spec),
            material,
            StressForm::Consistent,
        )
        .unwrap();
        let g = problem.uniform_cortex_stretch(1.1);
        let mut backend = CpuBackend::new(problem);
        backend.set_growth_stretch(&g);
        let n = backend.problem().dofs.n_free();
        let u: Vec<f64> = (0..n).map(|i| 0.02 * ((i as f64) * 0.7).sin()).collect();
        let inner = MatrixFree::inverse(Preconditioner::BlockJacobi, &mut backend, &u).unwrap();

        let mut scaled = faer::Mat::<f64>::zeros(n, n);
        let (mut e, mut ke, mut column) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        for j in 0..n {
            e.fill(0.0);
            e[j] = 1.0;
            backend.apply_tangent(&u, &e, &mut ke).unwrap();
            inner.apply(&ke, &mut column);
            for i in 0..n {
                scaled[(i, j)] = column[i];
            }
        }
        let exact = scaled
            .eigenvalues()
            .unwrap()
            .iter()
            .map(|l| l.re)
            .fold(f64::NEG_INFINITY, f64::max);

        let mut largest = |steps| {
            let mut k = Tangent {
                backend: &mut backend,
                u: &u,
                rounded: false,
            };
            let start = lanczos::start(n);
            lanczos::largest_eigenvalue(&mut HostSpace::new(n), &mut k, &mut &inner, start, steps)
                .unwrap()
        };
        let sixty = largest(60);
        assert!(
            (sixty - exact).abs() < 1e-9 * exact,
            "{sixty} against {exact}"
        );
        let eight = largest(LANCZOS_STEPS);
        assert!(
            eight <= exact * (1.0 + 1e-12) && eight > 0.9 * exact,
            "{eight} against {exact}"
        );
    }
}
