//! A film on a substrate: the box [0, Lx] × [0, Ly] × [0, H] with the film (the "cortex") on
//! top. The bottom is clamped (tagged inner), X₁ = 0 and X₂ = 0 are symmetry planes, the top is
//! the free outer surface. Used for benchmarks and patch tests.

use super::{Mesh, NormalField, Region, tags};
use glam::DVec3;

#[derive(Clone, Debug, PartialEq)]
pub struct SlabSpec {
    pub size: [f64; 3],
    pub film_fraction: f64,
    pub nx: usize,
    pub ny: usize,
    pub film_layers: usize,
    pub substrate_layers: usize,
}

pub fn slab(spec: &SlabSpec) -> Mesh {
    let [lx, ly, h] = spec.size;
    let zc = (1.0 - spec.film_fraction) * h;
    let (m, f) = (spec.substrate_layers, spec.film_layers);
    let z: Vec<f64> = (0..=m + f)
        .map(|k| {
            if k <= m {
                zc * k as f64 / m as f64
            } else {
                zc + (h - zc) * (k - m) as f64 / f as f64
            }
        })
        .collect();
    let x: Vec<f64> = (0..=spec.nx)
        .map(|i| lx * i as f64 / spec.nx as f64)
        .collect();
    let y: Vec<f64> = (0..=spec.ny)
        .map(|j| ly * j as f64 / spec.ny as f64)
        .collect();
    grid_box(&x, &y, &z, m)
}

/// The box gridded at the planes `x`, `y`, `z`, its first `substrate_layers` layers in z the
/// substrate, the rest the film.
pub(crate) fn grid_box(x: &[f64], y: &[f64], z: &[f64], substrate_layers: usize) -> Mesh {
    let (nx, ny, nz) = (x.len() - 1, y.len() - 1, z.len() - 1);
    let id = |i: usize, j: usize, k: usize| (k * (ny + 1) * (nx + 1) + j * (nx + 1) + i) as u32;
    let mut nodes = Vec::new();
    let mut node_tags = Vec::new();
    for (k, &zk) in z.iter().enumerate() {
        for (j, &yj) in y.iter().enumerate() {
            for (i, &xi) in x.iter().enumerate() {
                nodes.push(DVec3::new(xi, yj, zk));
                let mut t = 0;
                if k == 0 {
                    t |= tags::INNER;
                }
                if k == nz {
                    t |= tags::OUTER;
                }
                if i == 0 {
                    t |= tags::SYMMETRY_X1;
                }
                if j == 0 {
                    t |= tags::SYMMETRY_X2;
                }
                node_tags.push(t);
            }
        }
    }
    let mut elements = Vec::new();
    let mut regions = Vec::new();
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                elements.push([
                    id(i, j, k),
                    id(i + 1, j, k),
                    id(i + 1, j + 1, k),
                    id(i, j + 1, k),
                    id(i, j, k + 1),
                    id(i + 1, j, k + 1),
                    id(i + 1, j + 1, k + 1),
                    id(i, j + 1, k + 1),
                ]);
                regions.push(if k >= substrate_layers {
                    Region::Cortex
                } else {
                    Region::Subcortex
                });
            }
        }
    }
    Mesh {
        nodes,
        elements,
        regions,
        node_tags,
        pole: id(0, 0, nz) as usize,
        normals: NormalField::Constant(DVec3::Z),
    }
}
