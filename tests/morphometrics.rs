//! Morphometrics against surfaces whose answers are known: a smooth hemisphere (GI = 1, no
//! sulci), a sinusoidally corrugated film (GI = its analytic area ratio, wavelength = the
//! corrugation's) and a hemisphere corrugated around its axis (wavelength = arc per period).

use glam::DVec3;
use std::f64::consts::PI;
use sulcus::mesh::Mesh;
use sulcus::mesh::shell::{ShellSpec, hemi_ellipsoid_shell};
use sulcus::mesh::slab::{SlabSpec, slab};
use sulcus::mesh::tags;
use sulcus::morphometrics::hull::Opening;
use sulcus::morphometrics::surface::OuterSurface;
use sulcus::morphometrics::{CutAt, Settings, measure};

fn hemisphere(n: usize) -> Mesh {
    hemi_ellipsoid_shell(&ShellSpec {
        outer_radius: 20.0,
        inner_radius: 10.0,
        axes: [1.0, 1.0, 1.0],
        cortex_fraction: 0.1,
        n,
        cortex_layers: 1,
        subcortex_layers: 1,
        grading: 1.0,
    })
}

fn shell_settings(cut_at: CutAt, sulcus_depth: f64) -> Settings {
    Settings {
        opening: Opening::Rim { base: DVec3::NEG_X },
        cut_normal: DVec3::X,
        cut_at,
        sulcus_depth,
    }
}

/// Displacement of each outer node by `f(X)`, zero elsewhere.
fn displace_outer(mesh: &Mesh, f: impl Fn(DVec3) -> DVec3) -> Vec<f64> {
    (0..mesh.n_nodes())
        .flat_map(|n| {
            let u = if mesh.node_tags[n] & tags::OUTER != 0 {
                f(mesh.nodes[n])
            } else {
                DVec3::ZERO
            };
            u.to_array()
        })
        .collect()
}

#[test]
fn a_smooth_hemisphere_has_a_gyrification_index_of_one_within_mesh_error() {
    let mut errors = Vec::new();
    for n in [8, 16] {
        let mesh = hemisphere(n);
        let surface = OuterSurface::deformed(&mesh, &vec![0.0; 3 * mesh.n_nodes()]);
        let m = measure(&surface, &shell_settings(CutAt::DeepestSulcus, 0.25)).unwrap();
        errors.push((m.gyrification_index - 1.0).abs());
        assert!(m.sulcal_depth_max < 0.25, "n = {n}: {m:?}");
        assert_eq!(m.fold_onset, None, "n = {n}");
        assert_eq!(m.wavelength, None, "n = {n}");
        assert_eq!(m.beyond_basal_plane, Some(0), "n = {n}");
    }
    // Without leaving the basal facets out the index would be 2/3.
    assert!(errors[1] < 5e-3, "{errors:?}");
    assert!(
        errors[1] < errors[0],
        "no convergence with the mesh: {errors:?}"
    );
    // An affine shear keeps the surface convex and its rim planar but tilts the rim out of the
    // plane X₁ = 0: still no fold, GI still 1.
    let mesh = hemisphere(16);
    let sheared: Vec<f64> = mesh
        .nodes
        .iter()
        .flat_map(|x| [0.2 * x.y, 0.0, 0.0])
        .collect();
    let surface = OuterSurface::deformed(&mesh, &sheared);
    let m = measure(&surface, &shell_settings(CutAt::DeepestSulcus, 0.25)).unwrap();
    assert!((m.gyrification_index - 1.0).abs() < 5e-3, "{m:?}");
    assert_eq!(m.fold_onset, None);
    // Points next to the rim pushed 1 mm below the basal plane (folds there can do this): the
    // hull facets under them face the base and stay out of the envelope.
    let dipped = displace_outer(&mesh, |x| {
        if x.x > 0.0 && x.x < 3.0 && x.y > 0.0 && x.z > 0.0 {
            -DVec3::X * (x.x + 1.0)
        } else {
            DVec3::ZERO
        }
    });
    let surface = OuterSurface::deformed(&mesh, &dipped);
    let m = measure(&surface, &shell_settings(CutAt::DeepestSulcus, 0.25)).unwrap();
    assert!(m.gyrification_index > 0.99, "{m:?}");
    // Every one of them lies beyond the basal plane, and no other point does.
    let dipped_points = (0..mesh.n_nodes())
        .filter(|&n| mesh.node_tags[n] & tags::OUTER != 0)
        .filter(|&n| dipped[3 * n] < 0.0)
        .count();
    assert!(dipped_points > 0);
    assert_eq!(m.beyond_basal_plane, Some(dipped_points));
}

/// A film of [0, 3λ] × [0, W] whose top is displaced by A cos(2πx/λ).
fn corrugated_film(amplitude: f64, wavelength: f64, nx: usize) -> (Mesh, Vec<f64>) {
    let mesh = slab(&SlabSpec {
        size: [3.0 * wavelength, 4.0, 1.0],
        film_fraction: 0.5,
        nx,
        ny: 8,
        film_layers: 1,
        substrate_layers: 1,
    });
    let k = 2.0 * PI / wavelength;
    let u = displace_outer(&mesh, |x| DVec3::Z * amplitude * (k * x.x).cos());
    (mesh, u)
}

fn film_settings(cut_at: CutAt, sulcus_depth: f64) -> Settings {
    Settings {
        opening: Opening::Facing { up: DVec3::Z },
        cut_normal: DVec3::Y,
        cut_at,
        sulcus_depth,
    }
}

#[test]
fn a_corrugated_film_has_the_analytic_area_ratio_as_its_gyrification_index() {
    let (a, lambda) = (1.0, 5.0);
    let (mesh, u) = corrugated_film(a, lambda, 600);
    let surface = OuterSurface::deformed(&mesh, &u);
    let m = measure(&surface, &film_settings(CutAt::At(2.0), 0.5)).unwrap();
    assert_eq!(m.beyond_basal_plane, None, "a film has no basal plane");
    // Area ratio (1/λ) ∫₀^λ √(1 + (A k sin kx)²) dx, by Simpson's rule on 2000 intervals.
    let k = 2.0 * PI / lambda;
    let h = lambda / 2000.0;
    let g = |x: f64| (1.0 + (a * k * (k * x).sin()).powi(2)).sqrt();
    let simpson: f64 = (0..1000)
        .map(|i| {
            let x = 2.0 * i as f64 * h;
            h / 3.0 * (g(x) + 4.0 * g(x + h) + g(x + 2.0 * h))
        })
        .sum();
    let exact = simpson / lambda;
    assert!(
        exact > 1.3,
        "the test needs a strongly corrugated film: {exact}"
    );
    let rel = (m.gyrification_index - exact).abs() / exact;
    assert!(rel < 1e-3, "GI {} against {exact}", m.gyrification_index);
    // The troughs lie 2A below the crests' plane.
    assert!((m.sulcal_depth_max - 2.0 * a).abs() < 1e-3, "{m:?}");
    assert!((m.sulcal_depth_mean - a).abs() < 0.05 * a, "{m:?}");
}

#[test]
fn the_wavelength_of_a_sinusoidal_corrugation_is_recovered_to_two_percent() {
    let lambda = 5.0;
    // 173 elements over three wavelengths: no node sits on a crest.
    let (mesh, u) = corrugated_film(0.5, lambda, 173);
    let surface = OuterSurface::deformed(&mesh, &u);
    let m = measure(&surface, &film_settings(CutAt::At(2.0), 0.25)).unwrap();
    assert_eq!(m.wavelength_crests, 4, "{m:?}");
    let w = m.wavelength.unwrap();
    assert!((w - lambda).abs() < 0.02 * lambda, "{w} against {lambda}");

    // A hemisphere corrugated around its axis: u = A cos(kθ) sin²φ outward, φ from the pole.
    let mesh = hemisphere(32);
    let (amplitude, k) = (0.3, 16.0);
    let u = displace_outer(&mesh, |x| {
        let r = x.length();
        let theta = x.z.atan2(x.y);
        let sin2 = (x.y * x.y + x.z * x.z) / (r * r);
        x / r * amplitude * (k * theta).cos() * sin2
    });
    let surface = OuterSurface::deformed(&mesh, &u);
    let m = measure(&surface, &shell_settings(CutAt::At(10.0), 0.1)).unwrap();
    assert_eq!(m.wavelength_crests, 16, "{m:?}");
    // The cut at x₁ = 10 is a circle of radius √(20² − 10²); crests lie A sin²φ outside it.
    let sin2 = 300.0 / 400.0;
    let r = 300f64.sqrt() + amplitude * sin2;
    let chord = 2.0 * r * (PI / k).sin();
    let w = m.wavelength.unwrap();
    assert!((w - chord).abs() < 0.02 * chord, "{w} against {chord}");
    assert!(m.fold_onset.unwrap() > 15.0, "{m:?}");
}

#[test]
fn the_mean_curvature_of_a_sphere_is_its_inverse_radius() {
    let mesh = hemisphere(16);
    let surface = OuterSurface::deformed(&mesh, &vec![0.0; 3 * mesh.n_nodes()]);
    let triangles: Vec<[usize; 3]> = surface.triangles().collect();
    let h = sulcus::morphometrics::curvature::mean_curvature(&surface.points, &triangles);
    // Away from the open rim, where the stencil is cut off and H is reported as 0.
    let inner: Vec<f64> = surface
        .points
        .iter()
        .zip(&h)
        .filter(|(p, _)| p.x > 2.0)
        .map(|(_, &h)| h)
        .collect();
    assert!(!inner.is_empty());
    // The cube-sphere's three valence-3 corners (an irregular stencil) are 60 % high; every
    // other point is within 4 %.
    let off = |tol: f64| {
        inner
            .iter()
            .filter(|&&h| (h * 20.0 - 1.0).abs() > tol)
            .count()
    };
    assert!(off(0.04) <= 3, "{} points off by more than 4 %", off(0.04));
    assert_eq!(off(0.7), 0, "a point off by more than 70 %");
}
