//! The multigrid levels as the host's set-up left them (`solve::multigrid`), for a backend
//! that runs the V-cycle on its own device from them.

use super::MechanicsProblem;
use crate::linalg::chebyshev::ChebyshevPolynomial;
use crate::mesh::hierarchy::Transfer;

/// A coarser level as the last set-up left it.
pub struct LevelState<'a> {
    pub problem: &'a MechanicsProblem,
    /// The state (free dofs) and the growth stretch per quadrature point.
    pub u: &'a [f64],
    pub g: &'a [f64],
    /// The drag's diagonal (free dofs), restricted.
    pub shift: Option<&'a [f64]>,
    /// Pᵀ K P as element matrices (`fem::galerkin`), where the level is Galerkin.
    pub element_matrices: Option<&'a [f64]>,
    /// The nodal blocks of its tangent, drag excluded (`Backend::block_diagonal`); empty on
    /// the coarsest level.
    pub blocks: &'a [f64],
    /// Its smoother's polynomial and λ_max of D⁻¹K; none on the coarsest (factored) level.
    pub chebyshev: Option<(ChebyshevPolynomial, f64)>,
    /// From this level to the next finer one.
    pub transfer: &'a Transfer,
}

/// What a device's V-cycle takes from the host's.
pub trait MultigridLevels {
    /// Levels, the finest included.
    fn levels(&self) -> usize;
    /// The finest level's smoother: its polynomial and λ_max of D⁻¹K at the last set-up.
    fn fine_chebyshev(&self) -> (ChebyshevPolynomial, f64);
    /// The coarser levels at the last set-up, the next coarser first.
    fn coarse_levels(&self) -> Vec<LevelState<'_>>;
    /// x ← K⁻¹ x on the coarsest level (free dofs), by its factorisation.
    fn solve_coarsest(&self, x: &mut [f64]);
}
