// The grid transfers of geometric multigrid (src/mesh/hierarchy.rs, `Transfer::prolong` and
// `Transfer::restrict`) between two levels' full-length nodal vectors. P is stored by fine rows
// and Pᵀ by coarse rows (CSR over nodes, the same weights for every component), so that each
// thread gathers its own sum in a fixed order: no atomics, the same bits on every run.

// Row r's entries are offsets[r] .. offsets[r + 1] of `columns` and `weights`.
@group(0) @binding(0) var<storage, read> offsets: array<u32>;
@group(0) @binding(1) var<storage, read> columns: array<u32>;
@group(0) @binding(2) var<storage, read> weights: array<f64>;
// y is written from x, one of them on each level.
@group(0) @binding(3) var<storage, read> x: array<f64>;
@group(0) @binding(4) var<storage, read_write> y: array<f64>;
// 1 at the target level's free dofs, 0 at its prescribed ones.
@group(0) @binding(5) var<storage, read> mask: array<f64>;
struct TransferParams {
    // Nodes of the target level (rows of the stored matrix).
    rows: u32,
    // Values per node: 3 for displacements, 1 for the cell density.
    components: u32,
}
@group(0) @binding(6) var<uniform> params: TransferParams;

// Σ_k w_k x[components · column_k + c] over row `row` of the stored matrix, in stored order (y = P x or Pᵀ x).
fn gathered(row: u32, c: u32) -> f64 {
    var sum = 0.0lf;
    for (var k = offsets[row]; k < offsets[row + 1u]; k++) {
        sum += weights[k] * x[params.components * columns[k] + c];
    }
    return sum;
}

// fine ← fine + mask ∘ (P coarse): the coarse-grid correction, with P by fine rows.
@compute @workgroup_size(256)
fn prolong_add(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x < params.rows * params.components {
        let row = id.x / params.components;
        y[id.x] += mask[id.x] * gathered(row, id.x % params.components);
    }
}

// coarse ← mask ∘ (Pᵀ fine): the restricted residual, with Pᵀ by coarse rows.
@compute @workgroup_size(256)
fn restrict_residual(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x < params.rows * params.components {
        let row = id.x / params.components;
        y[id.x] = mask[id.x] * gathered(row, id.x % params.components);
    }
}
