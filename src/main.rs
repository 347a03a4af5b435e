//! The `sulcus` command line (design.md section 3).

use clap::{Parser, Subcommand};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use sulcus::bench::{self, BenchBackends};
use sulcus::case::Case;
use sulcus::mesh::quality::scaled_jacobian_range;
use sulcus::mesh::{Region, tags};
use sulcus::output::vtu::{self, DataArray};
use sulcus::output::write_atomic;
use sulcus::render::RenderField;
use sulcus::render::saved::{Overrides, SavedError, render_saved};
use sulcus::run::{self, BackendChoice, RunError, RunOptions};
use sulcus::sweep::Sweep;
use sulcus::verify;

#[derive(Parser)]
#[command(
    name = "sulcus",
    version,
    about = "Growth-driven folding of shells: the developing brain's cortex"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a case: summary.json, energy.csv, fields.pvd + fields/*.vtu, energy.png.
    Run {
        case: PathBuf,
        #[arg(long, value_enum, default_value = "auto")]
        backend: BackendChoice,
        /// Output folder (default runs/<case name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Override a case key by its dotted path, e.g. --set mesh.n=8 (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Continue the run in DIR from its checkpoint.json (written every
        /// `output.checkpoint_every` steps); the outputs go to DIR.
        #[arg(long, value_name = "DIR", conflicts_with = "out")]
        resume: Option<PathBuf>,
        /// Stop once the run has taken SECONDS of wall time: at the end of its step, or within
        /// a step at its next Newton checkpoint (`output.checkpoint_newton_every`), with a
        /// checkpoint to --resume from, every output written and status "failed: stopped at
        /// the wall-clock limit …" (exit 1). For batch jobs with a time limit.
        #[arg(long, value_name = "SECONDS", value_parser = positive_seconds)]
        max_wall: Option<f64>,
    },
    /// A parameter study: every combination of the swept keys' values runs as its own `sulcus
    /// run` (in DIR/runs/NNN, logs beside), then DIR/sweep.csv and one plot per output,
    /// DIR/sweep_<output>.png. Exit 1 if a run failed.
    Sweep {
        sweep: PathBuf,
        /// Output folder (default runs/<sweep name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Runs at once, each its own process.
        #[arg(long, default_value_t = 1)]
        jobs: usize,
        #[arg(long, value_enum, default_value = "auto")]
        backend: BackendChoice,
        /// Keep the runs in DIR/runs that completed with the same case (an interrupted or
        /// extended sweep); run the rest.
        #[arg(long)]
        resume: bool,
    },
    /// Pictures of a saved state of a run: DIR/renders/step_NNNNN_<view>.png, from the run's
    /// case.toml and the snapshot in fields/ (the last one unless --step names another).
    Render {
        dir: PathBuf,
        /// The time step whose snapshot to render (one written under `output.every`).
        #[arg(long)]
        step: Option<usize>,
        /// Colour by this field instead of the case's `output.render_field`.
        #[arg(long, value_enum)]
        field: Option<FieldChoice>,
        /// Picture size in pixels instead of the case's `output.render_size`.
        #[arg(long)]
        size: Option<u32>,
    },
    /// Mesh a case and write the mesh with its region ids and boundary tags.
    Mesh {
        case: PathBuf,
        #[arg(long, default_value = "mesh.vtu")]
        out: PathBuf,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
    /// List the compute devices sulcus can use.
    Info,
    /// Accuracy for the time taken, and where the solver breaks: the symmetric growth benchmark
    /// and the transport manufactured solution at several meshes and tolerances with every
    /// backend, the stiffness study and the extreme cases. Writes DIR/verify.json, verify.md and
    /// work_precision.png; exits 1 if an expected order or bound is missed.
    Verify {
        /// The small study (under 10 minutes on 2 cores; run in CI).
        #[arg(long)]
        quick: bool,
        #[arg(long, default_value = "runs/verify")]
        out: PathBuf,
        /// `all`: the CPU modes and, where an adapter opens, the GPU.
        #[arg(long, value_enum, default_value = "all")]
        backend: BenchChoice,
    },
    /// Throughput of the mechanics kernels (residual, J·v in DoF/s) and Krylov iterations per
    /// Newton step, per backend and mesh size: a table on stdout and DIR/bench.json.
    Bench {
        /// Mesh sizes (`mesh.n`) of the hemi-ellipsoid scene.
        #[arg(long, value_delimiter = ',', default_values_t = [8, 16, 24])]
        sizes: Vec<usize>,
        #[arg(long, value_enum, default_value = "all")]
        backend: BenchChoice,
        #[arg(long, default_value = "runs/bench")]
        out: PathBuf,
        /// Compare the matrix-free preconditioners instead (Jacobi, block Jacobi, Chebyshev,
        /// multigrid; ν = 0.3 and 0.49; CPU): a table and DIR/solvers.json.
        #[arg(long)]
        solvers: bool,
        /// With --solvers: only these preconditioners.
        #[arg(long, value_delimiter = ',', value_parser = bench::PRECONDITIONERS)]
        preconditioners: Vec<String>,
        /// With --solvers: override a key of the bench scene, e.g. --set
        /// solver.smoother_range=300 (repeatable; applied after the bench's own keys).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum FieldChoice {
    C,
    NormalDisplacement,
    MeanCurvature,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum BenchChoice {
    /// The CPU and, where one opens, the GPU.
    All,
    Cpu,
    Gpu,
}

fn main() -> ExitCode {
    quiet_device_select();
    let cli = Cli::parse();
    match cli.command {
        Command::Run {
            case,
            backend,
            out,
            set,
            resume,
            max_wall,
        } => run_case(case, backend, out, set, resume, max_wall),
        Command::Sweep {
            sweep,
            out,
            jobs,
            backend,
            resume,
        } => run_sweep(sweep, out, jobs, backend, resume),
        Command::Render {
            dir,
            step,
            field,
            size,
        } => render(dir, step, field, size),
        Command::Mesh { case, out, set } => mesh(case, out, set),
        Command::Bench {
            sizes,
            backend,
            out,
            solvers: true,
            preconditioners,
            set,
        } => bench_solvers(sizes, backend, out, preconditioners, set),
        Command::Bench {
            sizes,
            backend,
            out,
            solvers: false,
            preconditioners,
            set,
        } => bench_kernels(sizes, backend, out, preconditioners, set),
        Command::Verify {
            quick,
            out,
            backend,
        } => verify_all(quick, out, backend),
        Command::Info => info(),
    }
}

/// `sulcus run`: the case run, its summary line and exit status.
fn run_case(
    case: PathBuf,
    backend: BackendChoice,
    out: Option<PathBuf>,
    set: Vec<String>,
    resume: Option<PathBuf>,
    max_wall: Option<f64>,
) -> ExitCode {
    let case = match Case::load(&case, &set) {
        Ok(c) => c,
        Err(e) => return input_error(e),
    };
    let out = resume
        .clone()
        .or(out)
        .unwrap_or_else(|| PathBuf::from("runs").join(&case.name));
    let options = RunOptions {
        backend,
        out: out.clone(),
        progress: std::io::stderr().is_terminal(),
        resume: resume.is_some(),
        max_wall,
    };
    match run::run(&case, &options) {
        Ok(summary) => {
            sulcus::show!(
                "{}: {} in {:.1} s, {} steps, {} Newton iterations; u_pole = [{:.6e}, {:.6e}, {:.6e}]; outputs in {}",
                summary.case,
                summary.status,
                summary.wall_seconds,
                summary.steps,
                summary.newton_iterations,
                summary.u_pole[0],
                summary.u_pole[1],
                summary.u_pole[2],
                out.display()
            );
            if summary.status == "completed" {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            }
        }
        Err(RunError::Input(e)) => input_error(e),
        Err(RunError::Io(m)) => {
            sulcus::say!("error: {m}");
            ExitCode::from(1)
        }
    }
}

/// `sulcus sweep`.
fn run_sweep(
    sweep: PathBuf,
    out: Option<PathBuf>,
    jobs: usize,
    backend: BackendChoice,
    resume: bool,
) -> ExitCode {
    let sweep = match Sweep::load(&sweep) {
        Ok(s) => s,
        Err(e) => return input_error(e),
    };
    if jobs == 0 {
        sulcus::say!("error: --jobs 0: at least one run must go at a time");
        return ExitCode::from(2);
    }
    // Each run would open the device and fail alone: the sweep is refused before any starts.
    if matches!(backend, BackendChoice::Gpu)
        && let Err(e) = sulcus::backend::gpu::Gpu::open()
    {
        sulcus::say!("error: --backend gpu: {e}");
        return ExitCode::from(2);
    }
    let out = out.unwrap_or_else(|| PathBuf::from("runs").join(&sweep.name));
    if let Err(e) = std::fs::create_dir_all(&out) {
        sulcus::say!("error: --out {}: {e}", out.display());
        return ExitCode::from(2);
    }
    sulcus::say!(
        "{}: {} runs of {}, {jobs} at a time",
        sweep.name,
        sweep.points.len(),
        sweep.base.display()
    );
    match sulcus::sweep::run(&sweep, &out, jobs, backend, resume) {
        Ok(outcomes) => {
            let failed = outcomes.iter().filter(|o| o.status != "completed").count();
            sulcus::show!(
                "{}: {} of {} runs completed; {} and the plots in {}",
                sweep.name,
                outcomes.len() - failed,
                outcomes.len(),
                out.join("sweep.csv").display(),
                out.display()
            );
            if failed == 0 {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            }
        }
        Err(m) => {
            sulcus::say!("error: {m}");
            ExitCode::from(1)
        }
    }
}

/// `sulcus render`.
fn render(
    dir: PathBuf,
    step: Option<usize>,
    field: Option<FieldChoice>,
    size: Option<u32>,
) -> ExitCode {
    let field = field.map(|f| match f {
        FieldChoice::C => RenderField::C,
        FieldChoice::NormalDisplacement => RenderField::NormalDisplacement,
        FieldChoice::MeanCurvature => RenderField::MeanCurvature,
    });
    match render_saved(&dir, step, Overrides { field, size }) {
        Ok(paths) => {
            for p in paths {
                sulcus::show!("wrote {}", p.display());
            }
            ExitCode::SUCCESS
        }
        Err(SavedError::Input(e)) => input_error(e),
        Err(SavedError::Io(m)) => {
            sulcus::say!("error: {m}");
            ExitCode::from(1)
        }
    }
}

/// `sulcus mesh`: the mesh file and its statistics.
fn mesh(case: PathBuf, out: PathBuf, set: Vec<String>) -> ExitCode {
    let case = match Case::load(&case, &set) {
        Ok(c) => c,
        Err(e) => return input_error(e),
    };
    let mesh = run::build_mesh(&case);
    let (q_min, q_max) = scaled_jacobian_range(&mesh);
    let region: Vec<u8> = mesh.regions.iter().map(|r| *r as u8).collect();
    let node_tags = mesh.node_tags.clone();
    let bytes = vtu::unstructured_grid(
        &mesh.nodes,
        &mesh.elements,
        &[DataArray::U8 {
            name: "tags",
            values: &node_tags,
        }],
        &[DataArray::U8 {
            name: "region",
            values: &region,
        }],
    );
    if let Err(e) = write_atomic(&out, &bytes) {
        sulcus::say!("error: {}: {e}", out.display());
        return ExitCode::from(2);
    }
    let cortex = mesh
        .regions
        .iter()
        .filter(|r| **r == Region::Cortex)
        .count();
    sulcus::show!("nodes: {}", mesh.n_nodes());
    sulcus::show!(
        "elements: {} ({} cortex, {} subcortex)",
        mesh.n_elements(),
        cortex,
        mesh.n_elements() - cortex
    );
    sulcus::show!(
        "layers: {} cortex, {} subcortex",
        case.mesh.cortex_layers.unwrap_or_default(),
        case.mesh.subcortex_layers.unwrap_or_default()
    );
    sulcus::show!(
        "boundary nodes: {} inner, {} outer, {} on the basal plane",
        mesh.count_tagged(tags::INNER),
        mesh.count_tagged(tags::OUTER),
        mesh.count_tagged(tags::SYMMETRY_X1)
    );
    sulcus::show!("scaled Jacobian: min {q_min:.4}, max {q_max:.4}");
    sulcus::show!("wrote {}", out.display());
    ExitCode::SUCCESS
}

/// `sulcus bench --solvers`: the preconditioners compared.
fn bench_solvers(
    sizes: Vec<usize>,
    backend: BenchChoice,
    out: PathBuf,
    preconditioners: Vec<String>,
    set: Vec<String>,
) -> ExitCode {
    if matches!(backend, BenchChoice::Gpu) {
        sulcus::say!("error: --solvers runs on the CPU backend: leave out --backend gpu");
        return ExitCode::from(2);
    }
    let preconditioners = match preconditioners.is_empty() {
        true => bench::PRECONDITIONERS.map(String::from).to_vec(),
        false => preconditioners,
    };
    let rows = match bench::solvers(&sizes, &preconditioners, &set, |r| {
        sulcus::say!(
            "{} {} ν = {} n = {}: {:.1} Krylov per Newton, {}",
            r.geometry,
            r.preconditioner,
            r.nu,
            r.mesh_n,
            r.krylov_per_newton,
            r.seconds.map_or("failed".into(), |t| format!("{t:.2} s"))
        )
    }) {
        Ok(rows) => rows,
        Err(e) => return input_error(e),
    };
    sulcus::show_raw!("{}", bench::solver_table(&rows));
    write_rows(&out.join("solvers.json"), &rows)
}

/// `sulcus bench`: kernel throughput per backend.
fn bench_kernels(
    sizes: Vec<usize>,
    backend: BenchChoice,
    out: PathBuf,
    preconditioners: Vec<String>,
    set: Vec<String>,
) -> ExitCode {
    if !preconditioners.is_empty() || !set.is_empty() {
        sulcus::say!("error: --preconditioners and --set go with --solvers");
        return ExitCode::from(2);
    }
    let which = match backend {
        BenchChoice::All => BenchBackends::All,
        BenchChoice::Cpu => BenchBackends::Cpu,
        BenchChoice::Gpu => BenchBackends::Gpu,
    };
    let rows = match bench::run(&sizes, which, |r| {
        sulcus::say!(
            "{} n = {}: {} free dofs, J·v {:.2} MDoF/s, {:.1} Krylov per Newton",
            r.backend,
            r.mesh_n,
            r.n_free_dofs,
            r.jv_dofs_per_s / 1e6,
            r.krylov_per_newton
        )
    }) {
        Ok(rows) => rows,
        Err(e) => return input_error(e),
    };
    sulcus::show_raw!("{}", bench::table(&rows));
    write_rows(&out.join("bench.json"), &rows)
}

/// `sulcus verify`.
fn verify_all(quick: bool, out: PathBuf, backend: BenchChoice) -> ExitCode {
    if matches!(backend, BenchChoice::Gpu) {
        sulcus::say!("error: --backend gpu: verify compares the GPU with the CPU modes; use all");
        return ExitCode::from(2);
    }
    // An unwritable folder is found before the studies run, not after.
    if let Err(e) = std::fs::create_dir_all(&out) {
        sulcus::say!("error: --out {}: {e}", out.display());
        return ExitCode::from(2);
    }
    let options = verify::VerifyOptions {
        plan: verify::Plan::new(quick),
        out: out.clone(),
        gpu: matches!(backend, BenchChoice::All),
    };
    let report = verify::verify(&options);
    if let Err(e) = verify::report::write(&report, &out) {
        sulcus::say!("error: {e}");
        return ExitCode::from(2);
    }
    for c in report.checks.iter().filter(|c| !c.pass) {
        sulcus::say!(
            "verify: FAILED {}: expected {}, observed {}",
            c.name,
            c.expected,
            c.observed
        );
    }
    sulcus::show!(
        "verify: {} of {} checks passed in {:.0} s; wrote {}/verify.md, verify.json, work_precision.png",
        report.checks.iter().filter(|c| c.pass).count(),
        report.checks.len(),
        report.wall_seconds,
        out.display()
    );
    if report.passed() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

/// `sulcus info`.
fn info() -> ExitCode {
    sulcus::show!(
        "cpu: {} threads, f64; sparse direct solvers from faer",
        rayon::current_num_threads()
    );
    let adapters = sulcus::backend::gpu::device::adapters();
    if adapters.is_empty() {
        sulcus::show!("gpu: no adapter found (Vulkan, Metal or DX12)");
    }
    for a in &adapters {
        sulcus::show!("gpu: {a}");
    }
    match sulcus::backend::gpu::Gpu::open() {
        Ok(gpu) => sulcus::show!("--backend gpu would use: {}", gpu.summary.name),
        Err(e) => sulcus::show!("--backend gpu: unavailable: {e}"),
    }
    match sulcus::backend::gpu::Gpu::open_hardware() {
        Ok(gpu) => sulcus::show!("--backend auto would use: {}", gpu.summary.name),
        Err(_) => sulcus::show!(
            "--backend auto would use: the CPU (no hardware adapter with f64; software adapters only where SULCUS_ADAPTER names them)"
        ),
    }
    ExitCode::SUCCESS
}

/// A bench's rows as JSON at `path` (its folder made first).
fn write_rows(path: &std::path::Path, rows: &impl serde::Serialize) -> ExitCode {
    let json = serde_json::to_string_pretty(rows).expect("rows serialise");
    let written = std::fs::create_dir_all(path.parent().expect("a file in a folder"))
        .and_then(|()| write_atomic(path, json.as_bytes()));
    if let Err(e) = written {
        sulcus::say!("error: {}: {e}", path.display());
        return ExitCode::from(2);
    }
    sulcus::show!("wrote {}", path.display());
    ExitCode::SUCCESS
}

/// Mesa's implicit Vulkan layer `device_select` orders the GPUs by the display it connects to;
/// on a headless machine (no `XDG_RUNTIME_DIR`) that connection fails and prints "error:
/// XDG_RUNTIME_DIR is invalid or not set" twice on every run. sulcus ranks the adapters itself
/// (`SULCUS_ADAPTER`), so the layer is switched off there, unless the user asks it for a device
/// (`MESA_VK_DEVICE_SELECT`) or has set `NODEVICE_SELECT` themselves.
fn quiet_device_select() {
    let unset = |key: &str| std::env::var_os(key).is_none();
    if unset("XDG_RUNTIME_DIR") && unset("MESA_VK_DEVICE_SELECT") && unset("NODEVICE_SELECT") {
        // SAFETY: called first in main, before any other thread exists to read the environment.
        unsafe { std::env::set_var("NODEVICE_SELECT", "1") };
    }
}

fn input_error(e: sulcus::case::InputError) -> ExitCode {
    sulcus::say!("error: {e}");
    ExitCode::from(2)
}

/// A `--max-wall` value: a positive, finite number of seconds.
fn positive_seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(s) if s > 0.0 && s.is_finite() => Ok(s),
        _ => Err(format!("`{text}` is not a positive number of seconds")),
    }
}
