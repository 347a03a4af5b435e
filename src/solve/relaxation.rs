//! Cortex relaxation: a rejected line-search trial through a snap-through is mended by
//! eliminating the cortex's displacements nonlinearly (nonlinear elimination: Lanzkron, Rose &
//! Wilkes, SISC 1996; Cai & Li, SISC 2011), rather than halved.
//!
//! Through a snap-through 90–95 % of the energy that a too-long Newton step raises lies in the
//! compressed cortex, spread over it (docs/history.md, twenty-second cut), while the subcortex's
//! part of the step is sound. So for a rejected trial u + αδ, the nodes outside the cortex are
//! held at u + αδ, the cortex's nodes (every node of a cortex element, the interface's too)
//! start from u + sαδ (s = ½, halved while that state is inadmissible), and their energy is
//! minimised with the rest held:
//!
//!   x_B = argmin E(x_B, u_R + α δ_R),
//!
//! by Newton on the masked system K_BB d_B = −r_B (CG under nodal block Jacobi, stopped at
//! negative curvature) with an Armijo line search. The caller takes x where it satisfies the
//! same Armijo condition as the trial it replaces, E(x) ≤ E(u) + c α rᵀδ: every accepted state
//! still lowers the incremental potential, and Newton stops on ‖r‖ over all dofs as before, so
//! the state it ends in is an equilibrium of the step.

use super::matrix_free::{MatrixFree, Preconditioner, Tangent};
use crate::backend::problem::MechanicsProblem;
use crate::backend::{Backend, DeviceSolve, StateError};
use crate::fem::dofs::DIM;
use crate::linalg::HostSpace;
use crate::linalg::KrylovMethod;
use crate::linalg::cg::cg;
use crate::linalg::operator::Masked;
use crate::linalg::space::{dot, norm};
use crate::mesh::Region;

/// Newton iterations of one relaxation (the snap's first relaxations take 15–40 at n = 24;
/// capped at 10 or 20, the snap took more Newton iterations and more time, BENCHMARKS.md).
const MAX_ITERATIONS: usize = 40;
/// The relaxation stops once ‖r_B‖ is this fraction of the held dofs' ‖r_R‖ (relaxing further
/// buys nothing: the next Newton step moves every dof again) or of its own start.
const HELD_FRACTION: f64 = 0.1;
const RELATIVE_TOLERANCE: f64 = 1e-3;
/// The masked CG's relative tolerance (loose, as in inexact Newton: at n = 24 the snap took 14
/// Newton iterations with 1e-2 as with 1e-3, in 2.5× less time) and iteration cap.
const CG_TOLERANCE: f64 = 1e-2;
const CG_MAX_ITERATIONS: usize = 300;
/// The cortex's share s of the trial's step at the start, halved while the start inverts an
/// element or makes the surface cross itself, down to `MIN_SHARE`.
const START_SHARE: f64 = 0.5;
const MIN_SHARE: f64 = 0.01;
/// Halvings of the relaxation's own line search, and its Armijo constant.
const MAX_BACKTRACKS: usize = 20;
const ARMIJO: f64 = 1e-4;

/// The free dofs of the cortex's nodes, and the elements they belong to (the cortex and the
/// subcortex's outermost layer), over which the relaxation's sums run (`Backend::focus`).
pub struct CortexRelaxation {
    mask: Vec<bool>,
    elements: Vec<u32>,
}

/// A relaxed trial: the state, its energy and the work it took.
pub struct Relaxed {
    pub u: Vec<f64>,
    pub energy: f64,
    pub iterations: usize,
    pub krylov_iterations: usize,
}

impl CortexRelaxation {
    /// The mask of the cortex's free dofs; none where the mesh has no cortex element.
    pub fn new(problem: &MechanicsProblem) -> Option<Self> {
        let mesh = &problem.mesh;
        let mut cortical = vec![false; mesh.n_nodes()];
        for (nodes, &region) in mesh.elements.iter().zip(&mesh.regions) {
            if region == Region::Cortex {
                nodes.iter().for_each(|&a| cortical[a as usize] = true);
            }
        }
        let mask: Vec<bool> = problem
            .dofs
            .dof_of_free()
            .iter()
            .map(|&dof| cortical[dof as usize / DIM])
            .collect();
        let elements = (0..mesh.n_elements() as u32)
            .filter(|&e| {
                mesh.elements[e as usize]
                    .iter()
                    .any(|&a| cortical[a as usize])
            })
            .collect();
        mask.contains(&true)
            .then_some(CortexRelaxation { mask, elements })
    }

    /// The elements the relaxation's sums run over, in increasing order.
    pub fn elements(&self) -> &[u32] {
        &self.elements
    }

    /// The trial u + αδ with the cortex relaxed (module doc), with its energy; none where no
    /// admissible start is found or a state on the way cannot be evaluated.
    pub fn relaxed(
        &self,
        backend: &mut dyn Backend,
        u: &[f64],
        delta: &[f64],
        alpha: f64,
    ) -> Option<Relaxed> {
        let n = u.len();
        let mut x = vec![0.0; n];
        let mut share = START_SHARE;
        // Over the whole mesh: the held elements must be admissible too.
        loop {
            for (i, xi) in x.iter_mut().enumerate() {
                let s = if self.mask[i] { share } else { 1.0 };
                *xi = u[i] + s * alpha * delta[i];
            }
            match backend.energy(&x) {
                Ok(_) => break,
                // An element without a cortex node is inverted by the held dofs alone, at any
                // share (through snaps, most failed starts: at n = 24, 14 of 16 relaxations
                // that found no start).
                Err(StateError::Inverted { element, .. })
                    if self.elements.binary_search(&(element as u32)).is_err() =>
                {
                    return None;
                }
                Err(_) => {}
            }
            if share <= MIN_SHARE {
                return None;
            }
            share *= 0.5;
        }
        // The held dofs' residual at the start is the scale the relaxation stops at.
        let mut r = vec![0.0; n];
        backend.residual(&x, &mut r).ok()?;
        let held = self.masked_out(&mut r);
        // The held elements' energy does not change: the relaxation sums over the cortex's.
        backend.focus(Some(&self.elements));
        let relaxed = self.relax(backend, x, held);
        backend.focus(None);
        let mut relaxed = relaxed?;
        relaxed.energy = backend.energy(&relaxed.u).ok()?;
        Some(relaxed)
    }

    /// Newton on the cortex's dofs from x (the held ones fixed) until ‖r_B‖ is `HELD_FRACTION`
    /// of `held`; `energy` is the focused sum.
    fn relax(&self, backend: &mut dyn Backend, mut x: Vec<f64>, held: f64) -> Option<Relaxed> {
        let n = x.len();
        let mut energy = backend.energy(&x).ok()?;
        let mut relaxed = Relaxed {
            u: Vec::new(),
            energy,
            iterations: 0,
            krylov_iterations: 0,
        };
        let mut r = vec![0.0; n];
        let mut d = vec![0.0; n];
        let mut trial = vec![0.0; n];
        let mut start_norm = None;
        while relaxed.iterations < MAX_ITERATIONS {
            backend.residual(&x, &mut r).ok()?;
            // Only partial sums at the held dofs, under the focus.
            self.masked_out(&mut r);
            let r_b = norm(&r);
            let start = *start_norm.get_or_insert(r_b);
            if r_b <= HELD_FRACTION * held || r_b <= RELATIVE_TOLERANCE * start {
                break;
            }
            relaxed.krylov_iterations += self.masked_cg(backend, &x, &r, &mut d).ok()?;
            relaxed.iterations += 1;
            let slope = dot(&r, &d);
            if slope >= 0.0 {
                break;
            }
            let mut beta = 1.0;
            let mut accepted = false;
            for _ in 0..MAX_BACKTRACKS {
                for ((ti, xi), di) in trial.iter_mut().zip(&x).zip(&d) {
                    *ti = xi + beta * di;
                }
                if let Ok(e) = backend.energy(&trial)
                    && e <= energy + ARMIJO * beta * slope
                {
                    energy = e;
                    accepted = true;
                    break;
                }
                beta *= 0.5;
            }
            if !accepted {
                break;
            }
            std::mem::swap(&mut x, &mut trial);
        }
        relaxed.u = x;
        relaxed.energy = energy;
        Some(relaxed)
    }

    /// Zeroes v outside the cortex and returns the norm of what it zeroed.
    fn masked_out(&self, v: &mut [f64]) -> f64 {
        let mut held = 0.0;
        for (vi, &relaxes) in v.iter_mut().zip(&self.mask) {
            if !relaxes {
                held += *vi * *vi;
                *vi = 0.0;
            }
        }
        held.sqrt()
    }

    /// d ≈ −K_BB⁻¹ r_B by CG under nodal block Jacobi (its blocks never couple the cortex's
    /// nodes with others), from d = 0; at negative curvature it stops with its iterate, or the
    /// preconditioned direction at the first. On the device where the backend has one
    /// (`DeviceSolve::mask`: the same iteration, without moving vectors to and from the host
    /// at each product), else here. Returns the iterations.
    fn masked_cg(
        &self,
        backend: &mut dyn Backend,
        x: &[f64],
        r: &[f64],
        d: &mut [f64],
    ) -> Result<usize, StateError> {
        let n = x.len();
        let res: Vec<f64> = r.iter().map(|v| -v).collect();
        let request = DeviceSolve {
            method: KrylovMethod::Cg,
            u: x,
            shift: None,
            b: &res,
            rtol: CG_TOLERANCE,
            max_iterations: CG_MAX_ITERATIONS,
            block_jacobi: true,
            chebyshev: None,
            multigrid: None,
            extra: None,
            mask: Some(&self.mask),
        };
        if let Some(outcome) = backend.device_krylov(&request, d) {
            return outcome.map(|o| o.iterations);
        }
        let inverse = MatrixFree::inverse(Preconditioner::BlockJacobi, backend, x)?;
        let mask: Vec<f64> = self.mask.iter().map(|&m| f64::from(u8::from(m))).collect();
        let mut k = Masked {
            inner: Tangent {
                backend,
                u: x,
                rounded: false,
            },
            mask: &mask,
        };
        let mut m = Masked {
            inner: &inverse,
            mask: &mask,
        };
        let mut solution = vec![0.0; n];
        let space = &mut HostSpace::new(n);
        let outcome = cg(
            space,
            &mut k,
            &mut m,
            &res,
            &mut solution,
            CG_TOLERANCE,
            CG_MAX_ITERATIONS,
        )?;
        d.copy_from_slice(&solution);
        Ok(outcome.iterations)
    }
}
