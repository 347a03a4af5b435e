//! Krylov methods on plain vectors: restarted GMRES with right preconditioning (Saad, Iterative
//! Methods for Sparse Linear Systems, alg. 9.5), modified Gram–Schmidt and Givens rotations.

/// How a Krylov solve ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KrylovOutcome {
    pub iterations: usize,
    pub converged: bool,
    /// ‖b − A x‖ / ‖b‖ as the recurrence estimates it.
    pub relative_residual: f64,
    /// CG stopped because rᵀM⁻¹r ≤ 0: the preconditioner is not positive definite here.
    pub preconditioner_indefinite: bool,
    /// CG stopped at a direction p with pᵀKp ≤ 0: K is not positive definite here.
    pub negative_curvature: bool,
}

pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

pub fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// Column k of GMRES's Hessenberg matrix, just filled: applies the earlier Givens rotations to
/// it, makes the rotation that zeroes h[k+1][k], and applies that to the right-hand side g (whose
/// entry k + 1 is then the residual norm estimate).
pub fn givens_step(h: &mut [Vec<f64>], cs: &mut [f64], sn: &mut [f64], g: &mut [f64], k: usize) {
    for i in 0..k {
        let t = cs[i] * h[i][k] + sn[i] * h[i + 1][k];
        h[i + 1][k] = -sn[i] * h[i][k] + cs[i] * h[i + 1][k];
        h[i][k] = t;
    }
    let denom = h[k][k].hypot(h[k + 1][k]);
    (cs[k], sn[k]) = if denom == 0.0 {
        (1.0, 0.0)
    } else {
        (h[k][k] / denom, h[k + 1][k] / denom)
    };
    h[k][k] = denom;
    h[k + 1][k] = 0.0;
    g[k + 1] = -sn[k] * g[k];
    g[k] *= cs[k];
}

/// y with H y = g for the leading k × k upper-triangular block of H.
pub fn back_substitute(h: &[Vec<f64>], g: &[f64], k: usize) -> Vec<f64> {
    let mut y = vec![0.0; k];
    for i in (0..k).rev() {
        let s: f64 = (i + 1..k).map(|j| h[i][j] * y[j]).sum();
        y[i] = (g[i] - s) / h[i][i];
    }
    y
}

/// Solves A x = b from the initial x with GMRES(restart), preconditioner M⁻¹ applied in place,
/// until ‖b − A x‖ ≤ rtol ‖b‖ or `max_iter` iterations.
pub fn gmres(
    mut apply: impl FnMut(&[f64], &mut [f64]),
    mut precondition: impl FnMut(&mut [f64]),
    b: &[f64],
    x: &mut [f64],
    rtol: f64,
    max_iter: usize,
    restart: usize,
) -> KrylovOutcome {
    let n = b.len();
    let b_norm = norm(b);
    if b_norm == 0.0 {
        x.fill(0.0);
        return KrylovOutcome {
            iterations: 0,
            converged: true,
            relative_residual: 0.0,
            preconditioner_indefinite: false,
            negative_curvature: false,
        };
    }
    let mut iterations = 0;
    let mut w = vec![0.0; n];
    let mut z = vec![0.0; n];
    loop {
        // r = b − A x
        apply(x, &mut w);
        let r: Vec<f64> = b.iter().zip(&w).map(|(bi, wi)| bi - wi).collect();
        let beta = norm(&r);
        let mut rel = beta / b_norm;
        if rel <= rtol || iterations >= max_iter {
            return KrylovOutcome {
                iterations,
                converged: rel <= rtol,
                relative_residual: rel,
                preconditioner_indefinite: false,
                negative_curvature: false,
            };
        }
        let m = restart.min(max_iter - iterations);
        let mut v: Vec<Vec<f64>> = vec![r.iter().map(|ri| ri * (1.0 / beta)).collect()];
        let mut zs: Vec<Vec<f64>> = Vec::with_capacity(m);
        let mut h = vec![vec![0.0; m]; m + 1];
        let (mut cs, mut sn) = (vec![0.0; m], vec![0.0; m]);
        let mut g = vec![0.0; m + 1];
        g[0] = beta;
        let mut k = 0;
        while k < m {
            z.copy_from_slice(&v[k]);
            precondition(&mut z);
            apply(&z, &mut w);
            zs.push(z.clone());
            for (i, vi) in v.iter().enumerate() {
                h[i][k] = dot(&w, vi);
                for (wj, vij) in w.iter_mut().zip(vi) {
                    *wj -= h[i][k] * vij;
                }
            }
            let hk1 = norm(&w);
            h[k + 1][k] = hk1;
            givens_step(&mut h, &mut cs, &mut sn, &mut g, k);
            let next = hk1;
            if next > 0.0 {
                v.push(w.iter().map(|wi| wi * (1.0 / next)).collect());
            }
            k += 1;
            iterations += 1;
            rel = g[k].abs() / b_norm;
            if rel <= rtol || next == 0.0 {
                break;
            }
        }
        // x += Z y with H y = g (upper triangular, k × k).
        let y = back_substitute(&h, &g, k);
        for (yi, zi) in y.iter().zip(&zs) {
            for (xj, zij) in x.iter_mut().zip(zi) {
                *xj += yi * zij;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A nonsymmetric tridiagonal system with a known solution, no preconditioner, restarts.
    #[test]
    fn gmres_solves_a_nonsymmetric_system_through_restarts() {
        let n = 200;
        let apply = |x: &[f64], y: &mut [f64]| {
            for i in 0..n {
                y[i] = 4.0 * x[i]
                    - if i > 0 { 1.5 * x[i - 1] } else { 0.0 }
                    - if i + 1 < n { 0.5 * x[i + 1] } else { 0.0 };
            }
        };
        let exact: Vec<f64> = (0..n).map(|i| (i as f64 * 0.1).sin()).collect();
        let mut b = vec![0.0; n];
        apply(&exact, &mut b);
        let mut x = vec![0.0; n];
        let out = gmres(apply, |_| {}, &b, &mut x, 1e-12, 500, 10);
        assert!(out.converged, "{out:?}");
        assert!(out.iterations > 10, "needs restarts: {out:?}");
        let err = x
            .iter()
            .zip(&exact)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-10, "error {err}");
    }

    #[test]
    fn an_exact_preconditioner_converges_in_one_iteration() {
        let d: Vec<f64> = (1..=50).map(|i| i as f64).collect();
        let b: Vec<f64> = (0..50).map(|i| (i as f64).cos()).collect();
        let mut x = vec![0.0; 50];
        let out = gmres(
            |x, y| {
                y.iter_mut()
                    .zip(x)
                    .zip(&d)
                    .for_each(|((yi, xi), di)| *yi = di * xi)
            },
            |z| z.iter_mut().zip(&d).for_each(|(zi, di)| *zi /= di),
            &b,
            &mut x,
            1e-13,
            10,
            10,
        );
        assert_eq!(out.iterations, 1);
        assert!(out.converged);
    }
}
