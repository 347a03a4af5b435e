//! Transport problems with known answers on boxes: the manufactured solution
//! c* = eˣ sin(πy) cos(πz/2) of the steady advection–diffusion–reaction equation on the unit
//! cube (c = c* on the whole boundary, the source chosen so that c* solves it), and the steady
//! boundary layer of 1D advection–diffusion across [0, 1] at a chosen cell Péclet number.

use super::Mode;
use crate::backend::cpu::transport::CpuTransport;
use crate::backend::gpu::{Gpu, transport::GpuTransport};
use crate::backend::transport::Transport;
use crate::backend::transport::TransportProblem;
use crate::fem::dofs::DofMap;
use crate::fem::geometry::ReferenceGeometry;
use crate::fem::hex::{self, NODES};
use crate::mesh::Mesh;
use crate::mesh::slab::{SlabSpec, slab};
use crate::physics::transport::{AdvectionForm, TransportCoefficients};
use glam::DVec3;
use std::f64::consts::PI;
use std::sync::Arc;
use std::time::Instant;

/// The box [0, a] × [0, b] × [0, c] with nx × ny × nz cells (nz even).
pub fn unit_box(nx: usize, ny: usize, nz: usize, size: [f64; 3]) -> Mesh {
    slab(&SlabSpec {
        size,
        film_fraction: 0.5,
        nx,
        ny,
        film_layers: nz / 2,
        substrate_layers: nz / 2,
    })
}

/// A transport problem on `mesh` with c prescribed where `dirichlet` says so, v and R nodal.
pub fn transport_problem(
    mesh: Mesh,
    dirichlet: impl Fn(DVec3) -> Option<f64>,
    coefficients: TransportCoefficients,
    velocity: impl Fn(DVec3) -> DVec3,
    reaction: impl Fn(DVec3) -> f64,
) -> Result<TransportProblem, String> {
    let constraints: Vec<(usize, f64)> = (mesh.nodes.iter().enumerate())
        .filter_map(|(n, &x)| dirichlet(x).map(|c| (n, c)))
        .collect();
    let dofs = DofMap::with_components(1, mesh.n_nodes(), constraints);
    let velocity = mesh.nodes.iter().map(|&x| velocity(x)).collect();
    let reaction = mesh.nodes.iter().map(|&x| reaction(x)).collect();
    let geometry = ReferenceGeometry::new(&mesh).map_err(|e| e.to_string())?;
    Ok(TransportProblem::new(
        Arc::new(mesh),
        Arc::new(geometry),
        dofs,
        coefficients,
        velocity,
        reaction,
    ))
}

/// The manufactured diffusivity.
pub const DIFFUSIVITY: f64 = 0.5;

/// c* = eˣ sin(πy) cos(πz/2), with ∇²c* = (1 − 5π²/4) c*.
pub fn exact(x: DVec3) -> f64 {
    x.x.exp() * (PI * x.y).sin() * (0.5 * PI * x.z).cos()
}

pub fn exact_gradient(x: DVec3) -> DVec3 {
    let e = x.x.exp();
    let (sy, cy) = (PI * x.y).sin_cos();
    let (sz, cz) = (0.5 * PI * x.z).sin_cos();
    DVec3::new(e * sy * cz, PI * e * cy * cz, -0.5 * PI * e * sy * sz)
}

/// A velocity that Q1 interpolates exactly, with ∇·v = ½.
pub fn velocity(x: DVec3) -> DVec3 {
    DVec3::new(1.0 + x.x, -0.5 * x.y, 0.5)
}

/// The source R that makes c* the steady solution: −D∇²c* + v·∇c* (+ c* ∇·v, conservative).
pub fn source(form: AdvectionForm, x: DVec3) -> f64 {
    let laplacian = (1.0 - 1.25 * PI * PI) * exact(x);
    let divergence_term = match form {
        AdvectionForm::Paper => 0.0,
        AdvectionForm::Conservative => 0.5 * exact(x),
    };
    -DIFFUSIVITY * laplacian + velocity(x).dot(exact_gradient(x)) + divergence_term
}

/// The manufactured problem on the n × n × n cube (n even).
pub fn manufactured_problem(
    n: usize,
    form: AdvectionForm,
    supg: bool,
) -> Result<TransportProblem, String> {
    let on_boundary = |x: DVec3| {
        let e = 1e-12;
        x.min_element() < e || x.max_element() > 1.0 - e
    };
    transport_problem(
        unit_box(n, n, n, [1.0; 3]),
        |x| on_boundary(x).then(|| exact(x)),
        TransportCoefficients {
            diffusivity: DIFFUSIVITY,
            form,
            supg,
        },
        velocity,
        move |x| source(form, x),
    )
}

/// ‖c_h − c*‖ in L2 for nodal c_h, by the mesh's Gauss rule; and ‖c*‖.
pub fn l2_error(p: &TransportProblem, c: &[f64]) -> (f64, f64) {
    let shape = hex::gauss_points().map(hex::shape_values);
    let (mut error, mut norm) = (0.0, 0.0);
    for e in 0..p.mesh.n_elements() {
        let nodes = p.mesh.elements[e];
        for (q, qp) in p.geometry.element(e).iter().enumerate() {
            let ch: f64 = (0..NODES).map(|a| shape[q][a] * c[nodes[a] as usize]).sum();
            error += (ch - exact(qp.x)).powi(2) * qp.dv;
            norm += exact(qp.x).powi(2) * qp.dv;
        }
    }
    (error.sqrt(), norm.sqrt())
}

/// A step so long that backward Euler gives the steady solution.
pub const STEADY_DT: f64 = 1e8;

/// One measured solve of the manufactured problem.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Measured {
    pub n_free_dofs: usize,
    /// ‖c_h − c*‖ / ‖c*‖.
    pub l2_error: f64,
    pub krylov_iterations: usize,
    pub wall_seconds: f64,
}

/// The steady manufactured problem on the n-cube in `mode` (the transport has no CPU Krylov
/// path: `CpuKrylov` is refused).
pub fn solve(
    n: usize,
    form: AdvectionForm,
    supg: bool,
    mode: Mode,
    gpu: Option<&Gpu>,
) -> Result<Measured, String> {
    let start = Instant::now();
    let p = manufactured_problem(n, form, supg)?;
    let n_free_dofs = p.dofs.n_free();
    let c_old: Vec<f64> = p.mesh.nodes.iter().map(|&x| exact(x)).collect();
    let (c, p, krylov_iterations) = match mode {
        Mode::CpuDirect => {
            let mut solver = CpuTransport::new(p);
            let c = solver
                .step(None, &c_old, STEADY_DT)
                .map_err(|e| e.to_string())?;
            (c, solver.problem, 0)
        }
        Mode::Gpu => {
            let gpu = gpu.ok_or("no GPU")?.clone();
            let mut solver = GpuTransport::new(gpu, p).map_err(|e| e.to_string())?;
            let c = solver
                .step(None, &c_old, STEADY_DT)
                .map_err(|e| e.to_string())?;
            let iterations = solver.krylov_iterations();
            (c, solver.problem, iterations)
        }
        Mode::CpuKrylov => return Err("the CPU transport solves by LU only".into()),
    };
    let wall_seconds = start.elapsed().as_secs_f64();
    let (error, norm) = l2_error(&p, &c);
    Ok(Measured {
        n_free_dofs,
        l2_error: error / norm,
        krylov_iterations,
        wall_seconds,
    })
}

/// The steady 1D boundary layer across [0, 1] (c = 0 at x = 0, 1 at x = 1, |v| = 1 along x) on
/// `n` cells at cell Péclet number Pe = |v| h / (2D): the exact solution lies in [0, 1], a layer
/// of width D/|v| at x = 1. Returns (min c, max c) of the discrete solution.
pub fn boundary_layer(n: usize, peclet: f64, supg: bool) -> Result<(f64, f64), String> {
    let h = 1.0 / n as f64;
    let speed = 1.0;
    let p = transport_problem(
        unit_box(n, 2, 2, [1.0, 0.2, 0.2]),
        |x| {
            if x.x < 1e-12 {
                Some(0.0)
            } else if x.x > 1.0 - 1e-12 {
                Some(1.0)
            } else {
                None
            }
        },
        TransportCoefficients {
            diffusivity: speed * h / (2.0 * peclet),
            form: AdvectionForm::Conservative,
            supg,
        },
        |_| DVec3::X * speed,
        |_| 0.0,
    )?;
    let c_old = vec![0.0; p.mesh.n_nodes()];
    let c = CpuTransport::new(p)
        .step(None, &c_old, STEADY_DT)
        .map_err(|e| e.to_string())?;
    if let Some(bad) = c.iter().find(|v| !v.is_finite()) {
        return Err(format!("non-finite concentration {bad}"));
    }
    let lo = c.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = c.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Ok((lo, hi))
}
