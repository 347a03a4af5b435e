//! Galerkin coarse operators, element by element: K_c = Pᵀ K P.
//!
//! P interpolates within each coarse element from its own corners only (`mesh::hierarchy`:
//! trilinear in the coarse element's grid coordinates, and a fine node on a face between two
//! coarse elements takes weights from that face's corners alone). So P restricted to a fine
//! element e inside coarse element E is one 8 × 8 nodal matrix pₑ (fine corner a, coarse
//! corner B), and
//!   K_c = Σ_E Σ_{e ⊂ E} (pₑ ⊗ I₃)ᵀ Kₑ (pₑ ⊗ I₃)
//! is the Galerkin product assembled from coarse element matrices, on the coarse mesh's own
//! sparsity. The fine element matrices are masked to the fine free dofs first, so K_c is
//! P_freeᵀ K_free P_free over the coarse free dofs.
//!
//! Unlike a re-discretised coarse tangent, Pᵀ K P is positive definite wherever K is: after a
//! fold snaps through, a re-discretised coarse level turns indefinite before the fine one, and
//! the V-cycle with it (ellipsoid-radial-07: 6.5× fewer Krylov iterations with Galerkin levels,
//! BENCHMARKS.md). On a smooth growth step the two give the same iteration counts.

use crate::fem::dofs::{DIM, DofMap};
use crate::fem::element_matrix::ELEMENT_MATRIX;
use crate::fem::hex::{self, NODES};
use crate::mesh::Mesh;
use crate::mesh::hierarchy::Transfer;
use glam::DVec3;
use rayon::prelude::*;

/// The coarse element matrices of Pᵀ K P (ELEMENT_MATRIX values per coarse element, row-major
/// in (3a + i, 3b + j)) from `tangent`, fine element e's 24 × 24 matrix. Each fine element is
/// formed once, while its parent is summed, so the fine matrices are never all held at once.
pub fn coarsen<E: Send>(
    tangent: impl Fn(usize) -> Result<Box<[[f64; 24]; 24]>, E> + Sync,
    fine_mesh: &Mesh,
    fine_dofs: &DofMap,
    coarse_mesh: &Mesh,
    transfer: &Transfer,
) -> Result<Vec<f64>, E> {
    let children = children(transfer, coarse_mesh.n_elements());
    let mut out = vec![0.0; ELEMENT_MATRIX * coarse_mesh.n_elements()];
    out.par_chunks_mut(ELEMENT_MATRIX)
        .zip(&children)
        .try_for_each(|(a_c, children)| {
            for &e in children {
                add_restricted(
                    &*tangent(e)?,
                    e,
                    fine_mesh,
                    fine_dofs,
                    coarse_mesh,
                    transfer,
                    a_c,
                );
            }
            Ok::<(), E>(())
        })?;
    Ok(out)
}

/// a_c += (pₑ ⊗ I₃)ᵀ k (pₑ ⊗ I₃): a 24 × 24 matrix `k` on fine element e's corners, masked to
/// the fine free dofs, restricted into its parent's coarse element matrix a_c.
pub fn add_restricted(
    k: &[[f64; 24]; 24],
    e: usize,
    fine_mesh: &Mesh,
    fine_dofs: &DofMap,
    coarse_mesh: &Mesh,
    transfer: &Transfer,
    a_c: &mut [f64],
) {
    let fine = &fine_mesh.elements[e];
    let corners = &coarse_mesh.elements[transfer.parent[e] as usize];
    let p = local_interpolation(transfer, fine, corners);
    let free: [bool; 24] = std::array::from_fn(|l| {
        let node = fine[l / DIM] as usize;
        fine_dofs.free(DIM * node + l % DIM).is_some()
    });
    add_triple_product(k, &free, &p, a_c);
}

/// The fine elements inside each of the `n_coarse` coarse elements, in increasing order.
pub fn children(transfer: &Transfer, n_coarse: usize) -> Vec<Vec<usize>> {
    let mut children = vec![Vec::new(); n_coarse];
    for (e, &parent) in transfer.parent.iter().enumerate() {
        children[parent as usize].push(e);
    }
    children
}

/// ξₐ, fine corner a of each fine element in its parent's reference cube (8 per element), where
/// every pₑ is trilinear in them: pₑ[a][B] = N_B(ξₐ) to 1e-12. Trilinear interpolation
/// reproduces the linear functions ξ, so ξₐ = Σ_B pₑ[a][B] ξ_B. None where some pₑ is not of
/// that form: the device's Galerkin pass (`shaders/galerkin.wgsl`), which evaluates pₑ from
/// ξₐ, then leaves the product to the host.
pub fn corners_in_parents(
    fine_mesh: &Mesh,
    coarse_mesh: &Mesh,
    transfer: &Transfer,
) -> Option<Vec<[f64; 3]>> {
    let mut out = Vec::with_capacity(NODES * fine_mesh.n_elements());
    for (e, fine) in fine_mesh.elements.iter().enumerate() {
        let corners = &coarse_mesh.elements[transfer.parent[e] as usize];
        let p = local_interpolation(transfer, fine, corners);
        for p_a in &p {
            let xi = (0..NODES).fold(DVec3::ZERO, |xi, b| {
                xi + p_a[b] * DVec3::from_array(hex::NODE_XI[b])
            });
            let trilinear = hex::shape_values(xi);
            if (0..NODES).any(|b| (trilinear[b] - p_a[b]).abs() > 1e-12) {
                return None;
            }
            out.push(xi.to_array());
        }
    }
    Some(out)
}

/// pₑ[a][B]: the weight of coarse corner B at fine corner a.
fn local_interpolation(
    transfer: &Transfer,
    fine: &[u32; NODES],
    corners: &[u32; NODES],
) -> [[f64; NODES]; NODES] {
    let mut p = [[0.0; NODES]; NODES];
    for (a, &node) in fine.iter().enumerate() {
        for (j, w) in transfer.row(node as usize) {
            let b = corners
                .iter()
                .position(|&c| c as usize == j)
                .expect("P interpolates from the parent element's corners");
            p[a][b] = w;
        }
    }
    p
}

/// a_c += (p ⊗ I₃)ᵀ K (p ⊗ I₃), K's rows and columns kept only where `free`.
fn add_triple_product(
    k: &[[f64; 24]; 24],
    free: &[bool; 24],
    p: &[[f64; NODES]; NODES],
    a_c: &mut [f64],
) {
    // t = K (p ⊗ I₃), 24 × 24.
    let mut t = [[0.0; 24]; 24];
    for (r, t_row) in t.iter_mut().enumerate() {
        if !free[r] {
            continue;
        }
        let k_row = &k[r];
        for (b, p_b) in p.iter().enumerate() {
            for j in 0..DIM {
                let col = DIM * b + j;
                if !free[col] || k_row[col] == 0.0 {
                    continue;
                }
                for (cb, &w) in p_b.iter().enumerate() {
                    t_row[DIM * cb + j] += k_row[col] * w;
                }
            }
        }
    }
    // a_c += (p ⊗ I₃)ᵀ t.
    for (a, p_a) in p.iter().enumerate() {
        for i in 0..DIM {
            let t_row = &t[DIM * a + i];
            for (ca, &w) in p_a.iter().enumerate() {
                if w == 0.0 {
                    continue;
                }
                let row = &mut a_c[24 * (DIM * ca + i)..24 * (DIM * ca + i + 1)];
                for (x, &y) in row.iter_mut().zip(t_row) {
                    *x += w * y;
                }
            }
        }
    }
}
