//! Assembled sparse matrices.

use crate::fem::sparsity::Pattern;
use std::sync::Arc;

/// An assembled sparse matrix over free dofs (compressed sparse columns, full pattern).
#[derive(Clone, Debug)]
pub struct SparseMatrix {
    pub pattern: Arc<Pattern>,
    pub values: Vec<f64>,
}

impl SparseMatrix {
    pub fn zeros(pattern: Arc<Pattern>) -> Self {
        let values = vec![0.0; pattern.nnz()];
        SparseMatrix { pattern, values }
    }

    /// y = A x.
    pub fn mul_vec(&self, x: &[f64], y: &mut [f64]) {
        y.fill(0.0);
        let p = &self.pattern;
        for (col, &xc) in x.iter().enumerate() {
            let range = p.col_ptr[col] as usize..p.col_ptr[col + 1] as usize;
            for (&row, &v) in p.row_idx[range.clone()].iter().zip(&self.values[range]) {
                y[row as usize] += v * xc;
            }
        }
    }
}
