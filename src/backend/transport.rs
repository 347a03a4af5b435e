//! The discrete cell-transport problem: the mesh and reference geometry (shared with the
//! mechanics), the concentration dof map (c = c_inner on the inner surface), the nodal velocity
//! and proliferation fields, and the deformed quadrature points the weak form of
//! `physics::transport` is evaluated at.

use crate::fem::dofs::{DIM, DofMap};
use crate::fem::geometry::ReferenceGeometry;
use crate::fem::hex::displacement_gradient;
use crate::fem::hex::{self, NODES, QPS};
use crate::fem::sparsity::Pattern;
use crate::linalg::direct::FactorError;
use crate::mesh::Mesh;
use crate::physics::transport::{TransportCoefficients, TransportPoint};
use glam::{DMat3, DVec3};
use std::fmt;
use std::sync::Arc;

/// GMRES with Jacobi on a step (the GPU's solver, and the CPU's on large meshes) stops at this
/// relative residual (as tight as the CPU's LU-preconditioned reuse test), within this many
/// iterations, restarted every `linalg::gmres::RESTART`.
pub const GMRES_RTOL: f64 = 1e-12;
pub const GMRES_MAX_ITERATIONS: usize = 2000;

#[derive(Debug, Clone, PartialEq)]
pub enum TransportFailure {
    Inverted(InvertedElement),
    Factor(FactorError),
    /// The solve returned a non-finite concentration.
    NonFinite,
    /// GMRES with Jacobi did not reach its tolerance.
    NotConverged {
        iterations: usize,
        relative_residual: f64,
    },
}

impl fmt::Display for TransportFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TransportFailure::Inverted(e) => write!(
                f,
                "transport: det F = {:.3e} ≤ 0 in element {}",
                e.j, e.element
            ),
            TransportFailure::Factor(e) => write!(f, "transport: {e}"),
            TransportFailure::NonFinite => write!(f, "transport: non-finite concentration"),
            TransportFailure::NotConverged {
                iterations,
                relative_residual,
            } => write!(
                f,
                "transport: GMRES stopped at relative residual {relative_residual:.2e} after {iterations} iterations"
            ),
        }
    }
}

/// The transport solver of a run, on the backend the mechanics runs on: assembled on the CPU
/// (factored, or GMRES on large meshes; `cpu::transport`), or GMRES on the GPU
/// (`gpu::transport`), both GMRES linalg's.
pub trait Transport {
    fn problem(&self) -> &TransportProblem;
    /// c at every node after a step Δt from `c_old`, on the configuration of `u`.
    fn step(
        &mut self,
        u: Option<&[f64]>,
        c_old: &[f64],
        dt: f64,
    ) -> Result<Vec<f64>, TransportFailure>;
    /// Forces a fresh factorisation at the next step, where the solver keeps one (so a resumed
    /// run repeats this one's arithmetic).
    fn invalidate(&mut self) {}
    /// Factorisations so far.
    fn factorizations(&self) -> usize {
        0
    }
    /// Krylov iterations of the Jacobi-preconditioned GMRES steps so far.
    fn krylov_iterations(&self) -> usize;
    /// How a step is solved, for the run's first line.
    fn describe(&self) -> &'static str;
}

pub struct TransportProblem {
    pub mesh: Arc<Mesh>,
    pub geometry: Arc<ReferenceGeometry>,
    /// One dof per node.
    pub dofs: DofMap,
    pub pattern: Arc<Pattern>,
    pub coefficients: TransportCoefficients,
    /// v at each node (interpolated in between, so ∇·v is that of the interpolant).
    pub velocity: Vec<DVec3>,
    /// R at each node.
    pub reaction: Vec<f64>,
    /// Nₐ at each of the element's quadrature points.
    shape: [[f64; NODES]; QPS],
}

/// A deformed state at which the transport cannot be evaluated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InvertedElement {
    pub element: usize,
    pub j: f64,
}

impl TransportProblem {
    pub fn new(
        mesh: Arc<Mesh>,
        geometry: Arc<ReferenceGeometry>,
        dofs: DofMap,
        coefficients: TransportCoefficients,
        velocity: Vec<DVec3>,
        reaction: Vec<f64>,
    ) -> Self {
        assert_eq!(dofs.components(), 1);
        assert_eq!(velocity.len(), mesh.n_nodes());
        assert_eq!(reaction.len(), mesh.n_nodes());
        let pattern = Arc::new(Pattern::new(&mesh, &dofs));
        let shape = hex::gauss_points().map(hex::shape_values);
        TransportProblem {
            mesh,
            geometry,
            dofs,
            pattern,
            coefficients,
            velocity,
            reaction,
            shape,
        }
    }

    /// With D = 0 and v = 0 the equation is ∂c/∂t = R at every point: no system to solve.
    pub fn is_pointwise(&self) -> bool {
        self.coefficients.diffusivity == 0.0 && self.velocity.iter().all(|v| *v == DVec3::ZERO)
    }

    /// c after a step Δt from `c_old`: c_inner on the inner surface, and where the problem is
    /// pointwise c_old + Δt R at the free nodes (zero there otherwise, for the solve to fill).
    pub fn step_start(&self, c_old: &[f64], dt: f64) -> Vec<f64> {
        let mut c = vec![0.0; self.mesh.n_nodes()];
        self.dofs.expand(&vec![0.0; self.dofs.n_free()], &mut c);
        if self.is_pointwise() {
            for &node in self.dofs.dof_of_free() {
                let n = node as usize;
                c[n] = c_old[n] + dt * self.reaction[n];
            }
        }
        c
    }

    /// The quadrature points of element e on the configuration deformed by the full nodal
    /// displacement `u` (the reference configuration for None): ∇x Nₐ = F⁻ᵀ Grad Nₐ, dv = J dV,
    /// ∇x·v = Σₐ vₐ·∇x Nₐ.
    pub fn points(
        &self,
        e: usize,
        u: Option<&[f64]>,
    ) -> Result<[TransportPoint; QPS], InvertedElement> {
        let nodes = &self.mesh.elements[e];
        let ue: [DVec3; NODES] = match u {
            Some(u) => nodes.map(|n| DVec3::from_slice(&u[DIM * n as usize..])),
            None => [DVec3::ZERO; NODES],
        };
        let ve = nodes.map(|n| self.velocity[n as usize]);
        let reference = self.geometry.element(e);
        let mut out = [TransportPoint {
            n: [0.0; NODES],
            grad_n: [DVec3::ZERO; NODES],
            dv: 0.0,
            v: DVec3::ZERO,
            div_v: 0.0,
        }; QPS];
        for (q, p) in out.iter_mut().enumerate() {
            let qp = &reference[q];
            let f = DMat3::IDENTITY + displacement_gradient(&ue, &qp.grad_n);
            let j = f.determinant();
            if j.is_nan() || j <= 0.0 {
                return Err(InvertedElement { element: e, j });
            }
            let f_inv_t = f.inverse().transpose();
            p.n = self.shape[q];
            p.grad_n = qp.grad_n.map(|g| f_inv_t * g);
            p.dv = j * qp.dv;
            p.v = (0..NODES).map(|a| ve[a] * p.n[a]).sum();
            p.div_v = (0..NODES).map(|a| ve[a].dot(p.grad_n[a])).sum();
        }
        Ok(out)
    }

    /// ∫ c dv over the deformed shell, c given at every node.
    pub fn cell_mass(&self, c: &[f64], u: Option<&[f64]>) -> Result<f64, InvertedElement> {
        self.integrate(u, c, |p, c| c * p.dv)
    }

    /// ∫ c ∇·v dv, the cells the `paper` advection form adds per unit time.
    pub fn divergence_gain(&self, c: &[f64], u: Option<&[f64]>) -> Result<f64, InvertedElement> {
        self.integrate(u, c, |p, c| c * p.div_v * p.dv)
    }

    /// ∫ R dv.
    pub fn proliferation(&self, u: Option<&[f64]>) -> Result<f64, InvertedElement> {
        self.integrate(u, &self.reaction, |p, r| r * p.dv)
    }

    /// Σ over elements (in order) and their points of `integrand(point, field at the point)`.
    fn integrate(
        &self,
        u: Option<&[f64]>,
        field: &[f64],
        integrand: impl Fn(&TransportPoint, f64) -> f64,
    ) -> Result<f64, InvertedElement> {
        let mut sum = 0.0;
        for e in 0..self.mesh.n_elements() {
            let values = self.mesh.elements[e].map(|n| field[n as usize]);
            for p in &self.points(e, u)? {
                let value: f64 = (0..NODES).map(|a| values[a] * p.n[a]).sum();
                sum += integrand(p, value);
            }
        }
        Ok(sum)
    }
}
