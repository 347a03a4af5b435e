//! The V-cycle of `solve::multigrid` with its vectors on the device, as the preconditioner of
//! device CG. The host's `Multigrid` stays the source of every level's state: its `setup`
//! restricts u, g and the drag to the coarser levels, fits each smoother's λ_max and factors
//! the coarsest level. Here the levels above the coarsest are mirrored on the device — by GPU
//! backends (re-discretised levels) or by the host's Galerkin element matrices
//! (`DeviceElementMatrices`) — with their own vector kernels, smoothed by `DeviceChebyshev`
//! with the host's nodal blocks and joined by `DeviceTransfer`;
//! one cycle reads back only the coarsest level's right-hand side, solves it with the host's
//! factorisation and writes the correction back.
//!
//! Per level, from x = 0 (as on the host):
//!   x ← S b;  b_c ← Pᵀ (b − K x);  [coarser levels];  x ← x + P x_c;  x ← x + S (b − K x)

use super::GpuBackend;
use super::chebyshev::{self, DeviceChebyshev};
use super::device::{Gpu, GpuUnavailable};
use super::element_matrix::DeviceElementMatrices;
use super::krylov::DeviceOperator;
use super::transfer::DeviceTransfer;
use super::vectors::{VectorKernel, VectorKernels};
use crate::backend::{Backend, MechanicsProblem};
use crate::fem::dofs::{DIM, DofMap};
use crate::linalg::jacobi::nodal_inverse_blocks;
use crate::solve::multigrid::Multigrid;

/// The bindings of one level's half of the cycle, above the coarsest.
struct Smoothing {
    /// x ← S b
    pre: DeviceChebyshev,
    /// dx ← S res
    post: DeviceChebyshev,
    /// output ← mask ∘ (output + shift ∘ input)
    finish: wgpu::BindGroup,
    /// output ← b − output
    residual: wgpu::BindGroup,
    /// x ← x + dx
    x_plus_dx: wgpu::BindGroup,
    /// b_c ← Pᵀ output, and x ← x + P x_c.
    restrict: wgpu::BindGroup,
    prolong: wgpu::BindGroup,
    x: wgpu::Buffer,
    res: wgpu::Buffer,
}

/// A level's tangent on the device.
enum LevelOperator {
    /// Its own element kernels at the restricted state.
    Rediscretised(Box<GpuBackend>),
    /// The host's Pᵀ K P.
    Galerkin(Box<DeviceElementMatrices>),
}

impl LevelOperator {
    fn as_operator(&self) -> &dyn DeviceOperator {
        match self {
            LevelOperator::Rediscretised(backend) => backend.as_ref(),
            LevelOperator::Galerkin(matrices) => matrices.as_ref(),
        }
    }
}

/// A level between the finest and the coarsest.
struct DeviceLevel {
    operator: LevelOperator,
    vectors: VectorKernels,
    b: wgpu::Buffer,
    x: wgpu::Buffer,
}

/// The coarsest level: its vectors on the device, its solve on the host.
struct Coarsest {
    dofs: DofMap,
    b: wgpu::Buffer,
    x: wgpu::Buffer,
    mask: wgpu::Buffer,
    readback: wgpu::Buffer,
}

pub struct DeviceMultigrid {
    levels: Vec<DeviceLevel>,
    coarsest: Coarsest,
    /// transfers[l] joins level l + 1 to level l (level 0 the finest).
    transfers: Vec<DeviceTransfer>,
    /// smoothing[l] for level l above the coarsest.
    smoothing: Vec<Smoothing>,
}

/// 1 at the free dofs of `dofs`, over all of them.
pub fn free_mask(dofs: &DofMap) -> Vec<f64> {
    let mut mask = vec![0.0; dofs.n_dofs()];
    for &d in dofs.dof_of_free() {
        mask[d as usize] = 1.0;
    }
    mask
}

impl DeviceMultigrid {
    /// The device levels of `host` below a finest level whose operator, vector kernels and
    /// right-hand side and result (r, z) are the Krylov method's; the finest smoothers keep
    /// their coefficients from slot `fine_base` of `fine_vectors`.
    pub fn new(
        gpu: &Gpu,
        host: &Multigrid,
        fine_vectors: &VectorKernels,
        fine: &dyn DeviceOperator,
        (r, z): (&wgpu::Buffer, &wgpu::Buffer),
        fine_base: usize,
    ) -> Result<Self, GpuUnavailable> {
        let states: Vec<_> = host.coarse_levels().collect();
        let (last, above) = states.split_last().expect("a coarser level");
        let steps = host.polynomial().degree - 1;
        let mut levels = Vec::new();
        for state in above {
            let p = state.problem;
            let operator = match state.element_matrices {
                Some(_) => LevelOperator::Galerkin(Box::new(DeviceElementMatrices::new(
                    gpu, &p.mesh, &p.colours,
                )?)),
                None => {
                    let mut problem =
                        MechanicsProblem::new(p.mesh.clone(), p.dofs.clone(), p.material, p.form)
                            .map_err(|e| GpuUnavailable(format!("a coarse multigrid level: {e}")))?;
                    problem.element = p.element;
                    LevelOperator::Rediscretised(Box::new(GpuBackend::new_on(
                        gpu.clone(),
                        problem,
                    )?))
                }
            };
            let n = p.dofs.n_dofs();
            let vectors =
                VectorKernels::new(gpu, n, chebyshev::slots(steps), 3 * n, &free_mask(&p.dofs));
            levels.push(DeviceLevel {
                b: vectors.vector(gpu, "multigrid b"),
                x: vectors.vector(gpu, "multigrid x"),
                operator,
                vectors,
            });
        }
        let dofs = last.problem.dofs.clone();
        let zeros = vec![0.0; dofs.n_dofs()];
        let coarsest = Coarsest {
            b: gpu.storage("coarsest b", &zeros, true)?,
            x: gpu.storage("coarsest x", &zeros, true)?,
            mask: gpu.storage("coarsest mask", &free_mask(&dofs), false)?,
            readback: gpu.readback("coarsest readback", (8 * dofs.n_dofs()) as u64),
            dofs,
        };
        let transfers = states
            .iter()
            .map(|s| DeviceTransfer::new(gpu, s.transfer, DIM))
            .collect::<Result<Vec<_>, _>>()?;
        let mut smoothing = Vec::new();
        for l in 0..states.len() {
            let (vectors, operator, b, x, base): (_, &dyn DeviceOperator, _, _, _) = if l == 0 {
                (fine_vectors, fine, r, z, fine_base)
            } else {
                let level = &levels[l - 1];
                (
                    &level.vectors,
                    level.operator.as_operator(),
                    &level.b,
                    &level.x,
                    0,
                )
            };
            let (next_b, next_x, next_mask) = match levels.get(l) {
                Some(next) => (&next.b, &next.x, &next.vectors.mask),
                None => (&coarsest.b, &coarsest.x, &coarsest.mask),
            };
            let res = vectors.vector(gpu, "multigrid residual");
            let dx = vectors.vector(gpu, "multigrid dx");
            let (input, output) = (operator.input(), operator.output());
            let g = |a, b, k| vectors.group(gpu, a, b, a, k, 0);
            smoothing.push(Smoothing {
                pre: DeviceChebyshev::new(gpu, vectors, operator, b, x, base, steps),
                post: DeviceChebyshev::new(gpu, vectors, operator, &res, &dx, base, steps),
                finish: g(input, output, base),
                residual: g(b, output, base + 1),
                x_plus_dx: g(&dx, x, base + 2),
                restrict: transfers[l].restrict_group(gpu, output, next_b, next_mask),
                prolong: transfers[l].prolong_group(gpu, next_x, x, &vectors.mask),
                x: x.clone(),
                res,
            });
        }
        Ok(DeviceMultigrid {
            levels,
            coarsest,
            transfers,
            smoothing,
        })
    }

    /// Whether these device levels mirror `host` (the same level sizes, coarse operators and
    /// smoother degree).
    pub fn mirrors(&self, host: &Multigrid) -> bool {
        let sizes = self.levels.iter().map(|l| l.vectors.n);
        let sizes = sizes.chain([self.coarsest.dofs.n_dofs()]);
        let host_sizes = host.coarse_levels().map(|s| s.problem.dofs.n_dofs());
        let galerkin = self
            .levels
            .iter()
            .map(|l| matches!(l.operator, LevelOperator::Galerkin(_)));
        let host_galerkin = host.coarse_levels().map(|s| s.element_matrices.is_some());
        self.smoothing.len() + 1 == host.levels()
            && sizes.eq(host_sizes)
            && galerkin.eq(host_galerkin.take(self.levels.len()))
            && self.smoothing[0].pre.degree() == host.polynomial().degree
    }

    /// Takes the levels' states (or Galerkin matrices), nodal blocks and smoothers from the
    /// host's last `setup`; the finest level's inverse blocks and shift are the Krylov
    /// method's (already on the device).
    pub fn update(&mut self, gpu: &Gpu, host: &Multigrid, fine_vectors: &VectorKernels) {
        let (polynomial, lambda) = host.fine_chebyshev();
        self.smoothing[0]
            .pre
            .set_lambda_max(gpu, fine_vectors, polynomial, lambda);
        for ((level, state), smoothing) in self
            .levels
            .iter_mut()
            .zip(host.coarse_levels())
            .zip(&self.smoothing[1..])
        {
            let dofs = &state.problem.dofs;
            match &mut level.operator {
                LevelOperator::Rediscretised(backend) => {
                    backend.set_growth_stretch(state.g);
                    backend.set_state(state.u);
                }
                LevelOperator::Galerkin(matrices) => {
                    matrices.set_matrices(state.element_matrices.expect("mirrored"));
                }
            }
            let inverse = nodal_inverse_blocks(dofs, state.blocks, state.shift, true);
            let mut shift = vec![0.0; dofs.n_dofs()];
            if let Some(s) = state.shift {
                dofs.expand(s, &mut shift);
            }
            gpu.write(&level.vectors.inverse, 0, &inverse);
            level.vectors.set_shift(gpu, &shift);
            let (polynomial, lambda) = state.chebyshev.expect("a smoother above the coarsest");
            smoothing
                .pre
                .set_lambda_max(gpu, &level.vectors, polynomial, lambda);
        }
    }

    /// r − K x into the operator's output (x the level's).
    fn record_residual(
        encoder: &mut wgpu::CommandEncoder,
        vectors: &VectorKernels,
        operator: &dyn DeviceOperator,
        s: &Smoothing,
    ) {
        encoder.copy_buffer_to_buffer(&s.x, 0, operator.input(), 0, (8 * vectors.n) as u64);
        operator.record_product(encoder);
        vectors.record(encoder, VectorKernel::FinishProduct, &s.finish);
        vectors.record(encoder, VectorKernel::Xpay, &s.residual);
    }

    /// Records z ← V r on the finest level (r, z as given to `new`); the coarsest solve submits
    /// `encoder` and continues in a fresh one. The operators' inputs and outputs are overwritten.
    pub fn record(
        &self,
        gpu: &Gpu,
        encoder: &mut wgpu::CommandEncoder,
        host: &Multigrid,
        fine_vectors: &VectorKernels,
        fine: &dyn DeviceOperator,
    ) {
        let level = |l: usize| -> (&VectorKernels, &dyn DeviceOperator) {
            if l == 0 {
                (fine_vectors, fine)
            } else {
                let level = &self.levels[l - 1];
                (&level.vectors, level.operator.as_operator())
            }
        };
        for (l, s) in self.smoothing.iter().enumerate() {
            let (vectors, operator) = level(l);
            s.pre.record(encoder, vectors, operator);
            Self::record_residual(encoder, vectors, operator, s);
            self.transfers[l].record_restrict(encoder, &s.restrict);
        }
        self.solve_coarsest(gpu, encoder, host);
        for (l, s) in self.smoothing.iter().enumerate().rev() {
            let (vectors, operator) = level(l);
            self.transfers[l].record_prolong_add(encoder, &s.prolong);
            Self::record_residual(encoder, vectors, operator, s);
            let bytes = (8 * vectors.n) as u64;
            encoder.copy_buffer_to_buffer(operator.output(), 0, &s.res, 0, bytes);
            s.post.record(encoder, vectors, operator);
            vectors.record(encoder, VectorKernel::Axpy, &s.x_plus_dx);
        }
    }

    /// Submits the work so far, solves the coarsest level on the host and writes its x.
    fn solve_coarsest(&self, gpu: &Gpu, encoder: &mut wgpu::CommandEncoder, host: &Multigrid) {
        let c = &self.coarsest;
        let n = c.dofs.n_dofs();
        let mut submitted = std::mem::replace(encoder, VectorKernels::encoder(gpu));
        submitted.copy_buffer_to_buffer(&c.b, 0, &c.readback, 0, (8 * n) as u64);
        gpu.queue.submit([submitted.finish()]);
        let mut full = vec![0.0; n];
        gpu.read(&c.readback, &mut full);
        let mut x = vec![0.0; c.dofs.n_free()];
        c.dofs.restrict(&full, &mut x);
        host.solve_coarsest(&mut x);
        c.dofs.expand(&x, &mut full);
        gpu.write(&c.x, 0, &full);
    }
}
