//! `sulcus verify`: how accurate the solver is for the time it takes, and where it breaks.
//!
//! - Work–precision: the spherically symmetric growth benchmark (`symmetric`, both stress
//!   forms, F-bar, the paper's material) against its 1D reference (`radial`), and the transport
//!   manufactured solution (`manufactured`), at several mesh levels and Newton tolerances, with
//!   every available backend and linear-solver mode; observed orders of convergence.
//! - Stiffness: Poisson's ratio from 0.3 to 0.4999 on the benchmark, Q1 against F-bar.
//! - Extreme cases (`extreme`): cell Péclet numbers, long and short transport steps, growth up
//!   to the f_max guard, a load that inverts elements, a one-element cortex, a flat ellipsoid.
//!
//! Each study adds rows and checks to the `Report`; `report` writes verify.json, verify.md and
//! work_precision.png.

pub mod extreme;
pub mod manufactured;
pub mod radial;
pub mod report;
pub mod symmetric;

use crate::backend::gpu::Gpu;
use crate::fem::ElementKind;
use crate::physics::mechanics::StressForm;
use crate::physics::transport::AdvectionForm;
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

/// A backend with its linear-solver mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// CPU, assembled tangent: sparse factorisation (LU for the transport).
    CpuDirect,
    /// CPU, matrix-free Krylov (block Jacobi).
    CpuKrylov,
    /// GPU, matrix-free Krylov with device-resident vectors.
    Gpu,
}

impl Mode {
    pub fn label(self) -> &'static str {
        match self {
            Mode::CpuDirect => "cpu direct",
            Mode::CpuKrylov => "cpu matrix-free",
            Mode::Gpu => "gpu matrix-free",
        }
    }
}

/// What a verification run covers.
#[derive(Clone, Debug, Serialize)]
pub struct Plan {
    pub quick: bool,
    /// Mesh levels (`n`, multiples of 4) of the symmetric benchmark.
    pub mechanics_levels: Vec<usize>,
    /// Newton relative tolerances; orders are taken at the tightest.
    pub newton_tolerances: Vec<f64>,
    /// On a software adapter (lavapipe, on the same cores as the CPU modes, 5–10× slower) the
    /// GPU rows stop at this mesh and take only the tightest tolerance, and skip the stiffness
    /// study.
    pub software_gpu_max_n: usize,
    /// Cells per edge of the manufactured transport problem.
    pub transport_levels: Vec<usize>,
    /// The mesh and Poisson's ratios of the stiffness study.
    pub stiff_n: usize,
    pub poisson_ratios: Vec<f64>,
    /// Mesh and end time of the whole-run extreme cases.
    pub extreme_n: usize,
    pub extreme_t_end: f64,
}

impl Plan {
    pub fn new(quick: bool) -> Self {
        if quick {
            Plan {
                quick,
                mechanics_levels: vec![4, 8, 12, 16],
                newton_tolerances: vec![1e-4, 1e-8],
                software_gpu_max_n: 12,
                transport_levels: vec![4, 8, 12, 16],
                stiff_n: 8,
                poisson_ratios: vec![0.3, 0.45, 0.49, 0.499, 0.4999],
                extreme_n: 6,
                extreme_t_end: 4.0,
            }
        } else {
            Plan {
                quick,
                mechanics_levels: vec![4, 8, 12, 16, 24, 32],
                newton_tolerances: vec![1e-3, 1e-6, 1e-10],
                software_gpu_max_n: 16,
                transport_levels: vec![4, 8, 12, 16, 24, 32],
                stiff_n: 16,
                poisson_ratios: vec![0.3, 0.45, 0.49, 0.499, 0.4999],
                extreme_n: 8,
                extreme_t_end: 20.0,
            }
        }
    }
}

pub struct VerifyOptions {
    pub plan: Plan,
    pub out: PathBuf,
    /// Runs the GPU rows where an adapter opens.
    pub gpu: bool,
}

/// One solve of the symmetric benchmark.
#[derive(Clone, Debug, Serialize)]
pub struct MechanicsRow {
    pub form: StressForm,
    pub element: ElementKind,
    pub poisson_ratio: f64,
    pub mode: Mode,
    pub n: usize,
    pub newton_rtol: f64,
    /// "converged" or "failed: <reason>".
    pub status: String,
    pub measured: Option<symmetric::Measured>,
}

/// One solve of the manufactured transport problem.
#[derive(Clone, Debug, Serialize)]
pub struct TransportRow {
    pub form: AdvectionForm,
    pub supg: bool,
    pub mode: Mode,
    pub n: usize,
    pub status: String,
    pub measured: Option<manufactured::Measured>,
}

/// Errors on successive meshes and the orders between them.
#[derive(Clone, Debug, Serialize)]
pub struct Orders {
    pub quantity: String,
    pub case: String,
    pub mode: Mode,
    pub levels: Vec<usize>,
    pub errors: Vec<f64>,
    /// ln(e_k / e_k+1) / ln(n_k+1 / n_k).
    pub orders: Vec<f64>,
    /// The order judged (that of the finest pair) is expected within 0.2 of this.
    pub expected: Option<f64>,
}

impl Orders {
    fn new(
        quantity: &str,
        case: String,
        mode: Mode,
        points: &[(usize, f64)],
        expected: Option<f64>,
    ) -> Self {
        let orders = points
            .windows(2)
            .map(|w| (w[0].1 / w[1].1).ln() / (w[1].0 as f64 / w[0].0 as f64).ln())
            .collect();
        Orders {
            quantity: quantity.into(),
            case,
            mode,
            levels: points.iter().map(|p| p.0).collect(),
            errors: points.iter().map(|p| p.1).collect(),
            orders,
            expected,
        }
    }

    /// The order of the finest pair of meshes.
    pub fn finest(&self) -> Option<f64> {
        self.orders.last().copied()
    }
}

/// A pass/fail statement of the report.
#[derive(Clone, Debug, Serialize)]
pub struct Check {
    pub name: String,
    pub expected: String,
    pub observed: String,
    pub pass: bool,
}

/// The time a mode takes to reach a pole error, interpolated on its work–precision curve.
#[derive(Clone, Debug, Serialize)]
pub struct TimeToError {
    pub mode: Mode,
    pub form: StressForm,
    pub newton_rtol: f64,
    pub wall_seconds: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub plan: Plan,
    pub modes: Vec<Mode>,
    /// The GPU adapter, where one ran, and whether it is a software one.
    pub adapter: Option<String>,
    pub software_adapter: bool,
    pub cpu_threads: usize,
    pub work_precision: Vec<MechanicsRow>,
    pub transport: Vec<TransportRow>,
    pub orders: Vec<Orders>,
    /// Per mode and form, the time to a pole error of `TARGET_POLE_ERROR` at the tightest
    /// Newton tolerance.
    pub time_to_target: Vec<TimeToError>,
    pub stiff: Vec<MechanicsRow>,
    pub extreme: Vec<extreme::Extreme>,
    pub checks: Vec<Check>,
    pub wall_seconds: f64,
}

impl Report {
    pub fn passed(&self) -> bool {
        self.checks.iter().all(|c| c.pass)
    }
}

/// The pole error at which the work–precision comparison is read.
pub const TARGET_POLE_ERROR: f64 = 1e-3;

fn status_of<T>(r: &Result<T, String>) -> String {
    match r {
        Ok(_) => "converged".into(),
        Err(e) => format!("failed: {e}"),
    }
}

/// Runs every study of the plan; progress goes to stderr, one line per solve.
pub fn verify(options: &VerifyOptions) -> Report {
    let start = Instant::now();
    let plan = &options.plan;
    let gpu = if options.gpu {
        match Gpu::open() {
            Ok(gpu) => Some(gpu),
            Err(e) => {
                crate::say!("verify: no GPU rows: {e}");
                None
            }
        }
    } else {
        None
    };
    let mut modes = vec![Mode::CpuDirect, Mode::CpuKrylov];
    if gpu.is_some() {
        modes.push(Mode::Gpu);
    }
    let adapter = gpu.as_ref().map(|g| g.summary.name.clone());
    let software_adapter = gpu.as_ref().is_some_and(|g| g.summary.is_software());
    let mut report = Report {
        plan: plan.clone(),
        modes: modes.clone(),
        adapter,
        software_adapter,
        cpu_threads: rayon::current_num_threads(),
        work_precision: Vec::new(),
        transport: Vec::new(),
        orders: Vec::new(),
        time_to_target: Vec::new(),
        stiff: Vec::new(),
        extreme: Vec::new(),
        checks: Vec::new(),
        wall_seconds: 0.0,
    };
    work_precision(plan, &modes, gpu.as_ref(), &mut report);
    transport(plan, &modes, gpu.as_ref(), &mut report);
    stiffness(plan, &modes, gpu.as_ref(), &mut report);
    extremes(plan, &options.out, &mut report);
    report.wall_seconds = start.elapsed().as_secs_f64();
    report
}

/// One solve of the benchmark, with its progress line.
fn mechanics_row(
    setup: &symmetric::Setup,
    mode: Mode,
    gpu: Option<&Gpu>,
    reference: &radial::RadialSolution,
) -> MechanicsRow {
    let result = symmetric::solve(setup, mode, gpu, reference);
    let nu = setup.lambda / (2.0 * (setup.lambda + symmetric::MU));
    match &result {
        Ok(m) => crate::say!(
            "verify: {:?} {:?} ν = {nu:.4} n = {:2} rtol {:.0e} {}: pole error {:.3e}, L2 {:.3e}, {} Newton / {} Krylov, {:.2} s",
            setup.form,
            setup.element,
            setup.n,
            setup.newton_rtol,
            mode.label(),
            m.pole_error,
            m.l2_error,
            m.newton_iterations,
            m.krylov_iterations,
            m.wall_seconds
        ),
        Err(e) => crate::say!(
            "verify: {:?} {:?} ν = {nu:.4} n = {} {}: {e}",
            setup.form,
            setup.element,
            setup.n,
            mode.label()
        ),
    }
    MechanicsRow {
        form: setup.form,
        element: setup.element,
        poisson_ratio: nu,
        mode,
        n: setup.n,
        newton_rtol: setup.newton_rtol,
        status: status_of(&result),
        measured: result.ok(),
    }
}

const FORMS: [StressForm; 2] = [StressForm::Consistent, StressForm::Paper];

fn work_precision(plan: &Plan, modes: &[Mode], gpu: Option<&Gpu>, report: &mut Report) {
    let tightest = plan
        .newton_tolerances
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    let software = report.software_adapter;
    for form in FORMS {
        let base = symmetric::Setup {
            n: 4,
            lambda: symmetric::PAPER_LAMBDA,
            form,
            element: ElementKind::Fbar,
            newton_rtol: tightest,
        };
        let reference = base.reference();
        for &mode in modes {
            let reduced = mode == Mode::Gpu && software;
            for &rtol in &plan.newton_tolerances {
                if reduced && rtol != tightest {
                    continue;
                }
                for &n in &plan.mechanics_levels {
                    if reduced && n > plan.software_gpu_max_n {
                        continue;
                    }
                    let setup = symmetric::Setup {
                        n,
                        newton_rtol: rtol,
                        ..base
                    };
                    let row = mechanics_row(&setup, mode, gpu, &reference);
                    report.work_precision.push(row);
                }
            }
            let rows: Vec<&MechanicsRow> = (report.work_precision.iter())
                .filter(|r| r.form == form && r.mode == mode && r.newton_rtol == tightest)
                .collect();
            let case = format!("{form:?}, F-bar, ν = 0.49, Newton rtol {tightest:.0e}");
            let quantities: [(&str, ErrorOf, Option<f64>); 3] = [
                ("pole displacement", |m| m.pole_error, Some(2.0)),
                ("u in L2", |m| m.l2_error, Some(2.0)),
                ("energy", |m| m.energy_error, None),
            ];
            for (quantity, error, expected) in quantities {
                let points: Vec<(usize, f64)> = rows
                    .iter()
                    .filter_map(|r| r.measured.as_ref().map(|m| (r.n, error(m))))
                    .collect();
                // The GPU solves the CPU's discretisation: it is held to agree with the CPU
                // (below), the orders are judged on the CPU.
                let expected = expected.filter(|_| mode != Mode::Gpu);
                let orders = Orders::new(quantity, case.clone(), mode, &points, expected);
                check_orders(&orders, rows.len(), &mut report.checks);
                report.orders.push(orders);
            }
            let curve: Vec<(f64, f64)> = rows
                .iter()
                .filter_map(|r| r.measured.as_ref())
                .map(|m| (m.wall_seconds, m.pole_error))
                .collect();
            if let Some(wall_seconds) = time_to_reach(&curve, TARGET_POLE_ERROR) {
                report.time_to_target.push(TimeToError {
                    mode,
                    form,
                    newton_rtol: tightest,
                    wall_seconds,
                });
            }
        }
        check_agreement(report, form, tightest);
    }
}

/// Every mode's pole displacement and energy at the tightest tolerance against CPU direct's,
/// mesh by mesh.
fn check_agreement(report: &mut Report, form: StressForm, rtol: f64) {
    let at = |mode: Mode, n: usize| {
        (report.work_precision.iter())
            .find(|r| r.form == form && r.mode == mode && r.n == n && r.newton_rtol == rtol)
            .and_then(|r| r.measured.as_ref())
    };
    let mut checks = Vec::new();
    for &mode in report.modes.iter().filter(|&&m| m != Mode::CpuDirect) {
        let mut worst: (f64, f64) = (0.0, 0.0);
        let mut compared = 0;
        for r in report.work_precision.iter().filter(|r| {
            r.form == form && r.mode == mode && r.newton_rtol == rtol && r.measured.is_some()
        }) {
            let (Some(m), Some(d)) = (r.measured.as_ref(), at(Mode::CpuDirect, r.n)) else {
                continue;
            };
            worst.0 = worst.0.max((m.u_pole - d.u_pole).abs() / d.u_pole.abs());
            worst.1 = worst.1.max((m.energy - d.energy).abs() / d.energy.abs());
            compared += 1;
        }
        checks.push(Check {
            name: format!(
                "{} agrees with cpu direct ({form:?}, Newton rtol {rtol:.0e})",
                mode.label()
            ),
            expected: format!("pole displacement and energy within {AGREEMENT:.0e} relative on every mesh both solved"),
            observed: format!(
                "{compared} meshes: pole {:.1e}, energy {:.1e}",
                worst.0, worst.1
            ),
            pass: compared > 0 && worst.0 <= AGREEMENT && worst.1 <= AGREEMENT,
        });
    }
    report.checks.extend(checks);
}

/// Which error of a measured solve.
type ErrorOf = fn(&symmetric::Measured) -> f64;

/// How closely the modes must agree at the tightest Newton tolerance.
pub const AGREEMENT: f64 = 1e-6;

/// The wall time at which a curve of (seconds, error) over refining meshes first reaches
/// `target`, interpolated linearly in log–log between the two meshes that bracket it.
pub fn time_to_reach(curve: &[(f64, f64)], target: f64) -> Option<f64> {
    curve.windows(2).find_map(|w| {
        let ((t0, e0), (t1, e1)) = (w[0], w[1]);
        if e0 >= target && e1 <= target && e0 > e1 {
            let s = (e0.ln() - target.ln()) / (e0.ln() - e1.ln());
            Some((t0.ln() + s * (t1.ln() - t0.ln())).exp())
        } else if e0 <= target {
            Some(t0)
        } else {
            None
        }
    })
}

/// The finest pair's order within 0.2 of the expected one, every level solved.
fn check_orders(orders: &Orders, levels: usize, checks: &mut Vec<Check>) {
    let Some(expected) = orders.expected else {
        return;
    };
    let observed = orders.finest();
    let solved = orders.levels.len() == levels;
    checks.push(Check {
        name: format!(
            "order of {} ({}, {})",
            orders.quantity,
            orders.case,
            orders.mode.label()
        ),
        expected: format!("{expected} ± 0.2 on the finest pair, every level solved"),
        observed: match observed {
            Some(p) => format!("{p:.3} ({} of {levels} levels solved)", orders.levels.len()),
            None => format!("{} of {levels} levels solved", orders.levels.len()),
        },
        pass: solved && observed.is_some_and(|p| (p - expected).abs() <= 0.2),
    });
}

fn transport(plan: &Plan, modes: &[Mode], gpu: Option<&Gpu>, report: &mut Report) {
    let transport_modes: Vec<Mode> = modes
        .iter()
        .copied()
        .filter(|&m| m != Mode::CpuKrylov)
        .collect();
    for form in [AdvectionForm::Paper, AdvectionForm::Conservative] {
        for supg in [false, true] {
            for &mode in &transport_modes {
                let mut points = Vec::new();
                for &n in &plan.transport_levels {
                    let result = manufactured::solve(n, form, supg, mode, gpu);
                    match &result {
                        Ok(m) => {
                            crate::say!(
                                "verify: transport {form:?} supg {supg} n = {n:2} {}: L2 error {:.3e}, {} Krylov, {:.2} s",
                                mode.label(),
                                m.l2_error,
                                m.krylov_iterations,
                                m.wall_seconds
                            );
                            points.push((n, m.l2_error));
                        }
                        Err(e) => crate::say!(
                            "verify: transport {form:?} supg {supg} n = {n} {}: {e}",
                            mode.label()
                        ),
                    }
                    report.transport.push(TransportRow {
                        form,
                        supg,
                        mode,
                        n,
                        status: status_of(&result),
                        measured: result.ok(),
                    });
                }
                let case = format!(
                    "manufactured, {form:?} advection, {}",
                    if supg { "SUPG" } else { "Galerkin" }
                );
                let expected = (!supg).then_some(2.0);
                let orders = Orders::new("c in L2", case, mode, &points, expected);
                check_orders(&orders, plan.transport_levels.len(), &mut report.checks);
                report.orders.push(orders);
            }
        }
    }
}

fn stiffness(plan: &Plan, modes: &[Mode], gpu: Option<&Gpu>, report: &mut Report) {
    let form = StressForm::Consistent;
    for element in [ElementKind::Q1, ElementKind::Fbar] {
        for &nu in &plan.poisson_ratios {
            let setup = symmetric::Setup {
                n: plan.stiff_n,
                lambda: symmetric::lambda_for(nu),
                form,
                element,
                newton_rtol: 1e-8,
            };
            let reference = setup.reference();
            for &mode in modes {
                if mode == Mode::Gpu && report.software_adapter {
                    continue;
                }
                let mut row = mechanics_row(&setup, mode, gpu, &reference);
                row.poisson_ratio = nu;
                report.stiff.push(row);
            }
        }
    }
    // Locking shows in the energy (the displacement of this benchmark is held by the volume
    // constraint, so its error hardly grows with ν).
    let error_at = |element: ElementKind, nu: f64| {
        (report.stiff.iter())
            .find(|r| r.element == element && r.poisson_ratio == nu && r.mode == Mode::CpuDirect)
            .and_then(|r| r.measured.as_ref())
            .map(|m| m.energy_error)
    };
    let (stiffest, softest) = (
        plan.poisson_ratios.iter().copied().fold(0.0, f64::max),
        plan.poisson_ratios.iter().copied().fold(0.5, f64::min),
    );
    let q1 = (
        error_at(ElementKind::Q1, softest),
        error_at(ElementKind::Q1, stiffest),
    );
    let fbar = (
        error_at(ElementKind::Fbar, softest),
        error_at(ElementKind::Fbar, stiffest),
    );
    report.checks.push(Check {
        name: format!(
            "F-bar is free of the locking of Q1 (energy error, n = {}, cpu direct)",
            plan.stiff_n
        ),
        expected: format!(
            "F-bar's energy error at ν = {stiffest} at most twice its error at ν = {softest}; Q1's more than twice (locking)"
        ),
        observed: format!(
            "ν = {softest} / {stiffest}: Q1 {} / {}, F-bar {} / {}",
            sci(q1.0),
            sci(q1.1),
            sci(fbar.0),
            sci(fbar.1)
        ),
        pass: match (q1, fbar) {
            ((Some(q3), Some(q9)), (Some(f3), Some(f9))) => f9 <= 2.0 * f3 && q9 > 2.0 * q3,
            _ => false,
        },
    });
}

fn sci(v: Option<f64>) -> String {
    v.map_or("—".into(), |v| format!("{v:.2e}"))
}

fn extremes(plan: &Plan, out: &std::path::Path, report: &mut Report) {
    let mut cases = Vec::new();
    for pe in [1.0, 10.0, 100.0, 1000.0] {
        for supg in [false, true] {
            cases.push(guarded(&format!("Pe = {pe}"), || extreme::peclet(pe, supg)));
        }
    }
    let mut finest = None;
    for scale in [0.1, 1.0, 10.0, 100.0] {
        cases.push(guarded("transport time step", || {
            extreme::transport_dt(scale, plan.extreme_n, 50.0, &mut finest)
        }));
    }
    let n = plan.extreme_n;
    let t_end = plan.extreme_t_end;
    let base = vec![format!("mesh.n={n}"), format!("time.t_end={t_end}")];
    let with = |more: &[&str]| -> Vec<String> {
        let mut o = base.clone();
        o.extend(more.iter().map(|s| s.to_string()));
        o
    };
    let runs: Vec<(&str, &str, Vec<String>)> = vec![
        (
            "growth to the f_max guard",
            "paper law, f = 1 + 0.5 t, f_max = 1.9",
            with(&[
                "transport.enabled=false",
                "growth.law=\"paper\"",
                "growth.f_max=1.9",
                "growth.prescribed_rate=0.5",
                "time.t_end=4.0",
            ]),
        ),
        (
            "toward det F ≤ 0",
            "linear law, f = 1 + 2 t (g = f: the cortex doubles its area per second)",
            with(&[
                "transport.enabled=false",
                "growth.law=\"linear\"",
                "growth.f_max=100.0",
                "growth.prescribed_rate=2.0",
                "time.t_end=4.0",
                "mechanics.damping=0.0",
            ]),
        ),
        (
            "one-element cortex",
            "mesh.cortex_layers = 1",
            with(&["mesh.cortex_layers=1"]),
        ),
        (
            "flat ellipsoid",
            "axes (1, 0.5, 1)",
            with(&["geometry.axes=[1.0, 0.5, 1.0]"]),
        ),
    ];
    for (group, name, overrides) in runs {
        let dir = out.join("extreme").join(slug(group));
        cases.push(guarded(group, || {
            extreme::whole_run(group, name, &overrides, &dir)
        }));
    }
    for c in &cases {
        crate::say!(
            "verify: extreme {} / {}: {} {}",
            c.group,
            c.case,
            c.outcome,
            c.detail
        );
    }
    let all_finite = cases.iter().all(|c| c.finite);
    let all_reasoned = cases.iter().all(|c| !c.outcome.is_empty());
    let no_panic = cases.iter().all(|c| !c.outcome.starts_with("panicked"));
    report.checks.push(Check {
        name: "extreme cases end with an outcome, never NaN or a panic".into(),
        expected: "every row: an outcome, finite numbers, no panic".into(),
        observed: format!(
            "{} rows; finite: {all_finite}; no panic: {no_panic}",
            cases.len()
        ),
        pass: all_finite && all_reasoned && no_panic,
    });
    let galerkin_oscillates = cases
        .iter()
        .any(|c| c.case == "Pe = 100, Galerkin" && c.outcome == "oscillates");
    let supg_bounded = cases
        .iter()
        .filter(|c| c.group == "cell Péclet number" && c.case.ends_with("SUPG"))
        .all(|c| c.outcome == "bounded");
    report.checks.push(Check {
        name: "SUPG keeps the boundary layer bounded where Galerkin oscillates".into(),
        expected: "SUPG bounded at every Pe; Galerkin oscillates at Pe = 100".into(),
        observed: format!(
            "SUPG bounded: {supg_bounded}; Galerkin oscillates at 100: {galerkin_oscillates}"
        ),
        pass: supg_bounded && galerkin_oscillates,
    });
    report.extreme = cases;
}

/// Runs one case, recording a panic as its outcome (a panic is a bug the report must show).
fn guarded(group: &str, f: impl FnOnce() -> extreme::Extreme) -> extreme::Extreme {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|p| {
        let message = p
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_default();
        extreme::Extreme {
            group: group.into(),
            case: String::new(),
            outcome: format!("panicked: {message}"),
            detail: String::new(),
            finite: false,
        }
    })
}

fn slug(s: &str) -> String {
    s.chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect::<String>()
        .split('-')
        .filter(|p| !p.is_empty())
        .collect::<Vec<_>>()
        .join("-")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orders_of_a_second_order_sequence_on_uneven_meshes() {
        let points: Vec<(usize, f64)> = [4, 8, 12, 16]
            .iter()
            .map(|&n| (n, 3.0 / (n * n) as f64))
            .collect();
        let o = Orders::new("x", String::new(), Mode::CpuDirect, &points, Some(2.0));
        assert!(
            o.orders.iter().all(|p| (p - 2.0).abs() < 1e-12),
            "{:?}",
            o.orders
        );
        let mut checks = Vec::new();
        check_orders(&o, 4, &mut checks);
        assert!(checks[0].pass);
        // A level that failed to solve fails the check, whatever the orders.
        check_orders(&o, 5, &mut checks);
        assert!(!checks[1].pass);
    }

    #[test]
    fn time_to_an_error_interpolates_log_log_between_the_bracketing_meshes() {
        // e = 1/t: the error 1e-2 is reached at t = 100.
        let curve = [(1.0, 1.0), (10.0, 0.1), (1000.0, 1e-3)];
        let t = time_to_reach(&curve, 1e-2).unwrap();
        assert!((t - 100.0).abs() < 1e-9, "{t}");
        assert_eq!(time_to_reach(&curve, 1e-4), None);
        assert_eq!(time_to_reach(&curve, 2.0), Some(1.0));
    }
}
