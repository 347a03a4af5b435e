//! Dof maps: `components` dofs per node (dof = components·node + component; three for the
//! displacement, one for the cell concentration), split into free dofs (the unknowns the solvers
//! see) and prescribed dofs with their Dirichlet values.

use crate::mesh::{Mesh, tags};

pub const DIM: usize = 3;
const PRESCRIBED: u32 = u32::MAX;

#[derive(Clone, Debug)]
pub struct DofMap {
    components: usize,
    /// free index of each dof, or `PRESCRIBED`.
    free_of_dof: Vec<u32>,
    /// dof of each free index.
    dof_of_free: Vec<u32>,
    /// full-length vector holding the Dirichlet values (zero at free dofs).
    prescribed_values: Vec<f64>,
}

impl DofMap {
    /// Displacement dofs with Dirichlet conditions from (dof, value) pairs; every other dof is
    /// free.
    pub fn with_constraints(
        n_nodes: usize,
        constraints: impl IntoIterator<Item = (usize, f64)>,
    ) -> Self {
        Self::with_components(DIM, n_nodes, constraints)
    }

    /// `components` dofs per node with Dirichlet conditions from (dof, value) pairs.
    pub fn with_components(
        components: usize,
        n_nodes: usize,
        constraints: impl IntoIterator<Item = (usize, f64)>,
    ) -> Self {
        let n = components * n_nodes;
        let mut prescribed = vec![false; n];
        let mut prescribed_values = vec![0.0; n];
        for (dof, value) in constraints {
            prescribed[dof] = true;
            prescribed_values[dof] = value;
        }
        let mut free_of_dof = vec![PRESCRIBED; n];
        let mut dof_of_free = Vec::with_capacity(n);
        for dof in 0..n {
            if !prescribed[dof] {
                free_of_dof[dof] = dof_of_free.len() as u32;
                dof_of_free.push(dof as u32);
            }
        }
        DofMap {
            components,
            free_of_dof,
            dof_of_free,
            prescribed_values,
        }
    }

    /// The mechanics problem (paper eqs. 10a, 10b): u = 0 on the inner surface, u₁ = 0 on the
    /// basal plane X₁ = 0 (and u₂ = 0 on a slab's X₂ = 0 symmetry plane).
    pub fn mechanics(mesh: &Mesh) -> Self {
        let mut constraints = Vec::new();
        for (node, &t) in mesh.node_tags.iter().enumerate() {
            if t & tags::INNER != 0 {
                constraints.extend((0..DIM).map(|c| (DIM * node + c, 0.0)));
            } else {
                if t & tags::SYMMETRY_X1 != 0 {
                    constraints.push((DIM * node, 0.0));
                }
                if t & tags::SYMMETRY_X2 != 0 {
                    constraints.push((DIM * node + 1, 0.0));
                }
            }
        }
        Self::with_constraints(mesh.n_nodes(), constraints)
    }

    /// The cell concentration (paper eq. 6a): c = `c_inner` on the inner surface.
    pub fn concentration(mesh: &Mesh, c_inner: f64) -> Self {
        let constraints = (mesh.node_tags.iter().enumerate())
            .filter(|(_, t)| *t & tags::INNER != 0)
            .map(|(node, _)| (node, c_inner));
        Self::with_components(1, mesh.n_nodes(), constraints)
    }

    /// Dofs per node.
    pub fn components(&self) -> usize {
        self.components
    }

    pub fn n_dofs(&self) -> usize {
        self.free_of_dof.len()
    }

    pub fn n_free(&self) -> usize {
        self.dof_of_free.len()
    }

    /// Free index of a dof, if it is free.
    pub fn free(&self, dof: usize) -> Option<usize> {
        let f = self.free_of_dof[dof];
        (f != PRESCRIBED).then_some(f as usize)
    }

    pub fn dof_of_free(&self) -> &[u32] {
        &self.dof_of_free
    }

    /// The full displacement: free values scattered, Dirichlet values elsewhere.
    pub fn expand(&self, free: &[f64], full: &mut [f64]) {
        full.copy_from_slice(&self.prescribed_values);
        for (f, &dof) in self.dof_of_free.iter().enumerate() {
            full[dof as usize] = free[f];
        }
    }

    /// The free part of a full vector.
    pub fn restrict(&self, full: &[f64], free: &mut [f64]) {
        for (f, &dof) in self.dof_of_free.iter().enumerate() {
            free[f] = full[dof as usize];
        }
    }
}
