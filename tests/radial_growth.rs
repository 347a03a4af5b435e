//! Spherically symmetric growth on the hemisphere: the pole displacement of the 3D solve
//! converges at second order to the 1D reference (`verify::radial`), both stress forms.

mod common;

use common::{PAPER_MATERIAL, small_shell};
use sulcus::backend::cpu::CpuBackend;
use sulcus::backend::{Backend, MechanicsProblem};
use sulcus::fem::ElementKind;
use sulcus::mesh::shell::hemi_ellipsoid_shell;
use sulcus::physics::growth::{GrowthLaw, growth_stretch};
use sulcus::physics::material::NeoHookean;
use sulcus::physics::mechanics::StressForm;
use sulcus::solve::linear::LinearSolver;
use sulcus::solve::newton::{self, NewtonSettings};
use sulcus::verify::radial::{Form, RadialProblem};

const F: f64 = 1.1;

/// ν = 1/3: λ = 2μ.
const COMPRESSIBLE: NeoHookean = NeoHookean {
    lambda: 2.0 * 1.67e3,
    mu: 1.67e3,
};

fn reference(material: NeoHookean, form: Form) -> f64 {
    RadialProblem {
        lambda: material.lambda,
        mu: material.mu,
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
fn pole_displacement(
    material: NeoHookean,
    form: StressForm,
    element: ElementKind,
    (n, c, s): (usize, usize, usize),
) -> f64 {
    let mesh = hemi_ellipsoid_shell(&small_shell(n, c, s, [1.0, 1.0, 1.0]));
    let mut problem = MechanicsProblem::with_standard_constraints(mesh, material, form).unwrap();
    problem.element = element;
    let pole = problem.mesh.pole;
    let g = problem.uniform_cortex_stretch(growth_stretch(GrowthLaw::Paper, F));
    let mut backend = CpuBackend::new(problem);
    backend.set_growth_stretch(&g);
    let mut u = vec![0.0; backend.problem().dofs.n_free()];
    let mut linear = LinearSolver::direct(backend.problem());
    let settings = NewtonSettings {
        rtol: 1e-11,
        atol: 1e-9,
        max_iterations: 30,
        restart_every: 0,
        relax_cortex: false,
    };
    newton::solve(&mut backend, &mut linear, &mut u, &settings).expect("Newton converges");
    let dof = backend
        .problem()
        .dofs
        .free(3 * pole)
        .expect("the pole moves radially");
    u[dof]
}

const FORMS: [(StressForm, Form); 2] = [
    (StressForm::Consistent, Form::Consistent),
    (StressForm::Paper, Form::Paper),
];

/// Relative errors on the meshes and the observed orders between successive ones.
fn study(
    material: NeoHookean,
    element: ElementKind,
    form: StressForm,
    rform: Form,
    levels: &[(usize, usize, usize)],
) -> (Vec<f64>, Vec<f64>) {
    let exact = reference(material, rform);
    let errors: Vec<f64> = levels
        .iter()
        .map(|&level| {
            let u = pole_displacement(material, form, element, level);
            let e = (u - exact).abs() / exact;
            println!("ν = {:.3} {element:?} {form:?} (n, cortex, subcortex) = {level:?}: u_pole = {u:.10e}, reference {exact:.10e}, relative error {e:.3e}", material.poisson_ratio());
            e
        })
        .collect();
    let orders: Vec<f64> = errors.windows(2).map(|w| (w[0] / w[1]).log2()).collect();
    println!(
        "ν = {:.3} {element:?} {form:?}: observed orders {orders:?}",
        material.poisson_ratio()
    );
    (errors, orders)
}

#[test]
fn reference_is_converged_in_its_own_resolution() {
    for (_, form) in FORMS {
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

const LEVELS: [(usize, usize, usize); 3] = [(4, 1, 2), (8, 2, 4), (16, 4, 8)];

/// The paper's material (ν = 0.49) with the F-bar element, as cases/hemisphere-growth.toml
/// runs it: second order over three refinements of every direction, from n = 4 to n = 32
/// (230k dofs on the finest mesh).
#[test]
fn pole_displacement_converges_at_second_order() {
    let levels = [LEVELS[0], LEVELS[1], LEVELS[2], (32, 8, 16)];
    for (form, rform) in FORMS {
        let (errors, orders) = study(PAPER_MATERIAL, ElementKind::Fbar, form, rform, &levels);
        assert!(
            errors[3] < 5e-4,
            "{form:?}: error {:.3e} on the finest mesh",
            errors[3]
        );
        assert!(
            orders.iter().all(|&p| p >= 1.8),
            "{form:?}: orders {orders:?}"
        );
    }
}

/// Plain Q1 is second order too where it is in its asymptotic range: at ν = 1/3.
#[test]
fn q1_converges_at_second_order_for_a_compressible_material() {
    for (form, rform) in FORMS {
        let (errors, orders) = study(COMPRESSIBLE, ElementKind::Q1, form, rform, &LEVELS);
        assert!(
            errors[2] < 2e-3,
            "{form:?}: error {:.3e} on the finest mesh",
            errors[2]
        );
        assert!(
            orders.iter().all(|&p| p >= 1.8),
            "{form:?}: orders {orders:?}"
        );
    }
}

/// With ν = 0.49 plain Q1 converges to the reference, but on these meshes it is pre-asymptotic
/// (observed orders 0.6 and 1.5, then 1.87 from n = 16 to 32): the error is asserted, and the
/// order only to be rising.
#[test]
fn q1_converges_to_the_reference_for_the_paper_material() {
    for (form, rform) in FORMS {
        let (errors, orders) = study(PAPER_MATERIAL, ElementKind::Q1, form, rform, &LEVELS);
        assert!(
            errors[2] < 1e-3,
            "{form:?}: error {:.3e} on the finest mesh",
            errors[2]
        );
        assert!(
            errors.windows(2).all(|w| w[1] < w[0]),
            "{form:?}: errors {errors:?}"
        );
        assert!(orders[1] > orders[0], "{form:?}: orders {orders:?}");
    }
}

/// At n = 12 the F-bar tangent at rest is nearly singular (smallest eigenvalue 2e-2 against a
/// largest of 2.6e6: the grown cortex, compressed, is close to a buckling mode there), and the
/// factored Newton step is 20 times the solution. The direct path then takes the truncated-CG
/// step and converges in a few iterations, to the same accuracy as its neighbours.
#[test]
fn direct_newton_from_a_nearly_singular_tangent_at_rest_converges() {
    let exact = reference(PAPER_MATERIAL, Form::Consistent);
    let u = pole_displacement(
        PAPER_MATERIAL,
        StressForm::Consistent,
        ElementKind::Fbar,
        (12, 3, 6),
    );
    let e = (u - exact).abs() / exact;
    println!("n = 12 F-bar: u_pole = {u:.10e}, relative error {e:.3e}");
    assert!(e < 2e-3, "relative error {e:.3e}");
}
