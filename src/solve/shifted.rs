//! The tangent K + σM for one Newton direction (Levenberg–Marquardt), M the lumped volumes:
//! where the tangent is indefinite, (K + σM) δ = −r with σ large enough is a descent
//! direction of the proper length, where CG on K would stop at negative curvature and hand
//! Newton a preconditioned gradient. The residual and the energy are the inner backend's, so
//! the line search judges the step on the problem itself.

use crate::backend::{Backend, DeviceSolve, MechanicsProblem, SparseMatrix, StateError};
use crate::fem::dofs::{DIM, DofMap};
use crate::linalg::KrylovOutcome;
use crate::mesh::Mesh;
use crate::mesh::hierarchy::Transfer;

/// A backend whose tangent carries σM besides its own.
pub struct Shifted<'a> {
    pub inner: &'a mut dyn Backend,
    /// σ Vₐ at each free dof.
    pub extra: &'a [f64],
    /// The inner backend's shift (the drag's) plus `extra`.
    pub shift: Vec<f64>,
}

impl<'a> Shifted<'a> {
    pub fn new(inner: &'a mut dyn Backend, extra: &'a [f64]) -> Self {
        let shift = match inner.tangent_shift() {
            Some(s) => s.iter().zip(extra).map(|(a, b)| a + b).collect(),
            None => extra.to_vec(),
        };
        Shifted {
            inner,
            extra,
            shift,
        }
    }
}

impl Backend for Shifted<'_> {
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
        self.inner.residual(u, r)
    }

    fn energy(&mut self, u: &[f64]) -> Result<f64, StateError> {
        self.inner.energy(u)
    }

    fn apply_tangent(&mut self, u: &[f64], v: &[f64], y: &mut [f64]) -> Result<(), StateError> {
        self.inner.apply_tangent(u, v, y)?;
        add_to_product(y, v, self.extra);
        Ok(())
    }

    fn apply_preconditioner_tangent(
        &mut self,
        u: &[f64],
        v: &[f64],
        y: &mut [f64],
    ) -> Result<(), StateError> {
        self.inner.apply_preconditioner_tangent(u, v, y)?;
        add_to_product(y, v, self.extra);
        Ok(())
    }

    fn focus(&mut self, elements: Option<&[u32]>) {
        self.inner.focus(elements)
    }

    fn diagonal(&mut self, u: &[f64], d: &mut [f64]) -> Result<(), StateError> {
        self.inner.diagonal(u, d)?;
        add_to_diagonal(d, self.extra);
        Ok(())
    }

    fn block_diagonal(&mut self, u: &[f64], blocks: &mut [f64]) -> Result<(), StateError> {
        self.inner.block_diagonal(u, blocks)?;
        add_to_blocks(&self.inner.problem().dofs, blocks, self.extra);
        Ok(())
    }

    fn device_krylov(
        &mut self,
        request: &DeviceSolve,
        x: &mut [f64],
    ) -> Option<Result<KrylovOutcome, StateError>> {
        let shift = added_shift(request, self.extra);
        let shifted = DeviceSolve {
            shift: Some(&shift),
            ..*request
        };
        self.inner.device_krylov(&shifted, x)
    }

    fn assemble_tangent(&mut self, _u: &[f64]) -> Option<Result<&SparseMatrix, StateError>> {
        // Only the matrix-free path shifts its tangent.
        None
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

// A diagonal shift s (over the free dofs) in each form of the tangent; `solve::damping` adds
// the drag's the same way.

/// y += s ∘ v, the product.
pub(crate) fn add_to_product(y: &mut [f64], v: &[f64], s: &[f64]) {
    for ((yi, vi), si) in y.iter_mut().zip(v).zip(s) {
        *yi += si * vi;
    }
}

/// d += s, the diagonal.
pub(crate) fn add_to_diagonal(d: &mut [f64], s: &[f64]) {
    for (di, si) in d.iter_mut().zip(s) {
        *di += si;
    }
}

/// The nodal blocks (`Backend::block_diagonal`) with s on their diagonals at the free dofs.
pub(crate) fn add_to_blocks(dofs: &DofMap, blocks: &mut [f64], s: &[f64]) {
    for (&dof, si) in dofs.dof_of_free().iter().zip(s) {
        let (node, i) = (dof as usize / DIM, dof as usize % DIM);
        blocks[9 * node + 4 * i] += si;
    }
}

/// A device solve's shift with s added.
pub(crate) fn added_shift(request: &DeviceSolve, s: &[f64]) -> Vec<f64> {
    match request.shift {
        Some(r) => r.iter().zip(s).map(|(a, b)| a + b).collect(),
        None => s.to_vec(),
    }
}
