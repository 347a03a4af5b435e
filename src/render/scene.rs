//! The surface a picture shows: the deformed outer surface of a run's state, triangulated,
//! with the chosen field at its vertices.

use super::{RenderField, Surface};
use crate::fem::dofs::DIM;
use crate::mesh::Mesh;
use crate::morphometrics::curvature::{mean_curvature, vertex_normals};
use crate::morphometrics::surface::OuterSurface;
use glam::DVec3;

/// Whether values vary by more than 1e-6 relative.
fn varies(values: &[f64]) -> bool {
    let (lo, hi) = values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    hi - lo > 1e-6 * hi.abs().max(lo.abs())
}

/// The outer surface of `mesh` displaced by `u_full`, coloured by `field` (`C` needs `c`), and
/// the field it is coloured by: `Auto` is c where c varies over the outer surface, else the
/// normal displacement (proliferation alone keeps c uniform there).
pub fn outer_surface(
    mesh: &Mesh,
    u_full: &[f64],
    c: Option<&[f64]>,
    field: RenderField,
) -> Result<(Surface, RenderField), String> {
    let outer = OuterSurface::deformed(mesh, u_full);
    let triangles: Vec<[usize; 3]> = outer.triangles().collect();
    let normals = vertex_normals(&outer.points, &triangles);
    let c_values = c.map(|c| outer.nodes.iter().map(|&n| c[n]).collect::<Vec<f64>>());
    let field = match (field, &c_values) {
        (RenderField::Auto, Some(c)) if varies(c) => RenderField::C,
        (RenderField::Auto, _) => RenderField::NormalDisplacement,
        (f, _) => f,
    };
    let values = match field {
        RenderField::C => {
            c_values.ok_or("the field `c` is not in this state (transport does not run)")?
        }
        RenderField::NormalDisplacement | RenderField::Auto => outer
            .nodes
            .iter()
            .map(|&n| {
                let u = DVec3::from_slice(&u_full[DIM * n..DIM * n + 3]);
                u.dot(mesh.normals.at(mesh.nodes[n]))
            })
            .collect(),
        RenderField::MeanCurvature => mean_curvature(&outer.points, &triangles),
    };
    Ok((fan(&outer, normals, values), field))
}

/// The surface drawn: each quadrilateral as four triangles about its centre (the bilinear
/// patch's midpoint, the corners' mean), which the fixed two-triangle split would draw as a
/// saw-tooth wherever a fold runs diagonally across the elements.
fn fan(outer: &OuterSurface, mut normals: Vec<DVec3>, mut values: Vec<f64>) -> Surface {
    let mut positions = outer.points.clone();
    let mut triangles = Vec::with_capacity(4 * outer.quads.len());
    for q in &outer.quads {
        let centre = positions.len() as u32;
        let mean = |f: &dyn Fn(usize) -> DVec3| q.iter().map(|&i| f(i)).sum::<DVec3>() / 4.0;
        positions.push(mean(&|i| outer.points[i]));
        normals.push(mean(&|i| normals[i]).normalize_or_zero());
        values.push(q.iter().map(|&i| values[i]).sum::<f64>() / 4.0);
        for k in 0..4 {
            triangles.push([q[k] as u32, q[(k + 1) % 4] as u32, centre]);
        }
    }
    Surface {
        positions,
        normals,
        triangles,
        values,
    }
}

/// The colour bar's range: the values' extent; for signed fields ± the 99th percentile of |v|,
/// so that a few extreme points (the mean curvature at the mesh's irregular corners) do not
/// wash out the rest.
pub fn range(values: &[f64], signed: bool) -> (f64, f64) {
    let (lo, hi) = values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    if signed {
        let mut magnitudes: Vec<f64> = values.iter().map(|v| v.abs()).collect();
        magnitudes.sort_by(f64::total_cmp);
        let m = magnitudes[(magnitudes.len() - 1) * 99 / 100].max(1e-12);
        (-m, m)
    } else if hi > lo {
        (lo, hi)
    } else {
        (lo - 0.5, hi + 0.5)
    }
}
