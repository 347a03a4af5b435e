//! `sulcus run`: mesh the case, pick a backend, march the coupled problem through time
//! (`solve::coupled`: cells, then growth, then Newton), and write the outputs of design.md
//! section 3, with checkpoints to resume from.

use crate::backend::cpu::CpuBackend;
use crate::backend::cpu::transport::CpuTransport;
use crate::backend::gpu::transport::GpuTransport;
use crate::backend::gpu::{Gpu, GpuBackend};
use crate::backend::transport::Transport;
use crate::backend::transport::TransportProblem;
use crate::backend::{Backend, MechanicsProblem};
use crate::case::{
    Case, CoarseChoice, GeometryKind, InputError, KrylovChoice, LinearMode, PreconditionerChoice,
};
use crate::fem::dofs::DofMap;
use crate::fem::geometry::{ReferenceGeometry, interpolate_to_points};
use crate::fem::hex::QPS;
use crate::linalg::KrylovMethod;
use crate::linalg::chebyshev::ChebyshevPolynomial;
use crate::mesh::hierarchy::Hierarchy;
use crate::mesh::shell::{ShellSpec, hemi_ellipsoid_shell};
use crate::mesh::slab::{SlabSpec, slab};
use crate::mesh::{Mesh, Region, tags};
use crate::morphometrics::hull::Opening;
use crate::morphometrics::surface::{self, OuterSurface};
use crate::morphometrics::{self, CutAt, Morphometrics};
use crate::output::checkpoint::{self, Checkpoint, WithinStep};
use crate::output::energy::{self, StepRecord};
use crate::output::fields::Snapshot;
use crate::output::summary::{PhaseSeconds, Summary};
use crate::output::{plot, vtu, write_atomic};
use crate::physics::growth::growth_stretch;
use crate::physics::material::NeoHookean;
use crate::physics::mechanics::StressForm;
use crate::physics::transport::TransportCoefficients;
use crate::physics::velocity::EllipsoidalShell;
use crate::render::{self, Renderer};
use crate::solve::coupled::{
    BeforeNewton, Coupled, GrowthModel, GrowthSource, Mechanics, Partway, State, StepFailure,
    StepStats,
};
use crate::solve::linear::LinearSolver;
use crate::solve::matrix_free::{MatrixFree, Preconditioner};
use crate::solve::multigrid::{CoarseOperator, Multigrid};
use crate::solve::newton::{NewtonClock, NewtonProgress, NewtonSeconds, NewtonSettings};
use crate::solve::stepping::StepControl;
use glam::DVec3;
use indicatif::{ProgressBar, ProgressStyle};
use std::cell::OnceCell;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Without a progress bar, a step that has run this long reports its Newton iterations this
/// often, so that a long snap-through step is seen to move.
const HEARTBEAT: std::time::Duration = std::time::Duration::from_secs(30);

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendChoice {
    /// A hardware GPU adapter with f64 where one exists and runs the case, else the CPU backend.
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

/// The structured mesh a case asks for, before it is built.
enum MeshSpec {
    Shell(ShellSpec),
    Slab(SlabSpec),
}

/// The mesh a case asks for.
pub fn build_mesh(case: &Case) -> Mesh {
    match mesh_spec(case) {
        MeshSpec::Shell(spec) => hemi_ellipsoid_shell(&spec),
        MeshSpec::Slab(spec) => slab(&spec),
    }
}

/// The multigrid levels of a case's mesh (`solver.multigrid_levels`; 0 = automatic).
pub fn build_hierarchy(case: &Case) -> Hierarchy {
    let levels = case.solver.multigrid_levels as usize;
    match mesh_spec(case) {
        MeshSpec::Shell(spec) => Hierarchy::shell(&spec, levels),
        MeshSpec::Slab(spec) => Hierarchy::slab(&spec, levels),
    }
}

fn mesh_spec(case: &Case) -> MeshSpec {
    let g = &case.geometry;
    let m = &case.mesh;
    match g.kind {
        GeometryKind::Hemisphere | GeometryKind::HemiEllipsoid => MeshSpec::Shell(ShellSpec {
            outer_radius: g.outer_radius,
            inner_radius: g.inner_radius,
            axes: case.axes(),
            cortex_fraction: g.cortex_fraction,
            n: m.n as usize,
            cortex_layers: m.cortex_layers.expect("validated") as usize,
            subcortex_layers: m.subcortex_layers.expect("validated") as usize,
            grading: m.grading,
        }),
        GeometryKind::Slab => MeshSpec::Slab(SlabSpec {
            size: g.size,
            film_fraction: g.cortex_fraction,
            nx: m.n as usize,
            ny: ((m.n as f64 * g.size[1] / g.size[0]).round() as usize).max(1),
            film_layers: m.cortex_layers.expect("validated") as usize,
            substrate_layers: m.subcortex_layers.expect("validated") as usize,
        }),
    }
}

fn degenerate(d: crate::fem::geometry::DegenerateElement) -> InputError {
    InputError(format!("the mesh has a {d}"))
}

/// The mechanics problem of a case: its mesh with the standard constraints.
pub fn build_problem(case: &Case) -> Result<MechanicsProblem, InputError> {
    build_problem_on(case, Arc::new(build_mesh(case)))
}

fn build_problem_on(case: &Case, mesh: Arc<Mesh>) -> Result<MechanicsProblem, InputError> {
    let mut problem = MechanicsProblem::with_standard_constraints(
        mesh,
        case.neo_hookean(),
        case.mechanics.formulation,
    )
    .map_err(degenerate)?;
    problem.element = case.mechanics.element;
    Ok(problem)
}

/// A backend, the line saying what was picked, and for the GPU backend the device (which the
/// transport then shares).
pub type SelectedBackend = (Box<dyn Backend>, String, Option<Gpu>);

/// The backend for a choice.
pub fn select_backend(
    choice: BackendChoice,
    problem: MechanicsProblem,
) -> Result<SelectedBackend, InputError> {
    let cpu = |problem, why: &str| -> SelectedBackend {
        (
            Box::new(CpuBackend::new(problem)),
            format!("backend: {why}"),
            None,
        )
    };
    // `flag` names the option in errors, `how` the choice in the line that reports it.
    let gpu_backend = |gpu: Gpu, problem, flag: &str, how: &str| {
        GpuBackend::new_on(gpu.clone(), problem)
            .map(|b| {
                let picked = format!("backend: {how} on {}", b.adapter());
                (Box::new(b) as Box<dyn Backend>, picked, Some(gpu))
            })
            .map_err(|e| InputError(format!("--backend {flag}: {e}")))
    };
    match choice {
        BackendChoice::Cpu => Ok(cpu(problem, "cpu")),
        BackendChoice::Gpu => {
            let gpu = Gpu::open().map_err(|e| InputError(format!("--backend gpu: {e}")))?;
            gpu_backend(gpu, problem, "gpu", "gpu")
        }
        BackendChoice::Auto => match Gpu::open_hardware()
            .and_then(|gpu| GpuBackend::supports(&gpu, &problem).map(|()| gpu))
        {
            Ok(gpu) => gpu_backend(gpu, problem, "auto", "auto chose gpu"),
            Err(e) => {
                let reason = e.0.lines().next().unwrap_or_default().to_string();
                Ok(cpu(problem, &format!("auto chose cpu ({reason})")))
            }
        },
    }
}

/// Free mechanics dofs from which `solver.linear = "auto"` on the CPU backend runs CG under the
/// multigrid V-cycle rather than the reused factorisation (the symmetric `consistent` form with
/// the drag, on a mesh that coarsens). ellipsoid-radial-07, whole scene, 2 cores, direct against
/// matrix-free: 19.1 s against 24.9 s at n = 16 (14,034 free mechanics dofs), 57.2 s against
/// 35.2 s at n = 18 (20,685) (BENCHMARKS.md, "Kept element tangents").
pub const AUTO_KRYLOV_DOFS: usize = 18_000;

/// `solver.linear = "auto"` factors only where the LBLᵀ factor holds at most this many entries
/// (8.6 GB in f32): ellipsoid-radial-07 at n = 64 without the drag would take 2.9 × 10⁹
/// (11.7 GB), where the matrix-free path needs 2.6 GB.
pub const AUTO_DIRECT_ENTRIES: usize = 1 << 31;

/// What `solver.linear = "auto"` means for a case on a backend: Krylov where the backend
/// assembles nothing (GPU) or the case names a matrix-free method or preconditioner; on the CPU
/// otherwise the reused factorisation, and multigrid CG from `AUTO_KRYLOV_DOFS` on for the
/// `consistent` form with the drag. Without the drag a prescribed grown cortex leaves the
/// tangent indefinite from the first iteration, and the factored LBLᵀ takes it in its stride
/// where CG needs the Levenberg–Marquardt shift of `solve::diagonal` (hemisphere-growth at
/// n = 32: 4 Newton iterations and 13 s factored, 7 and 73 s matrix-free).
/// `hierarchy` is built here only where the answer depends on it.
fn auto_linear(case: &Case, backend: &dyn Backend, hierarchy: &OnceCell<Hierarchy>) -> LinearMode {
    let s = &case.solver;
    let problem = backend.problem();
    let large = problem.form == StressForm::Consistent
        && case.mechanics.damping > 0.0
        && problem.dofs.n_free() >= AUTO_KRYLOV_DOFS
        && s.preconditioner == PreconditionerChoice::Auto
        && hierarchy.get_or_init(|| build_hierarchy(case)).levels.len() >= 2;
    if backend.name() != "cpu" || s.names_matrix_free() || large {
        LinearMode::Krylov
    } else {
        LinearMode::Direct
    }
}

/// `mechanics.contact`'s κ, d̂ and law, defaults filled: λ, and a quarter of the outer surface's
/// mean edge.
pub fn contact_settings(case: &Case, mesh: &Mesh) -> crate::solve::contact::ContactSettings {
    let c = &case.mechanics.contact;
    crate::solve::contact::ContactSettings {
        stiffness: c.stiffness.unwrap_or(case.neo_hookean().lambda),
        distance: c
            .distance
            .unwrap_or_else(|| 0.25 * crate::solve::contact::SurfaceContact::mean_edge(mesh)),
        law: c.law,
        // The shells' basal plane X₁ = 0 carries u₁ = 0: a mirror plane.
        mirror: match case.geometry.kind {
            GeometryKind::Hemisphere | GeometryKind::HemiEllipsoid if c.mirror => {
                Some(glam::DVec3::X)
            }
            _ => None,
        },
    }
}

/// The contact geometry of a case, refused where d̂ is so long that the surface at rest already
/// presses on itself (a node on triangles beside its own, an edge on edges beside it).
fn surface_contact(
    case: &Case,
    mesh: &Mesh,
) -> Result<crate::solve::contact::SurfaceContact, InputError> {
    let settings = contact_settings(case, mesh);
    let contact = crate::solve::contact::SurfaceContact::new(mesh, settings);
    let at_rest = contact.pairs(mesh, &vec![0.0; 3 * mesh.n_nodes()]);
    match at_rest.iter().map(|p| p.terms.gap).reduce(f64::min) {
        None => Ok(contact),
        Some(gap) => Err(InputError(format!(
            "{}: key `mechanics.contact.distance` = {:.4} mm: {} pairs lie closer than that on the undeformed surface, a node and a triangle beside its own or two edges beside each other (the nearest at {gap:.4} mm); take it below that",
            case.file,
            settings.distance,
            at_rest.len()
        ))),
    }
}

/// The linear solver of a case's Newton iterations on a backend (`auto_linear` for
/// `solver.linear = "auto"`).
pub fn select_linear(case: &Case, backend: &dyn Backend) -> Result<LinearSolver, InputError> {
    let s = &case.solver;
    let hierarchy = OnceCell::new();
    let mode = match s.linear {
        LinearMode::Auto => auto_linear(case, backend, &hierarchy),
        mode => mode,
    };
    let problem = backend.problem();
    match mode {
        LinearMode::Direct if backend.name() != "cpu" => Err(InputError(format!(
            "key `solver.linear` = \"direct\" needs the CPU backend (the {} backend assembles no matrix): use solver.linear = \"krylov\" or --backend cpu",
            backend.name()
        ))),
        LinearMode::Direct => {
            let refused = |why: String| {
                InputError(format!(
                    "{}: key `solver.linear` = \"direct\" at {} free dofs: {why}; use solver.linear = \"krylov\"",
                    case.file,
                    problem.dofs.n_free()
                ))
            };
            let auto = s.linear == LinearMode::Auto;
            // `auto` goes matrix-free where the factor is too large, and says so: the choice
            // changes the run's time by an order of magnitude.
            let matrix_free_instead = |why: String| {
                crate::say!(
                    "solver.linear = \"auto\": no direct solve ({why}); solving matrix-free"
                );
                matrix_free(case, problem, &hierarchy)
            };
            let direct = match LinearSolver::analysed_direct(problem) {
                Ok(direct) => direct,
                Err(e) if auto => return matrix_free_instead(e.to_string()),
                Err(e) => return Err(refused(e.to_string())),
            };
            let entries = direct.factor_entries().unwrap_or(0);
            let size = format!(
                "its factor would hold {entries} entries ({:.1} GB in f32)",
                4.0 * entries as f64 / 1e9
            );
            match factor_verdict(entries, auto, available_memory()) {
                FactorVerdict::Factor => Ok(direct),
                FactorVerdict::MatrixFree => matrix_free_instead(size),
                FactorVerdict::Refused { available } => Err(refused(format!(
                    "{size}, more than the {:.1} GB of memory available",
                    available as f64 / 1e9
                ))),
            }
        }
        _ => matrix_free(case, problem, &hierarchy),
    }
}

/// What the direct path does with a factor of a given size (`factor_verdict`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FactorVerdict {
    Factor,
    /// Under `auto`, past `AUTO_DIRECT_ENTRIES` or the memory available: matrix-free instead.
    MatrixFree,
    /// A named `direct` whose factor alone (4 bytes an entry) exceeds the `available` bytes:
    /// an input error.
    Refused {
        available: u64,
    },
}

/// The direct path's verdict on an LBLᵀ factor of `entries` entries, under `auto` or named,
/// with `available` bytes of memory (none where unknown: the factor is taken to fit).
pub fn factor_verdict(entries: usize, auto: bool, available: Option<u64>) -> FactorVerdict {
    let short = available.filter(|&a| 4 * entries as u64 > a);
    match short {
        _ if auto && entries > AUTO_DIRECT_ENTRIES => FactorVerdict::MatrixFree,
        Some(_) if auto => FactorVerdict::MatrixFree,
        Some(available) => FactorVerdict::Refused { available },
        None => FactorVerdict::Factor,
    }
}

/// The memory the kernel says is available to a new process (Linux: MemAvailable in
/// /proc/meminfo), in bytes; none where it does not say.
fn available_memory() -> Option<u64> {
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = meminfo.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(1024 * kib)
}

/// The matrix-free solver of `solver.krylov` and `solver.preconditioner`.
fn matrix_free(
    case: &Case,
    problem: &MechanicsProblem,
    hierarchy: &OnceCell<Hierarchy>,
) -> Result<LinearSolver, InputError> {
    let s = &case.solver;
    let mut m = MatrixFree::for_form(problem.form);
    match s.krylov {
        KrylovChoice::Cg => m.method = KrylovMethod::Cg,
        KrylovChoice::Gmres => m.method = KrylovMethod::Gmres,
        KrylovChoice::Auto => {}
    }
    // `auto`: the V-cycle wherever the mesh coarsens (on a growth step it needs 3–11
    // CG iterations where block Jacobi needs 18–230, BENCHMARKS.md), else block Jacobi.
    use PreconditionerChoice as Choice;
    let hierarchy = matches!(s.preconditioner, Choice::Auto | Choice::Multigrid)
        .then(|| hierarchy.get_or_init(|| build_hierarchy(case)));
    let coarsens = hierarchy.is_some_and(|h| h.levels.len() >= 2);
    let polynomial = smoother_polynomial(case, &problem.material);
    m.polynomial = Some(polynomial);
    let operator = match s.coarse_operator {
        CoarseChoice::Rediscretised => CoarseOperator::Rediscretised,
        CoarseChoice::Auto | CoarseChoice::Galerkin => CoarseOperator::Galerkin,
    };
    let multigrid = |hierarchy: &Hierarchy| -> Result<Multigrid, InputError> {
        Ok(Multigrid::new(hierarchy, problem, operator)
            .map_err(InputError)?
            .with_polynomial(polynomial)
            .with_setup_every(s.multigrid_setup_every as usize))
    };
    match s.preconditioner {
        Choice::Jacobi => m.preconditioner = Preconditioner::Jacobi,
        Choice::Chebyshev => m.preconditioner = Preconditioner::Chebyshev,
        Choice::Auto if coarsens => {
            m = m.multigrid(multigrid(hierarchy.expect("built for auto"))?);
        }
        Choice::Multigrid => {
            let hierarchy = hierarchy.expect("built for multigrid");
            if hierarchy.levels.len() < 2 {
                return Err(InputError(format!(
                    "{}: key `solver.preconditioner` = \"multigrid\": the mesh (mesh.n = {}) does not coarsen; the shells halve where n is divisible by 4 (and the coarse n stays at least 4 with solver.multigrid_levels = 0), the slab where its x and y cell counts are even",
                    case.file, case.mesh.n
                )));
            }
            m = m.multigrid(multigrid(hierarchy)?);
        }
        _ => {}
    }
    Ok(LinearSolver::MatrixFree(m))
}

/// The smoothers' Chebyshev polynomial: `solver.smoother_range` and `solver.smoother_degree`,
/// each from the material where 0 (a range given alone gets the degree the material's rule
/// gives that range).
fn smoother_polynomial(case: &Case, material: &NeoHookean) -> ChebyshevPolynomial {
    let s = &case.solver;
    let mut polynomial = match s.smoother_range {
        0.0 => ChebyshevPolynomial::for_material(material),
        range => ChebyshevPolynomial::with_range(range),
    };
    if s.smoother_degree > 0 {
        polynomial.degree = s.smoother_degree as usize;
    }
    polynomial
}

/// The transport problem of a case on a mesh: c = c_inner on the inner surface, the velocity
/// field of `transport.velocity` and the proliferation R at every node.
pub fn build_transport(
    case: &Case,
    mesh: Arc<Mesh>,
    geometry: Arc<ReferenceGeometry>,
) -> TransportProblem {
    let tr = &case.transport;
    let shell = EllipsoidalShell {
        axes: DVec3::from_array(case.axes()),
        inner_radius: case.geometry.inner_radius,
        outer_radius: case.geometry.outer_radius,
    };
    let velocity = mesh
        .nodes
        .iter()
        .map(|&x| shell.velocity(tr.velocity, tr.v_c, x))
        .collect();
    let reaction = vec![tr.reaction; mesh.n_nodes()];
    let dofs = DofMap::concentration(&mesh, tr.c_inner);
    let coefficients = TransportCoefficients {
        diffusivity: tr.diffusivity,
        form: tr.advection_form,
        supg: tr.supg,
    };
    TransportProblem::new(mesh, geometry, dofs, coefficients, velocity, reaction)
}

/// The initial concentration (paper eq. 5): c_inner on the inner surface, c_initial elsewhere.
pub fn initial_concentration(case: &Case, mesh: &Mesh) -> Vec<f64> {
    mesh.node_tags
        .iter()
        .map(|&t| {
            if t & tags::INNER != 0 {
                case.transport.c_inner
            } else {
                case.transport.c_initial
            }
        })
        .collect()
}

/// The imperfection ξ ∈ [0, amplitude) at every node: SplitMix64 from the seed, so one seed
/// always gives one field.
pub fn imperfection(case: &Case, n_nodes: usize) -> Vec<f64> {
    let Some(imp) = &case.growth.imperfection else {
        return vec![0.0; n_nodes];
    };
    let mut state = imp.seed;
    (0..n_nodes)
        .map(|_| {
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            imp.amplitude * ((z >> 11) as f64 / (1u64 << 53) as f64)
        })
        .collect()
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

/// How the morphometrics read a case's surface: the shells open at the basal plane and cut
/// in the e₂–e₃ plane, the slab's film top cut in the e₁–e₃ plane; a sulcus is deeper than a
/// quarter of the cortical (film) thickness.
pub fn morphometry(case: &Case) -> morphometrics::Settings {
    let g = &case.geometry;
    let (opening, cut_normal, thickness) = match g.kind {
        GeometryKind::Hemisphere | GeometryKind::HemiEllipsoid => (
            Opening::Rim { base: DVec3::NEG_X },
            DVec3::X,
            g.cortex_fraction * g.outer_radius,
        ),
        GeometryKind::Slab => (
            Opening::Facing { up: DVec3::Z },
            DVec3::Y,
            g.cortex_fraction * g.size[2],
        ),
    };
    morphometrics::Settings {
        opening,
        cut_normal,
        cut_at: case
            .output
            .wavelength_cut
            .map_or(CutAt::DeepestSulcus, CutAt::At),
        sulcus_depth: 0.25 * thickness,
    }
}

/// The morphometrics of a deformed state; None (with a line on stderr) where its hull fails.
fn measure(
    mesh: &Mesh,
    u_full: &[f64],
    settings: &morphometrics::Settings,
) -> Option<Morphometrics> {
    morphometrics::measure(&OuterSurface::deformed(mesh, u_full), settings)
        .map_err(|e| crate::say!("morphometrics: {e}"))
        .ok()
}

pub struct RunOptions {
    pub backend: BackendChoice,
    pub out: PathBuf,
    pub progress: bool,
    /// Continue from `out/checkpoint.json` instead of starting at t = 0.
    pub resume: bool,
    /// Wall seconds after which the run stops at the end of its step, or within the step at
    /// its next Newton checkpoint (`output.checkpoint_newton_every`), with a checkpoint to
    /// resume from and every output written (`--max-wall`).
    pub max_wall: Option<f64>,
}

/// The seconds `coupled`'s solvers have timed so far, by phase (`other` zero).
fn timed_phases(coupled: &Coupled) -> PhaseSeconds {
    let newton = coupled
        .mechanics
        .as_ref()
        .map_or_else(NewtonSeconds::default, |m| m.clock.seconds);
    PhaseSeconds::timed(coupled.transport_seconds, newton)
}

/// The case as a checkpoint records it: everything but `time.t_end` and `[output]`, which a
/// resumed run may change.
fn fingerprint(case: &Case) -> String {
    toml::to_string(&fingerprinted(case)).expect("a case serialises")
}

/// The case less what a resumed run may change (its end time and its outputs) and what has no
/// effect.
fn fingerprinted(case: &Case) -> Case {
    let mut c = case.clone();
    c.time.t_end = 0.0;
    c.output = Default::default();
    // Without contact its settings change nothing.
    if !c.mechanics.contact.enabled {
        c.mechanics.contact = Default::default();
    }
    c
}

/// A checkpoint's case. A key added later reads at its default, except where the key came in
/// with behaviour that was not the old one: a checkpoint written before
/// `mechanics.contact.law` existed ran under the penalty, and one written before
/// `mechanics.contact.mirror` existed is read without the mirror (all but the last build before
/// the key ran without it).
fn recorded_case(text: &str) -> Result<Case, toml::de::Error> {
    let mut case: toml::Table = toml::from_str(text)?;
    let contact = (case.get_mut("mechanics"))
        .and_then(|m| m.get_mut("contact"))
        .and_then(toml::Value::as_table_mut);
    if let Some(contact) = contact {
        // The keys a checkpoint may lack, with the values it ran under.
        let former = [
            ("law", toml::Value::from("penalty")),
            ("mirror", toml::Value::from(false)),
        ];
        for (key, value) in former {
            contact.entry(key).or_insert(value);
        }
    }
    case.try_into()
}

/// The keys whose values differ between the fingerprints of a recorded case and this one, as
/// "`key` = recorded there, this here" (`unset` where a side lacks the key).
fn differences(recorded: &Case, case: &Case) -> Vec<String> {
    fn flatten(key: String, value: toml::Value, out: &mut BTreeMap<String, String>) {
        match value {
            toml::Value::Table(table) => {
                for (k, v) in table {
                    let inner = if key.is_empty() {
                        k
                    } else {
                        format!("{key}.{k}")
                    };
                    flatten(inner, v, out);
                }
            }
            v => {
                out.insert(key, v.to_string());
            }
        }
    }
    let keys = |c: &Case| {
        let value = toml::Value::try_from(fingerprinted(c)).expect("a case serialises");
        let mut out = BTreeMap::new();
        flatten(String::new(), value, &mut out);
        out
    };
    let (there, here) = (keys(recorded), keys(case));
    let unset = String::from("unset");
    let all: BTreeSet<&String> = there.keys().chain(here.keys()).collect();
    all.into_iter()
        .filter(|k| there.get(*k) != here.get(*k))
        .map(|k| {
            let (a, b) = (
                there.get(k).unwrap_or(&unset),
                here.get(k).unwrap_or(&unset),
            );
            format!("`{k}` = {a} there, {b} here")
        })
        .collect()
}

/// What a step's Newton iterations are watched for: the progress bar's message, without the
/// bar a line every `HEARTBEAT`, and the restart points Newton hands out, saved as checkpoints
/// within the step.
struct StepWatch<'a> {
    /// The step's number, its start t and Δt.
    next: usize,
    t0: f64,
    dt: f64,
    start: Instant,
    /// The step's time in earlier runs (a run resumed within it).
    earlier_seconds: f64,
    phases: StepPhases,
    heartbeat: Instant,
    bar: &'a ProgressBar,
    bar_shown: bool,
    save: WithinSave<'a>,
    /// Whether a checkpoint was written within the step, and the first write that failed.
    saved: bool,
    error: Option<RunError>,
}

/// What a step's time by phase is reckoned from: its phases in earlier runs (a run resumed
/// within it) and the solvers' timed phases at this attempt's start (`timed_phases`).
#[derive(Clone, Copy)]
struct StepPhases {
    earlier: PhaseSeconds,
    at_start: PhaseSeconds,
}

impl StepPhases {
    /// The step's `wall_seconds` by phase, the solvers' timed phases being `now`.
    fn at(self, now: PhaseSeconds, wall_seconds: f64) -> PhaseSeconds {
        (self.earlier + (now - self.at_start)).of_wall(wall_seconds)
    }
}

/// What a checkpoint within a step holds beside Newton's restart point.
struct WithinSave<'a> {
    progress: &'a Progress,
    control: &'a StepControl,
    state: &'a State,
    fingerprint: &'a str,
    path: &'a Path,
    /// The run's factorisations before the step.
    factorizations: usize,
}

impl StepWatch<'_> {
    fn log(&self, line: String) {
        self.bar.suspend(|| crate::say!("{line}"));
    }

    fn seconds(&self) -> f64 {
        self.earlier_seconds + self.start.elapsed().as_secs_f64()
    }

    /// Newton accepted iteration `p`, after what the step did before Newton.
    fn seen(&mut self, p: &NewtonProgress, before: &BeforeNewton) {
        let (next, t0, dt) = (self.next, self.t0, self.dt);
        if let Some(restart) = &p.restart {
            self.saved = true;
            let s = &self.save;
            let now = PhaseSeconds::timed(before.transport_seconds, p.seconds);
            let wall_seconds = self.seconds();
            let within = WithinStep {
                dt,
                wall_seconds,
                phase_seconds: Some(self.phases.at(now, wall_seconds)),
                c: before.c.map(<[f64]>::to_vec),
                newton: restart.clone(),
            };
            let factorizations = s.factorizations + before.factorizations + p.factorizations;
            let cp = s
                .progress
                .checkpoint(s.fingerprint, s.control, s.state, factorizations)
                .within(within);
            let text = serde_json::to_string(&cp).expect("a checkpoint serialises");
            match write_atomic(s.path, text.as_bytes()) {
                Ok(()) => self.log(format!(
                    "  step {next}: Newton iteration {} written to checkpoint.json",
                    p.iteration
                )),
                Err(e) => {
                    let error = io_err(s.path)(e);
                    self.error.get_or_insert(error);
                }
            }
        }
        self.bar.set_message(format!(
            "t = {t0:.4e} + Δt {dt:.3e}: Newton {}  |r| {:.2e} → {:.2e}  Krylov {}",
            p.iteration, p.residual_norm, p.target, p.krylov_iterations
        ));
        if !self.bar_shown && self.heartbeat.elapsed() >= HEARTBEAT {
            self.heartbeat = Instant::now();
            let energy = p.energy.map_or(String::new(), |e| format!(", E = {e:.9e}"));
            let relaxed = if p.relaxed {
                " with the cortex relaxed"
            } else {
                ""
            };
            self.log(format!(
                "  step {next} (t = {t0:.6e} + {dt:.3e}): Newton {}, |r| = {:.3e} (stops at {:.3e}), α = {}{relaxed}, |Δu| = {:.3e}{energy}, Krylov {}, {:.0} s so far",
                p.iteration,
                p.residual_norm,
                p.target,
                p.alpha,
                p.update_norm,
                p.krylov_iterations,
                self.seconds()
            ));
        }
    }
}

/// The per-run bookkeeping a checkpoint carries.
struct Progress {
    step: usize,
    records: Vec<StepRecord>,
    series: Vec<(f64, String)>,
    newton: usize,
    krylov: usize,
    factorizations: usize,
    cuts: usize,
    energy: f64,
}

impl Progress {
    /// The checkpoint of the run at the end of step `self.step` in `state`, with the
    /// run's factorisations so far.
    fn checkpoint(
        &self,
        case: &str,
        control: &StepControl,
        state: &State,
        factorizations: usize,
    ) -> Checkpoint {
        Checkpoint {
            case: case.to_string(),
            step: self.step,
            dt: control.dt,
            state: state.clone(),
            records: self.records.clone(),
            series: self.series.clone(),
            newton_iterations: self.newton,
            krylov_iterations: self.krylov,
            factorizations,
            step_cuts: self.cuts,
            energy: self.energy,
            within_step: None,
        }
    }
}

/// Runs a validated case to its end (or to a numerical failure, which the summary records).
pub fn run(case: &Case, options: &RunOptions) -> Result<Summary, RunError> {
    let start = Instant::now();
    let deadline = options.max_wall.map(|s| start + Duration::from_secs_f64(s));
    let mesh = Arc::new(build_mesh(case));
    let out = &options.out;
    let Parts {
        mut coupled,
        picked,
        device,
        geometry,
        normals,
        c0,
    } = build_coupled(case, options, &mesh, deadline)?;
    let (n_dofs, n_free, linear_solver) = announce(&picked, &coupled);
    let mut control = StepControl {
        dt: case.time.dt.expect("validated"),
        dt_min: case.time.dt_min.expect("validated"),
        dt_max: case.time.dt_max.expect("validated"),
        adaptive: case.time.adaptive,
    };

    let outputs = Outputs {
        case,
        out,
        mesh,
        geometry,
        normals,
        morphometry: morphometry(case),
        renderer: OnceCell::new(),
        style: render::Style {
            case: case.name.clone(),
            field: case.output.render_field,
            views: case.output.render_views.clone(),
            size: case.output.render_size,
        },
    };
    let checkpoint_path = out.join(checkpoint::FILE);
    let resumed = match options.resume {
        true => Some(read_checkpoint(case, &checkpoint_path)?),
        false => None,
    };
    prepare_out(case, out, options.resume)?;
    let (state, mut progress, within_step) = match resumed {
        Some(cp) => resume_from(cp, &mut coupled, &mut control),
        None => {
            let (state, progress) = outputs.first_state(&mut coupled, &c0)?;
            (state, progress, None)
        }
    };
    outputs.keep_only_ours(&coupled, (&state, &mut progress.series), options.resume)?;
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
    let mut marching = Marching {
        case,
        options,
        deadline,
        outputs,
        factorizations_at_start: factorizations(&coupled),
        coupled,
        control,
        state,
        progress,
        checkpoint_path,
        fingerprint: fingerprint(case),
        bar,
    };
    let status = marching.march(within_step)?;
    marching.finish(status, start, (n_dofs, n_free, linear_solver, device))
}

/// The output folder of a run: fields/ made, the resolved case written, an earlier run's
/// pictures (unless this one resumes it) and summary.json removed.
fn prepare_out(case: &Case, out: &Path, resume: bool) -> Result<(), RunError> {
    let (fields_dir, renders_dir) = (out.join("fields"), out.join("renders"));
    std::fs::create_dir_all(&fields_dir).map_err(io_err(&fields_dir))?;
    // The resolved case, for `sulcus render` and for the record.
    let case_file = out.join(render::saved::CASE_FILE);
    let resolved = toml::to_string(case).expect("a case serialises");
    write_atomic(&case_file, resolved.as_bytes()).map_err(io_err(&case_file))?;
    // An earlier run's pictures would pass for this run's.
    if !resume && renders_dir.exists() {
        std::fs::remove_dir_all(&renders_dir).map_err(io_err(&renders_dir))?;
    }
    // summary.json marks a finished run: an earlier one's must not sit beside this run's
    // partial output.
    let stale = out.join("summary.json");
    if stale.exists() {
        std::fs::remove_file(&stale).map_err(io_err(&stale))?;
    }

    Ok(())
}

/// The state, the bookkeeping and the step caught part-way that a checkpoint holds, with the
/// step size and the growth stretch set from it.
fn resume_from(
    cp: Checkpoint,
    coupled: &mut Coupled,
    control: &mut StepControl,
) -> (State, Progress, Option<WithinStep>) {
    control.dt = cp.dt;
    if let Some(m) = &mut coupled.mechanics {
        m.backend.set_growth_stretch(&cp.state.g);
    }
    crate::say!("resuming at step {}, t = {:.6e}", cp.step, cp.state.t);
    if let Some(w) = &cp.within_step {
        crate::say!(
            "  step {} (Δt = {:.3e}) goes on from its Newton iteration {}",
            cp.step + 1,
            w.dt,
            w.newton.iterations
        );
    }
    let within_step = cp.within_step;
    (
        cp.state,
        Progress {
            step: cp.step,
            records: cp.records,
            series: cp.series,
            newton: cp.newton_iterations,
            krylov: cp.krylov_iterations,
            factorizations: cp.factorizations,
            cuts: cp.step_cuts,
            energy: cp.energy,
        },
        within_step,
    )
}

/// The checkpoint in `path`, checked to be one of this case (only `time.t_end` and `[output]`
/// may differ).
fn read_checkpoint(case: &Case, checkpoint_path: &Path) -> Result<Checkpoint, RunError> {
    let text = std::fs::read_to_string(checkpoint_path).map_err(|e| {
        RunError::Input(InputError(format!(
            "--resume: {}: {e}",
            checkpoint_path.display()
        )))
    })?;
    let cp: Checkpoint = serde_json::from_str(&text).map_err(|e| {
        RunError::Input(InputError(format!(
            "--resume: {}: not a sulcus checkpoint: {e}",
            checkpoint_path.display()
        )))
    })?;
    // Read back as a case, so that keys a later version added (at their defaults) and the
    // [output] it wrote do not count as a difference.
    let recorded = recorded_case(&cp.case).map_err(|e| {
            RunError::Input(InputError(format!(
                "--resume: {}: the case it records no longer reads as a case ({}); it was written by another version of sulcus",
                checkpoint_path.display(),
                e.message()
            )))
        })?;
    let differ = differences(&recorded, case);
    if !differ.is_empty() {
        return Err(RunError::Input(InputError(format!(
            "--resume: {} was written for a different case: {} (only `time.t_end` and `[output]` may change)",
            checkpoint_path.display(),
            differ.join(", ")
        ))));
    }
    // A t_end before the checkpoint's time would leave the run where it is and call it done.
    let t_end = case.time.t_end;
    if cp.state.t > t_end * (1.0 + 1e-12) {
        return Err(RunError::Input(InputError(format!(
            "{}: key `time.t_end` = {t_end} lies before the time of --resume's {} (t = {:.6e}): set a later time.t_end",
            case.file,
            checkpoint_path.display(),
            cp.state.t
        ))));
    }
    Ok(cp)
}

/// What a run is made of: the coupled problem on its backend, the words that say which backend
/// and why, the device (for its traffic counters), the reference geometry and normals the
/// snapshots use, and the initial concentration.
struct Parts {
    coupled: Coupled,
    picked: String,
    device: Option<Gpu>,
    geometry: Arc<ReferenceGeometry>,
    normals: Vec<DVec3>,
    c0: Vec<f64>,
}

/// The coupled problem of `case` on the backend `options` choose: the mechanics (where on,
/// with its linear solver, Newton settings, drag and contact), the transport on the same
/// device, and the growth model.
fn build_coupled(
    case: &Case,
    options: &RunOptions,
    mesh: &Arc<Mesh>,
    deadline: Option<Instant>,
) -> Result<Parts, RunError> {
    // Checked before a backend starts: a bad contact distance is an input error.
    let contact = match case.mechanics.enabled && case.mechanics.contact.enabled {
        true => Some(surface_contact(case, mesh)?),
        false => None,
    };
    let (mechanics, picked, gpu) = if case.mechanics.enabled {
        let problem = build_problem_on(case, mesh.clone())?;
        let (backend, picked, gpu) = select_backend(options.backend, problem)?;
        let linear = select_linear(case, backend.as_ref())?;
        let settings = NewtonSettings {
            rtol: case.solver.newton_rtol,
            atol: case.solver.newton_atol,
            max_iterations: case.solver.max_newton as usize,
            restart_every: case.output.checkpoint_newton_every as usize,
            relax_cortex: case.solver.relax_cortex,
        };
        let drag = (case.mechanics.damping > 0.0)
            .then(|| crate::solve::coupled::Drag::new(backend.problem(), case.mechanics.damping));
        (
            Some(Mechanics {
                backend,
                linear,
                settings,
                clock: NewtonClock {
                    seconds: NewtonSeconds::default(),
                    deadline,
                },
                drag,
                contact,
            }),
            picked,
            gpu,
        )
    } else {
        (
            None,
            "backend: cpu (mechanics off: the cells move on the reference mesh)".into(),
            None,
        )
    };
    let geometry = match &mechanics {
        Some(m) => m.backend.problem().geometry.clone(),
        None => Arc::new(ReferenceGeometry::new(mesh).map_err(degenerate)?),
    };
    let normals: Vec<DVec3> = match &mechanics {
        Some(m) => m.backend.problem().normals.clone(),
        None => geometry
            .points
            .iter()
            .map(|q| mesh.normals.at(q.x))
            .collect(),
    };
    // The device's traffic counters, shared by its clones, for summary.json.
    let device = gpu.clone();
    // The transport runs where the mechanics does.
    let transport: Option<Box<dyn Transport>> = match (case.transport.enabled, gpu) {
        (false, _) => None,
        (true, None) => Some(Box::new(CpuTransport::new(build_transport(
            case,
            mesh.clone(),
            geometry.clone(),
        )))),
        (true, Some(gpu)) => Some(Box::new(
            GpuTransport::new(gpu, build_transport(case, mesh.clone(), geometry.clone()))
                .map_err(|e| InputError(format!("--backend gpu: {e}")))?,
        )),
    };

    let cortex: Vec<bool> = mesh
        .regions
        .iter()
        .flat_map(|r| [*r == Region::Cortex; QPS])
        .collect();
    let xi = imperfection(case, mesh.n_nodes());
    let c0 = initial_concentration(case, mesh);
    let source = if case.transport.enabled {
        let c_cr: Vec<f64> = c0.iter().zip(&xi).map(|(c, x)| c * (1.0 + x)).collect();
        GrowthSource::Cells {
            c_cr: interpolate_to_points(mesh, &c_cr),
        }
    } else {
        let case_for_f = case.clone();
        GrowthSource::Prescribed {
            f_of_t: Box::new(move |t| prescribed_f(&case_for_f, t)),
            perturbation: interpolate_to_points(mesh, &xi),
        }
    };
    let growth = GrowthModel {
        law: case.growth.law,
        f_max: case.growth.f_max,
        max_increment: case.time.max_growth_increment,
        cortex,
        source,
    };
    let coupled = Coupled {
        mesh: mesh.clone(),
        mechanics,
        transport,
        growth,
        transport_seconds: 0.0,
    };

    Ok(Parts {
        coupled,
        picked,
        device,
        geometry,
        normals,
        c0,
    })
}

/// Says which backend and solvers run the problem, and how large it is; the dofs over all
/// fields and the linear solver's words, for the summary.
fn announce(picked: &str, coupled: &Coupled) -> (usize, usize, String) {
    let mesh = &coupled.mesh;
    let n_nodes = mesh.n_nodes();
    let (mut n_dofs, mut n_free) = (0, 0);
    if let Some(m) = &coupled.mechanics {
        n_dofs += m.backend.problem().dofs.n_dofs();
        n_free += m.backend.problem().dofs.n_free();
    }
    if let Some(tr) = &coupled.transport {
        n_dofs += tr.problem().dofs.n_dofs();
        n_free += tr.problem().dofs.n_free();
    }
    let linear_solver = coupled
        .mechanics
        .as_ref()
        .map_or("none".into(), |m| m.linear.describe());
    let transport = coupled
        .transport
        .as_ref()
        .map_or(String::new(), |t| format!("; transport: {}", t.describe()));
    crate::say!(
        "{picked}; {n_nodes} nodes, {} elements, {n_free} free dofs; linear solver: {linear_solver}{transport}",
        mesh.n_elements()
    );

    (n_dofs, n_free, linear_solver)
}

/// u over every dof (zero without mechanics).
fn full_u(coupled: &Coupled, u: &[f64]) -> Vec<f64> {
    match &coupled.mechanics {
        Some(m) => m.full(u),
        None => vec![0.0; 3 * coupled.mesh.n_nodes()],
    }
}

/// Node–triangle and edge–edge pairs within d̂ (`mechanics.contact`), where contact is on.
fn contact_pairs(coupled: &Coupled, u: &[f64]) -> Option<usize> {
    let m = coupled.mechanics.as_ref()?;
    let contact = m.contact.as_ref()?;
    Some(contact.pairs(&m.backend.problem().mesh, &m.full(u)).len())
}

/// ∫c dv at a state, where there are cells.
fn cell_mass(coupled: &Coupled, s: &State) -> Result<Option<f64>, RunError> {
    match (&coupled.transport, &s.c) {
        (Some(tr), Some(c)) => {
            let u = coupled.mechanics.as_ref().map(|m| m.full(&s.u));
            tr.problem()
                .cell_mass(c, u.as_deref())
                .map(Some)
                .map_err(|e| RunError::Io(format!("cell mass: det F ≤ 0 in element {}", e.element)))
        }
        _ => Ok(None),
    }
}

/// The elastic energy at an accepted state (0 without mechanics).
fn energy_of(coupled: &mut Coupled, s: &State) -> Result<f64, RunError> {
    match &mut coupled.mechanics {
        Some(m) => {
            m.backend.set_growth_stretch(&s.g);
            m.backend
                .energy(&s.u)
                .map_err(|e| RunError::Io(format!("energy at an accepted state: {e}")))
        }
        None => Ok(0.0),
    }
}

/// The factorisations the mechanics and the transport have made.
fn factorizations(coupled: &Coupled) -> usize {
    coupled
        .mechanics
        .as_ref()
        .map_or(0, |m| m.linear.factorizations())
        + coupled.transport.as_ref().map_or(0, |t| t.factorizations())
}

/// What a run writes as it goes: the snapshots (fields/*.vtu, fields.pvd) and the pictures
/// (renders/), with what the step records measure.
struct Outputs<'a> {
    case: &'a Case,
    out: &'a Path,
    mesh: Arc<Mesh>,
    geometry: Arc<ReferenceGeometry>,
    normals: Vec<DVec3>,
    morphometry: morphometrics::Settings,
    renderer: OnceCell<Renderer>,
    style: render::Style,
}

impl Outputs<'_> {
    fn renders_dir(&self) -> PathBuf {
        self.out.join("renders")
    }

    /// fields/step_NNNNN.vtu of state `s`, and fields.pvd listing it with the earlier ones.
    fn snapshot(
        &self,
        coupled: &Coupled,
        step: usize,
        s: &State,
        series: &mut Vec<(f64, String)>,
    ) -> Result<(), RunError> {
        let u_full = full_u(coupled, &s.u);
        let snap = Snapshot {
            mesh: &self.mesh,
            geometry: &self.geometry,
            normals: &self.normals,
            u_full: &u_full,
            c: s.c.as_deref(),
            f: &s.f,
            g: &s.g,
        };
        let name = format!("fields/step_{step:05}.vtu");
        let path = self.out.join(&name);
        write_atomic(&path, &snap.vtu(&self.case.output.fields)).map_err(io_err(&path))?;
        series.retain(|(_, n)| *n != name);
        series.push((s.t, name));
        let pvd = self.out.join("fields.pvd");
        write_atomic(&pvd, vtu::collection(series).as_bytes()).map_err(io_err(&pvd))
    }

    /// renders/<stem>_<view>.png of state `s`.
    fn render(&self, coupled: &Coupled, stem: &str, s: &State) -> Result<Vec<PathBuf>, RunError> {
        let u_full = full_u(coupled, &s.u);
        let state = render::State {
            mesh: &self.mesh,
            u_full: &u_full,
            c: s.c.as_deref(),
            t: s.t,
        };
        render::render_state(
            self.renderer.get_or_init(Renderer::pick),
            &self.renders_dir(),
            stem,
            &state,
            &self.style,
        )
        .map_err(|e| RunError::Io(format!("render {stem}: {e}")))
    }

    /// The morphometrics of state `s`.
    fn measure(&self, coupled: &Coupled, s: &State) -> Option<Morphometrics> {
        measure(&self.mesh, &full_u(coupled, &s.u), &self.morphometry)
    }

    /// The state at t = 0 and its step record.
    fn first_state(
        &self,
        coupled: &mut Coupled,
        c0: &[f64],
    ) -> Result<(State, Progress), RunError> {
        let f = coupled.growth.f(0.0, Some(c0), &self.mesh);
        let g = f
            .iter()
            .map(|&f| growth_stretch(self.case.growth.law, f))
            .collect();
        let n_u = coupled
            .mechanics
            .as_ref()
            .map_or(0, |m| m.backend.problem().dofs.n_free());
        let state = State {
            t: 0.0,
            u: vec![0.0; n_u],
            u_rate: vec![0.0; n_u],
            c: self.case.transport.enabled.then(|| c0.to_vec()),
            f,
            g,
        };
        let energy = energy_of(coupled, &state)?;
        let record = StepRecord {
            step: 0,
            t: 0.0,
            dt: 0.0,
            energy,
            newton_iterations: 0,
            krylov_iterations: 0,
            relaxed_newton_iterations: 0,
            relaxation_krylov_iterations: 0,
            max_f: state.f.iter().copied().fold(1.0, f64::max),
            cell_mass: cell_mass(coupled, &state)?,
            wall_seconds: 0.0,
            morphometrics: self.measure(coupled, &state),
            contact_pairs: contact_pairs(coupled, &state.u),
            phase_seconds: None,
        };
        Ok((
            state,
            Progress {
                step: 0,
                records: vec![record],
                series: Vec::new(),
                newton: 0,
                krylov: 0,
                factorizations: 0,
                cuts: 0,
                energy,
            },
        ))
    }

    /// Removes the snapshots this run did not write (an earlier run's, or written after the
    /// checkpoint), which would mix with this run's, and writes the first one or fields.pvd.
    fn keep_only_ours(
        &self,
        coupled: &Coupled,
        (state, series): (&State, &mut Vec<(f64, String)>),
        resume: bool,
    ) -> Result<(), RunError> {
        let fields_dir = self.out.join("fields");
        for entry in std::fs::read_dir(&fields_dir)
            .map_err(io_err(&fields_dir))?
            .flatten()
        {
            let name = format!("fields/{}", entry.file_name().to_string_lossy());
            let ours = series.iter().any(|(_, n)| *n == name);
            if entry.path().extension().is_some_and(|e| e == "vtu") && !ours {
                std::fs::remove_file(entry.path()).map_err(io_err(&entry.path()))?;
            }
        }
        if !resume {
            return self.snapshot(coupled, 0, state, series);
        }
        let pvd = self.out.join("fields.pvd");
        write_atomic(&pvd, vtu::collection(series).as_bytes()).map_err(io_err(&pvd))
    }
}

/// The time loop of a run and what it carries from step to step.
struct Marching<'a> {
    case: &'a Case,
    options: &'a RunOptions,
    deadline: Option<Instant>,
    outputs: Outputs<'a>,
    coupled: Coupled,
    control: StepControl,
    state: State,
    progress: Progress,
    checkpoint_path: PathBuf,
    fingerprint: String,
    bar: ProgressBar,
    /// The factorisations made before the first step of this process.
    factorizations_at_start: usize,
}

impl Marching<'_> {
    fn log(&self, line: String) {
        self.bar.suspend(|| crate::say!("{line}"));
    }

    /// The run's factorisations so far, a resumed run's earlier ones included.
    fn factorizations(&self) -> usize {
        self.progress.factorizations + factorizations(&self.coupled) - self.factorizations_at_start
    }

    /// Steps to t_end, to a failure at Δt_min or to the wall-clock limit, going on in the
    /// first step from where `within_step` caught it: the run's status.
    fn march(&mut self, mut within_step: Option<WithinStep>) -> Result<String, RunError> {
        let t_end = self.case.time.t_end;
        while self.state.t < t_end * (1.0 - 1e-12) {
            let dt = self.control.next_dt(self.state.t, t_end);
            // A changed `time.t_end` can change the step the checkpoint caught; it then starts over.
            let within = within_step.take().filter(|w| {
            let same = w.dt == dt;
            if !same {
                crate::say!(
                    "  the checkpoint's step had Δt = {:.3e}, this one {dt:.3e}: it starts over",
                    w.dt
                );
            }
            same
        });
            let start = Instant::now();
            let mut watch = StepWatch {
                next: self.progress.step + 1,
                t0: self.state.t,
                dt,
                start,
                earlier_seconds: within.as_ref().map_or(0.0, |w| w.wall_seconds),
                phases: StepPhases {
                    earlier: within.as_ref().map_or_else(PhaseSeconds::default, |w| {
                        w.phase_seconds.unwrap_or(PhaseSeconds {
                            other: w.wall_seconds,
                            ..PhaseSeconds::default()
                        })
                    }),
                    at_start: timed_phases(&self.coupled),
                },
                heartbeat: start,
                bar: &self.bar,
                bar_shown: self.options.progress,
                save: WithinSave {
                    progress: &self.progress,
                    control: &self.control,
                    state: &self.state,
                    fingerprint: &self.fingerprint,
                    path: &self.checkpoint_path,
                    factorizations: self.factorizations(),
                },
                saved: false,
                error: None,
            };
            let mut observe = |p: &NewtonProgress, before: &BeforeNewton| watch.seen(p, before);
            let partway = within.as_ref().map(|w| Partway {
                c: w.c.as_deref(),
                newton: &w.newton,
            });
            let attempt = self.coupled.attempt(&self.state, dt, partway, &mut observe);
            let (saved_within, earlier_seconds, step_start) =
                (watch.saved, watch.earlier_seconds, watch.start);
            let step_phases = watch.phases;
            if let Some(e) = watch.error {
                return Err(e);
            }
            // A run resumed from a save within this step has no transport factorisation to reuse
            // at the next step; neither has this one.
            if saved_within && let Some(tr) = &mut self.coupled.transport {
                tr.invalidate();
            }
            match attempt {
                Ok((new, stats)) => {
                    let wall_seconds = earlier_seconds + step_start.elapsed().as_secs_f64();
                    if let Some(status) =
                        self.accepted(new, &stats, dt, (wall_seconds, step_phases))?
                    {
                        return Ok(status);
                    }
                }
                Err(StepFailure::Stopped { iteration }) => {
                    let limit = self.options.max_wall.expect("a deadline was set");
                    let next = self.progress.step + 1;
                    let reason = format!(
                        "stopped at the wall-clock limit (--max-wall {limit} s) within step {next}, after its Newton iteration {iteration}; --resume goes on from its checkpoint.json"
                    );
                    self.log(format!("step {next}: {reason}"));
                    return Ok(format!("failed: {reason}"));
                }
                Err(StepFailure::Failed(reason)) => {
                    self.progress.cuts += 1;
                    let t_new = self.state.t + dt;
                    match self.control.cut() {
                        Some(new_dt) => self.log(format!(
                            "step at t = {t_new:.6e} cut: {reason}; Δt → {new_dt:.3e}"
                        )),
                        None => {
                            self.log(format!(
                            "step at t = {t_new:.6e} failed with Δt = {dt:.3e} at Δt_min: {reason}"
                        ));
                            return Ok(format!("failed: {reason}"));
                        }
                    }
                }
            }
        }
        Ok("completed".into())
    }

    /// Takes an accepted step: its record, its line, its snapshot, picture and checkpoint as
    /// the case says; the status where the run stops at the wall-clock limit after it.
    fn accepted(
        &mut self,
        new: State,
        stats: &StepStats,
        dt: f64,
        (wall_seconds, step_phases): (f64, StepPhases),
    ) -> Result<Option<String>, RunError> {
        let t_end = self.case.time.t_end;
        self.progress.step += 1;
        let step = self.progress.step;
        self.state = new;
        self.progress.energy = energy_of(&mut self.coupled, &self.state)?;
        self.progress.newton += stats.newton_iterations;
        self.progress.krylov += stats.krylov_iterations;
        let max_f = self.state.f.iter().copied().fold(1.0, f64::max);
        let mass = cell_mass(&self.coupled, &self.state)?;
        let phases = step_phases.at(timed_phases(&self.coupled), wall_seconds);
        self.progress.records.push(StepRecord {
            step,
            t: self.state.t,
            dt,
            energy: self.progress.energy,
            newton_iterations: stats.newton_iterations,
            krylov_iterations: stats.krylov_iterations,
            relaxed_newton_iterations: stats.relaxed_steps,
            relaxation_krylov_iterations: stats.relaxation_krylov_iterations,
            max_f,
            cell_mass: mass,
            wall_seconds,
            morphometrics: self.outputs.measure(&self.coupled, &self.state),
            contact_pairs: contact_pairs(&self.coupled, &self.state.u),
            phase_seconds: Some(phases),
        });
        let t = self.state.t;
        self.bar.set_position((1000.0 * t / t_end) as u64);
        self.bar.set_message(format!(
            "t = {t:.4e}  Δt = {dt:.3e}  Newton {}  Krylov {}  max f {max_f:.4}",
            stats.newton_iterations, stats.krylov_iterations
        ));
        if !self.options.progress {
            let mass = mass.map_or(String::new(), |m| format!(", ∫c dv = {m:.6e}"));
            // A relaxation can be tried and refused: its Krylov iterations still count.
            let relaxed = match stats.relaxed_steps {
                0 => String::new(),
                k => format!(" ({k} with the cortex relaxed)"),
            };
            let masked = match stats.relaxation_krylov_iterations {
                0 => String::new(),
                k => format!(" ({k} in the relaxation)"),
            };
            self.log(format!(
                "step {step}: t = {t:.6e}, Δt = {dt:.3e}, max f = {max_f:.6}, Newton {}{relaxed}, Krylov {}{masked}, E = {:.9e}{mass}",
                stats.newton_iterations, stats.krylov_iterations, self.progress.energy
            ));
        }
        self.warn_at_first(step);
        self.control.accepted(stats.newton_iterations);
        let last = t >= t_end * (1.0 - 1e-12);
        if last || step.is_multiple_of(self.case.output.every as usize) {
            self.outputs
                .snapshot(&self.coupled, step, &self.state, &mut self.progress.series)?;
        }
        let every = self.case.output.render_every as usize;
        if every > 0 && step.is_multiple_of(every) {
            self.outputs
                .render(&self.coupled, &format!("step_{step:05}"), &self.state)?;
        }
        let every = self.case.output.checkpoint_every as usize;
        let late = self.deadline.is_some_and(|d| Instant::now() >= d);
        let stop = self
            .options
            .max_wall
            .filter(|_| late && self.state.t < t_end * (1.0 - 1e-12));
        if every > 0 && step.is_multiple_of(every) || stop.is_some() {
            self.write_checkpoint()?;
        }
        if let Some(limit) = stop {
            let reason = format!(
                "stopped at the wall-clock limit (--max-wall {limit} s) after step {step}; --resume goes on from its checkpoint.json"
            );
            self.log(format!("step {step}: {reason}"));
            return Ok(Some(format!("failed: {reason}")));
        }
        Ok(None)
    }

    /// Warns once, at the first step whose outer surface passes through itself, and at the
    /// first with points folded past the mirror plane.
    fn warn_at_first(&self, step: usize) {
        // Said once, at the first step whose outer surface passes through it
        let crossings = |r: &StepRecord| r.morphometrics.map_or(0, |m| m.self_intersections);
        let (now, earlier) = self.progress.records.split_last().expect("pushed above");
        if crossings(now) > 0 && earlier.iter().all(|r| crossings(r) == 0) {
            self.log(format!(
                "warning: step {step}: the outer surface passes through itself ({} crossing triangle pairs): with mechanics.contact off the folds' walls go on into each other, and the state is not a physical one (--set mechanics.contact.enabled=true holds them apart)",
                crossings(now)
            ));
        }
        // Likewise at the first step with points folded past the mirror plane.
        let beyond = |r: &StepRecord| {
            r.morphometrics
                .and_then(|m| m.beyond_basal_plane)
                .unwrap_or(0)
        };
        if beyond(now) > 0 && earlier.iter().all(|r| beyond(r) == 0) {
            let contact = &self.case.mechanics.contact;
            let remedy = match (contact.enabled, contact.mirror) {
                (false, _) => "--set mechanics.contact.enabled=true holds the surface off it",
                (true, false) => "--set mechanics.contact.mirror=true holds the surface off it",
                (true, true) => "the contact keeps any more from passing it",
            };
            self.log(format!(
                "warning: step {step}: {} outer nodes lie beyond the basal plane X₁ = 0, a mirror plane: there the shell overlaps its mirror image (summary.json's beyond_basal_plane; {remedy})",
                beyond(now)
            ));
        }
    }

    /// checkpoint.json at the end of the step just taken.
    fn write_checkpoint(&mut self) -> Result<(), RunError> {
        // A resumed run starts with a fresh factorisation; so does this one here,
        // and the two continue identically.
        if let Some(m) = &mut self.coupled.mechanics {
            m.linear.invalidate();
        }
        if let Some(tr) = &mut self.coupled.transport {
            tr.invalidate();
        }
        let factorizations = self.factorizations();
        let cp = self.progress.checkpoint(
            &self.fingerprint,
            &self.control,
            &self.state,
            factorizations,
        );
        let text = serde_json::to_string(&cp).expect("a checkpoint serialises");
        write_atomic(&self.checkpoint_path, text.as_bytes())
            .map_err(io_err(&self.checkpoint_path))?;
        Ok(())
    }

    /// Writes what a finished run leaves — its last state where it ended early, the final
    /// pictures, energy.csv, energy.png and last summary.json — and returns the summary.
    fn finish(
        mut self,
        status: String,
        start: Instant,
        (n_dofs, n_free, linear_solver, device): (usize, usize, String, Option<Gpu>),
    ) -> Result<Summary, RunError> {
        self.bar.finish_and_clear();
        // A run that ended early (failed, or stopped at --max-wall) shows its last good state.
        if status != "completed" && self.progress.series.last().map(|s| s.0) != Some(self.state.t) {
            self.outputs.snapshot(
                &self.coupled,
                self.progress.step,
                &self.state,
                &mut self.progress.series,
            )?;
        }

        let u_full = full_u(&self.coupled, &self.state.u);
        let renders = self
            .outputs
            .render(&self.coupled, "final", &self.state)?
            .iter()
            .map(|p| {
                p.strip_prefix(self.outputs.out)
                    .unwrap_or(p)
                    .to_string_lossy()
                    .into_owned()
            })
            .collect();
        let snap = Snapshot {
            mesh: &self.outputs.mesh,
            geometry: &self.outputs.geometry,
            normals: &self.outputs.normals,
            u_full: &u_full,
            c: self.state.c.as_deref(),
            f: &self.state.f,
            g: &self.state.g,
        };
        let (rms, range) = surface::outer_normal_displacement_spread(&self.outputs.mesh, &u_full);
        let (backend_name, adapter) = match &self.coupled.mechanics {
            Some(m) => (m.backend.name().to_string(), m.backend.adapter()),
            None => (
                "cpu".to_string(),
                format!("CPU, {} threads (rayon)", rayon::current_num_threads()),
            ),
        };
        let wall_seconds = start.elapsed().as_secs_f64();
        let summary = Summary {
            case: self.case.name.clone(),
            status,
            backend: backend_name,
            adapter,
            precision: "f64".into(),
            n_nodes: self.outputs.mesh.n_nodes(),
            n_elements: self.outputs.mesh.n_elements(),
            n_dofs,
            n_free_dofs: n_free,
            steps: self.progress.step,
            t_final: self.state.t,
            wall_seconds,
            phase_seconds: timed_phases(&self.coupled).of_wall(wall_seconds),
            newton_iterations: self.progress.newton,
            krylov_iterations: self.progress.krylov,
            relaxed_newton_iterations: self
                .progress
                .records
                .iter()
                .map(|r| r.relaxed_newton_iterations)
                .sum(),
            relaxation_krylov_iterations: self
                .progress
                .records
                .iter()
                .map(|r| r.relaxation_krylov_iterations)
                .sum(),
            linear_solver,
            factorizations: self.factorizations(),
            transport_solver: self.coupled.transport.as_ref().map(|t| t.describe().into()),
            transport_krylov_iterations: self
                .coupled
                .transport
                .as_ref()
                .map(|t| t.krylov_iterations()),
            energy: self.progress.energy,
            u_pole: snap.nodal_displacement(self.outputs.mesh.pole).to_array(),
            c_pole: self.state.c.as_ref().map(|c| c[self.outputs.mesh.pole]),
            max_displacement: snap.max_displacement(),
            max_f: self.state.f.iter().copied().fold(1.0, f64::max),
            cell_mass: cell_mass(&self.coupled, &self.state)?,
            outer_area_ratio: surface::outer_area_ratio(&self.outputs.mesh, &u_full),
            outer_normal_displacement_rms: rms,
            outer_normal_displacement_range: range,
            step_cuts: self.progress.cuts,
            morphometrics: measure(&self.outputs.mesh, &u_full, &self.outputs.morphometry),
            contact_pairs: contact_pairs(&self.coupled, &self.state.u),
            device_bytes_uploaded: device.as_ref().map(|g| g.traffic().uploaded),
            device_bytes_read_back: device.as_ref().map(|g| g.traffic().read_back),
            renders,
        };
        let out = self.outputs.out;
        let csv_path = out.join("energy.csv");
        write_atomic(&csv_path, energy::csv(&self.progress.records).as_bytes())
            .map_err(io_err(&csv_path))?;
        let png = out.join("energy.png");
        plot::energy_png(&png, &self.case.name, &self.progress.records)
            .map_err(|e| RunError::Io(format!("{}: {e}", png.display())))?;
        let json = out.join("summary.json");
        let text = serde_json::to_string_pretty(&summary).expect("summary serialises");
        write_atomic(&json, format!("{text}\n").as_bytes()).map_err(io_err(&json))?;
        Ok(summary)
    }
}
