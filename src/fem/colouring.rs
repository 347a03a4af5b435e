//! Element colouring: elements of one colour share no node, so their contributions scatter in
//! parallel without atomics, and the sum at every node is taken in a fixed order (colour by
//! colour), which makes every assembly deterministic.

use crate::mesh::Mesh;

/// Greedy colouring in element order: each element takes the smallest colour that none of the
/// elements sharing a node with it holds. A structured hex grid needs 8; the cubed-sphere seams a
/// few more.
pub fn colour_elements(mesh: &Mesh) -> Vec<Vec<u32>> {
    let n_nodes = mesh.n_nodes();
    // Bit set of the colours already used at each node (at most 64 colours).
    let mut used_at_node = vec![0u64; n_nodes];
    let mut colours: Vec<Vec<u32>> = Vec::new();
    for (e, nodes) in mesh.elements.iter().enumerate() {
        let used = nodes
            .iter()
            .fold(0u64, |acc, &n| acc | used_at_node[n as usize]);
        let c = (!used).trailing_zeros() as usize;
        assert!(c < 64, "element colouring needs more than 64 colours");
        if c == colours.len() {
            colours.push(Vec::new());
        }
        colours[c].push(e as u32);
        for &n in nodes {
            used_at_node[n as usize] |= 1 << c;
        }
    }
    colours
}
