//! How a Krylov solve ended.

/// Why a Krylov method stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KrylovStop {
    /// ‖b − A x‖ ≤ rtol ‖b‖.
    Converged,
    /// The iteration limit came first.
    IterationLimit,
    /// CG met a direction p with pᵀAp ≤ 0: A is not positive definite here. The iterate so far
    /// (on the first iteration the preconditioned right-hand side) is a descent direction.
    NegativeCurvature,
    /// CG met rᵀM⁻¹r ≤ 0: the preconditioner is not positive definite here.
    IndefinitePreconditioner,
    /// A recurrence scalar (a dot product, a norm) was NaN or infinite: the operator or the
    /// preconditioner produced non-finite values. The iterate is the last finite one.
    NonFinite,
}

impl KrylovStop {
    /// Why CG cannot go on with rᵀM⁻¹r = `rz`, if it cannot.
    pub fn preconditioner_breakdown(rz: f64) -> Option<KrylovStop> {
        if !rz.is_finite() {
            Some(KrylovStop::NonFinite)
        } else if rz <= 0.0 {
            Some(KrylovStop::IndefinitePreconditioner)
        } else {
            None
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KrylovOutcome {
    pub iterations: usize,
    /// ‖b − A x‖ / ‖b‖ as the recurrence estimates it.
    pub relative_residual: f64,
    pub stop: KrylovStop,
}

impl KrylovOutcome {
    /// A solve that ended as `stop` after `iterations`.
    pub fn new(stop: KrylovStop, iterations: usize, relative_residual: f64) -> Self {
        KrylovOutcome {
            iterations,
            relative_residual,
            stop,
        }
    }

    /// b = 0: x = 0 at once.
    pub fn zero_rhs() -> Self {
        Self::new(KrylovStop::Converged, 0, 0.0)
    }

    /// Whether x is the solve's answer: converged, or stopped at negative curvature with a
    /// descent direction.
    pub fn converged(&self) -> bool {
        matches!(
            self.stop,
            KrylovStop::Converged | KrylovStop::NegativeCurvature
        )
    }

    pub fn negative_curvature(&self) -> bool {
        self.stop == KrylovStop::NegativeCurvature
    }

    pub fn preconditioner_indefinite(&self) -> bool {
        self.stop == KrylovStop::IndefinitePreconditioner
    }

    pub fn non_finite(&self) -> bool {
        self.stop == KrylovStop::NonFinite
    }
}
