//! `sulcus bench`: throughput of the mechanics kernels and the cost of a matrix-free Newton
//! solve, per backend, at several mesh sizes — residual and tangent products in DoF/s (free
//! dofs per second of one application), and Krylov iterations per Newton step; for the GPU
//! also one step of the cell transport and its product. Written as a table on stdout and as
//! bench.json. `--solvers`: the preconditioners of the matrix-free
//! solve against each other on the CPU, at ν = 0.3 and 0.49 (solvers.json).

use crate::backend::Backend;
use crate::backend::cpu::CpuBackend;
use crate::backend::gpu::transport::GpuTransport;
use crate::backend::gpu::{Gpu, GpuBackend, GpuUnavailable, Kernel};
use crate::backend::transport::Transport;
use crate::backend::transport::TransportFailure;
use crate::case::{Case, InputError};
use crate::physics::growth::growth_stretch;
use crate::solve::linear::LinearSolver;
use crate::solve::newton::{self, NewtonSettings};
use crate::solve::relaxation::CortexRelaxation;
use serde::Serialize;
use std::time::Instant;

/// The scene every row measures: the hemi-ellipsoid with a 10 % cortex grown to f = 1.1 (Q1,
/// `consistent`, the paper's material), at `mesh.n` = n.
const SCENE: &str = r#"
name = "bench"
[geometry]
kind = "hemi_ellipsoid"
cortex_fraction = 0.1
[mechanics]
element = "q1"
[growth]
law = "paper"
prescribed_f = 1.1
[time]
t_end = 1.0
dt = 1.0
"#;

#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    pub backend: String,
    pub adapter: String,
    pub mesh_n: u32,
    pub n_elements: usize,
    pub n_free_dofs: usize,
    /// Free dofs per second of one residual evaluation, host vectors in and out.
    pub residual_dofs_per_s: f64,
    /// The same for the tangent product K(u) v.
    pub jv_dofs_per_s: f64,
    /// J·v on the device alone (no transfers); GPU only.
    pub jv_kernel_dofs_per_s: Option<f64>,
    /// The same by kept element matrices (24 × 24 per element, the multigrid Galerkin levels'
    /// kernel) over this mesh instead of the constitutive law at every quadrature point; GPU
    /// only, None where the matrices exceed one storage binding.
    pub jv_element_matrix_kernel_dofs_per_s: Option<f64>,
    /// The preconditioner's J·v in f32 on the device alone, its copies in and out included
    /// (`backend::gpu::rounded`); GPU only.
    pub jv_f32_kernel_dofs_per_s: Option<f64>,
    pub newton_iterations: usize,
    pub krylov_iterations: usize,
    pub krylov_per_newton: f64,
    pub newton_seconds: f64,
    /// Seconds of one Galerkin pass Pᵀ K P onto the once-coarsened mesh (multigrid's set-up of
    /// its first coarse level), at the grown state at rest: for the CPU from its element
    /// tangents, kept for its products anyway; for the GPU on the device (read-back included).
    /// None where the mesh has no coarser level.
    pub galerkin_seconds: Option<f64>,
    /// The GPU backend's host pass instead: each fine tangent formed by the Rust twins.
    pub galerkin_host_seconds: Option<f64>,
    /// Seconds per masked CG iteration of one cortex relaxation (`solve::relaxation`, its
    /// Newton steps' residuals and energies included) of a trial from the smooth state the
    /// products are timed at, the masked CG on the device (`DeviceSolve::mask`); GPU only.
    pub relaxation_device_seconds_per_cg: Option<f64>,
    /// The same with the masked CG on the host over the device's products.
    pub relaxation_host_seconds_per_cg: Option<f64>,
    /// Seconds of one step of the folding scenes' cell transport on this mesh
    /// (`TRANSPORT_SCENE`): Δt = 2 s from the initial concentration on the reference
    /// configuration, GMRES with Jacobi on the device, the step's element matrices kept (the
    /// run's form where they fit one binding), read-backs included; the second such step, the
    /// first having made GMRES's kernels. GPU only.
    pub transport_step_seconds: Option<f64>,
    /// The same with every product matrix-free.
    pub transport_step_matrix_free_seconds: Option<f64>,
    /// GMRES iterations of one such step.
    pub transport_gmres_iterations: Option<usize>,
    /// Nodes per second of one transport product A x on the device alone, by the kept element
    /// matrices; GPU only.
    pub transport_kept_product_kernel_nodes_per_s: Option<f64>,
    /// The same matrix-free.
    pub transport_product_kernel_nodes_per_s: Option<f64>,
}

/// The transport columns' scene: the bench's shell with the transport of the folding scenes
/// (ellipsoid-radial-07's: D = 0.1 mm²/s, radial migration at v_c = 0.1 mm/s, SUPG, R = 0).
const TRANSPORT_SCENE: &str = r#"
name = "bench-transport"
[geometry]
kind = "hemi_ellipsoid"
cortex_fraction = 0.1
[transport]
enabled = true
D = 0.1
velocity = "radial"
v_c = 0.1
R = 0.0
"#;

/// The step the transport columns time: the folding scenes' longest.
const TRANSPORT_DT: f64 = 2.0;

/// Seconds per call of `f`, repeated until about `budget` seconds have passed (at least 3 calls).
fn seconds_per_call(budget: f64, mut f: impl FnMut()) -> f64 {
    f();
    let start = Instant::now();
    let mut calls = 0;
    while calls < 3 || start.elapsed().as_secs_f64() < budget {
        f();
        calls += 1;
    }
    start.elapsed().as_secs_f64() / calls as f64
}

fn measure(backend: &mut dyn Backend, case: &Case) -> BenchRow {
    let problem = backend.problem();
    let n = problem.dofs.n_free();
    let g = problem.uniform_cortex_stretch(growth_stretch(
        case.growth.law,
        case.growth.prescribed_f.unwrap_or(1.0),
    ));
    let (n_elements, mesh_n) = (problem.mesh.n_elements(), case.mesh.n);
    backend.set_growth_stretch(&g);
    let (u, v) = smooth_state(n);
    let mut y = vec![0.0; n];
    let residual = seconds_per_call(1.0, || backend.residual(&u, &mut y).unwrap());
    let jv = seconds_per_call(1.0, || backend.apply_tangent(&u, &v, &mut y).unwrap());

    let mut linear = LinearSolver::matrix_free(backend.problem());
    let settings = NewtonSettings {
        rtol: case.solver.newton_rtol,
        atol: case.solver.newton_atol,
        max_iterations: case.solver.max_newton as usize,
        restart_every: 0,
        relax_cortex: case.solver.relax_cortex,
    };
    let mut u0 = vec![0.0; n];
    let start = Instant::now();
    let stats = newton::solve(backend, &mut linear, &mut u0, &settings);
    let newton_seconds = start.elapsed().as_secs_f64();
    let (newton_iterations, krylov_iterations) = match stats {
        Ok(s) => (s.iterations, s.krylov_iterations),
        Err(_) => (0, 0),
    };
    BenchRow {
        backend: backend.name().into(),
        adapter: backend.adapter(),
        mesh_n,
        n_elements,
        n_free_dofs: n,
        residual_dofs_per_s: n as f64 / residual,
        jv_dofs_per_s: n as f64 / jv,
        jv_kernel_dofs_per_s: None,
        jv_element_matrix_kernel_dofs_per_s: None,
        jv_f32_kernel_dofs_per_s: None,
        newton_iterations,
        krylov_iterations,
        krylov_per_newton: krylov_iterations as f64 / newton_iterations.max(1) as f64,
        newton_seconds,
        galerkin_seconds: galerkin_seconds(backend, case, &vec![0.0; n]),
        galerkin_host_seconds: None,
        relaxation_device_seconds_per_cg: None,
        relaxation_host_seconds_per_cg: None,
        transport_step_seconds: None,
        transport_step_matrix_free_seconds: None,
        transport_gmres_iterations: None,
        transport_kept_product_kernel_nodes_per_s: None,
        transport_product_kernel_nodes_per_s: None,
    }
}

/// The transport columns of a GPU row: a step and a product, matrices kept and matrix-free.
fn measure_transport(gpu: &Gpu, n: usize, row: &mut BenchRow) -> Result<(), InputError> {
    let set = [format!("mesh.n={n}")];
    let case = Case::from_toml(TRANSPORT_SCENE, "the transport bench scene", "bench", &set)?;
    let problem = crate::run::build_problem(&case)?;
    let build =
        || crate::run::build_transport(&case, problem.mesh.clone(), problem.geometry.clone());
    let c_old = crate::run::initial_concentration(&case, &problem.mesh);
    let unavailable = |e: GpuUnavailable| InputError(format!("bench at mesh.n = {n}: {e}"));
    let failed = |e: TransportFailure| InputError(format!("bench at mesh.n = {n}: {e}"));
    let nodes = problem.mesh.n_nodes() as f64;
    for keep in [true, false] {
        let mut transport = match keep {
            true => GpuTransport::new(gpu.clone(), build()),
            false => GpuTransport::matrix_free(gpu.clone(), build()),
        }
        .map_err(unavailable)?;
        // The first step also makes GMRES's kernels; a run's later steps reuse them.
        transport.step(None, &c_old, TRANSPORT_DT).map_err(failed)?;
        let start = Instant::now();
        transport.step(None, &c_old, TRANSPORT_DT).map_err(failed)?;
        let step = start.elapsed().as_secs_f64();
        let product = nodes / transport.time_product(20);
        if transport.keeps_matrices() {
            row.transport_step_seconds = Some(step);
            row.transport_kept_product_kernel_nodes_per_s = Some(product);
            row.transport_gmres_iterations = Some(transport.krylov_iterations() / 2);
        } else if !keep {
            row.transport_step_matrix_free_seconds = Some(step);
            row.transport_product_kernel_nodes_per_s = Some(product);
        }
    }
    Ok(())
}

/// A smooth strained state u, small enough to keep every element admissible, and a smooth
/// direction v, over n free dofs.
fn smooth_state(n: usize) -> (Vec<f64>, Vec<f64>) {
    let u = (0..n).map(|i| 1e-3 * (i as f64 * 0.37).sin()).collect();
    let v = (0..n).map(|i| (i as f64 * 0.11).cos()).collect();
    (u, v)
}

/// Seconds per masked CG iteration of the cortex relaxation of the trial u + 10⁻² v from
/// `smooth_state`; none where the mesh has no cortex or the relaxation finds no start.
fn relaxation_seconds_per_cg(backend: &mut dyn Backend) -> Option<f64> {
    let relaxation = CortexRelaxation::new(backend.problem())?;
    let (u, v) = smooth_state(backend.problem().dofs.n_free());
    let delta: Vec<f64> = v.iter().map(|v| 1e-2 * v).collect();
    let start = Instant::now();
    let relaxed = relaxation.relaxed(backend, &u, &delta, 1.0)?;
    let iterations = relaxed.krylov_iterations.max(1);
    Some(start.elapsed().as_secs_f64() / iterations as f64)
}

/// Seconds per Galerkin pass onto the once-coarsened mesh at u.
fn galerkin_seconds(backend: &mut dyn Backend, case: &Case, u: &[f64]) -> Option<f64> {
    let hierarchy = crate::run::build_hierarchy(case);
    let coarse = hierarchy.levels.get(1)?;
    let transfer = hierarchy.levels[0].from_coarser.as_ref()?;
    backend.galerkin_operator(u, &coarse.mesh, transfer)?.ok()?;
    Some(seconds_per_call(1.0, || {
        backend
            .galerkin_operator(u, &coarse.mesh, transfer)
            .expect("formed once")
            .expect("at an admissible state");
    }))
}

/// Which backends to measure.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BenchBackends {
    All,
    Cpu,
    Gpu,
}

/// One row per (mesh size, backend); `progress` gets a line per row as it finishes.
pub fn run(
    sizes: &[usize],
    which: BenchBackends,
    mut progress: impl FnMut(&BenchRow),
) -> Result<Vec<BenchRow>, InputError> {
    let gpu = match which {
        BenchBackends::Cpu => None,
        BenchBackends::Gpu => {
            Some(Gpu::open().map_err(|e| InputError(format!("--backend gpu: {e}")))?)
        }
        BenchBackends::All => Gpu::open().ok(),
    };
    let mut rows = Vec::new();
    for &n in sizes {
        let case = Case::from_toml(SCENE, "the bench scene", "bench", &[format!("mesh.n={n}")])?;
        if which != BenchBackends::Gpu {
            let mut cpu = CpuBackend::new(crate::run::build_problem(&case)?);
            let row = measure(&mut cpu, &case);
            progress(&row);
            rows.push(row);
        }
        if let Some(gpu) = &gpu {
            let problem = crate::run::build_problem(&case)?;
            let mut backend = GpuBackend::new_on(gpu.clone(), problem)
                .map_err(|e| InputError(format!("bench at mesh.n = {n}: {e}")))?;
            backend.set_galerkin_on_device(true);
            let mut row = measure(&mut backend, &case);
            // At the state the Newton solve ended on, kernels only.
            let t = backend.time_kernel(Kernel::TangentProduct, 20);
            row.jv_kernel_dofs_per_s = Some(row.n_free_dofs as f64 / t);
            row.jv_element_matrix_kernel_dofs_per_s = backend
                .time_element_matrix_product(20)
                .map(|t| row.n_free_dofs as f64 / t);
            let t = backend
                .time_rounded_product(20)
                .map_err(|e| InputError(format!("bench at mesh.n = {n}: {e}")))?;
            row.jv_f32_kernel_dofs_per_s = Some(row.n_free_dofs as f64 / t);
            backend.set_galerkin_on_device(false);
            let rest = vec![0.0; row.n_free_dofs];
            row.galerkin_host_seconds = galerkin_seconds(&mut backend, &case, &rest);
            backend.set_masked_solves_on_device(true);
            row.relaxation_device_seconds_per_cg = relaxation_seconds_per_cg(&mut backend);
            backend.set_masked_solves_on_device(false);
            row.relaxation_host_seconds_per_cg = relaxation_seconds_per_cg(&mut backend);
            measure_transport(gpu, n, &mut row)?;
            progress(&row);
            rows.push(row);
        }
    }
    Ok(rows)
}

/// The rows as a Markdown table.
pub fn table(rows: &[BenchRow]) -> String {
    let mut s = String::from(
        "| backend | n | free dofs | residual MDoF/s | J·v MDoF/s | J·v kernel MDoF/s | J·v element-matrix kernel MDoF/s | J·v f32 kernel MDoF/s | Newton | Krylov | Krylov/Newton | solve s | Galerkin pass s | host Galerkin pass s | relaxation ms/CG, device | relaxation ms/CG, host | transport step s, kept / matrix-free | transport GMRES | transport product kernel MNode/s, kept / matrix-free |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let seconds = |t: Option<f64>| t.map_or("–".into(), |t| format!("{t:.3}"));
    let mega = |v: Option<f64>| v.map_or("–".into(), |v| format!("{:.2}", v / 1e6));
    let milliseconds = |t: Option<f64>| t.map_or("–".into(), |t| format!("{:.2}", 1e3 * t));
    for r in rows {
        s += &format!(
            "| {} | {} | {} | {:.2} | {:.2} | {} | {} | {} | {} | {} | {:.1} | {:.2} | {} | {} | {} | {} | {} / {} | {} | {} / {} |\n",
            r.backend,
            r.mesh_n,
            r.n_free_dofs,
            r.residual_dofs_per_s / 1e6,
            r.jv_dofs_per_s / 1e6,
            mega(r.jv_kernel_dofs_per_s),
            mega(r.jv_element_matrix_kernel_dofs_per_s),
            mega(r.jv_f32_kernel_dofs_per_s),
            r.newton_iterations,
            r.krylov_iterations,
            r.krylov_per_newton,
            r.newton_seconds,
            seconds(r.galerkin_seconds),
            seconds(r.galerkin_host_seconds),
            milliseconds(r.relaxation_device_seconds_per_cg),
            milliseconds(r.relaxation_host_seconds_per_cg),
            seconds(r.transport_step_seconds),
            seconds(r.transport_step_matrix_free_seconds),
            r.transport_gmres_iterations
                .map_or("–".into(), |i| i.to_string()),
            mega(r.transport_kept_product_kernel_nodes_per_s),
            mega(r.transport_product_kernel_nodes_per_s),
        );
    }
    s
}

/// One matrix-free Newton solve of the bench scene with one preconditioner.
#[derive(Clone, Debug, Serialize)]
pub struct SolverRow {
    /// "hemisphere" or "hemi_ellipsoid".
    pub geometry: String,
    pub preconditioner: String,
    pub nu: f64,
    pub mesh_n: u32,
    pub n_free_dofs: usize,
    /// Multigrid levels, the finest included (1 for the one-level preconditioners).
    pub levels: usize,
    pub newton_iterations: usize,
    pub krylov_iterations: usize,
    pub krylov_per_newton: f64,
    /// Newton solve wall time of the growth step, multigrid set-up included; none where it or
    /// the preload failed.
    pub seconds: Option<f64>,
    /// Krylov iterations of one solve to a relative residual of `FIXED_RTOL`, with the tangent
    /// at the step's equilibrium and the step's first right-hand side: the preconditioner's
    /// quality apart from the Newton path and its forcing terms. None where the step failed or
    /// the solve did not converge.
    pub krylov_to_fixed_rtol: Option<usize>,
}

/// The preconditioners compared.
pub const PRECONDITIONERS: [&str; 4] = ["jacobi", "block_jacobi", "chebyshev", "multigrid"];

/// The tolerance of `SolverRow::krylov_to_fixed_rtol`.
pub const FIXED_RTOL: f64 = 1e-8;

/// The growth the solver rows start from (at equilibrium, solved directly) …
const PRELOAD_F: f64 = 1.1;
/// … and the growth of the one step they time, as a run's time step would grow it.
const STEP_F: f64 = 1.12;

/// Each of `preconditioners` at ν = 0.3 and 0.49 (μ of the paper's material), per shell and
/// mesh size, on the CPU backend (CG, `consistent`), with the keys `extra` ("key=value")
/// applied to the bench scene after the bench's own; `progress` gets each row as it finishes.
///
/// Each row is one growth step of a run: from the equilibrium at f = `PRELOAD_F` (found once per
/// shell, size and ν by the direct solver, whatever the row's preconditioner) to f = `STEP_F`.
/// A solve from rest would measure something else: there the compressed cortex makes the
/// tangent strongly indefinite, CG stops at negative curvature within a few iterations and the
/// line search decides the count.
pub fn solvers(
    sizes: &[usize],
    preconditioners: &[String],
    extra: &[String],
    mut progress: impl FnMut(&SolverRow),
) -> Result<Vec<SolverRow>, InputError> {
    let mu = 1.67e3;
    let mut rows = Vec::new();
    for geometry in ["hemisphere", "hemi_ellipsoid"] {
        for &n in sizes {
            for nu in [0.3, 0.49] {
                let lambda = 2.0 * mu * nu / (1.0 - 2.0 * nu);
                let case_with = |linear: &str, preconditioner: Option<&str>| {
                    let set = [
                        format!("geometry.kind=\"{geometry}\""),
                        format!("mesh.n={n}"),
                        format!("material.mu={mu}"),
                        format!("material.lambda={lambda}"),
                        format!("solver.linear=\"{linear}\""),
                    ];
                    let pc = preconditioner.map(|p| format!("solver.preconditioner=\"{p}\""));
                    let set: Vec<String> = set
                        .into_iter()
                        .chain(pc)
                        .chain(extra.iter().cloned())
                        .collect();
                    Case::from_toml(SCENE, "the bench scene", "bench", &set)
                };
                let settings = |case: &Case| NewtonSettings {
                    rtol: case.solver.newton_rtol,
                    atol: case.solver.newton_atol,
                    max_iterations: case.solver.max_newton as usize,
                    restart_every: 0,
                    relax_cortex: case.solver.relax_cortex,
                };
                let grown = |backend: &CpuBackend, case: &Case, f: f64| {
                    backend
                        .problem()
                        .uniform_cortex_stretch(growth_stretch(case.growth.law, f))
                };
                let preload = case_with("direct", None)?;
                let mut backend = CpuBackend::new(crate::run::build_problem(&preload)?);
                let n_free = backend.problem().dofs.n_free();
                backend.set_growth_stretch(&grown(&backend, &preload, PRELOAD_F));
                let mut direct = crate::run::select_linear(&preload, &backend)?;
                let mut start_u = vec![0.0; n_free];
                let preloaded =
                    newton::solve(&mut backend, &mut direct, &mut start_u, &settings(&preload))
                        .is_ok();
                for preconditioner in preconditioners {
                    let case = case_with("krylov", Some(preconditioner))?;
                    backend.set_growth_stretch(&grown(&backend, &case, STEP_F));
                    let start = Instant::now();
                    let mut linear = crate::run::select_linear(&case, &backend)?;
                    let levels = match &linear {
                        LinearSolver::MatrixFree(m) => m.levels(),
                        LinearSolver::Direct(_) => 1,
                    };
                    let mut u = start_u.clone();
                    let stats = newton::solve(&mut backend, &mut linear, &mut u, &settings(&case))
                        .ok()
                        .filter(|_| preloaded);
                    let seconds = start.elapsed().as_secs_f64();
                    let (newton_iterations, krylov_iterations, seconds) = match stats {
                        Some(s) => (s.iterations, s.krylov_iterations, Some(seconds)),
                        None => (0, 0, None),
                    };
                    let krylov_to_fixed_rtol = match seconds {
                        Some(_) => fixed_rtol_solve(&mut backend, &mut linear, &start_u, &u),
                        None => None,
                    };
                    let row = SolverRow {
                        geometry: geometry.into(),
                        preconditioner: preconditioner.into(),
                        nu,
                        mesh_n: n as u32,
                        n_free_dofs: n_free,
                        levels,
                        newton_iterations,
                        krylov_iterations,
                        krylov_per_newton: krylov_iterations as f64
                            / newton_iterations.max(1) as f64,
                        seconds,
                        krylov_to_fixed_rtol,
                    };
                    progress(&row);
                    rows.push(row);
                }
            }
        }
    }
    Ok(rows)
}

/// Krylov iterations to `FIXED_RTOL` for K(u) x = −r(start), or none where the solve fails.
fn fixed_rtol_solve(
    backend: &mut CpuBackend,
    linear: &mut LinearSolver,
    start: &[f64],
    u: &[f64],
) -> Option<usize> {
    let mut b = vec![0.0; u.len()];
    backend.residual(start, &mut b).ok()?;
    b.iter_mut().for_each(|v| *v = -*v);
    let mut x = vec![0.0; u.len()];
    let outcome = linear.solve(backend, u, &b, &mut x, FIXED_RTOL).ok()?;
    Some(outcome.iterations)
}

/// The solver rows as a Markdown table.
pub fn solver_table(rows: &[SolverRow]) -> String {
    let mut s = String::from(
        "| shell | preconditioner | ν | n | free dofs | levels | Newton | Krylov | Krylov/Newton | solve s | Krylov to 1e-8 |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s += &format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {:.1} | {} | {} |\n",
            r.geometry,
            r.preconditioner,
            r.nu,
            r.mesh_n,
            r.n_free_dofs,
            r.levels,
            r.newton_iterations,
            r.krylov_iterations,
            r.krylov_per_newton,
            r.seconds.map_or("failed".into(), |t| format!("{t:.2}")),
            r.krylov_to_fixed_rtol
                .map_or("failed".into(), |k| k.to_string())
        );
    }
    s
}
