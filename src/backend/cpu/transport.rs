//! One backward-Euler step of the cell transport on the CPU: element matrices of
//! `physics::transport` on all cores, assembled over the free nodes (inner-surface values moved
//! to the right-hand side), and solved by sparse LU, since SUPG and advection make the operator
//! nonsymmetric. The LU of one step preconditions GMRES on the next ones (the operator changes
//! only with Δt and the slowly moving mesh) until GMRES needs more than a few iterations; then it
//! is refreshed. From `DIRECT_TRANSPORT_NODES` free nodes on, the step is solved by the device's
//! solver instead, GMRES with Jacobi. With D = 0 and v = 0 the step is pointwise, c = cₙ + Δt R,
//! and no system is built.

use crate::backend::SparseMatrix;
pub use crate::backend::transport::TransportFailure;
use crate::backend::transport::{
    GMRES_MAX_ITERATIONS, GMRES_RTOL, InvertedElement, Transport, TransportProblem,
};
use crate::fem::hex::NODES;
use crate::linalg::HostSpace;
use crate::linalg::direct::{DirectSolver, Symmetry};
use crate::linalg::gmres::{Gmres, Orthogonalisation, RESTART};
use crate::linalg::operator::HostFn;
use crate::physics::transport::transport_point;
use rayon::prelude::*;

type ElementSystem = ([[f64; NODES]; NODES], [f64; NODES]);

/// GMRES on a later step's operator, preconditioned by an earlier LU, stops at this relative
/// residual…
const RTOL: f64 = 1e-12;
/// …within this many iterations, or the LU is refreshed.
const MAX_REUSE_ITERATIONS: usize = 10;

/// Free nodes from which a step is solved by GMRES with Jacobi rather than sparse LU, whose fill
/// grows faster than the mesh: on ellipsoid-radial-07 at n = 64 (255k free nodes) the run with
/// the LU peaked at 19.7 GB (2.7 GB without it), and the LU took about two minutes on 2 cores.
pub const DIRECT_TRANSPORT_NODES: usize = 100_000;

/// How the assembled step is solved.
enum StepSolver {
    /// Sparse LU, reused as GMRES's preconditioner on later steps.
    Lu(Box<DirectSolver>),
    Jacobi,
}

pub struct CpuTransport {
    pub problem: TransportProblem,
    /// Nothing is allocated for a pointwise problem.
    system: Option<(SparseMatrix, StepSolver)>,
    /// The next step factors afresh instead of reusing the last LU.
    refresh: bool,
    /// GMRES iterations of the Jacobi solves so far.
    krylov_iterations: usize,
}

impl CpuTransport {
    /// Sparse LU below `DIRECT_TRANSPORT_NODES` free nodes, GMRES with Jacobi from there on.
    pub fn new(problem: TransportProblem) -> Self {
        let lu = problem.dofs.n_free() < DIRECT_TRANSPORT_NODES;
        Self::with_solver(problem, lu)
    }

    /// GMRES with Jacobi at any size.
    pub fn iterative(problem: TransportProblem) -> Self {
        Self::with_solver(problem, false)
    }

    fn with_solver(problem: TransportProblem, lu: bool) -> Self {
        let system = (!problem.is_pointwise()).then(|| {
            let solver = if lu {
                StepSolver::Lu(Box::new(DirectSolver::new(Symmetry::General, None)))
            } else {
                StepSolver::Jacobi
            };
            (SparseMatrix::zeros(problem.pattern.clone()), solver)
        });
        CpuTransport {
            problem,
            system,
            refresh: true,
            krylov_iterations: 0,
        }
    }

    /// A and b of A c = b on element e.
    fn element_system(
        &self,
        e: usize,
        u: Option<&[f64]>,
        c_old: &[f64],
        dt: f64,
    ) -> Result<ElementSystem, InvertedElement> {
        let p = &self.problem;
        let nodes = &p.mesh.elements[e];
        let c_e = nodes.map(|n| c_old[n as usize]);
        let r_e = nodes.map(|n| p.reaction[n as usize]);
        let mut a = [[0.0; NODES]; NODES];
        let mut b = [0.0; NODES];
        for point in &p.points(e, u)? {
            let at =
                |values: &[f64; NODES]| -> f64 { (0..NODES).map(|k| values[k] * point.n[k]).sum() };
            transport_point(
                &p.coefficients,
                point,
                dt,
                at(&c_e),
                at(&r_e),
                &mut a,
                &mut b,
            );
        }
        Ok((a, b))
    }

    fn element_systems(
        &self,
        u: Option<&[f64]>,
        c_old: &[f64],
        dt: f64,
    ) -> Result<Vec<ElementSystem>, InvertedElement> {
        (0..self.problem.mesh.n_elements())
            .into_par_iter()
            .map(|e| self.element_system(e, u, c_old, dt))
            .collect()
    }

    /// The residual A c − b of the step at every node, free or not. It vanishes at the free
    /// nodes of a solved step; at the inner-surface nodes it is the consistent inflow of cells
    /// per unit time.
    pub fn residual(
        &self,
        u: Option<&[f64]>,
        c_old: &[f64],
        c: &[f64],
        dt: f64,
    ) -> Result<Vec<f64>, InvertedElement> {
        let mut r = vec![0.0; self.problem.mesh.n_nodes()];
        for (e, (a, b)) in self.element_systems(u, c_old, dt)?.iter().enumerate() {
            let nodes = &self.problem.mesh.elements[e];
            for i in 0..NODES {
                let ac: f64 = (0..NODES).map(|j| a[i][j] * c[nodes[j] as usize]).sum();
                r[nodes[i] as usize] += ac - b[i];
            }
        }
        Ok(r)
    }
}

impl Transport for CpuTransport {
    fn problem(&self) -> &TransportProblem {
        &self.problem
    }

    /// c at every node after a step Δt from `c_old` (every node), on the configuration deformed
    /// by the full displacement `u` (the reference one for None).
    fn step(
        &mut self,
        u: Option<&[f64]>,
        c_old: &[f64],
        dt: f64,
    ) -> Result<Vec<f64>, TransportFailure> {
        let p = &self.problem;
        let mut c = vec![0.0; p.mesh.n_nodes()];
        p.dofs.expand(&vec![0.0; p.dofs.n_free()], &mut c);
        if self.system.is_none() {
            for &node in p.dofs.dof_of_free() {
                let n = node as usize;
                c[n] = c_old[n] + dt * p.reaction[n];
            }
            return Ok(c);
        }
        let systems = self
            .element_systems(u, c_old, dt)
            .map_err(TransportFailure::Inverted)?;
        let (matrix, solver) = self.system.as_mut().expect("not pointwise");
        let p = &self.problem;
        matrix.values.fill(0.0);
        let mut rhs = vec![0.0; p.dofs.n_free()];
        for (e, (a, b)) in systems.iter().enumerate() {
            let nodes = &p.mesh.elements[e];
            for i in 0..NODES {
                let Some(row) = p.dofs.free(nodes[i] as usize) else {
                    continue;
                };
                rhs[row] += b[i];
                for j in 0..NODES {
                    let node = nodes[j] as usize;
                    match p.dofs.free(node) {
                        Some(col) => matrix.values[p.pattern.position(row, col)] += a[i][j],
                        None => rhs[row] -= a[i][j] * c[node],
                    }
                }
            }
        }
        let mut x = vec![0.0; rhs.len()];
        match solver {
            StepSolver::Lu(lu) => {
                let space = &mut HostSpace::new(rhs.len());
                let reused = !self.refresh && lu.is_factored() && {
                    let mut gmres = Gmres::new(
                        space,
                        MAX_REUSE_ITERATIONS,
                        Orthogonalisation::ModifiedGramSchmidt,
                    );
                    let outcome = gmres.solve(
                        space,
                        &mut HostFn(|v: &[f64], y: &mut [f64]| matrix.mul_vec(v, y)),
                        &mut HostFn(|r: &[f64], z: &mut [f64]| {
                            z.copy_from_slice(r);
                            lu.solve_in_place(z)
                        }),
                        &rhs,
                        &mut x,
                        RTOL,
                        MAX_REUSE_ITERATIONS,
                    );
                    outcome.is_ok_and(|o| o.converged()) && x.iter().all(|v| v.is_finite())
                };
                if !reused {
                    lu.factor(matrix).map_err(TransportFailure::Factor)?;
                    x.copy_from_slice(&rhs);
                    lu.solve_in_place(&mut x);
                    self.refresh = false;
                }
            }
            StepSolver::Jacobi => {
                let inverse: Vec<f64> = (0..rhs.len())
                    .map(|i| 1.0 / matrix.values[p.pattern.position(i, i)])
                    .collect();
                let space = &mut HostSpace::new(rhs.len());
                let mut gmres = Gmres::new(space, RESTART, Orthogonalisation::ModifiedGramSchmidt);
                let Ok(outcome) = gmres.solve(
                    space,
                    &mut HostFn(|v: &[f64], y: &mut [f64]| matrix.mul_vec(v, y)),
                    &mut HostFn(|r: &[f64], z: &mut [f64]| {
                        for ((zi, ri), di) in z.iter_mut().zip(r).zip(&inverse) {
                            *zi = ri * di;
                        }
                    }),
                    &rhs,
                    &mut x,
                    GMRES_RTOL,
                    GMRES_MAX_ITERATIONS,
                );
                self.krylov_iterations += outcome.iterations;
                if !outcome.converged() {
                    return Err(TransportFailure::NotConverged {
                        iterations: outcome.iterations,
                        relative_residual: outcome.relative_residual,
                    });
                }
            }
        }
        if !x.iter().all(|v| v.is_finite()) {
            return Err(TransportFailure::NonFinite);
        }
        for (f, &node) in p.dofs.dof_of_free().iter().enumerate() {
            c[node as usize] = x[f];
        }
        Ok(c)
    }

    /// Forces a fresh LU at the next step (so a resumed run repeats this one's arithmetic).
    fn invalidate(&mut self) {
        self.refresh = true;
    }

    /// LU factorisations so far.
    fn factorizations(&self) -> usize {
        match &self.system {
            Some((_, StepSolver::Lu(lu))) => lu.factorizations,
            _ => 0,
        }
    }

    /// How a step is solved, for the run's first line.
    fn describe(&self) -> &'static str {
        match &self.system {
            None => "pointwise",
            Some((_, StepSolver::Lu(_))) => "sparse LU, reused across steps",
            Some((_, StepSolver::Jacobi)) => "GMRES with Jacobi",
        }
    }

    /// GMRES iterations of the Jacobi-preconditioned steps so far.
    fn krylov_iterations(&self) -> usize {
        self.krylov_iterations
    }
}
