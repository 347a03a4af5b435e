// Vector kernels of the device vector space (src/backend/gpu/space.rs), over full-length nodal vectors (prescribed
// entries held at zero by the mask). Every sum is a fixed tree: the same input gives the same
// bits on every run, whatever the scheduling.

@group(0) @binding(0) var<storage, read> a: array<f64>;
@group(0) @binding(1) var<storage, read_write> b: array<f64>;
// Scalars the host computed for this iteration (α, −α, β, …).
@group(0) @binding(2) var<storage, read> coefficient: array<f64>;
@group(0) @binding(3) var<storage, read_write> partial: array<f64>;
// Reduction results the host reads back.
@group(0) @binding(4) var<storage, read_write> result: array<f64>;
struct VectorParams {
    n: u32,
    coefficient_index: u32,
    result_index: u32,
    // Workgroups of the partial-sum pass.
    groups: u32,
}
@group(0) @binding(5) var<uniform> params: VectorParams;
// 1 at free dofs, 0 at prescribed ones.
@group(0) @binding(6) var<storage, read> mask: array<f64>;
// A diagonal added to the operator (the drag's ξV/Δt), zero where there is none.
@group(0) @binding(7) var<storage, read> shift: array<f64>;
// The preconditioner: per node the inverse of its 3 × 3 block (column-major), prescribed rows
// and columns zero.
@group(0) @binding(8) var<storage, read> inverse_blocks: array<f64>;
// The second factor of a dot product (read-only, so that a · a binds one buffer twice).
@group(0) @binding(9) var<storage, read> c: array<f64>;

const REDUCTION: u32 = 256u;
var<workgroup> scratch: array<f64, 256>;

// b ← b + c a.
@compute @workgroup_size(256)
fn axpy(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x < params.n {
        b[id.x] += coefficient[params.coefficient_index] * a[id.x];
    }
}

// b ← a + c b.
@compute @workgroup_size(256)
fn xpay(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x < params.n {
        b[id.x] = a[id.x] + coefficient[params.coefficient_index] * b[id.x];
    }
}

// b ← c a + c' b, with c' the coefficient after c.
@compute @workgroup_size(256)
fn axpby(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x < params.n {
        let k = params.coefficient_index;
        b[id.x] = coefficient[k] * a[id.x] + coefficient[k + 1u] * b[id.x];
    }
}

// b ← c b.
@compute @workgroup_size(256)
fn scale_in_place(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x < params.n {
        b[id.x] = coefficient[params.coefficient_index] * b[id.x];
    }
}

// b ← b where a ≠ 0, 0 where a = 0 (a a mask of zeros and ones; whatever b holds outside it,
// NaN included, does not survive).
@compute @workgroup_size(256)
fn keep_masked(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x < params.n {
        b[id.x] = select(0.0lf, b[id.x], a[id.x] != 0.0lf);
    }
}

// b ← inverse ∘ a: Jacobi for one dof per node.
@compute @workgroup_size(256)
fn diagonal_precondition(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x < params.n {
        b[id.x] = inverse_blocks[id.x] * a[id.x];
    }
}

// b ← mask ∘ (b + shift ∘ a): completes y = (K + diag shift) a from the element kernels' K a.
@compute @workgroup_size(256)
fn finish_product(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x < params.n {
        b[id.x] = mask[id.x] * (b[id.x] + shift[id.x] * a[id.x]);
    }
}

// b ← M⁻¹ a, node by node.
@compute @workgroup_size(256)
fn block_precondition(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x < params.n {
        let node = id.x / 3u;
        let i = id.x % 3u;
        var z = 0.0lf;
        for (var j = 0u; j < 3u; j++) {
            z += inverse_blocks[9u * node + 3u * j + i] * a[3u * node + j];
        }
        b[id.x] = z;
    }
}

// Sums scratch[0..256) into scratch[0] by halving, in a fixed order.
fn tree_sum(t: u32) {
    for (var s = REDUCTION / 2u; s > 0u; s /= 2u) {
        workgroupBarrier();
        if t < s {
            scratch[t] += scratch[t + s];
        }
    }
    workgroupBarrier();
}

// partial[g] = Σ a·c over the entries g + k·groups·256 + t, one workgroup g per partial.
@compute @workgroup_size(256)
fn dot_partial(@builtin(local_invocation_id) lid: vec3<u32>,
               @builtin(workgroup_id) wid: vec3<u32>) {
    let t = lid.x;
    var sum = 0.0lf;
    for (var i = wid.x * REDUCTION + t; i < params.n; i += params.groups * REDUCTION) {
        sum += a[i] * c[i];
    }
    scratch[t] = sum;
    tree_sum(t);
    if t == 0u {
        partial[wid.x] = scratch[0];
    }
}

// result[k] = Σ partial, by one workgroup.
@compute @workgroup_size(256)
fn dot_final(@builtin(local_invocation_id) lid: vec3<u32>) {
    let t = lid.x;
    var sum = 0.0lf;
    for (var i = t; i < params.groups; i += REDUCTION) {
        sum += partial[i];
    }
    scratch[t] = sum;
    tree_sum(t);
    if t == 0u {
        result[params.result_index] = scratch[0];
    }
}
