//! The deformed outer surface as a quadrilateral mesh of its own, and the measures of it that
//! summary.json reports: its deformed area over its reference area, and the spread of the outer
//! nodes' normal displacement about its mean, which folds raise and smooth growth does not.

use crate::fem::dofs::DIM;
use crate::mesh::{Mesh, tags};
use glam::DVec3;

/// The outer surface in its own numbering: point `i` is mesh node `nodes[i]` at `points[i]`.
#[derive(Clone, Debug)]
pub struct OuterSurface {
    pub points: Vec<DVec3>,
    /// Bilinear quadrilaterals, corners in order around each.
    pub quads: Vec<[usize; 4]>,
    pub nodes: Vec<usize>,
}

impl OuterSurface {
    /// The outer surface of `mesh` displaced by `u_full` (3 values per mesh node).
    pub fn deformed(mesh: &Mesh, u_full: &[f64]) -> OuterSurface {
        let faces = mesh.outer_faces();
        let mut local = vec![usize::MAX; mesh.n_nodes()];
        let mut nodes = Vec::new();
        let quads = faces
            .iter()
            .map(|f| {
                f.map(|n| {
                    let n = n as usize;
                    if local[n] == usize::MAX {
                        local[n] = nodes.len();
                        nodes.push(n);
                    }
                    local[n]
                })
            })
            .collect();
        let points = nodes
            .iter()
            .map(|&n| displaced(mesh, u_full, n as u32))
            .collect();
        OuterSurface {
            points,
            quads,
            nodes,
        }
    }

    pub fn area(&self) -> f64 {
        self.quads
            .iter()
            .map(|q| quad_area(q.map(|i| self.points[i])))
            .sum()
    }

    /// The area that belongs to each point: a quarter of each quadrilateral around it.
    pub fn point_areas(&self) -> Vec<f64> {
        let mut a = vec![0.0; self.points.len()];
        for q in &self.quads {
            let quarter = 0.25 * quad_area(q.map(|i| self.points[i]));
            for &i in q {
                a[i] += quarter;
            }
        }
        a
    }

    /// Whether each point lies on the surface's open boundary: on an edge of only one
    /// quadrilateral.
    pub fn rim(&self) -> Vec<bool> {
        let mut uses = std::collections::HashMap::new();
        for q in &self.quads {
            for k in 0..4 {
                let (a, b) = (q[k], q[(k + 1) % 4]);
                *uses.entry((a.min(b), a.max(b))).or_insert(0u8) += 1;
            }
        }
        let mut rim = vec![false; self.points.len()];
        for ((a, b), n) in uses {
            if n == 1 {
                rim[a] = true;
                rim[b] = true;
            }
        }
        rim
    }

    /// Each quadrilateral as two triangles (split along its 0–2 diagonal).
    pub fn triangles(&self) -> impl Iterator<Item = [usize; 3]> + '_ {
        self.quads
            .iter()
            .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
    }
}

/// Area of the bilinear quadrilateral through four corners (2×2 Gauss on |∂x/∂ξ × ∂x/∂η|).
fn quad_area(x: [DVec3; 4]) -> f64 {
    let g = 1.0 / 3f64.sqrt();
    [(-g, -g), (g, -g), (g, g), (-g, g)]
        .iter()
        .map(|&(s, t)| {
            let dxi = ((x[1] - x[0]) * (1.0 - t) + (x[2] - x[3]) * (1.0 + t)) * 0.25;
            let deta = ((x[3] - x[0]) * (1.0 - s) + (x[2] - x[1]) * (1.0 + s)) * 0.25;
            dxi.cross(deta).length()
        })
        .sum()
}

fn displaced(mesh: &Mesh, u_full: &[f64], n: u32) -> DVec3 {
    let n = n as usize;
    mesh.nodes[n] + DVec3::from_slice(&u_full[DIM * n..DIM * n + 3])
}

/// Deformed outer area over reference outer area.
pub fn outer_area_ratio(mesh: &Mesh, u_full: &[f64]) -> f64 {
    let faces = mesh.outer_faces();
    let reference: f64 = faces
        .iter()
        .map(|f| quad_area(f.map(|n| mesh.nodes[n as usize])))
        .sum();
    let deformed: f64 = faces
        .iter()
        .map(|f| quad_area(f.map(|n| displaced(mesh, u_full, n))))
        .sum();
    deformed / reference
}

/// (rms, max − min) of uₙ = u·N over the outer nodes, about their mean; N the surface normal of
/// the reference shell.
pub fn outer_normal_displacement_spread(mesh: &Mesh, u_full: &[f64]) -> (f64, f64) {
    let un: Vec<f64> = (0..mesh.n_nodes())
        .filter(|&n| mesh.node_tags[n] & tags::OUTER != 0)
        .map(|n| {
            let u = DVec3::from_slice(&u_full[DIM * n..DIM * n + 3]);
            u.dot(mesh.normals.at(mesh.nodes[n]))
        })
        .collect();
    if un.is_empty() {
        return (0.0, 0.0);
    }
    let mean = un.iter().sum::<f64>() / un.len() as f64;
    let rms = (un.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / un.len() as f64).sqrt();
    let (lo, hi) = un
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    (rms, hi - lo)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shell::{ShellSpec, hemi_ellipsoid_shell};

    #[test]
    fn a_uniform_radial_stretch_scales_the_outer_area_by_its_square() {
        let mesh = hemi_ellipsoid_shell(&ShellSpec {
            outer_radius: 20.0,
            inner_radius: 10.0,
            axes: [1.0, 1.0, 1.0],
            cortex_fraction: 0.1,
            n: 8,
            cortex_layers: 1,
            subcortex_layers: 2,
            grading: 1.0,
        });
        let u: Vec<f64> = mesh
            .nodes
            .iter()
            .flat_map(|x| (*x * 0.1).to_array())
            .collect();
        assert!((outer_area_ratio(&mesh, &u) - 1.21).abs() < 1e-12);
        // The outer area is close to the hemisphere's 2π Ro².
        let zero = vec![0.0; u.len()];
        assert!((outer_area_ratio(&mesh, &zero) - 1.0).abs() < 1e-15);
        let faces = mesh.outer_faces();
        let area: f64 = faces
            .iter()
            .map(|f| quad_area(f.map(|n| mesh.nodes[n as usize])))
            .sum();
        let exact = 2.0 * std::f64::consts::PI * 400.0;
        assert!((area - exact).abs() < 0.02 * exact, "{area} vs {exact}");
        // A uniform normal displacement has no spread.
        let (rms, range) = outer_normal_displacement_spread(&mesh, &u);
        assert!(rms < 1e-12 && range < 1e-12);
    }
}
