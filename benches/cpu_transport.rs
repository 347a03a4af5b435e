//! CPU cost of one backward-Euler step of the cell transport (element matrices, assembly over
//! the free nodes, sparse LU, solve) on ellipsoid-radial-07 at n = 32 (about 38k nodes), on the
//! reference configuration. `cargo bench --bench cpu_transport`.

use std::sync::{Arc, LazyLock, Mutex};
use sulcus::backend::cpu::transport::CpuTransport;
use sulcus::backend::transport::Transport;
use sulcus::case::Case;
use sulcus::fem::geometry::ReferenceGeometry;

struct Setup {
    transport: CpuTransport,
    c: Vec<f64>,
}

static SETUP: LazyLock<Mutex<Setup>> = LazyLock::new(|| {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/cases/ellipsoid-radial-07.toml"
    );
    let case = Case::load(path.as_ref(), &["mesh.n=32".to_string()]).unwrap();
    let mesh = Arc::new(sulcus::run::build_mesh(&case));
    let geometry = Arc::new(ReferenceGeometry::new(&mesh).unwrap());
    let c = sulcus::run::initial_concentration(&case, &mesh);
    let problem = sulcus::run::build_transport(&case, mesh.clone(), geometry);
    eprintln!(
        "ellipsoid-radial-07: {} nodes, {} elements, {} free transport dofs, {} nonzeros",
        mesh.n_nodes(),
        mesh.n_elements(),
        problem.dofs.n_free(),
        problem.pattern.nnz()
    );
    Mutex::new(Setup {
        transport: CpuTransport::new(problem),
        c,
    })
});

fn main() {
    divan::main();
}

#[divan::bench(sample_count = 5)]
fn transport_step(bencher: divan::Bencher) {
    let mut s = SETUP.lock().unwrap();
    let s = &mut *s;
    bencher.bench_local(|| s.transport.step(None, &s.c, 0.5).unwrap());
}

#[divan::bench(sample_count = 5)]
fn transport_residual(bencher: divan::Bencher) {
    let s = SETUP.lock().unwrap();
    bencher.bench_local(|| s.transport.residual(None, &s.c, &s.c, 0.5).unwrap());
}
