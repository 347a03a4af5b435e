//! Helpers shared by the integration tests.
#![allow(dead_code)]

use sulcus::backend::MechanicsProblem;
use sulcus::mesh::shell::{ShellSpec, hemi_ellipsoid_shell};
use sulcus::physics::material::NeoHookean;
use sulcus::physics::mechanics::StressForm;

/// The paper's material (Table 1).
pub const PAPER_MATERIAL: NeoHookean = NeoHookean {
    lambda: 8.2e4,
    mu: 1.67e3,
};

pub fn small_shell(
    n: usize,
    cortex_layers: usize,
    subcortex_layers: usize,
    axes: [f64; 3],
) -> ShellSpec {
    ShellSpec {
        outer_radius: 20.0,
        inner_radius: 10.0,
        axes,
        cortex_fraction: 0.1,
        n,
        cortex_layers,
        subcortex_layers,
        grading: 1.0,
    }
}

pub fn shell_problem(spec: &ShellSpec, form: StressForm) -> MechanicsProblem {
    MechanicsProblem::with_standard_constraints(hemi_ellipsoid_shell(spec), PAPER_MATERIAL, form)
        .unwrap()
}

/// A deterministic pseudo-random sequence in [−1, 1) (SplitMix64).
pub struct Lcg(pub u64);

impl Lcg {
    pub fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// The GPU for a test. Where none opens the test is skipped with a line on stderr — unless
/// `SULCUS_REQUIRE_GPU=1` (CI, with lavapipe installed), where that is a failure.
pub fn gpu_or_skip(test: &str) -> Option<sulcus::backend::gpu::Gpu> {
    match sulcus::backend::gpu::Gpu::open() {
        Ok(gpu) => Some(gpu),
        Err(e) if std::env::var("SULCUS_REQUIRE_GPU").as_deref() == Ok("1") => {
            panic!("{test}: SULCUS_REQUIRE_GPU=1 but no GPU opens: {e}")
        }
        Err(e) => {
            eprintln!("{test}: skipped, no GPU: {e}");
            None
        }
    }
}

/// |a − b| / |b|.
pub fn relative_error(a: &[f64], b: &[f64]) -> f64 {
    let gap: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    sulcus::linalg::space::norm(&gap) / sulcus::linalg::space::norm(b)
}

/// Asserts |a − b| ≤ tol |b|, naming `what` and the ratio where it fails.
pub fn assert_close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    let relative = relative_error(a, b);
    assert!(relative <= tol, "{what}: |a − b| / |b| = {relative:.2e}");
}

/// Pᵀ K P x_c over free dofs: the coarse vector x_c prolonged by `transfer`, `apply` (y = K x
/// on the fine free dofs) and restricted back, for holding a Galerkin coarse operator to it.
pub fn galerkin_product(
    transfer: &sulcus::mesh::hierarchy::Transfer,
    fine_dofs: &sulcus::fem::dofs::DofMap,
    coarse_dofs: &sulcus::fem::dofs::DofMap,
    xc: &[f64],
    apply: impl FnOnce(&[f64], &mut [f64]),
) -> Vec<f64> {
    let mut xc_full = vec![0.0; coarse_dofs.n_dofs()];
    coarse_dofs.expand(xc, &mut xc_full);
    let mut x_full = vec![0.0; fine_dofs.n_dofs()];
    transfer.prolong(&xc_full, &mut x_full, 3);
    let mut x = vec![0.0; fine_dofs.n_free()];
    fine_dofs.restrict(&x_full, &mut x);
    let mut y = vec![0.0; x.len()];
    apply(&x, &mut y);
    let mut y_full = vec![0.0; fine_dofs.n_dofs()];
    fine_dofs.expand(&y, &mut y_full);
    let mut yc_full = vec![0.0; coarse_dofs.n_dofs()];
    transfer.restrict(&y_full, &mut yc_full, 3);
    let mut product = vec![0.0; xc.len()];
    coarse_dofs.restrict(&yc_full, &mut product);
    product
}

/// The column `name` of the run folder `out`'s energy.csv, one value per step, as written.
pub fn energy_column(out: &std::path::Path, name: &str) -> Vec<String> {
    let csv = std::fs::read_to_string(out.join("energy.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let column = (header.iter().position(|h| *h == name))
        .unwrap_or_else(|| panic!("energy.csv has no column {name}: {header:?}"));
    lines
        .map(|l| l.split(',').nth(column).unwrap().to_string())
        .collect()
}

/// The nodes of cortex elements, and the elements with one of them.
pub fn cortex(problem: &MechanicsProblem) -> (Vec<bool>, Vec<u32>) {
    let mesh = &problem.mesh;
    let mut nodes = vec![false; mesh.n_nodes()];
    for (element, &region) in mesh.elements.iter().zip(&mesh.regions) {
        if region == sulcus::mesh::Region::Cortex {
            element.iter().for_each(|&a| nodes[a as usize] = true);
        }
    }
    let elements = (0..mesh.n_elements() as u32)
        .filter(|&e| mesh.elements[e as usize].iter().any(|&a| nodes[a as usize]))
        .collect();
    (nodes, elements)
}

/// Whether each free dof is a node's of `nodes`.
pub fn cortical_dofs(problem: &MechanicsProblem, nodes: &[bool]) -> Vec<bool> {
    (problem.dofs.dof_of_free().iter())
        .map(|&dof| nodes[dof as usize / sulcus::fem::dofs::DIM])
        .collect()
}

/// v with the entries outside `mask` zeroed.
pub fn masked(v: &[f64], mask: &[bool]) -> Vec<f64> {
    v.iter()
        .zip(mask)
        .map(|(&x, &m)| if m { x } else { 0.0 })
        .collect()
}
