//! Spherically symmetric growth on the hemisphere: the pole displacement of the 3D solve
//! converges at second order to the 1D reference (tests/common/radial.rs), both stress forms.

mod common;

use common::radial::{Form, RadialProblem};
use common::{PAPER_MATERIAL, shell_problem, small_shell};
use sulcus::backend::Backend;
use sulcus::backend::cpu::CpuBackend;
use sulcus::physics::growth::{GrowthLaw, growth_stretch};
use sulcus::physics::mechanics::StressForm;
use sulcus::solve::linear::ReusedFactorization;
use sulcus::solve::newton::{self, NewtonSettings};

const F: f64 = 1.1;

fn reference(form: Form) -> f64 {
    RadialProblem {
        lambda: PAPER_MATERIAL.lambda,
        mu: PAPER_MATERIAL.mu,
        ri: 10.0,
        ro: 20.0,
        rc: 18.0,
        g: growth_stretch(GrowthLaw::Paper, F),
        form,
    }
    .outer_displacement()
}

/// u₁ at the pole of the 3D solve on the mesh with n cells per face edge, `c` cortical and `s`
/// subcortical layers.
fn pole_displacement(form: StressForm, n: usize, c: usize, s: usize) -> f64 {
    let problem = shell_problem(&small_shell(n, c, s, [1.0, 1.0, 1.0]), form);
    let pole = problem.mesh.pole;
    let g = problem.uniform_cortex_stretch(growth_stretch(GrowthLaw::Paper, F));
    let mut backend = CpuBackend::new(problem);
    backend.set_growth_stretch(&g);
    let mut u = vec![0.0; backend.problem().dofs.n_free()];
    let mut linear = ReusedFactorization::new(backend.problem());
    let settings = NewtonSettings {
        rtol: 1e-11,
        atol: 1e-9,
        max_iterations: 30,
    };
    newton::solve(&mut backend, &mut linear, &mut u, &settings).expect("Newton converges");
    let dof = backend
        .problem()
        .dofs
        .free(3 * pole)
        .expect("the pole moves radially");
    u[dof]
}

#[test]
fn reference_is_converged_in_its_own_resolution() {
    for form in [Form::Consistent, Form::Paper] {
        let p = RadialProblem {
            lambda: PAPER_MATERIAL.lambda,
            mu: PAPER_MATERIAL.mu,
            ri: 10.0,
            ro: 20.0,
            rc: 18.0,
            g: growth_stretch(GrowthLaw::Paper, F),
            form,
        };
        let coarse = p.outer_displacement_with(500);
        let fine = p.outer_displacement_with(4000);
        println!("{form:?}: u(Ro) = {fine:.12e} (500 steps: {coarse:.12e})");
        assert!((coarse - fine).abs() <= 1e-10 * fine.abs());
        assert!(fine > 0.0);
    }
}

#[test]
fn pole_displacement_converges_at_second_order() {
    for (form, rform) in [
        (StressForm::Consistent, Form::Consistent),
        (StressForm::Paper, Form::Paper),
    ] {
        let exact = reference(rform);
        let levels = [(4, 1, 2), (8, 2, 4), (16, 4, 8)];
        let errors: Vec<f64> = levels
            .iter()
            .map(|&(n, c, s)| {
                let u = pole_displacement(form, n, c, s);
                let e = (u - exact).abs() / exact;
                println!("{form:?} n = {n:2}, layers {c} + {s}: u_pole = {u:.10e}, reference {exact:.10e}, relative error {e:.3e}");
                e
            })
            .collect();
        let orders: Vec<f64> = errors.windows(2).map(|w| (w[0] / w[1]).log2()).collect();
        println!("{form:?}: observed orders {orders:?}");
        assert!(
            errors[2] < 5e-3,
            "{form:?}: error {:.3e} on the finest mesh",
            errors[2]
        );
        assert!(*orders.last().unwrap() >= 1.8, "{form:?}: order {orders:?}");
    }
}
