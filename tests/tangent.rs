//! The consistent tangent against central finite differences of the residual, element by
//! element and assembled, at a strained and grown state, for both stress forms and both
//! elements (Q1, F-bar).

mod common;

use common::{Lcg, PAPER_MATERIAL, shell_problem, small_shell};
use glam::DVec3;
use sulcus::backend::Backend;
use sulcus::backend::cpu::CpuBackend;
use sulcus::backend::cpu::kernels::{
    Constitutive, ElementData, element_residual, element_tangent, element_tangent_product,
};
use sulcus::fem::ElementKind;
use sulcus::fem::hex::QPS;
use sulcus::mesh::Region;
use sulcus::mesh::shell::ShellSpec;
use sulcus::physics::growth::{GrowthLaw, TangentialGrowth, growth_stretch};
use sulcus::physics::mechanics::StressForm;
use sulcus::solve::matrix_free::tangent_diagonal;

const FORMS: [StressForm; 2] = [StressForm::Consistent, StressForm::Paper];
const ELEMENTS: [ElementKind; 2] = [ElementKind::Q1, ElementKind::Fbar];

/// Every (stress form, element) pair.
fn variants() -> impl Iterator<Item = (StressForm, ElementKind)> {
    FORMS.into_iter().flat_map(|f| ELEMENTS.map(|e| (f, e)))
}

/// A CPU backend on `spec` with the cortex grown by the paper's law at f = 1.15, and a random
/// state u (|u| ≤ 0.025) and direction v from `seed`.
fn grown_shell(
    spec: &ShellSpec,
    form: StressForm,
    element: ElementKind,
    seed: u64,
) -> (CpuBackend, Vec<f64>, Vec<f64>) {
    let mut problem = shell_problem(spec, form);
    problem.element = element;
    let g = problem.uniform_cortex_stretch(growth_stretch(GrowthLaw::Paper, 1.15));
    let mut backend = CpuBackend::new(problem);
    backend.set_growth_stretch(&g);
    let n = backend.problem().dofs.n_free();
    let mut rng = Lcg(seed);
    let u: Vec<f64> = (0..n).map(|_| 0.05 * rng.next()).collect();
    let v: Vec<f64> = (0..n).map(|_| rng.next()).collect();
    (backend, u, v)
}

fn flatten(v: &[DVec3; 8]) -> [f64; 24] {
    std::array::from_fn(|l| v[l / 3][l % 3])
}

#[test]
fn element_tangent_matches_central_differences() {
    let spec = small_shell(4, 2, 2, [1.0, 0.75, 1.0]);
    for (form, element) in variants() {
        let problem = shell_problem(&spec, form);
        let c = Constitutive {
            form,
            element,
            material: &PAPER_MATERIAL,
        };
        let mut rng = Lcg(7);
        let mut worst: f64 = 0.0;
        // Elements in the cortex and below it.
        for e in [
            0,
            problem.mesh.n_elements() / 2,
            problem.mesh.n_elements() - 1,
        ] {
            assert!(e < problem.mesh.n_elements());
            let g = if problem.mesh.regions[e] == Region::Cortex {
                growth_stretch(GrowthLaw::Paper, 1.2)
            } else {
                1.0
            };
            let growth: Vec<TangentialGrowth> = (0..QPS)
                .map(|q| problem.growth_at(QPS * e + q, g))
                .collect();
            // A strained state: displacements of 5 % of the element size, random.
            let u: [DVec3; 8] =
                std::array::from_fn(|_| DVec3::new(rng.next(), rng.next(), rng.next()) * 0.2);
            let el = |u: [DVec3; 8]| ElementData {
                index: e,
                points: problem.geometry.element(e),
                growth: &growth,
                u,
            };
            let k = element_tangent(c, &el(u)).unwrap();
            let h = 1e-6;
            let mut scale: f64 = 0.0;
            let mut err: f64 = 0.0;
            for col in 0..24 {
                let mut up = u;
                let mut um = u;
                up[col / 3][col % 3] += h;
                um[col / 3][col % 3] -= h;
                let rp = flatten(&element_residual(c, &el(up)).unwrap());
                let rm = flatten(&element_residual(c, &el(um)).unwrap());
                for row in 0..24 {
                    let fd = (rp[row] - rm[row]) / (2.0 * h);
                    scale = scale.max(fd.abs());
                    err = err.max((fd - k[row][col]).abs());
                }
            }
            // The matrix-free product agrees with the matrix.
            let v: [DVec3; 8] =
                std::array::from_fn(|_| DVec3::new(rng.next(), rng.next(), rng.next()));
            let kv = flatten(&element_tangent_product(c, &el(u), &v).unwrap());
            let vf = flatten(&v);
            for row in 0..24 {
                let dense: f64 = (0..24).map(|col| k[row][col] * vf[col]).sum();
                assert!(
                    (dense - kv[row]).abs() <= 1e-12 * scale * 24.0,
                    "K v differs from the assembled K at row {row}"
                );
            }
            if form == StressForm::Consistent {
                for row in 0..24 {
                    for col in 0..row {
                        let asym = (k[row][col] - k[col][row]).abs();
                        assert!(
                            asym <= 1e-10 * scale,
                            "{element:?}: consistent tangent not symmetric"
                        );
                    }
                }
            }
            worst = worst.max(err / scale);
        }
        println!("{form:?} {element:?}: max |K − K_fd| / max |K_fd| = {worst:.2e}");
        assert!(
            worst <= 1e-6,
            "{form:?} {element:?}: tangent differs from finite differences by {worst:.2e}"
        );
    }
}

#[test]
fn assembled_tangent_matches_central_differences_of_the_global_residual() {
    let spec = small_shell(4, 1, 2, [1.0, 0.75, 1.0]);
    for (form, element) in variants() {
        let (mut backend, u, v) = grown_shell(&spec, form, element, 11);
        let n = u.len();
        let h = 1e-6;
        let up: Vec<f64> = u.iter().zip(&v).map(|(a, b)| a + h * b).collect();
        let um: Vec<f64> = u.iter().zip(&v).map(|(a, b)| a - h * b).collect();
        let (mut rp, mut rm) = (vec![0.0; n], vec![0.0; n]);
        backend.residual(&up, &mut rp).unwrap();
        backend.residual(&um, &mut rm).unwrap();
        let fd: Vec<f64> = rp
            .iter()
            .zip(&rm)
            .map(|(a, b)| (a - b) / (2.0 * h))
            .collect();
        let mut kv = vec![0.0; n];
        backend.apply_tangent(&u, &v, &mut kv).unwrap();
        let mut kv_assembled = vec![0.0; n];
        backend
            .assemble_tangent(&u)
            .unwrap()
            .unwrap()
            .mul_vec(&v, &mut kv_assembled);
        let scale = fd.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let err_mf = kv
            .iter()
            .zip(&fd)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()))
            / scale;
        let err_as = kv_assembled
            .iter()
            .zip(&fd)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()))
            / scale;
        println!("{form:?} {element:?}: matrix-free {err_mf:.2e}, assembled {err_as:.2e}");
        assert!(
            err_mf <= 1e-6 && err_as <= 1e-6,
            "{form:?}: {err_mf:.2e} {err_as:.2e}"
        );

        // The diagonal is the assembled matrix's diagonal.
        let mut d = vec![0.0; n];
        tangent_diagonal(&mut backend, &u, &mut d).unwrap();
        let k = backend.assemble_tangent(&u).unwrap().unwrap();
        for (i, di) in d.iter().enumerate() {
            let kii = k.values[k.pattern.position(i, i)];
            assert!((kii - di).abs() <= 1e-12 * kii.abs(), "diagonal entry {i}");
        }
    }
}

/// The products at a state whose element tangents were kept (by the nodal blocks, as in the
/// V-cycle's set-up) are the kernels' products up to the order of the sums; at another state,
/// or after the growth changes, the kernels' own again, bit for bit.
#[test]
fn products_from_kept_element_tangents_are_the_kernels_products() {
    let spec = small_shell(4, 1, 2, [1.0, 0.75, 1.0]);
    for (form, element) in variants() {
        let problem = || {
            let mut p = shell_problem(&spec, form);
            p.element = element;
            p
        };
        let g = problem().uniform_cortex_stretch(growth_stretch(GrowthLaw::Paper, 1.15));
        let fresh = |u: &[f64], v: &[f64], g: &[f64]| {
            let mut b = CpuBackend::new(problem());
            b.set_growth_stretch(g);
            let mut y = vec![0.0; v.len()];
            b.apply_tangent(u, v, &mut y).unwrap();
            assert!(!b.keeps_tangents());
            y
        };
        let mut backend = CpuBackend::new(problem());
        backend.set_growth_stretch(&g);
        let n = backend.problem().dofs.n_free();
        let mut rng = Lcg(5);
        let u: Vec<f64> = (0..n).map(|_| 0.05 * rng.next()).collect();
        let u2: Vec<f64> = u.iter().map(|x| 0.5 * x).collect();
        let v: Vec<f64> = (0..n).map(|_| rng.next()).collect();
        let mut blocks = vec![0.0; 3 * backend.problem().dofs.n_dofs()];
        backend.block_diagonal(&u, &mut blocks).unwrap();
        assert!(backend.keeps_tangents(), "{form:?} {element:?}");
        let mut kept = vec![0.0; n];
        backend.apply_tangent(&u, &v, &mut kept).unwrap();
        let kernels = fresh(&u, &v, &g);
        let scale = kernels.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let diff = kept
            .iter()
            .zip(&kernels)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(diff <= 1e-13 * scale, "{form:?} {element:?}: {diff:.2e}");

        let mut y = vec![0.0; n];
        backend.apply_tangent(&u2, &v, &mut y).unwrap();
        assert!(!backend.keeps_tangents());
        assert_eq!(y, fresh(&u2, &v, &g), "{form:?} {element:?}: another state");

        backend.block_diagonal(&u, &mut blocks).unwrap();
        let g2: Vec<f64> = g.iter().map(|x| 1.0 + 0.5 * (x - 1.0)).collect();
        backend.set_growth_stretch(&g2);
        assert!(!backend.keeps_tangents());
        backend.apply_tangent(&u, &v, &mut y).unwrap();
        assert_eq!(
            y,
            fresh(&u, &v, &g2),
            "{form:?} {element:?}: another growth"
        );
    }
}

/// The smoothers' products use the kept upper triangles rounded to f32 (`consistent`), and
/// are K v itself where no rounded copy stands for K (`paper`, or no kept tangents).
#[test]
fn preconditioner_products_are_the_kept_tangents_rounded_to_f32() {
    let spec = small_shell(4, 1, 2, [1.0, 0.75, 1.0]);
    for (form, element) in variants() {
        let (mut backend, u, v) = grown_shell(&spec, form, element, 7);
        let n = u.len();
        let (mut exact, mut rounded) = (vec![0.0; n], vec![0.0; n]);
        backend
            .apply_preconditioner_tangent(&u, &v, &mut rounded)
            .unwrap();
        backend.apply_tangent(&u, &v, &mut exact).unwrap();
        assert!(!backend.keeps_tangents());
        assert_eq!(rounded, exact, "{form:?} {element:?}: nothing kept");
        let mut blocks = vec![0.0; 3 * backend.problem().dofs.n_dofs()];
        backend.block_diagonal(&u, &mut blocks).unwrap();
        backend.apply_tangent(&u, &v, &mut exact).unwrap();
        backend
            .apply_preconditioner_tangent(&u, &v, &mut rounded)
            .unwrap();
        let scale = exact.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let diff = exact
            .iter()
            .zip(&rounded)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        match form {
            StressForm::Consistent => assert!(
                diff > 1e-12 * scale && diff < 1e-6 * scale,
                "{element:?}: {:.2e} relative",
                diff / scale
            ),
            StressForm::Paper => assert_eq!(diff, 0.0, "{element:?}: no rounded copy"),
        }
    }
}

#[test]
fn consistent_residual_is_the_energy_gradient() {
    let spec = small_shell(4, 1, 1, [1.0, 0.75, 1.0]);
    for element in ELEMENTS {
        let mut problem = shell_problem(&spec, StressForm::Consistent);
        problem.element = element;
        let g = problem.uniform_cortex_stretch(growth_stretch(GrowthLaw::Linear, 1.2));
        let mut backend = CpuBackend::new(problem);
        backend.set_growth_stretch(&g);
        let n = backend.problem().dofs.n_free();
        let mut rng = Lcg(3);
        let u: Vec<f64> = (0..n).map(|_| 0.05 * rng.next()).collect();
        let v: Vec<f64> = (0..n).map(|_| rng.next()).collect();
        let h = 1e-5;
        let shifted = |s: f64| -> Vec<f64> { u.iter().zip(&v).map(|(a, b)| a + s * b).collect() };
        let de = (backend.energy(&shifted(h)).unwrap() - backend.energy(&shifted(-h)).unwrap())
            / (2.0 * h);
        let mut r = vec![0.0; n];
        backend.residual(&u, &mut r).unwrap();
        let rv: f64 = r.iter().zip(&v).map(|(a, b)| a * b).sum();
        println!("dE/ds = {de:.10e}, r·v = {rv:.10e}");
        assert!((de - rv).abs() <= 1e-6 * rv.abs());
    }
}
