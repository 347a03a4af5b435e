// Fixed symmetric element matrices as an operator: y = Σₑ Kₑ vₑ, the Galerkin coarse levels of
// multigrid (src/solve/galerkin.rs) under CG. Twin of `upper_product` in
// src/fem/element_matrix.rs, in the same order of sums. One thread per element, one
// colour at a time (no two elements of a colour share a node), so the nodal sums need no
// atomics and are taken in the CPU backend's order.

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
    // Row r's entries right of the diagonal act twice, as K_rc v_c on y_r and as K_cr v_r on
    // y_c: the triangle is read once, in storage order.
    var ye: array<f64, 24>;
    var at = PACKED * e;
    for (var r = 0u; r < 24u; r++) {
        let vr = ve[r];
        var sum = matrices[at] * vr;
        at++;
        for (var c = r + 1u; c < 24u; c++) {
            let krc = matrices[at];
            at++;
            sum += krc * ve[c];
            ye[c] += krc * vr;
        }
        ye[r] += sum;
    }
    for (var a = 0u; a < 8u; a++) {
        let n = 3u * elements[8u * e + a];
        for (var i = 0u; i < 3u; i++) {
            out[n + i] += ye[3u * a + i];
        }
    }
}
