// Small 3×3 tensor helpers; twins of `physics::tensor` and of the glam operations the Rust
// reference uses (cross, determinant, inverse), written out so that no extended instruction
// (32-bit only on lavapipe) is called on f64.

alias Vec3 = vec3<f64>;
alias Mat3 = mat3x3<f64>;

const IDENTITY: Mat3 = Mat3(1.0lf, 0.0lf, 0.0lf, 0.0lf, 1.0lf, 0.0lf, 0.0lf, 0.0lf, 1.0lf);
const ZERO3: Mat3 = Mat3(0.0lf, 0.0lf, 0.0lf, 0.0lf, 0.0lf, 0.0lf, 0.0lf, 0.0lf, 0.0lf);

// a ⊗ b.
fn outer(a: Vec3, b: Vec3) -> Mat3 {
    return Mat3(a * b.x, a * b.y, a * b.z);
}

fn dot3(a: Vec3, b: Vec3) -> f64 {
    return a.x * b.x + a.y * b.y + a.z * b.z;
}

fn cross3(a: Vec3, b: Vec3) -> Vec3 {
    return Vec3(a.y * b.z - b.y * a.z, a.z * b.x - b.z * a.x, a.x * b.y - b.x * a.y);
}

// A : B.
fn ddot(a: Mat3, b: Mat3) -> f64 {
    return dot3(a[0], b[0]) + dot3(a[1], b[1]) + dot3(a[2], b[2]);
}

fn trace(a: Mat3) -> f64 {
    return a[0].x + a[1].y + a[2].z;
}

fn determinant3(a: Mat3) -> f64 {
    return dot3(a[2], cross3(a[0], a[1]));
}

// A⁻ᵀ by cofactors: the columns of A⁻ᵀ are the cross products of A's columns over det A.
fn inverse_transpose(a: Mat3) -> Mat3 {
    let t0 = cross3(a[1], a[2]);
    let t1 = cross3(a[2], a[0]);
    let t2 = cross3(a[0], a[1]);
    let inv_det = 1.0lf / dot3(a[2], t2);
    return Mat3(t0 * inv_det, t1 * inv_det, t2 * inv_det);
}

// det(I + H) − 1 without cancellation: tr H + ½((tr H)² − tr H²) + det H.
fn det_one_plus_minus_one(h: Mat3) -> f64 {
    let tr = trace(h);
    let tr_h2 = ddot(h, transpose(h));
    return tr + 0.5lf * (tr * tr - tr_h2) + determinant3(h);
}
