//! The shell and slab generators: shared seams, the cortex interface resolved by element
//! faces, the pole node, tags, positive Jacobians and volumes that converge to the exact ones.

mod common;

use common::small_shell;
use std::collections::HashSet;
use std::f64::consts::PI;
use sulcus::fem::geometry::ReferenceGeometry;
use sulcus::mesh::quality::scaled_jacobian_range;
use sulcus::mesh::shell::hemi_ellipsoid_shell;
use sulcus::mesh::slab::{SlabSpec, slab};
use sulcus::mesh::{Region, tags};

fn volume(mesh: &sulcus::mesh::Mesh) -> f64 {
    ReferenceGeometry::new(mesh)
        .unwrap()
        .points
        .iter()
        .map(|q| q.dv)
        .sum()
}

fn rho(x: glam::DVec3, axes: [f64; 3]) -> f64 {
    ((x.x / axes[0]).powi(2) + (x.y / axes[1]).powi(2) + (x.z / axes[2]).powi(2)).sqrt()
}

#[test]
fn shell_nodes_are_shared_and_tagged_and_the_cortex_interface_is_a_layer() {
    let axes = [1.0, 0.75, 1.0];
    let spec = small_shell(8, 2, 3, axes);
    let mesh = hemi_ellipsoid_shell(&spec);
    // Half of the cubed sphere's 6n² + 2 nodes plus half of the 4n on the great circle X₁ = 0.
    let n_surf = 3 * 8 * 8 + 2 * 8 + 1;
    assert_eq!(mesh.n_nodes(), n_surf * 6);
    assert_eq!(mesh.n_elements(), 3 * 8 * 8 * 5);
    let distinct: HashSet<[i64; 3]> = mesh
        .nodes
        .iter()
        .map(|x| x.to_array().map(|v| (v * 1e9).round() as i64))
        .collect();
    assert_eq!(
        distinct.len(),
        mesh.n_nodes(),
        "duplicate nodes along the seams"
    );
    let rc = 0.9 * 20.0;
    for e in 0..mesh.n_elements() {
        let r: Vec<f64> = mesh
            .element_coordinates(e)
            .iter()
            .map(|&x| rho(x, axes))
            .collect();
        let (lo, hi) = r
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        match mesh.regions[e] {
            Region::Cortex => assert!(lo >= rc - 1e-12, "cortex element below the interface"),
            Region::Subcortex => assert!(hi <= rc + 1e-12, "subcortex element above the interface"),
        }
    }
    let pole = mesh.nodes[mesh.pole];
    assert!((pole - glam::DVec3::new(20.0, 0.0, 0.0)).length() < 1e-12);
    for (x, &t) in mesh.nodes.iter().zip(&mesh.node_tags) {
        assert_eq!(t & tags::INNER != 0, (rho(*x, axes) - 10.0).abs() < 1e-12);
        assert_eq!(t & tags::OUTER != 0, (rho(*x, axes) - 20.0).abs() < 1e-12);
        assert_eq!(t & tags::SYMMETRY_X1 != 0, x.x == 0.0);
        assert!(x.x >= 0.0);
    }
    let (q_min, q_max) = scaled_jacobian_range(&mesh);
    assert!(
        q_min > 0.3 && q_max <= 1.0 + 1e-12,
        "scaled Jacobian range {q_min} {q_max}"
    );
}

#[test]
fn shell_volume_converges_to_the_hemi_ellipsoidal_shell() {
    let axes = [1.0, 0.75, 1.0];
    let exact = 2.0 / 3.0 * PI * axes.iter().product::<f64>() * (20f64.powi(3) - 10f64.powi(3));
    let errors: Vec<f64> = [4, 8, 16]
        .iter()
        .map(|&n| {
            let mesh = hemi_ellipsoid_shell(&small_shell(n, 1, 2, axes));
            let volume = volume(&mesh);
            ((volume - exact) / exact).abs()
        })
        .collect();
    println!("volume errors {errors:?}");
    for w in errors.windows(2) {
        assert!((w[0] / w[1]).log2() > 1.9, "volume error order {errors:?}");
    }
}

#[test]
fn graded_layers_keep_the_interface_and_the_requested_ratio() {
    let mut spec = small_shell(4, 2, 5, [1.0, 1.0, 1.0]);
    spec.grading = 3.0;
    let r = spec.layer_radii();
    assert_eq!(r.len(), 2 + 5 + 1);
    assert_eq!(r[0], 10.0);
    assert!((r[5] - 18.0).abs() < 1e-12);
    assert_eq!(*r.last().unwrap(), 20.0);
    let ratio = (r[1] - r[0]) / (r[5] - r[4]);
    assert!((ratio - 3.0).abs() < 1e-12, "grading ratio {ratio}");
}

#[test]
fn slab_has_film_on_top_and_clamped_bottom() {
    let mesh = slab(&SlabSpec {
        size: [4.0, 2.0, 1.0],
        film_fraction: 0.2,
        nx: 4,
        ny: 2,
        film_layers: 1,
        substrate_layers: 4,
    });
    assert_eq!(mesh.n_elements(), 4 * 2 * 5);
    assert_eq!(mesh.count_tagged(tags::INNER), 5 * 3);
    assert_eq!(
        mesh.regions
            .iter()
            .filter(|r| **r == Region::Cortex)
            .count(),
        8
    );
    let volume = volume(&mesh);
    assert!((volume - 8.0).abs() < 1e-12);
}
