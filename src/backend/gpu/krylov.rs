//! CG with its vectors on the device under the device V-cycle, over an operator whose products
//! the element kernels compute there: Saad alg. 9.1 with the exits of `linalg::cg`, one product, three updates, the
//! preconditioner and three dot products per iteration in two round trips. Vectors are full
//! length (every dof), zero where the mask is; each iteration the host reads back a few scalars
//! and writes back a few; sums are the fixed trees of `shaders/vector.wgsl`, so a solve repeats
//! bit for bit. (GMRES, and CG's successor here, is `linalg`'s over `space::DeviceSpace`.)

use super::chebyshev;
use super::device::Gpu;
use super::multigrid::DeviceMultigrid;
use super::vectors::{VectorKernel, VectorKernels};
use crate::linalg::{KrylovOutcome, KrylovStop};
use crate::solve::multigrid::Multigrid;

/// CG's coefficient and result slots: α, −α, β; p·q, r·r, r·z (and a spare).
pub const CG_SLOTS: usize = 4;

/// An operator y = K x on the device: the kernels read x from `input` and write K x (before
/// the mask and the shift) into `output`.
pub trait DeviceOperator {
    fn input(&self) -> &wgpu::Buffer;
    fn output(&self) -> &wgpu::Buffer;
    fn record_product(&self, encoder: &mut wgpu::CommandEncoder);
}

fn copy(encoder: &mut wgpu::CommandEncoder, from: &wgpu::Buffer, to: &wgpu::Buffer, n: usize) {
    encoder.copy_buffer_to_buffer(from, 0, to, 0, (8 * n) as u64);
}

/// Reads the first n values of `buffer` into `out` through `readback`.
fn read_vector(gpu: &Gpu, buffer: &wgpu::Buffer, readback: &wgpu::Buffer, out: &mut [f64]) {
    let mut encoder = VectorKernels::encoder(gpu);
    copy(&mut encoder, buffer, readback, out.len());
    gpu.queue.submit([encoder.finish()]);
    gpu.read(readback, out);
}

struct CgGroups {
    x_plus_alpha_p: wgpu::BindGroup,
    r_minus_alpha_q: wgpu::BindGroup,
    p_is_z_plus_beta_p: wgpu::BindGroup,
    finish_q: wgpu::BindGroup,
    dot_pq: wgpu::BindGroup,
    dot_rr: wgpu::BindGroup,
    dot_rz: wgpu::BindGroup,
}

pub struct DeviceCg {
    pub vectors: VectorKernels,
    /// The degree of the finest smoother's polynomial its coefficient slots hold.
    degree: usize,
    /// The V-cycle overwrites p (the operator's input), which this keeps.
    p_saved: wgpu::Buffer,
    /// The operator's input and output: CG's p and q.
    p: wgpu::Buffer,
    x: wgpu::Buffer,
    /// The right-hand side is written here; it becomes the residual.
    pub r: wgpu::Buffer,
    z: wgpu::Buffer,
    x_readback: wgpu::Buffer,
    groups: CgGroups,
}

impl DeviceCg {
    /// Slots: coefficients α, −α, β; results p·q, r·r, r·z; then the finest smoother's, for
    /// polynomials of `chebyshev_degree`.
    pub fn new(
        gpu: &Gpu,
        operator: &dyn DeviceOperator,
        n: usize,
        mask: &[f64],
        chebyshev_degree: usize,
    ) -> Self {
        let steps = chebyshev_degree.saturating_sub(1);
        let vectors = VectorKernels::new(gpu, n, CG_SLOTS + chebyshev::slots(steps), 3 * n, mask);
        let (p, q) = (operator.input(), operator.output());
        let x = vectors.vector(gpu, "cg x");
        let r = vectors.vector(gpu, "cg r");
        let z = vectors.vector(gpu, "cg z");
        let g = |a, b, c, k, res| vectors.group(gpu, a, b, c, k, res);
        let groups = CgGroups {
            x_plus_alpha_p: g(p, &x, p, 0, 0),
            r_minus_alpha_q: g(q, &r, q, 1, 0),
            p_is_z_plus_beta_p: g(&z, p, &z, 2, 0),
            finish_q: g(p, q, p, 0, 0),
            dot_pq: vectors.dot_group(gpu, p, q, 0),
            dot_rr: vectors.dot_group(gpu, &r, &r, 1),
            dot_rz: vectors.dot_group(gpu, &r, &z, 2),
        };
        DeviceCg {
            degree: chebyshev_degree,
            p_saved: vectors.vector(gpu, "cg p saved"),
            p: p.clone(),
            x_readback: gpu.readback("cg x readback", (8 * n) as u64),
            vectors,
            x,
            r,
            z,
            groups,
        }
    }

    /// a · c by the device's fixed-tree reduction (for tests of the reduction; overwrites r and z).
    pub fn dot(&self, gpu: &Gpu, a: &[f64], c: &[f64]) -> f64 {
        gpu.write(&self.r, 0, a);
        gpu.write(&self.z, 0, c);
        let mut encoder = VectorKernels::encoder(gpu);
        self.vectors.record_dot(&mut encoder, &self.groups.dot_rz);
        self.vectors.submit_and_read(gpu, encoder)[2]
    }

    /// The degree of the Chebyshev polynomials this was made for.
    pub fn chebyshev_degree(&self) -> usize {
        self.degree
    }

    /// r and z, the buffers a preconditioner reads and writes.
    pub fn preconditioner_buffers(&self) -> (&wgpu::Buffer, &wgpu::Buffer) {
        (&self.r, &self.z)
    }

    /// z ← V r, one V-cycle, its smoothers applying `smoothing` (as their host twins do:
    /// `Backend::apply_preconditioner_tangent`); p is kept around it.
    fn record_precondition(
        &self,
        gpu: &Gpu,
        encoder: &mut wgpu::CommandEncoder,
        smoothing: &dyn DeviceOperator,
        (device, host): (&DeviceMultigrid, &Multigrid),
    ) {
        let n = self.vectors.n;
        copy(encoder, &self.p, &self.p_saved, n);
        device.record(gpu, encoder, host, &self.vectors, smoothing);
        copy(encoder, &self.p_saved, &self.p, n);
    }

    /// Solves A x = b, A = mask (K + diag shift) mask, under one V-cycle of `multigrid` (the
    /// host's levels mirrored on the device), with b already in `r` (masked) and the finest
    /// smoother's block Jacobi inverse in `vectors.inverse`; the solution is read into
    /// `x_full`. `operators` are K and the K the V-cycle smooths with (the same but where the
    /// contact pairs' exact Hessians are in K).
    #[allow(clippy::too_many_arguments)]
    pub fn solve(
        &self,
        gpu: &Gpu,
        operators: (&dyn DeviceOperator, &dyn DeviceOperator),
        b_norm: f64,
        rtol: f64,
        max_iterations: usize,
        multigrid: (&DeviceMultigrid, &Multigrid),
        x_full: &mut [f64],
    ) -> KrylovOutcome {
        let (v, g, n) = (&self.vectors, &self.groups, self.vectors.n);
        let (operator, smoothing) = operators;
        let mut encoder = VectorKernels::encoder(gpu);
        encoder.clear_buffer(&self.x, 0, None);
        self.record_precondition(gpu, &mut encoder, smoothing, multigrid);
        copy(&mut encoder, &self.z, &self.p, n);
        v.record_dot(&mut encoder, &g.dot_rz);
        let mut rz = v.submit_and_read(gpu, encoder)[2];
        let mut outcome = KrylovOutcome::new(KrylovStop::IterationLimit, 0, 1.0);
        if let Some(stop) = KrylovStop::preconditioner_breakdown(rz) {
            outcome.stop = stop;
            read_vector(gpu, &self.x, &self.x_readback, x_full);
            return outcome;
        }
        let mut pending_beta = false;
        for k in 0..max_iterations {
            let mut encoder = VectorKernels::encoder(gpu);
            if pending_beta {
                v.record(&mut encoder, VectorKernel::Xpay, &g.p_is_z_plus_beta_p);
            }
            operator.record_product(&mut encoder);
            v.record(&mut encoder, VectorKernel::FinishProduct, &g.finish_q);
            v.record_dot(&mut encoder, &g.dot_pq);
            let pq = v.submit_and_read(gpu, encoder)[0];
            outcome.iterations = k + 1;
            if !pq.is_finite() {
                outcome.stop = KrylovStop::NonFinite;
                break;
            }
            if pq <= 0.0 {
                // Negative curvature: the iterate so far, or on the first iteration the
                // preconditioned gradient, is still a descent direction.
                if k == 0 {
                    let mut encoder = VectorKernels::encoder(gpu);
                    copy(&mut encoder, &self.z, &self.x, n);
                    gpu.queue.submit([encoder.finish()]);
                }
                outcome.stop = KrylovStop::NegativeCurvature;
                break;
            }
            let alpha = rz / pq;
            v.set_coefficients(gpu, 0, &[alpha, -alpha]);
            let mut encoder = VectorKernels::encoder(gpu);
            v.record(&mut encoder, VectorKernel::Axpy, &g.x_plus_alpha_p);
            v.record(&mut encoder, VectorKernel::Axpy, &g.r_minus_alpha_q);
            self.record_precondition(gpu, &mut encoder, smoothing, multigrid);
            v.record_dot(&mut encoder, &g.dot_rr);
            v.record_dot(&mut encoder, &g.dot_rz);
            let results = v.submit_and_read(gpu, encoder);
            outcome.relative_residual = results[1].max(0.0).sqrt() / b_norm;
            if !outcome.relative_residual.is_finite() {
                outcome.stop = KrylovStop::NonFinite;
                break;
            }
            if outcome.relative_residual <= rtol {
                outcome.stop = KrylovStop::Converged;
                break;
            }
            if let Some(stop) = KrylovStop::preconditioner_breakdown(results[2]) {
                outcome.stop = stop;
                break;
            }
            let beta = results[2] / rz;
            rz = results[2];
            v.set_coefficients(gpu, 2, &[beta]);
            pending_beta = true;
        }
        read_vector(gpu, &self.x, &self.x_readback, x_full);
        outcome
    }
}
