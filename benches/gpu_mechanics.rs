//! GPU throughput of the growth mechanics on hemisphere-growth at its default mesh (n = 32, about
//! 93k free dofs), for both elements, on the adapter `Gpu::open` picks (`SULCUS_ADAPTER` to
//! choose): residual and tangent product through the backend interface (upload, kernels,
//! read-back) and the tangent-product kernels alone, over the whole mesh and under the cortex
//! relaxation's focus (`Backend::focus`). `cargo bench --bench gpu_mechanics`; prints a line and
//! measures nothing where no adapter opens.

use std::sync::{LazyLock, Mutex};
use sulcus::backend::Backend;
use sulcus::backend::gpu::{Gpu, GpuBackend, Kernel};
use sulcus::case::Case;
use sulcus::fem::ElementKind;
use sulcus::physics::growth::growth_stretch;
use sulcus::solve::relaxation::CortexRelaxation;

struct Setup {
    backend: GpuBackend,
    u: Vec<f64>,
    v: Vec<f64>,
}

const ELEMENTS: [ElementKind; 2] = [ElementKind::Q1, ElementKind::Fbar];

fn setup(gpu: &Gpu, element: ElementKind) -> Mutex<Setup> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/cases/hemisphere-growth.toml");
    let case = Case::load(path.as_ref(), &[]).unwrap();
    let mut problem = sulcus::run::build_problem(&case).unwrap();
    problem.element = element;
    let g = problem.uniform_cortex_stretch(growth_stretch(
        case.growth.law,
        case.growth.prescribed_f.unwrap(),
    ));
    let n = problem.dofs.n_free();
    eprintln!(
        "hemisphere-growth, {element:?}: {n} free dofs on {}",
        gpu.summary.name
    );
    let mut backend = GpuBackend::new_on(gpu.clone(), problem).unwrap();
    backend.set_growth_stretch(&g);
    let u = (0..n).map(|i| 1e-3 * ((i as f64) * 0.37).sin()).collect();
    let v = (0..n).map(|i| ((i as f64) * 0.11).cos()).collect();
    Mutex::new(Setup { backend, u, v })
}

static SETUPS: LazyLock<Option<[Mutex<Setup>; 2]>> = LazyLock::new(|| match Gpu::open() {
    Ok(gpu) => Some(ELEMENTS.map(|e| setup(&gpu, e))),
    Err(e) => {
        eprintln!("gpu_mechanics: no GPU, nothing measured: {e}");
        None
    }
});

fn setup_for(element: ElementKind) -> Option<std::sync::MutexGuard<'static, Setup>> {
    let setups = SETUPS.as_ref()?;
    Some(
        setups[ELEMENTS.iter().position(|e| *e == element).unwrap()]
            .lock()
            .unwrap(),
    )
}

fn main() {
    divan::main();
}

#[divan::bench(args = ELEMENTS, sample_count = 10)]
fn residual(bencher: divan::Bencher, element: ElementKind) {
    let Some(mut s) = setup_for(element) else {
        return;
    };
    let mut r = vec![0.0; s.u.len()];
    bencher
        .counter(divan::counter::ItemsCount::new(s.u.len()))
        .bench_local(|| {
            let Setup { backend, u, .. } = &mut *s;
            backend.residual(u, &mut r).unwrap();
        });
}

#[divan::bench(args = ELEMENTS, sample_count = 10)]
fn tangent_product(bencher: divan::Bencher, element: ElementKind) {
    let Some(mut s) = setup_for(element) else {
        return;
    };
    let mut y = vec![0.0; s.u.len()];
    bencher
        .counter(divan::counter::ItemsCount::new(s.u.len()))
        .bench_local(|| {
            let Setup { backend, u, v } = &mut *s;
            backend.apply_tangent(u, v, &mut y).unwrap();
        });
}

/// Ten products in one submission, kernels only; the counter is in free dofs per product.
#[divan::bench(args = ELEMENTS, sample_count = 5)]
fn tangent_product_kernel(bencher: divan::Bencher, element: ElementKind) {
    let Some(mut s) = setup_for(element) else {
        return;
    };
    {
        let Setup { backend, u, v } = &mut *s;
        let mut y = vec![0.0; u.len()];
        backend.apply_tangent(u, v, &mut y).unwrap();
    }
    bencher
        .counter(divan::counter::ItemsCount::new(10 * s.u.len()))
        .bench_local(|| s.backend.time_kernel(Kernel::TangentProduct, 10));
}

/// The setup for `element`, its backend focused on the cortex relaxation's elements (the
/// cortex and the subcortex's outermost layer) until the guard's holder calls `focus(None)`.
fn focused_setup_for(element: ElementKind) -> Option<std::sync::MutexGuard<'static, Setup>> {
    let mut s = setup_for(element)?;
    let cortex = CortexRelaxation::new(s.backend.problem()).expect("a cortex");
    s.backend.focus(Some(cortex.elements()));
    Some(s)
}

/// The tangent product through the backend interface, its sums focused.
#[divan::bench(args = ELEMENTS, sample_count = 10)]
fn focused_tangent_product(bencher: divan::Bencher, element: ElementKind) {
    let Some(mut s) = focused_setup_for(element) else {
        return;
    };
    let Setup { backend, u, v } = &mut *s;
    let mut y = vec![0.0; u.len()];
    bencher
        .counter(divan::counter::ItemsCount::new(u.len()))
        .bench_local(|| backend.apply_tangent(u, v, &mut y).unwrap());
    backend.focus(None);
}

/// As `tangent_product_kernel`, under the focus.
#[divan::bench(args = ELEMENTS, sample_count = 5)]
fn focused_tangent_product_kernel(bencher: divan::Bencher, element: ElementKind) {
    let Some(mut s) = focused_setup_for(element) else {
        return;
    };
    let Setup { backend, u, v } = &mut *s;
    let mut y = vec![0.0; u.len()];
    backend.apply_tangent(u, v, &mut y).unwrap();
    bencher
        .counter(divan::counter::ItemsCount::new(10 * u.len()))
        .bench_local(|| backend.time_kernel(Kernel::TangentProduct, 10));
    backend.focus(None);
}
