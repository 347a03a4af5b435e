//! The fields a snapshot holds: displacement and cell concentration at nodes; growth factor f,
//! Jg = det Fg and det Fe averaged over each element's quadrature points; the region id.

use super::vtu::{self, DataArray};
use crate::fem::dofs::DIM;
use crate::fem::geometry::ReferenceGeometry;
use crate::fem::hex::QPS;
use crate::fem::hex::displacement_gradient;
use crate::mesh::Mesh;
use crate::physics::growth::TangentialGrowth;
use crate::physics::mechanics::elastic_state;
use glam::DVec3;

/// The state of a run at one time.
pub struct Snapshot<'a> {
    pub mesh: &'a Mesh,
    pub geometry: &'a ReferenceGeometry,
    /// Growth normal at each quadrature point.
    pub normals: &'a [DVec3],
    /// Full displacement vector (all dofs; zeros without mechanics).
    pub u_full: &'a [f64],
    /// c at every node, where transport runs.
    pub c: Option<&'a [f64]>,
    /// f at each quadrature point.
    pub f: &'a [f64],
    /// g at each quadrature point.
    pub g: &'a [f64],
}

impl Snapshot<'_> {
    pub fn nodal_displacement(&self, node: usize) -> DVec3 {
        DVec3::from_slice(&self.u_full[DIM * node..DIM * node + 3])
    }

    pub fn max_displacement(&self) -> f64 {
        (0..self.mesh.n_nodes())
            .map(|n| self.nodal_displacement(n).length())
            .fold(0.0, f64::max)
    }

    /// det Fe averaged over each element's quadrature points (NaN-free: an inverted point
    /// contributes its negative Je).
    pub fn element_det_fe(&self) -> Vec<f64> {
        (0..self.mesh.n_elements())
            .map(|e| {
                let u = self.mesh.elements[e].map(|n| self.nodal_displacement(n as usize));
                let sum: f64 = self
                    .geometry
                    .element(e)
                    .iter()
                    .enumerate()
                    .map(|(q, qp)| {
                        let h = displacement_gradient(&u, &qp.grad_n);
                        let growth = TangentialGrowth {
                            g: self.g[QPS * e + q],
                            normal: self.normals[QPS * e + q],
                        };
                        match elastic_state(&h, &growth) {
                            Ok(s) => s.je(),
                            Err(inv) => inv.je,
                        }
                    })
                    .sum();
                sum / QPS as f64
            })
            .collect()
    }

    /// The .vtu bytes with the chosen fields.
    pub fn vtu(&self, fields: &[String]) -> Vec<u8> {
        let mean = |per_qp: &[f64], map: fn(f64) -> f64| -> Vec<f64> {
            per_qp
                .chunks(QPS)
                .map(|c| c.iter().map(|&v| map(v)).sum::<f64>() / QPS as f64)
                .collect()
        };
        let f = mean(self.f, |v| v);
        let jg = mean(self.g, |g| g * g);
        let det_fe = if fields.iter().any(|s| s == "det_Fe") {
            self.element_det_fe()
        } else {
            Vec::new()
        };
        let region: Vec<u8> = self.mesh.regions.iter().map(|r| *r as u8).collect();
        let has = |name: &str| fields.iter().any(|s| s == name);
        let mut point_data = Vec::new();
        if has("u") {
            point_data.push(DataArray::F64 {
                name: "u",
                components: 3,
                values: self.u_full,
            });
        }
        if let (true, Some(c)) = (has("c"), self.c) {
            point_data.push(DataArray::F64 {
                name: "c",
                components: 1,
                values: c,
            });
        }
        let mut cell_data = Vec::new();
        if has("f") {
            cell_data.push(DataArray::F64 {
                name: "f",
                components: 1,
                values: &f,
            });
        }
        if has("Jg") {
            cell_data.push(DataArray::F64 {
                name: "Jg",
                components: 1,
                values: &jg,
            });
        }
        if has("det_Fe") {
            cell_data.push(DataArray::F64 {
                name: "det_Fe",
                components: 1,
                values: &det_fe,
            });
        }
        if has("region") {
            cell_data.push(DataArray::U8 {
                name: "region",
                values: &region,
            });
        }
        vtu::unstructured_grid(
            &self.mesh.nodes,
            &self.mesh.elements,
            &point_data,
            &cell_data,
        )
    }
}
