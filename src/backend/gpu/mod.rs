//! The GPU backend: the mechanics element kernels of `shaders/` (Q1 and F-bar) on a wgpu device.
//! The mesh, the growth normals and the reference shape-function gradients live on the device;
//! each trait call uploads the state, runs one kernel per element colour and reads back the
//! result, and `device_krylov` runs a whole CG or GMRES solve there (`krylov`), reading back
//! only scalars per iteration. Multigrid's first Galerkin level is formed on the device too
//! (`galerkin`; on hardware adapters, for Q1) and read back to the host, which forms the
//! coarser ones from it; otherwise the host forms the first as well, from the Rust twins of
//! the kernels.

pub mod device;
pub mod dispatch;
pub mod element_matrix;
pub mod galerkin;
pub mod multigrid;
pub mod nodal_inverse;
pub mod rounded;
pub mod shaders;
pub mod space;
pub mod sparse_rows;
pub mod transfer;
pub mod transport;

use super::cpu::kernels::{self, ElementData};
use super::cpu::nodal_vectors;
use super::{Backend, DeviceSolve, ExtraTangent, MechanicsProblem, SparseMatrix, StateError};
use crate::fem::dofs::{DIM, DofMap};
use crate::fem::galerkin as host_galerkin;
use crate::fem::hex::{self, NODES, QPS};
use crate::linalg::KrylovMethod;
use crate::linalg::KrylovOutcome;
use crate::linalg::VectorSpace;
use crate::linalg::cg::Cg;
use crate::linalg::chebyshev::{Chebyshev, ChebyshevPreconditioner};
use crate::linalg::gmres::{Gmres, Orthogonalisation, RESTART};
use crate::linalg::space::norm;
use crate::linalg::vcycle::VCyclePreconditioner;
use crate::mesh::Mesh;
use crate::mesh::hierarchy::Transfer;
use crate::physics::growth::TangentialGrowth;
use crate::physics::mechanics::elastic_state;
pub use device::{Gpu, GpuUnavailable};
use dispatch::{
    Scatter, bind_in_order, group_layout, pipeline_layout, shader_module, storage_entry,
    uniform_entry,
};
use galerkin::DeviceGalerkin;
use multigrid::DeviceMultigrid;
use nodal_inverse::{NodalInverseKernel, block_additions};
use rounded::RoundedProduct;
use shaders::{MECHANICS_ENTRY_POINTS, MechanicsVariant};
use space::{DeviceOperator, DeviceSpace, ElementOperator, Jacobi};
use sparse_rows::{SparseRows, SparseRowsKernel, WithTerms};

/// The device sparse terms of an `ExtraTangent`, and its entries within the nodal blocks.
#[derive(Default)]
struct ExtraTerms {
    preconditioner: Option<SparseRows>,
    krylov: Option<SparseRows>,
    /// (entry of the nodal blocks, value) for `NodalInverseKernel::invert`.
    blocks: Vec<(u32, f64)>,
}

/// The mechanics kernels, in the order of `MECHANICS_ENTRY_POINTS`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    Residual = 0,
    TangentProduct = 1,
    BlockDiagonal = 2,
    Energy = 3,
}

pub struct GpuBackend {
    problem: MechanicsProblem,
    gpu: Gpu,
    pipelines: Vec<wgpu::ComputePipeline>,
    state: wgpu::BindGroup,
    scatter: Scatter,
    u: wgpu::Buffer,
    v: wgpu::Buffer,
    stretch: wgpu::Buffer,
    /// Host copies: the in-plane stretch, full-length u and v.
    g: Vec<f64>,
    u_full: Vec<f64>,
    v_full: Vec<f64>,
    /// Whether the device's u is `u_full`.
    state_uploaded: bool,
    /// The solves on the device space, made at their first use.
    space_solve: Option<SpaceSolve>,
    /// Whether the device could not hold the multigrid levels: the host runs the V-cycle from
    /// then on (said once).
    multigrid_refused: bool,
    /// The module and the state bindings the Galerkin pass is made from, and the pass onto the
    /// last coarse level asked for (made at its first use; None where the host forms it).
    module: wgpu::ShaderModule,
    constants: [(&'static str, f64); 3],
    galerkin_layout: wgpu::BindGroupLayout,
    galerkin_state: wgpu::BindGroup,
    galerkin: Option<DeviceGalerkin>,
    /// The most coarse elements the pass forms per dispatch.
    galerkin_batch: usize,
    galerkin_on_device: bool,
    masked_solves_on_device: bool,
    /// The kernel of the tangent's terms beyond the elements, made at their first solve.
    sparse_rows: Option<SparseRowsKernel>,
    /// The kernels that form the device solves' (block) Jacobi inverse, made at the first.
    nodal_inverse: Option<NodalInverseKernel>,
    /// The elements of a focus (`Backend::focus`), in increasing order.
    focus: Option<Vec<u32>>,
    /// The state's buffers in binding order and their layout, from which the f32 tangent
    /// product is made; the product, made where the preconditioners use it.
    state_buffers: Vec<wgpu::Buffer>,
    state_layout: wgpu::BindGroupLayout,
    rounded: Option<RoundedProduct>,
    rounded_smoothing: bool,
}

impl GpuBackend {
    /// The mechanics kernels for `problem` on the best adapter (`Gpu::open`), growth compiled in.
    pub fn new(problem: MechanicsProblem) -> Result<Self, GpuUnavailable> {
        Self::new_on(Gpu::open()?, problem)
    }

    /// As `new`, on a device already open.
    pub fn new_on(gpu: Gpu, problem: MechanicsProblem) -> Result<Self, GpuUnavailable> {
        let variant = MechanicsVariant {
            form: problem.form,
            growth: true,
            element: problem.element,
        };
        Self::with_variant(gpu, problem, variant)
    }

    /// Whether the kernels can run `problem` on `gpu`: every array fits one storage binding.
    pub fn supports(gpu: &Gpu, problem: &MechanicsProblem) -> Result<(), GpuUnavailable> {
        let largest = 8 * [
            9 * problem.mesh.n_nodes(),
            problem.mesh.n_elements(),
            3 * problem.n_qps(),
        ]
        .into_iter()
        .max()
        .unwrap_or(0) as u64;
        let limit = gpu.limits.max_storage_buffer_binding_size;
        if largest > limit {
            return Err(GpuUnavailable(format!(
                "{}: this mesh needs {} MiB in one array, beyond the adapter's storage binding limit of {} MiB (arrays are not split yet); use a smaller mesh or --backend cpu",
                gpu.summary.name,
                largest >> 20,
                limit >> 20
            )));
        }
        Ok(())
    }

    pub fn with_variant(
        gpu: Gpu,
        problem: MechanicsProblem,
        variant: MechanicsVariant,
    ) -> Result<Self, GpuUnavailable> {
        Self::supports(&gpu, &problem)?;
        assert_eq!(variant.form, problem.form, "variant of another stress form");
        assert_eq!(
            variant.element, problem.element,
            "variant of another element"
        );
        let mesh = &problem.mesh;
        let n_nodes = mesh.n_nodes();
        let n_elements = mesh.n_elements();
        let coords: Vec<f64> = mesh.nodes.iter().flat_map(|x| x.to_array()).collect();
        let elements: Vec<u32> = mesh.elements.iter().flatten().copied().collect();
        let normals: Vec<f64> = problem.normals.iter().flat_map(|n| n.to_array()).collect();
        let g = vec![1.0; problem.n_qps()];
        let dn_dxi: Vec<f64> = hex::gauss_points()
            .iter()
            .flat_map(|&xi| hex::shape_gradients(xi))
            .flat_map(|d| d.to_array())
            .collect();
        // The block diagonal is the largest result: 9 values per node.
        let out_len = (9 * n_nodes).max(n_elements);
        let scatter = Scatter::new(&gpu, &problem.colours, n_elements, out_len)?;
        let material = [problem.material.lambda, problem.material.mu];
        let material_buf = gpu.uniform("material", &material);
        let coords_buf = gpu.storage("coords", &coords, false)?;
        let elements_buf = gpu.storage("elements", &elements, false)?;
        let normals_buf = gpu.storage("normals", &normals, false)?;
        let stretch = gpu.storage("stretch", &g, false)?;
        let u = gpu.storage("u", &vec![0.0f64; DIM * n_nodes], false)?;
        // Copied from as well: device CG saves p (this buffer) around a Chebyshev preconditioner.
        let v = gpu.storage("v", &vec![0.0f64; DIM * n_nodes], true)?;
        let dn_dxi_buf = gpu.storage("dn_dxi", &dn_dxi, false)?;

        let state_layout = group_layout(
            &gpu,
            "mechanics state",
            &[
                uniform_entry(0),
                storage_entry(1, true),
                storage_entry(2, true),
                storage_entry(3, true),
                storage_entry(4, true),
                storage_entry(5, true),
                storage_entry(6, true),
                storage_entry(7, false),
                storage_entry(8, true),
                storage_entry(9, false),
                storage_entry(10, true),
            ],
        );
        // Bound at 0, 1, 2, … in this order (the Galerkin pass binds some of them by number).
        let state_buffers = [
            &material_buf,
            &coords_buf,
            &elements_buf,
            &normals_buf,
            &stretch,
            &u,
            &v,
            &scatter.out,
            &scatter.colour_elements,
            &scatter.status,
            &dn_dxi_buf,
        ];
        let state = bind_in_order(&gpu, "mechanics state", &state_layout, &state_buffers);
        let state_buffers: Vec<wgpu::Buffer> = state_buffers.into_iter().cloned().collect();
        let module = shader_module(&gpu, "mechanics kernels", &shaders::mechanics_source());
        let layout = pipeline_layout(&gpu, "mechanics", &[&state_layout, &scatter.range_layout]);
        let constants = variant.constants();
        let pipelines = MECHANICS_ENTRY_POINTS
            .iter()
            .map(|entry| dispatch::pipeline(&gpu, &layout, &module, entry, &constants))
            .collect();
        let galerkin_bindings = galerkin::STATE_BINDINGS.map(|b| match b {
            0 => uniform_entry(0),
            9 => storage_entry(9, false),
            b => storage_entry(b, true),
        });
        let galerkin_layout = group_layout(&gpu, "galerkin state", &galerkin_bindings);
        let galerkin_entries = galerkin::STATE_BINDINGS.map(|b| wgpu::BindGroupEntry {
            binding: b,
            resource: state_buffers[b as usize].as_entire_binding(),
        });
        let galerkin_state = gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("galerkin state"),
            layout: &galerkin_layout,
            entries: &galerkin_entries,
        });
        let mut backend = GpuBackend {
            problem,
            pipelines,
            state,
            scatter,
            u,
            v,
            stretch,
            g,
            u_full: vec![0.0; DIM * n_nodes],
            state_uploaded: false,
            v_full: vec![0.0; DIM * n_nodes],
            space_solve: None,
            multigrid_refused: false,
            module,
            constants,
            galerkin_layout,
            galerkin_state,
            galerkin: None,
            galerkin_batch: usize::MAX,
            sparse_rows: None,
            nodal_inverse: None,
            focus: None,
            state_buffers,
            state_layout,
            rounded: None,
            rounded_smoothing: false,
            galerkin_on_device: true,
            masked_solves_on_device: true,
            gpu,
        };
        backend.set_rounded_smoothing(true)?;
        Ok(backend)
    }

    /// Makes the f32 tangent product (`rounded`), where it is not made yet.
    fn make_rounded_product(&mut self) -> Result<(), GpuUnavailable> {
        if self.rounded.is_none() {
            let problem = &self.problem;
            let lengths = rounded::Lengths {
                dofs: DIM * problem.mesh.n_nodes(),
                qps: problem.n_qps(),
                shape_gradients: DIM * NODES * QPS,
            };
            let material = [problem.material.lambda, problem.material.mu];
            self.rounded = Some(RoundedProduct::new(
                &self.gpu,
                (&self.state_buffers, material),
                &lengths,
                (&self.state_layout, &self.scatter.range_layout),
                &self.constants,
            )?);
        }
        Ok(())
    }

    /// `extra`'s preconditioner and Krylov parts on the device over full-length vectors, bound
    /// to the tangent product's input and output; the preconditioner part's entries within one
    /// node are added to that node's block in `blocks` too.
    fn extra_terms(
        &self,
        kernel: &SparseRowsKernel,
        extra: &ExtraTangent,
    ) -> Result<ExtraTerms, GpuUnavailable> {
        let dof_of_free = self.problem.dofs.dof_of_free();
        let full = |entries: &[(u32, u32, f64)]| -> Vec<(u32, u32, f64)> {
            (entries.iter())
                .map(|&(r, c, v)| (dof_of_free[r as usize], dof_of_free[c as usize], v))
                .collect()
        };
        let preconditioner = full(&extra.preconditioner);
        let term = |entries: &[(u32, u32, f64)]| {
            SparseRows::new(&self.gpu, kernel, entries, &self.v, &self.scatter.out)
        };
        Ok(ExtraTerms {
            preconditioner: term(&preconditioner)?,
            krylov: term(&full(&extra.krylov))?,
            blocks: block_additions(&preconditioner),
        })
    }

    /// Forms the Galerkin coarse level in dispatches of at most `elements` coarse elements
    /// (by default as many as one storage binding holds; fewer in tests of the batching).
    pub fn set_galerkin_batch(&mut self, elements: usize) {
        self.galerkin_batch = elements;
        self.galerkin = None;
    }

    /// Whether the Galerkin coarse level is formed on the device (`galerkin`, the default on
    /// every adapter, so that a software adapter runs what a hardware one does) or on the host
    /// (for benchmarks: on lavapipe the host pass, which forms each fine tangent once rather
    /// than once per coarse column, is faster; BENCHMARKS.md).
    pub fn set_galerkin_on_device(&mut self, on: bool) {
        self.galerkin_on_device = on;
    }

    /// Whether `device_krylov` runs masked solves (`DeviceSolve::mask`, the cortex relaxation's
    /// CG; the default on every adapter) or leaves them to the host (for benchmarks: on
    /// lavapipe the device's vector kernels over every dof cost more than the focused product
    /// they serve, 49.7 against 22.2 ms per iteration at n = 24; on a discrete device the host's
    /// CG moves three vectors over the bus at every product).
    pub fn set_masked_solves_on_device(&mut self, on: bool) {
        self.masked_solves_on_device = on;
    }

    /// Whether the preconditioners' tangent products (`apply_preconditioner_tangent`, the
    /// device V-cycle's smoothers and residuals) run in f32 (`rounded`, the default on every
    /// adapter) or in f64 (for comparisons: on lavapipe the f32 kernel is only 1.1× the f64
    /// one; BENCHMARKS.md).
    pub fn set_rounded_smoothing(&mut self, on: bool) -> Result<(), GpuUnavailable> {
        if on {
            self.make_rounded_product()?;
        }
        self.rounded_smoothing = on;
        Ok(())
    }

    /// The device's pass at the state uploaded, where it exists for this element and level.
    fn device_galerkin(
        &mut self,
        coarse: &Mesh,
        transfer: &Transfer,
    ) -> Option<Result<Vec<f64>, StateError>> {
        if !self
            .galerkin
            .as_ref()
            .is_some_and(|pass| pass.is_for(coarse, transfer))
        {
            let kernels = galerkin::MechanicsModule {
                module: &self.module,
                constants: &self.constants,
                state_layout: &self.galerkin_layout,
                range_layout: &self.scatter.range_layout,
            };
            let made = DeviceGalerkin::new(
                &self.gpu,
                &kernels,
                &self.problem,
                (coarse, transfer),
                self.galerkin_batch,
            );
            self.galerkin = match made {
                Some(Ok(pass)) => Some(pass),
                Some(Err(e)) => {
                    crate::say!("note: the Galerkin coarse level is formed on the host: {e}");
                    None
                }
                None => None,
            };
        }
        let pass = self.galerkin.as_ref()?;
        Some(
            pass.run(&self.gpu, &self.galerkin_state, &self.scatter.status)
                .map_err(|element| StateError::Inverted {
                    element,
                    je: self.smallest_je(element),
                }),
        )
    }

    /// The host's pass at the state uploaded: each fine element tangent by the Rust twins of
    /// the kernels (`backend::cpu::kernels`), multiplied out by `fem::galerkin`.
    fn host_galerkin(&self, coarse: &Mesh, transfer: &Transfer) -> Result<Vec<f64>, StateError> {
        let (p, g, u_full) = (&self.problem, &self.g, &self.u_full);
        let c = p.constitutive();
        host_galerkin::coarsen(
            |e| {
                let growth: [TangentialGrowth; QPS] =
                    std::array::from_fn(|q| p.growth_at(QPS * e + q, g[QPS * e + q]));
                let el = ElementData {
                    index: e,
                    points: p.geometry.element(e),
                    growth: &growth,
                    u: nodal_vectors(u_full, &p.mesh.elements[e]),
                };
                kernels::element_tangent(c, &el)
            },
            &p.mesh,
            &p.dofs,
            coarse,
            transfer,
        )
    }

    fn upload(&self, buffer: &wgpu::Buffer, values: &[f64]) {
        self.gpu.write(buffer, 0, values);
    }

    /// Seconds per product by kept element matrices over this mesh (the Galerkin levels'
    /// kernel, `DeviceElementMatrices`) on the device alone, `repeats` in one submission: what
    /// the tangent product would cost if the element tangents were kept, as the CPU backend
    /// keeps them, against `time_kernel(Kernel::TangentProduct, …)`. None where the matrices
    /// exceed one storage binding.
    pub fn time_element_matrix_product(&self, repeats: usize) -> Option<f64> {
        let mesh = &self.problem.mesh;
        let kept =
            element_matrix::DeviceElementMatrices::new(&self.gpu, mesh, &self.problem.colours);
        kept.ok().map(|kept| kept.time_product(repeats))
    }

    /// Seconds per application of `kernel` on the device alone, at the state of the last
    /// call: `repeats` applications in one submission, no transfers (for `sulcus bench`).
    pub fn time_kernel(&self, kernel: Kernel, repeats: usize) -> f64 {
        let pipeline = &self.pipelines[kernel as usize];
        let by_colour = kernel != Kernel::Energy;
        self.scatter
            .time(&self.gpu, pipeline, &self.state, by_colour, repeats)
    }

    /// Seconds per f32 tangent product (`rounded`, its copies in and out included) on the
    /// device alone, `repeats` in one submission (for `sulcus bench`).
    pub fn time_rounded_product(&mut self, repeats: usize) -> Result<f64, GpuUnavailable> {
        self.make_rounded_product()?;
        let rounded = self.rounded.as_ref().expect("made above");
        let mut encoder = self.gpu.encoder();
        for _ in 0..repeats {
            rounded.record(&self.gpu, &mut encoder, &self.scatter);
        }
        let start = std::time::Instant::now();
        self.gpu.queue.submit([encoder.finish()]);
        self.gpu
            .device
            .poll(wgpu::PollType::wait_indefinitely())
            .expect("the GPU queue did not finish");
        Ok(start.elapsed().as_secs_f64() / repeats as f64)
    }

    /// Runs `kernel` and reads the first `len` values of its result into `scatter.out_host`.
    fn launch(&mut self, kernel: Kernel, len: usize) -> Result<(), StateError> {
        let pipeline = &self.pipelines[kernel as usize];
        let by_colour = kernel != Kernel::Energy;
        self.scatter
            .launch(&self.gpu, pipeline, &self.state, by_colour, len)
            .map_err(|element| StateError::Inverted {
                element,
                je: self.smallest_je(element),
            })
    }

    /// min det Fe over the element's quadrature points, by the Rust reference (for messages).
    fn smallest_je(&self, e: usize) -> f64 {
        let nodes = &self.problem.mesh.elements[e];
        self.problem
            .geometry
            .element(e)
            .iter()
            .enumerate()
            .map(|(q, qp)| {
                let h = (0..NODES).fold(glam::DMat3::ZERO, |h, a| {
                    let i = DIM * nodes[a] as usize;
                    let ua = glam::DVec3::from_slice(&self.u_full[i..i + 3]);
                    h + crate::physics::tensor::outer(ua, qp.grad_n[a])
                });
                let growth = self.problem.growth_at(QPS * e + q, self.g[QPS * e + q]);
                match elastic_state(&h, &growth) {
                    Ok(s) => s.je(),
                    Err(inv) => inv.je,
                }
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Uploads the direction of a tangent product (zero at prescribed dofs).
    fn set_direction(&mut self, v: &[f64]) {
        self.v_full.fill(0.0);
        for (f, &dof) in self.problem.dofs.dof_of_free().iter().enumerate() {
            self.v_full[dof as usize] = v[f];
        }
        self.upload(&self.v, &self.v_full);
    }

    /// Uploads u, unless the device holds it already: the products, blocks and energies of a
    /// Newton iteration mostly come at the state just uploaded.
    fn set_state(&mut self, u: &[f64]) {
        let held = self.state_uploaded
            && (self.problem.dofs.dof_of_free().iter())
                .zip(u)
                .all(|(&d, x)| self.u_full[d as usize].to_bits() == x.to_bits());
        if !held {
            self.problem.dofs.expand(u, &mut self.u_full);
            self.upload(&self.u, &self.u_full);
            self.state_uploaded = true;
        }
    }
}

impl GpuBackend {
    /// A free-dof vector over every dof, zero at the prescribed ones.
    fn expand(&self, v: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.u_full.len()];
        for (f, &d) in self.problem.dofs.dof_of_free().iter().enumerate() {
            out[d as usize] = v[f];
        }
        out
    }

    /// The tangent with the solve's terms beyond the elements: the Krylov operator (all of
    /// them) and, where `smoothing`, the one the V-cycle smooths with (the preconditioner's
    /// part, over the f32 product where `set_rounded_smoothing` says so).
    fn with_terms<'a>(
        &'a self,
        terms: &'a ExtraTerms,
        rounded: &'a Rounded<'a>,
        smoothing: bool,
    ) -> WithTerms<'a> {
        let kernel = self.sparse_rows.as_ref().expect("made by device_krylov");
        match smoothing {
            true => WithTerms {
                base: match self.rounded_smoothing {
                    true => rounded,
                    false => self,
                },
                kernel,
                terms: terms.preconditioner.iter().collect(),
            },
            false => WithTerms {
                base: self,
                kernel,
                terms: terms.preconditioner.iter().chain(&terms.krylov).collect(),
            },
        }
    }

    /// `device_krylov`'s solves: linalg's CG (under (block) Jacobi, Chebyshev in it or the
    /// V-cycle, `multigrid`) or GMRES (classical Gram–Schmidt twice, under (block) Jacobi) on
    /// the device space (`space`), over the tangent with the solve's terms.
    fn device_space_solve(
        &mut self,
        request: &DeviceSolve,
        terms: &ExtraTerms,
        x: &mut [f64],
    ) -> Option<Result<KrylovOutcome, StateError>> {
        let n = self.u_full.len();
        if self.space_solve.is_none() {
            match DeviceSpace::new(&self.gpu, n, 3 * n) {
                Ok(mut space) => {
                    let (b, x) = (space.zeros(), space.zeros());
                    self.space_solve = Some(SpaceSolve {
                        cg: Cg::new(&mut space),
                        gmres: None,
                        chebyshev: None,
                        multigrid: None,
                        held: (vec![1.0; n], vec![0.0; n]),
                        space,
                        b,
                        x,
                    });
                }
                Err(e) => {
                    crate::say!("gpu: {e}; the host runs this solve over the device's products");
                    return None;
                }
            }
        }
        let mut solve = self.space_solve.take().expect("made above");
        let mask = solve_mask(&self.problem.dofs, request.mask);
        let shift = self.expand(request.shift.unwrap_or(&vec![0.0; x.len()]));
        solve.prepare(&mask, &shift, &self.expand(request.b));
        let space = &mut solve.space;
        let inverting = self.nodal_inverse.as_ref().expect("made by device_krylov");
        let target = (n, &space.mask, &space.shift, &space.inverse);
        let block = request.block_jacobi;
        if let Err(e) = inverting.invert(&self.gpu, &self.scatter.out, &terms.blocks, target, block)
        {
            crate::say!("gpu: {e}; the host runs this solve over the device's products");
            self.space_solve = Some(solve);
            return None;
        }
        if let Some(host) = request.multigrid
            && solve.multigrid.as_ref().is_none_or(|m| !m.mirrors(host))
        {
            match DeviceMultigrid::new(&mut solve.space, host) {
                Ok(m) => solve.multigrid = Some(m),
                // Levels the device cannot hold: the host runs the cycle.
                Err(e) => {
                    crate::say!(
                        "gpu: the multigrid levels do not fit the device ({e}); the host runs the V-cycle over the device's tangent products"
                    );
                    self.multigrid_refused = true;
                    self.space_solve = Some(solve);
                    return None;
                }
            }
        }
        let rounded = Rounded(self);
        let operator = self.with_terms(terms, &rounded, false);
        let smoothing = self.with_terms(terms, &rounded, true);
        let (a, jacobi) = (&mut ElementOperator(&operator), Jacobi { blocks: block });
        let (rtol, max) = (request.rtol, request.max_iterations);
        let SpaceSolve {
            space,
            cg,
            gmres,
            chebyshev,
            multigrid,
            b,
            x: solution,
            ..
        } = &mut solve;
        let Ok(outcome) = match (request.method, request.chebyshev, request.multigrid) {
            (KrylovMethod::Gmres, _, _) => gmres
                .get_or_insert_with(|| {
                    Gmres::new(space, RESTART, Orthogonalisation::ClassicalTwice)
                })
                .solve(space, a, &mut { jacobi }, b, solution, rtol, max),
            (KrylovMethod::Cg, _, Some(host)) => {
                let device = multigrid.as_mut().expect("made above");
                device.update(host);
                let (cycle, levels) = device.levels(&smoothing, host);
                let mut m = VCyclePreconditioner { cycle, levels };
                cg.solve(space, a, &mut m, b, solution, rtol, max)
            }
            (KrylovMethod::Cg, None, None) => {
                cg.solve(space, a, &mut { jacobi }, b, solution, rtol, max)
            }
            // Chebyshev applies the Krylov operator itself, as the host's does.
            (KrylovMethod::Cg, Some((polynomial, lambda_max)), None) => {
                let chebyshev = match chebyshev {
                    Some(c) => {
                        c.set(polynomial, lambda_max);
                        c
                    }
                    None => chebyshev.insert(Chebyshev::new(space, polynomial, lambda_max)),
                };
                let mut m = ChebyshevPreconditioner {
                    chebyshev,
                    k: ElementOperator(&operator),
                    d_inv: jacobi,
                };
                cg.solve(space, a, &mut m, b, solution, rtol, max)
            }
        };
        let mut full = vec![0.0; n];
        space.download(solution, &mut full);
        self.problem.dofs.restrict(&full, x);
        self.space_solve = Some(solve);
        Some(Ok(outcome))
    }
}

/// The device solves on the space (`device_space_solve`): the space, the methods' vectors
/// (GMRES's, Chebyshev's and the V-cycle's levels made at their first use), the right-hand side
/// and the solution, and the mask and shift the space holds.
struct SpaceSolve {
    space: DeviceSpace,
    cg: Cg<DeviceSpace>,
    gmres: Option<Gmres<DeviceSpace>>,
    chebyshev: Option<Chebyshev<DeviceSpace>>,
    multigrid: Option<DeviceMultigrid>,
    b: wgpu::Buffer,
    x: wgpu::Buffer,
    held: (Vec<f64>, Vec<f64>),
}

impl SpaceSolve {
    /// Sets a solve's mask and shift (sent only where they changed: the Dirichlet mask and the
    /// drag's shift hold over many solves) and its right-hand side; x ← 0.
    fn prepare(&mut self, mask: &[f64], shift: &[f64], b: &[f64]) {
        let same = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        if !same(&self.held.0, mask) {
            let buffer = self.space.mask.clone();
            self.space.upload(&buffer, mask);
            self.held.0.copy_from_slice(mask);
        }
        if !same(&self.held.1, shift) {
            let buffer = self.space.shift.clone();
            self.space.upload(&buffer, shift);
            self.held.1.copy_from_slice(shift);
        }
        self.space.upload(&self.b, b);
        self.space.clear(&mut self.x);
    }
}

/// The backend's tangent product in f32, as the device V-cycle smooths with it.
struct Rounded<'a>(&'a GpuBackend);

impl DeviceOperator for Rounded<'_> {
    fn input(&self) -> &wgpu::Buffer {
        &self.0.v
    }

    fn output(&self) -> &wgpu::Buffer {
        &self.0.scatter.out
    }

    fn record_product(&self, encoder: &mut wgpu::CommandEncoder) {
        let rounded = self
            .0
            .rounded
            .as_ref()
            .expect("made with rounded_smoothing");
        rounded.record(&self.0.gpu, encoder, &self.0.scatter);
    }
}

impl DeviceOperator for GpuBackend {
    fn input(&self) -> &wgpu::Buffer {
        &self.v
    }

    fn output(&self) -> &wgpu::Buffer {
        &self.scatter.out
    }

    fn record_product(&self, encoder: &mut wgpu::CommandEncoder) {
        let pipeline = &self.pipelines[Kernel::TangentProduct as usize];
        self.scatter
            .record_cleared(&self.gpu, encoder, pipeline, &self.state);
    }
}

impl Backend for GpuBackend {
    fn name(&self) -> &'static str {
        "gpu"
    }

    fn adapter(&self) -> String {
        let s = &self.gpu.summary;
        format!("{} ({}, {})", s.name, s.backend, s.device_type)
    }

    fn problem(&self) -> &MechanicsProblem {
        &self.problem
    }

    fn set_growth_stretch(&mut self, g: &[f64]) {
        assert_eq!(g.len(), self.g.len());
        self.g.copy_from_slice(g);
        self.upload(&self.stretch, g);
    }

    fn growth_stretch(&self) -> &[f64] {
        &self.g
    }

    fn residual(&mut self, u: &[f64], r: &mut [f64]) -> Result<(), StateError> {
        self.set_state(u);
        let len = self.u_full.len();
        self.launch(Kernel::Residual, len)?;
        self.problem.dofs.restrict(&self.scatter.out_host[..len], r);
        Ok(())
    }

    fn energy(&mut self, u: &[f64]) -> Result<f64, StateError> {
        self.set_state(u);
        let n = self.problem.mesh.n_elements();
        self.launch(Kernel::Energy, n)?;
        // Summed in element order, as the CPU backend does; under a focus the kernel runs over
        // its elements alone, and judges their admissibility alone, as the CPU backend does.
        let per_element = &self.scatter.out_host[..n];
        Ok(match &self.focus {
            Some(elements) => elements.iter().map(|&e| per_element[e as usize]).sum(),
            None => per_element.iter().sum(),
        })
    }

    fn focus(&mut self, elements: Option<&[u32]>) {
        self.focus = elements.map(|elements| {
            let mut elements = elements.to_vec();
            elements.sort_unstable();
            elements
        });
        let colours = (self.focus.as_ref()).map(|elements| self.problem.colours_within(elements));
        self.scatter.focus(&self.gpu, colours.as_deref());
    }

    fn apply_tangent(&mut self, u: &[f64], v: &[f64], y: &mut [f64]) -> Result<(), StateError> {
        self.set_state(u);
        self.set_direction(v);
        let len = self.u_full.len();
        self.launch(Kernel::TangentProduct, len)?;
        self.problem.dofs.restrict(&self.scatter.out_host[..len], y);
        Ok(())
    }

    /// K v in f32 arithmetic (`rounded`), as the CPU backend's rounded kept tangents: within
    /// about 1e-6 of K v; in f64 where `set_rounded_smoothing` says so. An element inverted at
    /// u is the f64 product's to report.
    fn apply_preconditioner_tangent(
        &mut self,
        u: &[f64],
        v: &[f64],
        y: &mut [f64],
    ) -> Result<(), StateError> {
        if !self.rounded_smoothing {
            return self.apply_tangent(u, v, y);
        }
        self.set_state(u);
        self.set_direction(v);
        let len = self.u_full.len();
        let mut encoder = self.gpu.encoder();
        let rounded = self.rounded.as_ref().expect("made with rounded_smoothing");
        rounded.record(&self.gpu, &mut encoder, &self.scatter);
        self.scatter.read_out(&self.gpu, encoder, len);
        self.problem.dofs.restrict(&self.scatter.out_host[..len], y);
        Ok(())
    }

    fn block_diagonal(&mut self, u: &[f64], blocks: &mut [f64]) -> Result<(), StateError> {
        self.set_state(u);
        let len = 9 * self.problem.mesh.n_nodes();
        self.launch(Kernel::BlockDiagonal, len)?;
        blocks.copy_from_slice(&self.scatter.out_host[..len]);
        Ok(())
    }

    fn device_krylov(
        &mut self,
        request: &DeviceSolve,
        x: &mut [f64],
    ) -> Option<Result<KrylovOutcome, StateError>> {
        let special = request.chebyshev.is_some() || request.multigrid.is_some();
        if special && request.method != KrylovMethod::Cg
            || request.multigrid.is_some() && self.multigrid_refused
            || request.mask.is_some()
                && (special || request.method != KrylovMethod::Cg || !self.masked_solves_on_device)
        {
            return None;
        }
        let b_norm = norm(request.b);
        if b_norm == 0.0 {
            x.fill(0.0);
            return Some(Ok(KrylovOutcome::zero_rhs()));
        }
        // K's nodal blocks stay on the device, in the element kernels' output.
        self.set_state(request.u);
        if let Err(e) = self.launch(Kernel::BlockDiagonal, 0) {
            return Some(Err(e));
        }
        self.sparse_rows
            .get_or_insert_with(|| SparseRowsKernel::new(&self.gpu));
        let kernel = self.sparse_rows.as_ref().expect("made above");
        let terms = match request.extra.map(|extra| self.extra_terms(kernel, extra)) {
            Some(Ok(terms)) => terms,
            Some(Err(e)) => {
                crate::say!("gpu: {e}; the host runs this solve over the device's products");
                return None;
            }
            None => ExtraTerms::default(),
        };
        self.nodal_inverse
            .get_or_insert_with(|| NodalInverseKernel::new(&self.gpu));
        self.device_space_solve(request, &terms, x)
    }

    fn assemble_tangent(&mut self, _u: &[f64]) -> Option<Result<&SparseMatrix, StateError>> {
        None
    }

    /// Pᵀ K P at u (`galerkin`): on the device where `set_galerkin_on_device` says so (by
    /// default) and the pass exists for the element, else on the host.
    fn galerkin_operator(
        &mut self,
        u: &[f64],
        coarse: &Mesh,
        transfer: &Transfer,
    ) -> Option<Result<Vec<f64>, StateError>> {
        self.set_state(u);
        if self.galerkin_on_device
            && let Some(result) = self.device_galerkin(coarse, transfer)
        {
            return Some(result);
        }
        Some(self.host_galerkin(coarse, transfer))
    }
}

/// The device vectors' mask over all dofs: 1 at those a solve moves, the free ones or those of
/// `moves` (`DeviceSolve::mask`).
fn solve_mask(dofs: &DofMap, moves: Option<&[bool]>) -> Vec<f64> {
    let mut mask = vec![0.0; dofs.n_dofs()];
    for (f, &d) in dofs.dof_of_free().iter().enumerate() {
        if moves.is_none_or(|m| m[f]) {
            mask[d as usize] = 1.0;
        }
    }
    mask
}
