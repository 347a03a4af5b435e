//! summary.json (design.md section 3): the keys users' scripts read.

use crate::morphometrics::Morphometrics;
use crate::solve::newton::NewtonSeconds;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Summary {
    pub case: String,
    /// "completed" or "failed: <reason>".
    pub status: String,
    pub backend: String,
    pub adapter: String,
    pub precision: String,
    pub n_nodes: usize,
    pub n_elements: usize,
    /// Unknowns of every field the run solves: 3 per node for the mechanics, 1 for the cells.
    pub n_dofs: usize,
    /// Free (unconstrained) dofs: the size of the systems solved, summed over the fields.
    pub n_free_dofs: usize,
    pub steps: usize,
    pub t_final: f64,
    pub wall_seconds: f64,
    /// Where `wall_seconds` went, by phase.
    pub phase_seconds: PhaseSeconds,
    pub newton_iterations: usize,
    pub krylov_iterations: usize,
    /// Of `newton_iterations`, those taken with the cortex relaxed (`solver.relax_cortex`;
    /// 0 with it off). A step resumed within, from a checkpoint written before sulcus kept
    /// them, counts those since its restart point (and so does the next field).
    pub relaxed_newton_iterations: usize,
    /// Of `krylov_iterations`, those of the cortex relaxation's masked solves (CG over the
    /// cortex's unknowns, without the V-cycle): what is left is the Newton steps' own.
    pub relaxation_krylov_iterations: usize,
    /// The mechanics' linear solver: "direct", "krylov (cg, multigrid over 3 levels, galerkin,
    /// degree 10 over [λ_max/1022, λ_max])", …; "none" without mechanics.
    pub linear_solver: String,
    /// Sparse factorisations: of the mechanics tangent and of the transport operator.
    pub factorizations: usize,
    /// How the transport's steps are solved: "sparse LU, reused across steps", "GMRES with
    /// Jacobi", "GMRES with Jacobi, the step's element matrices kept" or "…, matrix-free" (the
    /// GPU's), "pointwise"; null without transport.
    pub transport_solver: Option<String>,
    /// GMRES iterations of the transport's Jacobi-preconditioned steps in this run (the GPU's,
    /// and the CPU's on large meshes; 0 where its steps are factored); null without transport.
    pub transport_krylov_iterations: Option<usize>,
    pub energy: f64,
    /// Displacement of the outer pole node (α Ro, 0, 0).
    pub u_pole: [f64; 3],
    /// Cell concentration at the pole; null where transport does not run.
    pub c_pole: Option<f64>,
    pub max_displacement: f64,
    pub max_f: f64,
    /// ∫ c dv over the deformed shell; null where transport does not run.
    pub cell_mass: Option<f64>,
    /// Deformed over reference area of the outer surface.
    pub outer_area_ratio: f64,
    /// RMS and range (max − min) of the outer nodes' normal displacement about its mean.
    pub outer_normal_displacement_rms: f64,
    pub outer_normal_displacement_range: f64,
    pub step_cuts: usize,
    /// gyrification_index, sulcal_depth_mean, sulcal_depth_max, wavelength, wavelength_crests,
    /// wavelength_cut, fold_onset of the final state (`morphometrics`); absent where its hull
    /// could not be built.
    #[serde(flatten)]
    pub morphometrics: Option<Morphometrics>,
    /// Node–triangle pairs within d̂ at the final state (`mechanics.contact`); null with
    /// contact off.
    pub contact_pairs: Option<usize>,
    /// Bytes the host wrote to the GPU and read back from it in this run (since its resume,
    /// for a resumed one): mechanics and transport, buffers made included. On a discrete
    /// device they cross the bus. Null on the CPU backend.
    pub device_bytes_uploaded: Option<u64>,
    pub device_bytes_read_back: Option<u64>,
    /// The PNGs of the final state, relative to the output folder.
    pub renders: Vec<String>,
}

/// Wall seconds of a run (since its resume, for a resumed one, as `wall_seconds`), or of one
/// step (energy.csv), by phase. On the GPU backend every phase waits for the device's results,
/// so each holds its device time too.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct PhaseSeconds {
    /// The cell transport's steps.
    pub transport: f64,
    /// Forming the Newton systems' preconditioners: assembled tangents and their
    /// factorisations, Chebyshev's λ_max, the multigrid levels (Galerkin products and coarse
    /// factorisations included).
    pub preconditioner_setup: f64,
    /// The rest of the Newton systems' solves: their Krylov iterations.
    pub krylov: f64,
    /// Newton's line searches: trial residuals and energies, the cortex relaxation's masked
    /// solves, fallback directions.
    pub line_search: f64,
    /// All the rest: start-up (mesh, backend, shader compilation), the residual and energy at
    /// each Newton solve's start, morphometrics, checkpoints and outputs.
    pub other: f64,
}

impl PhaseSeconds {
    /// The solvers' phases alone, as their clocks sum them: the transport's and Newton's.
    pub fn timed(transport: f64, newton: NewtonSeconds) -> Self {
        PhaseSeconds {
            transport,
            preconditioner_setup: newton.preconditioner_setup,
            krylov: newton.krylov,
            line_search: newton.line_search,
            other: 0.0,
        }
    }

    /// These phases as parts of `wall_seconds`: what the solvers did not time is `other`.
    pub fn of_wall(self, wall_seconds: f64) -> Self {
        let timed = self.transport + self.preconditioner_setup + self.krylov + self.line_search;
        PhaseSeconds {
            other: (wall_seconds - timed).max(0.0),
            ..self
        }
    }

    /// Phase by phase, `self` + `sign` · `b`.
    fn combined(self, sign: f64, b: Self) -> Self {
        PhaseSeconds {
            transport: self.transport + sign * b.transport,
            preconditioner_setup: self.preconditioner_setup + sign * b.preconditioner_setup,
            krylov: self.krylov + sign * b.krylov,
            line_search: self.line_search + sign * b.line_search,
            other: self.other + sign * b.other,
        }
    }
}

impl std::ops::Add for PhaseSeconds {
    type Output = Self;
    fn add(self, b: Self) -> Self {
        self.combined(1.0, b)
    }
}

impl std::ops::Sub for PhaseSeconds {
    type Output = Self;
    fn sub(self, b: Self) -> Self {
        self.combined(-1.0, b)
    }
}
