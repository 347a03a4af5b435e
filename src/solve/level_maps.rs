//! What carries a state between two levels of the mesh hierarchy over their free dofs, for the
//! multigrid V-cycle (`solve::multigrid`) and the coarse predictor (`solve::nested`): P per
//! displacement component, injection (coarse nodes are fine nodes), and the growth stretch
//! averaged onto the coarse quadrature points.

use crate::fem::dofs::{DIM, DofMap};
use crate::fem::hex::{NODES, QPS};
use crate::mesh::Mesh;
use crate::mesh::hierarchy::Transfer;

/// P between the free dofs of two levels: one row per finer free dof.
pub struct DofTransfer {
    offsets: Vec<u32>,
    coarse: Vec<u32>,
    weights: Vec<f64>,
}

impl DofTransfer {
    /// The nodal P of `t` per displacement component, over the free dofs (a prescribed coarse
    /// dof is zero in every correction and increment, so it drops out).
    pub fn new(t: &Transfer, fine: &DofMap, coarse: &DofMap) -> Self {
        let mut offsets = vec![0];
        let (mut cols, mut weights) = (Vec::new(), Vec::new());
        for &dof in fine.dof_of_free() {
            let (node, c) = (dof as usize / DIM, dof as usize % DIM);
            for (j, w) in t.row(node) {
                if let Some(f) = coarse.free(DIM * j + c) {
                    cols.push(f as u32);
                    weights.push(w);
                }
            }
            offsets.push(cols.len() as u32);
        }
        DofTransfer {
            offsets,
            coarse: cols,
            weights,
        }
    }

    fn row(&self, i: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        let range = self.offsets[i] as usize..self.offsets[i + 1] as usize;
        self.coarse[range.clone()]
            .iter()
            .zip(&self.weights[range])
            .map(|(&c, &w)| (c as usize, w))
    }

    /// fine += P coarse.
    pub fn prolong_add(&self, coarse: &[f64], fine: &mut [f64]) {
        for (i, f) in fine.iter_mut().enumerate() {
            *f += self.row(i).map(|(j, w)| w * coarse[j]).sum::<f64>();
        }
    }

    /// coarse = Pᵀ fine.
    pub fn restrict(&self, fine: &[f64], coarse: &mut [f64]) {
        coarse.fill(0.0);
        for (i, &f) in fine.iter().enumerate() {
            for (j, w) in self.row(i) {
                coarse[j] += w * f;
            }
        }
    }
}

/// The maps from a finer level to the next coarser one.
pub struct LevelMaps {
    /// P from the coarser level's free dofs to the finer's.
    pub transfer: DofTransfer,
    /// The finer free dof at each coarser free dof (same node, same component).
    injection: Vec<usize>,
    /// Per coarser element, the finer element at each corner (the one holding quadrature
    /// point a).
    corner_child: Vec<[usize; NODES]>,
}

impl LevelMaps {
    /// For `transfer` from the coarser mesh to the finer, each with its dof map (the standard
    /// constraints on both).
    pub fn new(
        transfer: &Transfer,
        finer: (&Mesh, &DofMap),
        coarser: (&Mesh, &DofMap),
    ) -> LevelMaps {
        let ((finer_mesh, finer_dofs), (mesh, dofs)) = (finer, coarser);
        let fine_node = transfer.injection();
        let injection = dofs
            .dof_of_free()
            .iter()
            .map(|&d| {
                let (node, c) = (d as usize / DIM, d as usize % DIM);
                finer_dofs
                    .free(DIM * fine_node[node] + c)
                    .expect("the same constraints on the same point")
            })
            .collect();
        let mut corner_child = vec![[usize::MAX; NODES]; mesh.n_elements()];
        for (e, &parent) in transfer.parent.iter().enumerate() {
            for (a, &corner) in mesh.elements[parent as usize].iter().enumerate() {
                if finer_mesh.elements[e][a] as usize == fine_node[corner as usize] {
                    corner_child[parent as usize][a] = e;
                }
            }
        }
        LevelMaps {
            transfer: DofTransfer::new(transfer, finer_dofs, dofs),
            injection,
            corner_child,
        }
    }

    /// A finer state (free dofs) at the coarser level's free dofs.
    pub fn inject(&self, finer: &[f64]) -> Vec<f64> {
        self.injection.iter().map(|&f| finer[f]).collect()
    }

    /// The growth stretch at each coarser quadrature point: the mean of g over the finer
    /// element at that corner (the finer element covering the point).
    pub fn restrict_growth(&self, finer_g: &[f64], g: &mut [f64]) {
        for (e, children) in self.corner_child.iter().enumerate() {
            for (q, &child) in children.iter().enumerate() {
                let finer = &finer_g[QPS * child..QPS * (child + 1)];
                g[QPS * e + q] = finer.iter().sum::<f64>() / QPS as f64;
            }
        }
    }
}
