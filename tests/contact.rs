//! The self-contact wrapper (`solve::contact`) on a real shell: its residual and tangent are the
//! derivatives of its energy, the direct solve applies the tangent's entries outside the
//! element pattern, and a state whose surface passes through itself is refused.

mod common;

use common::{Lcg, shell_problem, small_shell};
use sulcus::backend::cpu::CpuBackend;
use sulcus::backend::{Backend, StateError};
use sulcus::physics::mechanics::StressForm;
use sulcus::solve::contact::{ContactSettings, Contacting, SurfaceContact};
use sulcus::solve::krylov::{dot, norm};
use sulcus::solve::linear::LinearSolver;

/// A coarse hemi-ellipsoid with a contact distance longer than its chords beyond the
/// neighbours, so that every outer node has a pair at rest, and a small random state.
fn setup() -> (CpuBackend, SurfaceContact, Vec<f64>) {
    let problem = shell_problem(
        &small_shell(4, 1, 1, [1.0, 0.75, 1.0]),
        StressForm::Consistent,
    );
    let settings = ContactSettings {
        stiffness: 1.67e3,
        distance: 30.0,
    };
    let contact = SurfaceContact::new(&problem.mesh, settings);
    let mut rng = Lcg(7);
    let u: Vec<f64> = (0..problem.dofs.n_free())
        .map(|_| 0.05 * rng.next())
        .collect();
    (CpuBackend::new(problem), contact, u)
}

#[test]
fn the_residual_and_the_tangent_are_the_derivatives_of_the_energy() {
    let (mut backend, contact, u) = setup();
    let mut wrapped = Contacting::new(&mut backend, &contact, 0);
    let pairs = wrapped.pairs(&u).unwrap();
    assert!(pairs.len() > 20, "{} pairs", pairs.len());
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
    let (mut up, mut down, mut kv) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    wrapped.residual(&at(h), &mut up).unwrap();
    wrapped.residual(&at(-h), &mut down).unwrap();
    wrapped.apply_tangent(&u, &v, &mut kv).unwrap();
    let fd: Vec<f64> = up
        .iter()
        .zip(&down)
        .map(|(a, b)| (a - b) / (2.0 * h))
        .collect();
    let error: Vec<f64> = fd.iter().zip(&kv).map(|(a, b)| a - b).collect();
    assert!(
        norm(&error) <= 1e-6 * norm(&kv),
        "{:e}",
        norm(&error) / norm(&kv)
    );
    // The penalty is part of what the wrapper adds: without it the products differ.
    let mut bare = vec![0.0; n];
    wrapped.inner.apply_tangent(&u, &v, &mut bare).unwrap();
    let added: Vec<f64> = bare.iter().zip(&kv).map(|(a, b)| a - b).collect();
    assert!(
        norm(&added) > 1e-3 * norm(&kv),
        "the contact terms barely register"
    );
    assert!(penalty > 0.0);
    // The diagonal is the tangent's.
    let mut d = vec![0.0; n];
    wrapped.diagonal(&u, &mut d).unwrap();
    for i in (0..n).step_by(n / 17) {
        let mut e = vec![0.0; n];
        e[i] = 1.0;
        wrapped.apply_tangent(&u, &e, &mut kv).unwrap();
        assert!((kv[i] - d[i]).abs() <= 1e-12 * d[i].abs(), "K[{i}][{i}]");
    }
}

#[test]
fn the_direct_solve_inverts_the_whole_tangent() {
    let (mut backend, contact, u) = setup();
    let mut wrapped = Contacting::new(&mut backend, &contact, 0);
    assert!(!wrapped.tangent_off_pattern(&u).unwrap().is_empty());
    let n = u.len();
    let mut rng = Lcg(3);
    let b: Vec<f64> = (0..n).map(|_| rng.next()).collect();
    let mut x = vec![0.0; n];
    let mut linear = LinearSolver::direct(wrapped.problem());
    linear.solve(&mut wrapped, &u, &b, &mut x, 1e-10).unwrap();
    let mut kx = vec![0.0; n];
    wrapped.apply_tangent(&u, &x, &mut kx).unwrap();
    let residual: Vec<f64> = kx.iter().zip(&b).map(|(a, b)| a - b).collect();
    assert!(
        norm(&residual) <= 1e-9 * norm(&b),
        "{:e}",
        norm(&residual) / norm(&b)
    );
}

#[test]
fn a_state_that_passes_through_itself_is_refused() {
    let (mut backend, contact, _) = setup();
    let problem = backend.problem();
    // The cap beyond x₁ = 0.6 Ro pushed back through the plane and widened 1.5× passes through
    // the rest of the surface (as in morphometrics::self_intersection's test).
    let fold = 0.6 * 20.0;
    let mut full = vec![0.0; problem.dofs.n_dofs()];
    for (k, x) in problem.mesh.nodes.iter().enumerate() {
        if x.x > fold {
            full[3 * k] = 2.0 * (fold - x.x);
            full[3 * k + 1] = 0.5 * x.y;
            full[3 * k + 2] = 0.5 * x.z;
        }
    }
    let mut u = vec![0.0; problem.dofs.n_free()];
    problem.dofs.restrict(&full, &mut u);
    let crossings = contact.crossings(&problem.mesh, &full);
    assert!(crossings > 0);
    let mut wrapped = Contacting::new(&mut backend, &contact, 0);
    assert!(matches!(
        wrapped.energy(&u),
        Err(StateError::SurfaceCrossing { pairs }) if pairs == crossings
    ));
    // Crossings already there at the step's start are allowed.
    let mut allowing = Contacting::new(&mut backend, &contact, crossings);
    assert!(!matches!(
        allowing.energy(&u),
        Err(StateError::SurfaceCrossing { .. })
    ));
}
