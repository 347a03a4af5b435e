//! The matrix-free linear solve inside Newton: Krylov iterations on the backend's tangent
//! product K(u) v, preconditioned by what the backend evaluates without assembling K — its
//! diagonal (Jacobi), its nodal 3 × 3 blocks (block Jacobi), or a Chebyshev polynomial in the
//! block-Jacobi-scaled tangent (Chebyshev–Jacobi). CG for the symmetric
//! `consistent` tangent, stopping at negative curvature (past a bifurcation K is indefinite:
//! the iterate so far, or the preconditioned gradient on the first iteration, is still a descent
//! direction for the energy line search); restarted GMRES for the nonsymmetric `paper` form.

use super::chebyshev::ChebyshevPolynomial;
use super::krylov::{KrylovOutcome, dot, gmres, norm};
use super::linear::LinearOutcome;
use super::multigrid::{CoarseOperator, Multigrid};
use crate::backend::{Backend, DeviceSolve, StateError};
use crate::fem::dofs::{DIM, DofMap};
use crate::physics::mechanics::StressForm;
use glam::DMat3;
use std::cell::RefCell;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KrylovMethod {
    Cg,
    Gmres,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preconditioner {
    Jacobi,
    BlockJacobi,
    /// A Chebyshev polynomial (`MatrixFree::polynomial`) in D⁻¹K, D the nodal blocks.
    Chebyshev,
    /// A geometric multigrid V-cycle (`solve::multigrid`), given by `MatrixFree::multigrid`.
    Multigrid,
}

/// Lanczos steps (tangent products) of the λ_max estimate, and the margin put on it.
const LANCZOS_STEPS: usize = 8;
const LAMBDA_MARGIN: f64 = 1.15;

/// Iterations a solve may take (CG; GMRES restarts every `GMRES_RESTART`).
const MAX_ITERATIONS: usize = 4000;
pub const GMRES_RESTART: usize = 60;

pub struct MatrixFree {
    pub method: KrylovMethod,
    pub preconditioner: Preconditioner,
    /// The polynomial of `Chebyshev`; none: `ChebyshevPolynomial::for_material` of the problem
    /// solved.
    pub polynomial: Option<ChebyshevPolynomial>,
    multigrid: Option<Box<Multigrid>>,
}

/// The preconditioner of one solve: fixed at u, or the V-cycle set up at u.
enum Active<'a> {
    Fixed(Preconditioning),
    Multigrid(&'a mut Multigrid),
}

impl Active<'_> {
    fn apply(
        &mut self,
        backend: &mut dyn Backend,
        u: &[f64],
        r: &[f64],
        z: &mut [f64],
    ) -> Result<(), StateError> {
        match self {
            Active::Fixed(m) => m.apply(backend, u, r, z),
            Active::Multigrid(mg) => mg.apply(backend, u, r, z),
        }
    }
}

/// M⁻¹ for the current u.
pub(crate) enum Preconditioning {
    Plain(Inverse),
    Chebyshev {
        inner: Inverse,
        lambda_max: f64,
        polynomial: ChebyshevPolynomial,
        /// Its products (and λ_max's) by `Backend::apply_preconditioner_tangent`: the
        /// multigrid smoothers. The Chebyshev preconditioner alone applies K itself, as its
        /// device twin does.
        rounded: bool,
    },
}

/// (Block) Jacobi.
pub(crate) enum Inverse {
    Diagonal(Vec<f64>),
    /// Per free dof: its node's block row restricted to the free dofs, as (free index, value).
    Blocks(Vec<Vec<(usize, f64)>>),
}

impl Inverse {
    /// Nodal block Jacobi of K + diag shift from K's nodal blocks (`Backend::block_diagonal`).
    pub(crate) fn blocks(dofs: &DofMap, blocks: &[f64], shift: Option<&[f64]>) -> Self {
        let inverse = nodal_inverse_blocks(dofs, blocks, shift, true);
        let rows = dofs
            .dof_of_free()
            .iter()
            .map(|&dof| {
                let (node, i) = (dof as usize / DIM, dof as usize % DIM);
                (0..DIM)
                    .filter_map(|j| {
                        let f = dofs.free(DIM * node + j)?;
                        Some((f, inverse[9 * node + 3 * j + i]))
                    })
                    .collect()
            })
            .collect();
        Inverse::Blocks(rows)
    }

    pub(crate) fn apply(&self, r: &[f64], z: &mut [f64]) {
        match self {
            Inverse::Diagonal(d) => {
                for ((zi, ri), di) in z.iter_mut().zip(r).zip(d) {
                    *zi = ri * di;
                }
            }
            Inverse::Blocks(rows) => {
                for (zi, row) in z.iter_mut().zip(rows) {
                    *zi = row.iter().map(|&(j, b)| b * r[j]).sum();
                }
            }
        }
    }
}

impl Preconditioning {
    /// The same Chebyshev polynomial and λ_max over the nodal-block-Jacobi inverse at u (a
    /// V-cycle reused at another state: its finest smoother scales by the blocks there, as
    /// the device's does).
    pub(crate) fn rescaled_at(
        &mut self,
        backend: &mut dyn Backend,
        u: &[f64],
    ) -> Result<(), StateError> {
        if let Preconditioning::Chebyshev { inner, .. } = self {
            *inner = MatrixFree::inverse(Preconditioner::BlockJacobi, backend, u)?;
        }
        Ok(())
    }

    /// The Chebyshev polynomial and its λ_max of D⁻¹K, where this is one.
    pub(crate) fn chebyshev(&self) -> Option<(ChebyshevPolynomial, f64)> {
        match self {
            Preconditioning::Plain(_) => None,
            Preconditioning::Chebyshev {
                lambda_max,
                polynomial,
                ..
            } => Some((*polynomial, *lambda_max)),
        }
    }

    /// z = M⁻¹ r. Chebyshev (Saad alg. 12.1 on D⁻¹K z = D⁻¹r from z = 0, over [λ_min, λ_max]):
    /// d = D⁻¹r/θ, then d ← ρ'ρ d + (2ρ'/δ) D⁻¹(r − K z), z ← z + d, with θ, δ the interval's
    /// centre and half-width, σ = θ/δ, ρ' = 1/(2σ − ρ). A fixed polynomial, so M⁻¹ is symmetric.
    pub(crate) fn apply(
        &self,
        backend: &mut dyn Backend,
        u: &[f64],
        r: &[f64],
        z: &mut [f64],
    ) -> Result<(), StateError> {
        let (inner, theta, steps, rounded) = match self {
            Preconditioning::Plain(m) => {
                m.apply(r, z);
                return Ok(());
            }
            Preconditioning::Chebyshev {
                inner,
                lambda_max,
                polynomial,
                rounded,
            } => {
                let (theta, steps) = polynomial.steps(*lambda_max);
                (inner, theta, steps, *rounded)
            }
        };
        let n = r.len();
        let mut d = vec![0.0; n];
        inner.apply(r, &mut d);
        d.iter_mut().for_each(|v| *v *= 1.0 / theta);
        z.copy_from_slice(&d);
        let (mut kz, mut res, mut scaled) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        for (keep, add) in steps {
            tangent_product(backend, rounded, u, z, &mut kz)?;
            for i in 0..n {
                res[i] = r[i] - kz[i];
            }
            inner.apply(&res, &mut scaled);
            for i in 0..n {
                d[i] = keep * d[i] + add * scaled[i];
                z[i] += d[i];
            }
        }
        Ok(())
    }
}

/// y = K v as preconditioners apply it where `rounded` (`Backend::apply_preconditioner_tangent`),
/// else K v itself.
fn tangent_product(
    backend: &mut dyn Backend,
    rounded: bool,
    u: &[f64],
    v: &[f64],
    y: &mut [f64],
) -> Result<(), StateError> {
    if rounded {
        backend.apply_preconditioner_tangent(u, v, y)
    } else {
        backend.apply_tangent(u, v, y)
    }
}

/// z = D⁻¹ r, D the nodal 3 × 3 blocks of K at u (block Jacobi).
pub(crate) fn block_jacobi(
    backend: &mut dyn Backend,
    u: &[f64],
    r: &[f64],
    z: &mut [f64],
) -> Result<(), StateError> {
    MatrixFree::inverse(Preconditioner::BlockJacobi, backend, u)?.apply(r, z);
    Ok(())
}

/// λ_max of D⁻¹K, with a margin, by Lanczos on K x = λ D x (the D inner product: D⁻¹K is
/// self-adjoint in it) from a fixed pseudo-random start; K as preconditioners apply it where
/// `rounded`. With q₀ = D⁻¹r₀/β₀, β₀² = r₀ᵀD⁻¹r₀, each step is one product:
/// αⱼ = qⱼᵀKqⱼ, rⱼ₊₁ = Kqⱼ − αⱼDqⱼ − βⱼDqⱼ₋₁, βⱼ₊₁² = rⱼ₊₁ᵀD⁻¹rⱼ₊₁, qⱼ₊₁ = D⁻¹rⱼ₊₁/βⱼ₊₁
/// (Dqⱼ = rⱼ/βⱼ, so D itself is never applied). The largest eigenvalue of the tridiagonal
/// (αⱼ; βⱼ) approaches λ_max from below, faster than power iteration over as many products, and
/// it is the largest eigenvalue, not the largest in modulus, where K is indefinite.
fn largest_eigenvalue(
    backend: &mut dyn Backend,
    u: &[f64],
    inner: &Inverse,
    n: usize,
    rounded: bool,
) -> Result<f64, StateError> {
    lanczos_largest(backend, u, inner, n, rounded, LANCZOS_STEPS).map(|l| LAMBDA_MARGIN * l)
}

/// The largest Ritz value of `steps` Lanczos steps of `largest_eigenvalue`.
fn lanczos_largest(
    backend: &mut dyn Backend,
    u: &[f64],
    inner: &Inverse,
    n: usize,
    rounded: bool,
    steps: usize,
) -> Result<f64, StateError> {
    // Every eigenvector in the start, the highest ones included: a smooth start leaves them
    // so faint that a few steps stop well short of λ_max (power iteration at n = 32: 3.04 of
    // 4.02 after twelve, and the polynomial then amplifies the modes above its interval).
    let mut r: Vec<f64> = (0..n as u64)
        .map(|i| {
            let mut z = i.wrapping_mul(0x9E37_79B9_7F4A_7C15);
            z = (z ^ (z >> 31)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z ^= z >> 29;
            (z >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        })
        .collect();
    let mut z = vec![0.0; n];
    inner.apply(&r, &mut z);
    // The modulus: a first step even where D is not positive definite along r₀.
    let mut beta = dot(&r, &z).abs().sqrt();
    let (mut q, mut kq) = (vec![0.0; n], vec![0.0; n]);
    // Dqⱼ and Dqⱼ₋₁.
    let (mut dq, mut dq_previous) = (vec![0.0; n], vec![0.0; n]);
    let (mut alphas, mut betas) = (Vec::new(), Vec::new());
    for _ in 0..steps {
        if beta.is_nan() || beta <= 0.0 {
            break;
        }
        if !alphas.is_empty() {
            betas.push(beta);
        }
        std::mem::swap(&mut dq, &mut dq_previous);
        for i in 0..n {
            q[i] = z[i] * (1.0 / beta);
            dq[i] = r[i] * (1.0 / beta);
        }
        tangent_product(backend, rounded, u, &q, &mut kq)?;
        let alpha = dot(&q, &kq);
        let beta_previous = betas.last().copied().unwrap_or(0.0);
        for i in 0..n {
            r[i] = kq[i] - alpha * dq[i] - beta_previous * dq_previous[i];
        }
        alphas.push(alpha);
        inner.apply(&r, &mut z);
        beta = dot(&r, &z).max(0.0).sqrt();
    }
    Ok(largest_of_tridiagonal(&alphas, &betas))
}

/// The largest eigenvalue of the symmetric tridiagonal matrix with diagonal `alphas` and
/// off-diagonal `betas`.
fn largest_of_tridiagonal(alphas: &[f64], betas: &[f64]) -> f64 {
    let k = alphas.len();
    let t = faer::Mat::<f64>::from_fn(k, k, |i, j| match i.abs_diff(j) {
        0 => alphas[i],
        1 => betas[i.min(j)],
        _ => 0.0,
    });
    t.self_adjoint_eigenvalues(faer::Side::Lower)
        .map(|e| e.into_iter().fold(f64::NEG_INFINITY, f64::max))
        .unwrap_or(f64::NAN)
}

/// The Chebyshev polynomial in the nodal-block-Jacobi-scaled tangent at u (the multigrid
/// smoother, `rounded`, and a preconditioner alone).
pub(crate) fn chebyshev_jacobi(
    backend: &mut dyn Backend,
    u: &[f64],
    polynomial: ChebyshevPolynomial,
    rounded: bool,
) -> Result<Preconditioning, StateError> {
    let inner = MatrixFree::inverse(Preconditioner::BlockJacobi, backend, u)?;
    chebyshev_over(backend, u, polynomial, inner, rounded)
}

/// The Chebyshev polynomial in `inner`-scaled tangent at u, λ_max estimated here.
pub(crate) fn chebyshev_over(
    backend: &mut dyn Backend,
    u: &[f64],
    polynomial: ChebyshevPolynomial,
    inner: Inverse,
    rounded: bool,
) -> Result<Preconditioning, StateError> {
    let lambda_max = largest_eigenvalue(backend, u, &inner, u.len(), rounded)?;
    Ok(Preconditioning::Chebyshev {
        inner,
        lambda_max,
        polynomial,
        rounded,
    })
}

/// The inverse of each node's 3 × 3 block of K + diag shift (column-major, 9 per node) over its
/// free components, with the rows and columns of prescribed dofs zero; only its diagonal where
/// `block` is false (Jacobi). `blocks` are the nodal blocks over all dofs, `shift` over the free
/// ones.
pub fn nodal_inverse_blocks(
    dofs: &DofMap,
    blocks: &[f64],
    shift: Option<&[f64]>,
    block: bool,
) -> Vec<f64> {
    let n_nodes = dofs.n_dofs() / DIM;
    let mut out = vec![0.0; 9 * n_nodes];
    for node in 0..n_nodes {
        let free: [Option<usize>; DIM] = std::array::from_fn(|c| dofs.free(DIM * node + c));
        let moves = free.map(|f| f.is_some());
        let shift = free.map(|f| f.zip(shift).map_or(0.0, |(f, s)| s[f]));
        out[9 * node..9 * node + 9].copy_from_slice(&nodal_block_inverse(
            &blocks[9 * node..9 * node + 9],
            moves,
            shift,
            block,
        ));
    }
    out
}

/// One node's block of the (block) Jacobi inverse: (M + diag shift)⁻¹ over the components that
/// `moves`, M its 3 × 3 block of K (column-major), with the rows and columns of the others zero;
/// only its diagonal where `block` is false. The WGSL twin of the same name
/// (`shaders/nodal_inverse.wgsl`) forms the GPU backend's preconditioner.
pub fn nodal_block_inverse(
    block_of_k: &[f64],
    moves: [bool; DIM],
    shift: [f64; DIM],
    block: bool,
) -> [f64; 9] {
    let mut m = DMat3::from_cols_slice(block_of_k);
    for c in 0..DIM {
        if moves[c] {
            m.col_mut(c)[c] += shift[c];
        } else {
            // Identity over the components that stay, so the others' block is inverted alone.
            for k in 0..DIM {
                m.col_mut(c)[k] = if k == c { 1.0 } else { 0.0 };
                m.col_mut(k)[c] = if k == c { 1.0 } else { 0.0 };
            }
        }
    }
    let inv = if block {
        m.inverse()
    } else {
        DMat3::from_diagonal(glam::DVec3::new(
            1.0 / m.x_axis.x,
            1.0 / m.y_axis.y,
            1.0 / m.z_axis.z,
        ))
    };
    std::array::from_fn(|k| {
        let (j, i) = (k / DIM, k % DIM);
        if moves[i] && moves[j] {
            inv.col(j)[i]
        } else {
            0.0
        }
    })
}

impl MatrixFree {
    /// CG for `consistent`, GMRES for `paper`; block Jacobi.
    pub fn for_form(form: StressForm) -> Self {
        MatrixFree {
            method: match form {
                StressForm::Consistent => KrylovMethod::Cg,
                StressForm::Paper => KrylovMethod::Gmres,
            },
            preconditioner: Preconditioner::BlockJacobi,
            polynomial: None,
            multigrid: None,
        }
    }

    /// "krylov (cg, multigrid over 3 levels, galerkin, degree 10 over [λ_max/1022, λ_max])",
    /// say.
    pub fn describe(&self) -> String {
        let method = match self.method {
            KrylovMethod::Cg => "cg",
            KrylovMethod::Gmres => "gmres",
        };
        let preconditioner = match self.preconditioner {
            Preconditioner::Jacobi => "jacobi".to_string(),
            Preconditioner::BlockJacobi => "block_jacobi".into(),
            Preconditioner::Chebyshev => match self.polynomial {
                Some(p) => format!("chebyshev, {}", p.describe()),
                None => "chebyshev".into(),
            },
            Preconditioner::Multigrid => {
                let mg = self.multigrid.as_ref().expect("multigrid");
                let operator = match mg.operator() {
                    CoarseOperator::Galerkin => "galerkin",
                    CoarseOperator::Rediscretised => "rediscretised",
                };
                let levels = mg.levels();
                let smoother = mg.polynomial().describe();
                let reuse = match mg.setup_every() {
                    1 => String::new(),
                    k => format!(", set up every {k} solves"),
                };
                format!("multigrid over {levels} levels, {operator}, {smoother}{reuse}")
            }
        };
        format!("krylov ({method}, {preconditioner})")
    }

    /// After a rejected step: the next solve sets its V-cycle up afresh.
    pub fn invalidate(&mut self) {
        if let Some(mg) = self.multigrid.as_deref_mut() {
            mg.renew();
        }
    }

    /// The V-cycle's set-ups so far (0 without multigrid).
    pub fn multigrid_setups(&self) -> usize {
        self.multigrid.as_ref().map_or(0, |m| m.setups())
    }

    /// The multigrid levels (1 without multigrid).
    pub fn levels(&self) -> usize {
        self.multigrid.as_ref().map_or(1, |m| m.levels())
    }

    /// Preconditioned by the V-cycle of `multigrid`.
    pub fn multigrid(mut self, multigrid: Multigrid) -> Self {
        self.preconditioner = Preconditioner::Multigrid;
        self.multigrid = Some(Box::new(multigrid));
        self
    }

    pub(crate) fn inverse(
        kind: Preconditioner,
        backend: &mut dyn Backend,
        u: &[f64],
    ) -> Result<Inverse, StateError> {
        let n = u.len();
        match kind {
            Preconditioner::Jacobi => {
                let mut d = vec![0.0; n];
                backend.diagonal(u, &mut d)?;
                Ok(Inverse::Diagonal(
                    d.iter()
                        .map(|&x| if x != 0.0 { 1.0 / x.abs() } else { 1.0 })
                        .collect(),
                ))
            }
            Preconditioner::BlockJacobi => {
                let mut blocks = vec![0.0; 3 * backend.problem().dofs.n_dofs()];
                backend.block_diagonal(u, &mut blocks)?;
                Ok(Inverse::blocks(&backend.problem().dofs, &blocks, None))
            }
            Preconditioner::Chebyshev | Preconditioner::Multigrid => {
                unreachable!("Chebyshev and multigrid wrap block Jacobi")
            }
        }
    }

    /// x ≈ K(u)⁻¹ b to relative residual `rtol` (x starts at zero).
    pub fn solve(
        &mut self,
        backend: &mut dyn Backend,
        u: &[f64],
        b: &[f64],
        x: &mut [f64],
        rtol: f64,
    ) -> Result<LinearOutcome, String> {
        // Chebyshev's λ_max and the multigrid levels come from the host, for the device too.
        let setup = std::time::Instant::now();
        let chebyshev = match self.preconditioner {
            Preconditioner::Chebyshev => {
                let polynomial = self.polynomial.unwrap_or_else(|| {
                    ChebyshevPolynomial::for_material(&backend.problem().material)
                });
                Some(chebyshev_jacobi(backend, u, polynomial, false).map_err(|e| e.to_string())?)
            }
            _ => None,
        };
        if let Some(mg) = self.multigrid.as_deref_mut() {
            mg.prepare(backend, u).map_err(|e| e.to_string())?;
        }
        let mut setup_seconds = setup.elapsed().as_secs_f64();
        let request = DeviceSolve {
            method: self.method,
            u,
            shift: None,
            b,
            rtol,
            max_iterations: MAX_ITERATIONS,
            block_jacobi: self.preconditioner != Preconditioner::Jacobi,
            chebyshev: chebyshev.as_ref().and_then(Preconditioning::chebyshev),
            multigrid: self.multigrid.as_deref(),
            extra: None,
            mask: None,
        };
        if let Some(outcome) = backend.device_krylov(&request, x) {
            let out = outcome.map_err(|e| e.to_string())?;
            return self.conclude(backend, u, b, x, rtol, (out, setup_seconds));
        }
        let setup = std::time::Instant::now();
        let mut m = match (self.multigrid.as_deref_mut(), chebyshev) {
            (Some(mg), _) => Active::Multigrid(mg),
            (None, Some(chebyshev)) => Active::Fixed(chebyshev),
            (None, None) => Active::Fixed(
                Self::inverse(self.preconditioner, backend, u)
                    .map(Preconditioning::Plain)
                    .map_err(|e| e.to_string())?,
            ),
        };
        setup_seconds += setup.elapsed().as_secs_f64();
        x.fill(0.0);
        let failure = RefCell::new(None);
        let method = self.method;
        let outcome = match method {
            KrylovMethod::Cg => cg(backend, u, &mut m, b, x, rtol),
            KrylovMethod::Gmres => {
                let mut z = vec![0.0; b.len()];
                // Both closures evaluate tangent products (Chebyshev applies K too).
                let backend = RefCell::new(&mut *backend);
                let out = gmres(
                    |v, y| {
                        if let Err(e) = backend.borrow_mut().apply_tangent(u, v, y) {
                            *failure.borrow_mut() = Some(e);
                            y.fill(0.0);
                        }
                    },
                    |r| {
                        if let Err(e) = m.apply(*backend.borrow_mut(), u, r, &mut z) {
                            *failure.borrow_mut() = Some(e);
                        }
                        r.copy_from_slice(&z);
                    },
                    b,
                    x,
                    rtol,
                    MAX_ITERATIONS,
                    GMRES_RESTART,
                );
                Ok(out)
            }
        };
        if let Some(e) = failure.into_inner() {
            return Err(e.to_string());
        }
        let out = outcome.map_err(|e| e.to_string())?;
        self.conclude(backend, u, b, x, rtol, (out, setup_seconds))
    }

    /// Accepts the solve; where CG found its preconditioner indefinite, solves again under block
    /// Jacobi. That happens after a fold snaps through: a coarser level's re-discretised tangent
    /// turns indefinite before the fine one does, and so does the V-cycle (rᵀVr < 0 at once and
    /// CG would run to its iteration limit). `out` comes with the seconds its preconditioner's
    /// set-up took.
    fn conclude(
        &mut self,
        backend: &mut dyn Backend,
        u: &[f64],
        b: &[f64],
        x: &mut [f64],
        rtol: f64,
        (out, setup_seconds): (KrylovOutcome, f64),
    ) -> Result<LinearOutcome, String> {
        if out.preconditioner_indefinite && self.preconditioner != Preconditioner::BlockJacobi {
            let mut fallback = MatrixFree {
                method: self.method,
                preconditioner: Preconditioner::BlockJacobi,
                polynomial: None,
                multigrid: None,
            };
            let again = fallback.solve(backend, u, b, x, rtol)?;
            return Ok(LinearOutcome {
                iterations: out.iterations + again.iterations,
                setup_seconds: setup_seconds + again.setup_seconds,
                ..again
            });
        }
        self.accept(out, setup_seconds)
    }

    /// An unconverged solve that still reduced the residual is an inexact Newton step.
    fn accept(&self, out: KrylovOutcome, setup_seconds: f64) -> Result<LinearOutcome, String> {
        let (iterations, relative) = (out.iterations, out.relative_residual);
        if !out.converged && (relative.is_nan() || relative >= 0.5) {
            return Err(format!(
                "{:?} stopped at relative residual {relative:.2e} after {iterations} iterations",
                self.method
            ));
        }
        Ok(LinearOutcome {
            iterations,
            refactored: false,
            negative_curvature: out.negative_curvature,
            setup_seconds,
        })
    }
}

/// Preconditioned CG (Saad alg. 9.1) with a negative-curvature exit, and a stop where
/// rᵀM⁻¹r ≤ 0 (an indefinite preconditioner, which CG cannot use).
fn cg(
    backend: &mut dyn Backend,
    u: &[f64],
    m: &mut Active,
    b: &[f64],
    x: &mut [f64],
    rtol: f64,
) -> Result<KrylovOutcome, StateError> {
    let n = b.len();
    let b_norm = norm(b);
    let end = |iterations, converged, relative_residual, indefinite| KrylovOutcome {
        iterations,
        converged,
        relative_residual,
        preconditioner_indefinite: indefinite,
        negative_curvature: false,
    };
    if b_norm == 0.0 {
        return Ok(end(0, true, 0.0, false));
    }
    let mut r = b.to_vec();
    let mut z = vec![0.0; n];
    m.apply(backend, u, &r, &mut z)?;
    let mut p = z.clone();
    let mut q = vec![0.0; n];
    let mut rz = dot(&r, &z);
    if rz.is_nan() || rz <= 0.0 {
        return Ok(end(0, false, 1.0, true));
    }
    for k in 0..MAX_ITERATIONS {
        backend.apply_tangent(u, &p, &mut q)?;
        let pq = dot(&p, &q);
        if pq <= 0.0 {
            if k == 0 {
                // The preconditioned gradient: a descent direction, scaled to the first step.
                x.copy_from_slice(&z);
            }
            return Ok(KrylovOutcome {
                negative_curvature: true,
                ..end(k + 1, true, norm(&r) / b_norm, false)
            });
        }
        let alpha = rz / pq;
        for i in 0..n {
            x[i] += alpha * p[i];
            r[i] -= alpha * q[i];
        }
        let rel = norm(&r) / b_norm;
        if rel <= rtol {
            return Ok(end(k + 1, true, rel, false));
        }
        m.apply(backend, u, &r, &mut z)?;
        let rz_next = dot(&r, &z);
        if rz_next.is_nan() || rz_next <= 0.0 {
            return Ok(end(k + 1, false, rel, true));
        }
        let beta = rz_next / rz;
        rz = rz_next;
        for i in 0..n {
            p[i] = z[i] + beta * p[i];
        }
    }
    Ok(end(MAX_ITERATIONS, false, norm(&r) / b_norm, false))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::MechanicsProblem;
    use crate::backend::cpu::CpuBackend;
    use crate::mesh::shell::{ShellSpec, hemi_ellipsoid_shell};
    use crate::physics::material::NeoHookean;

    /// λ_max of D⁻¹K at a grown state: the dense matrix's eigenvalues, against eight and
    /// sixty Lanczos steps.
    #[test]
    fn lanczos_estimates_the_largest_eigenvalue_of_the_block_jacobi_scaled_tangent() {
        let spec = ShellSpec {
            outer_radius: 20.0,
            inner_radius: 10.0,
            axes: [1.0, 0.75, 1.0],
            cortex_fraction: 0.1,
            n: 4,
            cortex_layers: 1,
            subcortex_layers: 2,
            grading: 1.0,
        };
        let material = NeoHookean {
            lambda: 8.2e4,
            mu: 1.67e3,
        };
        let problem = MechanicsProblem::with_standard_constraints(
            hemi_ellipsoid_shell(&spec),
            material,
            StressForm::Consistent,
        )
        .unwrap();
        let g = problem.uniform_cortex_stretch(1.1);
        let mut backend = CpuBackend::new(problem);
        backend.set_growth_stretch(&g);
        let n = backend.problem().dofs.n_free();
        let u: Vec<f64> = (0..n).map(|i| 0.02 * ((i as f64) * 0.7).sin()).collect();
        let inner = MatrixFree::inverse(Preconditioner::BlockJacobi, &mut backend, &u).unwrap();

        let mut scaled = faer::Mat::<f64>::zeros(n, n);
        let (mut e, mut ke, mut column) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        for j in 0..n {
            e.fill(0.0);
            e[j] = 1.0;
            backend.apply_tangent(&u, &e, &mut ke).unwrap();
            inner.apply(&ke, &mut column);
            for i in 0..n {
                scaled[(i, j)] = column[i];
            }
        }
        let exact = scaled
            .eigenvalues()
            .unwrap()
            .iter()
            .map(|l| l.re)
            .fold(f64::NEG_INFINITY, f64::max);

        let sixty = lanczos_largest(&mut backend, &u, &inner, n, false, 60).unwrap();
        assert!(
            (sixty - exact).abs() < 1e-9 * exact,
            "{sixty} against {exact}"
        );
        let eight = lanczos_largest(&mut backend, &u, &inner, n, false, LANCZOS_STEPS).unwrap();
        assert!(
            eight <= exact * (1.0 + 1e-12) && eight > 0.9 * exact,
            "{eight} against {exact}"
        );
    }
}
