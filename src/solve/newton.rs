//! Newton's method on the backend's residual with a backtracking line search: on the energy for
//! the variational `consistent` form (Armijo), on the residual norm for the `paper` form. On the
//! variational form a factored step that needs repeated backtracking is weighed against the truncated-CG
//! step, which stays out of the near-null modes of a nearly singular tangent; on the matrix-free
//! path without the drag, CG that meets negative curvature on its first direction is retried on
//! K + σM (Levenberg–Marquardt); where no halving of its direction is accepted, the
//! block-Jacobi-scaled gradient is tried before the solve gives up. Every so many iterations
//! the solve can hand out a restart point, from which a later solve (in another process, after
//! a checkpoint) takes the same iterates.

use super::diagonal::Diagonal;
use super::linear::{LinearOutcome, LinearSolver};
use super::matrix_free::{MatrixFree, block_jacobi};
use super::relaxation::CortexRelaxation;
use crate::backend::{Backend, StateError};
use crate::linalg::direct::Symmetry;
use crate::linalg::space::{dot, norm};
use crate::physics::mechanics::StressForm;
use std::fmt;
use std::time::Instant;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NewtonSettings {
    pub rtol: f64,
    pub atol: f64,
    pub max_iterations: usize,
    /// Every this many accepted iterations (0: never) the solve hands its observer a `Restart`
    /// to go on from (`output.checkpoint_newton_every`).
    pub restart_every: usize,
    /// On the variational form, rejected trials with α ≥ ½ are retried with the cortex relaxed
    /// (`solve::relaxation`, `solver.relax_cortex`).
    pub relax_cortex: bool,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NewtonStats {
    pub iterations: usize,
    pub krylov_iterations: usize,
    pub factorizations: usize,
    pub residual_norm: f64,
    /// Steps taken with the cortex relaxed (`NewtonSettings::relax_cortex`).
    pub relaxed_steps: usize,
    /// Of `krylov_iterations`, those of the cortex relaxation's masked solves.
    pub relaxation_krylov_iterations: usize,
}

/// Wall seconds Newton solves spent, by phase, summed over every solve they were handed to
/// (failed ones too). The residual and energy at the start, and the bookkeeping, are not in it.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct NewtonSeconds {
    /// Forming the preconditioners of the Newton systems: assembled tangents and their
    /// factorisations, Chebyshev's λ_max, the multigrid levels (`LinearOutcome::setup_seconds`).
    pub preconditioner_setup: f64,
    /// The rest of the Newton systems' solves: their Krylov iterations.
    pub krylov: f64,
    /// Line searches: trial residuals and energies, the cortex relaxation's masked solves, and
    /// the fallback directions where the Newton one is refused.
    pub line_search: f64,
}

/// What Newton solves are timed by: the seconds of their phases so far, and the time after
/// which a solve stops at its next restart point (`NewtonFailure::Stopped`) rather than go on.
#[derive(Clone, Copy, Debug, Default)]
pub struct NewtonClock {
    pub seconds: NewtonSeconds,
    pub deadline: Option<Instant>,
}

impl NewtonSeconds {
    /// A Newton system solved since `start`, with what it reported.
    fn solved<T>(&mut self, start: Instant, outcome: &Result<LinearOutcome, T>) {
        let seconds = start.elapsed().as_secs_f64();
        let setup = outcome
            .as_ref()
            .map_or(0.0, |o| o.setup_seconds.min(seconds));
        self.preconditioner_setup += setup;
        self.krylov += seconds - setup;
    }
}

/// Where a Newton solve stands after an accepted iteration: for progress reports on long
/// steps (a snap-through at paper resolution can take a hundred iterations of minutes each).
#[derive(Clone, Debug, PartialEq)]
pub struct NewtonProgress {
    pub iteration: usize,
    pub residual_norm: f64,
    /// The ‖r‖ at which the solve stops.
    pub target: f64,
    /// The line search's step length α, and the update's length (α ‖δ‖ unless relaxed).
    pub alpha: f64,
    pub update_norm: f64,
    /// Whether the step was taken with the cortex relaxed.
    pub relaxed: bool,
    /// The incremental potential, on the variational `consistent` form.
    pub energy: Option<f64>,
    pub krylov_iterations: usize,
    /// Factorisations formed by this call so far.
    pub factorizations: usize,
    /// At every `restart_every`-th iteration: the solve's state, to go on from.
    pub restart: Option<Restart>,
    /// The clock's phases so far (over every solve it timed, this one's to now).
    pub seconds: NewtonSeconds,
}

/// All that a Newton solve carries from one accepted iteration to the next, so that a solve
/// begun afresh from it (another process, after a checkpoint) takes the same iterates: the
/// iterate, the counts, the forcing term's last residual norm, the stopping target and the
/// Levenberg–Marquardt shift. The residual and energy are evaluated again at u. The matrix-free
/// path keeps nothing else between iterations; a reused factorisation is dropped where a
/// restart point is handed out, so the direct path goes on from a fresh one on both sides.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Restart {
    pub u: Vec<f64>,
    pub iterations: usize,
    pub krylov_iterations: usize,
    /// ‖r‖ before the last accepted iteration (Eisenstat–Walker's ratio).
    pub previous_norm: f64,
    pub target: f64,
    /// The shift σ's level and scale (zero while it was never switched on).
    pub shift_level: f64,
    pub shift_scale: f64,
    /// `NewtonStats::relaxed_steps` and `relaxation_krylov_iterations` so far (zero in a
    /// checkpoint written before they were kept).
    #[serde(default)]
    pub relaxed_steps: usize,
    #[serde(default)]
    pub relaxation_krylov_iterations: usize,
}

/// Where a Newton solve begins.
#[derive(Clone, Copy, Debug)]
pub enum Origin<'a> {
    /// From the u given, with the relative tolerance taken against `reference_norm` where
    /// given (the residual before a predictor moved u, so that a good start is not held to a
    /// tighter target).
    Start { reference_norm: Option<f64> },
    /// From a restart point of an earlier solve of the same problem (u is set from it).
    Restart(&'a Restart),
}

#[derive(Clone, Debug, PartialEq)]
pub enum NewtonFailure {
    NotConverged {
        iterations: usize,
        residual_norm: f64,
    },
    /// No trial along any direction tried was accepted; `refused` says why, per direction.
    LineSearch {
        iteration: usize,
        refused: Vec<Refusals>,
    },
    Inverted(StateError),
    Linear(String),
    /// Past `NewtonClock::deadline`, just after handing out the restart point of `iteration`.
    Stopped {
        iteration: usize,
    },
}

impl fmt::Display for NewtonFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NewtonFailure::NotConverged {
                iterations,
                residual_norm,
            } => {
                write!(
                    f,
                    "Newton did not converge in {iterations} iterations (|r| = {residual_norm:.3e})"
                )
            }
            NewtonFailure::LineSearch { iteration, refused } => {
                write!(f, "line search failed at Newton iteration {iteration}")?;
                for (i, r) in refused.iter().enumerate() {
                    write!(f, "{} {r}", if i == 0 { ":" } else { ";" })?;
                }
                Ok(())
            }
            NewtonFailure::Inverted(e) => write!(f, "{e}"),
            NewtonFailure::Linear(m) => write!(f, "{m}"),
            NewtonFailure::Stopped { iteration } => {
                write!(
                    f,
                    "stopped at the deadline after Newton iteration {iteration}"
                )
            }
        }
    }
}

/// Why a line search along one direction accepted none of its trials.
#[derive(Clone, Debug, PartialEq)]
pub struct Refusals {
    /// The direction: "the Newton direction", "the CG direction", "D⁻¹(−r)".
    pub direction: &'static str,
    pub trials: usize,
    /// The shortest trial's α.
    pub smallest_alpha: f64,
    /// Trials at which an element inverted or the surface crossed itself.
    pub inadmissible: usize,
    /// The shortest trial's refusal.
    pub last: Refusal,
}

/// Why the line search refused one trial state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Refusal {
    Inadmissible(StateError),
    /// The energy (variational form) or the residual norm ended this far above Armijo's bound.
    Insufficient {
        quantity: &'static str,
        excess: f64,
    },
}

impl fmt::Display for Refusals {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "along {}, {} trials down to α = {:.3e} ({} inadmissible, the shortest: ",
            self.direction, self.trials, self.smallest_alpha, self.inadmissible
        )?;
        match self.last {
            Refusal::Inadmissible(e) => write!(f, "{e})"),
            Refusal::Insufficient { quantity, excess } => {
                write!(f, "{quantity} {excess:.3e} above Armijo's bound)")
            }
        }
    }
}

/// Halvings the line search tries before it gives up. Near a snap-through, CG under the
/// V-cycle can return directions 400 times the shell's size (the near-null modes amplified), so
/// twelve halvings were not enough and the step was cut instead (BENCHMARKS.md, "Snap-through
/// steps"); a descent direction always passes Armijo once α is small enough.
const MAX_BACKTRACKS: usize = 30;
/// Levenberg–Marquardt on the matrix-free path, in units of the tangent's mean diagonal per
/// unit volume: the first shift where CG meets negative curvature on its first direction, the
/// factor it grows by while CG still does (at most `MAX_SHIFTS` times per iteration), and the
/// level below which it is dropped again (it falls by the same factor after each full step).
const SHIFT_START: f64 = 1e-2;
const SHIFT_GROWTH: f64 = 4.0;
const MAX_SHIFTS: usize = 6;
const SHIFT_FLOOR: f64 = 1e-4;
/// An update larger than this fraction of the new state refreshes the factorisation.
const LARGE_UPDATE: f64 = 0.25;
/// Armijo's sufficient-decrease constant.
const ARMIJO: f64 = 1e-4;

pub fn symmetry_of(form: StressForm) -> Symmetry {
    match form {
        StressForm::Consistent => Symmetry::Symmetric,
        StressForm::Paper => Symmetry::General,
    }
}

/// Solves r(u) = 0 from the given u (updated in place), to ‖r‖ ≤ max(atol, rtol ‖r(u₀)‖).
pub fn solve(
    backend: &mut dyn Backend,
    linear: &mut LinearSolver,
    u: &mut [f64],
    settings: &NewtonSettings,
) -> Result<NewtonStats, NewtonFailure> {
    let origin = Origin::Start {
        reference_norm: None,
    };
    let mut clock = NewtonClock::default();
    solve_to(
        backend,
        linear,
        u,
        settings,
        origin,
        &mut clock,
        &mut |_| {},
    )
}

/// As `solve`, from `origin`, timed by `clock`, with `observe` told of each accepted
/// iteration.
pub fn solve_to(
    backend: &mut dyn Backend,
    linear: &mut LinearSolver,
    u: &mut [f64],
    settings: &NewtonSettings,
    origin: Origin,
    clock: &mut NewtonClock,
    observe: &mut dyn FnMut(&NewtonProgress),
) -> Result<NewtonStats, NewtonFailure> {
    let seconds = &mut clock.seconds;
    if let Origin::Restart(restart) = origin {
        u.copy_from_slice(&restart.u);
    }
    let n = u.len();
    let variational = backend.problem().form == StressForm::Consistent;
    let factorizations_before = linear.factorizations();
    let mut r = vec![0.0; n];
    backend
        .residual(u, &mut r)
        .map_err(NewtonFailure::Inverted)?;
    let mut energy = if variational {
        backend.energy(u).map_err(NewtonFailure::Inverted)?
    } else {
        0.0
    };
    let mut r_norm = norm(&r);
    let mut stats = NewtonStats {
        residual_norm: r_norm,
        ..Default::default()
    };
    let (target, mut previous_norm, mut marquardt) =
        starting_point(backend, settings, origin, &mut stats);
    let mut delta = vec![0.0; n];
    let mut eta: f64 = 1e-2;
    // Where the drag already shifts the tangent by ξM/Δt, a snap-through's CG iterations at
    // negative curvature still make headway, and the shift only slows it (ellipsoid-radial-07 at
    // n = 24, the first folding step: unfinished after 143 iterations and 317 s with it, 105
    // iterations and 104 s without).
    let shifts = variational
        && matches!(linear, LinearSolver::MatrixFree(_))
        && backend.tangent_shift().is_none();
    let mut relaxation = (settings.relax_cortex && variational)
        .then(|| CortexRelaxation::new(backend.problem()))
        .flatten()
        .map(|cortex| Relaxation {
            cortex,
            krylov_iterations: 0,
        });
    while r_norm > target {
        if stats.iterations == settings.max_iterations {
            return Err(NewtonFailure::NotConverged {
                iterations: stats.iterations,
                residual_norm: r_norm,
            });
        }
        // Eisenstat–Walker forcing (choice 2, γ = 0.9, α = 2), safeguarded so that the last
        // step still reaches the tolerance.
        if stats.iterations > 0 {
            eta = (0.9 * (r_norm / previous_norm).powi(2)).min(1e-2);
        }
        let rtol = eta.max(0.25 * target / r_norm).min(1e-2);
        let minus_r: Vec<f64> = r.iter().map(|v| -v).collect();
        newton_direction(
            (backend, linear),
            (u, &minus_r, rtol),
            (&mut marquardt, shifts),
            &mut delta,
            (seconds, &mut stats.krylov_iterations),
        )?;
        let current = Point { r_norm, energy };
        let searching = Instant::now();
        let (step, refused) = search(
            backend,
            linear,
            (u, &r, &minus_r),
            (current, variational),
            (&mut delta, rtol),
            relaxation.as_mut(),
            &mut stats.krylov_iterations,
        )?;
        seconds.line_search += searching.elapsed().as_secs_f64();
        if let Some(relaxation) = relaxation.as_mut() {
            let masked = std::mem::take(&mut relaxation.krylov_iterations);
            stats.krylov_iterations += masked;
            stats.relaxation_krylov_iterations += masked;
        }
        stats.iterations += 1;
        let Some(step) = step else {
            linear.invalidate();
            return Err(NewtonFailure::LineSearch {
                iteration: stats.iterations,
                refused,
            });
        };
        // After a large update (the first step from rest, say) the tangent has changed too
        // much for the old factorisation to precondition it well.
        let update_norm = step.update_norm(u, &delta);
        stats.relaxed_steps += usize::from(step.relaxed);
        if update_norm > LARGE_UPDATE * norm(&step.u) {
            linear.invalidate();
        }
        if step.alpha == 1.0 {
            marquardt.lower();
        }
        u.copy_from_slice(&step.u);
        r = step.r;
        previous_norm = r_norm;
        r_norm = step.point.r_norm;
        energy = step.point.energy;
        let restart = (settings.restart_every > 0
            && stats.iterations.is_multiple_of(settings.restart_every))
        .then(|| {
            linear.invalidate();
            Restart::at(u, &stats, (previous_norm, target), &marquardt)
        });
        let handed_out = restart.is_some();
        observe(&NewtonProgress {
            iteration: stats.iterations,
            residual_norm: r_norm,
            target,
            alpha: step.alpha,
            update_norm,
            relaxed: step.relaxed,
            energy: variational.then_some(energy),
            krylov_iterations: stats.krylov_iterations,
            factorizations: linear.factorizations() - factorizations_before,
            restart,
            seconds: *seconds,
        });
        // Where the observer has the restart point, an unfinished solve can stop and be taken
        // up again from it.
        let late = clock.deadline.is_some_and(|d| Instant::now() >= d);
        if handed_out && late && r_norm > target {
            return Err(NewtonFailure::Stopped {
                iteration: stats.iterations,
            });
        }
    }
    stats.residual_norm = r_norm;
    stats.factorizations = linear.factorizations() - factorizations_before;
    Ok(stats)
}

/// The solve's target residual norm, the residual norm before this iteration and the shift:
/// fresh from the first residual (in `stats`), or the restart's.
fn starting_point(
    backend: &mut dyn Backend,
    settings: &NewtonSettings,
    origin: Origin,
    stats: &mut NewtonStats,
) -> (f64, f64, Marquardt) {
    match origin {
        Origin::Start { reference_norm } => (
            settings
                .atol
                .max(settings.rtol * reference_norm.unwrap_or(stats.residual_norm)),
            stats.residual_norm,
            Marquardt::default(),
        ),
        Origin::Restart(restart) => {
            stats.iterations = restart.iterations;
            stats.krylov_iterations = restart.krylov_iterations;
            stats.relaxed_steps = restart.relaxed_steps;
            stats.relaxation_krylov_iterations = restart.relaxation_krylov_iterations;
            let marquardt = Marquardt::resumed(backend, restart);
            (restart.target, restart.previous_norm, marquardt)
        }
    }
}

/// The Newton direction δ of K δ = −r to relative residual `rtol`, Marquardt's σ raised while
/// CG stops at negative curvature on its first direction (where `shifts`).
fn newton_direction(
    (backend, linear): (&mut dyn Backend, &mut LinearSolver),
    (u, minus_r, rtol): (&[f64], &[f64], f64),
    (marquardt, shifts): (&mut Marquardt, bool),
    delta: &mut [f64],
    (seconds, krylov_iterations): (&mut NewtonSeconds, &mut usize),
) -> Result<(), NewtonFailure> {
    let mut system = |backend: &mut dyn Backend, marquardt: &Marquardt, delta: &mut [f64]| {
        let start = Instant::now();
        let solved = marquardt.solve(backend, linear, u, minus_r, delta, rtol);
        seconds.solved(start, &solved);
        solved
    };
    let mut outcome = match system(backend, marquardt, delta) {
        Ok(o) => o,
        // The direct solve's GMRES can stall on the contact pairs' exact Hessians where the
        // factored positive parts precondition them poorly: the step is then solved on
        // the positive parts rather than cut.
        Err(_) if backend.convexify_tangent() => {
            system(backend, marquardt, delta).map_err(NewtonFailure::Linear)?
        }
        Err(e) => return Err(NewtonFailure::Linear(e)),
    };
    *krylov_iterations += outcome.iterations;
    // Negative curvature on CG's first direction: it returns the preconditioned gradient,
    // of no particular length, and (K + σM) δ = −r with σ raised until CG gets further is a
    // step of the right length. After one CG step or more its iterate minimises the model
    // over a subspace where the model is convex, and is kept (shifting those as well cost
    // the bench's growth step at n = 32 a third more Krylov iterations, BENCHMARKS.md).
    let first_direction =
        |o: &super::linear::LinearOutcome| o.negative_curvature && o.iterations == 1;
    let mut tries = 0;
    while shifts && first_direction(&outcome) && tries < MAX_SHIFTS {
        marquardt
            .raise(backend, u)
            .map_err(NewtonFailure::Inverted)?;
        outcome = system(backend, marquardt, delta).map_err(NewtonFailure::Linear)?;
        *krylov_iterations += outcome.iterations;
        tries += 1;
    }
    Ok(())
}

/// The line search along δ and, where a factored step needs two halvings or more, or no
/// halving makes the step acceptable, along the truncated CG direction and D⁻¹(−r): the step
/// taken (δ becomes the direction it went along) and why each direction was refused.
fn search(
    backend: &mut dyn Backend,
    linear: &LinearSolver,
    (u, r, minus_r): (&[f64], &[f64], &[f64]),
    (current, variational): (Point, bool),
    (delta, rtol): (&mut Vec<f64>, f64),
    mut relaxation: Option<&mut Relaxation>,
    krylov_iterations: &mut usize,
) -> Result<(Option<Step>, Vec<Refusals>), NewtonFailure> {
    let n = u.len();
    let mut refused = Vec::new();
    let mut step = line_search(
        backend,
        u,
        r,
        current,
        variational,
        ("the Newton direction", delta),
        relaxation.as_deref_mut(),
    )
    .map_err(|r| refused.push(r))
    .ok();
    // A factored Newton step that needs two or more halvings has left the region where the
    // quadratic model holds: near a singular tangent (the grown cortex at rest, say) it can
    // be many times too long. CG stopped at the forcing tolerance or at negative
    // curvature does not resolve the near-null modes; where its step ends lower, it is taken.
    // (One halving is common on hard time steps and not worth a CG solve.)
    if variational
        && matches!(linear, LinearSolver::Direct(_))
        && step.as_ref().is_none_or(|s| s.alpha < 0.5)
    {
        let mut truncated = MatrixFree::for_form(StressForm::Consistent);
        let mut cg_delta = vec![0.0; n];
        if let Ok(o) = truncated.solve(backend, u, minus_r, &mut cg_delta, rtol) {
            *krylov_iterations += o.iterations;
            let cg_step = line_search(
                backend,
                u,
                r,
                current,
                variational,
                ("the CG direction", &mut cg_delta),
                relaxation.as_deref_mut(),
            )
            .map_err(|r| refused.push(r))
            .ok();
            if let Some(c) = cg_step
                && step
                    .as_ref()
                    .is_none_or(|s| c.point.energy < s.point.energy)
            {
                step = Some(c);
                *delta = cg_delta;
            }
        }
    }
    // On the matrix-free path a snap-through can hand the line search a direction that no
    // halving makes acceptable (ellipsoid-radial-07 at n = 64: the first folding step was
    // thrown away at Newton iteration 41 of one run and 170 of another, and cut). Before
    // giving up, the step tries D⁻¹(−r), D the tangent's nodal blocks: a descent direction
    // of local length wherever the blocks are positive definite.
    if step.is_none() && variational && matches!(linear, LinearSolver::MatrixFree(_)) {
        let mut descent = vec![0.0; n];
        block_jacobi(backend, u, minus_r, &mut descent).map_err(NewtonFailure::Inverted)?;
        step = line_search(
            backend,
            u,
            r,
            current,
            variational,
            ("D⁻¹(−r)", &mut descent),
            relaxation,
        )
        .map_err(|r| refused.push(r))
        .ok();
        if step.is_some() {
            *delta = descent;
        }
    }
    Ok((step, refused))
}

impl Step {
    /// ‖u_new − u‖: α‖δ‖, or the distance moved where the relaxation moved the cortex too.
    fn update_norm(&self, u: &[f64], delta: &[f64]) -> f64 {
        match self.relaxed {
            false => self.alpha * norm(delta),
            true => (self.u.iter().zip(u))
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt(),
        }
    }
}

impl Restart {
    /// The point to take the solve up again from: u, the counts so far, the last residual norm
    /// and the target, and the shift.
    fn at(
        u: &[f64],
        stats: &NewtonStats,
        (previous_norm, target): (f64, f64),
        marquardt: &Marquardt,
    ) -> Self {
        Restart {
            u: u.to_vec(),
            iterations: stats.iterations,
            krylov_iterations: stats.krylov_iterations,
            previous_norm,
            target,
            shift_level: marquardt.level,
            shift_scale: marquardt.scale,
            relaxed_steps: stats.relaxed_steps,
            relaxation_krylov_iterations: stats.relaxation_krylov_iterations,
        }
    }
}

/// The shift σ of Levenberg–Marquardt over one Newton solve: none until CG first meets negative
/// curvature on its first direction.
#[derive(Default)]
struct Marquardt {
    /// σ as a multiple of `scale`.
    level: f64,
    /// The mean diagonal of the tangent per unit volume, Σ Kᵢᵢ / Σ Vᵢ, at the first need.
    scale: f64,
    volumes: Vec<f64>,
    /// σ Vᵢ.
    shift: Vec<f64>,
}

impl Marquardt {
    /// δ with (K + σM) δ = b, or K δ = b while σ = 0.
    fn solve(
        &self,
        backend: &mut dyn Backend,
        linear: &mut LinearSolver,
        u: &[f64],
        b: &[f64],
        delta: &mut [f64],
        rtol: f64,
    ) -> Result<super::linear::LinearOutcome, String> {
        if self.level == 0.0 {
            return linear.solve(backend, u, b, delta, rtol);
        }
        let mut shifted = Diagonal::shift(backend, &self.shift);
        linear.solve(&mut shifted, u, b, delta, rtol)
    }

    /// The shift where a restart point left it.
    fn resumed(backend: &dyn Backend, restart: &Restart) -> Self {
        let mut m = Marquardt::default();
        if restart.shift_scale > 0.0 {
            m.volumes = backend.problem().lumped_volumes();
            m.scale = restart.shift_scale;
            m.level = restart.shift_level;
            m.set_shift();
        }
        m
    }

    /// Switches σ on, or raises it.
    fn raise(&mut self, backend: &mut dyn Backend, u: &[f64]) -> Result<(), StateError> {
        if self.volumes.is_empty() {
            self.volumes = backend.problem().lumped_volumes();
            let mut d = vec![0.0; u.len()];
            super::matrix_free::tangent_diagonal(backend, u, &mut d)?;
            self.scale = d.iter().sum::<f64>() / self.volumes.iter().sum::<f64>();
        }
        self.level = if self.level == 0.0 {
            SHIFT_START
        } else {
            SHIFT_GROWTH * self.level
        };
        self.set_shift();
        Ok(())
    }

    /// After a full step: σ falls, and goes once it is below `SHIFT_FLOOR`.
    fn lower(&mut self) {
        if self.level == 0.0 {
            return;
        }
        self.level /= SHIFT_GROWTH;
        if self.level < SHIFT_FLOOR {
            self.level = 0.0;
        }
        self.set_shift();
    }

    fn set_shift(&mut self) {
        let sigma = self.level * self.scale;
        self.shift = self.volumes.iter().map(|v| sigma * v).collect();
    }
}

/// The residual norm and (variational form) the energy at a state.
#[derive(Clone, Copy, Debug)]
struct Point {
    r_norm: f64,
    energy: f64,
}

/// An accepted step u + α δ (or that trial with the cortex relaxed) with its residual.
struct Step {
    alpha: f64,
    u: Vec<f64>,
    r: Vec<f64>,
    point: Point,
    relaxed: bool,
}

/// The cortex relaxation of a Newton solve and the Krylov iterations its masked solves took.
struct Relaxation {
    cortex: CortexRelaxation,
    krylov_iterations: usize,
}

/// Trials at least this long that the line search rejects are retried with the cortex relaxed:
/// two relaxations per line search at most (α = 1 and ½), each as dear as a few Newton
/// iterations.
const RELAX_FROM_ALPHA: f64 = 0.5;

/// Backtracking along δ from u (α = 1, ½, ¼, …): Armijo on the energy for the variational
/// form, on the residual norm otherwise. δ is reversed first where it climbs the energy. With
/// a cortex relaxation, a rejected trial with α ≥ ½ is retried relaxed before α halves.
fn line_search(
    backend: &mut dyn Backend,
    u: &[f64],
    r: &[f64],
    current: Point,
    variational: bool,
    (direction, delta): (&'static str, &mut [f64]),
    mut relaxation: Option<&mut Relaxation>,
) -> Result<Step, Refusals> {
    let mut slope = dot(r, delta);
    // With an indefinite tangent (past a bifurcation) the Newton direction can climb the
    // energy towards a saddle; its reverse descends towards a stable state.
    if variational && slope > 0.0 {
        delta.iter_mut().for_each(|d| *d = -*d);
        slope = -slope;
    }
    let n = u.len();
    let mut trial = vec![0.0; n];
    let mut r_trial = vec![0.0; n];
    let mut alpha = 1.0;
    let mut refusals = Refusals {
        direction,
        trials: 0,
        smallest_alpha: alpha,
        inadmissible: 0,
        last: Refusal::Insufficient {
            quantity: "energy",
            excess: 0.0,
        },
    };
    let insufficient = |quantity, excess| Refusal::Insufficient { quantity, excess };
    for _ in 0..MAX_BACKTRACKS {
        for i in 0..n {
            trial[i] = u[i] + alpha * delta[i];
        }
        let accepted = if variational {
            // The energy judges first; the residual, which costs more, is evaluated only for a
            // step the energy accepts or cannot judge (most trials near a snap-through are
            // rejected: the line search halves 2–11 times).
            backend
                .energy(&trial)
                .map_err(Refusal::Inadmissible)
                .and_then(|e| {
                    let bound = current.energy + ARMIJO * alpha * slope;
                    let armijo = slope < 0.0 && e <= bound;
                    // Near convergence energy differences drown in round-off; then the residual
                    // decides.
                    let flat =
                        (e - current.energy).abs() <= 1e-12 * current.energy.abs().max(1e-300);
                    if !(armijo || flat || slope >= 0.0) {
                        return Err(insufficient("energy", e - bound));
                    }
                    backend
                        .residual(&trial, &mut r_trial)
                        .map_err(Refusal::Inadmissible)?;
                    let trial_norm = norm(&r_trial);
                    // A direction orthogonal to the gradient: the residual norm judges the step.
                    let residual_bound = match slope >= 0.0 {
                        true => (1.0 - ARMIJO * alpha) * current.r_norm,
                        false => current.r_norm,
                    };
                    let orthogonal = slope >= 0.0 && trial_norm <= residual_bound;
                    (armijo || orthogonal || (flat && trial_norm < current.r_norm))
                        .then_some((trial_norm, e))
                        .ok_or(insufficient("residual norm", trial_norm - residual_bound))
                })
        } else {
            backend
                .residual(&trial, &mut r_trial)
                .map_err(Refusal::Inadmissible)
                .and_then(|()| {
                    let trial_norm = norm(&r_trial);
                    let bound = (1.0 - ARMIJO * alpha) * current.r_norm;
                    (trial_norm <= bound)
                        .then_some((trial_norm, 0.0))
                        .ok_or(insufficient("residual norm", trial_norm - bound))
                })
        };
        match accepted {
            Ok((r_norm, energy)) => {
                return Ok(Step {
                    alpha,
                    u: trial,
                    r: r_trial,
                    point: Point { r_norm, energy },
                    relaxed: false,
                });
            }
            Err(refusal) => {
                refusals.trials += 1;
                refusals.smallest_alpha = alpha;
                refusals.inadmissible += matches!(refusal, Refusal::Inadmissible(_)) as usize;
                refusals.last = refusal;
            }
        }
        if let Some(relaxation) = relaxation.as_deref_mut()
            && variational
            && slope < 0.0
            && alpha >= RELAX_FROM_ALPHA
            && let Some(relaxed) = relaxation.cortex.relaxed(backend, u, delta, alpha)
        {
            relaxation.krylov_iterations += relaxed.krylov_iterations;
            if relaxed.energy <= current.energy + ARMIJO * alpha * slope
                && backend.residual(&relaxed.u, &mut r_trial).is_ok()
            {
                return Ok(Step {
                    alpha,
                    u: relaxed.u,
                    point: Point {
                        r_norm: norm(&r_trial),
                        energy: relaxed.energy,
                    },
                    r: r_trial,
                    relaxed: true,
                });
            }
        }
        alpha *= 0.5;
    }
    Err(refusals)
}
