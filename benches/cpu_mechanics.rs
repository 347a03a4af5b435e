//! CPU throughput of the growth mechanics on hemisphere-growth at its default mesh (n = 32, about
//! 100k dofs), for both elements: residual and tangent assembly (elements per second), the
//! matrix-free products from the kept element tangents (the Krylov operator's in f64, the
//! smoothers' rounded to f32), and one Newton step (assembly + factorisation + solve).
//! `cargo bench --bench cpu_mechanics`.

use std::sync::{LazyLock, Mutex};
use sulcus::backend::Backend;
use sulcus::backend::cpu::CpuBackend;
use sulcus::case::Case;
use sulcus::fem::ElementKind;
use sulcus::fem::ordering::nested_dissection;
use sulcus::linalg::direct::DirectSolver;
use sulcus::physics::growth::growth_stretch;
use sulcus::solve::matrix_free::tangent_diagonal;
use sulcus::solve::newton::symmetry_of;

struct Setup {
    backend: CpuBackend,
    u: Vec<f64>,
    n_elements: usize,
}

const ELEMENTS: [ElementKind; 2] = [ElementKind::Q1, ElementKind::Fbar];

fn setup(element: ElementKind) -> Mutex<Setup> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/cases/hemisphere-growth.toml");
    let case = Case::load(path.as_ref(), &[]).unwrap();
    let mut problem = sulcus::run::build_problem(&case).unwrap();
    problem.element = element;
    let g = problem.uniform_cortex_stretch(growth_stretch(
        case.growth.law,
        case.growth.prescribed_f.unwrap(),
    ));
    let n_elements = problem.mesh.n_elements();
    eprintln!(
        "hemisphere-growth, {element:?}: {n_elements} elements, {} free dofs",
        problem.dofs.n_free()
    );
    let mut backend = CpuBackend::new(problem);
    backend.set_growth_stretch(&g);
    // A strained state: 1 % of the radial solution's size, smooth.
    let u = (0..backend.problem().dofs.n_free())
        .map(|i| 1e-3 * ((i as f64) * 0.37).sin())
        .collect();
    Mutex::new(Setup {
        backend,
        u,
        n_elements,
    })
}

static SETUPS: LazyLock<[Mutex<Setup>; 2]> = LazyLock::new(|| ELEMENTS.map(setup));

fn setup_for(element: ElementKind) -> std::sync::MutexGuard<'static, Setup> {
    SETUPS[ELEMENTS.iter().position(|e| *e == element).unwrap()]
        .lock()
        .unwrap()
}

fn main() {
    divan::main();
}

#[divan::bench(args = ELEMENTS, sample_count = 10)]
fn residual(bencher: divan::Bencher, element: ElementKind) {
    let mut s = setup_for(element);
    let mut r = vec![0.0; s.u.len()];
    let elements = s.n_elements as u64;
    bencher
        .counter(divan::counter::ItemsCount::new(elements))
        .bench_local(|| {
            let Setup { backend, u, .. } = &mut *s;
            backend.residual(u, &mut r).unwrap();
        });
}

#[divan::bench(args = ELEMENTS, sample_count = 5)]
fn tangent_assembly(bencher: divan::Bencher, element: ElementKind) {
    let mut s = setup_for(element);
    let elements = s.n_elements as u64;
    bencher
        .counter(divan::counter::ItemsCount::new(elements))
        .bench_local(|| {
            let Setup { backend, u, .. } = &mut *s;
            backend.assemble_tangent(u).unwrap().unwrap().values[0]
        });
}

/// y = K v from the element tangents kept at u (formed once, before the samples): the Krylov
/// operator's product (`apply_tangent`) or the smoothers' (`apply_preconditioner_tangent`).
fn kept_product(bencher: divan::Bencher, element: ElementKind, rounded: bool) {
    let mut s = setup_for(element);
    let elements = s.n_elements as u64;
    let Setup { backend, u, .. } = &mut *s;
    let v: Vec<f64> = (0..u.len()).map(|i| ((i as f64) * 0.11).cos()).collect();
    let mut y = vec![0.0; u.len()];
    let mut d = vec![0.0; u.len()];
    tangent_diagonal(backend, u, &mut d).unwrap();
    bencher
        .counter(divan::counter::ItemsCount::new(elements))
        .bench_local(|| {
            if rounded {
                backend.apply_preconditioner_tangent(u, &v, &mut y).unwrap();
            } else {
                backend.apply_tangent(u, &v, &mut y).unwrap();
            }
            y[0]
        });
}

#[divan::bench(args = ELEMENTS, sample_count = 20)]
fn kept_tangent_product(bencher: divan::Bencher, element: ElementKind) {
    kept_product(bencher, element, false);
}

#[divan::bench(args = ELEMENTS, sample_count = 20)]
fn kept_smoother_product(bencher: divan::Bencher, element: ElementKind) {
    kept_product(bencher, element, true);
}

/// Residual + assembly + numeric factorisation (the symbolic analysis is reused, as in a run) +
/// one solve.
#[divan::bench(args = ELEMENTS, sample_count = 2, sample_size = 1)]
fn newton_step(bencher: divan::Bencher, element: ElementKind) {
    let mut s = setup_for(element);
    let p = s.backend.problem();
    let mut direct = DirectSolver::new(
        symmetry_of(p.form),
        Some(nested_dissection(&p.mesh, &p.dofs)),
    );
    {
        let Setup { backend, u, .. } = &mut *s;
        direct
            .factor(backend.assemble_tangent(u).unwrap().unwrap())
            .unwrap();
    }
    bencher.bench_local(|| {
        let Setup { backend, u, .. } = &mut *s;
        let mut r = vec![0.0; u.len()];
        backend.residual(u, &mut r).unwrap();
        direct
            .factor(backend.assemble_tangent(u).unwrap().unwrap())
            .unwrap();
        direct.solve_in_place(&mut r);
        r[0]
    });
}
