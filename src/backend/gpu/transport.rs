//! One backward-Euler step of the cell transport on the GPU: the kernels of
//! `shaders/transport_kernels.wgsl` give A x − b, A x and diag A on the deformed mesh, and
//! GMRES with Jacobi, its vectors on the device (`linalg::gmres` over `space::DeviceSpace`), solves A c = b over the
//! free nodes (the inner-surface values enter through the residual at c = c_inner there, 0
//! elsewhere). The kernel is specialised to the terms the scene has (diffusion, advection,
//! reaction, SUPG, the advection form).
//!
//! A step keeps each element's 8 × 8 matrix on the device (64 f64 per element, 126 MB at
//! n = 64) where they fit one storage binding, so that GMRES's products read them instead of
//! forming the geometry at every quadrature point anew; beyond that the products are
//! matrix-free.

use super::device::{Gpu, GpuUnavailable};
use super::dispatch::{
    self, Scatter, bind_in_order, group_layout, pipeline_layout, shader_module, storage_entry,
    uniform_entry,
};
use super::shaders::{self, TransportOperation, TransportVariant};
use super::space::DeviceOperator;
use super::space::{DeviceSpace, ElementOperator, Jacobi};
use crate::backend::transport::{
    GMRES_MAX_ITERATIONS, GMRES_RTOL, InvertedElement, Transport, TransportFailure,
    TransportProblem,
};
use crate::fem::dofs::DIM;
use crate::fem::hex;
use crate::linalg::VectorSpace;
use crate::linalg::gmres::RESTART;
use crate::linalg::gmres::{Gmres, Orthogonalisation};
use crate::physics::transport::AdvectionForm;
use glam::DVec3;

/// f64 per kept element matrix.
const MATRIX: usize = hex::NODES * hex::NODES;

pub struct GpuTransport {
    pub problem: TransportProblem,
    gpu: Gpu,
    /// Indexed by `TransportOperation` (but `Keep`): where the matrices are kept, A x is
    /// `kept_product` and diag A the pass that keeps them.
    pipelines: Vec<wgpu::ComputePipeline>,
    /// Whether steps keep their element matrices.
    keeps_matrices: bool,
    /// The kept matrices are those of the last `set_step`.
    matrices_current: bool,
    state: wgpu::BindGroup,
    scatter: Scatter,
    coefficients: wgpu::Buffer,
    u: wgpu::Buffer,
    x: wgpu::Buffer,
    c_old: wgpu::Buffer,
    krylov_iterations: usize,
    /// What a step's GMRES runs on (taken out while it runs).
    solve: Option<StepSolve>,
}

/// A transport step's GMRES with Jacobi: its space (over every node, the inner surface's
/// masked), its vectors (made at the first solve) and the right-hand side and solution.
struct StepSolve {
    space: DeviceSpace,
    gmres: Option<Gmres<DeviceSpace>>,
    b: wgpu::Buffer,
    x: wgpu::Buffer,
}

impl DeviceOperator for GpuTransport {
    fn input(&self) -> &wgpu::Buffer {
        &self.x
    }

    fn output(&self) -> &wgpu::Buffer {
        &self.scatter.out
    }

    fn record_product(&self, encoder: &mut wgpu::CommandEncoder) {
        debug_assert!(
            self.matrices_current || !self.keeps_matrices,
            "a product before the step's matrices"
        );
        let pipeline = &self.pipelines[TransportOperation::Product as usize];
        self.scatter
            .record_cleared(&self.gpu, encoder, pipeline, &self.state);
    }
}

impl GpuTransport {
    /// The variant of the kernel for the problem's terms.
    pub fn variant(problem: &TransportProblem) -> TransportVariant {
        let k = &problem.coefficients;
        let advection = problem.velocity.iter().any(|v| *v != DVec3::ZERO);
        TransportVariant {
            diffusion: k.diffusivity != 0.0,
            advection,
            reaction: problem.reaction.iter().any(|r| *r != 0.0),
            supg: advection && k.supg,
            conservative: advection && k.form == AdvectionForm::Conservative,
        }
    }

    /// Keeping the element matrices where they fit one storage binding.
    pub fn new(gpu: Gpu, problem: TransportProblem) -> Result<Self, GpuUnavailable> {
        Self::with_matrices(gpu, problem, true)
    }

    /// Forming every product's element terms anew (for tests and `sulcus bench`).
    pub fn matrix_free(gpu: Gpu, problem: TransportProblem) -> Result<Self, GpuUnavailable> {
        Self::with_matrices(gpu, problem, false)
    }

    fn with_matrices(
        gpu: Gpu,
        problem: TransportProblem,
        keep: bool,
    ) -> Result<Self, GpuUnavailable> {
        let mesh = &problem.mesh;
        let (n_nodes, n_elements) = (mesh.n_nodes(), mesh.n_elements());
        let coords: Vec<f64> = mesh.nodes.iter().flat_map(|x| x.to_array()).collect();
        let elements: Vec<u32> = mesh.elements.iter().flatten().copied().collect();
        let velocity: Vec<f64> = problem.velocity.iter().flat_map(|v| v.to_array()).collect();
        let gauss = hex::gauss_points();
        let dn_dxi: Vec<f64> = gauss
            .iter()
            .flat_map(|&xi| hex::shape_gradients(xi))
            .flat_map(|d| d.to_array())
            .collect();
        let shape_n: Vec<f64> = gauss.iter().flat_map(|&xi| hex::shape_values(xi)).collect();
        let colours = crate::fem::colouring::colour_elements(mesh);
        let scatter = Scatter::new(&gpu, &colours, n_elements, n_nodes)?;
        let coefficients = gpu.uniform("transport coefficients", &[0.0f64; 2]);
        let coords_buf = gpu.storage("coords", &coords, false)?;
        let elements_buf = gpu.storage("elements", &elements, false)?;
        let velocity_buf = gpu.storage("velocity", &velocity, false)?;
        let reaction_buf = gpu.storage("reaction", &problem.reaction, false)?;
        let u = gpu.storage("u", &vec![0.0f64; DIM * n_nodes], false)?;
        let x = gpu.storage("x", &vec![0.0f64; n_nodes], false)?;
        let c_old = gpu.storage("c_old", &vec![0.0f64; n_nodes], false)?;
        let dn_dxi_buf = gpu.storage("dn_dxi", &dn_dxi, false)?;
        let shape_buf = gpu.storage("shape_n", &shape_n, false)?;
        let kept = keep
            .then(|| {
                gpu.zeroed("transport element matrices", MATRIX * n_elements)
                    .ok()
            })
            .flatten();
        let keeps_matrices = kept.is_some();
        let matrices = match kept {
            Some(buffer) => buffer,
            None => gpu.zeroed("transport element matrices (not kept)", 1)?,
        };
        let mut entries = vec![uniform_entry(0)];
        entries.extend((1..=13).map(|b| storage_entry(b, ![8, 10, 13].contains(&b))));
        let state_layout = group_layout(&gpu, "transport state", &entries);
        let state = bind_in_order(
            &gpu,
            "transport state",
            &state_layout,
            &[
                &coefficients,
                &coords_buf,
                &elements_buf,
                &velocity_buf,
                &reaction_buf,
                &u,
                &x,
                &c_old,
                &scatter.out,
                &scatter.colour_elements,
                &scatter.status,
                &dn_dxi_buf,
                &shape_buf,
                &matrices,
            ],
        );
        let module = shader_module(&gpu, "transport kernels", &shaders::transport_source());
        let layout = pipeline_layout(&gpu, "transport", &[&state_layout, &scatter.range_layout]);
        let variant = Self::variant(&problem);
        let kernel = |op: TransportOperation| {
            let constants = variant.constants(op);
            dispatch::pipeline(&gpu, &layout, &module, "transport_element", &constants)
        };
        let pipelines = if keeps_matrices {
            let kept_product = dispatch::pipeline(&gpu, &layout, &module, "kept_product", &[]);
            let keep = kernel(TransportOperation::Keep);
            vec![kernel(TransportOperation::Residual), kept_product, keep]
        } else {
            vec![
                kernel(TransportOperation::Residual),
                kernel(TransportOperation::Product),
                kernel(TransportOperation::Diagonal),
            ]
        };
        let mut space = DeviceSpace::new(&gpu, n_nodes, n_nodes)?;
        let mut free = vec![0.0; n_nodes];
        (problem.dofs.dof_of_free().iter()).for_each(|&node| free[node as usize] = 1.0);
        let mask = space.mask.clone();
        space.upload(&mask, &free);
        let (b, x_solve) = (space.zeros(), space.zeros());
        Ok(GpuTransport {
            problem,
            gpu,
            pipelines,
            keeps_matrices,
            matrices_current: false,
            state,
            scatter,
            coefficients,
            u,
            x,
            c_old,
            krylov_iterations: 0,
            solve: Some(StepSolve {
                space,
                gmres: None,
                b,
                x: x_solve,
            }),
        })
    }

    /// Whether steps keep their element matrices (false where they exceed one binding).
    pub fn keeps_matrices(&self) -> bool {
        self.keeps_matrices
    }

    /// Seconds per product A x on the device alone, at the last step's operator: `repeats` in
    /// one submission, no transfers (for `sulcus bench`).
    pub fn time_product(&self, repeats: usize) -> f64 {
        let pipeline = &self.pipelines[TransportOperation::Product as usize];
        self.scatter
            .time(&self.gpu, pipeline, &self.state, true, repeats)
    }

    /// Sets the configuration, cₙ and Δt the operator is taken at.
    fn set_step(&mut self, u: Option<&[f64]>, c_old: &[f64], dt: f64) {
        self.matrices_current = false;
        let gpu = &self.gpu;
        let n_nodes = self.problem.mesh.n_nodes();
        match u {
            Some(u) => gpu.write(&self.u, 0, u),
            None => gpu.write(&self.u, 0, &vec![0.0f64; DIM * n_nodes]),
        }
        gpu.write(&self.c_old, 0, c_old);
        let k = [self.problem.coefficients.diffusivity, dt];
        gpu.write(&self.coefficients, 0, &k);
    }

    /// `operation` applied to the nodal values `x` (every node), the result at every node. Where
    /// the matrices are kept, diag A keeps them, and A x reads them (kept first if not yet).
    fn apply(&mut self, operation: TransportOperation, x: &[f64]) -> Result<&[f64], usize> {
        use TransportOperation::{Diagonal, Product};
        self.gpu.write(&self.x, 0, x);
        if self.keeps_matrices && operation == Product && !self.matrices_current {
            self.apply(Diagonal, x)?;
        }
        let n = self.problem.mesh.n_nodes();
        let pipeline = &self.pipelines[operation as usize];
        self.scatter
            .launch(&self.gpu, pipeline, &self.state, true, n)?;
        if self.keeps_matrices && operation == Diagonal {
            self.matrices_current = true;
        }
        Ok(&self.scatter.out_host[..n])
    }

    /// `operation` at the step from `c_old` over Δt on the configuration of `u`, applied to the
    /// nodal values `x`: A x − b (as `CpuTransport::residual`), A x or diag A, at every node.
    pub fn evaluate(
        &mut self,
        operation: TransportOperation,
        u: Option<&[f64]>,
        c_old: &[f64],
        x: &[f64],
        dt: f64,
    ) -> Result<Vec<f64>, InvertedElement> {
        self.set_step(u, c_old, dt);
        self.apply(operation, x)
            .map(|r| r.to_vec())
            .map_err(|element| self.inverted(element, u))
    }

    fn inverted(&self, element: usize, u: Option<&[f64]>) -> InvertedElement {
        match self.problem.points(element, u) {
            Err(e) => e,
            // The device saw det F ≤ 0 where the host does not: report the element.
            Ok(_) => InvertedElement { element, j: 0.0 },
        }
    }
}

impl Transport for GpuTransport {
    fn problem(&self) -> &TransportProblem {
        &self.problem
    }

    /// c at every node after a step Δt from `c_old`, on the configuration of `u`.
    fn step(
        &mut self,
        u: Option<&[f64]>,
        c_old: &[f64],
        dt: f64,
    ) -> Result<Vec<f64>, TransportFailure> {
        let dofs = self.problem.dofs.clone();
        let mut c = vec![0.0; self.problem.mesh.n_nodes()];
        dofs.expand(&vec![0.0; dofs.n_free()], &mut c);
        if self.problem.is_pointwise() {
            for &node in dofs.dof_of_free() {
                let n = node as usize;
                c[n] = c_old[n] + dt * self.problem.reaction[n];
            }
            return Ok(c);
        }
        self.set_step(u, c_old, dt);
        let fail = |s: &Self, e: usize| TransportFailure::Inverted(s.inverted(e, u));
        // b − A c₀ over the free nodes, c₀ = c_inner on Γi and 0 elsewhere.
        let r0 = match self.apply(TransportOperation::Residual, &c) {
            Ok(r) => r.to_vec(),
            Err(e) => return Err(fail(self, e)),
        };
        let rhs: Vec<f64> = dofs
            .dof_of_free()
            .iter()
            .map(|&d| -r0[d as usize])
            .collect();
        let diagonal = match self.apply(TransportOperation::Diagonal, &c) {
            Ok(d) => d.to_vec(),
            Err(e) => return Err(fail(self, e)),
        };
        let n = c.len();
        let mut inverse = vec![0.0; n];
        let mut b = vec![0.0; n];
        for (f, &d) in dofs.dof_of_free().iter().enumerate() {
            inverse[d as usize] = 1.0 / diagonal[d as usize];
            b[d as usize] = rhs[f];
        }
        // Taken out for the solve, in which `self` is the operator.
        let mut solve = self.solve.take().expect("made with the transport");
        let StepSolve {
            space,
            gmres,
            b: b_device,
            x: x_device,
        } = &mut solve;
        let inverse_buffer = space.inverse.clone();
        space.upload(&inverse_buffer, &inverse);
        space.upload(b_device, &b);
        // From c = 0, as every step's solve starts.
        space.clear(x_device);
        let gmres = gmres
            .get_or_insert_with(|| Gmres::new(space, RESTART, Orthogonalisation::ClassicalTwice));
        let Ok(outcome) = gmres.solve(
            space,
            &mut ElementOperator(&*self),
            &mut Jacobi { blocks: false },
            b_device,
            x_device,
            GMRES_RTOL,
            GMRES_MAX_ITERATIONS,
        );
        let mut x_full = vec![0.0; n];
        space.download(x_device, &mut x_full);
        self.solve = Some(solve);
        self.krylov_iterations += outcome.iterations;
        if !outcome.converged() {
            return Err(TransportFailure::NotConverged {
                iterations: outcome.iterations,
                relative_residual: outcome.relative_residual,
            });
        }
        let x: Vec<f64> = dofs
            .dof_of_free()
            .iter()
            .map(|&d| x_full[d as usize])
            .collect();
        if !x.iter().all(|v| v.is_finite()) {
            return Err(TransportFailure::NonFinite);
        }
        for (f, &node) in dofs.dof_of_free().iter().enumerate() {
            c[node as usize] = x[f];
        }
        Ok(c)
    }

    /// How a step is solved, for the run's first line.
    fn describe(&self) -> &'static str {
        if self.problem.is_pointwise() {
            "pointwise"
        } else if self.keeps_matrices {
            "GMRES with Jacobi, the step's element matrices kept"
        } else {
            "GMRES with Jacobi, matrix-free"
        }
    }

    /// GMRES iterations of all steps so far.
    fn krylov_iterations(&self) -> usize {
        self.krylov_iterations
    }
}
