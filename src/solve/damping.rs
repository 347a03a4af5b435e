//! The drag of `mechanics.damping`: a body force −ξ ∂u/∂t, lumped and backward Euler, so a step
//! from uₙ solves r(u) + (ξ/Δt) M (u − uₙ) = 0 with M the lumped volumes. It is the gradient of
//! E(u) + (ξ/2Δt) (u − uₙ)ᵀ M (u − uₙ) (the incremental potential, so the energy line search
//! still applies), and its tangent K + (ξ/Δt) M is positive definite for small enough Δt: where
//! a snap-through leaves no quasi-static equilibrium near uₙ, the cut steps follow the drag-limited
//! motion to the folded state instead of failing.

use crate::backend::{Backend, DeviceSolve, MechanicsProblem, SparseMatrix, StateError};
use crate::linalg::KrylovOutcome;
use crate::mesh::Mesh;
use crate::mesh::hierarchy::Transfer;
use crate::solve::coupled::DragAssembly;
use crate::solve::shifted::{add_to_blocks, add_to_diagonal, add_to_product, added_shift};

/// A backend with the drag term added.
pub struct Damped<'a> {
    pub inner: &'a mut dyn Backend,
    /// ξ Vₐ / Δt at each free dof.
    pub coefficient: &'a [f64],
    /// uₙ, the state at the start of the step.
    pub start: &'a [f64],
    /// Room for K + (ξ/Δt) M, made when the tangent is first assembled.
    pub assembly: &'a mut Option<DragAssembly>,
}

impl Backend for Damped<'_> {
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
        Some(self.coefficient)
    }

    fn residual(&mut self, u: &[f64], r: &mut [f64]) -> Result<(), StateError> {
        self.inner.residual(u, r)?;
        for i in 0..r.len() {
            r[i] += self.coefficient[i] * (u[i] - self.start[i]);
        }
        Ok(())
    }

    fn energy(&mut self, u: &[f64]) -> Result<f64, StateError> {
        let drag: f64 = (0..u.len())
            .map(|i| 0.5 * self.coefficient[i] * (u[i] - self.start[i]).powi(2))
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

    fn diagonal(&mut self, u: &[f64], d: &mut [f64]) -> Result<(), StateError> {
        self.inner.diagonal(u, d)?;
        add_to_diagonal(d, self.coefficient);
        Ok(())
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
        let shift = added_shift(request, self.coefficient);
        let damped = DeviceSolve {
            shift: Some(&shift),
            ..*request
        };
        self.inner.device_krylov(&damped, x)
    }

    fn assemble_tangent(&mut self, u: &[f64]) -> Option<Result<&SparseMatrix, StateError>> {
        // Only the direct solve assembles, so only it pays for the room.
        if self.assembly.is_none() {
            *self.assembly = Some(DragAssembly::new(self.inner.problem()));
        }
        match self.inner.assemble_tangent(u)? {
            Err(e) => Some(Err(e)),
            Ok(k) => {
                let assembly = self.assembly.as_mut().expect("made above");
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
