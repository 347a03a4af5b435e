// Fixed symmetric element matrices as an operator: y = Σₑ Kₑ vₑ, the Galerkin coarse levels of
// multigrid (src/solve/galerkin.rs) under CG. Twin of `full_product` in
// src/backend/cpu/element_matrix.rs: each row's sum over the element's 24 dofs in the same four
// partial sums, so a symmetric Kₑ gives the CPU's bits. One thread per element, one colour at a
// time (no two elements of a colour share a node), so the nodal sums need no atomics and are
// taken in the CPU backend's order.

@group(0) @binding(0) var<storage, read> elements: array<u32>;
// The upper triangle of each 24 × 24 matrix in (3a + i, 3b + j), row by row: 300 per element,
// about half the storage and traffic of the full matrix.
@group(0) @binding(1) var<storage, read> matrices: array<f64>;
// Full-length direction (zero at prescribed dofs).
@group(0) @binding(2) var<storage, read> v: array<f64>;
@group(0) @binding(3) var<storage, read_write> out: array<f64>;
@group(0) @binding(4) var<storage, read> colour_elements: array<u32>;

struct Range {
    start: u32,
    count: u32,
}
@group(1) @binding(0) var<uniform> range: Range;

const WORKGROUP: u32 = 64u;
const PACKED: u32 = 300u;

// Where row r of the upper triangle starts: Σ_{s<r} (24 − s).
fn row_start(r: u32) -> u32 {
    return r * (49u - r) / 2u;
}

// Kₑ[r][c] = Kₑ[c][r], read from the upper triangle.
fn entry(k: u32, r: u32, c: u32) -> f64 {
    let lo = min(r, c);
    return matrices[k + row_start(lo) + max(r, c) - lo];
}

@compute @workgroup_size(64)
fn frozen_product(@builtin(global_invocation_id) gid: vec3<u32>,
                  @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = gid.x + gid.y * nwg.x * WORKGROUP;
    if t >= range.count {
        return;
    }
    let e = colour_elements[range.start + t];
    var ve: array<f64, 24>;
    for (var a = 0u; a < 8u; a++) {
        let n = 3u * elements[8u * e + a];
        for (var i = 0u; i < 3u; i++) {
            ve[3u * a + i] = v[n + i];
        }
    }
    let k = PACKED * e;
    for (var a = 0u; a < 8u; a++) {
        let n = 3u * elements[8u * e + a];
        for (var i = 0u; i < 3u; i++) {
            let row = 3u * a + i;
            var lanes = array<f64, 4>(0.0lf, 0.0lf, 0.0lf, 0.0lf);
            for (var j = 0u; j < 24u; j++) {
                lanes[j % 4u] += entry(k, row, j) * ve[j];
            }
            out[n + i] += (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]);
        }
    }
}
