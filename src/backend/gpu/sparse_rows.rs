//! The tangent's terms that no element holds — the contact pairs' (`solve::contact`) — as a
//! sparse matrix by rows on the device (`shaders/sparse_rows.wgsl`), added to an operator's
//! products: `WithTerms` is a device operator followed by such terms, so that device CG and its
//! smoothers apply the whole tangent without a round trip to the host.

use super::device::{Gpu, GpuUnavailable};
use super::dispatch::{
    bind_in_order, group_layout, pipeline, pipeline_layout, shader_module, storage_entry,
    uniform_entry,
};
use super::space::DeviceOperator;

const BLOCK: u32 = 256;

/// The kernel's pipeline and layout, made once per backend.
pub struct SparseRowsKernel {
    layout: wgpu::BindGroupLayout,
    pipeline: wgpu::ComputePipeline,
}

impl SparseRowsKernel {
    pub fn new(gpu: &Gpu) -> Self {
        let mut entries: Vec<wgpu::BindGroupLayoutEntry> =
            (0..=5).map(|b| storage_entry(b, b != 5)).collect();
        entries.push(uniform_entry(6));
        let layout = group_layout(gpu, "sparse rows", &entries);
        let module = shader_module(gpu, "sparse rows", super::shaders::SPARSE_ROWS);
        let compute_layout = pipeline_layout(gpu, "sparse rows", &[&layout]);
        SparseRowsKernel {
            pipeline: pipeline(gpu, &compute_layout, &module, "add_product", &[]),
            layout,
        }
    }
}

/// y ← y + A x on the device, A given by (row, column, value) entries over the vectors' indices.
pub struct SparseRows {
    group: wgpu::BindGroup,
    rows: u32,
}

impl SparseRows {
    /// A bound to read `x` and add into `y`; None where A has no entries.
    pub fn new(
        gpu: &Gpu,
        kernel: &SparseRowsKernel,
        entries: &[(u32, u32, f64)],
        x: &wgpu::Buffer,
        y: &wgpu::Buffer,
    ) -> Result<Option<Self>, GpuUnavailable> {
        if entries.is_empty() {
            return Ok(None);
        }
        let mut sorted = entries.to_vec();
        sorted.sort_by_key(|&(row, column, _)| (row, column));
        let (mut rows, mut offsets) = (Vec::new(), Vec::new());
        for (k, &(row, _, _)) in sorted.iter().enumerate() {
            if rows.last() != Some(&row) {
                rows.push(row);
                offsets.push(k as u32);
            }
        }
        offsets.push(sorted.len() as u32);
        let columns: Vec<u32> = sorted.iter().map(|e| e.1).collect();
        let values: Vec<f64> = sorted.iter().map(|e| e.2).collect();
        let n_rows = rows.len() as u32;
        let buffers = [
            gpu.storage("sparse rows", &rows, false)?,
            gpu.storage("sparse row offsets", &offsets, false)?,
            gpu.storage("sparse columns", &columns, false)?,
            gpu.storage("sparse values", &values, false)?,
        ];
        let params = gpu.uniform("sparse rows params", &[n_rows, 0, 0, 0]);
        let [a, b, c, d] = &buffers;
        let group = bind_in_order(
            gpu,
            "sparse rows",
            &kernel.layout,
            &[a, b, c, d, x, y, &params],
        );
        Ok(Some(SparseRows {
            group,
            rows: n_rows,
        }))
    }

    pub fn record(&self, kernel: &SparseRowsKernel, encoder: &mut wgpu::CommandEncoder) {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: None,
            timestamp_writes: None,
        });
        pass.set_pipeline(&kernel.pipeline);
        pass.set_bind_group(0, &self.group, &[]);
        pass.dispatch_workgroups(self.rows.div_ceil(BLOCK), 1, 1);
    }
}

/// A device operator whose products carry sparse terms besides its own (bound to its input and
/// output).
pub struct WithTerms<'a> {
    pub base: &'a dyn DeviceOperator,
    pub kernel: &'a SparseRowsKernel,
    pub terms: Vec<&'a SparseRows>,
}

impl DeviceOperator for WithTerms<'_> {
    fn input(&self) -> &wgpu::Buffer {
        self.base.input()
    }

    fn output(&self) -> &wgpu::Buffer {
        self.base.output()
    }

    fn record_product(&self, encoder: &mut wgpu::CommandEncoder) {
        self.base.record_product(encoder);
        for term in &self.terms {
            term.record(self.kernel, encoder);
        }
    }
}
