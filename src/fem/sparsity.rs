//! The sparsity pattern of an operator over free dofs, in compressed sparse column form: dofs i
//! and j couple when their nodes share an element.

use super::dofs::DofMap;
use crate::mesh::Mesh;

#[derive(Clone, Debug)]
pub struct Pattern {
    pub n: usize,
    pub col_ptr: Vec<u32>,
    /// row indices, sorted within each column.
    pub row_idx: Vec<u32>,
}

impl Pattern {
    pub fn new(mesh: &Mesh, dofs: &DofMap) -> Self {
        let n_nodes = mesh.n_nodes();
        let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); n_nodes];
        for nodes in &mesh.elements {
            for &a in nodes {
                neighbours[a as usize].extend_from_slice(nodes);
            }
        }
        for list in &mut neighbours {
            list.sort_unstable();
            list.dedup();
        }
        let n = dofs.n_free();
        let k = dofs.components();
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0u32);
        for &dof in dofs.dof_of_free() {
            let node = dof as usize / k;
            for &m in &neighbours[node] {
                for c in 0..k {
                    if let Some(f) = dofs.free(k * m as usize + c) {
                        row_idx.push(f as u32);
                    }
                }
            }
            col_ptr.push(row_idx.len() as u32);
        }
        Pattern {
            n,
            col_ptr,
            row_idx,
        }
    }

    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// For each stored entry (i, j), the position of (j, i); the pattern is structurally symmetric.
    pub fn transpose_positions(&self) -> Vec<u32> {
        (0..self.n)
            .flat_map(|col| {
                let rows =
                    &self.row_idx[self.col_ptr[col] as usize..self.col_ptr[col + 1] as usize];
                rows.iter()
                    .map(move |&row| self.position(col, row as usize) as u32)
            })
            .collect()
    }

    /// Position of entry (row, col) in the value array, if it is in the pattern.
    pub fn find(&self, row: usize, col: usize) -> Option<usize> {
        let start = self.col_ptr[col] as usize;
        let rows = &self.row_idx[start..self.col_ptr[col + 1] as usize];
        rows.binary_search(&(row as u32)).ok().map(|k| start + k)
    }

    /// Position of entry (row, col) in the value array; the entry must be in the pattern.
    pub fn position(&self, row: usize, col: usize) -> usize {
        let start = self.col_ptr[col] as usize;
        let end = self.col_ptr[col + 1] as usize;
        let rows = &self.row_idx[start..end];
        start
            + rows
                .binary_search(&(row as u32))
                .expect("entry outside the sparsity pattern")
    }
}
