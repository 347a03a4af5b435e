//! Case files (design.md section 3): the TOML schema, its documented defaults, `--set`
//! overrides by dotted key, and validation. Every problem is an [`InputError`] naming the file
//! and the key; the command line turns it into exit status 2 before any output is written.

use crate::fem::ElementKind;
use crate::linalg::chebyshev::MAX_DEGREE;
use crate::physics::contact::ContactLaw;
use crate::physics::growth::GrowthLaw;
use crate::physics::material::NeoHookean;
use crate::physics::mechanics::StressForm;
pub use crate::physics::transport::AdvectionForm;
use crate::physics::velocity::VelocityKind;
use crate::render::{RenderField, View};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

/// Bad input: a message for the user, exit status 2.
#[derive(Debug, Clone, PartialEq)]
pub struct InputError(pub String);

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for InputError {}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Case {
    /// Defaults to the file name without extension.
    pub name: String,
    /// The file the case came from, for messages (not a key).
    #[serde(skip)]
    pub file: String,
    pub geometry: Geometry,
    pub mesh: MeshSection,
    pub material: Material,
    pub mechanics: Mechanics,
    pub growth: Growth,
    pub transport: Transport,
    pub time: Time,
    pub solver: Solver,
    pub output: Output,
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum GeometryKind {
    #[default]
    Hemisphere,
    HemiEllipsoid,
    Slab,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Geometry {
    pub kind: GeometryKind,
    /// Ro in mm (shells).
    pub outer_radius: f64,
    /// ri in mm (shells).
    pub inner_radius: f64,
    /// (α, β, γ); default (1, 1, 1) for the hemisphere, (1, 0.75, 1) for the hemi-ellipsoid.
    pub axes: Option<[f64; 3]>,
    /// t_c: the cortex is ρ ≥ (1 − t_c) Ro (the film is the top t_c of a slab).
    pub cortex_fraction: f64,
    /// [Lx, Ly, H] of a slab, mm.
    pub size: [f64; 3],
}

impl Default for Geometry {
    fn default() -> Self {
        Geometry {
            kind: GeometryKind::Hemisphere,
            outer_radius: 20.0,
            inner_radius: 10.0,
            axes: None,
            cortex_fraction: 0.07,
            size: [20.0, 20.0, 10.0],
        }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct MeshSection {
    /// Elements along a cube-face edge (shells; even) or along Lx (slab).
    pub n: u32,
    /// Radial element layers in the cortex; default: elements about as thick as they are wide.
    pub cortex_layers: Option<u32>,
    /// Radial element layers below the cortex; default as for `cortex_layers`.
    pub subcortex_layers: Option<u32>,
    /// Innermost over outermost subcortical layer thickness (1 = uniform).
    pub grading: f64,
}

impl Default for MeshSection {
    fn default() -> Self {
        MeshSection {
            n: 32,
            cortex_layers: None,
            subcortex_layers: None,
            grading: 1.0,
        }
    }
}

/// Lamé parameters, or Young's modulus and Poisson's ratio; default the paper's Table 1.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Material {
    pub lambda: Option<f64>,
    pub mu: Option<f64>,
    #[serde(rename = "E")]
    pub young: Option<f64>,
    pub nu: Option<f64>,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Mechanics {
    pub enabled: bool,
    pub formulation: StressForm,
    /// "q1" (the paper's element) or "fbar" (free of volumetric locking as ν → 0.5).
    pub element: ElementKind,
    /// ξ in Pa·s/mm²: a drag body force −ξ ∂u/∂t (lumped, backward Euler) that carries the
    /// shell through snap-throughs, where no quasi-static equilibrium lies near the last one;
    /// 0 = quasi-static.
    pub damping: f64,
    /// Self-contact of the outer surface (not in the paper): the walls of a fold that meet
    /// press on each other instead of passing through.
    pub contact: Contact,
}

impl Default for Mechanics {
    fn default() -> Self {
        Mechanics {
            enabled: true,
            formulation: StressForm::Consistent,
            element: ElementKind::Q1,
            damping: 0.0,
            contact: Contact::default(),
        }
    }
}

/// `mechanics.contact`: a barrier (or the penalty, by `law`) on each outer node's gap d to each
/// outer triangle within d̂ that it is not a corner of (`physics::contact`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Contact {
    pub enabled: bool,
    /// κ in Pa: the walls press on each other with κ (d̂ − d)/d̂. Default: the material's λ.
    pub stiffness: Option<f64>,
    /// d̂ in mm. Default: a quarter of the mean edge of the reference outer surface.
    pub distance: Option<f64>,
    /// "barrier" (the default): −C_b (d − d̂)² ln(d/d̂), unbounded as d → 0; or "penalty".
    pub law: ContactLaw,
    /// On the shells, each outer node is also held off the surface's reflection in the basal
    /// plane X₁ = 0, a mirror plane (u₁ = 0): the other half of the whole. Default true; the
    /// slab has no mirror plane.
    pub mirror: bool,
}

impl Default for Contact {
    fn default() -> Self {
        Contact {
            enabled: false,
            stiffness: None,
            distance: None,
            law: ContactLaw::default(),
            mirror: true,
        }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Imperfection {
    /// c_cr (or f − 1 under prescribed growth) is raised by up to this fraction at each node.
    pub amplitude: f64,
    /// The seed of the per-node random values: one seed, one run.
    pub seed: u64,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Growth {
    pub law: GrowthLaw,
    /// A step whose f would pass this anywhere is cut; below 2 under the paper law, which is
    /// singular there.
    pub f_max: f64,
    /// Uniform f in the cortex, reached linearly at t_end: f = 1 + (f_p − 1) t / t_end.
    pub prescribed_f: Option<f64>,
    /// Uniform f in the cortex growing at this rate: f = 1 + rate · t.
    pub prescribed_rate: Option<f64>,
    pub imperfection: Option<Imperfection>,
}

impl Default for Growth {
    fn default() -> Self {
        Growth {
            law: GrowthLaw::Paper,
            f_max: 1.9,
            prescribed_f: None,
            prescribed_rate: None,
            imperfection: None,
        }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Transport {
    /// Cells drive the growth: f = max(1, c / c_cr), c_cr = c at t = 0.
    pub enabled: bool,
    /// D, mm²/s.
    #[serde(rename = "D")]
    pub diffusivity: f64,
    pub velocity: VelocityKind,
    /// The migration speed constant, mm/s.
    pub v_c: f64,
    /// Proliferation R, 1/s.
    #[serde(rename = "R")]
    pub reaction: f64,
    /// c held on the inner (ventricular) surface.
    pub c_inner: f64,
    /// c everywhere else at t = 0.
    pub c_initial: f64,
    pub supg: bool,
    pub advection_form: AdvectionForm,
}

impl Default for Transport {
    fn default() -> Self {
        Transport {
            enabled: false,
            diffusivity: 0.1,
            velocity: VelocityKind::None,
            v_c: 0.1,
            reaction: 0.1,
            c_inner: 1.0,
            c_initial: 0.5,
            supg: true,
            advection_form: AdvectionForm::Paper,
        }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Time {
    pub t_end: f64,
    /// First step; default t_end / 10.
    pub dt: Option<f64>,
    /// A run whose step would be cut below this stops as failed; default dt / 1024.
    pub dt_min: Option<f64>,
    /// Default t_end.
    pub dt_max: Option<f64>,
    pub adaptive: bool,
    /// A step that raises f by more than this at any point is cut; default: no cap.
    pub max_growth_increment: Option<f64>,
}

impl Default for Time {
    fn default() -> Self {
        Time {
            t_end: 1.0,
            dt: None,
            dt_min: None,
            dt_max: None,
            adaptive: true,
            max_growth_increment: None,
        }
    }
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum LinearMode {
    /// The backend's best: Krylov on the GPU backend; on the CPU backend direct, or Krylov
    /// where the case names a matrix-free choice or is large enough (`run::AUTO_KRYLOV_DOFS`).
    #[default]
    Auto,
    /// Assembled tangent, sparse factorisation reused as the preconditioner of GMRES.
    Direct,
    /// Matrix-free Krylov on tangent products (`solver.krylov`, `solver.preconditioner`).
    Krylov,
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum Precision {
    #[default]
    F64,
    F32,
    Mixed,
}

/// `solver.krylov`.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum KrylovChoice {
    /// CG for `consistent`, GMRES for `paper`.
    #[default]
    Auto,
    Cg,
    Gmres,
}

/// `solver.preconditioner`.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum PreconditionerChoice {
    #[default]
    Auto,
    Factorization,
    Jacobi,
    BlockJacobi,
    Chebyshev,
    Multigrid,
}

/// `solver.coarse_operator`.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum CoarseChoice {
    /// `galerkin`.
    #[default]
    Auto,
    Galerkin,
    Rediscretised,
}

/// The name a case file gives a choice (its serde name).
fn choice_name<T: Serialize>(choice: &T) -> String {
    match toml::Value::try_from(choice) {
        Ok(toml::Value::String(name)) => name,
        _ => unreachable!("a unit variant serialises as its name"),
    }
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Solver {
    /// Newton stops when ‖r‖ ≤ newton_rtol ‖r₀‖ or ‖r‖ ≤ newton_atol (‖·‖ the 2-norm over free
    /// dofs, in the residual's units N·10⁻⁶ = Pa·mm²).
    pub newton_rtol: f64,
    pub newton_atol: f64,
    pub max_newton: u32,
    pub linear: LinearMode,
    /// Matrix-free Krylov method: `auto` (CG for `consistent`, GMRES for `paper`), `cg`, `gmres`.
    pub krylov: KrylovChoice,
    /// `auto` (the factorisation for `direct`; for `krylov`, `multigrid` where the mesh coarsens
    /// to two levels or more, else `block_jacobi`), `factorization`,
    /// `jacobi` (the tangent's diagonal), `block_jacobi` (its nodal 3 × 3 blocks), `chebyshev`
    /// (a Chebyshev polynomial in the block-Jacobi-scaled tangent, `smoother_*`; on the device for
    /// CG, host vectors for GMRES),
    /// `multigrid` (a geometric V-cycle over the coarsened mesh; under `--backend gpu` with CG
    /// its levels above the coarsest run on the device, host vectors otherwise).
    pub preconditioner: PreconditionerChoice,
    /// Levels of `multigrid`, the case's mesh included; 0 = coarsen down to 4 cells along a
    /// cube-face edge (the slab's x).
    pub multigrid_levels: u32,
    /// `multigrid`'s V-cycle is set up (the coarse levels' states or Galerkin matrices, the
    /// smoothers' blocks and λ_max, the coarsest factor) at every this many linear solves, and
    /// reused between; after a rejected step and at a checkpoint it is set up afresh. 1: at
    /// every Newton iteration. Larger values trade Krylov iterations for set-ups (on the GPU
    /// backend the Galerkin pass runs on the host).
    pub multigrid_setup_every: u32,
    /// The coarser levels' tangents of `multigrid`: `auto` (= `galerkin`), `galerkin` (Pᵀ K P,
    /// element by element: positive definite wherever the finest tangent is, so folds keep the
    /// V-cycle usable; on the GPU backend formed on the host, applied on the device),
    /// `rediscretised` (each level's own element kernels at the injected state; matrix-free).
    pub coarse_operator: CoarseChoice,
    /// The Chebyshev polynomial of `chebyshev` and of the multigrid smoother: its degree (it
    /// applies the tangent degree − 1 times) and the interval [λ_max / range, λ_max] of the
    /// block-Jacobi-scaled tangent it damps. 0: from the material, range 20 (λ + 2μ)/μ (70 at
    /// ν = 0.3, 1020 at ν = 0.49) and degree 4 (range / 30)^(1/4), rounded (5 and 10).
    pub smoother_degree: u32,
    pub smoother_range: f64,
    pub precision: Precision,
    /// On the `consistent` form, a line-search trial with α ≥ ½ that is rejected is retried with
    /// the cortex's nodes relaxed (their energy minimised with the other nodes held at the
    /// trial) before α halves: nonlinear elimination of the cortex, for snap-throughs
    /// (`solve::relaxation`). Off: each rejected trial only halves α.
    pub relax_cortex: bool,
}

impl Solver {
    /// Whether `krylov` or `preconditioner` names a matrix-free choice.
    pub fn names_matrix_free(&self) -> bool {
        use PreconditionerChoice::*;
        self.krylov != KrylovChoice::Auto
            || matches!(
                self.preconditioner,
                Jacobi | BlockJacobi | Chebyshev | Multigrid
            )
    }
}

impl Default for Solver {
    fn default() -> Self {
        Solver {
            newton_rtol: 1e-10,
            newton_atol: 1e-7,
            max_newton: 25,
            linear: LinearMode::Auto,
            krylov: KrylovChoice::Auto,
            preconditioner: PreconditionerChoice::Auto,
            multigrid_levels: 0,
            multigrid_setup_every: 1,
            coarse_operator: CoarseChoice::Auto,
            smoother_degree: 0,
            smoother_range: 0.0,
            precision: Precision::F64,
            relax_cortex: false,
        }
    }
}

/// Fields `fields.pvd` can hold.
pub const FIELD_NAMES: [&str; 6] = ["u", "c", "f", "Jg", "det_Fe", "region"];

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Output {
    /// Write fields every this many steps (the last step is always written).
    pub every: u32,
    pub fields: Vec<String>,
    /// Write `checkpoint.json` every this many steps, for `sulcus run --resume`; 0: never.
    pub checkpoint_every: u32,
    /// Within a step, write `checkpoint.json` every this many Newton iterations as well (the
    /// iterate, to go on from): a snap-through at paper resolution runs for hours; 0: never.
    pub checkpoint_newton_every: u32,
    /// Render PNGs of the outer surface every this many steps; 0: the final state only (which
    /// is always rendered).
    pub render_every: u32,
    /// The field the renders are coloured by.
    pub render_field: RenderField,
    pub render_views: Vec<View>,
    /// Width and height of each render in pixels.
    pub render_size: u32,
    /// Where the wavelength is measured: the cut's coordinate along e₁ on the shells (e₂ on
    /// the slab); unset: through the deepest point of the surface, as the paper measures.
    pub wavelength_cut: Option<f64>,
}

impl Default for Output {
    fn default() -> Self {
        Output {
            every: 1,
            fields: FIELD_NAMES.iter().map(|s| s.to_string()).collect(),
            checkpoint_every: 0,
            checkpoint_newton_every: 0,
            render_every: 0,
            render_field: RenderField::Auto,
            render_views: View::ALL.to_vec(),
            render_size: 800,
            wavelength_cut: None,
        }
    }
}

impl Case {
    /// Reads, overrides, deserialises and validates a case file; fills every derived default.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Case, InputError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| InputError(format!("{file}: cannot read the case file: {e}")))?;
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        Self::from_toml(&text, &file, &stem, overrides)
    }

    /// As [`Case::load`] from text; `file` names the source in messages.
    pub fn from_toml(
        text: &str,
        file: &str,
        default_name: &str,
        overrides: &[String],
    ) -> Result<Case, InputError> {
        let mut table: toml::Table = text
            .parse()
            .map_err(|e| InputError(format!("{file}: invalid TOML: {e}")))?;
        for o in overrides {
            apply_override(&mut table, o).map_err(|m| InputError(format!("--set {o}: {m}")))?;
        }
        let mut case: Case =
            serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(|e| {
                let path = e.path().to_string();
                let key = if path == "." {
                    String::new()
                } else {
                    format!("key `{path}`: ")
                };
                // toml repeats the path on a line of its own ("in `mesh.n`"); the key is named already.
                let inner = e.inner().to_string();
                let message = inner.split("\nin `").next().unwrap_or_default().trim_end();
                InputError(format!("{file}: {key}{message}"))
            })?;
        if case.name.is_empty() {
            case.name = default_name.to_string();
        }
        case.file = file.to_string();
        case.validate()
            .map_err(|m| InputError(format!("{file}: {m}")))?;
        Ok(case)
    }

    /// The material's Lamé parameters (validated).
    pub fn neo_hookean(&self) -> NeoHookean {
        let m = &self.material;
        match (m.young, m.nu) {
            (Some(e), Some(nu)) => NeoHookean::from_young_poisson(e, nu),
            _ => NeoHookean {
                lambda: m.lambda.unwrap_or(8.2e4),
                mu: m.mu.unwrap_or(1.67e3),
            },
        }
    }

    pub fn axes(&self) -> [f64; 3] {
        self.geometry.axes.unwrap_or(match self.geometry.kind {
            GeometryKind::HemiEllipsoid => [1.0, 0.75, 1.0],
            _ => [1.0, 1.0, 1.0],
        })
    }

    /// Checks every bound and fills the derived defaults (layers, dt, dt_min, dt_max).
    fn validate(&mut self) -> Result<(), String> {
        self.validate_geometry()?;
        self.validate_mesh()?;
        self.validate_material()?;
        self.validate_growth_and_transport()?;
        self.validate_time()?;
        self.validate_solver()?;
        self.validate_output()?;
        Ok(())
    }

    /// The geometry keys.
    fn validate_geometry(&self) -> Result<(), String> {
        let g = &self.geometry;
        match g.kind {
            GeometryKind::Hemisphere | GeometryKind::HemiEllipsoid => {
                positive("geometry.outer_radius", g.outer_radius)?;
                positive("geometry.inner_radius", g.inner_radius)?;
                if g.inner_radius >= g.outer_radius {
                    return Err(format!(
                        "key `geometry.inner_radius` = {} must be less than `geometry.outer_radius` = {}",
                        g.inner_radius, g.outer_radius
                    ));
                }
            }
            GeometryKind::Slab => {
                for (i, &s) in g.size.iter().enumerate() {
                    positive(&format!("geometry.size[{i}]"), s)?;
                }
            }
        }
        if !(g.cortex_fraction > 0.0 && g.cortex_fraction < 1.0) {
            return Err(format!(
                "key `geometry.cortex_fraction` = {} must lie in (0, 1)",
                g.cortex_fraction
            ));
        }
        if let Some(axes) = g.axes {
            for (i, &a) in axes.iter().enumerate() {
                positive(&format!("geometry.axes[{i}]"), a)?;
            }
            if g.kind == GeometryKind::Hemisphere && axes != [1.0, 1.0, 1.0] {
                return Err("key `geometry.axes` must be [1, 1, 1] for kind = \"hemisphere\"; use kind = \"hemi_ellipsoid\"".into());
            }
        }
        if g.kind != GeometryKind::Slab
            && g.inner_radius >= (1.0 - g.cortex_fraction) * g.outer_radius
        {
            return Err(format!(
                "key `geometry.cortex_fraction` = {}: the cortex would reach the inner surface (inner_radius = {}, outer_radius = {})",
                g.cortex_fraction, g.inner_radius, g.outer_radius
            ));
        }
        Ok(())
    }

    /// The mesh keys, and the default layers: elements about as thick as the outer surface's element width.
    fn validate_mesh(&mut self) -> Result<(), String> {
        let g = &self.geometry;
        let m = &mut self.mesh;
        if m.n == 0 {
            return Err("key `mesh.n` = 0 must be at least 2".into());
        }
        if g.kind != GeometryKind::Slab && !m.n.is_multiple_of(2) {
            return Err(format!(
                "key `mesh.n` = {} must be even for a shell (the pole is a node)",
                m.n
            ));
        }
        for (key, v) in [
            ("mesh.cortex_layers", m.cortex_layers),
            ("mesh.subcortex_layers", m.subcortex_layers),
        ] {
            if v == Some(0) {
                return Err(format!("key `{key}` = 0 must be at least 1"));
            }
        }
        positive("mesh.grading", m.grading)?;
        // Default layers: elements about as thick as the outer surface's element width h.
        let (h, film, below) = match g.kind {
            GeometryKind::Slab => {
                let height = g.size[2];
                (
                    g.size[0] / m.n as f64,
                    g.cortex_fraction * height,
                    (1.0 - g.cortex_fraction) * height,
                )
            }
            _ => (
                g.outer_radius * std::f64::consts::FRAC_PI_2 / m.n as f64,
                g.cortex_fraction * g.outer_radius,
                (1.0 - g.cortex_fraction) * g.outer_radius - g.inner_radius,
            ),
        };
        let layers = |len: f64| ((len / h).round() as u32).max(1);
        m.cortex_layers.get_or_insert(layers(film));
        m.subcortex_layers.get_or_insert(layers(below));
        Ok(())
    }

    /// The material keys.
    fn validate_material(&self) -> Result<(), String> {
        let mat = &self.material;
        if mat.young.is_some() != mat.nu.is_some() {
            return Err(
                "keys `material.E` and `material.nu` go together: give both, or neither".into(),
            );
        }
        if mat.young.is_some() && (mat.lambda.is_some() || mat.mu.is_some()) {
            return Err("give the material as `material.lambda` and `material.mu`, or as `material.E` and `material.nu`, not both".into());
        }
        if let Some(nu) = mat.nu {
            if !(nu > -1.0 && nu < 0.5) {
                return Err(format!("key `material.nu` = {nu} must lie in (−1, 0.5)"));
            }
            positive("material.E", mat.young.unwrap())?;
        }
        let nh = self.neo_hookean();
        if !(nh.mu > 0.0 && nh.mu.is_finite()) {
            return Err(format!("key `material.mu` = {} must be positive", nh.mu));
        }
        if !nh.lambda.is_finite() || 3.0 * nh.lambda + 2.0 * nh.mu <= 0.0 {
            return Err(format!(
                "key `material.lambda` = {}: the bulk modulus λ + 2μ/3 must be positive (ν > −1)",
                nh.lambda
            ));
        }
        Ok(())
    }

    /// The growth, transport and mechanics keys.
    fn validate_growth_and_transport(&self) -> Result<(), String> {
        let g = &self.geometry;
        let gr = &self.growth;
        if gr.law == GrowthLaw::Paper && !(gr.f_max > 1.0 && gr.f_max < 2.0) {
            return Err(format!(
                "key `growth.f_max` = {} must lie in (1, 2): the paper law g = 1/(2 − f) is singular at f = 2",
                gr.f_max
            ));
        }
        if !(gr.f_max > 1.0 && gr.f_max.is_finite()) {
            return Err(format!(
                "key `growth.f_max` = {} must be a number above 1",
                gr.f_max
            ));
        }
        if gr.prescribed_f.is_some() && gr.prescribed_rate.is_some() {
            return Err("keys `growth.prescribed_f` and `growth.prescribed_rate` exclude each other: give one".into());
        }
        if let Some(f) = gr.prescribed_f
            && !(1.0..gr.f_max).contains(&f)
        {
            return Err(format!(
                "key `growth.prescribed_f` = {f} must lie in [1, growth.f_max = {})",
                gr.f_max
            ));
        }
        if let Some(r) = gr.prescribed_rate
            && !(r.is_finite() && r >= 0.0)
        {
            return Err(format!(
                "key `growth.prescribed_rate` = {r} must be non-negative"
            ));
        }
        if let Some(imp) = &gr.imperfection
            && !(imp.amplitude >= 0.0 && imp.amplitude < 1.0)
        {
            return Err(format!(
                "key `growth.imperfection.amplitude` = {} must lie in [0, 1)",
                imp.amplitude
            ));
        }
        let prescribed = gr.prescribed_f.is_some() || gr.prescribed_rate.is_some();
        let tr = &self.transport;
        if tr.enabled {
            if prescribed {
                return Err("`transport.enabled` = true drives growth by the cells: remove `growth.prescribed_f` / `growth.prescribed_rate`, or turn transport off".into());
            }
            for (key, v) in [("transport.D", tr.diffusivity), ("transport.v_c", tr.v_c)] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(format!("key `{key}` = {v} must be non-negative"));
                }
            }
            if !tr.reaction.is_finite() {
                return Err(format!(
                    "key `transport.R` = {} must be finite",
                    tr.reaction
                ));
            }
            positive("transport.c_initial", tr.c_initial)?;
            positive("transport.c_inner", tr.c_inner)?;
            if g.kind == GeometryKind::Slab && tr.velocity != VelocityKind::None {
                return Err("key `transport.velocity`: the radial and normal fields need a shell geometry; use \"none\" on a slab".into());
            }
        }
        let damping = self.mechanics.damping;
        if !(damping.is_finite() && damping >= 0.0) {
            return Err(format!(
                "key `mechanics.damping` = {damping} must be non-negative"
            ));
        }
        let contact = &self.mechanics.contact;
        for (key, value) in [
            ("mechanics.contact.stiffness", contact.stiffness),
            ("mechanics.contact.distance", contact.distance),
        ] {
            if let Some(v) = value {
                positive(key, v)?;
            }
        }
        if !self.mechanics.enabled && !tr.enabled {
            return Err("key `mechanics.enabled` = false with transport off leaves nothing to solve: enable `transport.enabled`".into());
        }
        Ok(())
    }

    /// The time keys, and the default steps: dt = t_end/10, dt_max = t_end, dt_min = dt/1024.
    fn validate_time(&mut self) -> Result<(), String> {
        let t = &mut self.time;
        positive("time.t_end", t.t_end)?;
        let dt = *t.dt.get_or_insert(t.t_end / 10.0);
        positive("time.dt", dt)?;
        let dt_max = *t.dt_max.get_or_insert(t.t_end);
        positive("time.dt_max", dt_max)?;
        let dt_min = *t.dt_min.get_or_insert(dt / 1024.0);
        positive("time.dt_min", dt_min)?;
        if dt_min > dt || dt > dt_max {
            return Err(format!(
                "keys `time.dt_min` = {dt_min}, `time.dt` = {dt}, `time.dt_max` = {dt_max} must satisfy dt_min ≤ dt ≤ dt_max"
            ));
        }
        if let Some(cap) = t.max_growth_increment {
            positive("time.max_growth_increment", cap)?;
        }
        Ok(())
    }

    /// The solver keys.
    fn validate_solver(&self) -> Result<(), String> {
        let s = &self.solver;
        positive("solver.newton_rtol", s.newton_rtol)?;
        if s.newton_atol.is_nan() || s.newton_atol < 0.0 {
            return Err(format!(
                "key `solver.newton_atol` = {} must be non-negative",
                s.newton_atol
            ));
        }
        if s.max_newton == 0 {
            return Err("key `solver.max_newton` = 0 must be at least 1".into());
        }
        if s.precision != Precision::F64 {
            return Err(
                "key `solver.precision`: only \"f64\" is implemented (f32 and mixed are not yet)"
                    .into(),
            );
        }
        if s.linear == LinearMode::Direct && s.names_matrix_free() {
            return Err(format!(
                "keys `solver.krylov` = \"{}\" and `solver.preconditioner` = \"{}\" choose a matrix-free solve, but `solver.linear` = \"direct\": set solver.linear = \"krylov\"",
                choice_name(&s.krylov),
                choice_name(&s.preconditioner)
            ));
        }
        if !(s.smoother_range == 0.0 || s.smoother_range > 1.0 && s.smoother_range.is_finite()) {
            return Err(format!(
                "key `solver.smoother_range` = {} must be 0 (from the material) or a number above 1 (the interval is [λ_max / range, λ_max])",
                s.smoother_range
            ));
        }
        if s.smoother_degree as usize > MAX_DEGREE {
            return Err(format!(
                "key `solver.smoother_degree` = {} must lie in 1..={MAX_DEGREE} (0: from the material)",
                s.smoother_degree
            ));
        }
        if s.multigrid_setup_every == 0 {
            return Err(
                "key `solver.multigrid_setup_every` = 0 must be at least 1 (1: a set-up at every Newton iteration)".into(),
            );
        }
        if s.multigrid_levels == 1 {
            return Err("key `solver.multigrid_levels` = 1: a V-cycle needs at least 2 levels (0 = as many as the mesh allows)".into());
        }
        if s.linear == LinearMode::Krylov && s.preconditioner == PreconditionerChoice::Factorization
        {
            return Err("key `solver.preconditioner` = \"factorization\" needs an assembled tangent: use solver.linear = \"direct\", or \"jacobi\" / \"block_jacobi\"".into());
        }
        if s.krylov == KrylovChoice::Cg && self.mechanics.formulation == StressForm::Paper {
            return Err("key `solver.krylov` = \"cg\" needs a symmetric tangent, and `mechanics.formulation` = \"paper\" is not: use \"gmres\"".into());
        }
        if s.relax_cortex && self.mechanics.formulation == StressForm::Paper {
            return Err("key `solver.relax_cortex` = true minimises the energy over the cortex, and `mechanics.formulation` = \"paper\" has none: use \"consistent\" or relax_cortex = false".into());
        }
        Ok(())
    }

    /// The output keys and the name.
    fn validate_output(&self) -> Result<(), String> {
        let o = &self.output;
        if o.every == 0 {
            return Err("key `output.every` = 0 must be at least 1".into());
        }
        if !(64..=4096).contains(&o.render_size) {
            return Err(format!(
                "key `output.render_size` = {} must lie in 64..=4096 (pixels)",
                o.render_size
            ));
        }
        if o.render_views.is_empty() {
            return Err("key `output.render_views` must name at least one view".into());
        }
        if let Some(x) = o.wavelength_cut.filter(|x| !x.is_finite()) {
            return Err(format!(
                "key `output.wavelength_cut` = {x} must be a number"
            ));
        }
        for f in &o.fields {
            if !FIELD_NAMES.contains(&f.as_str()) {
                return Err(format!(
                    "key `output.fields`: unknown field \"{f}\", expected one of {}",
                    FIELD_NAMES.join(", ")
                ));
            }
        }
        if self.name.is_empty() || self.name.contains(['/', '\\']) {
            return Err(format!(
                "key `name` = \"{}\" must be a non-empty name without path separators",
                self.name
            ));
        }
        Ok(())
    }
}

/// Ok where `v` is a positive finite number, else the error naming `key`.
fn positive(key: &str, v: f64) -> Result<(), String> {
    if v > 0.0 && v.is_finite() {
        Ok(())
    } else {
        Err(format!("key `{key}` = {v} must be a positive number"))
    }
}

/// Applies `KEY=VALUE` to the table, KEY a dotted path; VALUE is read as TOML, or else as a string.
fn apply_override(table: &mut toml::Table, assignment: &str) -> Result<(), String> {
    let (key, raw) = assignment
        .split_once('=')
        .ok_or_else(|| "expected KEY=VALUE with a dotted key, e.g. mesh.n=8".to_string())?;
    let key = key.trim();
    let raw = raw.trim();
    let value = format!("v = {raw}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_string()));
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(format!("`{key}` is not a dotted key"));
    }
    let mut current = table;
    for (i, part) in parts[..parts.len() - 1].iter().enumerate() {
        let entry = current
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        current = entry
            .as_table_mut()
            .ok_or_else(|| format!("`{}` is not a table", parts[..=i].join(".")))?;
    }
    current.insert(parts[parts.len() - 1].to_string(), value);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_filled_and_overrides_reach_nested_keys() {
        let c = Case::from_toml(
            "",
            "x.toml",
            "x",
            &["mesh.n=8".into(), "growth.law=linear".into()],
        )
        .unwrap();
        assert_eq!(c.name, "x");
        assert_eq!(c.mesh.n, 8);
        assert_eq!(c.growth.law, GrowthLaw::Linear);
        assert_eq!(c.time.dt, Some(0.1));
        assert_eq!(c.time.dt_min, Some(0.1 / 1024.0));
        assert_eq!(c.mesh.cortex_layers, Some(1));
        let nh = c.neo_hookean();
        assert_eq!((nh.lambda, nh.mu), (8.2e4, 1.67e3));
    }

    #[test]
    fn young_and_poisson_give_lame_parameters() {
        let c = Case::from_toml("[material]\nE = 1000.0\nnu = 0.25\n", "m.toml", "m", &[]).unwrap();
        let nh = c.neo_hookean();
        assert!((nh.poisson_ratio() - 0.25).abs() < 1e-14);
        assert!((nh.mu - 400.0).abs() < 1e-12);
    }

    #[test]
    fn messages_name_the_file_and_the_dotted_key() {
        let e = Case::from_toml("[time]\nt_end = \"long\"\n", "case.toml", "c", &[]).unwrap_err();
        assert!(
            e.0.contains("case.toml") && e.0.contains("time.t_end"),
            "{e}"
        );
        let e = Case::from_toml("", "case.toml", "c", &["solver.max_newton=0".into()]).unwrap_err();
        assert!(e.0.contains("solver.max_newton"), "{e}");
        let every = ["solver.multigrid_setup_every=0".into()];
        let e = Case::from_toml("", "case.toml", "c", &every).unwrap_err();
        assert!(e.0.contains("solver.multigrid_setup_every"), "{e}");
        let relaxed = [
            "solver.relax_cortex=true".into(),
            "mechanics.formulation=\"paper\"".into(),
        ];
        let e = Case::from_toml("", "case.toml", "c", &relaxed).unwrap_err();
        assert!(e.0.contains("solver.relax_cortex"), "{e}");
        let law = ["mechanics.contact.law=\"wall\"".into()];
        let e = Case::from_toml("", "case.toml", "c", &law).unwrap_err();
        assert!(
            e.0.contains("mechanics.contact.law") && e.0.contains("barrier"),
            "{e}"
        );
        let law = ["mechanics.contact.law=\"penalty\"".into()];
        let case = Case::from_toml("", "case.toml", "c", &law).unwrap();
        assert_eq!(case.mechanics.contact.law, ContactLaw::Penalty);
        let case = Case::from_toml("", "case.toml", "c", &[]).unwrap();
        assert_eq!(case.mechanics.contact.law, ContactLaw::Barrier);
        assert!(case.mechanics.contact.mirror);
        let mirror = ["mechanics.contact.mirror=false".into()];
        let case = Case::from_toml("", "case.toml", "c", &mirror).unwrap();
        assert!(!case.mechanics.contact.mirror);
    }
}
