//! The device vector space: vectors of n f64 in storage buffers, the kernels of
//! `shaders/vector.wgsl` recorded into one command encoder, which `dots` submits, reading back
//! only the dot products. Each host scalar (α, β, …) takes a coefficient slot of its own, so one
//! batch holds as many updates as it has slots; a kernel finds its slot (or its result's)
//! through a dynamic offset into a table of parameters, so one bind group serves each triple of
//! buffers whatever the slot, and the groups are made once and kept. Sums are the fixed trees of
//! vector.wgsl, so a solve repeats bit for bit.

use super::device::{Gpu, GpuUnavailable};
use super::dispatch::{group_layout, pipeline, pipeline_layout, shader_module, storage_entry};
use crate::linalg::VectorSpace;
use std::collections::HashMap;

/// Work items per workgroup of every vector kernel.
pub const BLOCK: u32 = 256;
/// Coefficient slots of one batch, and dot products of one synchronisation, at most.
const SLOTS: usize = 256;
/// Partial sums of the first reduction pass, at most: enough workgroups to fill a device; on a
/// software adapter (lavapipe), where each workgroup's tree of barriers costs about 45 µs on one
/// core, a few per core (a dot product of 260,757 entries: 46.6 ms under 1,019 groups, 8.7 ms
/// under 16, against 10.8 ms for an axpy). A size, not a method: the sums' order differs.
const MAX_GROUPS: u32 = 1024;
const SOFTWARE_MAX_GROUPS: u32 = 16;

/// The workgroups of a reduction's first pass over n entries on `gpu`.
pub fn reduction_groups(gpu: &Gpu, n: usize) -> u32 {
    let max_groups = match gpu.summary.is_software() {
        true => SOFTWARE_MAX_GROUPS,
        false => MAX_GROUPS,
    };
    (n as u32).div_ceil(BLOCK).clamp(1, max_groups)
}
/// Bind groups kept at most (a GMRES(60) solve uses about 250).
const MAX_GROUPS_KEPT: usize = 4096;

/// The kernels of vector.wgsl, by entry point. a and c are read, b is written; c is a dot
/// product's second factor.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kernel {
    /// b ← b + c a
    Axpy,
    /// b ← a + c b
    Xpay,
    /// b ← c a + c' b
    Axpby,
    /// b ← c a
    Scale,
    /// b ← c b
    ScaleInPlace,
    /// b ← b where a ≠ 0, else 0
    KeepMasked,
    /// b ← mask ∘ (b + shift ∘ a)
    FinishProduct,
    /// b ← M⁻¹ a, nodal 3 × 3 blocks
    BlockPrecondition,
    /// b ← M⁻¹ a, diagonal
    DiagonalPrecondition,
}

const ENTRY_POINTS: [&str; 9] = [
    "axpy",
    "xpay",
    "axpby",
    "scale",
    "scale_in_place",
    "keep_masked",
    "finish_product",
    "block_precondition",
    "diagonal_precondition",
];

pub struct DeviceSpace {
    gpu: Gpu,
    pub n: usize,
    groups_count: u32,
    layout: wgpu::BindGroupLayout,
    pipelines: Vec<wgpu::ComputePipeline>,
    dot_partial: wgpu::ComputePipeline,
    dot_final: wgpu::ComputePipeline,
    /// One [n, slot, slot, groups] entry per slot, `stride` bytes apart.
    params: wgpu::Buffer,
    stride: u64,
    coefficients: wgpu::Buffer,
    next_slot: usize,
    partial: wgpu::Buffer,
    results: wgpu::Buffer,
    results_readback: wgpu::Buffer,
    vector_readback: wgpu::Buffer,
    /// The second operand of kernels that only read.
    scratch: wgpu::Buffer,
    /// What `FinishProduct` and the preconditioner kernels read: 1 at the entries that move,
    /// the operator's diagonal shift, the (block) Jacobi inverse (9 values per node).
    pub mask: wgpu::Buffer,
    pub shift: wgpu::Buffer,
    pub inverse: wgpu::Buffer,
    encoder: Option<wgpu::CommandEncoder>,
    groups: HashMap<[wgpu::Buffer; 3], wgpu::BindGroup>,
}

impl DeviceSpace {
    /// Vectors of `n` entries, all of them free (mask 1), no shift, and room for an inverse of
    /// `inverse_len` values (n for Jacobi, 3n for nodal 3 × 3 blocks), zero.
    pub fn new(gpu: &Gpu, n: usize, inverse_len: usize) -> Result<Self, GpuUnavailable> {
        let groups_count = reduction_groups(gpu, n);
        let mut entries: Vec<wgpu::BindGroupLayoutEntry> = (0..=9)
            .map(|b| storage_entry(b, !matches!(b, 1 | 3 | 4)))
            .collect();
        entries[5] = wgpu::BindGroupLayoutEntry {
            binding: 5,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: true,
                min_binding_size: wgpu::BufferSize::new(16),
            },
            count: None,
        };
        let layout = group_layout(gpu, "vector space", &entries);
        let module = shader_module(gpu, "vector space", super::shaders::VECTOR);
        let compute_layout = pipeline_layout(gpu, "vector space", &[&layout]);
        let make = |entry: &str| pipeline(gpu, &compute_layout, &module, entry, &[]);
        let stride = u64::from(gpu.limits.min_uniform_buffer_offset_alignment).max(16);
        let mut table = vec![0u8; stride as usize * SLOTS];
        for slot in 0..SLOTS {
            let entry = [n as u32, slot as u32, slot as u32, groups_count];
            let at = slot * stride as usize;
            table[at..at + 16].copy_from_slice(bytemuck::cast_slice(&entry));
        }
        let params = wgpu::util::DeviceExt::create_buffer_init(
            &gpu.device,
            &wgpu::util::BufferInitDescriptor {
                label: Some("vector space parameters"),
                contents: &table,
                usage: wgpu::BufferUsages::UNIFORM,
            },
        );
        let zeros = |label: &str, len: usize| gpu.storage(label, &vec![0.0f64; len], true);
        Ok(DeviceSpace {
            n,
            groups_count,
            pipelines: ENTRY_POINTS.map(make).to_vec(),
            dot_partial: make("dot_partial"),
            dot_final: make("dot_final"),
            layout,
            params,
            stride,
            coefficients: zeros("coefficients", SLOTS)?,
            next_slot: 0,
            partial: zeros("partial sums", groups_count as usize)?,
            results: zeros("dot products", SLOTS)?,
            results_readback: gpu.readback("dot products readback", (8 * SLOTS) as u64),
            vector_readback: gpu.readback("vector readback", (8 * n) as u64),
            scratch: zeros("scratch", 1)?,
            mask: gpu.storage("mask", &vec![1.0f64; n], true)?,
            shift: zeros("shift", n)?,
            inverse: zeros("inverse", inverse_len)?,
            encoder: None,
            groups: HashMap::new(),
            gpu: gpu.clone(),
        })
    }

    pub fn gpu(&self) -> &Gpu {
        &self.gpu
    }

    /// The encoder of the batch being recorded, for an operator's own kernels.
    pub fn encoder(&mut self) -> &mut wgpu::CommandEncoder {
        let device = &self.gpu.device;
        self.encoder.get_or_insert_with(|| {
            device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None })
        })
    }

    /// Runs what is recorded.
    pub fn submit(&mut self) {
        if let Some(encoder) = self.encoder.take() {
            self.gpu.queue.submit([encoder.finish()]);
        }
        self.next_slot = 0;
    }

    /// Records `kernel` on (a, b, c) with `coefficients` in slots of their own.
    pub fn record(
        &mut self,
        kernel: Kernel,
        (a, b, c): (&wgpu::Buffer, &wgpu::Buffer, &wgpu::Buffer),
        coefficients: &[f64],
    ) {
        if self.next_slot + coefficients.len() > SLOTS {
            self.submit();
        }
        let slot = self.next_slot;
        self.next_slot += coefficients.len();
        if !coefficients.is_empty() {
            self.gpu
                .write(&self.coefficients, (8 * slot) as u64, coefficients);
        }
        let group = self.group(a, b, c);
        let offset = (slot as u64 * self.stride) as u32;
        let workgroups = (self.n as u32).div_ceil(BLOCK);
        let pipeline = self.pipelines[kernel as usize].clone();
        let mut pass = self
            .encoder()
            .begin_compute_pass(&wgpu::ComputePassDescriptor::default());
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &group, &[offset]);
        pass.dispatch_workgroups(workgroups, 1, 1);
    }

    /// The bind group of (a, b, c), made at its first use.
    fn group(&mut self, a: &wgpu::Buffer, b: &wgpu::Buffer, c: &wgpu::Buffer) -> wgpu::BindGroup {
        let key = [a.clone(), b.clone(), c.clone()];
        if let Some(group) = self.groups.get(&key) {
            return group.clone();
        }
        // Vectors made for one solve leave their groups behind: start afresh past a bound.
        if self.groups.len() >= MAX_GROUPS_KEPT {
            self.groups.clear();
        }
        let whole = wgpu::Buffer::as_entire_binding;
        let resources = [
            whole(a),
            whole(b),
            whole(&self.coefficients),
            whole(&self.partial),
            whole(&self.results),
            wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer: &self.params,
                offset: 0,
                size: wgpu::BufferSize::new(16),
            }),
            whole(&self.mask),
            whole(&self.shift),
            whole(&self.inverse),
            whole(c),
        ];
        let entries: Vec<wgpu::BindGroupEntry> = (resources.into_iter().enumerate())
            .map(|(i, resource)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource,
            })
            .collect();
        let group = self
            .gpu
            .device
            .create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("vector space"),
                layout: &self.layout,
                entries: &entries,
            });
        self.groups.insert(key, group.clone());
        group
    }

    /// Writes host values into a vector (after what is recorded so far has run).
    pub fn upload(&mut self, x: &wgpu::Buffer, values: &[f64]) {
        self.submit();
        self.gpu.write(x, 0, values);
    }

    /// A vector's values on the host.
    pub fn download(&mut self, x: &wgpu::Buffer, out: &mut [f64]) {
        let bytes = (8 * out.len()) as u64;
        let readback = self.vector_readback.clone();
        self.encoder()
            .copy_buffer_to_buffer(x, 0, &readback, 0, bytes);
        self.submit();
        self.gpu.read(&self.vector_readback, out);
    }
}

impl VectorSpace for DeviceSpace {
    type Vector = wgpu::Buffer;

    fn zeros(&mut self) -> wgpu::Buffer {
        self.gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("device vector"),
            size: (8 * self.n.max(1)) as u64,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    fn clear(&mut self, x: &mut wgpu::Buffer) {
        self.encoder().clear_buffer(x, 0, None);
    }

    fn copy(&mut self, from: &wgpu::Buffer, to: &mut wgpu::Buffer) {
        let bytes = (8 * self.n) as u64;
        self.encoder().copy_buffer_to_buffer(from, 0, to, 0, bytes);
    }

    fn axpby(&mut self, a: f64, x: &wgpu::Buffer, b: f64, y: &mut wgpu::Buffer) {
        let scratch = self.scratch.clone();
        self.record(Kernel::Axpby, (x, y, &scratch), &[a, b]);
    }

    fn axpy(&mut self, a: f64, x: &wgpu::Buffer, y: &mut wgpu::Buffer) {
        let scratch = self.scratch.clone();
        self.record(Kernel::Axpy, (x, y, &scratch), &[a]);
    }

    fn xpay(&mut self, x: &wgpu::Buffer, a: f64, y: &mut wgpu::Buffer) {
        let scratch = self.scratch.clone();
        self.record(Kernel::Xpay, (x, y, &scratch), &[a]);
    }

    fn scale(&mut self, a: f64, x: &mut wgpu::Buffer) {
        let scratch = self.scratch.clone();
        self.record(Kernel::ScaleInPlace, (&scratch, x, &scratch), &[a]);
    }

    fn mask(&mut self, mask: &wgpu::Buffer, x: &mut wgpu::Buffer) {
        let scratch = self.scratch.clone();
        self.record(Kernel::KeepMasked, (mask, x, &scratch), &[]);
    }

    fn dots(&mut self, pairs: &[(&wgpu::Buffer, &wgpu::Buffer)]) -> Vec<f64> {
        assert!(
            pairs.len() <= SLOTS,
            "{} dot products in one batch",
            pairs.len()
        );
        let scratch = self.scratch.clone();
        for (r, (a, c)) in pairs.iter().enumerate() {
            let group = self.group(a, &scratch, c);
            let offset = (r as u64 * self.stride) as u32;
            let (partial, last, groups) = (
                self.dot_partial.clone(),
                self.dot_final.clone(),
                self.groups_count,
            );
            let mut pass = self
                .encoder()
                .begin_compute_pass(&wgpu::ComputePassDescriptor::default());
            pass.set_bind_group(0, &group, &[offset]);
            pass.set_pipeline(&partial);
            pass.dispatch_workgroups(groups, 1, 1);
            pass.set_pipeline(&last);
            pass.dispatch_workgroups(1, 1, 1);
        }
        let bytes = (8 * pairs.len()) as u64;
        let (results, readback) = (self.results.clone(), self.results_readback.clone());
        self.encoder()
            .copy_buffer_to_buffer(&results, 0, &readback, 0, bytes);
        self.submit();
        let mut out = vec![0.0; pairs.len()];
        self.gpu.read(&self.results_readback, &mut out);
        out
    }
}

/// An operator whose product the device's element kernels record (`DeviceOperator`), as a
/// linear operator of the space: x copied into its input, y = mask ∘ (K x + shift ∘ x) out of
/// its output.
pub struct ElementOperator<'a>(pub &'a dyn super::krylov::DeviceOperator);

impl crate::linalg::LinearOperator<DeviceSpace> for ElementOperator<'_> {
    type Error = std::convert::Infallible;
    fn apply(
        &mut self,
        space: &mut DeviceSpace,
        x: &wgpu::Buffer,
        y: &mut wgpu::Buffer,
    ) -> Result<(), Self::Error> {
        let (input, output) = (self.0.input(), self.0.output());
        let bytes = (8 * space.n) as u64;
        let encoder = space.encoder();
        encoder.copy_buffer_to_buffer(x, 0, input, 0, bytes);
        self.0.record_product(encoder);
        let scratch = space.scratch.clone();
        space.record(Kernel::FinishProduct, (input, output, &scratch), &[]);
        space
            .encoder()
            .copy_buffer_to_buffer(output, 0, y, 0, bytes);
        Ok(())
    }
}

/// z = M⁻¹ r by the inverse the space holds: nodal 3 × 3 blocks, or a diagonal.
pub struct Jacobi {
    pub blocks: bool,
}

impl crate::linalg::Preconditioner<DeviceSpace> for Jacobi {
    type Error = std::convert::Infallible;
    fn apply(
        &mut self,
        space: &mut DeviceSpace,
        r: &wgpu::Buffer,
        z: &mut wgpu::Buffer,
    ) -> Result<(), Self::Error> {
        let kernel = match self.blocks {
            true => Kernel::BlockPrecondition,
            false => Kernel::DiagonalPrecondition,
        };
        let scratch = space.scratch.clone();
        space.record(kernel, (r, z, &scratch), &[]);
        Ok(())
    }
}
