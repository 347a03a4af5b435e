//! energy.csv: the initial state (step 0) and one row per accepted time step, with the energy
//! rates of `physics::energy` (empty where fewer than four points exist) and a flag on steps
//! where d²E/dt² < 0.

use crate::morphometrics::Morphometrics;
use crate::output::summary::PhaseSeconds;
use crate::physics::energy::energy_rates;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    pub step: usize,
    pub t: f64,
    pub dt: f64,
    pub energy: f64,
    pub newton_iterations: usize,
    pub krylov_iterations: usize,
    /// Of the Newton iterations, those taken with the cortex relaxed (`solver.relax_cortex`).
    #[serde(default)]
    pub relaxed_newton_iterations: usize,
    /// Of the Krylov iterations, those of the cortex relaxation's masked solves.
    #[serde(default)]
    pub relaxation_krylov_iterations: usize,
    pub max_f: f64,
    /// ∫ c dv over the deformed shell; empty in the csv where transport does not run.
    pub cell_mass: Option<f64>,
    pub wall_seconds: f64,
    /// The outer surface's measures (`morphometrics`); none where the hull could not be built.
    #[serde(default)]
    pub morphometrics: Option<Morphometrics>,
    /// Node–triangle pairs within d̂ (`mechanics.contact`); none with contact off.
    #[serde(default)]
    pub contact_pairs: Option<usize>,
    /// `wall_seconds` by phase; none in records of checkpoints written before sulcus kept them.
    #[serde(default)]
    pub phase_seconds: Option<PhaseSeconds>,
}

pub const HEADER: &str = "step,t,dt,energy,dE_dt,d2E_dt2,d2E_dt2_negative,newton_iterations,krylov_iterations,max_f,cell_mass,wall_seconds,gyrification_index,sulcal_depth_mean,sulcal_depth_max,wavelength,wavelength_cut,fold_onset,self_intersections,contact_pairs,relaxed_newton_iterations,beyond_basal_plane,relaxation_krylov_iterations,transport_seconds,preconditioner_setup_seconds,krylov_seconds,line_search_seconds,other_seconds";

/// (dE/dt, d²E/dt²) of each record; none where a difference quotient is not finite (steps so
/// short that the divided differences overflow or lose every digit).
pub fn rates(records: &[StepRecord]) -> Vec<Option<(f64, f64)>> {
    let t: Vec<f64> = records.iter().map(|r| r.t).collect();
    let e: Vec<f64> = records.iter().map(|r| r.energy).collect();
    (energy_rates(&t, &e).into_iter())
        .map(|rate| rate.filter(|(d1, d2)| d1.is_finite() && d2.is_finite()))
        .collect()
}

pub fn csv(records: &[StepRecord]) -> String {
    let mut s = format!("{HEADER}\n");
    for (r, rate) in records.iter().zip(rates(records)) {
        let (d1, d2, negative) = match rate {
            Some((d1, d2)) => (
                format!("{d1:.9e}"),
                format!("{d2:.9e}"),
                u8::from(d2 < 0.0).to_string(),
            ),
            None => (String::new(), String::new(), String::new()),
        };
        let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.9e}"));
        let m = r.morphometrics.as_ref();
        let phases = r.phase_seconds.map_or(",,,,".into(), |p| {
            let [a, b, c, d, e] = [
                p.transport,
                p.preconditioner_setup,
                p.krylov,
                p.line_search,
                p.other,
            ];
            format!("{a:.4},{b:.4},{c:.4},{d:.4},{e:.4}")
        });
        let _ = writeln!(
            s,
            "{},{:.12e},{:.12e},{:.15e},{d1},{d2},{negative},{},{},{:.12e},{},{:.4},{},{},{},{},{},{},{},{},{},{},{},{phases}",
            r.step,
            r.t,
            r.dt,
            r.energy,
            r.newton_iterations,
            r.krylov_iterations,
            r.max_f,
            r.cell_mass.map_or(String::new(), |m| format!("{m:.12e}")),
            r.wall_seconds,
            opt(m.map(|m| m.gyrification_index)),
            opt(m.map(|m| m.sulcal_depth_mean)),
            opt(m.map(|m| m.sulcal_depth_max)),
            opt(m.and_then(|m| m.wavelength)),
            opt(m.map(|m| m.wavelength_cut)),
            opt(m.and_then(|m| m.fold_onset)),
            m.map_or(String::new(), |m| m.self_intersections.to_string()),
            r.contact_pairs.map_or(String::new(), |n| n.to_string()),
            r.relaxed_newton_iterations,
            m.and_then(|m| m.beyond_basal_plane)
                .map_or(String::new(), |n| n.to_string()),
            r.relaxation_krylov_iterations,
        );
    }
    s
}
