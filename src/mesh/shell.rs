//! Hemispherical and hemi-ellipsoidal shells by an equiangular cubed-sphere map.
//!
//! The hemisphere X₁ ≥ 0 of the unit sphere is covered by the +X₁ cube face and the halves
//! X₁ ≥ 0 of the ±X₂ and ±X₃ faces, each gridded at equal angles (n cells along a full face
//! edge, n/2 across a half face). Seam nodes are shared. The surface grid is extruded along the
//! rays through radial layers rᵢ = r₀ < … < r_m = Ro, one of which is the cortex interface
//! (1 − t_c) Ro, and mapped to the ellipsoid by X ↦ (α X₁, β X₂, γ X₃). A node of layer k then has
//! ellipsoidal radius ρ = r_k exactly, so element faces lie on ρ = (1 − t_c) Ro.

use super::{Mesh, NormalField, Region, tags};
use glam::DVec3;
use std::collections::HashMap;
use std::f64::consts::FRAC_PI_4;

/// A fully resolved shell mesh request (case-file defaults already applied).
#[derive(Clone, Debug, PartialEq)]
pub struct ShellSpec {
    pub outer_radius: f64,
    pub inner_radius: f64,
    pub axes: [f64; 3],
    pub cortex_fraction: f64,
    /// Cells along a full cube-face edge; even, so the pole is a node.
    pub n: usize,
    pub cortex_layers: usize,
    pub subcortex_layers: usize,
    /// Thickness of the innermost subcortical layer over the outermost one (1 = uniform).
    pub grading: f64,
}

impl ShellSpec {
    /// The radii of the layer interfaces, inner surface first.
    pub fn layer_radii(&self) -> Vec<f64> {
        let (ri, ro) = (self.inner_radius, self.outer_radius);
        let rc = (1.0 - self.cortex_fraction) * ro;
        let m = self.subcortex_layers;
        // Subcortical thicknesses from the interface inward: t₀ qᵏ, q^(m−1) = grading.
        let q = if m > 1 {
            self.grading.powf(1.0 / (m - 1) as f64)
        } else {
            1.0
        };
        let weights: Vec<f64> = (0..m).map(|k| q.powi(k as i32)).collect();
        let total: f64 = weights.iter().sum();
        let mut radii = vec![rc];
        let mut r = rc;
        for w in &weights[..m - 1] {
            r -= (rc - ri) * w / total;
            radii.push(r);
        }
        radii.push(ri);
        radii.reverse();
        for k in 1..=self.cortex_layers {
            radii.push(rc + (ro - rc) * k as f64 / self.cortex_layers as f64);
        }
        *radii.last_mut().unwrap() = ro;
        radii
    }
}

/// Unit directions of the hemisphere's surface grid and its quadrilaterals, face by face.
#[derive(Clone, Debug)]
pub(crate) struct SurfaceGrid {
    pub directions: Vec<DVec3>,
    pub quads: Vec<[u32; 4]>,
    /// Each cube face's grid of direction indices, `ids[i][j]` (rows i across the face, columns
    /// j along it); its quadrilaterals are consecutive in `quads`, row by row.
    pub faces: Vec<Vec<Vec<u32>>>,
}

impl SurfaceGrid {
    /// The face's quadrilaterals, `ids[i][j]`, `ids[i + 1][j]`, `ids[i + 1][j + 1]`,
    /// `ids[i][j + 1]`, counter-clockwise seen from outside.
    pub(crate) fn from_faces(directions: Vec<DVec3>, faces: Vec<Vec<Vec<u32>>>) -> SurfaceGrid {
        let mut quads = Vec::new();
        for ids in &faces {
            for i in 0..ids.len() - 1 {
                for j in 0..ids[i].len() - 1 {
                    let q = [ids[i][j], ids[i + 1][j], ids[i + 1][j + 1], ids[i][j + 1]];
                    // Counter-clockwise seen from outside, so the extruded hexahedra are
                    // right-handed.
                    let p = q.map(|k| directions[k as usize]);
                    let outward = (p[1] - p[0]).cross(p[3] - p[0]).dot(p[0] + p[2]) > 0.0;
                    quads.push(if outward { q } else { [q[0], q[3], q[2], q[1]] });
                }
            }
        }
        SurfaceGrid {
            directions,
            quads,
            faces,
        }
    }
}

pub(crate) fn surface_grid(n: usize) -> SurfaceGrid {
    // tan of the equiangular coordinates −π/4 + k π/(2n); the ends are exactly ∓1 so that the
    // same seam point computed from two faces is bit-identical.
    let t: Vec<f64> = (0..=n)
        .map(|k| match k {
            0 => -1.0,
            k if k == n => 1.0,
            k if 2 * k == n => 0.0,
            k => (-FRAC_PI_4 + k as f64 * 2.0 * FRAC_PI_4 / n as f64).tan(),
        })
        .collect();
    let half = n / 2;
    type Face = (
        std::ops::RangeInclusive<usize>,
        Box<dyn Fn(f64, f64) -> DVec3>,
    );
    let faces: [Face; 5] = [
        (0..=n, Box::new(|a, b| DVec3::new(1.0, a, b))),
        (half..=n, Box::new(|a, b| DVec3::new(a, 1.0, b))),
        (half..=n, Box::new(|a, b| DVec3::new(a, -1.0, b))),
        (half..=n, Box::new(|a, b| DVec3::new(a, b, 1.0))),
        (half..=n, Box::new(|a, b| DVec3::new(a, b, -1.0))),
    ];
    let mut index: HashMap<[i64; 3], u32> = HashMap::new();
    let mut directions = Vec::new();
    let mut grids = Vec::new();
    for (range, dir) in &faces {
        let ids: Vec<Vec<u32>> = range
            .clone()
            .map(|i| {
                (0..=n)
                    .map(|j| {
                        let d = dir(t[i], t[j]).normalize();
                        let key = d
                            .to_array()
                            .map(|v| (v * (1u64 << 40) as f64).round() as i64);
                        *index.entry(key).or_insert_with(|| {
                            directions.push(d);
                            (directions.len() - 1) as u32
                        })
                    })
                    .collect()
            })
            .collect();
        grids.push(ids);
    }
    SurfaceGrid::from_faces(directions, grids)
}

pub fn hemi_ellipsoid_shell(spec: &ShellSpec) -> Mesh {
    extrude(
        &surface_grid(spec.n),
        &spec.layer_radii(),
        spec.subcortex_layers,
        DVec3::from_array(spec.axes),
    )
}

/// The shell over `grid` through the layer interfaces `radii` (inner surface first), its first
/// `subcortex_layers` layers subcortex, the rest cortex, mapped to the ellipsoid of `axes`.
pub(crate) fn extrude(
    grid: &SurfaceGrid,
    radii: &[f64],
    subcortex_layers: usize,
    axes: DVec3,
) -> Mesh {
    let n_surf = grid.directions.len();
    let n_layers = radii.len() - 1;

    let mut nodes = Vec::with_capacity(n_surf * radii.len());
    let mut node_tags = Vec::with_capacity(n_surf * radii.len());
    for (k, &r) in radii.iter().enumerate() {
        for d in &grid.directions {
            nodes.push(axes * *d * r);
            let mut t = 0;
            if k == 0 {
                t |= tags::INNER;
            }
            if k == n_layers {
                t |= tags::OUTER;
            }
            if d.x == 0.0 {
                t |= tags::SYMMETRY_X1;
            }
            node_tags.push(t);
        }
    }
    let mut elements = Vec::with_capacity(grid.quads.len() * n_layers);
    let mut regions = Vec::with_capacity(grid.quads.len() * n_layers);
    for k in 0..n_layers {
        let below = (k * n_surf) as u32;
        let above = ((k + 1) * n_surf) as u32;
        let region = if k >= subcortex_layers {
            Region::Cortex
        } else {
            Region::Subcortex
        };
        for q in &grid.quads {
            elements.push([
                below + q[0],
                below + q[1],
                below + q[2],
                below + q[3],
                above + q[0],
                above + q[1],
                above + q[2],
                above + q[3],
            ]);
            regions.push(region);
        }
    }
    let pole_dir = grid
        .directions
        .iter()
        .position(|d| *d == DVec3::X)
        .expect("an even n puts a node at the pole");
    Mesh {
        nodes,
        elements,
        regions,
        node_tags,
        pole: n_layers * n_surf + pole_dir,
        normals: NormalField::Ellipsoidal { axes },
    }
}
