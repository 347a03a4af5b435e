//! The preconditioner's tangent products in f32 (`Backend::apply_preconditioner_tangent`, and
//! the device V-cycle's smoothers and residuals): the mechanics module narrowed to f32
//! (`shaders::mechanics_source_f32`) over f32 copies of its inputs, the product widened back
//! into the f64 output. The CPU backend's twin applies its kept element tangents rounded to
//! f32 in the same places; a smoother needs no more than f32's digits, and a product in f32
//! moves half the bytes and runs on twice the lanes. CG's own products stay in f64, so the
//! solution is not touched, only the preconditioner's quality, within about 1e-6.

use super::device::{Gpu, GpuUnavailable};
use super::dispatch::{
    Scatter, bind_in_order, group_layout, pipeline, pipeline_layout, shader_module, storage_entry,
    uniform_entry,
};
use super::shaders::{self, MECHANICS_ENTRY_POINTS};

/// Threads per workgroup of the copies (`WORKGROUP` in `shaders/precision.wgsl`).
const COPY_WORKGROUP: u32 = 256;

/// The f64 kernels' state bindings (`GpuBackend::with_variant`), by number.
const COORDS: usize = 1;
const ELEMENTS: usize = 2;
const NORMALS: usize = 3;
const STRETCH: usize = 4;
const U: usize = 5;
const V: usize = 6;
const OUT: usize = 7;
const COLOUR_ELEMENTS: usize = 8;
const STATUS: usize = 9;
const DN_DXI: usize = 10;

/// The lengths of the state's arrays: 3 per node (coordinates, u, v, the product) and per
/// quadrature point (normals; the stretch has one), 3 per shape gradient at each point.
pub struct Lengths {
    pub dofs: usize,
    pub qps: usize,
    pub shape_gradients: usize,
}

pub struct RoundedProduct {
    product: wgpu::ComputePipeline,
    state: wgpu::BindGroup,
    out: wgpu::Buffer,
    round: wgpu::ComputePipeline,
    widen: wgpu::ComputePipeline,
    /// The copies rounded in before each product (u, v, stretch), and the one widened out:
    /// their bind groups and lengths.
    inputs: [(wgpu::BindGroup, u32); 3],
    output: (wgpu::BindGroup, u32),
}

impl RoundedProduct {
    /// The f32 tangent product of the variant `constants` over the f64 kernels' `state`
    /// buffers (in binding order) and `material` (λ, μ), bound with their state layout and
    /// element ranges (`layouts`). The coordinates, normals and shape gradients are rounded
    /// here, once.
    pub fn new(
        gpu: &Gpu,
        (state, material): (&[wgpu::Buffer], [f64; 2]),
        len: &Lengths,
        (state_layout, range_layout): (&wgpu::BindGroupLayout, &wgpu::BindGroupLayout),
        constants: &[(&str, f64)],
    ) -> Result<Self, GpuUnavailable> {
        let material = [material[0] as f32, material[1] as f32, 0.0, 0.0];
        let material = gpu.uniform("material f32", &material);
        let zeros =
            |label: &str, n: usize, writable: bool| gpu.storage(label, &vec![0.0f32; n], writable);
        let coords = zeros("coords f32", len.dofs, false)?;
        let normals = zeros("normals f32", 3 * len.qps, false)?;
        let dn_dxi = zeros("dn_dxi f32", len.shape_gradients, false)?;
        let stretch = zeros("stretch f32", len.qps, false)?;
        let u = zeros("u f32", len.dofs, false)?;
        let v = zeros("v f32", len.dofs, false)?;
        let out = zeros("out f32", len.dofs, true)?;
        // In the f64 kernels' binding order.
        let bound = [
            &material,
            &coords,
            &state[ELEMENTS],
            &normals,
            &stretch,
            &u,
            &v,
            &out,
            &state[COLOUR_ELEMENTS],
            &state[STATUS],
            &dn_dxi,
        ];
        let bound_state = bind_in_order(gpu, "mechanics state f32", state_layout, &bound);
        let module = shader_module(
            gpu,
            "mechanics kernels f32",
            &shaders::mechanics_source_f32(),
        );
        let layout = pipeline_layout(gpu, "mechanics f32", &[state_layout, range_layout]);
        let product = pipeline(gpu, &layout, &module, MECHANICS_ENTRY_POINTS[1], constants);

        let copy_layout = group_layout(
            gpu,
            "precision copy",
            &[
                storage_entry(0, false),
                storage_entry(1, false),
                uniform_entry(2),
            ],
        );
        let copy_module = shader_module(gpu, "precision copies", shaders::PRECISION);
        let copy_pipeline_layout = pipeline_layout(gpu, "precision copies", &[&copy_layout]);
        let round = pipeline(
            gpu,
            &copy_pipeline_layout,
            &copy_module,
            "round_to_f32",
            &[],
        );
        let widen = pipeline(
            gpu,
            &copy_pipeline_layout,
            &copy_module,
            "widen_to_f64",
            &[],
        );
        let copy = |wide: &wgpu::Buffer, narrow: &wgpu::Buffer, n: usize| {
            let length = gpu.uniform("precision copy length", &[n as u32, 0, 0, 0]);
            let group = bind_in_order(
                gpu,
                "precision copy",
                &copy_layout,
                &[wide, narrow, &length],
            );
            (group, n as u32)
        };
        let once = [
            copy(&state[COORDS], &coords, len.dofs),
            copy(&state[NORMALS], &normals, 3 * len.qps),
            copy(&state[DN_DXI], &dn_dxi, len.shape_gradients),
        ];
        let rounded = RoundedProduct {
            inputs: [
                copy(&state[U], &u, len.dofs),
                copy(&state[V], &v, len.dofs),
                copy(&state[STRETCH], &stretch, len.qps),
            ],
            output: copy(&state[OUT], &out, len.dofs),
            product,
            state: bound_state,
            out,
            round,
            widen,
        };
        let mut encoder = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor::default());
            pass.set_pipeline(&rounded.round);
            rounded.copies(gpu, &mut pass, &once.iter().collect::<Vec<_>>());
        }
        gpu.queue.submit([encoder.finish()]);
        Ok(rounded)
    }

    /// Records the dispatches of copies whose pipeline is set.
    fn copies(&self, gpu: &Gpu, pass: &mut wgpu::ComputePass, groups: &[&(wgpu::BindGroup, u32)]) {
        for (group, n) in groups {
            let (x, y) = gpu.workgroups(*n, COPY_WORKGROUP);
            pass.set_bind_group(0, group, &[]);
            pass.dispatch_workgroups(x, y, 1);
        }
    }

    /// Records the product at the device's u and growth stretch, of its v, into the f64
    /// output's first `dofs` entries, colour by colour over `scatter`'s elements (or focus).
    pub fn record(&self, gpu: &Gpu, encoder: &mut wgpu::CommandEncoder, scatter: &Scatter) {
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor::default());
            pass.set_pipeline(&self.round);
            self.copies(gpu, &mut pass, &self.inputs.iter().collect::<Vec<_>>());
        }
        encoder.clear_buffer(&self.out, 0, None);
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor::default());
        scatter.record(gpu, &mut pass, &self.product, &self.state, true);
        pass.set_pipeline(&self.widen);
        self.copies(gpu, &mut pass, &[&self.output]);
    }
}
