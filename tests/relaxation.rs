//! The cortex relaxation of Newton's line search (`solve::relaxation`): a focused backend (CPU
//! and GPU) sums the cortex's elements exactly where the relaxation reads them, a relaxed trial
//! moves the cortex's nodes only and lowers the energy, its masked CG solves the cortex's
//! block on the device, and Newton with it ends at an equilibrium, the same on the GPU backend
//! as on the CPU.

mod common;

use common::{
    Lcg, cortex, cortical_dofs, gpu_or_skip, masked, relative_error, shell_problem, small_shell,
};
use sulcus::backend::cpu::CpuBackend;
use sulcus::backend::gpu::{Gpu, GpuBackend};
use sulcus::backend::{Backend, DeviceSolve, MechanicsProblem, StateError};
use sulcus::linalg::KrylovMethod;
use sulcus::linalg::space::norm;
use sulcus::physics::growth::{GrowthLaw, growth_stretch};
use sulcus::physics::mechanics::StressForm;
use sulcus::solve::linear::LinearSolver;
use sulcus::solve::matrix_free::tangent_diagonal;
use sulcus::solve::newton::{self, NewtonSettings, NewtonStats};
use sulcus::solve::relaxation::CortexRelaxation;

/// A hemi-ellipsoid with a two-layer cortex, and the growth stretch that grows the cortex by
/// `stretch` in-plane.
fn grown_problem(stretch: f64) -> (MechanicsProblem, Vec<f64>) {
    let problem = shell_problem(
        &small_shell(4, 2, 3, [1.0, 0.75, 1.0]),
        StressForm::Consistent,
    );
    let g = problem.uniform_cortex_stretch(growth_stretch(GrowthLaw::Sqrt, stretch));
    (problem, g)
}

fn grown_shell(stretch: f64) -> CpuBackend {
    let (problem, g) = grown_problem(stretch);
    let mut backend = CpuBackend::new(problem);
    backend.set_growth_stretch(&g);
    backend
}

fn grown_device(gpu: Gpu, stretch: f64) -> GpuBackend {
    let (problem, g) = grown_problem(stretch);
    let mut device = GpuBackend::new_on(gpu, problem).unwrap();
    device.set_growth_stretch(&g);
    device
}

#[test]
fn a_focused_backend_sums_the_cortex_exactly_at_its_nodes() {
    focused_sums_are_exact_at_the_cortex(&mut grown_shell(1.3));
}

#[test]
fn a_focused_gpu_backend_sums_the_cortex_exactly_at_its_nodes() {
    let Some(gpu) = gpu_or_skip("a focus on the GPU") else {
        return;
    };
    focused_sums_are_exact_at_the_cortex(&mut grown_device(gpu, 1.3));
}

#[test]
fn a_focused_energy_judges_its_elements_alone() {
    let cpu = focused_energy_past_an_inverted_element(&mut grown_shell(1.3));
    let Some(gpu) = gpu_or_skip("a focused energy on the GPU") else {
        return;
    };
    let device = focused_energy_past_an_inverted_element(&mut grown_device(gpu, 1.3));
    assert!(
        (device - cpu).abs() <= 1e-12 * cpu.abs(),
        "{device} on the GPU against {cpu} on the CPU"
    );
}

/// With a node none of whose elements is in the cortex's focus pushed through its neighbours,
/// the energy over the whole mesh refuses the state, and the focused energy is the cortex's
/// at rest (the relaxation moves the cortex only, from a state admissible everywhere, so the
/// other elements need no second look). Returns that focused energy.
fn focused_energy_past_an_inverted_element(backend: &mut dyn Backend) -> f64 {
    let (_, elements) = cortex(backend.problem());
    let k = free_dofs_away_from(backend.problem(), &elements)[0];
    let rest = vec![0.0; backend.problem().dofs.n_free()];
    let mut pushed = rest.clone();
    push_through_the_shell(backend, &mut pushed, k);
    assert!(
        matches!(backend.energy(&pushed), Err(StateError::Inverted { .. })),
        "the whole mesh's energy refuses the pushed node"
    );
    backend.focus(Some(&elements));
    let focused = backend.energy(&pushed).expect("the focus is admissible");
    let at_rest = backend.energy(&rest).unwrap();
    backend.focus(None);
    assert_eq!(
        focused, at_rest,
        "the focus's energy does not see the pushed node"
    );
    focused
}

/// An inverted state is reported by its lowest inverted element, whatever the thread count and
/// on both backends: the relaxation's start (`CortexRelaxation::relaxed`) gives up at once where
/// that element has no cortex node, which must not depend on the scheduling.
#[test]
fn an_inverted_state_names_its_lowest_inverted_element() {
    let mut cpu = grown_shell(1.3);
    let (_, focus) = cortex(cpu.problem());
    let (problem, _) = grown_problem(1.3);
    let free = problem.dofs.dof_of_free();
    let n = free.len();
    let dim = sulcus::fem::dofs::DIM;
    // Two far-apart nodes away from the cortex pushed through their neighbours.
    let away = free_dofs_away_from(&problem, &focus);
    let mut pushed = vec![0.0; n];
    for &k in [away[0], away[away.len() - 1]].iter() {
        push_through_the_shell(&cpu, &mut pushed, k);
    }
    let inverted = |backend: &mut dyn Backend| match backend.energy(&pushed) {
        Err(StateError::Inverted { element, .. }) => element,
        other => panic!("{other:?}"),
    };
    let on = |threads: usize, cpu: &mut CpuBackend| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| inverted(cpu))
    };
    let lowest = on(1, &mut cpu);
    for threads in [2, 4] {
        assert_eq!(on(threads, &mut cpu), lowest, "{threads} threads");
    }
    // The pushed nodes' elements alone invert, the lowest of them first.
    let mesh = &problem.mesh;
    let first_pushed = free[away[0]] / dim as u32;
    let first = (0..mesh.n_elements())
        .find(|&e| mesh.elements[e].contains(&first_pushed))
        .unwrap();
    assert!(lowest <= first, "{lowest} after {first}");
    assert!(focus.binary_search(&(lowest as u32)).is_err());

    // A relaxation of a trial whose held dofs invert an element finds no start.
    let relaxation = CortexRelaxation::new(cpu.problem()).expect("the shell has a cortex");
    let rest = vec![0.0; n];
    assert!(relaxation.relaxed(&mut cpu, &rest, &pushed, 1.0).is_none());

    let Some(gpu) = gpu_or_skip("the lowest inverted element on the GPU") else {
        return;
    };
    assert_eq!(inverted(&mut grown_device(gpu, 1.3)), lowest, "GPU");
}

/// The free dofs (by index into the free vector) at nodes none of whose elements is in `focus`.
fn free_dofs_away_from(problem: &MechanicsProblem, focus: &[u32]) -> Vec<usize> {
    let mesh = &problem.mesh;
    let mut in_focus = vec![false; mesh.n_nodes()];
    for &e in focus {
        mesh.elements[e as usize]
            .iter()
            .for_each(|&a| in_focus[a as usize] = true);
    }
    let dim = sulcus::fem::dofs::DIM;
    let away: Vec<usize> = (problem.dofs.dof_of_free().iter().enumerate())
        .filter(|&(_, &dof)| !in_focus[dof as usize / dim])
        .map(|(k, _)| k)
        .collect();
    assert!(!away.is_empty(), "a free dof away from the focus");
    away
}

/// Moves free dof `k` of `u` through the shell along its own axis, past the outer radius on
/// the other side, so that its node inverts every element it is in.
fn push_through_the_shell(backend: &dyn Backend, u: &mut [f64], k: usize) {
    let problem = backend.problem();
    let dim = sulcus::fem::dofs::DIM;
    let dof = problem.dofs.dof_of_free()[k] as usize;
    let x = problem.mesh.nodes[dof / dim][dof % dim];
    let extent = (problem.mesh.nodes.iter())
        .map(|x| x.abs().max_element())
        .fold(0.0, f64::max);
    u[k] = -3.0 * x.signum() * extent;
}

/// CG under block Jacobi to 1e-11 at u, on the dofs of `mask`.
fn cg_request<'a>(u: &'a [f64], b: &'a [f64], mask: Option<&'a [bool]>) -> DeviceSolve<'a> {
    DeviceSolve {
        method: KrylovMethod::Cg,
        u,
        shift: None,
        b,
        rtol: 1e-11,
        max_iterations: 5000,
        block_jacobi: true,
        chebyshev: None,
        multigrid: None,
        extra: None,
        mask,
    }
}

/// The relaxation's masked CG on the device (`DeviceSolve::mask`) solves K_BB x_B = b_B with
/// the other dofs held at zero, K by the CPU backend's product; and the next unmasked solve on
/// the same device solves the whole system again.
#[test]
fn the_device_solves_the_cortex_block_with_the_rest_held() {
    let Some(gpu) = gpu_or_skip("a masked solve on the GPU") else {
        return;
    };
    let software = gpu.summary.is_software();
    let mut device = grown_device(gpu, 1.02);
    let mut cpu = grown_shell(1.02);
    let (nodes, elements) = cortex(cpu.problem());
    let mask = cortical_dofs(cpu.problem(), &nodes);
    let n = mask.len();
    let u = vec![0.0; n];
    let mut rng = Lcg(7);
    let b: Vec<f64> = (0..n).map(|_| rng.next()).collect();
    let b_cortex = masked(&b, &mask);
    let solve = |device: &mut GpuBackend, b: &[f64], mask: Option<&[bool]>| {
        let mut x = vec![0.0; n];
        let outcome = (device.device_krylov(&cg_request(&u, b, mask), &mut x))
            .expect("the GPU backend solves on the device")
            .unwrap();
        assert!(
            outcome.converged() && !outcome.negative_curvature(),
            "{outcome:?}"
        );
        x
    };
    let product = |cpu: &mut CpuBackend, x: &[f64]| {
        let mut y = vec![0.0; n];
        cpu.apply_tangent(&u, x, &mut y).unwrap();
        y
    };

    // Every adapter, a software one too, runs masked solves on the device by default.
    let masked_request = cg_request(&u, &b_cortex, Some(&mask));
    let answered = (device.device_krylov(&masked_request, &mut vec![0.0; n])).is_some();
    assert!(answered, "software adapter: {software}");

    device.focus(Some(&elements));
    let x = solve(&mut device, &b_cortex, Some(&mask));
    device.focus(None);
    assert!((x.iter().zip(&mask)).all(|(&x, &moves)| moves || x == 0.0));
    let error = relative_error(&masked(&product(&mut cpu, &x), &mask), &b_cortex);
    assert!(error <= 1e-9, "|K_BB x − b| / |b| = {error:.2e}");

    let x = solve(&mut device, &b, None);
    let error = relative_error(&product(&mut cpu, &x), &b);
    assert!(error <= 1e-9, "|K x − b| / |b| = {error:.2e}");
}

/// Under a focus on the cortex's elements the residual, tangent product and diagonal at the
/// cortex's dofs, and an energy difference over a move of those dofs, are the whole mesh's.
fn focused_sums_are_exact_at_the_cortex(backend: &mut dyn Backend) {
    let (nodes, elements) = cortex(backend.problem());
    let mask = cortical_dofs(backend.problem(), &nodes);
    let n = mask.len();
    assert!(elements.len() < backend.problem().mesh.n_elements());
    let mut rng = Lcg(11);
    let u: Vec<f64> = (0..n).map(|_| 0.02 * rng.next()).collect();
    let v = masked(&(0..n).map(|_| rng.next()).collect::<Vec<_>>(), &mask);
    let moved: Vec<f64> = u.iter().zip(&v).map(|(a, b)| a + 0.01 * b).collect();

    let evaluate = |backend: &mut dyn Backend| {
        let mut r = vec![0.0; n];
        backend.residual(&u, &mut r).unwrap();
        let mut kv = vec![0.0; n];
        backend.apply_tangent(&u, &v, &mut kv).unwrap();
        let mut d = vec![0.0; n];
        tangent_diagonal(backend, &u, &mut d).unwrap();
        let rise = backend.energy(&moved).unwrap() - backend.energy(&u).unwrap();
        (
            masked(&r, &mask),
            masked(&kv, &mask),
            masked(&d, &mask),
            rise,
        )
    };
    let whole = evaluate(backend);
    backend.focus(Some(&elements));
    let focused = evaluate(backend);
    // Away from the cortex's nodes the focused sums are partial: somewhere they differ.
    let mut r = vec![0.0; n];
    backend.residual(&u, &mut r).unwrap();
    backend.focus(None);
    let mut r_whole = vec![0.0; n];
    backend.residual(&u, &mut r_whole).unwrap();
    assert!(relative_error(&r, &r_whole) > 1e-3);

    assert!(relative_error(&focused.0, &whole.0) < 1e-12, "residual");
    assert!(
        relative_error(&focused.1, &whole.1) < 1e-12,
        "tangent product"
    );
    assert!(relative_error(&focused.2, &whole.2) < 1e-12, "diagonal");
    assert!(
        (focused.3 - whole.3).abs() < 1e-9 * whole.3.abs(),
        "energy rise {} against {}",
        focused.3,
        whole.3
    );
    // Unfocused again, the sums are the whole mesh's.
    let again = evaluate(backend);
    assert_eq!(again.0, whole.0);
    assert_eq!(again.3, whole.3);
}

#[test]
fn a_relaxed_trial_moves_the_cortex_only_and_lowers_its_energy() {
    let mut backend = grown_shell(1.4);
    let (nodes, _) = cortex(backend.problem());
    let mask = cortical_dofs(backend.problem(), &nodes);
    let n = mask.len();
    let u = vec![0.0; n];
    // A long step along the residual's descent direction: its trial climbs the energy.
    let mut r = vec![0.0; n];
    backend.residual(&u, &mut r).unwrap();
    let mut d = vec![0.0; n];
    tangent_diagonal(&mut backend, &u, &mut d).unwrap();
    let delta: Vec<f64> = r.iter().zip(&d).map(|(r, d)| -2.0 * r / d).collect();
    let alpha = 1.0;
    let start: Vec<f64> = (0..n)
        .map(|i| u[i] + if mask[i] { 0.5 } else { 1.0 } * alpha * delta[i])
        .collect();
    let start_energy = backend.energy(&start).unwrap();

    let relaxation = CortexRelaxation::new(backend.problem()).expect("the shell has a cortex");
    let relaxed = relaxation
        .relaxed(&mut backend, &u, &delta, alpha)
        .expect("an admissible start");
    for i in 0..n {
        if !mask[i] {
            assert_eq!(relaxed.u[i], u[i] + alpha * delta[i], "held dof {i}");
        }
    }
    assert!(relaxed.iterations > 0 && relaxed.krylov_iterations >= relaxed.iterations);
    assert!(
        relaxed.energy < start_energy,
        "{} against {start_energy} at the start",
        relaxed.energy
    );
    assert_eq!(relaxed.energy, backend.energy(&relaxed.u).unwrap());
    // The cortex's residual has fallen far below its start.
    let cortex_residual = |backend: &mut CpuBackend, x: &[f64]| {
        let mut r = vec![0.0; n];
        backend.residual(x, &mut r).unwrap();
        norm(&masked(&r, &mask))
    };
    let before = cortex_residual(&mut backend, &start);
    let after = cortex_residual(&mut backend, &relaxed.u);
    assert!(after < 0.1 * before, "|r_B| {after:.3e} from {before:.3e}");
}

/// Newton from rest on `grown_shell(1.6)`'s problem (a cortex grown so far that the first
/// steps are too long for the line search), matrix-free: its statistics and the final energy,
/// after checking that ‖r‖ fell by `RTOL`.
fn solve_grown(backend: &mut dyn Backend, relax_cortex: bool) -> (newton::NewtonStats, f64) {
    const RTOL: f64 = 1e-9;
    let settings = NewtonSettings {
        rtol: RTOL,
        atol: 0.0,
        max_iterations: 60,
        restart_every: 0,
        relax_cortex,
    };
    let mut linear = LinearSolver::matrix_free(backend.problem());
    let mut u = vec![0.0; backend.problem().dofs.n_free()];
    let mut r = vec![0.0; u.len()];
    backend.residual(&u, &mut r).unwrap();
    let start = norm(&r);
    let stats = newton::solve(backend, &mut linear, &mut u, &settings).expect("Newton converges");
    backend.residual(&u, &mut r).unwrap();
    assert!(norm(&r) <= RTOL * start, "{} from {start}", norm(&r));
    (stats, backend.energy(&u).unwrap())
}

#[test]
fn newton_with_the_cortex_relaxed_ends_at_an_equilibrium() {
    let (plain, plain_energy) = solve_grown(&mut grown_shell(1.6), false);
    let (relaxed, relaxed_energy) = solve_grown(&mut grown_shell(1.6), true);
    assert_eq!(plain.relaxed_steps, 0);
    assert!(relaxed.relaxed_steps > 0, "{relaxed:?}");
    assert!(
        (relaxed_energy - plain_energy).abs() < 1e-9 * plain_energy.abs(),
        "{relaxed_energy} against {plain_energy}: the same equilibrium on this shell"
    );
}

#[test]
fn the_gpu_backend_relaxes_the_cortex_to_the_cpu_backends_equilibrium() {
    let Some(gpu) = gpu_or_skip("the cortex relaxation on the GPU") else {
        return;
    };
    let (on_cpu, cpu_energy) = solve_grown(&mut grown_shell(1.6), true);
    // The relaxation's masked CG on the host over the device's products, and on the device.
    for on_device in [false, true] {
        let mut device = grown_device(gpu.clone(), 1.6);
        device.set_masked_solves_on_device(on_device);
        let (on_gpu, gpu_energy) = solve_grown(&mut device, true);
        // The two sum in other orders, and a relaxation's path amplifies that: the counts of
        // relaxed steps may differ (2 and 1 on lavapipe), not the equilibrium.
        assert!(
            on_gpu.relaxed_steps > 0 && on_cpu.relaxed_steps > 0,
            "{on_gpu:?} {on_cpu:?}"
        );
        assert!(
            (gpu_energy - cpu_energy).abs() < 1e-9 * cpu_energy.abs(),
            "{gpu_energy} against {cpu_energy} (masked CG on the device: {on_device})"
        );
    }
}

#[test]
fn a_newton_solve_restarted_past_a_relaxed_step_counts_it() {
    let settings = NewtonSettings {
        rtol: 1e-9,
        atol: 0.0,
        max_iterations: 60,
        restart_every: 1,
        relax_cortex: true,
    };
    let solve = |origin: newton::Origin| {
        let mut backend = grown_shell(1.6);
        let mut linear = LinearSolver::matrix_free(backend.problem());
        let mut u = vec![0.0; backend.problem().dofs.n_free()];
        let mut restarts = Vec::new();
        let stats = newton::solve_to(
            &mut backend,
            &mut linear,
            &mut u,
            &settings,
            origin,
            &mut Default::default(),
            &mut |p| restarts.extend(p.restart.clone()),
        )
        .expect("Newton converges");
        (stats, restarts)
    };
    let (whole, restarts) = solve(newton::Origin::Start {
        reference_norm: None,
    });
    assert!(
        whole.relaxation_krylov_iterations > 0
            && whole.relaxation_krylov_iterations < whole.krylov_iterations,
        "{whole:?}"
    );
    let past = (restarts.iter())
        .find(|r| r.relaxed_steps > 0)
        .expect("a restart point after a relaxed step");
    assert!(past.relaxation_krylov_iterations > 0, "{past:?}");
    let (resumed, _) = solve(newton::Origin::Restart(past));
    assert_eq!(
        resumed,
        NewtonStats {
            factorizations: resumed.factorizations,
            ..whole
        }
    );
}
