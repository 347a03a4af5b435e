//! Fixed symmetric element matrices as a device operator (`shaders/element_matrix.wgsl`): the
//! Galerkin coarse levels of multigrid (`fem::galerkin`) under device CG. y = Σₑ Kₑ vₑ is
//! scattered colour by colour like the element kernels, the twin of the CPU backend's frozen
//! tangent. Only the upper triangles are held (300 of 576 values): CG runs only for the
//! symmetric `consistent` tangent, and a level's matrices then fit where the full ones would
//! not (ellipsoid-radial-07 at n = 64: 70 MiB against lavapipe's 128 MiB binding, not 135).
//! Each thread reads its triangle once, in storage order, as the CPU's `upper_product` does:
//! twice as fast on lavapipe as summing whole rows through the triangle's index arithmetic
//! (BENCHMARKS.md, thirtieth cut).

use super::device::{Gpu, GpuUnavailable};
use super::dispatch::{
    Scatter, bind_in_order, group_layout, pipeline, pipeline_layout, shader_module, storage_entry,
};
use super::space::DeviceOperator;
use crate::fem::dofs::DIM;
pub use crate::fem::element_matrix::PACKED_ELEMENT_MATRIX;
use crate::fem::element_matrix::{ELEMENT_MATRIX, upper_triangle};
use crate::mesh::Mesh;

pub struct DeviceElementMatrices {
    gpu: Gpu,
    pipeline: wgpu::ComputePipeline,
    state: wgpu::BindGroup,
    scatter: Scatter,
    matrices: wgpu::Buffer,
    v: wgpu::Buffer,
    n_dofs: usize,
}

impl DeviceElementMatrices {
    /// Room for one symmetric 24 × 24 matrix per element of `mesh` (coloured as `colours`), all
    /// zero.
    pub fn new(gpu: &Gpu, mesh: &Mesh, colours: &[Vec<u32>]) -> Result<Self, GpuUnavailable> {
        let n_dofs = DIM * mesh.n_nodes();
        let n_elements = mesh.n_elements();
        let elements: Vec<u32> = mesh.elements.iter().flatten().copied().collect();
        let scatter = Scatter::new(gpu, colours, n_elements, n_dofs)?;
        let elements = gpu.storage("element matrix elements", &elements, false)?;
        let matrices = gpu.storage(
            "element matrices",
            &vec![0.0f64; PACKED_ELEMENT_MATRIX * n_elements],
            false,
        )?;
        // Copied from as well: device CG saves p (this buffer) around a preconditioner.
        let v = gpu.storage("element matrix v", &vec![0.0f64; n_dofs], true)?;
        let layout = group_layout(
            gpu,
            "element matrices",
            &[
                storage_entry(0, true),
                storage_entry(1, true),
                storage_entry(2, true),
                storage_entry(3, false),
                storage_entry(4, true),
            ],
        );
        let state = bind_in_order(
            gpu,
            "element matrices",
            &layout,
            &[
                &elements,
                &matrices,
                &v,
                &scatter.out,
                &scatter.colour_elements,
            ],
        );
        let module = shader_module(gpu, "element matrices", super::shaders::ELEMENT_MATRIX);
        let pipeline_layout =
            pipeline_layout(gpu, "element matrices", &[&layout, &scatter.range_layout]);
        Ok(DeviceElementMatrices {
            pipeline: pipeline(gpu, &pipeline_layout, &module, "frozen_product", &[]),
            gpu: gpu.clone(),
            state,
            scatter,
            matrices,
            v,
            n_dofs,
        })
    }

    /// Replaces the matrices by the symmetric parts ½ (Kₑ + Kₑᵀ) of `k` (ELEMENT_MATRIX values
    /// per element, row-major in (3a + i, 3b + j)): a Galerkin product of a symmetric tangent is
    /// symmetric but for round-off, and a symmetric Kₑ is held exactly.
    pub fn set_matrices(&self, k: &[f64]) {
        let packed: Vec<f64> = k
            .chunks_exact(ELEMENT_MATRIX)
            .flat_map(upper_triangle)
            .collect();
        assert_eq!(
            std::mem::size_of_val(&packed[..]),
            self.matrices.size() as usize
        );
        self.gpu.write(&self.matrices, 0, &packed);
    }

    /// Seconds per product on the device alone: `repeats` in one submission, no transfers,
    /// after one product that leaves the pipeline's compilation out of the timing.
    pub fn time_product(&self, repeats: usize) -> f64 {
        (self.scatter).time(&self.gpu, &self.pipeline, &self.state, true, 1);
        (self.scatter).time(&self.gpu, &self.pipeline, &self.state, true, repeats)
    }

    /// y = K v over all dofs, through host vectors (for tests: device CG keeps them there).
    pub fn apply(&mut self, v: &[f64], y: &mut [f64]) {
        self.gpu.write(&self.v, 0, v);
        self.scatter
            .launch(&self.gpu, &self.pipeline, &self.state, true, self.n_dofs)
            .expect("the element-matrix product flags no element");
        y.copy_from_slice(&self.scatter.out_host[..self.n_dofs]);
    }
}

impl DeviceOperator for DeviceElementMatrices {
    fn input(&self) -> &wgpu::Buffer {
        &self.v
    }

    fn output(&self) -> &wgpu::Buffer {
        &self.scatter.out
    }

    fn record_product(&self, encoder: &mut wgpu::CommandEncoder) {
        self.scatter
            .record_cleared(&self.gpu, encoder, &self.pipeline, &self.state);
    }
}
