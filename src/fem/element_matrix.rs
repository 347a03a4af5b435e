//! Element matrices that stand for the tangent, element by element: the full 24 × 24 matrix
//! (row-major in (3a + i, 3b + j)), or for a symmetric tangent its upper triangle, row by row
//! (300 of 576 values: half the memory). The frozen Galerkin levels of multigrid hold full
//! matrices; the fine tangents kept at a Newton iterate hold upper triangles for `consistent`,
//! and beside them the whole symmetric matrices rounded to f32 for the smoothers, which make
//! most of the products (a preconditioner needs no more digits). Those are full rather than
//! triangles because the triangle's rows of 24, 23, …, 1 entries do not vectorise: 24 sums of
//! whole rows take a third to a half of the triangle's time per element, and the smoothers'
//! product two thirds of its time (docs/history.md, twenty-second cut). The device's twin is
//! `shaders/element_matrix.wgsl`.

/// Values of one full element matrix.
pub const ELEMENT_MATRIX: usize = 24 * 24;

/// Values of one upper triangle.
pub const PACKED_ELEMENT_MATRIX: usize = 24 * 25 / 2;

/// The matrices of all elements, in one of the two layouts.
#[derive(Clone, Copy)]
pub enum ElementMatrices<'a> {
    Full(&'a [f64]),
    Upper(&'a [f64]),
    /// Whole symmetric matrices rounded to f32, for preconditioner products only.
    RoundedSymmetric(&'a [f32]),
}

impl ElementMatrices<'_> {
    /// y = Kₑ v, Kₑ the e-th matrix held.
    pub fn product(&self, e: usize, v: &[f64; 24]) -> [f64; 24] {
        match self {
            ElementMatrices::Full(k) => full_product(&k[ELEMENT_MATRIX * e..], v),
            ElementMatrices::Upper(k) => upper_product(&k[PACKED_ELEMENT_MATRIX * e..], v),
            ElementMatrices::RoundedSymmetric(k) => symmetric_product(&k[ELEMENT_MATRIX * e..], v),
        }
    }

    /// The e-th matrix held, in full.
    pub fn matrix(&self, e: usize) -> Box<[[f64; 24]; 24]> {
        let mut m = Box::new([[0.0; 24]; 24]);
        match self {
            ElementMatrices::Full(k) => m
                .as_flattened_mut()
                .copy_from_slice(&k[ELEMENT_MATRIX * e..ELEMENT_MATRIX * (e + 1)]),
            ElementMatrices::Upper(k) => {
                unpack(&k[PACKED_ELEMENT_MATRIX * e..], m.as_flattened_mut(), |v| v)
            }
            ElementMatrices::RoundedSymmetric(k) => {
                let k = &k[ELEMENT_MATRIX * e..ELEMENT_MATRIX * (e + 1)];
                (m.as_flattened_mut().iter_mut().zip(k)).for_each(|(mi, &ki)| *mi = ki.into());
            }
        }
        m
    }
}

/// The whole matrix (row-major, 576 values) of an upper triangle (from the start of `k`), each
/// entry passed through `convert`.
fn unpack<T: Copy, U: Copy>(k: &[T], m: &mut [U], convert: impl Fn(T) -> U) {
    let mut values = k.iter();
    for r in 0..24 {
        for c in r..24 {
            let value = convert(*values.next().expect("a whole upper triangle"));
            m[24 * r + c] = value;
            m[24 * c + r] = value;
        }
    }
}

/// The whole symmetric matrix of an upper triangle, rounded to f32.
pub fn rounded_whole(upper: &[f64], whole: &mut [f32]) {
    unpack(upper, whole, |v| v as f32);
}

/// ½ (K + Kᵀ) on and above the diagonal, row by row, for one row-major 24 × 24 matrix K.
pub fn upper_triangle(k: &[f64]) -> impl Iterator<Item = f64> + '_ {
    (0..24).flat_map(move |r| (r..24).map(move |c| 0.5 * (k[24 * r + c] + k[24 * c + r])))
}

/// y = K v for a full matrix (from the start of `k`). Each row in four partial sums: four
/// independent chains of multiply–adds, which the compiler vectorises (one chain is bound by
/// the latency of its additions).
fn full_product(k: &[f64], v: &[f64; 24]) -> [f64; 24] {
    let mut y = [0.0; 24];
    for (yi, row) in y.iter_mut().zip(k[..ELEMENT_MATRIX].chunks_exact(24)) {
        let mut lanes = [0.0; 4];
        for (kc, vc) in row.chunks_exact(4).zip(v.chunks_exact(4)) {
            for l in 0..4 {
                lanes[l] += kc[l] * vc[l];
            }
        }
        *yi = (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]);
    }
    y
}

/// y = K v for a symmetric K held whole (from the start of `k`), as Σ_r v_r K_r,: rows of
/// fixed length, which the compiler unrolls and vectorises, and no sums across a row. The sums
/// are in f64 whatever the entries' type.
fn symmetric_product<T: Copy + Into<f64>>(k: &[T], v: &[f64; 24]) -> [f64; 24] {
    let mut y = [0.0; 24];
    for (row, &vr) in k[..ELEMENT_MATRIX].chunks_exact(24).zip(v) {
        for (yc, &kc) in y.iter_mut().zip(row) {
            *yc += kc.into() * vr;
        }
    }
    y
}

/// y = K v for a symmetric K from its upper triangle (from the start of `k`): row r's entries
/// right of the diagonal act twice, as K_rc v_c on y_r and as K_cr v_r on y_c.
/// The sums are in f64 whatever the entries' type. The device's `frozen_product`
/// (`shaders/element_matrix.wgsl`) takes them in this order.
fn upper_product<T: Copy + Into<f64>>(k: &[T], v: &[f64; 24]) -> [f64; 24] {
    let mut y = [0.0; 24];
    let mut start = 0;
    for r in 0..24 {
        let row = &k[start..start + 24 - r];
        let (vr, right) = (v[r], &v[r + 1..]);
        let mut sum = row[0].into() * vr;
        for ((&kc, vc), yc) in row[1..].iter().zip(right).zip(&mut y[r + 1..]) {
            let kc: f64 = kc.into();
            sum += kc * vc;
            *yc += kc * vr;
        }
        y[r] += sum;
        start += 24 - r;
    }
    y
}
