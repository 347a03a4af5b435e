//! Colour-by-colour dispatch of element kernels: one thread per element, elements of one colour
//! share no node, so each kernel adds its element's result straight into the nodal output and
//! the sums are taken in colour order — no atomics, the same result on every run. Also the
//! `status` word in which a kernel reports the lowest-numbered inverted element, the
//! read-back of the output, and the wgpu set-up every kernel shares (bind-group and pipeline
//! layouts, shader modules, pipelines).

use super::device::{Gpu, GpuUnavailable};

/// Threads per workgroup of every element kernel (`WORKGROUP` in the shaders).
pub const WORKGROUP: u32 = 64;
pub const NO_ELEMENT: u32 = u32::MAX;

/// The output, status and element-range bindings every element kernel shares.
pub struct Scatter {
    pub range_layout: wgpu::BindGroupLayout,
    /// One bind group per colour with its (start, count) in `colour_elements`.
    colours: Vec<(wgpu::BindGroup, u32)>,
    /// The colours of a focus (`Backend::focus`), whose elements follow the mesh's in
    /// `colour_elements`: while set, colour-by-colour dispatches run over them alone.
    focus: Option<Vec<(wgpu::BindGroup, u32)>>,
    n_elements: usize,
    /// Every element of the mesh (the colours one after another), for kernels that write one
    /// value per element.
    all: (wgpu::BindGroup, u32),
    /// Every element of a focus, the same way: while set, per-element dispatches run over it.
    focus_all: Option<(wgpu::BindGroup, u32)>,
    pub colour_elements: wgpu::Buffer,
    pub out: wgpu::Buffer,
    pub status: wgpu::Buffer,
    out_readback: wgpu::Buffer,
    status_readback: wgpu::Buffer,
    /// The last result read back.
    pub out_host: Vec<f64>,
}

pub fn storage_entry(binding: u32, read_only: bool) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Storage { read_only },
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

pub fn uniform_entry(binding: u32) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

/// A bind-group layout of `entries`.
pub fn group_layout(
    gpu: &Gpu,
    label: &str,
    entries: &[wgpu::BindGroupLayoutEntry],
) -> wgpu::BindGroupLayout {
    gpu.device
        .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some(label),
            entries,
        })
}

/// The shader module of the WGSL `source`.
pub fn shader_module(gpu: &Gpu, label: &str, source: &str) -> wgpu::ShaderModule {
    gpu.device
        .create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(label),
            source: wgpu::ShaderSource::Wgsl(source.into()),
        })
}

/// A pipeline layout of the bind groups `groups` at 0, 1, 2, … (no immediates).
pub fn pipeline_layout(
    gpu: &Gpu,
    label: &str,
    groups: &[&wgpu::BindGroupLayout],
) -> wgpu::PipelineLayout {
    let groups: Vec<Option<&wgpu::BindGroupLayout>> = groups.iter().copied().map(Some).collect();
    gpu.device
        .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(label),
            bind_group_layouts: &groups,
            immediate_size: 0,
        })
}

/// A bind group over `buffers`, bound at 0, 1, 2, … in order.
pub fn bind_in_order(
    gpu: &Gpu,
    label: &str,
    layout: &wgpu::BindGroupLayout,
    buffers: &[&wgpu::Buffer],
) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry> = buffers
        .iter()
        .enumerate()
        .map(|(i, b)| wgpu::BindGroupEntry {
            binding: i as u32,
            resource: b.as_entire_binding(),
        })
        .collect();
    gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(label),
        layout,
        entries: &entries,
    })
}

impl Scatter {
    /// For a mesh of `n_elements` coloured as `colours`, with room for `out_len` results.
    pub fn new(
        gpu: &Gpu,
        colours: &[Vec<u32>],
        n_elements: usize,
        out_len: usize,
    ) -> Result<Self, GpuUnavailable> {
        let range_layout = group_layout(gpu, "element range", &[uniform_entry(0)]);
        let all = (
            range_group(gpu, &range_layout, 0, n_elements as u32),
            n_elements as u32,
        );
        // Room after the mesh's elements for a focus's.
        let mut list: Vec<u32> = colours.iter().flatten().copied().collect();
        list.resize(2 * n_elements, 0);
        Ok(Scatter {
            colours: colour_groups(gpu, &range_layout, colours, 0),
            focus: None,
            n_elements,
            all,
            focus_all: None,
            colour_elements: gpu.storage("colour_elements", &list, false)?,
            out: gpu.storage("out", &vec![0.0f64; out_len], true)?,
            status: gpu.storage("status", &[NO_ELEMENT, 0], true)?,
            out_readback: gpu.readback("out readback", (8 * out_len) as u64),
            status_readback: gpu.readback("status readback", 8),
            out_host: vec![0.0; out_len],
            range_layout,
        })
    }

    /// Runs the colour-by-colour dispatches that follow over `colours` (each a subset of the
    /// mesh's colour of that place), or over the mesh's again with none.
    pub fn focus(&mut self, gpu: &Gpu, colours: Option<&[Vec<u32>]>) {
        let offset = self.n_elements as u32;
        self.focus = colours.map(|colours| {
            let list: Vec<u32> = colours.iter().flatten().copied().collect();
            if !list.is_empty() {
                gpu.write(&self.colour_elements, 4 * offset as u64, &list);
            }
            colour_groups(gpu, &self.range_layout, colours, offset)
        });
        self.focus_all = colours.map(|colours| {
            let count = colours.iter().map(Vec::len).sum::<usize>() as u32;
            (range_group(gpu, &self.range_layout, offset, count), count)
        });
    }

    /// Records the dispatches of `pipeline`: colour by colour, or once over all elements (the
    /// focus's, where one is set).
    pub fn record(
        &self,
        gpu: &Gpu,
        pass: &mut wgpu::ComputePass,
        pipeline: &wgpu::ComputePipeline,
        state: &wgpu::BindGroup,
        by_colour: bool,
    ) {
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, state, &[]);
        let ranges: Vec<(&wgpu::BindGroup, u32)> = if by_colour {
            let colours = self.focus.as_ref().unwrap_or(&self.colours);
            colours.iter().map(|(g, c)| (g, *c)).collect()
        } else {
            let (group, count) = self.focus_all.as_ref().unwrap_or(&self.all);
            vec![(group, *count)]
        };
        for (group, count) in ranges.into_iter().filter(|(_, count)| *count > 0) {
            let (x, y) = gpu.workgroups(count, WORKGROUP);
            pass.set_bind_group(1, group, &[]);
            pass.dispatch_workgroups(x, y, 1);
        }
    }

    /// Records, into an encoder, clearing the output and then the kernel colour by colour (the
    /// product of a device-side Krylov operator).
    pub fn record_cleared(
        &self,
        gpu: &Gpu,
        encoder: &mut wgpu::CommandEncoder,
        pipeline: &wgpu::ComputePipeline,
        state: &wgpu::BindGroup,
    ) {
        encoder.clear_buffer(&self.out, 0, None);
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: None,
            timestamp_writes: None,
        });
        self.record(gpu, &mut pass, pipeline, state, true);
    }

    /// Clears the output, runs the kernel and reads the first `len` values into `out_host`
    /// (none: the output stays on the device for the next kernel); Err(element) where the
    /// kernel flagged an inverted element.
    pub fn launch(
        &mut self,
        gpu: &Gpu,
        pipeline: &wgpu::ComputePipeline,
        state: &wgpu::BindGroup,
        by_colour: bool,
        len: usize,
    ) -> Result<(), usize> {
        gpu.write(&self.status, 0, &[NO_ELEMENT, 0]);
        let mut encoder = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        encoder.clear_buffer(&self.out, 0, None);
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: None,
                timestamp_writes: None,
            });
            self.record(gpu, &mut pass, pipeline, state, by_colour);
        }
        if len > 0 {
            encoder.copy_buffer_to_buffer(&self.out, 0, &self.out_readback, 0, (8 * len) as u64);
        }
        encoder.copy_buffer_to_buffer(&self.status, 0, &self.status_readback, 0, 8);
        gpu.queue.submit([encoder.finish()]);
        let mut status = [0u32; 2];
        gpu.read(&self.status_readback, &mut status);
        if status[0] != NO_ELEMENT {
            return Err(status[0] as usize);
        }
        if len > 0 {
            gpu.read(&self.out_readback, &mut self.out_host[..len]);
        }
        Ok(())
    }

    /// Submits `encoder` with a copy of the output's first `len` values after its work, and
    /// reads them into `out_host`.
    pub fn read_out(&mut self, gpu: &Gpu, mut encoder: wgpu::CommandEncoder, len: usize) {
        encoder.copy_buffer_to_buffer(&self.out, 0, &self.out_readback, 0, (8 * len) as u64);
        gpu.queue.submit([encoder.finish()]);
        gpu.read(&self.out_readback, &mut self.out_host[..len]);
    }

    /// Seconds per application of the kernel on the device alone: `repeats` applications in
    /// one submission, no transfers.
    pub fn time(
        &self,
        gpu: &Gpu,
        pipeline: &wgpu::ComputePipeline,
        state: &wgpu::BindGroup,
        by_colour: bool,
        repeats: usize,
    ) -> f64 {
        let mut encoder = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        for _ in 0..repeats {
            encoder.clear_buffer(&self.out, 0, None);
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: None,
                timestamp_writes: None,
            });
            self.record(gpu, &mut pass, pipeline, state, by_colour);
        }
        let start = std::time::Instant::now();
        gpu.queue.submit([encoder.finish()]);
        gpu.device
            .poll(wgpu::PollType::wait_indefinitely())
            .expect("the GPU queue did not finish");
        start.elapsed().as_secs_f64() / repeats as f64
    }
}

/// The bind group of the element range (start, count) in `colour_elements`.
fn range_group(
    gpu: &Gpu,
    layout: &wgpu::BindGroupLayout,
    start: u32,
    count: u32,
) -> wgpu::BindGroup {
    let buffer = gpu.uniform("element range", &[start, count, 0, 0]);
    bind_in_order(gpu, "element range", layout, &[&buffer])
}

/// Range bind groups of `colours` laid out one after another from `start` in `colour_elements`.
fn colour_groups(
    gpu: &Gpu,
    layout: &wgpu::BindGroupLayout,
    colours: &[Vec<u32>],
    mut start: u32,
) -> Vec<(wgpu::BindGroup, u32)> {
    colours
        .iter()
        .map(|c| {
            let count = c.len() as u32;
            let group = range_group(gpu, layout, start, count);
            start += count;
            (group, count)
        })
        .collect()
}

/// A compute pipeline for `entry` of `module` with its override constants.
pub fn pipeline(
    gpu: &Gpu,
    layout: &wgpu::PipelineLayout,
    module: &wgpu::ShaderModule,
    entry: &str,
    constants: &[(&str, f64)],
) -> wgpu::ComputePipeline {
    gpu.device
        .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(entry),
            layout: Some(layout),
            module,
            entry_point: Some(entry),
            compilation_options: wgpu::PipelineCompilationOptions {
                constants,
                zero_initialize_workgroup_memory: false,
            },
            cache: None,
        })
}
