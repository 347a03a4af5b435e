// The (block) Jacobi preconditioner of the device-side Krylov solvers, formed where the nodal
// blocks are (src/backend/gpu/nodal_inverse.rs): the tangent's terms beyond the elements are
// added into the blocks (`add_to_blocks`), then each node's block is inverted over the dofs
// that move (`invert_blocks`). Follows tensor.wgsl.

// K's nodal 3 × 3 blocks, column-major, 9 per node (the BlockDiagonal kernel's output).
@group(0) @binding(0) var<storage, read_write> blocks: array<f64>;
// 1 at the dofs the solve moves, 0 at prescribed and held ones.
@group(0) @binding(1) var<storage, read> mask: array<f64>;
// The diagonal added to the operator, zero where there is none.
@group(0) @binding(2) var<storage, read> shift: array<f64>;
@group(0) @binding(3) var<storage, read_write> inverse_blocks: array<f64>;
// Entries added into the blocks: slots[k] of `blocks` gains values[k]; the slots are distinct.
@group(0) @binding(4) var<storage, read> slots: array<u32>;
@group(0) @binding(5) var<storage, read> values: array<f64>;
struct NodalInverseParams {
    nodes: u32,
    // 1: the whole block's inverse; 0: its diagonal's (Jacobi).
    block: u32,
    additions: u32,
}
@group(0) @binding(6) var<uniform> params: NodalInverseParams;

@compute @workgroup_size(256)
fn add_to_blocks(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x < params.additions {
        blocks[slots[id.x]] += values[id.x];
    }
}

// Twin of `linalg::jacobi::nodal_block_inverse`: (M + diag shift)⁻¹ over the components
// that move, with the rows and columns of the others zero; its diagonal's inverse alone where
// `block` is false.
fn nodal_block_inverse(block_of_k: Mat3, moves: vec3<bool>, shift: Vec3, block: bool) -> Mat3 {
    var m = block_of_k;
    for (var c = 0u; c < 3u; c++) {
        if moves[c] {
            m[c][c] += shift[c];
        } else {
            // Identity over the components that stay, so the others' block is inverted alone.
            for (var k = 0u; k < 3u; k++) {
                m[c][k] = select(0.0lf, 1.0lf, k == c);
                m[k][c] = select(0.0lf, 1.0lf, k == c);
            }
        }
    }
    var inv = Mat3(1.0lf / m[0][0], 0.0lf, 0.0lf, 0.0lf, 1.0lf / m[1][1], 0.0lf, 0.0lf, 0.0lf,
        1.0lf / m[2][2]);
    if block {
        inv = transpose(inverse_transpose(m));
    }
    for (var j = 0u; j < 3u; j++) {
        for (var i = 0u; i < 3u; i++) {
            if !(moves[i] && moves[j]) {
                inv[j][i] = 0.0lf;
            }
        }
    }
    return inv;
}

@compute @workgroup_size(256)
fn invert_blocks(@builtin(global_invocation_id) id: vec3<u32>) {
    let node = id.x;
    if node >= params.nodes {
        return;
    }
    let b = 9u * node;
    let d = 3u * node;
    let m = Mat3(blocks[b], blocks[b + 1u], blocks[b + 2u], blocks[b + 3u], blocks[b + 4u],
        blocks[b + 5u], blocks[b + 6u], blocks[b + 7u], blocks[b + 8u]);
    let moves = vec3<bool>(mask[d] != 0.0lf, mask[d + 1u] != 0.0lf, mask[d + 2u] != 0.0lf);
    let inv = nodal_block_inverse(m, moves, Vec3(shift[d], shift[d + 1u], shift[d + 2u]),
        params.block != 0u);
    for (var j = 0u; j < 3u; j++) {
        for (var i = 0u; i < 3u; i++) {
            inverse_blocks[b + 3u * j + i] = inv[j][i];
        }
    }
}
