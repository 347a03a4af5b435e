//! One time step of the coupled problem (design.md "Coupling and time"), staggered: the cells
//! move on the configuration at the start of the step, then f(c) and g(f) follow at every
//! quadrature point, then Newton finds the mechanical equilibrium of the new growth. A step
//! fails, for the stepper to cut, when the transport or Newton fails, when f would pass
//! `growth.f_max`, or when f would grow by more than the cap on its increment.

use super::contact::{Contacting, SurfaceContact};
use super::diagonal::Diagonal;
use super::linear::LinearSolver;
use super::newton::{self, NewtonClock, NewtonProgress, NewtonSettings, Origin, Restart};
use crate::backend::transport::Transport;
use crate::backend::{Backend, SparseMatrix};
use crate::fem::geometry::interpolate_to_points;
use crate::physics::growth::{GrowthLaw, growth_factor, growth_stretch};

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
    /// The time its Newton solves have spent so far, by phase, and when they are to stop.
    pub clock: NewtonClock,
    /// The drag of `mechanics.damping`, where it is on.
    pub drag: Option<Drag>,
    /// The self-contact of `mechanics.contact`, where it is on.
    pub contact: Option<SurfaceContact>,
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
    pub newton_iterations: usize,
    pub krylov_iterations: usize,
    pub residual_norm: f64,
    /// Newton iterations taken with the cortex relaxed (`solver.relax_cortex`), and the
    /// Krylov iterations of its masked solves (a part of `krylov_iterations`).
    pub relaxed_steps: usize,
    pub relaxation_krylov_iterations: usize,
}

pub struct Coupled {
    pub mesh: std::sync::Arc<crate::mesh::Mesh>,
    pub mechanics: Option<Mechanics>,
    pub transport: Option<Box<dyn Transport>>,
    pub growth: GrowthModel,
    /// Wall seconds of the transport steps so far.
    pub transport_seconds: f64,
}

impl Coupled {
    /// The state after a step Δt from `s`, or why the step failed; `observe` is told of each
    /// accepted Newton iteration, and of what the step did before its Newton solve. From
    /// `partway`, the step goes on where an earlier attempt of it handed out a Newton restart
    /// point.
    pub fn attempt(
        &mut self,
        s: &State,
        dt: f64,
        partway: Option<Partway>,
        observe: &mut dyn FnMut(&NewtonProgress, &BeforeNewton),
    ) -> Result<(State, StepStats), StepFailure> {
        let t = s.t + dt;
        let u_full = self.mechanics.as_ref().map(|m| m.full(&s.u));
        let mut factorizations = 0;
        let c = match (&mut self.transport, &s.c, partway.and_then(|p| p.c)) {
            (Some(_), Some(_), Some(moved)) => Some(moved.to_vec()),
            (Some(tr), Some(c_old), None) => {
                let before = tr.factorizations();
                let start = std::time::Instant::now();
                let moved = tr.step(u_full.as_deref(), c_old, dt);
                self.transport_seconds += start.elapsed().as_secs_f64();
                let moved = moved.map_err(|e| e.to_string())?;
                factorizations = tr.factorizations() - before;
                Some(moved)
            }
            _ => None,
        };
        let restart = partway.map(|p| p.newton);
        let transport_seconds = self.transport_seconds;
        let mut observe = |p: &NewtonProgress| {
            let c = c.as_deref();
            observe(
                p,
                &BeforeNewton {
                    c,
                    factorizations,
                    transport_seconds,
                },
            )
        };
        let observe = &mut observe;
        let f = self.growth.f(t, c.as_deref(), &self.mesh);
        // Growth drives the mechanics alone: without it f is reported, never guarded.
        if self.mechanics.is_some() {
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
                )
                .into());
            }
            if let Some(cap) = self.growth.max_increment {
                let df = f.iter().zip(&s.f).map(|(a, b)| a - b).fold(0.0, f64::max);
                if df > cap {
                    return Err(format!(
                        "growth increment Δf = {df:.3e} > time.max_growth_increment = {cap}"
                    )
                    .into());
                }
            }
        }
        let g: Vec<f64> = f
            .iter()
            .map(|&f| growth_stretch(self.growth.law, f))
            .collect();
        let mut stats = StepStats::default();
        let mut u = s.u.clone();
        if let Some(m) = &mut self.mechanics {
            m.backend.set_growth_stretch(&g);
            let start = Start {
                u: &s.u,
                u_rate: &s.u_rate,
                dt,
                restart,
            };
            let solver = NewtonRun {
                linear: &mut m.linear,
                settings: &m.settings,
                clock: &mut m.clock,
            };
            let solved = match &mut m.drag {
                Some(drag) => {
                    let coefficient: Vec<f64> = drag.xi_volume.iter().map(|v| v / dt).collect();
                    let mut damped =
                        Diagonal::drag(m.backend.as_mut(), &coefficient, &s.u, &mut drag.assembly);
                    let contact = m.contact.as_ref();
                    equilibrium(&mut damped, contact, solver, &start, &mut u, observe)
                }
                None => equilibrium(
                    m.backend.as_mut(),
                    m.contact.as_ref(),
                    solver,
                    &start,
                    &mut u,
                    observe,
                ),
            };
            match solved {
                Ok(n) => {
                    stats.newton_iterations = n.iterations;
                    stats.krylov_iterations = n.krylov_iterations;
                    stats.residual_norm = n.residual_norm;
                    stats.relaxed_steps = n.relaxed_steps;
                    stats.relaxation_krylov_iterations = n.relaxation_krylov_iterations;
                }
                Err(e) => {
                    m.linear.invalidate();
                    m.backend.set_growth_stretch(&s.g);
                    return Err(match e {
                        newton::NewtonFailure::Stopped { iteration } => {
                            StepFailure::Stopped { iteration }
                        }
                        e => StepFailure::Failed(e.to_string()),
                    });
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

/// Why a step attempt did not end in a new state.
#[derive(Clone, Debug, PartialEq)]
pub enum StepFailure {
    /// The step failed, and is to be cut: why.
    Failed(String),
    /// Its Newton solve stopped at the clock's deadline, just after handing out the restart
    /// point of `iteration`.
    Stopped { iteration: usize },
}

impl From<String> for StepFailure {
    fn from(reason: String) -> Self {
        StepFailure::Failed(reason)
    }
}

/// What a step did before its Newton solve: the cells it moved to (where transport runs) and
/// the factorisations that took.
pub struct BeforeNewton<'a> {
    pub c: Option<&'a [f64]>,
    pub factorizations: usize,
    /// `Coupled::transport_seconds` after the step's transport.
    pub transport_seconds: f64,
}

/// Where a step caught part-way goes on from: the cells it had moved to (where transport
/// runs) and its Newton solve's restart point.
#[derive(Clone, Copy, Debug)]
pub struct Partway<'a> {
    pub c: Option<&'a [f64]>,
    pub newton: &'a Restart,
}

/// A Newton solver and where its time goes.
struct NewtonRun<'a> {
    linear: &'a mut LinearSolver,
    settings: &'a NewtonSettings,
    clock: &'a mut NewtonClock,
}

/// Where a step's Newton solve starts from: the last state, its rate and the step, or a
/// restart point of the same step.
struct Start<'a> {
    u: &'a [f64],
    u_rate: &'a [f64],
    dt: f64,
    restart: Option<&'a Restart>,
}

/// The mechanical equilibrium of a step, with contact wrapped around `backend` where it is on.
fn equilibrium(
    backend: &mut dyn Backend,
    contact: Option<&SurfaceContact>,
    solver: NewtonRun,
    start: &Start,
    u: &mut Vec<f64>,
    observe: &mut dyn FnMut(&NewtonProgress),
) -> Result<newton::NewtonStats, newton::NewtonFailure> {
    let Some(contact) = contact else {
        return predicted_equilibrium(backend, solver, start, u, observe);
    };
    let problem = backend.problem();
    let mut full = vec![0.0; problem.dofs.n_dofs()];
    problem.dofs.expand(start.u, &mut full);
    let allowed = contact.crossings(&problem.mesh, &full);
    let mut contacting = Contacting::new(backend, contact, allowed);
    predicted_equilibrium(&mut contacting, solver, start, u, observe)
}

/// Newton from the linear extrapolation u + Δt du/dt where that state is admissible, else from
/// u; the tolerance stays relative to the residual at u. From a restart point where given.
fn predicted_equilibrium(
    backend: &mut dyn Backend,
    solver: NewtonRun,
    start: &Start,
    u: &mut Vec<f64>,
    observe: &mut dyn FnMut(&NewtonProgress),
) -> Result<newton::NewtonStats, newton::NewtonFailure> {
    let NewtonRun {
        linear,
        settings,
        clock,
    } = solver;
    if let Some(restart) = start.restart {
        let origin = Origin::Restart(restart);
        return newton::solve_to(backend, linear, u, settings, origin, clock, observe);
    }
    let mut r = vec![0.0; u.len()];
    let reference = match backend.residual(u, &mut r) {
        Ok(()) => Some(crate::linalg::space::norm(&r)),
        Err(_) => None,
    };
    let predicted: Vec<f64> = (u.iter().zip(start.u_rate))
        .map(|(u, v)| u + start.dt * v)
        .collect();
    if backend.residual(&predicted, &mut r).is_ok() {
        *u = predicted;
    }
    let origin = Origin::Start {
        reference_norm: reference,
    };
    newton::solve_to(backend, linear, u, settings, origin, clock, observe)
}
