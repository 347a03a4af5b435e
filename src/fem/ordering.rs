//! A fill-reducing ordering of the free dofs by geometric nested dissection (George 1973): split
//! the nodes at the median of their widest coordinate, take the nodes of one half that touch the
//! other as the separator, order both halves recursively and the separator last. On the shells
//! it fills about as much as minimum degree at 100k dofs and factors 1.6× faster at 230k
//! (BENCHMARKS.md), the gap growing with the mesh as nested dissection's better asymptotics
//! take over.

use super::dofs::{DIM, DofMap};
use crate::mesh::Mesh;
use glam::DVec3;

/// Sets at or below this size are ordered as they come.
const LEAF: usize = 48;

/// The node adjacency (nodes sharing an element) in compressed rows.
fn node_graph(mesh: &Mesh) -> (Vec<usize>, Vec<u32>) {
    let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); mesh.n_nodes()];
    for nodes in &mesh.elements {
        for &a in nodes {
            neighbours[a as usize].extend(nodes.iter().filter(|&&b| b != a));
        }
    }
    let mut ptr = vec![0];
    let mut idx = Vec::new();
    for mut list in neighbours {
        list.sort_unstable();
        list.dedup();
        idx.extend(list);
        ptr.push(idx.len());
    }
    (ptr, idx)
}

/// The nodes in nested-dissection order.
pub fn nested_dissection_nodes(mesh: &Mesh) -> Vec<u32> {
    let (ptr, idx) = node_graph(mesh);
    // side[n]: 0 outside the current set, 1 left half, 2 right half.
    let mut side = vec![0u8; mesh.n_nodes()];
    let mut order = Vec::with_capacity(mesh.n_nodes());
    let mut stack: Vec<(Vec<u32>, bool)> = vec![((0..mesh.n_nodes() as u32).collect(), false)];
    // Iterative post-order: a set is pushed back as "done" (its separator) after its halves.
    while let Some((mut set, emit)) = stack.pop() {
        if emit || set.len() <= LEAF {
            order.extend_from_slice(&set);
            continue;
        }
        let (lo, hi) = set
            .iter()
            .fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(lo, hi), &n| {
                let x = mesh.nodes[n as usize];
                (lo.min(x), hi.max(x))
            });
        let extent = hi - lo;
        let axis = if extent.x >= extent.y && extent.x >= extent.z {
            0
        } else if extent.y >= extent.z {
            1
        } else {
            2
        };
        let mid = set.len() / 2;
        set.select_nth_unstable_by(mid, |&a, &b| {
            mesh.nodes[a as usize][axis]
                .total_cmp(&mesh.nodes[b as usize][axis])
                .then(a.cmp(&b))
        });
        let (left, right) = set.split_at(mid);
        for &n in left {
            side[n as usize] = 1;
        }
        for &n in right {
            side[n as usize] = 2;
        }
        let (mut sep, mut left_rest) = (Vec::new(), Vec::new());
        for &n in left {
            let touches = idx[ptr[n as usize]..ptr[n as usize + 1]]
                .iter()
                .any(|&m| side[m as usize] == 2);
            if touches {
                sep.push(n)
            } else {
                left_rest.push(n)
            }
        }
        for &n in &set {
            side[n as usize] = 0;
        }
        sep.sort_unstable();
        let mut right = right.to_vec();
        right.sort_unstable();
        left_rest.sort_unstable();
        stack.push((sep, true));
        stack.push((right, false));
        stack.push((left_rest, false));
    }
    order
}

/// The free dofs in nested-dissection order of their nodes: entry k is the free index of the
/// k-th pivot.
pub fn nested_dissection(mesh: &Mesh, dofs: &DofMap) -> Vec<u32> {
    nested_dissection_nodes(mesh)
        .iter()
        .flat_map(|&n| (0..DIM).filter_map(move |c| dofs.free(DIM * n as usize + c)))
        .map(|f| f as u32)
        .collect()
}
