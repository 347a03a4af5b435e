//! The device vector space: vectors of n f64 in storage buffers, the kernels of
//! `shaders/vector.wgsl` recorded into one command encoder, which `dots` submits, reading back
//! only the dot products. Each host scalar (α, β, …) takes a coefficient slot of its own, so one
//! batch holds as many updates as it has slots; a kernel finds its slot (or its result's)
//! through a dynamic offset into a table of parameters, so one bind group serves each triple of
//! buffers whatever the slot, and the groups are made once and kept. Sums are the fixed trees of
//! vector.wgsl, so a solve repeats bit for bit. Spaces of other lengths (a V-cycle's coarser
//! levels, `coarser`) share the batch: its encoder and its coefficient slots.

use super::device::{Gpu, GpuUnavailable};
use super::dispatch::{group_layout, pipeline, pipeline_layout, shader_module, storage_entry};
use crate::linalg::VectorSpace;
use std::collections::HashMap;
use std::ops::{Deref, DerefMut};
use std::sync::{Arc, Mutex, MutexGuard};

/// An operator y = K x on the device: the kernels read x from `input` and write K x (before
/// the mask and the shift) into `output`.
pub trait DeviceOperator {
    fn input(&self) -> &wgpu::Buffer;
    fn output(&self) -> &wgpu::Buffer;
    fn record_product(&self, encoder: &mut wgpu::CommandEncoder);
}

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

const ENTRY_POINTS: [&str; 8] = [
    "axpy",
    "xpay",
    "axpby",
    "scale_in_place",
    "keep_masked",
    "finish_product",
    "block_precondition",
    "diagonal_precondition",
];

/// What the spaces of one solve record into until it is submitted: the encoder, and the
/// coefficients' slots taken so far.
struct Batch {
    encoder: Option<wgpu::CommandEncoder>,
    coefficients: wgpu::Buffer,
    next_slot: usize,
}

/// The kernels of vector.wgsl, compiled once for the spaces that share a batch.
struct Pipelines {
    layout: wgpu::BindGroupLayout,
    kernels: Vec<wgpu::ComputePipeline>,
    dot_partial: wgpu::ComputePipeline,
    dot_final: wgpu::ComputePipeline,
}

pub struct DeviceSpace {
    gpu: Gpu,
    pub n: usize,
    groups_count: u32,
    pipelines: Arc<Pipelines>,
    batch: Arc<Mutex<Batch>>,
    /// One [n, slot, slot, groups] entry per slot, `stride` bytes apart.
    params: wgpu::Buffer,
    stride: u64,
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
    groups: HashMap<[wgpu::Buffer; 3], wgpu::BindGroup>,
}

impl DeviceSpace {
    /// Vectors of `n` entries, all of them free (mask 1), no shift, and room for an inverse of
    /// `inverse_len` values (n for Jacobi, 3n for nodal 3 × 3 blocks), zero.
    pub fn new(gpu: &Gpu, n: usize, inverse_len: usize) -> Result<Self, GpuUnavailable> {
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
        let pipelines = Pipelines {
            kernels: ENTRY_POINTS.map(make).to_vec(),
            dot_partial: make("dot_partial"),
            dot_final: make("dot_final"),
            layout,
        };
        let batch = Batch {
            encoder: None,
            coefficients: gpu.storage("coefficients", &[0.0f64; SLOTS], true)?,
            next_slot: 0,
        };
        Self::sharing(
            gpu,
            Arc::new(pipelines),
            Arc::new(Mutex::new(batch)),
            n,
            inverse_len,
        )
    }

    /// A space of `n` entries (and an inverse of `inverse_len`) that records into this one's
    /// batch: a coarser level of a V-cycle.
    pub fn coarser(&self, n: usize, inverse_len: usize) -> Result<Self, GpuUnavailable> {
        let (pipelines, batch) = (self.pipelines.clone(), self.batch.clone());
        Self::sharing(&self.gpu, pipelines, batch, n, inverse_len)
    }

    fn sharing(
        gpu: &Gpu,
        pipelines: Arc<Pipelines>,
        batch: Arc<Mutex<Batch>>,
        n: usize,
        inverse_len: usize,
    ) -> Result<Self, GpuUnavailable> {
        let groups_count = reduction_groups(gpu, n);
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
            pipelines,
            batch,
            params,
            stride,
            partial: zeros("partial sums", groups_count as usize)?,
            results: zeros("dot products", SLOTS)?,
            results_readback: gpu.readback("dot products readback", (8 * SLOTS) as u64),
            vector_readback: gpu.readback("vector readback", (8 * n) as u64),
            scratch: zeros("scratch", 1)?,
            mask: gpu.storage("mask", &vec![1.0f64; n], true)?,
            shift: zeros("shift", n)?,
            inverse: zeros("inverse", inverse_len)?,
            groups: HashMap::new(),
            gpu: gpu.clone(),
        })
    }

    pub fn gpu(&self) -> &Gpu {
        &self.gpu
    }

    fn batch(&self) -> MutexGuard<'_, Batch> {
        self.batch.lock().expect("a vector space's batch")
    }

    /// The encoder of the batch being recorded, for an operator's own kernels.
    pub fn encoder(&mut self) -> Encoder<'_> {
        let mut batch = self.batch();
        batch.encoder.get_or_insert_with(|| self.gpu.encoder());
        Encoder(batch)
    }

    /// Runs what is recorded (by every space of the batch).
    pub fn submit(&mut self) {
        let mut batch = self.batch();
        if let Some(encoder) = batch.encoder.take() {
            self.gpu.queue.submit([encoder.finish()]);
        }
        batch.next_slot = 0;
    }

    /// Records `kernel` on (a, b, c) with `coefficients` in slots of their own.
    pub fn record(
        &mut self,
        kernel: Kernel,
        (a, b, c): (&wgpu::Buffer, &wgpu::Buffer, &wgpu::Buffer),
        coefficients: &[f64],
    ) {
        if self.batch().next_slot + coefficients.len() > SLOTS {
            self.submit();
        }
        let slot = {
            let mut batch = self.batch();
            let slot = batch.next_slot;
            batch.next_slot += coefficients.len();
            if !coefficients.is_empty() {
                (self.gpu).write(&batch.coefficients, (8 * slot) as u64, coefficients);
            }
            slot
        };
        let group = self.group(a, b, c);
        let offset = (slot as u64 * self.stride) as u32;
        let workgroups = (self.n as u32).div_ceil(BLOCK);
        let pipelines = self.pipelines.clone();
        let mut encoder = self.encoder();
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor::default());
        pass.set_pipeline(&pipelines.kernels[kernel as usize]);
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
        let coefficients = self.batch().coefficients.clone();
        let resources = [
            whole(a),
            whole(b),
            whole(&coefficients),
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
                layout: &self.pipelines.layout,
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
        (self.encoder()).copy_buffer_to_buffer(x, 0, &readback, 0, bytes);
        self.submit();
        self.gpu.read(&self.vector_readback, out);
    }
}

/// The encoder of a batch, held while an operator records into it.
pub struct Encoder<'a>(MutexGuard<'a, Batch>);

impl Deref for Encoder<'_> {
    type Target = wgpu::CommandEncoder;
    fn deref(&self) -> &wgpu::CommandEncoder {
        self.0.encoder.as_ref().expect("made by `encoder`")
    }
}

impl DerefMut for Encoder<'_> {
    fn deref_mut(&mut self) -> &mut wgpu::CommandEncoder {
        self.0.encoder.as_mut().expect("made by `encoder`")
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
            let (pipelines, groups) = (self.pipelines.clone(), self.groups_count);
            let mut encoder = self.encoder();
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor::default());
            pass.set_bind_group(0, &group, &[offset]);
            pass.set_pipeline(&pipelines.dot_partial);
            pass.dispatch_workgroups(groups, 1, 1);
            pass.set_pipeline(&pipelines.dot_final);
            pass.dispatch_workgroups(1, 1, 1);
        }
        let bytes = (8 * pairs.len()) as u64;
        let (results, readback) = (self.results.clone(), self.results_readback.clone());
        (self.encoder()).copy_buffer_to_buffer(&results, 0, &readback, 0, bytes);
        self.submit();
        let mut out = vec![0.0; pairs.len()];
        self.gpu.read(&self.results_readback, &mut out);
        out
    }
}

/// An operator whose product the device's element kernels record (`DeviceOperator`), as a
/// linear operator of the space: x copied into its input, y = mask ∘ (K x + shift ∘ x) out of
/// its output.
pub struct ElementOperator<'a>(pub &'a dyn DeviceOperator);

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
        let mut encoder = space.encoder();
        encoder.copy_buffer_to_buffer(x, 0, input, 0, bytes);
        self.0.record_product(&mut encoder);
        drop(encoder);
        let scratch = space.scratch.clone();
        space.record(Kernel::FinishProduct, (input, output, &scratch), &[]);
        (space.encoder()).copy_buffer_to_buffer(output, 0, y, 0, bytes);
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
