//! Multigrid's first Galerkin coarse level formed on the device (`shaders/galerkin.wgsl`), the
//! twin of `fem::galerkin::coarsen` for the Q1 element: Pᵀ K P element by element, from the
//! fine element tangents applied to the coarse shape functions, with no fine element matrix
//! ever stored. The host pass forms each fine 24 × 24 tangent and multiplies it out; at paper
//! resolution that pass was the projected cost of a multigrid set-up on a GPU (BENCHMARKS.md).
//! The coarse upper triangles come back to the host, which keeps each level's state
//! (`solve::multigrid`), in batches that fit one storage binding.

use super::device::{Gpu, GpuUnavailable};
use super::dispatch::{
    NO_ELEMENT, WORKGROUP, bind_in_order, group_layout, pipeline, pipeline_layout, storage_entry,
};
use crate::backend::MechanicsProblem;
use crate::fem::ElementKind;
use crate::fem::element_matrix::{ELEMENT_MATRIX, ElementMatrices, PACKED_ELEMENT_MATRIX};
use crate::fem::galerkin::{children, corners_in_parents};
use crate::mesh::Mesh;
use crate::mesh::hierarchy::Transfer;

/// The mechanics state the pass reads (group 0 of the mechanics module: only the bindings
/// `galerkin_columns` uses, the material's uniform and seven storage buffers; its own group 2
/// adds four).
pub const STATE_BINDINGS: [u32; 8] = [0, 1, 2, 3, 4, 5, 9, 10];

pub struct DeviceGalerkin {
    pipeline: wgpu::ComputePipeline,
    lists: wgpu::BindGroup,
    /// (start, count) over the coarse elements, one per batch.
    batches: Vec<(wgpu::BindGroup, u32, u32)>,
    out: wgpu::Buffer,
    out_readback: wgpu::Buffer,
    status_readback: wgpu::Buffer,
    n_coarse: usize,
    /// What the lists were made from, to tell whether a later call asks for the same level.
    parent: Vec<u32>,
    coarse_elements: Vec<[u32; 8]>,
}

/// The pieces of a `GpuBackend` the pass is made from.
pub struct MechanicsModule<'a> {
    pub module: &'a wgpu::ShaderModule,
    pub constants: &'a [(&'a str, f64)],
    pub state_layout: &'a wgpu::BindGroupLayout,
    pub range_layout: &'a wgpu::BindGroupLayout,
}

impl DeviceGalerkin {
    /// The pass onto `coarse` for `problem`'s mesh, at most `batch` coarse elements per
    /// dispatch (fewer where their triangles would not fit one storage binding); None where the
    /// host must form the level: the F-bar element, a prolongation that is not trilinear in
    /// each parent, or an adapter that cannot bind the pass's eleven storage buffers at once.
    pub fn new(
        gpu: &Gpu,
        kernels: &MechanicsModule,
        problem: &MechanicsProblem,
        (coarse, transfer): (&Mesh, &Transfer),
        batch: usize,
    ) -> Option<Result<Self, GpuUnavailable>> {
        let bound = (STATE_BINDINGS.len() - 1 + 4) as u32;
        if problem.element != ElementKind::Q1
            || gpu.limits.max_storage_buffers_per_shader_stage < bound
        {
            return None;
        }
        let xi = corners_in_parents(&problem.mesh, coarse, transfer)?;
        Some(Self::with_corners(
            gpu,
            kernels,
            problem,
            (coarse, transfer),
            &xi,
            batch,
        ))
    }

    fn with_corners(
        gpu: &Gpu,
        kernels: &MechanicsModule,
        problem: &MechanicsProblem,
        (coarse, transfer): (&Mesh, &Transfer),
        xi: &[[f64; 3]],
        batch: usize,
    ) -> Result<Self, GpuUnavailable> {
        let n_coarse = coarse.n_elements();
        // The offsets, absolute within the same array, then each coarse element's list.
        let lists = children(transfer, n_coarse);
        let mut packed: Vec<u32> = Vec::with_capacity(n_coarse + 1 + transfer.parent.len());
        let mut next = (n_coarse + 1) as u32;
        for list in &lists {
            packed.push(next);
            next += list.len() as u32;
        }
        packed.push(next);
        packed.extend(lists.iter().flatten().map(|&e| e as u32));
        let xi: Vec<f64> = xi.iter().flatten().copied().collect();
        let mut free = vec![0.0f64; problem.dofs.n_dofs()];
        for &d in problem.dofs.dof_of_free() {
            free[d as usize] = 1.0;
        }
        // A batch's upper triangles fit one binding.
        let bytes_per_element = (8 * PACKED_ELEMENT_MATRIX) as u64;
        let batch = ((gpu.limits.max_storage_buffer_binding_size / bytes_per_element) as usize)
            .min(batch)
            .min(n_coarse)
            .max(1);
        let out_len = PACKED_ELEMENT_MATRIX * batch;
        let out = gpu.storage("galerkin out", &vec![0.0f64; out_len], true)?;
        let layout = group_layout(
            gpu,
            "galerkin lists",
            &[
                storage_entry(0, true),
                storage_entry(1, true),
                storage_entry(2, true),
                storage_entry(3, false),
            ],
        );
        let lists = bind_in_order(
            gpu,
            "galerkin lists",
            &layout,
            &[
                &gpu.storage("galerkin children", &packed, false)?,
                &gpu.storage("galerkin corners", &xi, false)?,
                &gpu.storage("galerkin free dofs", &free, false)?,
                &out,
            ],
        );
        let batches = (0..n_coarse)
            .step_by(batch)
            .map(|start| {
                let count = batch.min(n_coarse - start) as u32;
                let range = gpu.uniform("galerkin range", &[start as u32, count, 0, 0]);
                let group = bind_in_order(gpu, "galerkin range", kernels.range_layout, &[&range]);
                (group, start as u32, count)
            })
            .collect();
        let compute_layout = pipeline_layout(
            gpu,
            "galerkin",
            &[kernels.state_layout, kernels.range_layout, &layout],
        );
        Ok(DeviceGalerkin {
            pipeline: pipeline(
                gpu,
                &compute_layout,
                kernels.module,
                super::shaders::GALERKIN_ENTRY_POINT,
                kernels.constants,
            ),
            lists,
            batches,
            out_readback: gpu.readback("galerkin readback", (8 * out_len) as u64),
            status_readback: gpu.readback("galerkin status readback", 8),
            out,
            n_coarse,
            parent: transfer.parent.clone(),
            coarse_elements: coarse.elements.clone(),
        })
    }

    /// Whether this pass is the one onto `coarse` by `transfer`.
    pub fn is_for(&self, coarse: &Mesh, transfer: &Transfer) -> bool {
        self.parent == transfer.parent && self.coarse_elements == coarse.elements
    }

    /// The coarse element matrices (ELEMENT_MATRIX values per element, row-major in
    /// (3a + i, 3b + j)) at the state in `state`; Err(element) where a fine element is inverted.
    pub fn run(
        &self,
        gpu: &Gpu,
        state: &wgpu::BindGroup,
        status: &wgpu::Buffer,
    ) -> Result<Vec<f64>, usize> {
        let mut matrices = vec![0.0; ELEMENT_MATRIX * self.n_coarse];
        let mut packed = vec![0.0; self.out.size() as usize / 8];
        for (range, start, count) in &self.batches {
            gpu.write(status, 0, &[NO_ELEMENT, 0]);
            let mut encoder = gpu
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
            {
                let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("galerkin"),
                    timestamp_writes: None,
                });
                pass.set_pipeline(&self.pipeline);
                pass.set_bind_group(0, state, &[]);
                pass.set_bind_group(1, range, &[]);
                pass.set_bind_group(2, &self.lists, &[]);
                let (x, y) = gpu.workgroups(24 * count, WORKGROUP);
                pass.dispatch_workgroups(x, y, 1);
            }
            let len = PACKED_ELEMENT_MATRIX * *count as usize;
            encoder.copy_buffer_to_buffer(&self.out, 0, &self.out_readback, 0, (8 * len) as u64);
            encoder.copy_buffer_to_buffer(status, 0, &self.status_readback, 0, 8);
            gpu.queue.submit([encoder.finish()]);
            let mut flagged = [0u32; 2];
            gpu.read(&self.status_readback, &mut flagged);
            if flagged[0] != NO_ELEMENT {
                return Err(flagged[0] as usize);
            }
            gpu.read(&self.out_readback, &mut packed[..len]);
            let upper = ElementMatrices::Upper(&packed[..len]);
            let first = *start as usize;
            for k in 0..*count as usize {
                matrices[ELEMENT_MATRIX * (first + k)..][..ELEMENT_MATRIX]
                    .copy_from_slice(upper.matrix(k).as_flattened());
            }
        }
        Ok(matrices)
    }
}
