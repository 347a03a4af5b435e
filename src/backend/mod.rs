//! The backend trait: the seam between the solvers and the hardware that evaluates element
//! kernels. The Newton–Krylov loop and the time stepper see only this trait.

pub mod cpu;
pub mod gpu;
pub mod levels;
pub mod problem;
pub mod transport;

pub use crate::linalg::sparse::SparseMatrix;
pub use problem::MechanicsProblem;

use crate::mesh::Mesh;
use crate::mesh::hierarchy::Transfer;
use std::fmt;

/// A state at which an element kernel cannot be evaluated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StateError {
    /// det Fe ≤ 0 at a quadrature point of this element.
    Inverted { element: usize, je: f64 },
    /// The outer surface passes through itself at more triangle pairs, plus points beyond the
    /// mirror plane, than at the step's start (`mechanics.contact`).
    SurfaceCrossing { pairs: usize },
}

/// A preconditioner that cannot fail meets an operator that can.
impl From<std::convert::Infallible> for StateError {
    fn from(never: std::convert::Infallible) -> Self {
        match never {}
    }
}

impl fmt::Display for StateError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StateError::Inverted { element, je } => {
                write!(f, "det Fe = {je:.3e} ≤ 0 in element {element}")
            }
            StateError::SurfaceCrossing { pairs } => {
                write!(
                    f,
                    "the outer surface passes through itself ({pairs} triangle pairs and points beyond the mirror plane)"
                )
            }
        }
    }
}

/// A Krylov solve of (K(u) + diag shift) x = b with its vectors on the device (free-dof vectors).
pub struct DeviceSolve<'a> {
    pub method: crate::linalg::KrylovMethod,
    pub u: &'a [f64],
    /// A diagonal added to the tangent (the drag's ξV/Δt).
    pub shift: Option<&'a [f64]>,
    pub b: &'a [f64],
    pub rtol: f64,
    pub max_iterations: usize,
    /// Nodal 3 × 3 block Jacobi, else Jacobi.
    pub block_jacobi: bool,
    /// Chebyshev in the block-Jacobi-scaled tangent: this polynomial, for this λ_max of D⁻¹K
    /// (CG only; a backend without it returns None).
    pub chebyshev: Option<(crate::linalg::chebyshev::ChebyshevPolynomial, f64)>,
    /// The V-cycle of this multigrid (set up at u) instead (CG only; a backend without it
    /// returns None).
    pub multigrid: Option<&'a dyn levels::MultigridLevels>,
    /// Terms of the tangent that no element holds (the contact pairs'; a backend without them
    /// returns None).
    pub extra: Option<&'a ExtraTangent>,
    /// The free dofs the solve moves, the rest held at zero (b is zero there): it solves
    /// mask (K + diag shift) mask x = b, the cortex relaxation's K_BB (`solve::relaxation`).
    /// The (block) Jacobi preconditioner is formed over the dofs that move, so a node may move
    /// in some components and be held in others. CG under (block) Jacobi only; a backend
    /// without it returns None. All dofs where None.
    pub mask: Option<&'a [bool]>,
}

/// Tangent entries beyond the elements', as (row, column, value) over free dofs; an entry
/// whose row and column lie at one node belongs to that node's block as well.
#[derive(Clone, Debug, Default)]
pub struct ExtraTangent {
    /// What the preconditioners' tangent adds (`Backend::apply_preconditioner_tangent`), and
    /// with it the Krylov operator's.
    pub preconditioner: Vec<(u32, u32, f64)>,
    /// What the Krylov operator (`Backend::apply_tangent`) adds beyond that.
    pub krylov: Vec<(u32, u32, f64)>,
}

/// What a backend evaluates for the growth mechanics. Vectors are over free dofs.
pub trait Backend {
    /// "cpu" or "gpu".
    fn name(&self) -> &'static str;
    /// The device that runs the kernels, in words.
    fn adapter(&self) -> String;
    fn problem(&self) -> &MechanicsProblem;
    /// Sets the in-plane growth stretch g at every quadrature point (element-major).
    fn set_growth_stretch(&mut self, g: &[f64]);
    /// The growth stretch last set (1 everywhere before).
    fn growth_stretch(&self) -> &[f64];
    /// A diagonal the tangent carries besides K(u) (the drag's ξV/Δt), over the free dofs.
    fn tangent_shift(&self) -> Option<&[f64]> {
        None
    }
    /// r(u) = ∫ P : Grad w dV, the internal force (= ∂E/∂u for `consistent`).
    fn residual(&mut self, u: &[f64], r: &mut [f64]) -> Result<(), StateError>;
    /// E(u) = ∫ Jg W(Fe) dV (`consistent`) or ∫ W(Fe) dV (`paper`).
    fn energy(&mut self, u: &[f64]) -> Result<f64, StateError>;
    /// y = K(u) v, the tangent applied without assembling it.
    fn apply_tangent(&mut self, u: &[f64], v: &[f64], y: &mut [f64]) -> Result<(), StateError>;
    /// y ≈ K(u) v for a preconditioner (the smoothers and their λ_max): K itself, or a cheaper
    /// near copy of it (the CPU's kept element tangents rounded to f32), never for the
    /// operator a Krylov method solves.
    fn apply_preconditioner_tangent(
        &mut self,
        u: &[f64],
        v: &[f64],
        y: &mut [f64],
    ) -> Result<(), StateError> {
        self.apply_tangent(u, v, y)
    }
    /// Narrows the element sums of `residual`, `energy`, `apply_tangent`, `diagonal` and
    /// `block_diagonal` to `elements` until called with None, where the backend can (others
    /// keep summing over all, which gives the same entries; the CPU and GPU backends narrow):
    /// the entries at nodes all of whose elements are among them stay exact, and the energy is
    /// theirs (with a wrapper's terms), an inverted element among the others going unseen. For
    /// a relaxation that moves those nodes only, from a state admissible everywhere
    /// (`solve::relaxation`).
    fn focus(&mut self, _elements: Option<&[u32]>) {}
    /// The nodal 3 × 3 blocks of K(u) over all nodes (prescribed dofs included), 9 values per
    /// node, column-major: blocks[9 n + 3 j + i] = K(3n + i, 3n + j).
    fn block_diagonal(&mut self, u: &[f64], blocks: &mut [f64]) -> Result<(), StateError>;
    /// A preconditioned Krylov solve with its vectors on the device, where the backend has one
    /// (the host-side Krylov methods run otherwise).
    fn device_krylov(
        &mut self,
        _request: &DeviceSolve,
        _x: &mut [f64],
    ) -> Option<Result<crate::linalg::KrylovOutcome, StateError>> {
        None
    }
    /// The assembled tangent K(u), where the backend can assemble one.
    fn assemble_tangent(&mut self, u: &[f64]) -> Option<Result<&SparseMatrix, StateError>>;
    /// The tangent less `assemble_tangent`'s matrix, as (row, column, value) entries over free
    /// dofs: contact couples nodes that share no element, outside the element pattern, so the
    /// assembled matrix holds an approximation of its part (`solve::contact`).
    fn tangent_beyond_assembly(&mut self, _u: &[f64]) -> Result<Vec<(u32, u32, f64)>, StateError> {
        Ok(Vec::new())
    }
    /// Replaces the terms of the tangent that a linear solve may not get past (the contact
    /// pairs' exact Hessians, `solve::contact`) by positive semidefinite ones, for the rest of
    /// this Newton solve; whether the last tangent asked for held any.
    fn convexify_tangent(&mut self) -> bool {
        false
    }
    /// The Galerkin coarse operator Pᵀ K(u) P on `coarse` (`fem::galerkin`), as element
    /// matrices, where the backend forms its element tangents; a wrapper's drag is not in it.
    fn galerkin_operator(
        &mut self,
        _u: &[f64],
        _coarse: &Mesh,
        _transfer: &Transfer,
    ) -> Option<Result<Vec<f64>, StateError>> {
        None
    }
}
