//! The linear solvers on a real tangent: the f64 sparse LU and the f32 LBLᵀ alone, and the
//! Newton linear solve (f32 factor + f64 GMRES), which must reach f64 accuracy for both forms.

mod common;

use common::{Lcg, shell_problem, small_shell};
use sulcus::backend::Backend;
use sulcus::backend::cpu::CpuBackend;
use sulcus::fem::ordering::nested_dissection;
use sulcus::linalg::direct::{DirectSolver, Symmetry};
use sulcus::linalg::space::norm;
use sulcus::physics::growth::{GrowthLaw, growth_stretch};
use sulcus::physics::mechanics::StressForm;
use sulcus::solve::linear::ReusedFactorization;

fn relative_residual(k: &sulcus::backend::SparseMatrix, x: &[f64], b: &[f64]) -> f64 {
    let mut kx = vec![0.0; x.len()];
    k.mul_vec(x, &mut kx);
    let r: Vec<f64> = kx.iter().zip(b).map(|(a, b)| a - b).collect();
    norm(&r) / norm(b)
}

#[test]
fn direct_and_preconditioned_solves_reach_their_accuracy() {
    for form in [StressForm::Consistent, StressForm::Paper] {
        let problem = shell_problem(&small_shell(8, 1, 3, [1.0, 0.75, 1.0]), form);
        let g = problem.uniform_cortex_stretch(growth_stretch(GrowthLaw::Paper, 1.1));
        let ordering = nested_dissection(&problem.mesh, &problem.dofs);
        let mut backend = CpuBackend::new(problem);
        backend.set_growth_stretch(&g);
        let n = backend.problem().dofs.n_free();
        let mut rng = Lcg(17);
        let u: Vec<f64> = (0..n).map(|_| 0.01 * rng.next()).collect();
        let b: Vec<f64> = (0..n).map(|_| rng.next()).collect();
        let k = backend.assemble_tangent(&u).unwrap().unwrap().clone();

        let symmetry = match form {
            StressForm::Consistent => Symmetry::Symmetric,
            StressForm::Paper => Symmetry::General,
        };
        let mut direct = DirectSolver::new(symmetry, Some(ordering));
        direct.factor(&k).unwrap();
        let mut x = b.clone();
        direct.solve_in_place(&mut x);
        let alone = relative_residual(&k, &x, &b);
        // LU is f64; the symmetric factor is f32.
        let bound = if symmetry == Symmetry::General {
            1e-10
        } else {
            1e-3
        };
        println!("{form:?}: direct solve alone, relative residual {alone:.2e}");
        assert!(alone < bound, "{form:?}: {alone:.2e}");

        let mut linear = ReusedFactorization::new(backend.problem());
        let mut x = vec![0.0; n];
        let outcome = linear.solve(&k, &[], &b, &mut x, 1e-12).unwrap();
        let r = relative_residual(&k, &x, &b);
        println!(
            "{form:?}: f32 factor + GMRES, {} iterations, relative residual {r:.2e}",
            outcome.iterations
        );
        assert!(r < 1e-11, "{form:?}: {r:.2e}");
        assert!(outcome.iterations <= 40, "{form:?}: {outcome:?}");
    }
}

/// The matrix-free solves (CG for `consistent`, GMRES for `paper`) with each preconditioner
/// reach their tolerance on a grown shell's tangent, against the assembled matrix; Chebyshev–
/// Jacobi needs fewer Krylov iterations than block Jacobi, which needs fewer than Jacobi.
#[test]
fn matrix_free_solves_converge_with_every_preconditioner() {
    use sulcus::solve::matrix_free::{MatrixFree, Preconditioner};
    for form in [StressForm::Consistent, StressForm::Paper] {
        let problem = shell_problem(&small_shell(8, 1, 3, [1.0, 0.75, 1.0]), form);
        let g = problem.uniform_cortex_stretch(growth_stretch(GrowthLaw::Sqrt, 1.02));
        let mut backend = CpuBackend::new(problem);
        backend.set_growth_stretch(&g);
        let n = backend.problem().dofs.n_free();
        let mut rng = Lcg(29);
        let u: Vec<f64> = (0..n).map(|_| 0.001 * rng.next()).collect();
        let b: Vec<f64> = (0..n).map(|_| rng.next()).collect();
        let k = backend.assemble_tangent(&u).unwrap().unwrap().clone();
        let mut iterations = Vec::new();
        for preconditioner in [
            Preconditioner::Jacobi,
            Preconditioner::BlockJacobi,
            Preconditioner::Chebyshev,
        ] {
            let mut solver = MatrixFree::for_form(form);
            solver.preconditioner = preconditioner;
            let mut x = vec![0.0; n];
            let out = solver.solve(&mut backend, &u, &b, &mut x, 1e-10).unwrap();
            let r = relative_residual(&k, &x, &b);
            println!(
                "{form:?} {preconditioner:?}: {} iterations, relative residual {r:.2e}",
                out.iterations
            );
            assert!(r < 1e-9, "{form:?} {preconditioner:?}: {r:e}");
            iterations.push(out.iterations);
        }
        assert!(
            iterations[2] < iterations[1] && iterations[1] < iterations[0],
            "{form:?}: {iterations:?}"
        );
    }
}

#[test]
fn the_direct_path_factors_what_fits_and_auto_leaves_large_factors_to_krylov() {
    use sulcus::run::{AUTO_DIRECT_ENTRIES, FactorVerdict, factor_verdict};
    let gb = 1_000_000_000;
    // n = 64's factor: 2.9e9 entries, 11.7 GB in f32.
    let n64 = 2_936_709_565;
    assert_eq!(
        factor_verdict(n64, true, Some(20 * gb)),
        FactorVerdict::MatrixFree
    );
    assert_eq!(
        factor_verdict(n64, false, Some(20 * gb)),
        FactorVerdict::Factor
    );
    assert_eq!(
        factor_verdict(n64, false, Some(8 * gb)),
        FactorVerdict::Refused { available: 8 * gb }
    );
    assert_eq!(factor_verdict(n64, false, None), FactorVerdict::Factor);
    // Below auto's limit the memory decides, and auto never refuses.
    let small = AUTO_DIRECT_ENTRIES / 4;
    assert_eq!(
        factor_verdict(small, true, Some(20 * gb)),
        FactorVerdict::Factor
    );
    assert_eq!(
        factor_verdict(small, true, Some(gb)),
        FactorVerdict::MatrixFree
    );
    assert_eq!(
        factor_verdict(small, false, Some(gb)),
        FactorVerdict::Refused { available: gb }
    );
}

/// ellipsoid-radial-07 at n = 64 (739,900 free mechanics dofs): its LBLᵀ factor would hold
/// 2.9 × 10⁹ entries, past 32-bit indices and `sulcus::run::AUTO_DIRECT_ENTRIES`. Without the
/// drag `auto` would pick the direct solve; it goes matrix-free instead. An explicit "direct"
/// is analysed (usize indices) and kept where the factor fits in the memory available, and
/// refused otherwise, naming the key and the factor's size, before a run starts.
#[test]
fn a_factor_past_32_bit_indices_goes_matrix_free_under_auto_and_is_analysed_when_named() {
    let file =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("cases/ellipsoid-radial-07.toml");
    let load = |sets: &[&str]| {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        sulcus::case::Case::load(&file, &sets).unwrap()
    };
    let auto = load(&["mesh.n=64", "mechanics.damping=0"]);
    let backend = CpuBackend::new(sulcus::run::build_problem(&auto).unwrap());
    let linear = sulcus::run::select_linear(&auto, &backend).unwrap();
    assert!(
        linear.describe().starts_with("krylov"),
        "{}",
        linear.describe()
    );
    let direct = load(&["mesh.n=64", "mechanics.damping=0", "solver.linear=direct"]);
    match sulcus::run::select_linear(&direct, &backend) {
        Ok(linear) => {
            let entries = linear.factor_entries().expect("analysed");
            assert!(
                entries > sulcus::run::AUTO_DIRECT_ENTRIES,
                "{entries} entries"
            );
        }
        Err(refused) => {
            for words in [
                "`solver.linear` = \"direct\"",
                "entries",
                "memory available",
            ] {
                assert!(refused.0.contains(words), "{}", refused.0);
            }
        }
    }
    // At n = 8 `auto` keeps the direct solve.
    let small = load(&["mesh.n=8", "mechanics.damping=0"]);
    let backend = CpuBackend::new(sulcus::run::build_problem(&small).unwrap());
    let linear = sulcus::run::select_linear(&small, &backend).unwrap();
    assert_eq!(linear.describe(), "direct");
}
