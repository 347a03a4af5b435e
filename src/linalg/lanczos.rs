//! λ_max of D⁻¹K by Lanczos on K x = λ D x (in the D inner product D⁻¹K is self-adjoint), each
//! step one product by K and one application of D⁻¹. With q₀ = D⁻¹r₀/β₀, β₀² = r₀ᵀD⁻¹r₀:
//!   αⱼ = qⱼᵀKqⱼ,  rⱼ₊₁ = Kqⱼ − αⱼDqⱼ − βⱼDqⱼ₋₁,  βⱼ₊₁² = rⱼ₊₁ᵀD⁻¹rⱼ₊₁,  qⱼ₊₁ = D⁻¹rⱼ₊₁/βⱼ₊₁
//! (Dqⱼ = rⱼ/βⱼ, so D itself is never applied). The largest eigenvalue of the tridiagonal
//! (αⱼ; βⱼ) approaches λ_max from below, faster than power iteration over as many products, and
//! it is the largest eigenvalue, not the largest in modulus, where K is indefinite.

use super::operator::{LinearOperator, Preconditioner};
use super::space::VectorSpace;

/// The largest Ritz value of `steps` Lanczos steps from `start` (r₀); NaN where not even one
/// step could be taken (r₀ᵀD⁻¹r₀ = 0, or a non-finite product).
pub fn largest_eigenvalue<S, K, D>(
    space: &mut S,
    k: &mut K,
    d_inv: &mut D,
    start: S::Vector,
    steps: usize,
) -> Result<f64, K::Error>
where
    S: VectorSpace,
    K: LinearOperator<S>,
    D: Preconditioner<S>,
    K::Error: From<D::Error>,
{
    let mut r = start;
    let mut z = space.zeros();
    d_inv.apply(space, &r, &mut z)?;
    // The modulus: a first step even where D is not positive definite along r₀.
    let mut beta = space.dot(&r, &z).abs().sqrt();
    let (mut q, mut kq) = (space.zeros(), space.zeros());
    // Dqⱼ and Dqⱼ₋₁.
    let (mut dq, mut dq_previous) = (space.zeros(), space.zeros());
    let (mut alphas, mut betas) = (Vec::new(), Vec::new());
    for _ in 0..steps {
        if !beta.is_finite() || beta <= 0.0 {
            break;
        }
        if !alphas.is_empty() {
            betas.push(beta);
        }
        std::mem::swap(&mut dq, &mut dq_previous);
        space.copy(&z, &mut q);
        space.scale(1.0 / beta, &mut q);
        space.copy(&r, &mut dq);
        space.scale(1.0 / beta, &mut dq);
        k.apply(space, &q, &mut kq)?;
        let alpha = space.dot(&q, &kq);
        if !alpha.is_finite() {
            betas.truncate(alphas.len().saturating_sub(1));
            break;
        }
        let beta_previous = betas.last().copied().unwrap_or(0.0);
        space.copy(&kq, &mut r);
        space.axpy(-alpha, &dq, &mut r);
        space.axpy(-beta_previous, &dq_previous, &mut r);
        alphas.push(alpha);
        d_inv.apply(space, &r, &mut z)?;
        beta = space.dot(&r, &z).max(0.0).sqrt();
    }
    Ok(largest_of_tridiagonal(&alphas, &betas))
}

/// A start with every eigenvector in it, the highest ones included: a smooth start leaves them
/// so faint that a few steps stop well short of λ_max (power iteration at n = 32: 3.04 of 4.02
/// after twelve, and a Chebyshev polynomial then amplifies the modes above its interval). A
/// fixed pseudo-random sequence (splitmix64), so the estimate repeats.
pub fn start(n: usize) -> Vec<f64> {
    (0..n as u64)
        .map(|i| {
            let mut z = i.wrapping_mul(0x9E37_79B9_7F4A_7C15);
            z = (z ^ (z >> 31)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z ^= z >> 29;
            (z >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        })
        .collect()
}

/// The largest eigenvalue of the symmetric tridiagonal matrix with diagonal `alphas` and
/// off-diagonal `betas`; NaN for an empty one.
pub fn largest_of_tridiagonal(alphas: &[f64], betas: &[f64]) -> f64 {
    let k = alphas.len();
    if k == 0 {
        return f64::NAN;
    }
    let t = faer::Mat::<f64>::from_fn(k, k, |i, j| match i.abs_diff(j) {
        0 => alphas[i],
        1 => betas[i.min(j)],
        _ => 0.0,
    });
    t.self_adjoint_eigenvalues(faer::Side::Lower)
        .map(|e| e.into_iter().fold(f64::NEG_INFINITY, f64::max))
        .unwrap_or(f64::NAN)
}
