//! The outputs of `sulcus verify`: verify.json (every row and check), verify.md (tables to
//! paste into a paper) and work_precision.png (pole error against wall time, log–log, one
//! curve per backend, mode and Newton tolerance; a panel per stress form).

use super::{Mode, Orders, Report, TARGET_POLE_ERROR};
use crate::output::plot::register_font;
use crate::output::write_atomic;
use crate::physics::mechanics::StressForm;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// Writes verify.json, verify.md and work_precision.png into `out`.
pub fn write(report: &Report, out: &Path) -> Result<(), String> {
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let json = serde_json::to_string_pretty(report).map_err(|e| e.to_string())?;
    for (name, bytes) in [
        ("verify.json", json.into_bytes()),
        ("verify.md", markdown(report).into_bytes()),
    ] {
        let path = out.join(name);
        write_atomic(&path, &bytes).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    work_precision_png(report, &out.join("work_precision.png"))
}

fn sci(v: f64) -> String {
    format!("{v:.2e}")
}

fn form_name(form: StressForm) -> &'static str {
    match form {
        StressForm::Consistent => "consistent",
        StressForm::Paper => "paper",
    }
}

/// Text for a Markdown table cell: `|` escaped (reasons quote |r|).
fn cell(text: &str) -> String {
    text.replace('|', "\\|")
}

/// A Markdown table's header row and its separator.
fn header(s: &mut String, columns: &[&str]) {
    let _ = writeln!(s, "| {} |", columns.join(" | "));
    let _ = writeln!(s, "|{}", "---|".repeat(columns.len()));
}

fn orders_table(s: &mut String, orders: &[&Orders]) {
    header(
        s,
        &[
            "quantity",
            "case",
            "mode",
            "levels (n)",
            "errors",
            "orders",
            "expected",
        ],
    );
    for o in orders {
        let list = |v: &[f64], f: fn(f64) -> String| {
            v.iter().map(|&x| f(x)).collect::<Vec<_>>().join(", ")
        };
        let levels: Vec<String> = o.levels.iter().map(|n| n.to_string()).collect();
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} |",
            o.quantity,
            o.case,
            o.mode.label(),
            levels.join(", "),
            list(&o.errors, sci),
            list(&o.orders, |p| format!("{p:.2}")),
            o.expected.map_or("—".into(), |p| format!("{p} ± 0.2")),
        );
    }
}

/// verify.md.
pub fn markdown(r: &Report) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# sulcus verify{}\n",
        if r.plan.quick { " --quick" } else { "" }
    );
    let _ = writeln!(
        s,
        "{} threads on the CPU; GPU: {}. Modes: {}. Total {:.0} s. Every check {}.\n",
        r.cpu_threads,
        r.adapter.as_deref().unwrap_or("none"),
        r.modes
            .iter()
            .map(|m| m.label())
            .collect::<Vec<_>>()
            .join(", "),
        r.wall_seconds,
        if r.passed() { "passed" } else { "did NOT pass" }
    );
    if r.software_adapter {
        let _ = writeln!(
            s,
            "The GPU is a software adapter on the same cores as the CPU modes: its rows stop at \
             n = {} and take only the tightest Newton tolerance, and it sits out the stiffness \
             study.\n",
            r.plan.software_gpu_max_n
        );
    }

    let _ = writeln!(s, "## Checks\n");
    header(&mut s, &["", "check", "expected", "observed"]);
    for c in &r.checks {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} |",
            if c.pass { "pass" } else { "**FAIL**" },
            cell(&c.name),
            cell(&c.expected),
            cell(&c.observed)
        );
    }

    work_precision_section(&mut s, r);
    orders_and_transport_section(&mut s, r);
    stiffness_section(&mut s, r);
    extreme_section(&mut s, r);
    s
}

/// The work–precision study, its times to the target and the plot.
fn work_precision_section(s: &mut String, r: &Report) {
    let _ = writeln!(
        s,
        "\n## Work–precision: symmetric growth of the hemispherical shell\n\n\
         Shell 10 ≤ R ≤ 20 mm, cortex R ≥ 18 grown in-plane at f = 1.1 (paper law), λ = 8.2e4, \
         μ = 1.67e3 Pa (ν = 0.49), F-bar element; n cells per cube-face edge, n/4 cortical and \
         n/2 subcortical layers. Errors are relative, against the 1D reference (RK4, 4000 steps \
         per region). Wall time covers meshing, set-up and the Newton solve.\n"
    );
    header(
        s,
        &[
            "form",
            "mode",
            "n",
            "free dofs",
            "Newton rtol",
            "Newton",
            "Krylov",
            "pole error",
            "energy error",
            "L2 error of u",
            "wall s",
        ],
    );
    for row in &r.work_precision {
        match &row.measured {
            Some(m) => {
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {:.0e} | {} | {} | {} | {} | {} | {:.2} |",
                    form_name(row.form),
                    row.mode.label(),
                    row.n,
                    m.n_free_dofs,
                    row.newton_rtol,
                    m.newton_iterations,
                    m.krylov_iterations,
                    sci(m.pole_error),
                    sci(m.energy_error),
                    sci(m.l2_error),
                    m.wall_seconds
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | | {:.0e} | | | {} | | | |",
                    form_name(row.form),
                    row.mode.label(),
                    row.n,
                    row.newton_rtol,
                    cell(&row.status)
                );
            }
        }
    }
    let _ = writeln!(
        s,
        "\nTime to a pole error of {TARGET_POLE_ERROR:.0e} at the tightest Newton tolerance \
         (log–log interpolation between the meshes that bracket it; looser tolerances can land \
         nearer the reference by chance, so they are not used here):\n"
    );
    header(s, &["form", "mode", "Newton rtol", "wall s"]);
    for t in &r.time_to_target {
        let _ = writeln!(
            s,
            "| {} | {} | {:.0e} | {:.2} |",
            form_name(t.form),
            t.mode.label(),
            t.newton_rtol,
            t.wall_seconds
        );
    }
    for form in [StressForm::Consistent, StressForm::Paper] {
        let mut times: Vec<_> = r.time_to_target.iter().filter(|t| t.form == form).collect();
        times.sort_by(|a, b| a.wall_seconds.total_cmp(&b.wall_seconds));
        if let [first, rest @ ..] = times.as_slice()
            && !rest.is_empty()
        {
            let others: Vec<String> = rest
                .iter()
                .map(|t| {
                    format!(
                        "{} {:.2}× slower ({:.2} s)",
                        t.mode.label(),
                        t.wall_seconds / first.wall_seconds,
                        t.wall_seconds
                    )
                })
                .collect();
            let _ = writeln!(
                s,
                "\n{}: fastest {} ({:.2} s); {}.",
                form_name(form),
                first.mode.label(),
                first.wall_seconds,
                others.join(", ")
            );
        }
    }
    let _ = writeln!(s, "\n![work–precision](work_precision.png)\n");
}

/// The observed orders and the manufactured transport solution.
fn orders_and_transport_section(s: &mut String, r: &Report) {
    let _ = writeln!(s, "## Observed orders of convergence\n");
    orders_table(s, &r.orders.iter().collect::<Vec<_>>());

    let _ = writeln!(
        s,
        "\n## Transport: manufactured solution\n\n\
         c* = eˣ sin(πy) cos(πz/2) on the unit cube, D = 0.5, v = (1 + x, −y/2, 1/2), c = c* on \
         the boundary, the steady problem (one backward-Euler step of Δt = 1e8). Relative L2 \
         error.\n"
    );
    header(
        s,
        &[
            "advection",
            "SUPG",
            "mode",
            "n",
            "free dofs",
            "Krylov",
            "L2 error of c",
            "wall s",
        ],
    );
    for row in &r.transport {
        match &row.measured {
            Some(m) => {
                let _ = writeln!(
                    s,
                    "| {:?} | {} | {} | {} | {} | {} | {} | {:.2} |",
                    row.form,
                    row.supg,
                    row.mode.label(),
                    row.n,
                    m.n_free_dofs,
                    m.krylov_iterations,
                    sci(m.l2_error),
                    m.wall_seconds
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "| {:?} | {} | {} | {} | | | {} | |",
                    row.form,
                    row.supg,
                    row.mode.label(),
                    row.n,
                    cell(&row.status)
                );
            }
        }
    }
}

/// The Poisson's ratio study.
fn stiffness_section(s: &mut String, r: &Report) {
    let _ = writeln!(
        s,
        "\n## Stiffness: Poisson's ratio on the symmetric benchmark (n = {}, consistent form, \
         μ = 1.67e3, λ = 2μν/(1 − 2ν), Newton rtol 1e-8)\n",
        r.plan.stiff_n
    );
    header(
        s,
        &[
            "ν",
            "λ",
            "element",
            "mode",
            "Newton",
            "Krylov",
            "pole error",
            "energy error",
            "L2 error of u",
            "wall s",
            "outcome",
        ],
    );
    for row in &r.stiff {
        let lambda = super::symmetric::lambda_for(row.poisson_ratio);
        match &row.measured {
            Some(m) => {
                let _ = writeln!(
                    s,
                    "| {} | {:.3e} | {:?} | {} | {} | {} | {} | {} | {} | {:.2} | {} |",
                    row.poisson_ratio,
                    lambda,
                    row.element,
                    row.mode.label(),
                    m.newton_iterations,
                    m.krylov_iterations,
                    sci(m.pole_error),
                    sci(m.energy_error),
                    sci(m.l2_error),
                    m.wall_seconds,
                    cell(&row.status)
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "| {} | {:.3e} | {:?} | {} | | | | | | | {} |",
                    row.poisson_ratio,
                    lambda,
                    row.element,
                    row.mode.label(),
                    cell(&row.status)
                );
            }
        }
    }
}

/// The extreme cases.
fn extreme_section(s: &mut String, r: &Report) {
    let _ = writeln!(
        s,
        "\n## Extreme cases\n\nWhole runs are the quick-start scene (cells, growth, drag) at \
         mesh.n = {}, t_end = {} s unless the row says otherwise, on the CPU.\n",
        r.plan.extreme_n, r.plan.extreme_t_end
    );
    header(s, &["group", "case", "outcome", "detail", "finite"]);
    for c in &r.extreme {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} |",
            c.group,
            c.case,
            cell(&c.outcome),
            cell(&c.detail),
            if c.finite { "yes" } else { "**no**" }
        );
    }
}

const COLOURS: [RGBColor; 3] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
];

fn colour(mode: Mode) -> RGBColor {
    match mode {
        Mode::CpuDirect => COLOURS[0],
        Mode::CpuKrylov => COLOURS[1],
        Mode::Gpu => COLOURS[2],
    }
}

/// work_precision.png: a panel per stress form.
pub fn work_precision_png(r: &Report, path: &Path) -> Result<(), String> {
    register_font();
    let tmp = path.with_extension("partial.png");
    let e = |err: DrawingAreaErrorKind<_>| err.to_string();
    let points = |form: StressForm, mode: Mode, rtol: f64| -> Vec<(f64, f64)> {
        (r.work_precision.iter())
            .filter(|w| w.form == form && w.mode == mode && w.newton_rtol == rtol)
            .filter_map(|w| w.measured.as_ref())
            .map(|m| (m.wall_seconds, m.pole_error))
            .filter(|&(t, err)| t > 0.0 && err > 0.0)
            .collect()
    };
    let all: Vec<(f64, f64)> = (r.work_precision.iter())
        .filter_map(|w| w.measured.as_ref())
        .map(|m| (m.wall_seconds, m.pole_error))
        .filter(|&(t, err)| t > 0.0 && err > 0.0)
        .collect();
    let bounds = |v: &mut dyn Iterator<Item = f64>| {
        let (lo, hi) = v.fold((f64::INFINITY, 0.0f64), |(lo, hi), x| {
            (lo.min(x), hi.max(x))
        });
        if lo.is_finite() {
            (lo / 2.0, hi * 2.0)
        } else {
            (1e-3, 1.0)
        }
    };
    let (t_lo, t_hi) = bounds(&mut all.iter().map(|p| p.0));
    let (e_lo, e_hi) = bounds(&mut all.iter().map(|p| p.1));
    {
        let root = BitMapBackend::new(&tmp, (1400, 650)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let panels = root.split_evenly((1, 2));
        for (panel, form) in panels
            .iter()
            .zip([StressForm::Consistent, StressForm::Paper])
        {
            let mut chart = ChartBuilder::on(panel)
                .caption(
                    format!("{} form: pole error against wall time", form_name(form)),
                    ("sans-serif", 22),
                )
                .margin(15)
                .x_label_area_size(45)
                .y_label_area_size(80)
                .build_cartesian_2d((t_lo..t_hi).log_scale(), (e_lo..e_hi).log_scale())
                .map_err(e)?;
            chart
                .configure_mesh()
                .x_desc("wall seconds")
                .y_desc("relative pole error")
                .x_label_formatter(&|v| format!("{v:.2}"))
                .y_label_formatter(&|v| format!("{v:.0e}"))
                .draw()
                .map_err(e)?;
            for &mode in &r.modes {
                for (k, &rtol) in r.plan.newton_tolerances.iter().enumerate() {
                    let curve = points(form, mode, rtol);
                    if curve.is_empty() {
                        continue;
                    }
                    let c = colour(mode);
                    let width = 1 + k as u32;
                    chart
                        .draw_series(LineSeries::new(curve.clone(), c.stroke_width(width)))
                        .map_err(e)?
                        .label(format!("{}, Newton rtol {rtol:.0e}", mode.label()))
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(width))
                        });
                    chart
                        .draw_series(
                            curve
                                .iter()
                                .map(|&p| Circle::new(p, 3 + k as i32, c.filled())),
                        )
                        .map_err(e)?;
                }
            }
            chart
                .draw_series(LineSeries::new(
                    [(t_lo, TARGET_POLE_ERROR), (t_hi, TARGET_POLE_ERROR)],
                    BLACK.mix(0.4).stroke_width(1),
                ))
                .map_err(e)?
                .label(format!("pole error {TARGET_POLE_ERROR:.0e}"))
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.4)));
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(e)?;
        }
        root.present().map_err(e)?;
    }
    std::fs::rename(&tmp, path).map_err(|err| format!("{}: {err}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::super::{Check, MechanicsRow, Plan, TransportRow, extreme::Extreme, symmetric};
    use super::*;
    use crate::fem::ElementKind;
    use crate::physics::transport::AdvectionForm;

    /// Every row of every table has its header's column count, solved or failed.
    #[test]
    fn every_table_row_has_its_headers_columns() {
        let measured = symmetric::Measured {
            n_free_dofs: 10,
            u_pole: 0.4,
            energy: 1.0,
            pole_error: 1e-3,
            energy_error: 1e-3,
            l2_error: 1e-2,
            newton_iterations: 4,
            krylov_iterations: 40,
            wall_seconds: 1.0,
        };
        let row = |measured: Option<symmetric::Measured>| MechanicsRow {
            form: StressForm::Paper,
            element: ElementKind::Fbar,
            poisson_ratio: 0.49,
            mode: Mode::CpuKrylov,
            n: 8,
            newton_rtol: 1e-8,
            status: "failed: a | in the reason".into(),
            measured,
        };
        let transport = |measured| TransportRow {
            form: AdvectionForm::Paper,
            supg: true,
            mode: Mode::Gpu,
            n: 8,
            status: "converged".into(),
            measured,
        };
        let t = super::super::manufactured::Measured {
            n_free_dofs: 10,
            l2_error: 1e-3,
            krylov_iterations: 3,
            wall_seconds: 0.1,
        };
        let report = Report {
            plan: Plan::new(true),
            modes: vec![Mode::CpuDirect, Mode::CpuKrylov, Mode::Gpu],
            adapter: Some("test".into()),
            software_adapter: true,
            cpu_threads: 2,
            work_precision: vec![row(Some(measured.clone())), row(None)],
            transport: vec![transport(Some(t)), transport(None)],
            orders: vec![Orders::new(
                "pole displacement",
                "case".into(),
                Mode::CpuDirect,
                &[(4, 1e-2), (8, 2.5e-3)],
                Some(2.0),
            )],
            time_to_target: vec![],
            stiff: vec![row(Some(measured)), row(None)],
            extreme: vec![Extreme {
                group: "g".into(),
                case: "c".into(),
                outcome: "stopped: |r| too large".into(),
                detail: "max |c| = 1".into(),
                finite: true,
            }],
            checks: vec![Check {
                name: "n".into(),
                expected: "e".into(),
                observed: "o".into(),
                pass: true,
            }],
            wall_seconds: 1.0,
        };
        let md = markdown(&report);
        let cells = |line: &str| line.replace("\\|", "").matches('|').count();
        let mut tables = 0;
        let mut columns = None;
        for line in md.lines() {
            if line.starts_with('|') {
                let n = cells(line);
                let expected = *columns.get_or_insert(n);
                assert_eq!(n, expected, "row with the wrong column count: {line}");
            } else {
                tables += usize::from(columns.is_some());
                columns = None;
            }
        }
        assert_eq!(tables + usize::from(columns.is_some()), 7, "{md}");
    }
}
