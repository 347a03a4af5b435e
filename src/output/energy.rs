//! energy.csv: one row per accepted time step.

use std::fmt::Write as _;

#[derive(Clone, Debug, PartialEq)]
pub struct StepRecord {
    pub step: usize,
    pub t: f64,
    pub dt: f64,
    pub energy: f64,
    pub newton_iterations: usize,
    pub krylov_iterations: usize,
    pub max_f: f64,
    pub wall_seconds: f64,
}

pub const HEADER: &str = "step,t,dt,energy,newton_iterations,krylov_iterations,max_f,wall_seconds";

pub fn csv(records: &[StepRecord]) -> String {
    let mut s = format!("{HEADER}\n");
    for r in records {
        let _ = writeln!(
            s,
            "{},{:.12e},{:.12e},{:.15e},{},{},{:.12e},{:.4}",
            r.step,
            r.t,
            r.dt,
            r.energy,
            r.newton_iterations,
            r.krylov_iterations,
            r.max_f,
            r.wall_seconds
        );
    }
    s
}
