//! Adaptive time stepping (design.md, "Coupling and time"): grow Δt after easy steps, cut it
//! after a failed one, stop once it would fall below Δt_min.

/// Newton iterations at or below which a step counts as easy.
const EASY_NEWTON: usize = 4;
const GROW: f64 = 1.5;
const CUT: f64 = 0.5;

#[derive(Clone, Debug, PartialEq)]
pub struct StepControl {
    pub dt: f64,
    pub dt_min: f64,
    pub dt_max: f64,
    pub adaptive: bool,
}

impl StepControl {
    /// Δt for the step starting at t, shortened to land on t_end.
    pub fn next_dt(&self, t: f64, t_end: f64) -> f64 {
        let remaining = t_end - t;
        // A sliver below 1e-9 Δt left at the end joins this step.
        if remaining <= self.dt * (1.0 + 1e-9) {
            remaining
        } else {
            self.dt
        }
    }

    /// After an accepted step that took `newton_iterations`.
    pub fn accepted(&mut self, newton_iterations: usize) {
        if self.adaptive && newton_iterations <= EASY_NEWTON {
            self.dt = (self.dt * GROW).min(self.dt_max);
        }
    }

    /// After a failed step: the cut Δt, or None when it would fall below Δt_min.
    pub fn cut(&mut self) -> Option<f64> {
        let dt = self.dt * CUT;
        if dt < self.dt_min * (1.0 - 1e-12) {
            return None;
        }
        self.dt = dt;
        Some(dt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_grow_after_easy_steps_and_stop_below_dt_min() {
        let mut c = StepControl {
            dt: 0.1,
            dt_min: 0.02,
            dt_max: 0.2,
            adaptive: true,
        };
        c.accepted(3);
        assert!((c.dt - 0.15).abs() < 1e-15);
        c.accepted(3);
        assert_eq!(c.dt, 0.2);
        c.accepted(9);
        assert_eq!(c.dt, 0.2);
        assert!((c.next_dt(0.9, 1.0) - 0.1).abs() < 1e-15);
        assert_eq!(c.cut(), Some(0.1));
        assert_eq!(c.cut(), Some(0.05));
        assert_eq!(c.cut(), Some(0.025));
        assert_eq!(c.cut(), None);
    }
}
