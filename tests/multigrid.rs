//! The geometric multigrid V-cycle as the preconditioner of the matrix-free solves, on grown
//! shells at the paper's ν = 0.49: the same solution as the direct solve, and Krylov iteration
//! counts that stay flat as the mesh is refined.

mod common;

use common::{Lcg, PAPER_MATERIAL, galerkin_product, small_shell};
use sulcus::backend::cpu::CpuBackend;
use sulcus::backend::{Backend, MechanicsProblem};
use sulcus::fem::ElementKind;
use sulcus::linalg::chebyshev::ChebyshevPolynomial;
use sulcus::linalg::space::norm;
use sulcus::mesh::hierarchy::Hierarchy;
use sulcus::mesh::shell::ShellSpec;
use sulcus::physics::growth::{GrowthLaw, growth_stretch};
use sulcus::physics::mechanics::StressForm;
use sulcus::solve::matrix_free::{MatrixFree, Preconditioner};
use sulcus::solve::multigrid::{CoarseOperator, Multigrid};

/// Krylov iterations to 1e-8 with multigrid (and with block Jacobi, if `compare`), and the
/// multigrid solution's relative distance to the assembled tangent's direct solution; the
/// cortex grown by f; the smoothers' polynomial the material's where none is given.
fn solve(
    spec: &ShellSpec,
    (form, operator): (StressForm, CoarseOperator),
    levels: usize,
    f: f64,
    polynomial: Option<ChebyshevPolynomial>,
    compare: bool,
) -> (usize, Option<usize>, f64) {
    let hierarchy = Hierarchy::shell(spec, levels);
    let problem = MechanicsProblem::with_standard_constraints(
        hierarchy.levels[0].mesh.clone(),
        PAPER_MATERIAL,
        form,
    )
    .unwrap();
    let g = problem.uniform_cortex_stretch(growth_stretch(GrowthLaw::Sqrt, f));
    let mut multigrid = Multigrid::new(&hierarchy, &problem, operator).unwrap();
    if let Some(p) = polynomial {
        multigrid = multigrid.with_polynomial(p);
    }
    let mut backend = CpuBackend::new(problem);
    backend.set_growth_stretch(&g);
    let n = backend.problem().dofs.n_free();
    let mut rng = Lcg(7);
    let u = vec![0.0; n];
    let b: Vec<f64> = (0..n).map(|_| rng.next()).collect();

    let mut mg = MatrixFree::for_form(form).multigrid(multigrid);
    let mut x = vec![0.0; n];
    let with_mg = mg.solve(&mut backend, &u, &b, &mut x, 1e-8).unwrap();

    let with_jacobi = compare.then(|| {
        let mut jacobi = MatrixFree::for_form(form);
        jacobi.preconditioner = Preconditioner::BlockJacobi;
        let mut y = vec![0.0; n];
        let out = jacobi.solve(&mut backend, &u, &b, &mut y, 1e-8).unwrap();
        out.iterations
    });

    let k = backend.assemble_tangent(&u).unwrap().unwrap().clone();
    let mut direct = sulcus::solve::linear::ReusedFactorization::new(backend.problem());
    let mut z = vec![0.0; n];
    direct.solve(&k, &[], &b, &mut z, 1e-12).unwrap();
    let d: Vec<f64> = x.iter().zip(&z).map(|(a, b)| a - b).collect();
    (with_mg.iterations, with_jacobi, norm(&d) / norm(&z))
}

#[test]
fn multigrid_gives_the_direct_solution_in_few_iterations() {
    // ν = 0.49, Q1, the unloaded shell (its tangent is SPD): n = 16 over three levels, the
    // coarsest n = 4 (2 cortex layers, 6 subcortex ones halved to 3 then kept).
    let spec = small_shell(16, 2, 6, [1.0, 0.75, 1.0]);
    for operator in [CoarseOperator::Galerkin, CoarseOperator::Rediscretised] {
        for form in [StressForm::Consistent, StressForm::Paper] {
            let compare = form == StressForm::Consistent;
            let (mg, jacobi, error) = solve(&spec, (form, operator), 3, 1.0, None, compare);
            let name = format!("{operator:?} {form:?}");
            println!(
                "{name}: multigrid {mg} iterations, block Jacobi {jacobi:?}, error {error:.2e}"
            );
            assert!(error < 1e-6, "{name}: {error:.2e}");
            assert!(mg <= 30, "{name}: {mg} iterations");
            if let Some(jacobi) = jacobi {
                assert!(10 * mg < jacobi, "{name}: {mg} against {jacobi}");
            }
        }
    }
}

#[test]
fn the_smoother_reaches_below_the_shear_modes() {
    // ν = 0.49: in the block-Jacobi-scaled tangent the shear modes lie near λ_max/51, below a
    // polynomial fitted to [λ_max/30, λ_max], and the coarse levels cannot resolve the
    // oscillatory ones; the material's interval [λ_max/1022, λ_max] smooths them. The
    // unloaded shell, whose tangent is SPD.
    let spec = small_shell(16, 2, 6, [1.0, 0.75, 1.0]);
    let narrow = ChebyshevPolynomial::with_range(30.0);
    let material = ChebyshevPolynomial::for_material(&PAPER_MATERIAL);
    assert_eq!(material.degree, 10);
    let its = |p| {
        solve(
            &spec,
            (StressForm::Consistent, CoarseOperator::Galerkin),
            3,
            1.0,
            Some(p),
            false,
        )
    };
    let ((narrow_its, _, e_narrow), (material_its, _, e_material)) = (its(narrow), its(material));
    println!(
        "{narrow:?}: {narrow_its} iterations; {material:?}: {material_its} iterations (errors {e_narrow:.1e}, {e_material:.1e})"
    );
    assert!(e_narrow < 1e-6 && e_material < 1e-6);
    assert!(
        4 * material_its <= 3 * narrow_its,
        "{material_its} against {narrow_its}"
    );
}

#[test]
fn a_multigrid_run_of_hemisphere_growth_gives_the_direct_solution() {
    // F-bar, ν = 0.49, one step of prescribed growth: Newton under multigrid-preconditioned CG
    // against Newton on the assembled tangent.
    let case = concat!(env!("CARGO_MANIFEST_DIR"), "/cases/hemisphere-growth.toml");
    let tmp = tempfile::tempdir().unwrap();
    let pole = |linear: &str, preconditioner: &str| {
        let out = tmp.path().join(preconditioner);
        let output = std::process::Command::new(env!("CARGO_BIN_EXE_sulcus"))
            .args(["run", case, "--backend", "cpu", "--out"])
            .arg(&out)
            .args(["--set", "mesh.n=16", "--set", "solver.newton_rtol=1e-12"])
            .args(["--set", &format!("solver.linear=\"{linear}\"")])
            .args([
                "--set",
                &format!("solver.preconditioner=\"{preconditioner}\""),
            ])
            .args(["--set", "output.render_size=64"])
            .output()
            .unwrap();
        assert!(output.status.success(), "{preconditioner}: {output:?}");
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        s["u_pole"][0].as_f64().unwrap()
    };
    let (mg, direct) = (pole("krylov", "multigrid"), pole("direct", "auto"));
    let relative = (mg - direct).abs() / direct.abs();
    println!("u_pole: multigrid {mg}, direct {direct}, relative {relative:.2e}");
    assert!(relative < 1e-8, "{relative:.2e}");
}

#[test]
fn the_galerkin_coarse_operator_is_pt_k_p() {
    // Grown and displaced (so K is not the reference stiffness), ν = 0.49, both elements: the
    // coarse level's frozen element matrices applied to a coarse vector against P, the fine
    // tangent product and Pᵀ, over free dofs.
    let spec = small_shell(8, 2, 4, [1.0, 0.75, 1.0]);
    let hierarchy = Hierarchy::shell(&spec, 2);
    let transfer = hierarchy.levels[0].from_coarser.as_ref().unwrap();
    let coarse_mesh = hierarchy.levels[1].mesh.clone();
    for element in [ElementKind::Q1, ElementKind::Fbar] {
        let problem = |mesh| {
            let mut p = MechanicsProblem::with_standard_constraints(
                mesh,
                PAPER_MATERIAL,
                StressForm::Consistent,
            )
            .unwrap();
            p.element = element;
            p
        };
        let mut fine = CpuBackend::new(problem(hierarchy.levels[0].mesh.clone()));
        let g = fine.problem().uniform_cortex_stretch(1.2);
        fine.set_growth_stretch(&g);
        let mut rng = Lcg(11);
        let u: Vec<f64> = (0..fine.problem().dofs.n_free())
            .map(|_| 1e-3 * rng.next())
            .collect();
        let k = fine
            .galerkin_operator(&u, &coarse_mesh, transfer)
            .unwrap()
            .unwrap();
        let mut coarse = CpuBackend::new(problem(coarse_mesh.clone()));
        coarse.freeze_tangent(Some(k));

        let n_c = coarse.problem().dofs.n_free();
        let xc: Vec<f64> = (0..n_c).map(|_| rng.next()).collect();
        let mut frozen = vec![0.0; n_c];
        coarse
            .apply_tangent(&vec![0.0; n_c], &xc, &mut frozen)
            .unwrap();

        let (fine_dofs, coarse_dofs) = (&fine.problem().dofs.clone(), &coarse.problem().dofs);
        let product = galerkin_product(transfer, fine_dofs, coarse_dofs, &xc, |x, y| {
            fine.apply_tangent(&u, x, y).unwrap()
        });

        let d: Vec<f64> = frozen.iter().zip(&product).map(|(a, b)| a - b).collect();
        let relative = norm(&d) / norm(&product);
        println!("{element:?}: |K_c x - Pᵀ K P x| / |Pᵀ K P x| = {relative:.2e}");
        assert!(relative < 1e-12, "{element:?}: {relative:.2e}");
    }
}

#[test]
fn a_v_cycle_set_up_every_third_solve_is_reused_between_and_renewed_after_a_rejection() {
    let spec = small_shell(8, 2, 6, [1.0, 0.75, 1.0]);
    let hierarchy = Hierarchy::shell(&spec, 2);
    let problem = MechanicsProblem::with_standard_constraints(
        hierarchy.levels[0].mesh.clone(),
        PAPER_MATERIAL,
        StressForm::Consistent,
    )
    .unwrap();
    let multigrid = Multigrid::new(&hierarchy, &problem, CoarseOperator::Galerkin)
        .unwrap()
        .with_setup_every(3);
    let mut backend = CpuBackend::new(problem);
    let n = backend.problem().dofs.n_free();
    let mut rng = Lcg(3);
    let b: Vec<f64> = (0..n).map(|_| rng.next()).collect();
    let mut mg = MatrixFree::for_form(StressForm::Consistent).multigrid(multigrid);
    assert!(
        mg.describe().contains("set up every 3 solves"),
        "{}",
        mg.describe()
    );
    let mut setups = Vec::new();
    for solve in 0..5 {
        // Another state at each solve, as at successive Newton iterations.
        let u: Vec<f64> = (0..n)
            .map(|i| 1e-3 * solve as f64 * ((i % 7) as f64 - 3.0))
            .collect();
        let mut x = vec![0.0; n];
        mg.solve(&mut backend, &u, &b, &mut x, 1e-8).unwrap();
        let mut kx = vec![0.0; n];
        backend.apply_tangent(&u, &x, &mut kx).unwrap();
        let r: Vec<f64> = kx.iter().zip(&b).map(|(a, b)| a - b).collect();
        assert!(
            norm(&r) <= 1e-7 * norm(&b),
            "solve {solve}: {:.2e}",
            norm(&r) / norm(&b)
        );
        setups.push(mg.multigrid_setups());
        if solve == 3 {
            mg.invalidate();
        }
    }
    // Set up at solves 0 and 3, and again at 4 after the invalidation.
    assert_eq!(setups, [1, 1, 1, 2, 3]);
}
