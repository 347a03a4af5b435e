//! Newton's globalisation on the matrix-free path: a direction that no halving of the line
//! search makes acceptable does not end the solve while the block-Jacobi-scaled gradient
//! still descends. A solve begun afresh from a restart point takes the same iterates as the
//! solve that handed it out. A line search that accepts nothing says why.

mod common;

use common::{shell_problem, small_shell};
use sulcus::backend::cpu::CpuBackend;
use sulcus::backend::{Backend, MechanicsProblem, SparseMatrix, StateError};
use sulcus::physics::growth::{GrowthLaw, growth_stretch};
use sulcus::physics::mechanics::StressForm;
use sulcus::solve::linear::LinearSolver;
use sulcus::solve::matrix_free::tangent_diagonal;
use sulcus::solve::newton::{
    self, NewtonFailure, NewtonSettings, NewtonStats, Origin, Refusal, Restart,
};

/// A CPU backend whose tangent products are altered by `alter(inner, u, v, y)`, which writes
/// y, and its energy by `energy(inner, u)`; its residual and nodal blocks are the inner
/// backend's, and it assembles nothing.
struct AlteredTangent {
    inner: CpuBackend,
    alter: Alter,
    energy: EnergyOf,
}

/// y = the altered K(u) v, from the inner backend.
type Alter = fn(&mut CpuBackend, &[f64], &[f64], &mut [f64]) -> Result<(), StateError>;
/// The altered energy at u, from the inner backend.
type EnergyOf = fn(&mut CpuBackend, &[f64]) -> Result<f64, StateError>;

impl Backend for AlteredTangent {
    fn name(&self) -> &'static str {
        self.inner.name()
    }
    fn adapter(&self) -> String {
        self.inner.adapter()
    }
    fn problem(&self) -> &MechanicsProblem {
        self.inner.problem()
    }
    fn set_growth_stretch(&mut self, g: &[f64]) {
        self.inner.set_growth_stretch(g);
    }
    fn growth_stretch(&self) -> &[f64] {
        self.inner.growth_stretch()
    }
    fn residual(&mut self, u: &[f64], r: &mut [f64]) -> Result<(), StateError> {
        self.inner.residual(u, r)
    }
    fn energy(&mut self, u: &[f64]) -> Result<f64, StateError> {
        (self.energy)(&mut self.inner, u)
    }
    fn apply_tangent(&mut self, u: &[f64], v: &[f64], y: &mut [f64]) -> Result<(), StateError> {
        (self.alter)(&mut self.inner, u, v, y)
    }
    fn block_diagonal(&mut self, u: &[f64], blocks: &mut [f64]) -> Result<(), StateError> {
        self.inner.block_diagonal(u, blocks)
    }
    fn assemble_tangent(&mut self, _u: &[f64]) -> Option<Result<&SparseMatrix, StateError>> {
        None
    }
}

/// Tangent products K v scaled by `SOFTNESS`: CG's directions come out 1/`SOFTNESS` times too
/// long, beyond what 30 halvings can bring back.
fn too_soft(inner: CpuBackend) -> AlteredTangent {
    AlteredTangent {
        inner,
        alter: |inner, u, v, y| {
            inner.apply_tangent(u, v, y)?;
            y.iter_mut().for_each(|yi| *yi *= SOFTNESS);
            Ok(())
        },
        energy: |inner, u| inner.energy(u),
    }
}

const SOFTNESS: f64 = 1e-12;

#[test]
fn a_direction_no_halving_rescues_gives_way_to_block_jacobi_descent() {
    let problem = shell_problem(
        &small_shell(4, 1, 2, [1.0, 0.75, 1.0]),
        StressForm::Consistent,
    );
    let g = problem.uniform_cortex_stretch(growth_stretch(GrowthLaw::Sqrt, 1.2));
    let mut inner = CpuBackend::new(problem);
    inner.set_growth_stretch(&g);
    let mut backend = too_soft(inner);
    let n = backend.problem().dofs.n_free();
    let mut linear = LinearSolver::matrix_free(backend.problem());
    let mut u = vec![0.0; n];
    let start = backend.energy(&u).unwrap();
    let settings = NewtonSettings {
        rtol: 1e-10,
        atol: 0.0,
        max_iterations: 3,
        restart_every: 0,
        relax_cortex: false,
    };
    let mut energies = Vec::new();
    let result = newton::solve_to(
        &mut backend,
        &mut linear,
        &mut u,
        &settings,
        Origin::Start {
            reference_norm: None,
        },
        &mut Default::default(),
        &mut |p| energies.push(p.energy.expect("the consistent form has an energy")),
    );
    // Without the fallback: "line search failed at Newton iteration 1".
    assert!(
        matches!(
            result,
            Err(NewtonFailure::NotConverged { iterations: 3, .. })
        ),
        "{result:?}"
    );
    assert_eq!(energies.len(), 3);
    assert!(energies[0] < start, "{} against {start}", energies[0]);
    assert!(
        energies.windows(2).all(|w| w[1] < w[0]),
        "the energy falls at every step: {energies:?}"
    );
}

/// Tangent products (K − s D) v, D the tangent's diagonal and s = `DESTABILISATION`: CG under
/// block Jacobi meets negative curvature on its first direction, and Newton shifts the tangent.
fn destabilised(inner: CpuBackend) -> AlteredTangent {
    AlteredTangent {
        inner,
        alter: |inner, u, v, y| {
            inner.apply_tangent(u, v, y)?;
            let mut d = vec![0.0; v.len()];
            tangent_diagonal(inner, u, &mut d)?;
            (y.iter_mut().zip(d.iter().zip(v)))
                .for_each(|(y, (d, v))| *y -= DESTABILISATION * d * v);
            Ok(())
        },
        energy: |inner, u| inner.energy(u),
    }
}

/// Large enough for negative curvature at the first direction from Newton's second iteration
/// on (the Rayleigh quotients of D⁻¹K on the shell reach about 4).
const DESTABILISATION: f64 = 5.0;

#[test]
fn a_solve_from_a_restart_point_goes_on_as_the_solve_that_handed_it_out() {
    // A grown shell, matrix-free with the shift switched on (so that the restart points carry
    // a shift as well as the iterate and the counts), and direct. Each solve has its own
    // backend and linear solver, as a resumed run in a new process does.
    let spec = small_shell(4, 1, 2, [1.0, 0.75, 1.0]);
    let g = shell_problem(&spec, StressForm::Consistent)
        .uniform_cortex_stretch(growth_stretch(GrowthLaw::Sqrt, 1.5));
    let settings = NewtonSettings {
        rtol: 1e-10,
        atol: 0.0,
        max_iterations: 12,
        restart_every: 1,
        relax_cortex: false,
    };
    // Ends converged or at the iteration cap (the shifted steps descend slowly).
    type Outcome = Result<NewtonStats, NewtonFailure>;
    let solve = |matrix_free: bool, origin: Origin| -> (Vec<f64>, Outcome, Vec<Restart>) {
        let mut cpu = CpuBackend::new(shell_problem(&spec, StressForm::Consistent));
        cpu.set_growth_stretch(&g);
        let (mut altered, mut plain);
        let (backend, mut linear): (&mut dyn Backend, _) = if matrix_free {
            altered = destabilised(cpu);
            let linear = LinearSolver::matrix_free(altered.problem());
            (&mut altered, linear)
        } else {
            plain = cpu;
            let linear = LinearSolver::direct(plain.problem());
            (&mut plain, linear)
        };
        let mut u = vec![0.0; backend.problem().dofs.n_free()];
        let mut restarts = Vec::new();
        let seconds = &mut Default::default();
        let outcome = newton::solve_to(
            backend,
            &mut linear,
            &mut u,
            &settings,
            origin,
            seconds,
            &mut |p| {
                restarts.push(
                    p.restart
                        .clone()
                        .expect("a restart point at every iteration"),
                )
            },
        );
        (u, outcome, restarts)
    };
    for matrix_free in [true, false] {
        let fresh = Origin::Start {
            reference_norm: None,
        };
        let (u, outcome, restarts) = solve(matrix_free, fresh);
        assert!(restarts.len() >= 4, "{outcome:?}");
        if matrix_free {
            assert!(
                restarts.iter().any(|r| r.shift_level > 0.0),
                "the shift was never on"
            );
        }
        for restart in [&restarts[0], &restarts[restarts.len() / 2]] {
            let (v, resumed, later) = solve(matrix_free, Origin::Restart(restart));
            let from = restart.iterations;
            assert_eq!(v, u, "matrix-free {matrix_free}, from iteration {from}");
            // Every later restart point, counts and shift included, is the first solve's.
            assert!(
                later == restarts[from..],
                "matrix-free {matrix_free}, from iteration {from}"
            );
            // The factorisation count is the call's own.
            let counts = |o: &Outcome| {
                o.clone()
                    .map(|s| (s.iterations, s.krylov_iterations, s.residual_norm))
            };
            assert_eq!(counts(&resumed), counts(&outcome));
        }
    }
}

/// The inner backend, except that every state but the undeformed one is inadmissible
/// (`INADMISSIBLE`) or, with `inadmissible` false, has `EXCESS` more energy (more than any
/// step descends).
fn only_rest(inner: CpuBackend, inadmissible: bool) -> AlteredTangent {
    let energy: EnergyOf = match inadmissible {
        true => |inner, u| match u.iter().all(|&v| v == 0.0) {
            true => inner.energy(u),
            false => Err(INADMISSIBLE),
        },
        false => |inner, u| {
            let e = inner.energy(u)?;
            Ok(if u.iter().all(|&v| v == 0.0) {
                e
            } else {
                e + EXCESS
            })
        },
    };
    AlteredTangent {
        inner,
        alter: |inner, u, v, y| inner.apply_tangent(u, v, y),
        energy,
    }
}

const INADMISSIBLE: StateError = StateError::Inverted {
    element: 7,
    je: -0.25,
};
const EXCESS: f64 = 1e12;

#[test]
fn a_failed_line_search_says_why_along_each_direction() {
    let spec = small_shell(4, 1, 2, [1.0, 0.75, 1.0]);
    let g = shell_problem(&spec, StressForm::Consistent)
        .uniform_cortex_stretch(growth_stretch(GrowthLaw::Sqrt, 1.2));
    let settings = NewtonSettings {
        rtol: 1e-10,
        atol: 0.0,
        max_iterations: 3,
        restart_every: 0,
        relax_cortex: false,
    };
    for inadmissible in [true, false] {
        let mut inner = CpuBackend::new(shell_problem(&spec, StressForm::Consistent));
        inner.set_growth_stretch(&g);
        let mut backend = only_rest(inner, inadmissible);
        let mut linear = LinearSolver::matrix_free(backend.problem());
        let mut u = vec![0.0; backend.problem().dofs.n_free()];
        let result = newton::solve(&mut backend, &mut linear, &mut u, &settings);
        let Err(NewtonFailure::LineSearch { iteration, refused }) = &result else {
            panic!("inadmissible {inadmissible}: {result:?}");
        };
        assert_eq!(*iteration, 1);
        // The Newton direction, then the block-Jacobi-scaled gradient.
        let directions: Vec<_> = refused.iter().map(|r| r.direction).collect();
        assert_eq!(directions, ["the Newton direction", "D⁻¹(−r)"]);
        for r in refused {
            assert_eq!(r.trials, 30, "{r}");
            assert_eq!(r.smallest_alpha, 0.5f64.powi(29), "{r}");
            match inadmissible {
                true => {
                    assert_eq!(r.inadmissible, 30, "{r}");
                    assert_eq!(r.last, Refusal::Inadmissible(INADMISSIBLE));
                }
                false => {
                    assert_eq!(r.inadmissible, 0, "{r}");
                    // The excess over Armijo's bound at the shortest trial is the added
                    // energy less the tiny step's own descent.
                    let Refusal::Insufficient { quantity, excess } = r.last else {
                        panic!("{r}");
                    };
                    assert_eq!(quantity, "energy");
                    assert!((excess - EXCESS).abs() < 1e-6 * EXCESS, "{r}");
                }
            }
        }
        let message = result.unwrap_err().to_string();
        let expected = match inadmissible {
            true => "the shortest: det Fe = -2.500e-1 ≤ 0 in element 7)",
            false => "the shortest: energy 1.000e12 above Armijo's bound)",
        };
        assert!(message.contains(expected), "{message}");
        assert!(message.contains("; along D⁻¹(−r), 30 trials"), "{message}");
    }
}
