//! The coarse predictor of `solver.coarse_predictor`: grid sequencing for each time step, and
//! MG/OPT's coarse corrections inside its Newton solve.
//!
//! Before Newton solves a step on the case's mesh, the same step is solved on the next coarser
//! mesh of the multigrid hierarchy: uₙ and its rate injected (coarse nodes are fine nodes), the
//! growth stretch averaged onto the coarse quadrature points, and the coarse mesh's own drag
//! ξ M_c/Δt and self-contact. The coarse increment, prolonged, gives a second starting point
//!   u₀ = uₙ + P (u_c − I uₙ)
//! beside the extrapolation uₙ + Δt u̇ₙ, and the finer Newton starts from the one with the lower
//! incremental potential (the lower residual on the `paper` form).
//!
//! Where a Newton step of the finer solve falls short (a snap-through: the line search keeps a
//! fraction of the step), the next iteration is a coarse correction (Nash's MG/OPT): the coarse
//! problem tilted so that its gradient at the injected iterate is the restricted finer one,
//! minimised from there, and its increment prolonged as a search direction for the finer line
//! search. The long descent of a snap is then taken on the coarse mesh, at an eighth of the
//! cost per iteration. The coarse solves may have a coarse predictor of their own
//! (`solver.coarse_predictor` > 1).

use super::coupled::{Guesses, Mechanics, Start};
use super::level_maps::LevelMaps;

/// The coarse predictor's Newton tolerance relative to its starting residual: its increment
/// is only a starting point, and its prolongation is far coarser than that.
pub const PREDICTOR_RTOL: f64 = 1e-6;

/// Coarse Newton iterations one correction may take; the coarse state it has reached by then
/// gives the correction, converged or not.
const CORRECTION_NEWTON: usize = 30;

/// A step's mechanics on the next coarser mesh, and the maps to and from it.
pub struct CoarsePredictor {
    pub mechanics: Mechanics,
    pub maps: LevelMaps,
    /// The Newton iterations accepted on this level so far, converged or not.
    pub newton_iterations: usize,
    /// Why the last prediction failed, where it did.
    pub failure: Option<String>,
}

impl CoarsePredictor {
    pub fn new(mechanics: Mechanics, maps: LevelMaps) -> Self {
        CoarsePredictor {
            mechanics,
            maps,
            newton_iterations: 0,
            failure: None,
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
        if let Err(e) = solved {
            self.mechanics.linear.invalidate();
            self.failure = Some(e.to_string());
            return None;
        }
        self.failure = None;
        let increment: Vec<f64> = u.iter().zip(&u_n).map(|(a, b)| a - b).collect();
        let mut finer = start.u.to_vec();
        self.maps.transfer.prolong_add(&increment, &mut finer);
        Some(finer)
    }

    /// The coarse correction at the finer iterate u with residual r (the step's, drag and
    /// contact included), MG/OPT's: P (v − I u) with v the coarse minimiser, from I u, of
    ///   E_c(v) + ½ (v − a)ᵀ C (v − a),   a = I u + C⁻¹ (r_c(I u) − Pᵀ r),
    /// C = ξ M_c/Δt the coarse drag and r_c the coarse residual without it. Moving the drag's
    /// anchor to a adds the linear term that makes the coarse gradient at I u the restricted
    /// finer one, so a coarse descent from there is a finer descent direction. None without
    /// the drag, or where no coarse iteration was accepted.
    pub fn correct(&mut self, dt: f64, g: &[f64], u: &[f64], r: &[f64]) -> Option<Vec<f64>> {
        let drag: Vec<f64> = (self.mechanics.drag.as_ref()?.xi_volume.iter())
            .map(|v| v / dt)
            .collect();
        let v0 = self.maps.inject(u);
        let mut restricted = vec![0.0; v0.len()];
        self.maps.transfer.restrict(r, &mut restricted);
        let mut g_coarse = vec![1.0; self.mechanics.backend.problem().n_qps()];
        self.maps.restrict_growth(g, &mut g_coarse);
        self.mechanics.backend.set_growth_stretch(&g_coarse);
        let r0 = self.mechanics.residual_without_drag(&v0)?;
        let anchor: Vec<f64> = (0..v0.len())
            .map(|i| v0[i] + (r0[i] - restricted[i]) / drag[i])
            .collect();
        let rest = vec![0.0; v0.len()];
        let start = Start {
            u: &v0,
            u_rate: &rest,
            dt,
        };
        let guesses = Guesses {
            start: &start,
            coarse: None,
        };
        let mut v = v0.clone();
        let settings = self.mechanics.settings;
        self.mechanics.settings.max_iterations = CORRECTION_NEWTON;
        let mut accepted = 0;
        let solved = self
            .mechanics
            .solve(&guesses, &anchor, &g_coarse, &mut v, &mut |_| accepted += 1);
        self.mechanics.settings = settings;
        self.newton_iterations += accepted;
        if solved.is_err() {
            self.mechanics.linear.invalidate();
        }
        if accepted == 0 {
            return None;
        }
        let increment: Vec<f64> = v.iter().zip(&v0).map(|(a, b)| a - b).collect();
        let mut direction = vec![0.0; u.len()];
        self.maps.transfer.prolong_add(&increment, &mut direction);
        Some(direction)
    }
}
