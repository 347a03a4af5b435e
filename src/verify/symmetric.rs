//! The spherically symmetric growth benchmark: the hemispherical shell ri = 10 ≤ R ≤ Ro = 20
//! with its cortex R ≥ 18 grown in-plane by the paper law at f = 1.1, u = 0 on the inner
//! surface, u₁ = 0 on the basal plane. The exact solution is radial (`radial`); the 3D solve is
//! measured against it in the pole displacement, the energy and the L2 norm of u.

use super::Mode;
use super::radial::{Form, RadialProblem, RadialSolution};
use crate::backend::cpu::CpuBackend;
use crate::backend::gpu::{Gpu, GpuBackend};
use crate::backend::{Backend, MechanicsProblem};
use crate::fem::ElementKind;
use crate::fem::dofs::DIM;
use crate::fem::hex::{self, NODES};
use crate::mesh::shell::{ShellSpec, hemi_ellipsoid_shell};
use crate::physics::growth::{GrowthLaw, growth_stretch};
use crate::physics::material::NeoHookean;
use crate::physics::mechanics::StressForm;
use crate::solve::linear::LinearSolver;
use crate::solve::newton::{self, NewtonSettings};
use glam::DVec3;
use std::time::Instant;

/// The growth factor of the benchmark, in the cortex.
pub const F: f64 = 1.1;
/// Shear modulus of the paper's Table 1; λ follows from ν.
pub const MU: f64 = 1.67e3;
/// The paper's λ (ν ≈ 0.49).
pub const PAPER_LAMBDA: f64 = 8.2e4;

/// A mesh of the benchmark: n cells along a cube-face edge, n/4 cortical and n/2 subcortical
/// layers, so every refinement refines every direction alike.
pub fn shell(n: usize) -> ShellSpec {
    assert!(
        n.is_multiple_of(4),
        "the benchmark meshes take n in steps of 4"
    );
    ShellSpec {
        outer_radius: 20.0,
        inner_radius: 10.0,
        axes: [1.0; 3],
        cortex_fraction: 0.1,
        n,
        cortex_layers: n / 4,
        subcortex_layers: n / 2,
        grading: 1.0,
    }
}

/// λ for Poisson's ratio ν at the benchmark's μ.
pub fn lambda_for(nu: f64) -> f64 {
    2.0 * MU * nu / (1.0 - 2.0 * nu)
}

/// One configuration of the benchmark.
#[derive(Clone, Copy, Debug)]
pub struct Setup {
    pub n: usize,
    pub lambda: f64,
    pub form: StressForm,
    pub element: ElementKind,
    pub newton_rtol: f64,
}

impl Setup {
    fn material(&self) -> NeoHookean {
        NeoHookean {
            lambda: self.lambda,
            mu: MU,
        }
    }

    pub fn reference(&self) -> RadialSolution {
        RadialProblem {
            lambda: self.lambda,
            mu: MU,
            ri: 10.0,
            ro: 20.0,
            rc: 18.0,
            g: growth_stretch(GrowthLaw::Paper, F),
            form: match self.form {
                StressForm::Consistent => Form::Consistent,
                StressForm::Paper => Form::Paper,
            },
        }
        .solve()
    }
}

/// The 3D solve of one setup, measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Measured {
    pub n_free_dofs: usize,
    /// u₁ at the outer pole and the energy.
    pub u_pole: f64,
    pub energy: f64,
    /// Relative errors against the 1D reference.
    pub pole_error: f64,
    pub energy_error: f64,
    pub l2_error: f64,
    pub newton_iterations: usize,
    pub krylov_iterations: usize,
    /// Mesh, set-up and solve.
    pub wall_seconds: f64,
}

/// Solves `setup` in `mode` and measures it against `reference`; Err(reason) where the solve
/// fails (the reason goes into the report).
pub fn solve(
    setup: &Setup,
    mode: Mode,
    gpu: Option<&Gpu>,
    reference: &RadialSolution,
) -> Result<Measured, String> {
    let start = Instant::now();
    let mesh = hemi_ellipsoid_shell(&shell(setup.n));
    let mut problem =
        MechanicsProblem::with_standard_constraints(mesh, setup.material(), setup.form)
            .map_err(|e| e.to_string())?;
    problem.element = setup.element;
    let g = problem.uniform_cortex_stretch(growth_stretch(GrowthLaw::Paper, F));
    let mut backend: Box<dyn Backend> = match mode {
        Mode::CpuDirect | Mode::CpuKrylov => Box::new(CpuBackend::new(problem)),
        Mode::Gpu => {
            let gpu = gpu.ok_or("no GPU")?.clone();
            Box::new(GpuBackend::new_on(gpu, problem).map_err(|e| e.to_string())?)
        }
    };
    backend.set_growth_stretch(&g);
    let mut linear = match mode {
        Mode::CpuDirect => LinearSolver::direct(backend.problem()),
        Mode::CpuKrylov | Mode::Gpu => LinearSolver::matrix_free(backend.problem()),
    };
    let mut u = vec![0.0; backend.problem().dofs.n_free()];
    let settings = NewtonSettings {
        rtol: setup.newton_rtol,
        atol: 0.0,
        max_iterations: 40,
        restart_every: 0,
        relax_cortex: false,
    };
    let stats = newton::solve(backend.as_mut(), &mut linear, &mut u, &settings)
        .map_err(|e| e.to_string())?;
    let energy = backend.energy(&u).map_err(|e| e.to_string())?;
    let wall_seconds = start.elapsed().as_secs_f64();

    let problem = backend.problem();
    let mut full = vec![0.0; problem.dofs.n_dofs()];
    problem.dofs.expand(&u, &mut full);
    let exact_pole = reference.outer_displacement();
    let u_pole = full[DIM * problem.mesh.pole];
    let pole_error = (u_pole - exact_pole).abs() / exact_pole.abs();
    let energy_error = (energy - reference.energy).abs() / reference.energy.abs();
    Ok(Measured {
        n_free_dofs: problem.dofs.n_free(),
        u_pole,
        energy,
        pole_error,
        energy_error,
        l2_error: relative_l2_error(problem, &full, reference),
        newton_iterations: stats.iterations,
        krylov_iterations: stats.krylov_iterations,
        wall_seconds,
    })
}

/// ‖u_h − u*‖ / ‖u*‖ in L2(Ω0) by the mesh's Gauss rule, u* = u(R) X/R radial.
pub fn relative_l2_error(problem: &MechanicsProblem, u: &[f64], exact: &RadialSolution) -> f64 {
    let shape = hex::gauss_points().map(hex::shape_values);
    let (mut error, mut norm) = (0.0, 0.0);
    for (e, nodes) in problem.mesh.elements.iter().enumerate() {
        for (q, qp) in problem.geometry.element(e).iter().enumerate() {
            let uh = (0..NODES).fold(DVec3::ZERO, |s, a| {
                let i = DIM * nodes[a] as usize;
                s + shape[q][a] * DVec3::from_slice(&u[i..i + DIM])
            });
            let r = qp.x.length();
            let us = exact.displacement(r) * qp.x / r;
            error += (uh - us).length_squared() * qp.dv;
            norm += us.length_squared() * qp.dv;
        }
    }
    (error / norm).sqrt()
}
