//! Patch test: a homogeneous deformation gradient imposed on the boundary of a distorted mesh is
//! reproduced in the interior to round-off, for both stress forms.

mod common;

use common::{Lcg, PAPER_MATERIAL};
use glam::{DMat3, DVec3};
use sulcus::backend::cpu::CpuBackend;
use sulcus::backend::{Backend, MechanicsProblem};
use sulcus::fem::ElementKind;
use sulcus::fem::dofs::DofMap;
use sulcus::mesh::slab::{SlabSpec, slab};
use sulcus::physics::mechanics::StressForm;
use sulcus::solve::linear::LinearSolver;
use sulcus::solve::newton::{self, NewtonSettings};

#[test]
fn homogeneous_deformation_is_reproduced_on_a_distorted_mesh() {
    let spec = SlabSpec {
        size: [4.0, 3.0, 2.0],
        film_fraction: 0.25,
        nx: 4,
        ny: 3,
        film_layers: 1,
        substrate_layers: 3,
    };
    // Grad u: stretch, shear and some compression, det F ≈ 1.05.
    let h0 = DMat3::from_cols(
        DVec3::new(0.08, 0.02, -0.03),
        DVec3::new(0.05, -0.04, 0.01),
        DVec3::new(-0.02, 0.06, 0.03),
    );
    for (form, element) in [
        (StressForm::Consistent, ElementKind::Q1),
        (StressForm::Paper, ElementKind::Q1),
        (StressForm::Consistent, ElementKind::Fbar),
    ] {
        let mut mesh = slab(&spec);
        let on_boundary = |x: DVec3| {
            let e = 1e-12;
            x.x < e || x.y < e || x.z < e || x.x > 4.0 - e || x.y > 3.0 - e || x.z > 2.0 - e
        };
        let mut rng = Lcg(5);
        let mut moved = 0;
        for x in mesh.nodes.iter_mut() {
            if !on_boundary(*x) {
                *x += DVec3::new(rng.next(), rng.next(), rng.next()) * 0.25;
                moved += 1;
            }
        }
        assert!(moved > 0);
        let constraints: Vec<(usize, f64)> = mesh
            .nodes
            .iter()
            .enumerate()
            .filter(|(_, x)| on_boundary(**x))
            .flat_map(|(n, x)| {
                let u = h0 * *x;
                (0..3).map(move |c| (3 * n + c, u[c]))
            })
            .collect();
        let dofs = DofMap::with_constraints(mesh.n_nodes(), constraints);
        let nodes = mesh.nodes.clone();
        let mut problem = MechanicsProblem::new(mesh, dofs, PAPER_MATERIAL, form).unwrap();
        problem.element = element;
        let mut backend = CpuBackend::new(problem);
        let mut u = vec![0.0; backend.problem().dofs.n_free()];
        let mut linear = LinearSolver::direct(backend.problem());
        let settings = NewtonSettings {
            rtol: 1e-14,
            atol: 1e-10,
            max_iterations: 20,
            restart_every: 0,
            relax_cortex: false,
        };
        let mut seen = Vec::new();
        let mut clock = newton::NewtonClock::default();
        let stats = newton::solve_to(
            &mut backend,
            &mut linear,
            &mut u,
            &settings,
            newton::Origin::Start {
                reference_norm: None,
            },
            &mut clock,
            &mut |p| seen.push(p.clone()),
        )
        .unwrap();
        // Every phase took some time: the factorisations, the solves on them, the line search.
        assert!(
            clock.seconds.preconditioner_setup > 0.0
                && clock.seconds.krylov > 0.0
                && clock.seconds.line_search > 0.0,
            "{:?}",
            clock.seconds
        );
        // The observer hears of every accepted iteration, the last at the converged residual.
        assert_eq!(seen.len(), stats.iterations);
        assert!(seen.iter().enumerate().all(|(k, p)| p.iteration == k + 1));
        let last = seen.last().expect("Newton iterates from u = 0");
        assert_eq!(last.residual_norm, stats.residual_norm);
        assert!(last.residual_norm <= last.target);
        assert_eq!(last.krylov_iterations, stats.krylov_iterations);
        let mut full = vec![0.0; backend.problem().dofs.n_dofs()];
        backend.problem().dofs.expand(&u, &mut full);
        let err = nodes
            .iter()
            .enumerate()
            .map(|(n, x)| (DVec3::from_slice(&full[3 * n..3 * n + 3]) - h0 * *x).length())
            .fold(0.0, f64::max);
        println!("{form:?} {element:?}: max |u − H₀X| = {err:.2e}");
        assert!(
            err < 1e-12,
            "{form:?} {element:?}: patch test error {err:.2e}"
        );
    }
}
