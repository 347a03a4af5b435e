//! The multigrid preconditioner's cost on the hemi-ellipsoid with a grown cortex (the `sulcus
//! bench` scene, ν = 0.49, Q1): its set-up at a state (restrictions, smoother eigenvalue
//! estimates, the coarsest factorisation; the Galerkin coarse operators, or the re-discretised
//! ones) and one V-cycle, at n = 16 and 32; and one CG solve to 1e-8 preconditioned by it and
//! by block Jacobi at n = 16. `cargo bench --bench multigrid`.
//! Iteration counts at more sizes: `sulcus bench --solvers`.

use sulcus::backend::Backend;
use sulcus::backend::cpu::CpuBackend;
use sulcus::case::Case;
use sulcus::physics::growth::growth_stretch;
use sulcus::solve::matrix_free::{MatrixFree, Preconditioner};
use sulcus::solve::multigrid::{CoarseOperator, Multigrid};

const SIZES: [usize; 2] = [16, 32];

const SCENE: &str = r#"
[geometry]
kind = "hemi_ellipsoid"
cortex_fraction = 0.1
[growth]
law = "paper"
prescribed_f = 1.1
"#;

/// The CPU backend at the grown state and the hierarchy's V-cycle, at mesh.n = n.
fn setup(n: usize, operator: CoarseOperator) -> (CpuBackend, Multigrid, Vec<f64>) {
    let case = Case::from_toml(SCENE, "bench", "bench", &[format!("mesh.n={n}")]).unwrap();
    let problem = sulcus::run::build_problem(&case).unwrap();
    let hierarchy = sulcus::run::build_hierarchy(&case);
    let multigrid = Multigrid::new(&hierarchy, &problem, operator).unwrap();
    let g = problem.uniform_cortex_stretch(growth_stretch(case.growth.law, 1.1));
    let mut backend = CpuBackend::new(problem);
    backend.set_growth_stretch(&g);
    let u = vec![0.0; backend.problem().dofs.n_free()];
    (backend, multigrid, u)
}

fn main() {
    divan::main();
}

#[divan::bench(args = SIZES, sample_count = 3, sample_size = 1)]
fn setup_at_a_state_galerkin(bencher: divan::Bencher, n: usize) {
    let (mut backend, mut multigrid, u) = setup(n, CoarseOperator::Galerkin);
    bencher.bench_local(|| multigrid.setup(&mut backend, &u).unwrap());
}

#[divan::bench(args = SIZES, sample_count = 3, sample_size = 1)]
fn setup_at_a_state_rediscretised(bencher: divan::Bencher, n: usize) {
    let (mut backend, mut multigrid, u) = setup(n, CoarseOperator::Rediscretised);
    bencher.bench_local(|| multigrid.setup(&mut backend, &u).unwrap());
}

#[divan::bench(args = SIZES, sample_count = 5, sample_size = 1)]
fn v_cycle(bencher: divan::Bencher, n: usize) {
    let (mut backend, mut multigrid, u) = setup(n, CoarseOperator::Galerkin);
    multigrid.setup(&mut backend, &u).unwrap();
    let r: Vec<f64> = (0..u.len()).map(|i| (i as f64 * 0.37).sin()).collect();
    let mut z = vec![0.0; u.len()];
    bencher.bench_local(|| multigrid.apply(&mut backend, &u, &r, &mut z).unwrap());
}

#[divan::bench(args = ["multigrid", "block_jacobi"], sample_count = 2, sample_size = 1)]
fn cg_solve_at_n16(bencher: divan::Bencher, preconditioner: &str) {
    let (mut backend, multigrid, u) = setup(16, CoarseOperator::Galerkin);
    let mut solver = MatrixFree::for_form(backend.problem().form);
    if preconditioner == "multigrid" {
        solver = solver.multigrid(multigrid);
    } else {
        solver.preconditioner = Preconditioner::BlockJacobi;
    }
    let b: Vec<f64> = (0..u.len()).map(|i| (i as f64 * 0.37).sin()).collect();
    let mut x = vec![0.0; u.len()];
    bencher.bench_local(|| solver.solve(&mut backend, &u, &b, &mut x, 1e-8).unwrap());
}
