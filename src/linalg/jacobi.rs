//! (Block) Jacobi: the inverse of an operator's diagonal, or of its nodal 3 × 3 blocks over
//! each node's free components, as a preconditioner over host vectors of free dofs. The nodal
//! block inverse has a WGSL twin of the same name (`shaders/nodal_inverse.wgsl`).

use super::operator::Preconditioner;
use super::space::HostSpace;
use crate::fem::dofs::{DIM, DofMap};
use glam::DMat3;

/// (Block) Jacobi.
pub enum Inverse {
    Diagonal(Vec<f64>),
    /// Per free dof: its node's block row restricted to the free dofs, as (free index, value).
    Blocks(Vec<Vec<(usize, f64)>>),
}

impl Inverse {
    /// Nodal block Jacobi of K + diag shift from K's nodal blocks (`Backend::block_diagonal`).
    pub fn blocks(dofs: &DofMap, blocks: &[f64], shift: Option<&[f64]>) -> Self {
        let inverse = nodal_inverse_blocks(dofs, blocks, shift, true);
        let rows = dofs
            .dof_of_free()
            .iter()
            .map(|&dof| {
                let (node, i) = (dof as usize / DIM, dof as usize % DIM);
                (0..DIM)
                    .filter_map(|j| {
                        let f = dofs.free(DIM * node + j)?;
                        Some((f, inverse[9 * node + 3 * j + i]))
                    })
                    .collect()
            })
            .collect();
        Inverse::Blocks(rows)
    }

    pub fn apply(&self, r: &[f64], z: &mut [f64]) {
        match self {
            Inverse::Diagonal(d) => {
                for ((zi, ri), di) in z.iter_mut().zip(r).zip(d) {
                    *zi = ri * di;
                }
            }
            Inverse::Blocks(rows) => {
                for (zi, row) in z.iter_mut().zip(rows) {
                    *zi = row.iter().map(|&(j, b)| b * r[j]).sum();
                }
            }
        }
    }
}

impl Preconditioner<HostSpace> for &Inverse {
    type Error = std::convert::Infallible;
    fn apply(
        &mut self,
        _: &mut HostSpace,
        r: &Vec<f64>,
        z: &mut Vec<f64>,
    ) -> Result<(), Self::Error> {
        Inverse::apply(self, r, z);
        Ok(())
    }
}

/// The inverse of each node's 3 × 3 block of K + diag shift (column-major, 9 per node) over its
/// free components, with the rows and columns of prescribed dofs zero; only its diagonal where
/// `block` is false (Jacobi). `blocks` are the nodal blocks over all dofs, `shift` over the free
/// ones.
pub fn nodal_inverse_blocks(
    dofs: &DofMap,
    blocks: &[f64],
    shift: Option<&[f64]>,
    block: bool,
) -> Vec<f64> {
    let n_nodes = dofs.n_dofs() / DIM;
    let mut out = vec![0.0; 9 * n_nodes];
    for node in 0..n_nodes {
        let free: [Option<usize>; DIM] = std::array::from_fn(|c| dofs.free(DIM * node + c));
        let moves = free.map(|f| f.is_some());
        let shift = free.map(|f| f.zip(shift).map_or(0.0, |(f, s)| s[f]));
        out[9 * node..9 * node + 9].copy_from_slice(&nodal_block_inverse(
            &blocks[9 * node..9 * node + 9],
            moves,
            shift,
            block,
        ));
    }
    out
}

/// One node's block of the (block) Jacobi inverse: (M + diag shift)⁻¹ over the components that
/// `moves`, M its 3 × 3 block of K (column-major), with the rows and columns of the others zero;
/// only its diagonal where `block` is false. The WGSL twin of the same name
/// (`shaders/nodal_inverse.wgsl`) forms the GPU backend's preconditioner.
pub fn nodal_block_inverse(
    block_of_k: &[f64],
    moves: [bool; DIM],
    shift: [f64; DIM],
    block: bool,
) -> [f64; 9] {
    let mut m = DMat3::from_cols_slice(block_of_k);
    for c in 0..DIM {
        if moves[c] {
            m.col_mut(c)[c] += shift[c];
        } else {
            // Identity over the components that stay, so the others' block is inverted alone.
            for k in 0..DIM {
                m.col_mut(c)[k] = if k == c { 1.0 } else { 0.0 };
                m.col_mut(k)[c] = if k == c { 1.0 } else { 0.0 };
            }
        }
    }
    let inv = if block {
        m.inverse()
    } else {
        DMat3::from_diagonal(glam::DVec3::new(
            1.0 / m.x_axis.x,
            1.0 / m.y_axis.y,
            1.0 / m.z_axis.z,
        ))
    };
    std::array::from_fn(|k| {
        let (j, i) = (k / DIM, k % DIM);
        if moves[i] && moves[j] {
            inv.col(j)[i]
        } else {
            0.0
        }
    })
}
