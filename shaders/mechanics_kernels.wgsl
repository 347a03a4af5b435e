// Element kernels of the growth mechanics; twins of `backend::cpu::kernels` (Q1):
//   residual          rₐ = Σ_q P Grad Nₐ dV
//   tangent product   yₐ = Σ_q dP[Σᵦ vᵦ ⊗ Grad Nᵦ] Grad Nₐ dV
//   block diagonal    Kₐₐ (3 × 3), column j = Σ_q dP[eⱼ ⊗ Grad Nₐ] Grad Nₐ dV
//   energy            Σ_q ψ dV per element
// One thread per element. Scatter kernels run one colour at a time (no two elements of a colour
// share a node), so each nodal sum is taken in colour order with no atomics: the result is the
// same on every run and in the same order as the CPU backend's.

@group(0) @binding(0) var<uniform> material: NeoHookean;
@group(0) @binding(1) var<storage, read> coords: array<f64>;
@group(0) @binding(2) var<storage, read> elements: array<u32>;
// Growth normal N at each quadrature point, element-major.
@group(0) @binding(3) var<storage, read> normals: array<f64>;
// In-plane growth stretch g at each quadrature point.
@group(0) @binding(4) var<storage, read> stretch: array<f64>;
// Full-length displacement (prescribed entries hold their values).
@group(0) @binding(5) var<storage, read> u: array<f64>;
// Full-length direction of the tangent product (zero at prescribed dofs).
@group(0) @binding(6) var<storage, read> v: array<f64>;
@group(0) @binding(7) var<storage, read_write> out: array<f64>;
@group(0) @binding(8) var<storage, read> colour_elements: array<u32>;
// [0]: the lowest element index with det Fe ≤ 0 seen, or 0xffffffff.
@group(0) @binding(9) var<storage, read_write> status: array<atomic<u32>>;
@group(0) @binding(10) var<storage, read> dn_dxi: array<f64>;

struct Range {
    start: u32,
    count: u32,
}
@group(1) @binding(0) var<uniform> range: Range;

const WORKGROUP: u32 = 64u;

// `mechanics.element`: 0 = Q1, 1 = F-bar (`fbar.wgsl`).
override ELEMENT: u32 = 0u;

// The thread's position in the range; dispatches are 2D where one dimension is not enough.
fn thread_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WORKGROUP;
}

fn nodal(buffer_is_u: bool, node: u32) -> Vec3 {
    let i = 3u * node;
    if buffer_is_u {
        return Vec3(u[i], u[i + 1u], u[i + 2u]);
    }
    return Vec3(v[i], v[i + 1u], v[i + 2u]);
}

fn element_coordinates(e: u32) -> array<Vec3, 8> {
    var x: array<Vec3, 8>;
    for (var a = 0u; a < 8u; a++) {
        let i = 3u * elements[8u * e + a];
        x[a] = Vec3(coords[i], coords[i + 1u], coords[i + 2u]);
    }
    return x;
}

fn element_values(e: u32, buffer_is_u: bool) -> array<Vec3, 8> {
    var w: array<Vec3, 8>;
    for (var a = 0u; a < 8u; a++) {
        w[a] = nodal(buffer_is_u, elements[8u * e + a]);
    }
    return w;
}

fn growth_at(e: u32, q: u32) -> TangentialGrowth {
    let k = 8u * e + q;
    return TangentialGrowth(stretch[k], Vec3(normals[3u * k], normals[3u * k + 1u], normals[3u * k + 2u]));
}

fn flag_inverted(e: u32) {
    atomicMin(&status[0], e);
}

fn scatter(e: u32, y: array<Vec3, 8>) {
    for (var a = 0u; a < 8u; a++) {
        let i = 3u * elements[8u * e + a];
        out[i] += y[a].x;
        out[i + 1u] += y[a].y;
        out[i + 2u] += y[a].z;
    }
}

@compute @workgroup_size(64)
fn element_residual(@builtin(global_invocation_id) gid: vec3<u32>,
                    @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = thread_index(gid, nwg);
    if t >= range.count {
        return;
    }
    let e = colour_elements[range.start + t];
    let x = element_coordinates(e);
    let ue = element_values(e, true);
    if ELEMENT == 1u {
        let fr = fbar_residual(e, x, ue);
        if fr.inverted {
            flag_inverted(e);
            return;
        }
        scatter(e, fr.y);
        return;
    }
    var r: array<Vec3, 8>;
    for (var q = 0u; q < 8u; q++) {
        let qp = quadrature_point(x, q);
        let gr = growth_at(e, q);
        let s = elastic_state(displacement_gradient(ue, qp.grad_n), gr);
        if is_inverted(s) {
            flag_inverted(e);
            return;
        }
        let p = first_piola(material, s, gr) * qp.dv;
        for (var a = 0u; a < 8u; a++) {
            r[a] += p * qp.grad_n[a];
        }
    }
    scatter(e, r);
}

@compute @workgroup_size(64)
fn element_tangent_product(@builtin(global_invocation_id) gid: vec3<u32>,
                           @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = thread_index(gid, nwg);
    if t >= range.count {
        return;
    }
    let e = colour_elements[range.start + t];
    let x = element_coordinates(e);
    let ue = element_values(e, true);
    let ve = element_values(e, false);
    if ELEMENT == 1u {
        let d = dilatation(x, ue);
        if d.inverted {
            flag_inverted(e);
            return;
        }
        scatter(e, fbar_tangent_product(e, x, ue, d, ve));
        return;
    }
    let product = q1_tangent_product(e, x, ue, ve);
    if product.inverted {
        flag_inverted(e);
        return;
    }
    scatter(e, product.y);
}

struct ElementProduct {
    y: array<Vec3, 8>,
    inverted: bool,
}

// yₐ = Σ_q dP[Σᵦ vᵦ ⊗ Grad Nᵦ] Grad Nₐ dV over Q1 element e at displacement ue (also the
// Galerkin pass's, `galerkin.wgsl`); inverted where det Fe ≤ 0 at one of its points.
fn q1_tangent_product(e: u32, x: array<Vec3, 8>, ue: array<Vec3, 8>, ve: array<Vec3, 8>) -> ElementProduct {
    var out: ElementProduct;
    for (var q = 0u; q < 8u; q++) {
        let qp = quadrature_point(x, q);
        let gr = growth_at(e, q);
        let s = elastic_state(displacement_gradient(ue, qp.grad_n), gr);
        if is_inverted(s) {
            out.inverted = true;
            return out;
        }
        let df = displacement_gradient(ve, qp.grad_n);
        let dp = first_piola_increment(material, s, gr, df) * qp.dv;
        for (var a = 0u; a < 8u; a++) {
            out.y[a] += dp * qp.grad_n[a];
        }
    }
    return out;
}

// Writes the nodal 3 × 3 blocks, 9 values per node, column-major (out[9 n + 3 j + i] = K(ni, nj)).
@compute @workgroup_size(64)
fn element_block_diagonal(@builtin(global_invocation_id) gid: vec3<u32>,
                          @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = thread_index(gid, nwg);
    if t >= range.count {
        return;
    }
    let e = colour_elements[range.start + t];
    let x = element_coordinates(e);
    let ue = element_values(e, true);
    var blocks: array<Mat3, 8>;
    if ELEMENT == 1u {
        // Column j of node a's block: the product with the unit direction (a, j).
        let d = dilatation(x, ue);
        if d.inverted {
            flag_inverted(e);
            return;
        }
        for (var a = 0u; a < 8u; a++) {
            for (var j = 0u; j < 3u; j++) {
                var unit: array<Vec3, 8>;
                unit[a][j] = 1.0lf;
                blocks[a][j] = fbar_tangent_product(e, x, ue, d, unit)[a];
            }
        }
    }
    for (var q = 0u; q < 8u && ELEMENT == 0u; q++) {
        let qp = quadrature_point(x, q);
        let gr = growth_at(e, q);
        let s = elastic_state(displacement_gradient(ue, qp.grad_n), gr);
        if is_inverted(s) {
            flag_inverted(e);
            return;
        }
        for (var a = 0u; a < 8u; a++) {
            let ga = qp.grad_n[a];
            var cols: Mat3;
            for (var j = 0u; j < 3u; j++) {
                var ej = Vec3(0.0lf, 0.0lf, 0.0lf);
                ej[j] = 1.0lf;
                cols[j] = (first_piola_increment(material, s, gr, outer(ej, ga)) * qp.dv) * ga;
            }
            blocks[a] += cols;
        }
    }
    for (var a = 0u; a < 8u; a++) {
        let i = 9u * elements[8u * e + a];
        for (var j = 0u; j < 3u; j++) {
            out[i + 3u * j] += blocks[a][j].x;
            out[i + 3u * j + 1u] += blocks[a][j].y;
            out[i + 3u * j + 2u] += blocks[a][j].z;
        }
    }
}

// out[e] = Σ_q ψ dV over the elements listed in the range (every element, or a focus's); the
// host sums in element order.
@compute @workgroup_size(64)
fn element_energy(@builtin(global_invocation_id) gid: vec3<u32>,
                  @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = thread_index(gid, nwg);
    if t >= range.count {
        return;
    }
    let e = colour_elements[range.start + t];
    let x = element_coordinates(e);
    let ue = element_values(e, true);
    if ELEMENT == 1u {
        let fe = fbar_energy(e, x, ue);
        if fe.inverted {
            flag_inverted(e);
            out[e] = 0.0lf;
            return;
        }
        out[e] = fe.value;
        return;
    }
    var energy = 0.0lf;
    for (var q = 0u; q < 8u; q++) {
        let qp = quadrature_point(x, q);
        let gr = growth_at(e, q);
        let s = elastic_state(displacement_gradient(ue, qp.grad_n), gr);
        if is_inverted(s) {
            flag_inverted(e);
            out[e] = 0.0lf;
            return;
        }
        energy += energy_density(material, s, gr) * qp.dv;
    }
    out[e] = energy;
}
