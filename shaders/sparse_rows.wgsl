// y ← y + A x for a sparse A held by rows (src/backend/gpu/sparse_rows.rs): the tangent's terms
// that no element holds (the contact pairs', src/solve/contact.rs), added to an element
// product before its mask. Each thread gathers one stored row in stored order, and the rows
// are distinct entries of y: no atomics, the same bits on every run.

// Stored row k is entry rows[k] of y; its entries are offsets[k] .. offsets[k + 1] of
// `columns` and `values`.
@group(0) @binding(0) var<storage, read> rows: array<u32>;
@group(0) @binding(1) var<storage, read> offsets: array<u32>;
@group(0) @binding(2) var<storage, read> columns: array<u32>;
@group(0) @binding(3) var<storage, read> values: array<f64>;
@group(0) @binding(4) var<storage, read> x: array<f64>;
@group(0) @binding(5) var<storage, read_write> y: array<f64>;
struct SparseRowsParams {
    // Stored rows.
    rows: u32,
}
@group(0) @binding(6) var<uniform> params: SparseRowsParams;

@compute @workgroup_size(256)
fn add_product(@builtin(global_invocation_id) id: vec3<u32>) {
    if id.x < params.rows {
        var sum = 0.0lf;
        for (var k = offsets[id.x]; k < offsets[id.x + 1u]; k++) {
            sum += values[k] * x[columns[k]];
        }
        y[rows[id.x]] += sum;
    }
}
