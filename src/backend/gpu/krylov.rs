//! Preconditioned CG with its vectors on the device (Saad alg. 9.1, with the negative-curvature
//! exit of `solve::matrix_free`): per iteration one tangent product by the element kernels, three
//! axpy-type updates, the (block) Jacobi preconditioner and three dot products by the fixed-tree
//! reductions of `shaders/vector.wgsl`; the host reads back three scalars per iteration and
//! writes back α and β. Vectors are full length (3 per node), zero at prescribed dofs.

use super::device::Gpu;
use super::dispatch::{bind_in_order, storage_entry, uniform_entry};
use crate::solve::krylov::KrylovOutcome;

const BLOCK: u32 = 256;
/// Partial sums of the first reduction pass, at most.
const MAX_GROUPS: u32 = 1024;

/// The named bind groups of the CG recurrence: (operands) → result.
struct Groups {
    x_plus_alpha_p: wgpu::BindGroup,
    r_minus_alpha_q: wgpu::BindGroup,
    p_is_z_plus_beta_p: wgpu::BindGroup,
    finish_q: wgpu::BindGroup,
    z_is_m_inv_r: wgpu::BindGroup,
    dot_pq: wgpu::BindGroup,
    dot_rr: wgpu::BindGroup,
    dot_rz: wgpu::BindGroup,
}

pub struct DeviceCg {
    n: usize,
    /// The operator's input buffer, CG's search direction.
    p: wgpu::Buffer,
    groups_count: u32,
    pub x: wgpu::Buffer,
    pub r: wgpu::Buffer,
    z: wgpu::Buffer,
    pub mask: wgpu::Buffer,
    pub shift: wgpu::Buffer,
    pub inverse_blocks: wgpu::Buffer,
    coefficients: wgpu::Buffer,
    result: wgpu::Buffer,
    result_readback: wgpu::Buffer,
    x_readback: wgpu::Buffer,
    axpy: wgpu::ComputePipeline,
    xpay: wgpu::ComputePipeline,
    finish: wgpu::ComputePipeline,
    precondition: wgpu::ComputePipeline,
    dot_partial: wgpu::ComputePipeline,
    dot_final: wgpu::ComputePipeline,
    groups: Groups,
}

/// What the CG loop needs of the operator: record q = K p (unmasked) into an encoder.
pub trait DeviceOperator {
    fn record_product(&self, encoder: &mut wgpu::CommandEncoder);
}

impl DeviceCg {
    /// For full-length vectors of `n` entries, with p the operator's input buffer and q its
    /// output buffer (both owned by the element kernels' bind group).
    pub fn new(gpu: &Gpu, n: usize, p: &wgpu::Buffer, q: &wgpu::Buffer, mask: &[f64]) -> Self {
        let zeros = vec![0.0f64; n];
        let storage = |label: &str, data: &[f64]| {
            gpu.storage(label, data, true)
                .expect("CG vectors are no larger than the element kernels' buffers")
        };
        let x = storage("cg x", &zeros);
        let r = storage("cg r", &zeros);
        let z = storage("cg z", &zeros);
        let dummy = storage("cg scratch", &[0.0]);
        let mask_buf = storage("cg mask", mask);
        let shift = storage("cg shift", &zeros);
        let inverse_blocks = storage("cg preconditioner", &vec![0.0f64; 3 * n]);
        let coefficients = storage("cg coefficients", &[0.0; 4]);
        let groups_count = (n as u32).div_ceil(BLOCK).clamp(1, MAX_GROUPS);
        let partial = storage("cg partial sums", &vec![0.0f64; groups_count as usize]);
        let result = storage("cg results", &[0.0; 4]);
        let result_readback = gpu.readback("cg results readback", 32);
        let x_readback = gpu.readback("cg x readback", (8 * n) as u64);

        let mut entries: Vec<wgpu::BindGroupLayoutEntry> = (0..=9)
            .map(|b| storage_entry(b, !matches!(b, 1 | 3 | 4)))
            .collect();
        entries[5] = uniform_entry(5);
        let layout = gpu
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("vector kernels"),
                entries: &entries,
            });
        // a, b, c and the two indices of one kernel application.
        let group = |a: &wgpu::Buffer, b: &wgpu::Buffer, c: &wgpu::Buffer, k: u32, res: u32| {
            let params = gpu.uniform("vector params", &[n as u32, k, res, groups_count]);
            bind_in_order(
                gpu,
                "vector kernel",
                &layout,
                &[
                    a,
                    b,
                    &coefficients,
                    &partial,
                    &result,
                    &params,
                    &mask_buf,
                    &shift,
                    &inverse_blocks,
                    c,
                ],
            )
        };
        let groups = Groups {
            x_plus_alpha_p: group(p, &x, p, 0, 0),
            r_minus_alpha_q: group(q, &r, q, 1, 0),
            p_is_z_plus_beta_p: group(&z, p, &z, 2, 0),
            finish_q: group(p, q, p, 0, 0),
            z_is_m_inv_r: group(&r, &z, &r, 0, 0),
            dot_pq: group(p, &dummy, q, 0, 0),
            dot_rr: group(&r, &dummy, &r, 0, 1),
            dot_rz: group(&r, &dummy, &z, 0, 2),
        };
        let module = gpu
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some("vector kernels"),
                source: wgpu::ShaderSource::Wgsl(super::shaders::VECTOR.into()),
            });
        let pipeline_layout = gpu
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("vector kernels"),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
        let pipeline =
            |entry: &str| super::dispatch::pipeline(gpu, &pipeline_layout, &module, entry, &[]);
        DeviceCg {
            n,
            p: p.clone(),
            groups_count,
            axpy: pipeline("axpy"),
            xpay: pipeline("xpay"),
            finish: pipeline("finish_product"),
            precondition: pipeline("block_precondition"),
            dot_partial: pipeline("dot_partial"),
            dot_final: pipeline("dot_final"),
            x,
            r,
            z,
            mask: mask_buf,
            shift,
            inverse_blocks,
            coefficients,
            result,
            result_readback,
            x_readback,
            groups,
        }
    }

    fn elementwise(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        pipeline: &wgpu::ComputePipeline,
        group: &wgpu::BindGroup,
    ) {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: None,
            timestamp_writes: None,
        });
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, group, &[]);
        pass.dispatch_workgroups((self.n as u32).div_ceil(BLOCK), 1, 1);
    }

    fn record_dot(&self, encoder: &mut wgpu::CommandEncoder, group: &wgpu::BindGroup) {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: None,
            timestamp_writes: None,
        });
        pass.set_pipeline(&self.dot_partial);
        pass.set_bind_group(0, group, &[]);
        pass.dispatch_workgroups(self.groups_count, 1, 1);
        pass.set_pipeline(&self.dot_final);
        pass.dispatch_workgroups(1, 1, 1);
    }

    /// Submits `encoder` after copying the results out, and returns them.
    fn finish(&self, gpu: &Gpu, mut encoder: wgpu::CommandEncoder) -> [f64; 4] {
        encoder.copy_buffer_to_buffer(&self.result, 0, &self.result_readback, 0, 32);
        gpu.queue.submit([encoder.finish()]);
        let mut out = [0.0; 4];
        gpu.read(&self.result_readback, &mut out);
        out
    }

    fn encoder(gpu: &Gpu) -> wgpu::CommandEncoder {
        gpu.device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None })
    }

    /// a · c by the device's fixed-tree reduction (for tests of the reduction; overwrites r and z).
    pub fn dot(&self, gpu: &Gpu, a: &[f64], c: &[f64]) -> f64 {
        gpu.queue.write_buffer(&self.r, 0, bytemuck::cast_slice(a));
        gpu.queue.write_buffer(&self.z, 0, bytemuck::cast_slice(c));
        let mut encoder = Self::encoder(gpu);
        self.record_dot(&mut encoder, &self.groups.dot_rz);
        self.finish(gpu, encoder)[2]
    }

    /// Solves A x = b, A = mask (K + diag shift) mask, with r = b already in `self.r` (full
    /// length, masked) and M⁻¹ in `inverse_blocks`; the solution is read into `x_full`.
    pub fn solve(
        &self,
        gpu: &Gpu,
        operator: &dyn DeviceOperator,
        b_norm: f64,
        rtol: f64,
        max_iterations: usize,
        x_full: &mut [f64],
    ) -> KrylovOutcome {
        let mut encoder = Self::encoder(gpu);
        encoder.clear_buffer(&self.x, 0, None);
        self.elementwise(&mut encoder, &self.precondition, &self.groups.z_is_m_inv_r);
        encoder.copy_buffer_to_buffer(&self.z, 0, &self.p, 0, (8 * self.n) as u64);
        self.record_dot(&mut encoder, &self.groups.dot_rz);
        let mut rz = self.finish(gpu, encoder)[2];
        let mut summary = KrylovOutcome {
            iterations: 0,
            converged: false,
            relative_residual: 1.0,
        };
        let mut pending_beta = false;
        for k in 0..max_iterations {
            let mut encoder = Self::encoder(gpu);
            if pending_beta {
                self.elementwise(&mut encoder, &self.xpay, &self.groups.p_is_z_plus_beta_p);
            }
            operator.record_product(&mut encoder);
            self.elementwise(&mut encoder, &self.finish, &self.groups.finish_q);
            self.record_dot(&mut encoder, &self.groups.dot_pq);
            let pq = self.finish(gpu, encoder)[0];
            summary.iterations = k + 1;
            if pq.is_nan() || pq <= 0.0 {
                // Negative curvature: the iterate so far, or on the first iteration the
                // preconditioned gradient, is still a descent direction.
                if k == 0 {
                    let mut encoder = Self::encoder(gpu);
                    encoder.copy_buffer_to_buffer(&self.z, 0, &self.x, 0, (8 * self.n) as u64);
                    gpu.queue.submit([encoder.finish()]);
                }
                summary.converged = pq <= 0.0;
                break;
            }
            let alpha = rz / pq;
            gpu.queue.write_buffer(
                &self.coefficients,
                0,
                bytemuck::cast_slice(&[alpha, -alpha]),
            );
            let mut encoder = Self::encoder(gpu);
            self.elementwise(&mut encoder, &self.axpy, &self.groups.x_plus_alpha_p);
            self.elementwise(&mut encoder, &self.axpy, &self.groups.r_minus_alpha_q);
            self.elementwise(&mut encoder, &self.precondition, &self.groups.z_is_m_inv_r);
            self.record_dot(&mut encoder, &self.groups.dot_rr);
            self.record_dot(&mut encoder, &self.groups.dot_rz);
            let results = self.finish(gpu, encoder);
            summary.relative_residual = results[1].max(0.0).sqrt() / b_norm;
            if summary.relative_residual <= rtol {
                summary.converged = true;
                break;
            }
            let beta = results[2] / rz;
            rz = results[2];
            gpu.queue
                .write_buffer(&self.coefficients, 16, bytemuck::cast_slice(&[beta]));
            pending_beta = true;
        }
        let mut encoder = Self::encoder(gpu);
        encoder.copy_buffer_to_buffer(&self.x, 0, &self.x_readback, 0, (8 * self.n) as u64);
        gpu.queue.submit([encoder.finish()]);
        gpu.read(&self.x_readback, x_full);
        summary
    }
}
