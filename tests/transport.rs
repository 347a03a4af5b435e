//! The cell transport on fixed meshes: a manufactured solution converges at second order in L2
//! without SUPG (both advection forms); SUPG keeps a cell-Péclet-100 boundary layer within 1 %
//! of its range where plain Galerkin oscillates; the mass balance holds to solver tolerance for
//! both forms, on the reference and on a deformed shell; D = 0, v = 0 is pointwise; the volume
//! form of the `paper` advection term equals design.md's form with the Nanson surface term.

mod common;

use glam::DVec3;
use std::sync::Arc;
use sulcus::backend::cpu::transport::CpuTransport;
use sulcus::backend::transport::Transport;
use sulcus::backend::transport::TransportProblem;
use sulcus::fem::dofs::DofMap;
use sulcus::fem::geometry::ReferenceGeometry;
use sulcus::fem::hex::{self, NODES};
use sulcus::mesh::Mesh;
use sulcus::mesh::shell::hemi_ellipsoid_shell;
use sulcus::mesh::tags;
use sulcus::physics::transport::{AdvectionForm, TransportCoefficients};
use sulcus::physics::velocity::{EllipsoidalShell, VelocityKind};
use sulcus::verify::manufactured::{
    STEADY_DT, boundary_layer, exact, l2_error, manufactured_problem,
};

#[test]
fn manufactured_solution_converges_at_second_order_without_supg() {
    for form in [AdvectionForm::Paper, AdvectionForm::Conservative] {
        let mut errors = Vec::new();
        for n in [4, 8, 16] {
            let p = manufactured_problem(n, form, false).unwrap();
            let c_old: Vec<f64> = p.mesh.nodes.iter().map(|&x| exact(x)).collect();
            let mut solver = CpuTransport::new(p);
            // A long step: the steady problem, which c* solves.
            let c = solver.step(None, &c_old, STEADY_DT).unwrap();
            errors.push(l2_error(&solver.problem, &c).0);
        }
        let orders: Vec<f64> = errors.windows(2).map(|w| (w[0] / w[1]).log2()).collect();
        eprintln!("{form:?}: L2 errors {errors:?}, orders {orders:?}");
        assert!(
            orders.iter().all(|&o| o > 1.8),
            "{form:?}: orders {orders:?}"
        );
    }
}

#[test]
fn supg_keeps_a_peclet_100_boundary_layer_free_of_oscillations() {
    // The exact solution lies in [0, 1].
    let (lo, hi) = boundary_layer(10, 100.0, true).unwrap();
    eprintln!("SUPG: c in [{lo:.3e}, {hi:.6}]");
    assert!(lo >= -0.01 && hi <= 1.01, "SUPG: [{lo}, {hi}]");
    let (lo, hi) = boundary_layer(10, 100.0, false).unwrap();
    eprintln!("Galerkin: c in [{lo:.3e}, {hi:.6}]");
    assert!(
        lo < -0.01 || hi > 1.01,
        "Galerkin did not oscillate: [{lo}, {hi}]"
    );
}

/// The paper's hemi-ellipsoidal shell (axes 1 : 0.75 : 1, radii 10 and 20).
const PAPER_SHELL: EllipsoidalShell = EllipsoidalShell {
    axes: DVec3::new(1.0, 0.75, 1.0),
    inner_radius: 10.0,
    outer_radius: 20.0,
};

/// Radial migration (D = 0.1, v_c = 0.1, R = 0, SUPG) on a shell mesh with c = 1 on Γi, and the
/// paper's initial concentration (1 on Γi, 0.5 elsewhere).
fn radial_migration(mesh: &Mesh, form: AdvectionForm) -> (CpuTransport, Vec<f64>) {
    let (problem, c0) = radial_migration_problem(mesh, form);
    (CpuTransport::new(problem), c0)
}

/// The problem of `radial_migration` and its initial concentration.
fn radial_migration_problem(mesh: &Mesh, form: AdvectionForm) -> (TransportProblem, Vec<f64>) {
    let geometry = Arc::new(ReferenceGeometry::new(mesh).unwrap());
    let dofs = DofMap::concentration(mesh, 1.0);
    let velocity = (mesh.nodes.iter())
        .map(|&x| PAPER_SHELL.velocity(VelocityKind::Radial, 0.1, x))
        .collect();
    let c0 = (mesh.node_tags.iter())
        .map(|t| if t & tags::INNER != 0 { 1.0 } else { 0.5 })
        .collect();
    let problem = TransportProblem::new(
        Arc::new(mesh.clone()),
        geometry,
        dofs,
        TransportCoefficients {
            diffusivity: 0.1,
            form,
            supg: true,
        },
        velocity,
        vec![0.0; mesh.n_nodes()],
    );
    (problem, c0)
}

/// One transport step on the paper's ellipsoidal shell with R = 0, radial migration, on the
/// reference or a deformed configuration: (ΔM / Δt, inflow, ∫ c ∇·v dv, M).
fn mass_balance(form: AdvectionForm, deformed: bool) -> (f64, f64, f64, f64) {
    let mesh = hemi_ellipsoid_shell(&common::small_shell(6, 1, 3, [1.0, 0.75, 1.0]));
    let inner: Vec<bool> = (mesh.node_tags.iter())
        .map(|t| t & tags::INNER != 0)
        .collect();
    let (mut solver, c_old) = radial_migration(&mesh, form);
    // A smooth, non-uniform deformation: 3 % radial stretch with a twist.
    let u: Option<Vec<f64>> = deformed.then(|| {
        (mesh.nodes.iter())
            .flat_map(|x| (*x * 0.03 + DVec3::new(0.0, 0.01 * x.z, -0.01 * x.y)).to_array())
            .collect()
    });
    let dt = 2.0;
    let c = solver.step(u.as_deref(), &c_old, dt).unwrap();
    let p = &solver.problem;
    let m_old = p.cell_mass(&c_old, u.as_deref()).unwrap();
    let m_new = p.cell_mass(&c, u.as_deref()).unwrap();
    let r = solver.residual(u.as_deref(), &c_old, &c, dt).unwrap();
    let inflow: f64 = (0..r.len()).filter(|&n| inner[n]).map(|n| r[n]).sum();
    let free_residual = (0..r.len())
        .filter(|&n| !inner[n])
        .map(|n| r[n].abs())
        .fold(0.0, f64::max);
    assert!(free_residual < 1e-9, "free residual {free_residual}");
    let gain = p.divergence_gain(&c, u.as_deref()).unwrap();
    ((m_new - m_old) / dt, inflow, gain, m_new)
}

#[test]
fn cell_mass_changes_by_the_inflow_and_for_paper_the_divergence_gain() {
    for deformed in [false, true] {
        let (rate, inflow, _, mass) = mass_balance(AdvectionForm::Conservative, deformed);
        eprintln!("conservative, deformed {deformed}: dM/dt {rate:.9e}, inflow {inflow:.9e}");
        assert!(inflow > 0.0);
        assert!((rate - inflow).abs() < 1e-10 * mass, "{rate} vs {inflow}");

        let (rate, inflow, gain_paper, mass) = mass_balance(AdvectionForm::Paper, deformed);
        eprintln!(
            "paper, deformed {deformed}: dM/dt {rate:.9e}, inflow {inflow:.9e}, ∫c∇·v {gain_paper:.9e}"
        );
        assert!(inflow > 0.0 && gain_paper > 0.0);
        // The gain is no round-off: the two forms differ by it.
        assert!(gain_paper > 1e-3 * rate.abs());
        assert!(
            (rate - inflow - gain_paper).abs() < 1e-10 * mass,
            "{rate} vs {inflow} + {gain_paper}"
        );
    }
}

#[test]
fn without_diffusion_or_velocity_the_step_is_pointwise() {
    let spec = common::small_shell(4, 1, 2, [1.0, 0.75, 1.0]);
    let mesh = hemi_ellipsoid_shell(&spec);
    let inner: Vec<bool> = mesh
        .node_tags
        .iter()
        .map(|t| t & tags::INNER != 0)
        .collect();
    let n = mesh.n_nodes();
    let geometry = Arc::new(ReferenceGeometry::new(&mesh).unwrap());
    let dofs = DofMap::concentration(&mesh, 1.0);
    let p = TransportProblem::new(
        Arc::new(mesh),
        geometry,
        dofs,
        TransportCoefficients {
            diffusivity: 0.0,
            form: AdvectionForm::Paper,
            supg: true,
        },
        vec![DVec3::ZERO; n],
        vec![0.1; n],
    );
    assert!(p.is_pointwise());
    let c_old: Vec<f64> = inner.iter().map(|&i| if i { 1.0 } else { 0.5 }).collect();
    let mut solver = CpuTransport::new(p);
    let c = solver.step(None, &c_old, 0.5).unwrap();
    assert_eq!(solver.factorizations(), 0);
    for (k, &i) in inner.iter().enumerate() {
        let expected = if i { 1.0 } else { 0.55 };
        assert!((c[k] - expected).abs() < 1e-15);
    }
    // The assembled weak form gives the same away from the inner surface: the mass matrix maps
    // c − cₙ = Δt R onto itself. (Next to Γi the consistent mass matrix couples a free node to
    // the held value there, which the pointwise solution, exact for the PDE, does not.)
    let r = solver.residual(None, &c_old, &c, 0.5).unwrap();
    let mut near_inner = inner.clone();
    for nodes in &solver.problem.mesh.elements {
        if nodes.iter().any(|&a| inner[a as usize]) {
            for &a in nodes {
                near_inner[a as usize] = true;
            }
        }
    }
    assert!(near_inner.iter().any(|x| !x));
    let worst = (0..n)
        .filter(|&k| !near_inner[k])
        .map(|k| r[k].abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-12, "{worst}");
}

/// design.md's `paper` advection terms, ∫ (v·∇c) w dv − ∫Γo c (v·n) w da with da n = J F⁻ᵀ N₀ dA
/// (Nanson) on the deformed outer surface, against the volume form the code integrates,
/// −∫ c v·∇w dv − ∫ c (∇·v) w dv, for every nodal test function w = Nₐ off the inner surface:
/// max |difference| over max |volume form|, on the paper's shell deformed by a smooth field.
fn nanson_discrepancy(n: usize) -> f64 {
    let spec = common::small_shell(n, n / 4, n / 2, [1.0, 0.75, 1.0]);
    let mesh = hemi_ellipsoid_shell(&spec);
    let displacement = |x: DVec3| x * 0.03 + DVec3::new(0.0, 0.01 * x.z, -0.01 * x.y);
    let c_of = |x: DVec3| 0.5 + 1e-3 * x.length_squared() + 0.02 * (0.3 * x.y).sin();
    let velocity: Vec<DVec3> = (mesh.nodes.iter())
        .map(|&x| PAPER_SHELL.velocity(VelocityKind::Radial, 0.1, x))
        .collect();
    let c: Vec<f64> = mesh.nodes.iter().map(|&x| c_of(x)).collect();
    let u: Vec<DVec3> = mesh.nodes.iter().map(|&x| displacement(x)).collect();
    let n_nodes = mesh.n_nodes();
    let (mut design, mut ours) = (vec![0.0; n_nodes], vec![0.0; n_nodes]);

    // The deformed-state quantities at a reference point ξ of element e.
    let at = |e: usize, xi: DVec3| {
        let nodes = mesh.elements[e];
        let x = nodes.map(|a| mesh.nodes[a as usize]);
        let dn = hex::shape_gradients(xi);
        let nv = hex::shape_values(xi);
        let jac = (0..NODES).fold(glam::DMat3::ZERO, |j, a| {
            j + glam::DMat3::from_cols(x[a] * dn[a].x, x[a] * dn[a].y, x[a] * dn[a].z)
        });
        let jit = jac.inverse().transpose();
        let grad_ref: Vec<DVec3> = dn.iter().map(|g| jit * *g).collect();
        let f = (0..NODES).fold(glam::DMat3::IDENTITY, |f, a| {
            let ua = u[nodes[a] as usize];
            let g = grad_ref[a];
            f + glam::DMat3::from_cols(ua * g.x, ua * g.y, ua * g.z)
        });
        (nodes, jac, nv, grad_ref, f)
    };
    let g = 1.0 / 3f64.sqrt();
    for e in 0..mesh.n_elements() {
        for xi in hex::gauss_points() {
            let (nodes, jac, nv, grad_ref, f) = at(e, xi);
            let j = f.determinant();
            let fit = f.inverse().transpose();
            let grad: Vec<DVec3> = grad_ref.iter().map(|gr| fit * *gr).collect();
            let dv = j * jac.determinant();
            let cq: f64 = (0..NODES).map(|a| nv[a] * c[nodes[a] as usize]).sum();
            let vq: DVec3 = (0..NODES)
                .map(|a| velocity[nodes[a] as usize] * nv[a])
                .sum();
            let grad_c: DVec3 = (0..NODES).map(|a| grad[a] * c[nodes[a] as usize]).sum();
            let div_v: f64 = (0..NODES)
                .map(|a| velocity[nodes[a] as usize].dot(grad[a]))
                .sum();
            for a in 0..NODES {
                let k = nodes[a] as usize;
                design[k] += vq.dot(grad_c) * nv[a] * dv;
                ours[k] += (-cq * vq.dot(grad[a]) - cq * div_v * nv[a]) * dv;
            }
        }
        // Outer faces: ξ_k = ±1 with all four nodes on the outer surface.
        for k in 0..3 {
            for side in [-1.0, 1.0] {
                let face: Vec<usize> = (0..NODES).filter(|&a| hex::NODE_XI[a][k] == side).collect();
                let nodes = mesh.elements[e];
                if !face
                    .iter()
                    .all(|&a| mesh.node_tags[nodes[a] as usize] & tags::OUTER != 0)
                {
                    continue;
                }
                let (i, l) = ((k + 1) % 3, (k + 2) % 3);
                for (s, t) in [(-g, -g), (g, -g), (g, g), (-g, g)] {
                    let mut xi = DVec3::ZERO;
                    xi[k] = side;
                    xi[i] = s;
                    xi[l] = t;
                    let (nodes, jac, nv, _, f) = at(e, xi);
                    // N₀ dA = ∂X/∂ξᵢ × ∂X/∂ξₗ dξᵢ dξₗ, pointing out of the element.
                    let mut n0 = jac.col(i).cross(jac.col(l));
                    if n0.dot(jac.col(k) * side) < 0.0 {
                        n0 = -n0;
                    }
                    let nanson = f.determinant() * (f.inverse().transpose() * n0);
                    let cq: f64 = (0..NODES).map(|a| nv[a] * c[nodes[a] as usize]).sum();
                    let vq: DVec3 = (0..NODES)
                        .map(|a| velocity[nodes[a] as usize] * nv[a])
                        .sum();
                    for a in 0..NODES {
                        design[nodes[a] as usize] -= cq * vq.dot(nanson) * nv[a];
                    }
                }
            }
        }
    }
    let free = (0..n_nodes).filter(|&k| mesh.node_tags[k] & tags::INNER == 0);
    let worst = free
        .clone()
        .map(|k| (design[k] - ours[k]).abs())
        .fold(0.0, f64::max);
    let scale = free.map(|k| ours[k].abs()).fold(0.0, f64::max);
    worst / scale
}

#[test]
fn the_volume_form_equals_the_nanson_boundary_form_as_the_mesh_is_refined() {
    let coarse = nanson_discrepancy(8);
    let fine = nanson_discrepancy(16);
    eprintln!("relative discrepancy: n = 8 {coarse:.3e}, n = 16 {fine:.3e}");
    assert!(fine < 0.3 * coarse, "{coarse} → {fine}");
    assert!(fine < 1e-6, "{fine}");
}

/// The displacement of step k of a mesh that moves a little from step to step.
fn moved(mesh: &Mesh, k: usize) -> Vec<f64> {
    let s = 0.01 * (k + 1) as f64;
    (mesh.nodes.iter())
        .flat_map(|x| (*x * s + DVec3::new(0.0, s * x.z, 0.0)).to_array())
        .collect()
}

fn max_difference(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn a_reused_lu_gives_the_fresh_solution_on_later_steps() {
    let mesh = hemi_ellipsoid_shell(&common::small_shell(6, 1, 3, [1.0, 0.75, 1.0]));
    let (mut reused, mut c) = radial_migration(&mesh, AdvectionForm::Paper);
    let (mut fresh, _) = radial_migration(&mesh, AdvectionForm::Paper);
    for (k, dt) in [0.5, 0.75, 1.0, 0.6].into_iter().enumerate() {
        let u = moved(&mesh, k);
        fresh.invalidate();
        let a = reused.step(Some(&u), &c, dt).unwrap();
        let b = fresh.step(Some(&u), &c, dt).unwrap();
        let worst = max_difference(&a, &b);
        assert!(worst < 1e-10, "step {k}: {worst}");
        c = a;
    }
    assert_eq!(reused.factorizations(), 1, "the first LU served every step");
    assert_eq!(fresh.factorizations(), 4);
}

/// The large meshes' solver, GMRES with Jacobi, gives the LU's solution on moving meshes, for
/// both advection forms.
#[test]
fn gmres_with_jacobi_gives_the_lu_solution() {
    let mesh = hemi_ellipsoid_shell(&common::small_shell(6, 1, 3, [1.0, 0.75, 1.0]));
    for form in [AdvectionForm::Paper, AdvectionForm::Conservative] {
        let (mut lu, mut c) = radial_migration(&mesh, form);
        let mut gmres = CpuTransport::iterative(radial_migration_problem(&mesh, form).0);
        for (k, dt) in [0.5, 2.0, 1.0].into_iter().enumerate() {
            let u = moved(&mesh, k);
            let a = lu.step(Some(&u), &c, dt).unwrap();
            let b = gmres.step(Some(&u), &c, dt).unwrap();
            let worst = max_difference(&a, &b);
            assert!(worst < 1e-9, "{form:?}, step {k}: {worst:.2e}");
            c = a;
        }
        assert_eq!(gmres.factorizations(), 0);
        let iterations = gmres.krylov_iterations();
        eprintln!("{form:?}: {iterations} GMRES iterations in 3 steps");
        assert!(iterations > 0);
    }
}
