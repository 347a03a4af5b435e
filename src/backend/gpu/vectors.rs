//! The vector kernels of `shaders/vector.wgsl` over full-length device vectors of one size, with
//! the buffers every Krylov method shares: the mask of free entries, the operator's diagonal
//! shift, the preconditioner, the scalars the host writes (coefficients) and the reductions it
//! reads back (results). A kernel application binds (a, b, c) and a coefficient and result slot.

use super::device::Gpu;
use super::dispatch::{
    bind_in_order, group_layout, pipeline, pipeline_layout, shader_module, storage_entry,
    uniform_entry,
};
use std::cell::RefCell;

use super::space::{BLOCK, reduction_groups};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VectorKernel {
    /// b ← b + c a
    Axpy,
    /// b ← a + c b
    Xpay,
    /// b ← c a
    Scale,
    /// b ← c a + c' b (c' the next coefficient)
    Axpby,
    /// b ← mask ∘ (b + shift ∘ a)
    FinishProduct,
    /// b ← M⁻¹ a, 3 × 3 nodal blocks
    BlockPrecondition,
    /// b ← M⁻¹ a, diagonal
    DiagonalPrecondition,
}

pub struct VectorKernels {
    pub n: usize,
    groups_count: u32,
    layout: wgpu::BindGroupLayout,
    pipelines: Vec<wgpu::ComputePipeline>,
    dot_partial: wgpu::ComputePipeline,
    dot_final: wgpu::ComputePipeline,
    /// Written through `set_mask`.
    pub mask: wgpu::Buffer,
    /// Written through `set_shift`.
    pub shift: wgpu::Buffer,
    /// What `mask` and `shift` hold, so that an unchanged one (the Dirichlet mask, the drag's
    /// shift over a time step) is not sent again.
    mask_held: RefCell<Vec<f64>>,
    shift_held: RefCell<Vec<f64>>,
    pub inverse: wgpu::Buffer,
    pub coefficients: wgpu::Buffer,
    partial: wgpu::Buffer,
    result: wgpu::Buffer,
    result_readback: wgpu::Buffer,
    /// A write target for kernels that only reduce.
    pub scratch: wgpu::Buffer,
    slots: usize,
}

impl VectorKernels {
    /// For vectors of `n` entries, `slots` coefficients and results, and a preconditioner of
    /// `inverse_len` values.
    pub fn new(gpu: &Gpu, n: usize, slots: usize, inverse_len: usize, mask: &[f64]) -> Self {
        let storage = |label: &str, data: &[f64]| {
            gpu.storage(label, data, true)
                .expect("Krylov vectors are no larger than the element kernels' buffers")
        };
        let groups_count = reduction_groups(gpu, n);
        let mut entries: Vec<wgpu::BindGroupLayoutEntry> = (0..=9)
            .map(|b| storage_entry(b, !matches!(b, 1 | 3 | 4)))
            .collect();
        entries[5] = uniform_entry(5);
        let layout = group_layout(gpu, "vector kernels", &entries);
        let module = shader_module(gpu, "vector kernels", super::shaders::VECTOR);
        let compute_layout = pipeline_layout(gpu, "vector kernels", &[&layout]);
        let make = |entry: &str| pipeline(gpu, &compute_layout, &module, entry, &[]);
        let pipelines = [
            "axpy",
            "xpay",
            "scale",
            "axpby",
            "finish_product",
            "block_precondition",
            "diagonal_precondition",
        ]
        .map(make)
        .to_vec();
        VectorKernels {
            n,
            groups_count,
            pipelines,
            dot_partial: make("dot_partial"),
            dot_final: make("dot_final"),
            layout,
            mask: storage("mask", mask),
            shift: storage("shift", &vec![0.0; n]),
            mask_held: RefCell::new(mask.to_vec()),
            shift_held: RefCell::new(vec![0.0; n]),
            inverse: storage("preconditioner", &vec![0.0; inverse_len]),
            coefficients: storage("coefficients", &vec![0.0; slots]),
            partial: storage("partial sums", &vec![0.0; groups_count as usize]),
            result: storage("results", &vec![0.0; slots]),
            result_readback: gpu.readback("results readback", (8 * slots) as u64),
            scratch: storage("scratch", &[0.0]),
            slots,
        }
    }

    /// The binding of one kernel application: operands a, b (written), c (read by dot
    /// products), coefficient slot k and result slot.
    pub fn group(
        &self,
        gpu: &Gpu,
        a: &wgpu::Buffer,
        b: &wgpu::Buffer,
        c: &wgpu::Buffer,
        k: usize,
        result: usize,
    ) -> wgpu::BindGroup {
        assert!(k < self.slots && result < self.slots);
        let params = gpu.uniform(
            "vector params",
            &[self.n as u32, k as u32, result as u32, self.groups_count],
        );
        bind_in_order(
            gpu,
            "vector kernel",
            &self.layout,
            &[
                a,
                b,
                &self.coefficients,
                &self.partial,
                &self.result,
                &params,
                &self.mask,
                &self.shift,
                &self.inverse,
                c,
            ],
        )
    }

    /// A dot-product binding: a · c into `result`.
    pub fn dot_group(
        &self,
        gpu: &Gpu,
        a: &wgpu::Buffer,
        c: &wgpu::Buffer,
        result: usize,
    ) -> wgpu::BindGroup {
        self.group(gpu, a, &self.scratch, c, 0, result)
    }

    pub fn record(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        kernel: VectorKernel,
        group: &wgpu::BindGroup,
    ) {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: None,
            timestamp_writes: None,
        });
        pass.set_pipeline(&self.pipelines[kernel as usize]);
        pass.set_bind_group(0, group, &[]);
        pass.dispatch_workgroups((self.n as u32).div_ceil(BLOCK), 1, 1);
    }

    /// a · c by a fixed two-pass tree, into the group's result slot.
    pub fn record_dot(&self, encoder: &mut wgpu::CommandEncoder, group: &wgpu::BindGroup) {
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

    pub fn encoder(gpu: &Gpu) -> wgpu::CommandEncoder {
        gpu.device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None })
    }

    /// Submits `encoder` after copying the results out, and returns them.
    pub fn submit_and_read(&self, gpu: &Gpu, mut encoder: wgpu::CommandEncoder) -> Vec<f64> {
        let bytes = (8 * self.slots) as u64;
        encoder.copy_buffer_to_buffer(&self.result, 0, &self.result_readback, 0, bytes);
        gpu.queue.submit([encoder.finish()]);
        let mut out = vec![0.0; self.slots];
        gpu.read(&self.result_readback, &mut out);
        out
    }

    /// The entries that move: 1 at free dofs (those a masked solve moves), 0 at the others.
    pub fn set_mask(&self, gpu: &Gpu, mask: &[f64]) {
        send_if_changed(gpu, &self.mask, &mut self.mask_held.borrow_mut(), mask);
    }

    /// The operator's diagonal shift (full length, zero at prescribed dofs).
    pub fn set_shift(&self, gpu: &Gpu, shift: &[f64]) {
        send_if_changed(gpu, &self.shift, &mut self.shift_held.borrow_mut(), shift);
    }

    pub fn set_coefficients(&self, gpu: &Gpu, first: usize, values: &[f64]) {
        gpu.write(&self.coefficients, (8 * first) as u64, values);
    }

    /// A full-length device vector of zeros.
    pub fn vector(&self, gpu: &Gpu, label: &str) -> wgpu::Buffer {
        gpu.storage(label, &vec![0.0f64; self.n], true)
            .expect("Krylov vectors are no larger than the element kernels' buffers")
    }
}

/// Writes `values` into `buffer` where they differ from `held`, what it holds.
fn send_if_changed(gpu: &Gpu, buffer: &wgpu::Buffer, held: &mut [f64], values: &[f64]) {
    if !held
        .iter()
        .zip(values)
        .all(|(a, b)| a.to_bits() == b.to_bits())
    {
        gpu.write(buffer, 0, values);
        held.copy_from_slice(values);
    }
}
