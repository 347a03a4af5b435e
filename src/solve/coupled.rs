//! One time step of the coupled problem (design.md "Coupling and time"), staggered: the cells
//! move on the configuration at the start of the step, then f(c) and g(f) follow at every
//! quadrature point, then Newton finds the mechanical equilibrium of the new growth. A step
//! fails, for the stepper to cut, when the transport or Newton fails, when f would pass
//! `growth.f_max`, or when f would grow by more than the cap on its increment.

use super::contact::{Contacting, SurfaceContact};
use super::damping::Damped;
use super::linear::LinearSolver;
use super::nested::CoarsePredictor;
use super::newton::{self, NewtonProgress, NewtonSettings};
use crate::backend::transport::Transport;
use crate::backend::{Backend, SparseMatrix};
use crate::fem::geometry::interpolate_to_points;
use crate::physics::growth::{GrowthLaw, growth_factor, growth_stretch};
use crate::physics::mechanics::StressForm;

/// The state of a run at one time.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct State {
    pub t: f64,
    /// Displacement at the free dofs (empty without mechanics).
    pub u: Vec<f64>,
    /// du/dt over the last step (zeros at the start): the predictor of the next step's u.
    pub u_rate: Vec<f64>,
    /// c at every node, where transport runs.
    pub c: Option<Vec<f64>>,
    /// f and g at every quadrature point.
    pub f: Vec<f64>,
    pub g: Vec<f64>,
}

/// Where f comes from.
pub enum GrowthSource {
    /// f = 1 + (f(t) − 1)(1 + ξ) in the cortex, with ξ the imperfection at each point.
    Prescribed {
        f_of_t: Box<dyn Fn(f64) -> f64>,
        perturbation: Vec<f64>,
    },
    /// f = max(1, c / c_cr) in the cortex (paper eq. 1b), c_cr at each point.
    Cells { c_cr: Vec<f64> },
}

pub struct GrowthModel {
    pub law: GrowthLaw,
    pub f_max: f64,
    /// The largest change of f at any point in one step, if capped.
    pub max_increment: Option<f64>,
    /// Whether each quadrature point lies in the cortex.
    pub cortex: Vec<bool>,
    pub source: GrowthSource,
}

impl GrowthModel {
    /// f at every quadrature point at time t with cells c (every node).
    pub fn f(&self, t: f64, c: Option<&[f64]>, mesh: &crate::mesh::Mesh) -> Vec<f64> {
        match &self.source {
            GrowthSource::Prescribed {
                f_of_t,
                perturbation,
            } => {
                let f = f_of_t(t);
                (self.cortex.iter().zip(perturbation))
                    .map(|(&cortex, &xi)| {
                        if cortex {
                            1.0 + (f - 1.0) * (1.0 + xi)
                        } else {
                            1.0
                        }
                    })
                    .collect()
            }
            GrowthSource::Cells { c_cr } => {
                let c = interpolate_to_points(mesh, c.expect("cells drive growth"));
                (self.cortex.iter().zip(c.iter().zip(c_cr)))
                    .map(
                        |(&cortex, (&c, &c_cr))| {
                            if cortex { growth_factor(c, c_cr) } else { 1.0 }
                        },
                    )
                    .collect()
            }
        }
    }
}

/// The growth-mechanics part: a backend and its Newton solver.
pub struct Mechanics {
    pub backend: Box<dyn Backend>,
    pub linear: LinearSolver,
    pub settings: NewtonSettings,
    /// The drag of `mechanics.damping`, where it is on.
    pub drag: Option<Drag>,
    /// The self-contact of `mechanics.contact`, where it is on.
    pub contact: Option<SurfaceContact>,
    /// The coarse predictor of `solver.coarse_predictor`, where it is on.
    pub coarse: Option<Box<CoarsePredictor>>,
}

/// What the drag term needs besides Δt and uₙ.
pub struct Drag {
    /// ξ Vₐ at each free dof.
    pub xi_volume: Vec<f64>,
    /// For an assembled tangent, made at its first use (matrix-free runs need none).
    pub assembly: Option<DragAssembly>,
}

/// Room for K + (ξ/Δt) M and where its diagonal entries sit.
pub struct DragAssembly {
    pub diagonal_positions: Vec<usize>,
    pub tangent: SparseMatrix,
}

impl DragAssembly {
    pub fn new(problem: &crate::backend::MechanicsProblem) -> Self {
        let pattern = problem.pattern();
        DragAssembly {
            diagonal_positions: (0..problem.dofs.n_free())
                .map(|i| pattern.position(i, i))
                .collect(),
            tangent: SparseMatrix::zeros(pattern.clone()),
        }
    }
}

impl Drag {
    pub fn new(problem: &crate::backend::MechanicsProblem, xi: f64) -> Self {
        Drag {
            xi_volume: problem.lumped_volumes().iter().map(|v| xi * v).collect(),
            assembly: None,
        }
    }
}

impl Mechanics {
    /// The equilibrium u of the step from `start` under the growth stretch g (left set on the
    /// backend), from the better of the extrapolation and the coarse predictor's state, with the
    /// coarse predictor's corrections where Newton's steps fall short (`solve::nested`).
    pub fn equilibrate(
        &mut self,
        start: &Start,
        g: &[f64],
        u: &mut Vec<f64>,
        observe: &mut dyn FnMut(&NewtonProgress),
    ) -> Result<Equilibrium, newton::NewtonFailure> {
        let coarse = self.coarse.as_mut().map(|c| c.predict(start, g));
        let guesses = Guesses {
            start,
            coarse: coarse.as_ref().and_then(|c| c.as_deref()),
        };
        let solved = self.solve(&guesses, start.u, g, u, observe)?;
        Ok(Equilibrium {
            coarse_converged: coarse.as_ref().map(Option::is_some),
            ..solved
        })
    }

    /// Newton on the step's incremental potential with the drag anchored at `anchor` (uₙ, or
    /// the tilted anchor of a coarse correction) from the better of `guesses`.
    pub(crate) fn solve(
        &mut self,
        guesses: &Guesses,
        anchor: &[f64],
        g: &[f64],
        u: &mut Vec<f64>,
        observe: &mut dyn FnMut(&NewtonProgress),
    ) -> Result<Equilibrium, newton::NewtonFailure> {
        let Mechanics {
            backend,
            linear,
            settings,
            drag,
            contact,
            coarse,
        } = self;
        backend.set_growth_stretch(g);
        let dt = guesses.start.dt;
        let mut correct = |u: &[f64], r: &[f64]| coarse.as_mut()?.correct(dt, g, u, r);
        let newton = Newton {
            linear,
            settings,
            correct: &mut correct,
            observe,
        };
        match drag {
            Some(drag) => {
                let coefficient: Vec<f64> = drag.xi_volume.iter().map(|v| v / dt).collect();
                let mut damped = Damped {
                    inner: backend.as_mut(),
                    coefficient: &coefficient,
                    start: anchor,
                    assembly: &mut drag.assembly,
                };
                equilibrium(&mut damped, contact.as_ref(), newton, guesses, u)
            }
            None => equilibrium(backend.as_mut(), contact.as_ref(), newton, guesses, u),
        }
    }

    /// r(u) without the drag (self-contact included), under the growth stretch set last.
    pub(crate) fn residual_without_drag(&mut self, u: &[f64]) -> Option<Vec<f64>> {
        let mut r = vec![0.0; u.len()];
        match &self.contact {
            Some(contact) => {
                let full = self.full(u);
                let allowed = contact.crossings(&self.backend.problem().mesh, &full);
                let mut contacting = Contacting::new(self.backend.as_mut(), contact, allowed);
                contacting.residual(u, &mut r).ok()?;
            }
            None => self.backend.residual(u, &mut r).ok()?,
        }
        Some(r)
    }

    /// The Newton iterations of the coarse predictors so far, every coarser level's.
    pub fn coarse_newton_iterations(&self) -> usize {
        self.coarse.as_ref().map_or(0, |c| {
            c.newton_iterations + c.mechanics.coarse_newton_iterations()
        })
    }

    /// The displacement at every dof.
    pub fn full(&self, u: &[f64]) -> Vec<f64> {
        let dofs = &self.backend.problem().dofs;
        let mut full = vec![0.0; dofs.n_dofs()];
        dofs.expand(u, &mut full);
        full
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepStats {
    /// Where the mechanics' Newton solve started; none without mechanics.
    pub origin: Option<Origin>,
    /// Whether the coarse predictor converged; none without one.
    pub coarse_converged: Option<bool>,
    pub newton_iterations: usize,
    /// The coarse predictors' Newton iterations, on every coarser level.
    pub coarse_newton_iterations: usize,
    pub krylov_iterations: usize,
    pub residual_norm: f64,
}

pub struct Coupled {
    pub mesh: std::sync::Arc<crate::mesh::Mesh>,
    pub mechanics: Option<Mechanics>,
    pub transport: Option<Transport>,
    pub growth: GrowthModel,
}

impl Coupled {
    /// The state after a step Δt from `s`, or why the step failed; `observe` is told of each
    /// accepted Newton iteration.
    pub fn attempt(
        &mut self,
        s: &State,
        dt: f64,
        observe: &mut dyn FnMut(&NewtonProgress),
    ) -> Result<(State, StepStats), String> {
        let t = s.t + dt;
        let u_full = self.mechanics.as_ref().map(|m| m.full(&s.u));
        let c = match (&mut self.transport, &s.c) {
            (Some(tr), Some(c_old)) => Some(
                tr.step(u_full.as_deref(), c_old, dt)
                    .map_err(|e| e.to_string())?,
            ),
            _ => None,
        };
        let f = self.growth.f(t, c.as_deref(), &self.mesh);
        let (q_max, f_peak) = f
            .iter()
            .enumerate()
            .fold((0, 1.0), |m, (q, &v)| if v > m.1 { (q, v) } else { m });
        if f_peak > self.growth.f_max {
            let what = if self.growth.law == GrowthLaw::Paper {
                "growth law singular"
            } else {
                "growth reached growth.f_max"
            };
            return Err(format!(
                "{what} (f = {f_peak:.6} > growth.f_max = {} at element {}, t = {t:.6e})",
                self.growth.f_max,
                q_max / crate::fem::hex::QPS
            ));
        }
        if let Some(cap) = self.growth.max_increment {
            let df = f.iter().zip(&s.f).map(|(a, b)| a - b).fold(0.0, f64::max);
            if df > cap {
                return Err(format!(
                    "growth increment Δf = {df:.3e} > time.max_growth_increment = {cap}"
                ));
            }
        }
        let g: Vec<f64> = f
            .iter()
            .map(|&f| growth_stretch(self.growth.law, f))
            .collect();
        let mut stats = StepStats::default();
        let mut u = s.u.clone();
        if let Some(m) = &mut self.mechanics {
            let start = Start {
                u: &s.u,
                u_rate: &s.u_rate,
                dt,
            };
            let coarse_before = m.coarse_newton_iterations();
            let solved = m.equilibrate(&start, &g, &mut u, observe);
            stats.coarse_newton_iterations = m.coarse_newton_iterations() - coarse_before;
            match solved {
                Ok(e) => {
                    stats.newton_iterations = e.newton.iterations;
                    stats.krylov_iterations = e.newton.krylov_iterations;
                    stats.residual_norm = e.newton.residual_norm;
                    stats.origin = Some(e.origin);
                    stats.coarse_converged = e.coarse_converged;
                }
                Err(e) => {
                    m.linear.invalidate();
                    m.backend.set_growth_stretch(&s.g);
                    return Err(e.to_string());
                }
            }
        }
        let u_rate = (u.iter().zip(&s.u)).map(|(a, b)| (a - b) / dt).collect();
        Ok((
            State {
                t,
                u,
                u_rate,
                c,
                f,
                g,
            },
            stats,
        ))
    }
}

/// The state a step's Newton solve started from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Origin {
    /// uₙ, where its extrapolation is inadmissible.
    Last,
    /// uₙ + Δt u̇ₙ.
    Extrapolated,
    /// The coarse predictor's state.
    Coarse,
}

/// A step's Newton solve, and where it started.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Equilibrium {
    pub newton: newton::NewtonStats,
    pub origin: Origin,
    /// Whether the coarse predictor's solve converged; none without one.
    pub coarse_converged: Option<bool>,
}

/// Where a step's Newton solve starts from: the last state, its rate and the step.
pub struct Start<'a> {
    pub u: &'a [f64],
    pub u_rate: &'a [f64],
    pub dt: f64,
}

/// The starting points of a step's Newton solve: the last state, its extrapolation, and the
/// coarse predictor's state where there is one.
pub(crate) struct Guesses<'a> {
    pub start: &'a Start<'a>,
    pub coarse: Option<&'a [f64]>,
}

/// What a step's Newton solve runs with besides the backend.
struct Newton<'a> {
    linear: &'a mut LinearSolver,
    settings: &'a NewtonSettings,
    /// The coarse correction at (u, r), where there is one (`newton::solve_corrected`).
    correct: &'a mut dyn FnMut(&[f64], &[f64]) -> Option<Vec<f64>>,
    observe: &'a mut dyn FnMut(&NewtonProgress),
}

/// The mechanical equilibrium of a step, with contact wrapped around `backend` where it is on.
fn equilibrium(
    backend: &mut dyn Backend,
    contact: Option<&SurfaceContact>,
    newton: Newton,
    guesses: &Guesses,
    u: &mut Vec<f64>,
) -> Result<Equilibrium, newton::NewtonFailure> {
    let Some(contact) = contact else {
        return predicted_equilibrium(backend, newton, guesses, u);
    };
    let start = guesses.start;
    let problem = backend.problem();
    let mut full = vec![0.0; problem.dofs.n_dofs()];
    problem.dofs.expand(start.u, &mut full);
    let allowed = contact.crossings(&problem.mesh, &full);
    let mut contacting = Contacting::new(backend, contact, allowed);
    predicted_equilibrium(&mut contacting, newton, guesses, u)
}

/// Newton from the linear extrapolation u + Δt du/dt where that state is admissible, else from
/// u, or from the coarse predictor's state where it is better (`better_start`); the tolerance
/// stays relative to the residual at u.
fn predicted_equilibrium(
    backend: &mut dyn Backend,
    newton: Newton,
    guesses: &Guesses,
    u: &mut Vec<f64>,
) -> Result<Equilibrium, newton::NewtonFailure> {
    let start = guesses.start;
    let mut r = vec![0.0; u.len()];
    let reference = match backend.residual(u, &mut r) {
        Ok(()) => Some(crate::solve::krylov::norm(&r)),
        Err(_) => None,
    };
    let predicted: Vec<f64> = (u.iter().zip(start.u_rate))
        .map(|(u, v)| u + start.dt * v)
        .collect();
    let mut origin = Origin::Last;
    if backend.residual(&predicted, &mut r).is_ok() {
        *u = predicted;
        origin = Origin::Extrapolated;
    }
    if let Some(coarse) = guesses.coarse
        && better_start(backend, coarse, u)
    {
        u.copy_from_slice(coarse);
        origin = Origin::Coarse;
    }
    let stats = newton::solve_corrected(
        backend,
        newton.linear,
        u,
        newton.settings,
        reference,
        newton.observe,
        newton.correct,
    )?;
    Ok(Equilibrium {
        newton: stats,
        origin,
        coarse_converged: None,
    })
}
/// Whether Newton should start from `candidate` rather than `current`: an admissible state
/// with the lower incremental potential (`consistent`) or residual norm (`paper`).
fn better_start(backend: &mut dyn Backend, candidate: &[f64], current: &[f64]) -> bool {
    let mut r = vec![0.0; candidate.len()];
    if backend.residual(candidate, &mut r).is_err() {
        return false;
    }
    if backend.problem().form == StressForm::Consistent {
        match (backend.energy(candidate), backend.energy(current)) {
            (Ok(a), Ok(b)) => a < b,
            (Ok(_), Err(_)) => true,
            _ => false,
        }
    } else {
        let candidate_norm = crate::solve::krylov::norm(&r);
        match backend.residual(current, &mut r) {
            Ok(()) => candidate_norm < crate::solve::krylov::norm(&r),
            Err(_) => true,
        }
    }
}
