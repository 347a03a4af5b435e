//! The grid transfers of geometric multigrid on the device (`shaders/transfer.wgsl`): P of one
//! `mesh::hierarchy::Transfer` by fine rows and Pᵀ by coarse rows, over full-length nodal
//! vectors, each entry a gather in the order the Rust twins (`Transfer::prolong`,
//! `Transfer::restrict`) add up.

use super::device::{Gpu, GpuUnavailable};
use super::dispatch::{
    bind_in_order, group_layout, pipeline, pipeline_layout, shader_module, storage_entry,
    uniform_entry,
};
use crate::mesh::hierarchy::Transfer;
use std::collections::HashMap;

const BLOCK: u32 = 256;

/// One stored matrix (P or Pᵀ) in compressed rows, with its kernel's parameters.
struct Rows {
    offsets: wgpu::Buffer,
    columns: wgpu::Buffer,
    weights: wgpu::Buffer,
    params: wgpu::Buffer,
    /// Entries of the target vector (rows × components).
    len: u32,
}

impl Rows {
    fn new(
        gpu: &Gpu,
        (offsets, columns, weights): (&[u32], &[u32], &[f64]),
        components: usize,
    ) -> Result<Self, GpuUnavailable> {
        let rows = (offsets.len() - 1) as u32;
        Ok(Rows {
            offsets: gpu.storage("transfer offsets", offsets, false)?,
            columns: gpu.storage("transfer columns", columns, false)?,
            weights: gpu.storage("transfer weights", weights, false)?,
            params: gpu.uniform("transfer params", &[rows, components as u32, 0, 0]),
            len: rows * components as u32,
        })
    }
}

pub struct DeviceTransfer {
    prolong: Rows,
    restrict: Rows,
    layout: wgpu::BindGroupLayout,
    prolong_add_pipeline: wgpu::ComputePipeline,
    restrict_pipeline: wgpu::ComputePipeline,
    /// The bindings made so far, by direction (prolongation: true) and (x, y, mask).
    groups: HashMap<(bool, [wgpu::Buffer; 3]), wgpu::BindGroup>,
}

impl DeviceTransfer {
    /// The transfer `t` for nodal vectors of `components` values per node.
    pub fn new(gpu: &Gpu, t: &Transfer, components: usize) -> Result<Self, GpuUnavailable> {
        let mut entries: Vec<wgpu::BindGroupLayoutEntry> =
            (0..=5).map(|b| storage_entry(b, b != 4)).collect();
        entries.push(uniform_entry(6));
        let layout = group_layout(gpu, "grid transfer", &entries);
        let module = shader_module(gpu, "grid transfer", super::shaders::TRANSFER);
        let compute_layout = pipeline_layout(gpu, "grid transfer", &[&layout]);
        let (offsets, fine, weights) = t.transposed_rows();
        Ok(DeviceTransfer {
            prolong: Rows::new(gpu, t.rows(), components)?,
            restrict: Rows::new(gpu, (&offsets, &fine, &weights), components)?,
            prolong_add_pipeline: pipeline(gpu, &compute_layout, &module, "prolong_add", &[]),
            restrict_pipeline: pipeline(gpu, &compute_layout, &module, "restrict_residual", &[]),
            layout,
            groups: HashMap::new(),
        })
    }

    /// The binding of (x, y, mask) for P (`prolong`) or Pᵀ, made at its first use.
    fn group(
        &mut self,
        gpu: &Gpu,
        prolong: bool,
        [x, y, mask]: [&wgpu::Buffer; 3],
    ) -> wgpu::BindGroup {
        let key = (prolong, [x.clone(), y.clone(), mask.clone()]);
        if let Some(group) = self.groups.get(&key) {
            return group.clone();
        }
        let rows = if prolong {
            &self.prolong
        } else {
            &self.restrict
        };
        let buffers = [
            &rows.offsets,
            &rows.columns,
            &rows.weights,
            x,
            y,
            mask,
            &rows.params,
        ];
        let group = bind_in_order(gpu, "grid transfer", &self.layout, &buffers);
        self.groups.insert(key, group.clone());
        group
    }

    /// Records fine ← fine + mask ∘ (P coarse), `mask` the fine level's.
    pub fn record_prolong_add(
        &mut self,
        gpu: &Gpu,
        encoder: &mut wgpu::CommandEncoder,
        [coarse, fine, mask]: [&wgpu::Buffer; 3],
    ) {
        let group = self.group(gpu, true, [coarse, fine, mask]);
        record(
            encoder,
            &self.prolong_add_pipeline,
            &group,
            self.prolong.len,
        );
    }

    /// Records coarse ← mask ∘ (Pᵀ fine), `mask` the coarse level's.
    pub fn record_restrict(
        &mut self,
        gpu: &Gpu,
        encoder: &mut wgpu::CommandEncoder,
        [fine, coarse, mask]: [&wgpu::Buffer; 3],
    ) {
        let group = self.group(gpu, false, [fine, coarse, mask]);
        record(encoder, &self.restrict_pipeline, &group, self.restrict.len);
    }
}

fn record(
    encoder: &mut wgpu::CommandEncoder,
    pipeline: &wgpu::ComputePipeline,
    group: &wgpu::BindGroup,
    len: u32,
) {
    let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
        label: None,
        timestamp_writes: None,
    });
    pass.set_pipeline(pipeline);
    pass.set_bind_group(0, group, &[]);
    pass.dispatch_workgroups(len.div_ceil(BLOCK), 1, 1);
}
