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

/// What the f32 product reads besides its f32 copies: the f64 buffers it rounds from before
/// each product (u, v, the growth stretch) and widens into after (the product's output), the
/// integer buffers it shares with the f64 kernels, and the static inputs it rounds once.
pub struct Sources<'a> {
    pub material: [f64; 2],
    pub coords: &'a [f64],
    pub normals: &'a [f64],
    pub dn_dxi: &'a [f64],
    pub elements: &'a wgpu::Buffer,
    pub colour_elements: &'a wgpu::Buffer,
    pub status: &'a wgpu::Buffer,
    pub u: &'a wgpu::Buffer,
    pub v: &'a wgpu::Buffer,
    pub stretch: &'a wgpu::Buffer,
    pub out: &'a wgpu::Buffer,
    /// Entries of u, v and the product (3 per node), and of the stretch (one per quadrature
    /// point).
    pub dofs: usize,
    pub qps: usize,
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
    /// The f32 tangent product of the variant `constants`, bound with the f64 kernels' state
    /// layout (`state_layout`) and element ranges (`range_layout`).
    pub fn new(
        gpu: &Gpu,
        s: &Sources,
        (state_layout, range_layout): (&wgpu::BindGroupLayout, &wgpu::BindGroupLayout),
        constants: &[(&str, f64)],
    ) -> Result<Self, GpuUnavailable> {
        let narrow = |x: &[f64]| -> Vec<f32> { x.iter().map(|&v| v as f32).collect() };
        let material = [s.material[0] as f32, s.material[1] as f32, 0.0, 0.0];
        let material = gpu.uniform("material f32", &material);
        let coords = gpu.storage("coords f32", &narrow(s.coords), false)?;
        let normals = gpu.storage("normals f32", &narrow(s.normals), false)?;
        let dn_dxi = gpu.storage("dn_dxi f32", &narrow(s.dn_dxi), false)?;
        let zeros = |n: usize| vec![0.0f32; n];
        let stretch = gpu.storage("stretch f32", &zeros(s.qps), false)?;
        let u = gpu.storage("u f32", &zeros(s.dofs), false)?;
        let v = gpu.storage("v f32", &zeros(s.dofs), false)?;
        let out = gpu.storage("out f32", &zeros(s.dofs), true)?;
        // In the f64 kernels' binding order (`GpuBackend::with_variant`).
        let state = bind_in_order(
            gpu,
            "mechanics state f32",
            state_layout,
            &[
                &material,
                &coords,
                s.elements,
                &normals,
                &stretch,
                &u,
                &v,
                &out,
                s.colour_elements,
                s.status,
                &dn_dxi,
            ],
        );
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
        Ok(RoundedProduct {
            inputs: [
                copy(s.u, &u, s.dofs),
                copy(s.v, &v, s.dofs),
                copy(s.stretch, &stretch, s.qps),
            ],
            output: copy(s.out, &out, s.dofs),
            product,
            state,
            out,
            round,
            widen,
        })
    }

    /// Records the product at the device's u and growth stretch, of its v, into the f64
    /// output's first `dofs` entries, colour by colour over `scatter`'s elements (or focus).
    pub fn record(&self, gpu: &Gpu, encoder: &mut wgpu::CommandEncoder, scatter: &Scatter) {
        let copies = |pass: &mut wgpu::ComputePass, groups: &[&(wgpu::BindGroup, u32)]| {
            for (group, n) in groups {
                let (x, y) = gpu.workgroups(*n, COPY_WORKGROUP);
                pass.set_bind_group(0, group, &[]);
                pass.dispatch_workgroups(x, y, 1);
            }
        };
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor::default());
            pass.set_pipeline(&self.round);
            copies(&mut pass, &self.inputs.iter().collect::<Vec<_>>());
        }
        encoder.clear_buffer(&self.out, 0, None);
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor::default());
        scatter.record(gpu, &mut pass, &self.product, &self.state, true);
        pass.set_pipeline(&self.widen);
        copies(&mut pass, &[&self.output]);
    }
}
