//! The compute device: adapter discovery (`sulcus info`), selection (`--backend gpu|auto`,
//! `SULCUS_ADAPTER`), the features and limits requested, and buffer helpers.

use std::fmt;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use wgpu::util::DeviceExt;

/// What `sulcus info` prints of one adapter, and what selection looks at.
#[derive(Clone, Debug)]
pub struct AdapterSummary {
    pub name: String,
    pub backend: String,
    pub device_type: String,
    pub driver: String,
    pub f64: bool,
    /// The largest storage binding, bytes (lavapipe: 128 MiB).
    pub max_storage_binding: u64,
    pub max_buffer: u64,
    pub max_storage_buffers_per_stage: u32,
    pub max_workgroups_per_dimension: u32,
}

impl AdapterSummary {
    /// A software rasteriser on the host's cores (lavapipe).
    pub fn is_software(&self) -> bool {
        self.device_type == format!("{:?}", wgpu::DeviceType::Cpu)
    }
}

impl fmt::Display for AdapterSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} ({}, {}; driver {}): f64 {}, storage binding ≤ {} MiB, buffer ≤ {} MiB, {} storage buffers per stage, {} workgroups per dimension",
            self.name,
            self.backend,
            self.device_type,
            if self.driver.is_empty() {
                "?"
            } else {
                &self.driver
            },
            if self.f64 { "yes" } else { "no" },
            self.max_storage_binding >> 20,
            self.max_buffer >> 20,
            self.max_storage_buffers_per_stage,
            self.max_workgroups_per_dimension,
        )
    }
}

/// Why no device could be opened; a message for the user (exit status 2 for `--backend gpu`).
#[derive(Clone, Debug, PartialEq)]
pub struct GpuUnavailable(pub String);

impl fmt::Display for GpuUnavailable {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

const SOFTWARE_HINT: &str = "for the software Vulkan adapter (lavapipe) on Debian or Ubuntu: apt-get install mesa-vulkan-drivers libvulkan1";

/// Storage buffers a kernel binds at once: the transport kernels bind thirteen (the mechanics
/// kernels ten, the Galerkin pass eleven). Every f64 adapter seen has 32 or more (lavapipe 32).
pub const STORAGE_BUFFERS_NEEDED: u32 = 13;

/// An open device with its queue (clones share them, and the count of what crossed the bus).
#[derive(Clone)]
pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub summary: AdapterSummary,
    pub limits: wgpu::Limits,
    traffic: Arc<Counters>,
}

#[derive(Default)]
struct Counters {
    uploaded: AtomicU64,
    read_back: AtomicU64,
}

/// Bytes moved between host and device since the device was opened: on a discrete GPU they
/// cross the bus, and at paper resolution (n = 64) a full vector is 8.3 MB.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Traffic {
    /// Written by the host: buffer contents at creation and queue writes.
    pub uploaded: u64,
    /// Read back by the host.
    pub read_back: u64,
}

pub(crate) fn instance() -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    // GL has no f64; Vulkan, Metal and DX12 are the compute backends (WGPU_BACKEND overrides).
    if std::env::var_os("WGPU_BACKEND").is_none() {
        desc.backends = wgpu::Backends::PRIMARY;
    }
    wgpu::Instance::new(desc)
}

fn summarise(adapter: &wgpu::Adapter) -> AdapterSummary {
    let info = adapter.get_info();
    let limits = adapter.limits();
    AdapterSummary {
        name: info.name,
        backend: format!("{:?}", info.backend),
        device_type: format!("{:?}", info.device_type),
        driver: [info.driver, info.driver_info]
            .into_iter()
            .filter(|s| !s.is_empty())
            .collect::<Vec<_>>()
            .join(" "),
        f64: adapter.features().contains(wgpu::Features::SHADER_F64),
        max_storage_binding: limits.max_storage_buffer_binding_size,
        max_buffer: limits.max_buffer_size,
        max_storage_buffers_per_stage: limits.max_storage_buffers_per_shader_stage,
        max_workgroups_per_dimension: limits.max_compute_workgroups_per_dimension,
    }
}

/// Every adapter wgpu finds, in its order.
pub fn adapters() -> Vec<AdapterSummary> {
    pollster::block_on(instance().enumerate_adapters(wgpu::Backends::all()))
        .iter()
        .map(summarise)
        .collect()
}

fn preference(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    }
}

impl Gpu {
    /// Opens the best usable adapter: f64 and enough storage buffers, the name containing
    /// `SULCUS_ADAPTER` (case-insensitive) where that is set, discrete before integrated before
    /// software.
    pub fn open() -> Result<Gpu, GpuUnavailable> {
        Self::open_with(true)
    }

    /// As `open`, for `--backend auto`: a software adapter (lavapipe runs on the same cores as
    /// the CPU backend, and slower) only where `SULCUS_ADAPTER` names it.
    pub fn open_hardware() -> Result<Gpu, GpuUnavailable> {
        Self::open_with(std::env::var_os("SULCUS_ADAPTER").is_some())
    }

    fn open_with(allow_software: bool) -> Result<Gpu, GpuUnavailable> {
        let wanted = std::env::var("SULCUS_ADAPTER")
            .ok()
            .filter(|s| !s.is_empty());
        let instance = instance();
        let all = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
        if all.is_empty() {
            return Err(GpuUnavailable(format!(
                "no GPU adapter found (Vulkan, Metal or DX12); {SOFTWARE_HINT}"
            )));
        }
        let listing = || {
            all.iter()
                .map(|a| format!("  {}", summarise(a)))
                .collect::<Vec<_>>()
                .join("\n")
        };
        let mut usable: Vec<&wgpu::Adapter> = all
            .iter()
            .filter(|a| {
                let s = summarise(a);
                s.f64
                    && (allow_software || a.get_info().device_type != wgpu::DeviceType::Cpu)
                    && s.max_storage_buffers_per_stage >= STORAGE_BUFFERS_NEEDED
                    && wanted
                        .as_ref()
                        .is_none_or(|w| s.name.to_lowercase().contains(&w.to_lowercase()))
            })
            .collect();
        usable.sort_by_key(|a| preference(a.get_info().device_type));
        let Some(adapter) = usable.first() else {
            let software = all.iter().find(|a| {
                let s = summarise(a);
                s.f64 && s.max_storage_buffers_per_stage >= STORAGE_BUFFERS_NEEDED
            });
            let why = match (&wanted, software) {
                (Some(w), _) => {
                    format!("no adapter with f64 (SHADER_F64) matches SULCUS_ADAPTER={w:?}")
                }
                // Only a software adapter would do, and `auto` leaves those out.
                (None, Some(a)) => format!(
                    "only the software adapter {} has f64 shaders; auto uses it where SULCUS_ADAPTER names it, --backend gpu always",
                    summarise(a).name
                ),
                (None, None) => format!(
                    "no adapter has f64 shaders (SHADER_F64) and ≥ {STORAGE_BUFFERS_NEEDED} storage buffers per stage"
                ),
            };
            return Err(GpuUnavailable(format!(
                "{why}\nadapters found:\n{}\n{SOFTWARE_HINT}",
                listing()
            )));
        };
        let summary = summarise(adapter);
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("sulcus"),
            required_features: wgpu::Features::SHADER_F64,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| GpuUnavailable(format!("{}: cannot open the device: {e}", summary.name)))?;
        Ok(Gpu {
            device,
            queue,
            summary,
            limits,
            traffic: Arc::default(),
        })
    }

    /// What crossed between host and device so far, on this device and its clones.
    pub fn traffic(&self) -> Traffic {
        Traffic {
            uploaded: self.traffic.uploaded.load(Ordering::Relaxed),
            read_back: self.traffic.read_back.load(Ordering::Relaxed),
        }
    }

    /// A command encoder on this device.
    pub fn encoder(&self) -> wgpu::CommandEncoder {
        (self.device).create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None })
    }

    /// `data` into `buffer` at `offset` bytes, through the queue (before the next submission).
    pub fn write<T: bytemuck::Pod>(&self, buffer: &wgpu::Buffer, offset: u64, data: &[T]) {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        (self.traffic.uploaded).fetch_add(bytes.len() as u64, Ordering::Relaxed);
        self.queue.write_buffer(buffer, offset, bytes);
    }

    /// A storage buffer holding `data`, checked against the binding limit.
    pub fn storage<T: bytemuck::Pod>(
        &self,
        label: &str,
        data: &[T],
        writable: bool,
    ) -> Result<wgpu::Buffer, GpuUnavailable> {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        self.check_binding(label, bytes.len() as u64)?;
        (self.traffic.uploaded).fetch_add(bytes.len() as u64, Ordering::Relaxed);
        let mut usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
        if writable {
            usage |= wgpu::BufferUsages::COPY_SRC;
        }
        // A zero-sized binding is invalid: pad empty arrays to one element.
        let padded = [0u8; 8];
        Ok(self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: if bytes.is_empty() { &padded } else { bytes },
                usage,
            }))
    }

    /// A storage buffer of `len` f64 zeros for the kernels to fill (nothing crosses the bus),
    /// checked against the binding limit.
    pub fn zeroed(&self, label: &str, len: usize) -> Result<wgpu::Buffer, GpuUnavailable> {
        let bytes = (8 * len.max(1)) as u64;
        self.check_binding(label, bytes)?;
        Ok(self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: bytes,
            usage: wgpu::BufferUsages::STORAGE,
            mapped_at_creation: false,
        }))
    }

    pub fn uniform<T: bytemuck::Pod>(&self, label: &str, value: &T) -> wgpu::Buffer {
        let bytes = std::mem::size_of::<T>() as u64;
        (self.traffic.uploaded).fetch_add(bytes, Ordering::Relaxed);
        self.device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: bytemuck::bytes_of(value),
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            })
    }

    /// A host-readable buffer of `bytes`.
    pub fn readback(&self, label: &str, bytes: u64) -> wgpu::Buffer {
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: bytes.max(8),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    /// Arrays beyond one binding would have to be split; until the kernels do, such a mesh is
    /// refused with the numbers.
    fn check_binding(&self, label: &str, bytes: u64) -> Result<(), GpuUnavailable> {
        let limit = self.limits.max_storage_buffer_binding_size;
        if bytes > limit {
            return Err(GpuUnavailable(format!(
                "{}: the array `{label}` needs {}, beyond this adapter's storage binding limit of {}; use a smaller mesh or --backend cpu",
                self.summary.name,
                mebibytes(bytes),
                mebibytes(limit)
            )));
        }
        Ok(())
    }

    /// Waits for the queue and copies `buffer` (MAP_READ) into `out`.
    pub fn read<T: bytemuck::Pod>(&self, buffer: &wgpu::Buffer, out: &mut [T]) {
        let bytes = std::mem::size_of_val(out) as u64;
        (self.traffic.read_back).fetch_add(bytes, Ordering::Relaxed);
        let slice = buffer.slice(..bytes);
        slice.map_async(wgpu::MapMode::Read, |r| {
            r.expect("mapping a readback buffer failed");
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .expect("the GPU queue did not finish");
        {
            let view = slice
                .get_mapped_range()
                .expect("readback buffer not mapped");
            out.copy_from_slice(bytemuck::cast_slice(&view));
        }
        buffer.unmap();
    }

    /// Workgroup counts covering `threads` threads at `workgroup` per group, 2D where one
    /// dimension is not enough (kernels index gid.x + gid.y · nwg.x · workgroup).
    pub fn workgroups(&self, threads: u32, workgroup: u32) -> (u32, u32) {
        let groups = threads.div_ceil(workgroup).max(1);
        let max = self.limits.max_compute_workgroups_per_dimension;
        if groups <= max {
            (groups, 1)
        } else {
            (max, groups.div_ceil(max))
        }
    }
}

/// `bytes` in MiB, to a tenth.
fn mebibytes(bytes: u64) -> String {
    format!("{:.1} MiB", bytes as f64 / (1u64 << 20) as f64)
}
