//! `sulcus run`: mesh the case, pick a backend, march prescribed growth through time with Newton
//! at every step, and write the outputs of design.md section 3.

use crate::backend::cpu::CpuBackend;
use crate::backend::{Backend, MechanicsProblem};
use crate::case::{Case, GeometryKind, InputError};
use crate::fem::hex::QPS;
use crate::mesh::shell::{ShellSpec, hemi_ellipsoid_shell};
use crate::mesh::slab::{SlabSpec, slab};
use crate::mesh::{Mesh, Region};
use crate::output::energy::{self, StepRecord};
use crate::output::fields::Snapshot;
use crate::output::summary::Summary;
use crate::output::{plot, vtu, write_atomic};
use crate::physics::growth::{GrowthLaw, growth_stretch};
use crate::solve::linear::ReusedFactorization;
use crate::solve::newton::{self, NewtonSettings};
use crate::solve::stepping::StepControl;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendChoice {
    /// A GPU adapter with f64 where one exists, else the CPU backend.
    Auto,
    Cpu,
    Gpu,
}

/// Why a run could not start or finish writing.
#[derive(Debug)]
pub enum RunError {
    Input(InputError),
    Io(String),
}

impl From<InputError> for RunError {
    fn from(e: InputError) -> Self {
        RunError::Input(e)
    }
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> RunError + '_ {
    move |e| RunError::Io(format!("{}: {e}", path.display()))
}

/// The mesh a case asks for.
pub fn build_mesh(case: &Case) -> Mesh {
    let g = &case.geometry;
    let m = &case.mesh;
    match g.kind {
        GeometryKind::Hemisphere | GeometryKind::HemiEllipsoid => {
            hemi_ellipsoid_shell(&ShellSpec {
                outer_radius: g.outer_radius,
                inner_radius: g.inner_radius,
                axes: case.axes(),
                cortex_fraction: g.cortex_fraction,
                n: m.n as usize,
                cortex_layers: m.cortex_layers.expect("validated") as usize,
                subcortex_layers: m.subcortex_layers.expect("validated") as usize,
                grading: m.grading,
            })
        }
        GeometryKind::Slab => slab(&SlabSpec {
            size: g.size,
            film_fraction: g.cortex_fraction,
            nx: m.n as usize,
            ny: ((m.n as f64 * g.size[1] / g.size[0]).round() as usize).max(1),
            film_layers: m.cortex_layers.expect("validated") as usize,
            substrate_layers: m.subcortex_layers.expect("validated") as usize,
        }),
    }
}

/// The problem of a case: its mesh with the standard constraints.
pub fn build_problem(case: &Case) -> Result<MechanicsProblem, InputError> {
    let mut problem = MechanicsProblem::with_standard_constraints(
        build_mesh(case),
        case.neo_hookean(),
        case.mechanics.formulation,
    )
    .map_err(|d| {
        InputError(format!(
            "the mesh has a degenerate element {} (det J = {:.3e})",
            d.element, d.det_j
        ))
    })?;
    problem.element = case.mechanics.element;
    Ok(problem)
}

/// The backend for a choice, with a line saying what was picked.
pub fn select_backend(
    choice: BackendChoice,
    problem: MechanicsProblem,
) -> Result<(Box<dyn Backend>, String), InputError> {
    match choice {
        BackendChoice::Cpu => Ok((Box::new(CpuBackend::new(problem)), "backend: cpu".into())),
        BackendChoice::Auto => Ok((
            Box::new(CpuBackend::new(problem)),
            "backend: auto chose cpu (this build has no GPU backend yet)".into(),
        )),
        BackendChoice::Gpu => Err(InputError(
            "--backend gpu: this build of sulcus has no GPU backend yet; use --backend cpu or auto"
                .into(),
        )),
    }
}

/// f in the cortex at time t under prescribed growth.
pub fn prescribed_f(case: &Case, t: f64) -> f64 {
    let g = &case.growth;
    match (g.prescribed_f, g.prescribed_rate) {
        (Some(f), _) => 1.0 + (f - 1.0) * (t / case.time.t_end).min(1.0),
        (None, Some(rate)) => 1.0 + rate * t,
        (None, None) => 1.0,
    }
}

pub struct RunOptions {
    pub backend: BackendChoice,
    pub out: PathBuf,
    pub progress: bool,
}

/// Runs a validated case to its end (or to a numerical failure, which the summary records).
pub fn run(case: &Case, options: &RunOptions) -> Result<Summary, RunError> {
    let start = Instant::now();
    let problem = build_problem(case)?;
    let (mut backend, picked) = select_backend(options.backend, problem)?;
    let out = &options.out;
    let fields_dir = out.join("fields");
    std::fs::create_dir_all(&fields_dir).map_err(io_err(&fields_dir))?;
    // summary.json marks a finished run: an earlier one's must not sit beside this run's
    // partial output.
    let stale = out.join("summary.json");
    if stale.exists() {
        std::fs::remove_file(&stale).map_err(io_err(&stale))?;
    }
    // Snapshots of an earlier run in the same folder would mix with this one's.
    for entry in std::fs::read_dir(&fields_dir)
        .map_err(io_err(&fields_dir))?
        .flatten()
    {
        if entry.path().extension().is_some_and(|e| e == "vtu") {
            std::fs::remove_file(entry.path()).map_err(io_err(&entry.path()))?;
        }
    }
    let p = backend.problem();
    let (n_nodes, n_elements, n_dofs, n_free) = (
        p.mesh.n_nodes(),
        p.mesh.n_elements(),
        p.dofs.n_dofs(),
        p.dofs.n_free(),
    );
    let pole = p.mesh.pole;
    let cortex: Vec<bool> = p
        .mesh
        .regions
        .iter()
        .map(|r| *r == Region::Cortex)
        .collect();
    eprintln!("{picked}; {n_nodes} nodes, {n_elements} elements, {n_free} free dofs");

    let settings = NewtonSettings {
        rtol: case.solver.newton_rtol,
        atol: case.solver.newton_atol,
        max_iterations: case.solver.max_newton as usize,
    };
    let mut linear = ReusedFactorization::new(backend.problem());
    let t_end = case.time.t_end;
    let mut control = StepControl {
        dt: case.time.dt.expect("validated"),
        dt_min: case.time.dt_min.expect("validated"),
        dt_max: case.time.dt_max.expect("validated"),
        adaptive: case.time.adaptive,
    };
    let law = case.growth.law;
    let field_at = |f_cortex: f64| -> (Vec<f64>, Vec<f64>) {
        let f: Vec<f64> = cortex
            .iter()
            .flat_map(|&c| [if c { f_cortex } else { 1.0 }; QPS])
            .collect();
        let g = f.iter().map(|&f| growth_stretch(law, f)).collect();
        (f, g)
    };

    let bar = if options.progress {
        ProgressBar::new(1000)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let log = |line: String| bar.suspend(|| eprintln!("{line}"));

    let mut u = vec![0.0; n_free];
    let mut u_full = vec![0.0; n_dofs];
    let (mut f_qp, mut g_qp) = field_at(1.0);
    let mut t = 0.0;
    let mut records: Vec<StepRecord> = Vec::new();
    let mut series: Vec<(f64, String)> = Vec::new();
    let (mut newton_total, mut krylov_total, mut cuts) = (0usize, 0usize, 0usize);
    let mut status = String::from("completed");
    let mut energy = 0.0;

    let write_snapshot = |step: usize,
                          t: f64,
                          u: &[f64],
                          f: &[f64],
                          g: &[f64],
                          series: &mut Vec<(f64, String)>,
                          backend: &dyn Backend|
     -> Result<(), RunError> {
        let p = backend.problem();
        let mut full = vec![0.0; p.dofs.n_dofs()];
        p.dofs.expand(u, &mut full);
        let snap = Snapshot {
            problem: p,
            u_full: &full,
            f,
            g,
        };
        let name = format!("fields/step_{step:05}.vtu");
        let path = out.join(&name);
        write_atomic(&path, &snap.vtu(&case.output.fields)).map_err(io_err(&path))?;
        series.push((t, name));
        let pvd = out.join("fields.pvd");
        write_atomic(&pvd, vtu::collection(series).as_bytes()).map_err(io_err(&pvd))
    };
    write_snapshot(0, 0.0, &u, &f_qp, &g_qp, &mut series, backend.as_ref())?;
    backend.set_growth_stretch(&g_qp);
    let energy_at_rest = backend
        .energy(&u)
        .map_err(|e| RunError::Io(format!("energy of the initial state: {e}")))?;
    records.push(StepRecord {
        step: 0,
        t: 0.0,
        dt: 0.0,
        energy: energy_at_rest,
        newton_iterations: 0,
        krylov_iterations: 0,
        max_f: 1.0,
        wall_seconds: 0.0,
    });

    let mut step = 0;
    while t < t_end * (1.0 - 1e-12) {
        let dt = control.next_dt(t, t_end);
        let t_new = t + dt;
        let f_new = prescribed_f(case, t_new);
        let step_start = Instant::now();
        let outcome = if f_new > case.growth.f_max {
            let what = if law == GrowthLaw::Paper {
                "growth law singular"
            } else {
                "growth reached growth.f_max"
            };
            Err(format!(
                "{what} (f = {f_new:.6} > growth.f_max = {}, t = {t_new:.6e})",
                case.growth.f_max
            ))
        } else {
            let (f_trial, g_trial) = field_at(f_new);
            backend.set_growth_stretch(&g_trial);
            let mut u_trial = u.clone();
            match newton::solve(backend.as_mut(), &mut linear, &mut u_trial, &settings) {
                Ok(stats) => Ok((u_trial, f_trial, g_trial, stats)),
                Err(e) => Err(e.to_string()),
            }
        };
        match outcome {
            Ok((u_new, f_trial, g_trial, stats)) => {
                step += 1;
                u = u_new;
                (f_qp, g_qp) = (f_trial, g_trial);
                t = t_new;
                energy = backend
                    .energy(&u)
                    .map_err(|e| RunError::Io(format!("energy at an accepted state: {e}")))?;
                newton_total += stats.iterations;
                krylov_total += stats.krylov_iterations;
                records.push(StepRecord {
                    step,
                    t,
                    dt,
                    energy,
                    newton_iterations: stats.iterations,
                    krylov_iterations: stats.krylov_iterations,
                    max_f: f_new,
                    wall_seconds: step_start.elapsed().as_secs_f64(),
                });
                bar.set_position((1000.0 * t / t_end) as u64);
                bar.set_message(format!(
                    "t = {t:.4e}  Δt = {dt:.3e}  Newton {}  GMRES {}  |r| {:.2e}",
                    stats.iterations, stats.krylov_iterations, stats.residual_norm
                ));
                if !options.progress {
                    log(format!(
                        "step {step}: t = {t:.6e}, Δt = {dt:.3e}, f = {f_new:.6}, Newton {}, GMRES {}, factorisations {}, E = {energy:.9e}",
                        stats.iterations, stats.krylov_iterations, stats.factorizations
                    ));
                }
                control.accepted(stats.iterations);
                let last = t >= t_end * (1.0 - 1e-12);
                if last || step % case.output.every as usize == 0 {
                    write_snapshot(step, t, &u, &f_qp, &g_qp, &mut series, backend.as_ref())?;
                }
            }
            Err(reason) => {
                cuts += 1;
                linear.invalidate();
                backend.set_growth_stretch(&g_qp);
                match control.cut() {
                    Some(new_dt) => log(format!(
                        "step at t = {t_new:.6e} cut: {reason}; Δt → {new_dt:.3e}"
                    )),
                    None => {
                        log(format!(
                            "step at t = {t_new:.6e} failed with Δt = {dt:.3e} at Δt_min: {reason}"
                        ));
                        status = format!("failed: {reason}");
                        if series.last().map(|s| s.0) != Some(t) {
                            write_snapshot(
                                step,
                                t,
                                &u,
                                &f_qp,
                                &g_qp,
                                &mut series,
                                backend.as_ref(),
                            )?;
                        }
                        break;
                    }
                }
            }
        }
    }
    bar.finish_and_clear();

    let p = backend.problem();
    p.dofs.expand(&u, &mut u_full);
    let snap = Snapshot {
        problem: p,
        u_full: &u_full,
        f: &f_qp,
        g: &g_qp,
    };
    let summary = Summary {
        case: case.name.clone(),
        status,
        backend: backend.name().into(),
        adapter: backend.adapter(),
        precision: "f64".into(),
        n_nodes,
        n_elements,
        n_dofs,
        n_free_dofs: n_free,
        steps: step,
        t_final: t,
        wall_seconds: start.elapsed().as_secs_f64(),
        newton_iterations: newton_total,
        krylov_iterations: krylov_total,
        factorizations: linear.factorizations(),
        energy,
        u_pole: snap.nodal_displacement(pole).to_array(),
        c_pole: None,
        max_displacement: snap.max_displacement(),
        max_f: f_qp.iter().copied().fold(1.0, f64::max),
        step_cuts: cuts,
    };
    let csv_path = out.join("energy.csv");
    write_atomic(&csv_path, energy::csv(&records).as_bytes()).map_err(io_err(&csv_path))?;
    let png = out.join("energy.png");
    plot::energy_png(&png, &case.name, &records)
        .map_err(|e| RunError::Io(format!("{}: {e}", png.display())))?;
    let json = out.join("summary.json");
    let text = serde_json::to_string_pretty(&summary).expect("summary serialises");
    write_atomic(&json, format!("{text}\n").as_bytes()).map_err(io_err(&json))?;
    Ok(summary)
}
