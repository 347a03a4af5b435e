//! checkpoint.json: everything a run needs to continue from an accepted step as if it had
//! never stopped — the state, the step size, the energy records and the snapshot series so far,
//! and, where it was written within a step, that step's Newton iterate.
//! Floats are written in shortest round-trip form, so a resumed run starts from the same bits.

use super::energy::StepRecord;
use super::summary::PhaseSeconds;
use crate::solve::coupled::State;
use crate::solve::newton::Restart;
use serde::{Deserialize, Serialize};

pub const FILE: &str = "checkpoint.json";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// The case as TOML, less `time.t_end` and `[output]` (a resumed run may go further).
    pub case: String,
    pub step: usize,
    /// The step size the stepper would try next.
    pub dt: f64,
    pub state: State,
    pub records: Vec<StepRecord>,
    /// (t, file) of every snapshot written so far.
    pub series: Vec<(f64, String)>,
    pub newton_iterations: usize,
    pub krylov_iterations: usize,
    pub factorizations: usize,
    pub step_cuts: usize,
    pub energy: f64,
    /// The step after `step`, part-way through its Newton solve
    /// (`output.checkpoint_newton_every`).
    #[serde(default)]
    pub within_step: Option<WithinStep>,
}

impl Checkpoint {
    /// This checkpoint with the next step part-way through.
    pub fn within(self, step: WithinStep) -> Self {
        Checkpoint {
            within_step: Some(step),
            ..self
        }
    }
}

/// A step part-way through its Newton solve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WithinStep {
    pub dt: f64,
    /// Wall time the step had taken.
    pub wall_seconds: f64,
    /// The same by phase; none in checkpoints written before sulcus kept them (the resumed
    /// step's record then counts that time as `other`).
    #[serde(default)]
    pub phase_seconds: Option<PhaseSeconds>,
    /// The cells the step had moved to, where transport runs (before its Newton solve).
    pub c: Option<Vec<f64>>,
    pub newton: Restart,
}
