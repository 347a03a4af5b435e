//! The (block) Jacobi preconditioner of the device-side Krylov solvers, formed on the device
//! from the nodal blocks the BlockDiagonal kernel leaves there (`shaders/nodal_inverse.wgsl`):
//! the terms beyond the elements that fall in a node's block are added in, then every block is
//! inverted over the dofs the solve's mask moves, into the device space's `inverse`. Nothing of the
//! size of the mesh crosses the bus.

use super::device::{Gpu, GpuUnavailable};
use super::dispatch::{
    bind_in_order, group_layout, pipeline, pipeline_layout, shader_module, storage_entry,
    uniform_entry,
};

use crate::fem::dofs::DIM;

const BLOCK: u32 = 256;

/// The kernels' pipelines and layout, made once per backend.
pub struct NodalInverseKernel {
    layout: wgpu::BindGroupLayout,
    add: wgpu::ComputePipeline,
    invert: wgpu::ComputePipeline,
}

impl NodalInverseKernel {
    pub fn new(gpu: &Gpu) -> Self {
        let mut entries: Vec<wgpu::BindGroupLayoutEntry> = (0..=5)
            .map(|b| storage_entry(b, !matches!(b, 0 | 3)))
            .collect();
        entries.push(uniform_entry(6));
        let layout = group_layout(gpu, "nodal inverse", &entries);
        let module = shader_module(gpu, "nodal inverse", super::shaders::NODAL_INVERSE);
        let compute_layout = pipeline_layout(gpu, "nodal inverse", &[&layout]);
        NodalInverseKernel {
            add: pipeline(gpu, &compute_layout, &module, "add_to_blocks", &[]),
            invert: pipeline(gpu, &compute_layout, &module, "invert_blocks", &[]),
            layout,
        }
    }

    /// inverse ← the inverse of each node's block of K + diag shift over the dofs `mask`
    /// moves (only its diagonal where `block` is false), for vectors of n dofs; K's blocks
    /// read from `blocks` (9 per node, column-major) with `additions` (entry of `blocks`,
    /// value) added into them first: `linalg::jacobi::nodal_block_inverse` at every node.
    pub fn invert(
        &self,
        gpu: &Gpu,
        blocks: &wgpu::Buffer,
        additions: &[(u32, f64)],
        (n, mask, shift, inverse): (usize, &wgpu::Buffer, &wgpu::Buffer, &wgpu::Buffer),
        block: bool,
    ) -> Result<(), GpuUnavailable> {
        let nodes = (n / DIM) as u32;
        let slots: Vec<u32> = additions.iter().map(|a| a.0).collect();
        let values: Vec<f64> = additions.iter().map(|a| a.1).collect();
        let (slots, values) = (
            gpu.storage("block addition slots", &slots, false)?,
            gpu.storage("block addition values", &values, false)?,
        );
        let n_additions = additions.len() as u32;
        let params = gpu.uniform(
            "nodal inverse params",
            &[nodes, u32::from(block), n_additions, 0],
        );
        let group = bind_in_order(
            gpu,
            "nodal inverse",
            &self.layout,
            &[blocks, mask, shift, inverse, &slots, &values, &params],
        );
        let mut encoder = gpu.encoder();
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: None,
                timestamp_writes: None,
            });
            pass.set_bind_group(0, &group, &[]);
            if n_additions > 0 {
                pass.set_pipeline(&self.add);
                pass.dispatch_workgroups(n_additions.div_ceil(BLOCK), 1, 1);
            }
            pass.set_pipeline(&self.invert);
            pass.dispatch_workgroups(nodes.div_ceil(BLOCK), 1, 1);
        }
        gpu.queue.submit([encoder.finish()]);
        Ok(())
    }
}

/// The entries of `entries` (row, column, value over full dofs) that fall in a node's block, as
/// distinct (entry of the nodal blocks, summed value) pairs for `NodalInverseKernel::invert`.
pub fn block_additions(entries: &[(u32, u32, f64)]) -> Vec<(u32, f64)> {
    let d = DIM as u32;
    let mut slots: Vec<(u32, f64)> = (entries.iter())
        .filter(|&&(r, c, _)| r / d == c / d)
        .map(|&(r, c, v)| (9 * (r / d) + d * (c % d) + r % d, v))
        .collect();
    slots.sort_by_key(|s| s.0);
    slots.dedup_by(|later, first| {
        let same = later.0 == first.0;
        if same {
            first.1 += later.1;
        }
        same
    });
    slots
}
