//! Diagonal terms s of the tangent, M the lumped volumes, each a wrapper over a backend:
//! - the drag of `mechanics.damping`, s = ξM/Δt: a body force −ξ ∂u/∂t, lumped and backward
//!   Euler, so a step from uₙ solves r(u) + (ξ/Δt) M (u − uₙ) = 0. It is the gradient of
//!   E(u) + (ξ/2Δt) (u − uₙ)ᵀ M (u − uₙ) (the incremental potential, so the energy line search
//!   still applies), and its tangent K + (ξ/Δt) M is positive definite for small enough Δt:
//!   where a snap-through leaves no quasi-static equilibrium near uₙ, the cut steps follow the
//!   drag-limited motion to the folded state instead of failing.
//! - the Levenberg–Marquardt shift for one Newton direction, s = σM: where the tangent is
//!   indefinite, (K + σM) δ = −r with σ large enough is a descent direction of the proper
//!   length, where CG on K would stop at negative curvature and hand Newton a preconditioned
//!   gradient. It is in the tangent alone: the residual and the energy are the inner backend's,
//!   so the line search judges the step on the problem itself.

use crate::backend::{Backend, DeviceSolve, MechanicsProblem, SparseMatrix, StateError};
use crate::fem::dofs::{DIM, DofMap};
use crate::linalg::KrylovOutcome;
use crate::mesh::Mesh;
use crate::mesh::hierarchy::Transfer;
use crate::solve::coupled::DragAssembly;

/// A backend whose tangent carries s besides its own.
pub struct Diagonal<'a> {
    inner: &'a mut dyn Backend,
    /// s at each free dof: ξVₐ/Δt, or σVₐ.
    coefficient: &'a [f64],
    /// The drag's uₙ, about which it is a force and an energy too; none for the shift.
    start: Option<&'a [f64]>,
    /// Room for K + s, made when the drag's tangent is first assembled; none for the shift,
    /// which only the matrix-free path takes.
    assembly: Option<&'a mut Option<DragAssembly>>,
    /// The inner backend's shift plus s.
    shift: Vec<f64>,
}

impl<'a> Diagonal<'a> {
    /// The drag ξVₐ/Δt = `coefficient` about `start` = uₙ, assembled into `assembly`.
    pub fn drag(
        inner: &'a mut dyn Backend,
        coefficient: &'a [f64],
        start: &'a [f64],
        assembly: &'a mut Option<DragAssembly>,
    ) -> Self {
        let mut drag = Self::shift(inner, coefficient);
        (drag.start, drag.assembly) = (Some(start), Some(assembly));
        drag
    }

    /// The shift σVₐ = `coefficient`, in the tangent alone.
    pub fn shift(inner: &'a mut dyn Backend, coefficient: &'a [f64]) -> Self {
        let shift = match inner.tangent_shift() {
            Some(s) => s.iter().zip(coefficient).map(|(a, b)| a + b).collect(),
            None => coefficient.to_vec(),
        };
        Diagonal {
            inner,
            coefficient,
            start: None,
            assembly: None,
            shift,
        }
    }
}

impl Backend for Diagonal<'_> {
    fn name(&self) -> &'static str {
        self.inner.name()
    }

    fn adapter(&self) -> String {
        self.inner.adapter()
    }

    fn problem(&self) -> &MechanicsProblem {
        self.inner.problem()
    }

    fn set_growth_stretch(&mut self, g: &[f64]) {
        self.inner.set_growth_stretch(g);
    }

    fn growth_stretch(&self) -> &[f64] {
        self.inner.growth_stretch()
    }

    fn tangent_shift(&self) -> Option<&[f64]> {
        Some(&self.shift)
    }

    fn residual(&mut self, u: &[f64], r: &mut [f64]) -> Result<(), StateError> {
        self.inner.residual(u, r)?;
        if let Some(start) = self.start {
            for i in 0..r.len() {
                r[i] += self.coefficient[i] * (u[i] - start[i]);
            }
        }
        Ok(())
    }

    fn energy(&mut self, u: &[f64]) -> Result<f64, StateError> {
        let Some(start) = self.start else {
            return self.inner.energy(u);
        };
        let drag: f64 = (0..u.len())
            .map(|i| 0.5 * self.coefficient[i] * (u[i] - start[i]).powi(2))
            .sum();
        Ok(self.inner.energy(u)? + drag)
    }

    fn apply_tangent(&mut self, u: &[f64], v: &[f64], y: &mut [f64]) -> Result<(), StateError> {
        self.inner.apply_tangent(u, v, y)?;
        add_to_product(y, v, self.coefficient);
        Ok(())
    }

    fn apply_preconditioner_tangent(
        &mut self,
        u: &[f64],
        v: &[f64],
        y: &mut [f64],
    ) -> Result<(), StateError> {
        self.inner.apply_preconditioner_tangent(u, v, y)?;
        add_to_product(y, v, self.coefficient);
        Ok(())
    }

    fn focus(&mut self, elements: Option<&[u32]>) {
        self.inner.focus(elements)
    }

    fn block_diagonal(&mut self, u: &[f64], blocks: &mut [f64]) -> Result<(), StateError> {
        self.inner.block_diagonal(u, blocks)?;
        add_to_blocks(&self.inner.problem().dofs, blocks, self.coefficient);
        Ok(())
    }

    fn device_krylov(
        &mut self,
        request: &DeviceSolve,
        x: &mut [f64],
    ) -> Option<Result<KrylovOutcome, StateError>> {
        let shift: Vec<f64> = match request.shift {
            Some(r) => r.iter().zip(self.coefficient).map(|(a, b)| a + b).collect(),
            None => self.coefficient.to_vec(),
        };
        let shifted = DeviceSolve {
            shift: Some(&shift),
            ..*request
        };
        self.inner.device_krylov(&shifted, x)
    }

    fn assemble_tangent(&mut self, u: &[f64]) -> Option<Result<&SparseMatrix, StateError>> {
        // Only the direct solve assembles, so only it pays for the room.
        let assembly = self.assembly.as_deref_mut()?;
        if assembly.is_none() {
            *assembly = Some(DragAssembly::new(self.inner.problem()));
        }
        match self.inner.assemble_tangent(u)? {
            Err(e) => Some(Err(e)),
            Ok(k) => {
                let assembly = assembly.as_mut().expect("made above");
                assembly.tangent.values.copy_from_slice(&k.values);
                for (i, &p) in assembly.diagonal_positions.iter().enumerate() {
                    assembly.tangent.values[p] += self.coefficient[i];
                }
                Some(Ok(&assembly.tangent))
            }
        }
    }

    fn tangent_beyond_assembly(&mut self, u: &[f64]) -> Result<Vec<(u32, u32, f64)>, StateError> {
        self.inner.tangent_beyond_assembly(u)
    }

    fn convexify_tangent(&mut self) -> bool {
        self.inner.convexify_tangent()
    }

    fn galerkin_operator(
        &mut self,
        u: &[f64],
        coarse: &Mesh,
        transfer: &Transfer,
    ) -> Option<Result<Vec<f64>, StateError>> {
        self.inner.galerkin_operator(u, coarse, transfer)
    }
}

/// y += s ∘ v, the product.
pub(crate) fn add_to_product(y: &mut [f64], v: &[f64], s: &[f64]) {
    for ((yi, vi), si) in y.iter_mut().zip(v).zip(s) {
        *yi += si * vi;
    }
}

/// The nodal blocks (`Backend::block_diagonal`) with s on their diagonals at the free dofs.
pub(crate) fn add_to_blocks(dofs: &DofMap, blocks: &mut [f64], s: &[f64]) {
    for (&dof, si) in dofs.dof_of_free().iter().zip(s) {
        let (node, i) = (dof as usize / DIM, dof as usize % DIM);
        blocks[9 * node + 4 * i] += si;
    }
}
