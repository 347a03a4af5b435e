//! Newton's globalisation on the matrix-free path: a direction that no halving of the line
//! search makes acceptable does not end the solve while the block-Jacobi-scaled gradient
//! still descends.

mod common;

use common::{shell_problem, small_shell};
use sulcus::backend::cpu::CpuBackend;
use sulcus::backend::{Backend, MechanicsProblem, SparseMatrix, StateError};
use sulcus::physics::growth::{GrowthLaw, growth_stretch};
use sulcus::physics::mechanics::StressForm;
use sulcus::solve::linear::LinearSolver;
use sulcus::solve::newton::{self, NewtonFailure, NewtonSettings};

/// A backend whose tangent products are K v scaled by `SOFTNESS`: CG's directions come out
/// 1/`SOFTNESS` times too long, beyond what 30 halvings can bring back. Its residual, energy
/// and nodal blocks are the inner backend's.
struct TooSoft(CpuBackend);

const SOFTNESS: f64 = 1e-12;

impl Backend for TooSoft {
    fn name(&self) -> &'static str {
        self.0.name()
    }
    fn adapter(&self) -> String {
        self.0.adapter()
    }
    fn problem(&self) -> &MechanicsProblem {
        self.0.problem()
    }
    fn set_growth_stretch(&mut self, g: &[f64]) {
        self.0.set_growth_stretch(g);
    }
    fn growth_stretch(&self) -> &[f64] {
        self.0.growth_stretch()
    }
    fn residual(&mut self, u: &[f64], r: &mut [f64]) -> Result<(), StateError> {
        self.0.residual(u, r)
    }
    fn energy(&mut self, u: &[f64]) -> Result<f64, StateError> {
        self.0.energy(u)
    }
    fn apply_tangent(&mut self, u: &[f64], v: &[f64], y: &mut [f64]) -> Result<(), StateError> {
        self.0.apply_tangent(u, v, y)?;
        y.iter_mut().for_each(|yi| *yi *= SOFTNESS);
        Ok(())
    }
    fn diagonal(&mut self, u: &[f64], d: &mut [f64]) -> Result<(), StateError> {
        self.0.diagonal(u, d)
    }
    fn block_diagonal(&mut self, u: &[f64], blocks: &mut [f64]) -> Result<(), StateError> {
        self.0.block_diagonal(u, blocks)
    }
    fn assemble_tangent(&mut self, _u: &[f64]) -> Option<Result<&SparseMatrix, StateError>> {
        None
    }
}

#[test]
fn a_direction_no_halving_rescues_gives_way_to_block_jacobi_descent() {
    let problem = shell_problem(
        &small_shell(4, 1, 2, [1.0, 0.75, 1.0]),
        StressForm::Consistent,
    );
    let g = problem.uniform_cortex_stretch(growth_stretch(GrowthLaw::Sqrt, 1.2));
    let mut inner = CpuBackend::new(problem);
    inner.set_growth_stretch(&g);
    let mut backend = TooSoft(inner);
    let n = backend.problem().dofs.n_free();
    let mut linear = LinearSolver::matrix_free(backend.problem());
    let mut u = vec![0.0; n];
    let start = backend.energy(&u).unwrap();
    let settings = NewtonSettings {
        rtol: 1e-10,
        atol: 0.0,
        max_iterations: 3,
    };
    let mut energies = Vec::new();
    let result = newton::solve_to(
        &mut backend,
        &mut linear,
        &mut u,
        &settings,
        None,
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
