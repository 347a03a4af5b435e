//! The self-contact wrapper (`solve::contact`) on a real shell: its residual and tangent are the
//! derivatives of its energy, the direct solve applies the tangent's entries outside the
//! element pattern (and the Galerkin coarse levels its factored share), a solve that fails on
//! the exact Hessians is redone on their positive parts, and a state whose surface passes
//! through itself is refused.

mod common;

use common::{
    Lcg, PAPER_MATERIAL, assert_close, cortex, cortical_dofs, galerkin_product, gpu_or_skip,
    masked, relative_error, shell_problem, small_shell,
};
use sulcus::backend::cpu::CpuBackend;
use sulcus::backend::gpu::GpuBackend;
use sulcus::backend::{Backend, MechanicsProblem, StateError};
use sulcus::linalg::jacobi::nodal_inverse_blocks;
use sulcus::linalg::space::dot;
use sulcus::mesh::hierarchy::Hierarchy;
use sulcus::physics::contact::ContactLaw;
use sulcus::physics::mechanics::StressForm;
use sulcus::solve::contact::{ActivePair, ContactSettings, Contacting, SurfaceContact, pair_dofs};
use sulcus::solve::linear::LinearSolver;
use sulcus::solve::matrix_free::MatrixFree;
use sulcus::solve::matrix_free::tangent_diagonal;
use sulcus::solve::multigrid::{CoarseOperator, Multigrid};
use sulcus::solve::newton::{self, NewtonFailure, NewtonSettings};

/// A coarse hemi-ellipsoid (outer edges 5–8 mm) with a contact distance longer than its chords
/// beyond the neighbours, so that outer nodes and edges have pairs at rest, and a small random
/// state.
fn setup() -> (CpuBackend, SurfaceContact, Vec<f64>) {
    with_law(1.67e3, ContactLaw::Penalty)
}

/// As `setup`, with contact stiffness κ.
fn with_stiffness(stiffness: f64) -> (CpuBackend, SurfaceContact, Vec<f64>) {
    with_law(stiffness, ContactLaw::Penalty)
}

/// As `setup`, with contact stiffness κ and the gap's energy `law`.
fn with_law(stiffness: f64, law: ContactLaw) -> (CpuBackend, SurfaceContact, Vec<f64>) {
    with_mirror(stiffness, law, None)
}

/// As `with_law`, the surface held off its reflection in the plane through the origin with
/// normal `mirror` too.
fn with_mirror(
    stiffness: f64,
    law: ContactLaw,
    mirror: Option<glam::DVec3>,
) -> (CpuBackend, SurfaceContact, Vec<f64>) {
    let spec = small_shell(4, 1, 1, [1.0, 0.75, 1.0]);
    let problem = shell_problem(&spec, StressForm::Consistent);
    let settings = ContactSettings {
        stiffness,
        distance: 8.0,
        law,
        mirror,
    };
    let contact = SurfaceContact::new(&problem.mesh, settings);
    let mut rng = Lcg(7);
    let u: Vec<f64> = (0..problem.dofs.n_free())
        .map(|_| 0.05 * rng.next())
        .collect();
    (CpuBackend::new(problem), contact, u)
}

#[test]
fn the_residual_is_the_gradient_and_the_tangent_the_hessian_or_its_positive_part() {
    for law in [ContactLaw::Penalty, ContactLaw::Barrier] {
        for mirror in [None, Some(glam::DVec3::X)] {
            the_residual_is_the_gradient_and_the_tangent_the_hessian_under(law, mirror);
        }
    }
}

fn the_residual_is_the_gradient_and_the_tangent_the_hessian_under(
    law: ContactLaw,
    mirror: Option<glam::DVec3>,
) {
    let (mut backend, contact, u) = with_mirror(1.67e3, law, mirror);
    let unmirrored = with_law(1.67e3, law).1;
    let mut wrapped = Contacting::new(&mut backend, &contact, 0);
    let pairs = wrapped.pairs(&u).unwrap();
    let problem = wrapped.problem();
    let mut full = vec![0.0; problem.dofs.n_dofs()];
    problem.dofs.expand(&u, &mut full);
    let own = unmirrored.pairs(&problem.mesh, &full);
    let edges_of = |pairs: &[ActivePair]| pairs.iter().filter(|p| p.first == 2).count();
    let edge_pairs = edges_of(&pairs);
    // With the mirror the nodes and edges near the basal plane press on the reflected surface
    // too.
    assert_eq!(
        mirror.is_some(),
        pairs.len() > own.len() + 20 && edge_pairs > edges_of(&own) + 10,
        "{} against {} ({edge_pairs} of edges against {})",
        pairs.len(),
        own.len(),
        edges_of(&own)
    );
    assert!(
        edge_pairs > 20 && pairs.len() - edge_pairs > 20,
        "{} pairs, {edge_pairs} of edges",
        pairs.len()
    );
    let penalty: f64 = pairs.iter().map(|p| p.terms.energy).sum();
    let n = u.len();
    let mut rng = Lcg(11);
    let v: Vec<f64> = (0..n).map(|_| rng.next()).collect();
    let h = 1e-6;
    let at = |s: f64| -> Vec<f64> { u.iter().zip(&v).map(|(a, b)| a + s * b).collect() };
    let mut r = vec![0.0; n];
    wrapped.residual(&u, &mut r).unwrap();
    let slope = (wrapped.energy(&at(h)).unwrap() - wrapped.energy(&at(-h)).unwrap()) / (2.0 * h);
    let rv = dot(&r, &v);
    assert!(
        (slope - rv).abs() <= 1e-6 * rv.abs(),
        "dE/ds = {slope}, r·v = {rv}"
    );
    // The residual's derivative is the inner tangent plus the pairs' exact Hessians; at the
    // step's first state the wrapper's tangent carries their positive parts instead.
    let (mut up, mut down, mut kv) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    wrapped.residual(&at(h), &mut up).unwrap();
    wrapped.residual(&at(-h), &mut down).unwrap();
    let mut bare = vec![0.0; n];
    wrapped.inner.apply_tangent(&u, &v, &mut bare).unwrap();
    let dofs = &wrapped.problem().dofs;
    let (mut exact, mut projected) = (bare.clone(), bare.clone());
    for pair in pairs.iter() {
        let free = pair_dofs(dofs, &pair.nodes);
        for (i, fi) in free.iter().enumerate() {
            for (j, fj) in free.iter().enumerate() {
                if let (Some(fi), Some(fj)) = (*fi, *fj) {
                    exact[fi] += pair.terms.hessian[i][j] * v[fj];
                    projected[fi] += pair.tangent[i][j] * v[fj];
                }
            }
        }
    }
    let fd: Vec<f64> = up
        .iter()
        .zip(&down)
        .map(|(a, b)| (a - b) / (2.0 * h))
        .collect();
    assert_close(&fd, &exact, 1e-6, "the residual's derivative");
    wrapped.apply_tangent(&u, &v, &mut kv).unwrap();
    assert_close(&kv, &projected, 1e-12, "the tangent at the first state");
    // The penalty is part of what the wrapper adds: without it the products differ.
    assert!(
        relative_error(&bare, &kv) > 1e-3,
        "the contact terms barely register"
    );
    assert!(penalty > 0.0);
    // The diagonal is the tangent's.
    let mut d = vec![0.0; n];
    tangent_diagonal(&mut wrapped, &u, &mut d).unwrap();
    for i in (0..n).step_by(n / 17) {
        let mut e = vec![0.0; n];
        e[i] = 1.0;
        wrapped.apply_tangent(&u, &e, &mut kv).unwrap();
        assert!((kv[i] - d[i]).abs() <= 1e-12 * d[i].abs(), "K[{i}][{i}]");
    }
    // At a state whose residual is below `exact_below` times the first one, the exact ones.
    wrapped.exact_below = f64::INFINITY;
    wrapped.residual(&u, &mut r).unwrap();
    wrapped.apply_tangent(&u, &v, &mut kv).unwrap();
    assert_close(&kv, &exact, 1e-12, "the tangent below `exact_below`");
    assert!(
        relative_error(&projected, &exact) > 1e-6,
        "the projection changes nothing"
    );
}

#[test]
fn the_direct_solve_inverts_the_whole_tangent() {
    // With the pairs' positive parts, and with their exact Hessians (`exact_below`): softer,
    // as the factor of the positive parts preconditions the exact Hessians of `setup`'s
    // stiff pairs, pushing against a reach longer than the chords, too poorly for GMRES.
    for (stiffness, exact_below) in [(1.67e3, 0.0), (10.0, f64::INFINITY)] {
        let (mut backend, contact, u) = with_stiffness(stiffness);
        let n = u.len();
        let mut rng = Lcg(3);
        let b: Vec<f64> = (0..n).map(|_| rng.next()).collect();
        let mut wrapped = Contacting::new(&mut backend, &contact, 0);
        wrapped.exact_below = exact_below;
        wrapped.residual(&u, &mut vec![0.0; n]).unwrap();
        assert!(!wrapped.tangent_beyond_assembly(&u).unwrap().is_empty());
        let mut x = vec![0.0; n];
        let mut linear = LinearSolver::direct(wrapped.problem());
        linear.solve(&mut wrapped, &u, &b, &mut x, 1e-10).unwrap();
        let mut kx = vec![0.0; n];
        wrapped.apply_tangent(&u, &x, &mut kx).unwrap();
        assert_close(
            &kx,
            &b,
            1e-9,
            &format!("K x = b, exact below {exact_below}"),
        );
    }
}

/// The displacement at every dof that pushes `setup`'s cap beyond x₁ = 0.6 Ro back through
/// the plane and widens it 1.5×: it passes through the rest of the surface (as in
/// morphometrics::self_intersection's test).
fn folded_cap(problem: &MechanicsProblem) -> Vec<f64> {
    let fold = 0.6 * 20.0;
    let mut full = vec![0.0; problem.dofs.n_dofs()];
    for (k, x) in problem.mesh.nodes.iter().enumerate() {
        if x.x > fold {
            full[3 * k] = 2.0 * (fold - x.x);
            full[3 * k + 1] = 0.5 * x.y;
            full[3 * k + 2] = 0.5 * x.z;
        }
    }
    full
}

#[test]
fn a_state_that_passes_through_itself_is_refused() {
    let (mut backend, contact, _) = setup();
    let problem = backend.problem();
    let full = folded_cap(problem);
    let mut u = vec![0.0; problem.dofs.n_free()];
    problem.dofs.restrict(&full, &mut u);
    let crossings = contact.crossings(&problem.mesh, &full);
    assert!(crossings > 0);
    let mut r = vec![0.0; u.len()];
    let mut wrapped = Contacting::new(&mut backend, &contact, 0);
    assert!(matches!(
        wrapped.residual(&u, &mut r),
        Err(StateError::SurfaceCrossing { pairs }) if pairs == crossings
    ));
    // The energy refuses it too (here for the elements the fold inverts: it looks at the bulk
    // first).
    assert!(wrapped.energy(&u).is_err());
    // Crossings already there at the step's start are allowed.
    let mut allowing = Contacting::new(&mut backend, &contact, crossings);
    assert!(!matches!(
        allowing.residual(&u, &mut r),
        Err(StateError::SurfaceCrossing { .. })
    ));
}

#[test]
fn the_pairs_and_the_crossings_do_not_depend_on_the_number_of_threads() {
    let (backend, contact, u) = setup();
    let problem = backend.problem();
    let mut full = vec![0.0; problem.dofs.n_dofs()];
    problem.dofs.expand(&u, &mut full);
    fn on<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(f)
    }
    let listed = |threads| {
        on(threads, || {
            contact
                .pairs(&problem.mesh, &full)
                .into_iter()
                .map(|p| (p.nodes, p.first, p.terms, p.tangent))
                .collect::<Vec<_>>()
        })
    };
    let one = listed(1);
    assert!(one.len() > 20, "{} pairs", one.len());
    assert!(one.iter().any(|p| p.1 == 2), "no edge pairs");
    // The same pairs in the same order, to the bit: the energy and residual sums over them
    // repeat on any machine.
    assert!(one == listed(4));
    let full = folded_cap(problem);
    let crossings = |threads| on(threads, || contact.crossings(&problem.mesh, &full));
    assert!(crossings(1) > 0);
    assert_eq!(crossings(1), crossings(4));
}

#[test]
fn on_the_gpu_contact_gives_the_cpu_residual_and_krylov_solve() {
    let Some(gpu) = gpu_or_skip("contact on the GPU") else {
        return;
    };
    // Softer than `setup`'s, whose pairs, pushing nodes and edges apart against a reach longer
    // than their chords, can make the tangent indefinite: CG needs it definite. With the
    // mirror, as the shells run: its pairs repeat nodes ([p, p, b, c] where p is a corner of the
    // reflected triangle), whose entries the device sums.
    let (mut cpu, contact, u) = with_mirror(10.0, ContactLaw::Penalty, Some(glam::DVec3::X));
    let problem = shell_problem(
        &small_shell(4, 1, 1, [1.0, 0.75, 1.0]),
        StressForm::Consistent,
    );
    let mut gpu = GpuBackend::new_on(gpu, problem).unwrap();
    let mut on_cpu = Contacting::new(&mut cpu, &contact, 0);
    let mut on_gpu = Contacting::new(&mut gpu, &contact, 0);
    let n = u.len();
    let (mut r_cpu, mut r_gpu) = (vec![0.0; n], vec![0.0; n]);
    on_cpu.residual(&u, &mut r_cpu).unwrap();
    on_gpu.residual(&u, &mut r_gpu).unwrap();
    assert_close(&r_gpu, &r_cpu, 1e-12, "the GPU residual");
    // CG under block Jacobi, on the device with the pairs' entries added there: the CPU's x.
    let mut rng = Lcg(5);
    let b: Vec<f64> = (0..n).map(|_| rng.next()).collect();
    let (mut x_cpu, mut x_gpu) = (vec![0.0; n], vec![0.0; n]);
    let mut solver = MatrixFree::for_form(StressForm::Consistent);
    let outcome = solver
        .solve(&mut on_cpu, &u, &b, &mut x_cpu, 1e-10)
        .unwrap();
    assert!(!outcome.negative_curvature);
    solver
        .solve(&mut on_gpu, &u, &b, &mut x_gpu, 1e-10)
        .unwrap();
    assert_close(&x_gpu, &x_cpu, 1e-7, "the GPU solve");
    let mut kx = vec![0.0; n];
    on_cpu.apply_tangent(&u, &x_gpu, &mut kx).unwrap();
    assert_close(&kx, &b, 1e-9, "K x = b on the GPU");
}

#[test]
fn the_galerkin_coarse_level_holds_the_pairs_share_of_the_factored_matrix() {
    // K_c = Pᵀ A P, A the matrix the direct solve factors: the inner tangent and each side of
    // each pair its doubled block, which lies in one fine element and so restricts into its
    // parent's coarse element matrix. Applied to a coarse vector against P, A and Pᵀ.
    let spec = small_shell(4, 1, 1, [1.0, 0.75, 1.0]);
    let hierarchy = Hierarchy::shell(&spec, 2);
    let transfer = hierarchy.levels[0].from_coarser.as_ref().unwrap();
    let coarse_mesh = hierarchy.levels[1].mesh.clone();
    let (mut backend, contact, u) = setup();
    assert_eq!(backend.problem().mesh.nodes, hierarchy.levels[0].mesh.nodes);
    assert_eq!(
        backend.problem().mesh.elements,
        hierarchy.levels[0].mesh.elements
    );
    let mut wrapped = Contacting::new(&mut backend, &contact, 0);
    assert!(wrapped.pairs(&u).unwrap().len() > 40);
    let with_pairs = wrapped
        .galerkin_operator(&u, &coarse_mesh, transfer)
        .unwrap()
        .unwrap();
    let without = wrapped
        .inner
        .galerkin_operator(&u, &coarse_mesh, transfer)
        .unwrap()
        .unwrap();
    let a = wrapped.assemble_tangent(&u).unwrap().unwrap().clone();

    let mut coarse = CpuBackend::new(
        MechanicsProblem::with_standard_constraints(
            coarse_mesh,
            PAPER_MATERIAL,
            StressForm::Consistent,
        )
        .unwrap(),
    );
    let n_c = coarse.problem().dofs.n_free();
    let mut rng = Lcg(13);
    let xc: Vec<f64> = (0..n_c).map(|_| rng.next()).collect();
    let mut frozen = |k: Vec<f64>| {
        coarse.freeze_tangent(Some(k));
        let mut y = vec![0.0; n_c];
        coarse.apply_tangent(&vec![0.0; n_c], &xc, &mut y).unwrap();
        y
    };
    let (k_c, k_c_inner) = (frozen(with_pairs), frozen(without));

    let (fine_dofs, coarse_dofs) = (&wrapped.problem().dofs, &coarse.problem().dofs);
    let pt_a_p = galerkin_product(transfer, fine_dofs, coarse_dofs, &xc, |x, y| {
        a.mul_vec(x, y)
    });

    assert_close(&k_c, &pt_a_p, 1e-12, "K_c against Pᵀ A P");
    assert!(
        relative_error(&k_c_inner, &pt_a_p) > 1e-3,
        "the pairs barely register on the coarse level"
    );
}

#[test]
fn a_solve_that_fails_on_the_exact_hessians_is_redone_on_their_positive_parts() {
    // `setup`'s stiff pairs, pushing against a reach longer than the chords: with their exact
    // Hessians the direct solve's GMRES, preconditioned by the factor of the positive parts,
    // does not converge.
    let (mut backend, contact, u) = setup();
    let n = u.len();
    let mut wrapped = Contacting::new(&mut backend, &contact, 0);
    wrapped.exact_below = f64::INFINITY;
    let mut r = vec![0.0; n];
    wrapped.residual(&u, &mut r).unwrap();
    let minus_r: Vec<f64> = r.iter().map(|v| -v).collect();
    let mut linear = LinearSolver::direct(wrapped.problem());
    let mut x = vec![0.0; n];
    assert!(
        linear
            .solve(&mut wrapped, &u, &minus_r, &mut x, 1e-8)
            .is_err()
    );
    assert!(wrapped.convexify_tangent());
    assert!(!wrapped.convexify_tangent(), "nothing left to convexify");
    linear
        .solve(&mut wrapped, &u, &minus_r, &mut x, 1e-8)
        .unwrap();
    let mut kx = vec![0.0; n];
    wrapped.apply_tangent(&u, &x, &mut kx).unwrap();
    assert_close(&kx, &minus_r, 1e-7, "K x = −r on the positive parts");

    // Newton does the same on its own, where it would otherwise fail at its first iteration
    // (it descends from there; this state, pairs pushing across whole elements, is no
    // equilibrium it reaches in a few iterations).
    let mut wrapped = Contacting::new(&mut backend, &contact, 0);
    wrapped.exact_below = f64::INFINITY;
    let mut linear = LinearSolver::direct(wrapped.problem());
    let mut v = u.clone();
    let settings = NewtonSettings {
        rtol: 1e-8,
        atol: 1e-9,
        max_iterations: 3,
        restart_every: 0,
        relax_cortex: false,
    };
    let outcome = newton::solve(&mut wrapped, &mut linear, &mut v, &settings);
    assert!(
        matches!(
            outcome,
            Err(NewtonFailure::NotConverged { iterations: 3, .. })
        ),
        "{outcome:?}"
    );
    let (start, end) = (wrapped.energy(&u).unwrap(), wrapped.energy(&v).unwrap());
    assert!(end < start, "E {start} → {end}");
}

#[test]
fn multigrid_cg_with_contact_solves_the_whole_tangent_on_both_backends() {
    // The V-cycle over n = 4 and 2 with the pairs in its Galerkin level (soft pairs, so that
    // the tangent is definite for CG): on the CPU and on the GPU, whose V-cycle runs on the
    // device with the pairs' entries in its finest products and blocks, the solution of the
    // wrapper's tangent, the same on both, after as many CG iterations.
    let spec = small_shell(4, 1, 1, [1.0, 0.75, 1.0]);
    let hierarchy = Hierarchy::shell(&spec, 2);
    let (mut cpu, contact, u) = with_stiffness(10.0);
    let n = u.len();
    let mut rng = Lcg(17);
    let b: Vec<f64> = (0..n).map(|_| rng.next()).collect();
    let solve = |backend: &mut dyn Backend| {
        let multigrid =
            Multigrid::new(&hierarchy, backend.problem(), CoarseOperator::Galerkin).unwrap();
        let mut solver = MatrixFree::for_form(StressForm::Consistent).multigrid(multigrid);
        let mut wrapped = Contacting::new(backend, &contact, 0);
        assert!(!wrapped.pairs(&u).unwrap().is_empty());
        let mut x = vec![0.0; n];
        let outcome = solver.solve(&mut wrapped, &u, &b, &mut x, 1e-10).unwrap();
        assert!(!outcome.negative_curvature);
        let mut kx = vec![0.0; n];
        wrapped.apply_tangent(&u, &x, &mut kx).unwrap();
        assert_close(&kx, &b, 1e-9, "K x = b under the V-cycle");
        println!("{}: {} CG iterations", wrapped.name(), outcome.iterations);
        (x, outcome.iterations)
    };
    let (x_cpu, iterations_cpu) = solve(&mut cpu);
    let Some(gpu) = gpu_or_skip("multigrid with contact on the GPU") else {
        return;
    };
    let mut gpu = GpuBackend::new_on(gpu, shell_problem(&spec, StressForm::Consistent)).unwrap();
    let (x_gpu, iterations_gpu) = solve(&mut gpu);
    assert_close(&x_gpu, &x_cpu, 1e-7, "the GPU solve");
    assert_eq!(iterations_gpu, iterations_cpu);
}

#[test]
fn device_krylov_applies_the_pairs_positive_parts_and_near_convergence_their_hessians() {
    use sulcus::backend::DeviceSolve;
    use sulcus::linalg::KrylovMethod;
    let Some(gpu) = gpu_or_skip("device CG with contact") else {
        return;
    };
    let spec = small_shell(4, 1, 1, [1.0, 0.75, 1.0]);
    let hierarchy = Hierarchy::shell(&spec, 2);
    let (mut cpu, contact, u) = with_mirror(10.0, ContactLaw::Penalty, Some(glam::DVec3::X));
    let mut gpu = GpuBackend::new_on(gpu, shell_problem(&spec, StressForm::Consistent)).unwrap();
    let n = u.len();
    let mut rng = Lcg(23);
    let b: Vec<f64> = (0..n).map(|_| rng.next()).collect();
    let mut solutions = Vec::new();
    // CG under block Jacobi on the pairs' positive parts, then on their Hessians (past
    // `exact_below`), then under the device V-cycle, and GMRES on the Hessians: each solve runs
    // on the device (the GPU backend answers rather than handing it to the host) and solves the
    // CPU wrapper's tangent in the same mode.
    let (cg, gmres) = (KrylovMethod::Cg, KrylovMethod::Gmres);
    let cases = [
        (cg, false, false),
        (cg, true, false),
        (cg, false, true),
        (gmres, true, false),
    ];
    for (method, exact, with_multigrid) in cases {
        let mut on_cpu = Contacting::new(&mut cpu, &contact, 0);
        let mut on_gpu = Contacting::new(&mut gpu, &contact, 0);
        let mut r = vec![0.0; n];
        for wrapped in [&mut on_cpu, &mut on_gpu] {
            if exact {
                wrapped.exact_below = f64::INFINITY;
            }
            wrapped.residual(&u, &mut r).unwrap();
        }
        let mut multigrid =
            Multigrid::new(&hierarchy, on_gpu.problem(), CoarseOperator::Galerkin).unwrap();
        multigrid.setup(&mut on_gpu, &u).unwrap();
        let request = DeviceSolve {
            method,
            u: &u,
            shift: None,
            b: &b,
            rtol: 1e-10,
            max_iterations: 1000,
            block_jacobi: true,
            chebyshev: None,
            multigrid: with_multigrid.then_some(&multigrid),
            extra: None,
            mask: None,
        };
        let mut x = vec![0.0; n];
        let outcome = on_gpu
            .device_krylov(&request, &mut x)
            .expect("the GPU solves with the pairs on the device")
            .unwrap();
        assert!(
            outcome.converged() && !outcome.negative_curvature(),
            "{outcome:?}"
        );
        let mut kx = vec![0.0; n];
        on_cpu.apply_tangent(&u, &x, &mut kx).unwrap();
        let what =
            format!("{method:?}: K x = b (exact Hessians {exact}, multigrid {with_multigrid})");
        assert_close(&kx, &b, 1e-9, &what);
        println!("{what}: {} iterations", outcome.iterations);
        solutions.push(x);
        if method == cg && !with_multigrid {
            // The first iterate is α M⁻¹ b with M the CPU wrapper's nodal blocks: the device's
            // blocks hold the pairs' too.
            let one = DeviceSolve {
                max_iterations: 1,
                ..request
            };
            let mut x = vec![0.0; n];
            on_gpu.device_krylov(&one, &mut x).unwrap().unwrap();
            let expected = first_block_jacobi_iterate(&mut on_cpu, &u, &b);
            assert_close(&x, &expected, 1e-10, "the first device CG iterate");
        }
    }
    // The Hessians' part changes the solution: a device that left it out would fail above.
    assert!(relative_error(&solutions[1], &solutions[0]) > 1e-4);

    // The cortex relaxation's masked CG with the pairs: the cortex's dofs (the outer surface's
    // among them) move, the others are held at zero, and K_BB x = b_B by the CPU's product.
    gpu.set_masked_solves_on_device(true);
    let (nodes, _) = cortex(cpu.problem());
    let moves = cortical_dofs(cpu.problem(), &nodes);
    let b_cortex = masked(&b, &moves);
    let mut on_cpu = Contacting::new(&mut cpu, &contact, 0);
    let mut on_gpu = Contacting::new(&mut gpu, &contact, 0);
    assert!(!on_gpu.pairs(&u).unwrap().is_empty());
    let request = DeviceSolve {
        method: KrylovMethod::Cg,
        u: &u,
        shift: None,
        b: &b_cortex,
        rtol: 1e-10,
        max_iterations: 1000,
        block_jacobi: true,
        chebyshev: None,
        multigrid: None,
        extra: None,
        mask: Some(&moves),
    };
    let mut x = vec![0.0; n];
    let outcome = (on_gpu.device_krylov(&request, &mut x))
        .expect("the GPU runs the masked solve with the pairs on the device")
        .unwrap();
    assert!(
        outcome.converged() && !outcome.negative_curvature(),
        "{outcome:?}"
    );
    assert!((x.iter().zip(&moves)).all(|(&x, &m)| m || x == 0.0));
    let mut kx = vec![0.0; n];
    on_cpu.apply_tangent(&u, &x, &mut kx).unwrap();
    let kx_cortex = masked(&kx, &moves);
    assert_close(&kx_cortex, &b_cortex, 1e-9, "the masked CG with the pairs");
}

/// CG's first iterate under block Jacobi, α M⁻¹ b: M the nodal blocks of `backend`'s tangent at
/// u (`Backend::block_diagonal`), α = b·z / z·K z for z = M⁻¹ b.
fn first_block_jacobi_iterate(backend: &mut dyn Backend, u: &[f64], b: &[f64]) -> Vec<f64> {
    let dofs = &backend.problem().dofs;
    let n_dofs = dofs.n_dofs();
    let mut blocks = vec![0.0; 3 * n_dofs];
    backend.block_diagonal(u, &mut blocks).unwrap();
    let dofs = &backend.problem().dofs;
    let inverse = nodal_inverse_blocks(dofs, &blocks, None, true);
    let mut b_full = vec![0.0; n_dofs];
    dofs.expand(b, &mut b_full);
    let z_full: Vec<f64> = (0..n_dofs)
        .map(|d| {
            let (node, i) = (d / 3, d % 3);
            (0..3)
                .map(|j| inverse[9 * node + 3 * j + i] * b_full[3 * node + j])
                .sum()
        })
        .collect();
    let mut z = vec![0.0; b.len()];
    dofs.restrict(&z_full, &mut z);
    let mut kz = vec![0.0; b.len()];
    backend.apply_tangent(u, &z, &mut kz).unwrap();
    let alpha = dot(b, &z) / dot(&z, &kz);
    z.iter().map(|v| alpha * v).collect()
}
