//! Extreme cases: where the methods are pushed past their comfortable range, each ends in an
//! outcome with a reason — converged, converged after n cuts of Δt, or stopped with a reason —
//! and never in NaN or a panic.

use super::manufactured::boundary_layer;
use crate::backend::cpu::transport::CpuTransport;
use crate::backend::transport::Transport;
use crate::case::Case;
use crate::fem::geometry::ReferenceGeometry;
use crate::output::summary::Summary;
use crate::run::{self, BackendChoice, RunError, RunOptions};
use std::path::Path;
use std::sync::Arc;

/// The quick-start scene, the base of the whole-run cases (carried in the binary, so `sulcus
/// verify` runs anywhere).
const BASE: &str = include_str!("../../cases/quickstart.toml");

#[derive(Clone, Debug, serde::Serialize)]
pub struct Extreme {
    pub group: String,
    pub case: String,
    /// "converged", "converged, Δt cut n times", "bounded", "oscillates", "stopped: <reason>".
    pub outcome: String,
    /// The numbers behind the outcome.
    pub detail: String,
    /// Every number the case produced is finite.
    pub finite: bool,
}

/// The quick-start case with `overrides`.
fn case(name: &str, overrides: &[String]) -> Result<Case, String> {
    let mut all = vec![format!("name=\"{name}\"")];
    all.extend_from_slice(overrides);
    Case::from_toml(BASE, "cases/quickstart.toml", name, &all).map_err(|e| e.to_string())
}

/// Negative values this small are the solver's round-off, not a loss of positivity.
const POSITIVITY_ROUND_OFF: f64 = 1e-9;

/// The cell Péclet study: the steady boundary layer at Pe = |v| h / (2D) with and without SUPG.
pub fn peclet(peclet: f64, supg: bool) -> Extreme {
    let name = format!("Pe = {peclet}, {}", if supg { "SUPG" } else { "Galerkin" });
    let (outcome, detail, finite) = match boundary_layer(10, peclet, supg) {
        Ok((lo, hi)) => {
            // The exact solution lies in [0, 1]; 1 % of the range is the tolerance for "bounded".
            let (under, over) = ((-lo).max(0.0), (hi - 1.0).max(0.0));
            let bounded = under <= 0.01 && over <= 0.01;
            (
                if bounded { "bounded" } else { "oscillates" }.to_string(),
                format!(
                    "c ∈ [{lo:.3e}, {hi:.4}]: undershoot {under:.2e}, overshoot {over:.2e}, {}",
                    if lo >= -POSITIVITY_ROUND_OFF {
                        "positive"
                    } else {
                        "not positive"
                    }
                ),
                true,
            )
        }
        Err(reason) => (format!("stopped: {reason}"), String::new(), true),
    };
    Extreme {
        group: "cell Péclet number".into(),
        case: name,
        outcome,
        detail,
        finite,
    }
}

/// Backward Euler on the quick-start transport alone (radial migration, SUPG, `paper`
/// advection, R = 0, mesh.n = `n`) with Δt = `scale` × the case's 0.5 s, to t = `t_end`. Cells
/// flow in at the ventricle and pile up under the zero-flux outer surface, so c grows without a
/// fixed bound; "bounded" means finite and positive, and the state at t_end is compared with
/// that of the first (finest) Δt, which `finest` keeps.
pub fn transport_dt(scale: f64, n: usize, t_end: f64, finest: &mut Option<Vec<f64>>) -> Extreme {
    let result = (|| -> Result<(f64, f64, usize, Vec<f64>), String> {
        let case = case("transport-dt", &[format!("mesh.n={n}")])?;
        let mesh = Arc::new(run::build_mesh(&case));
        let geometry = Arc::new(ReferenceGeometry::new(&mesh).map_err(|e| e.to_string())?);
        let mut transport = CpuTransport::new(run::build_transport(&case, mesh.clone(), geometry));
        let dt = scale * case.time.dt.expect("validated");
        let mut c = run::initial_concentration(&case, &mesh);
        let (mut lo, mut hi, mut t, mut steps) = (f64::INFINITY, f64::NEG_INFINITY, 0.0, 0);
        while t < t_end * (1.0 - 1e-12) {
            let step = dt.min(t_end - t);
            c = transport
                .step(None, &c, step)
                .map_err(|e| format!("{e} at t = {t}"))?;
            t += step;
            steps += 1;
            for &v in &c {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        Ok((lo, hi, steps, c))
    })();
    let name = format!("Δt = {scale} × 0.5 s");
    let (outcome, detail, finite) = match result {
        Ok((lo, hi, steps, c)) => {
            let finite = lo.is_finite() && hi.is_finite();
            let against = match finest.as_ref() {
                None => "the finest step".to_string(),
                Some(reference) => {
                    let scale = reference.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                    let worst =
                        (c.iter().zip(reference)).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
                    format!(
                        "max |c − c(Δt = 0.05 s)| at t = {t_end}: {:.2e} of max c",
                        worst / scale
                    )
                }
            };
            if finest.is_none() {
                *finest = Some(c);
            }
            (
                if finite && lo >= -POSITIVITY_ROUND_OFF {
                    "bounded"
                } else {
                    "unbounded or negative"
                }
                .to_string(),
                format!(
                    "{steps} steps to t = {t_end}: c ∈ [{lo:.4}, {hi:.4}] over the run; {against}"
                ),
                finite,
            )
        }
        Err(reason) => (format!("stopped: {reason}"), String::new(), true),
    };
    Extreme {
        group: "transport time step".into(),
        case: name,
        outcome,
        detail,
        finite,
    }
}

/// A whole run of the quick-start scene with `overrides` (CPU backend), into `out`.
pub fn whole_run(group: &str, name: &str, overrides: &[String], out: &Path) -> Extreme {
    let result = case(name, overrides).and_then(|case| {
        let options = RunOptions {
            backend: BackendChoice::Cpu,
            out: out.to_path_buf(),
            progress: false,
            resume: false,
            max_wall: None,
        };
        run::run(&case, &options).map_err(|e| match e {
            RunError::Input(e) => e.to_string(),
            RunError::Io(m) => m,
        })
    });
    let (outcome, detail, finite) = match result {
        Ok(s) => {
            let finite = summary_is_finite(&s) && energy_csv_is_finite(&out.join("energy.csv"));
            let outcome = match (s.status.as_str(), s.step_cuts) {
                ("completed", 0) => "converged".to_string(),
                ("completed", n) => format!("converged, Δt cut {n} times"),
                (status, _) => format!(
                    "stopped ({} cuts): {}",
                    s.step_cuts,
                    status.trim_start_matches("failed: ")
                ),
            };
            let detail = format!(
                "{} steps to t = {:.4}, {} Newton iterations, max f = {:.3}, u_pole = {:.4e}, range of the outer normal displacement {:.3e}",
                s.steps,
                s.t_final,
                s.newton_iterations,
                s.max_f,
                s.u_pole[0],
                s.outer_normal_displacement_range
            );
            (outcome, detail, finite)
        }
        Err(reason) => (format!("refused: {reason}"), String::new(), true),
    };
    Extreme {
        group: group.into(),
        case: name.into(),
        outcome,
        detail,
        finite,
    }
}

fn summary_is_finite(s: &Summary) -> bool {
    let numbers = [
        s.t_final,
        s.energy,
        s.max_displacement,
        s.max_f,
        s.outer_area_ratio,
        s.outer_normal_displacement_rms,
        s.outer_normal_displacement_range,
    ];
    numbers.iter().chain(&s.u_pole).all(|v| v.is_finite())
        && s.c_pole.is_none_or(f64::is_finite)
        && s.cell_mass.is_none_or(f64::is_finite)
}

/// Every number in energy.csv (after its header) parses and is finite.
fn energy_csv_is_finite(path: &Path) -> bool {
    let Ok(text) = std::fs::read_to_string(path) else {
        return false;
    };
    text.lines().skip(1).all(|line| {
        line.split(',')
            .filter(|f| !f.is_empty())
            .all(|f| f.trim().parse::<f64>().is_ok_and(f64::is_finite))
    })
}
