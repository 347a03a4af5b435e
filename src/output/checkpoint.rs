//! checkpoint.json: everything a run needs to continue from an accepted step as if it had
//! never stopped — the state, the step size, the energy records and the snapshot series so far.
//! Floats are written in shortest round-trip form, so a resumed run starts from the same bits.

use super::energy::StepRecord;
use crate::solve::coupled::State;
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
}
