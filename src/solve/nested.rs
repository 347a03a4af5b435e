//! The coarse predictor of `solver.coarse_predictor`: grid sequencing, one time step at a time.
//!
//! Before Newton solves a step on the case's mesh, the same step is solved on the next coarser
//! mesh of the multigrid hierarchy: uₙ and its rate injected (coarse nodes are fine nodes), the
//! growth stretch averaged onto the coarse quadrature points, and the coarse mesh's own drag
//! ξ M_c/Δt and self-contact. The coarse increment, prolonged, gives a second starting point
//!   u₀ = uₙ + P (u_c − I uₙ)
//! beside the extrapolation uₙ + Δt u̇ₙ, and the finer Newton starts from the one with the lower
//! incremental potential (the lower residual on the `paper` form). Where a fold snaps through,
//! the long descent of the incremental potential is taken on the coarse mesh, at an eighth of
//! the cost per iteration, and the finer solve starts near the folded state. The coarse solve
//! may have a coarse predictor of its own (`solver.coarse_predictor` > 1).

use super::coupled::{Mechanics, Start};
use super::level_maps::LevelMaps;

/// The coarse predictor's Newton tolerance relative to its starting residual: its increment
/// is only a starting point, and its prolongation is far coarser than that.
pub const PREDICTOR_RTOL: f64 = 1e-6;

/// A step's mechanics on the next coarser mesh, and the maps to and from it.
pub struct CoarsePredictor {
    pub mechanics: Mechanics,
    pub maps: LevelMaps,
    /// The Newton iterations accepted on this level so far, converged or not.
    pub newton_iterations: usize,
}

impl CoarsePredictor {
    pub fn new(mechanics: Mechanics, maps: LevelMaps) -> Self {
        CoarsePredictor {
            mechanics,
            maps,
            newton_iterations: 0,
        }
    }

    /// The finer state for the step from `start` under the finer growth stretch `g`, where the
    /// coarse solve converges.
    pub fn predict(&mut self, start: &Start, g: &[f64]) -> Option<Vec<f64>> {
        let u_n = self.maps.inject(start.u);
        let rate = self.maps.inject(start.u_rate);
        let mut g_coarse = vec![1.0; self.mechanics.backend.problem().n_qps()];
        self.maps.restrict_growth(g, &mut g_coarse);
        let coarse_start = Start {
            u: &u_n,
            u_rate: &rate,
            dt: start.dt,
        };
        let mut u = u_n.clone();
        let mut accepted = 0;
        let solved = self
            .mechanics
            .equilibrate(&coarse_start, &g_coarse, &mut u, &mut |_| accepted += 1);
        self.newton_iterations += accepted;
        if solved.is_err() {
            self.mechanics.linear.invalidate();
            return None;
        }
        let increment: Vec<f64> = u.iter().zip(&u_n).map(|(a, b)| a - b).collect();
        let mut finer = start.u.to_vec();
        self.maps.transfer.prolong_add(&increment, &mut finer);
        Some(finer)
    }
}
