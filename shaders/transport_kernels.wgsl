// Element kernels of the cell transport on the deformed mesh; twins of `CpuTransport`'s element
// systems (`backend::cpu::transport`), matrix-free:
//   residual   A x − b  (b from cₙ and R),   product   A x,   diagonal   Aᵢᵢ,
// with ∇x Nₐ = F⁻ᵀ Grad Nₐ, dv = J dV at the configuration of the displacement u (twin of
// `TransportProblem::points`). Or the step's A kept, element by element (with Aᵢᵢ as the
// output), and `kept_product`, A x by those matrices: within a step only x changes, and the
// geometry at every quadrature point would otherwise be formed anew for each of GMRES's
// products. Scattered one colour at a time, as the mechanics kernels are.

@group(0) @binding(0) var<uniform> coefficients: TransportCoefficients;
@group(0) @binding(1) var<storage, read> coords: array<f64>;
@group(0) @binding(2) var<storage, read> elements: array<u32>;
// v at each node (3 per node) and R at each node.
@group(0) @binding(3) var<storage, read> velocity: array<f64>;
@group(0) @binding(4) var<storage, read> reaction: array<f64>;
// The full nodal displacement of the configuration (3 per node).
@group(0) @binding(5) var<storage, read> u: array<f64>;
// The nodal values the operator acts on, and cₙ.
@group(0) @binding(6) var<storage, read> x: array<f64>;
@group(0) @binding(7) var<storage, read> c_old: array<f64>;
@group(0) @binding(8) var<storage, read_write> out: array<f64>;
@group(0) @binding(9) var<storage, read> colour_elements: array<u32>;
// [0]: the lowest element index with det F ≤ 0 seen, or 0xffffffff.
@group(0) @binding(10) var<storage, read_write> status: array<atomic<u32>>;
@group(0) @binding(11) var<storage, read> dn_dxi: array<f64>;
// Nₐ at each Gauss point, 8 per point.
@group(0) @binding(12) var<storage, read> shape_n: array<f64>;
// Each element's A, row by row (64 per element); bound to a stand-in where they are not kept.
@group(0) @binding(13) var<storage, read_write> element_matrices: array<f64>;

struct Range {
    start: u32,
    count: u32,
}
@group(1) @binding(0) var<uniform> range: Range;

const WORKGROUP: u32 = 64u;

// 0: A x − b, 1: A x, 2: diag A, 3: keep A (and diag A).
override OPERATION: u32 = 0u;

fn nodal3(node: u32, which: u32) -> Vec3 {
    let i = 3u * node;
    if which == 0u {
        return Vec3(coords[i], coords[i + 1u], coords[i + 2u]);
    }
    if which == 1u {
        return Vec3(u[i], u[i + 1u], u[i + 2u]);
    }
    return Vec3(velocity[i], velocity[i + 1u], velocity[i + 2u]);
}

@compute @workgroup_size(64)
fn transport_element(@builtin(global_invocation_id) gid: vec3<u32>,
                     @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = gid.x + gid.y * nwg.x * WORKGROUP;
    if t >= range.count {
        return;
    }
    let e = colour_elements[range.start + t];
    var xe: array<Vec3, 8>;
    var ue: array<Vec3, 8>;
    var ve: array<Vec3, 8>;
    var values: array<f64, 8>;
    var old: array<f64, 8>;
    var r_e: array<f64, 8>;
    for (var a = 0u; a < 8u; a++) {
        let node = elements[8u * e + a];
        xe[a] = nodal3(node, 0u);
        ue[a] = nodal3(node, 1u);
        if ADVECTION {
            ve[a] = nodal3(node, 2u);
        }
        values[a] = x[node];
        old[a] = c_old[node];
        if REACTION {
            r_e[a] = reaction[node];
        }
    }
    var y: array<f64, 8>;
    var load: array<f64, 8>;
    var a_e: array<f64, 64>;
    for (var q = 0u; q < 8u; q++) {
        let reference = quadrature_point(xe, q);
        let f = IDENTITY + displacement_gradient(ue, reference.grad_n);
        let j = determinant3(f);
        if !(j > 0.0lf) {
            atomicMin(&status[0], e);
            return;
        }
        let f_inv_t = inverse_transpose(f);
        var p: TransportPoint;
        p.dv = j * reference.dv;
        p.v = Vec3(0.0lf, 0.0lf, 0.0lf);
        p.div_v = 0.0lf;
        var c_old_q = 0.0lf;
        var r_q = 0.0lf;
        for (var a = 0u; a < 8u; a++) {
            p.n[a] = shape_n[8u * q + a];
            p.grad_n[a] = f_inv_t * reference.grad_n[a];
            c_old_q += old[a] * p.n[a];
            r_q += r_e[a] * p.n[a];
        }
        if ADVECTION {
            for (var a = 0u; a < 8u; a++) {
                p.v += ve[a] * p.n[a];
                p.div_v += dot3(ve[a], p.grad_n[a]);
            }
        }
        if OPERATION == 3u {
            transport_matrix(coefficients, p, &a_e);
        } else if OPERATION == 2u {
            transport_diagonal(coefficients, p, &y);
        } else {
            transport_action(coefficients, p, values, &y);
            if OPERATION == 0u {
                transport_load(coefficients, p, c_old_q, r_q, &load);
            }
        }
    }
    if OPERATION == 3u {
        for (var k = 0u; k < 64u; k++) {
            element_matrices[64u * e + k] = a_e[k];
        }
        for (var a = 0u; a < 8u; a++) {
            y[a] = a_e[9u * a];
        }
    }
    for (var a = 0u; a < 8u; a++) {
        out[elements[8u * e + a]] += y[a] - load[a];
    }
}

// A x by the matrices OPERATION 3 kept, one colour at a time.
@compute @workgroup_size(64)
fn kept_product(@builtin(global_invocation_id) gid: vec3<u32>,
                @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = gid.x + gid.y * nwg.x * WORKGROUP;
    if t >= range.count {
        return;
    }
    let e = colour_elements[range.start + t];
    var values: array<f64, 8>;
    for (var a = 0u; a < 8u; a++) {
        values[a] = x[elements[8u * e + a]];
    }
    for (var i = 0u; i < 8u; i++) {
        let row = 64u * e + 8u * i;
        var sum = 0.0lf;
        for (var j = 0u; j < 8u; j++) {
            sum += element_matrices[row + j] * values[j];
        }
        out[elements[8u * e + i]] += sum;
    }
}
