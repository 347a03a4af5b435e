// The Galerkin coarse operator of multigrid's first coarse level on the device; twin of
// `fem::galerkin::coarsen` for the Q1 element (the host forms F-bar's). One thread per coarse
// element E and coarse column c = 3B + j:
//   K_c(E) e_c = Σ_{e ⊂ E} (pₑ ⊗ I₃)ᵀ Kₑ (pₑ ⊗ I₃) e_c,
// where (pₑ ⊗ I₃) e_c is the fine element displacement pₑ[a][B] eⱼ at corner a, pₑ[a][B] = N_B(ξₐ)
// with ξₐ corner a's place in the parent, and Kₑ is applied by `q1_tangent_product`, as in
// `element_tangent_product`. Rows and columns at prescribed fine dofs are left out (`free_dofs`), as on the host. Each
// thread writes its column's rows r ≤ c: the upper triangle, row by row, 300 values per coarse
// element, relative to the first element of the batch (`range`).

// children[E] .. children[E + 1]: where coarse element E's fine elements are listed, in this
// same array (the offsets come first, then the lists).
@group(2) @binding(0) var<storage, read> children: array<u32>;
// ξₐ of each fine element's corners, 24 per element.
@group(2) @binding(1) var<storage, read> corners_in_parent: array<f64>;
// 1 at a free fine dof, 0 at a prescribed one (full length).
@group(2) @binding(2) var<storage, read> free_dofs: array<f64>;
@group(2) @binding(3) var<storage, read_write> coarse: array<f64>;

// Where row r of a packed upper triangle starts: Σ_{s<r} (24 − s).
fn upper_row_start(r: u32) -> u32 {
    return r * (49u - r) / 2u;
}

fn corner_in_parent(e: u32, a: u32) -> Vec3 {
    let k = 24u * e + 3u * a;
    return Vec3(corners_in_parent[k], corners_in_parent[k + 1u], corners_in_parent[k + 2u]);
}

fn free_at(node: u32) -> Vec3 {
    let i = 3u * node;
    return Vec3(free_dofs[i], free_dofs[i + 1u], free_dofs[i + 2u]);
}

@compute @workgroup_size(64)
fn galerkin_columns(@builtin(global_invocation_id) gid: vec3<u32>,
                    @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = thread_index(gid, nwg);
    if t >= 24u * range.count {
        return;
    }
    let local = t / 24u;
    let parent = range.start + local;
    let c = t % 24u;
    let corner = c / 3u;
    let j = c % 3u;
    var column: array<Vec3, 8>;
    for (var k = children[parent]; k < children[parent + 1u]; k++) {
        let e = children[k];
        let x = element_coordinates(e);
        var ue: array<Vec3, 8>;
        var ve: array<Vec3, 8>;
        for (var a = 0u; a < 8u; a++) {
            let node = elements[8u * e + a];
            let i = 3u * node;
            ue[a] = Vec3(u[i], u[i + 1u], u[i + 2u]);
            ve[a][j] = shape_value(corner_in_parent(e, a), corner) * free_dofs[i + j];
        }
        let product = q1_tangent_product(e, x, ue, ve);
        if product.inverted {
            flag_inverted(e);
            return;
        }
        for (var a = 0u; a < 8u; a++) {
            let xi = corner_in_parent(e, a);
            let ya = product.y[a] * free_at(elements[8u * e + a]);
            for (var b = 0u; b < 8u; b++) {
                column[b] += shape_value(xi, b) * ya;
            }
        }
    }
    let base = 300u * local;
    for (var r = 0u; r <= c; r++) {
        coarse[base + upper_row_start(r) + c - r] = column[r / 3u][r % 3u];
    }
}
