//! Linear algebra that knows no backend: a vector space (`space`), the operators and
//! preconditioners that act on its vectors (`operator`), and each Krylov method written once over
//! them — CG (`cg`), restarted GMRES (`gmres`), the Lanczos λ_max estimate (`lanczos`) and the
//! Chebyshev polynomial preconditioner (`chebyshev`) — as MFEM's solvers are written over its
//! `Operator` and `Vector`. A method synchronises only where it asks the space for dot products.
//! Beside them, for host vectors: (block) Jacobi (`jacobi`), assembled sparse matrices
//! (`sparse`) and their faer factorisations (`direct`).

pub mod cg;
pub mod chebyshev;
pub mod direct;
pub mod gmres;
pub mod jacobi;
pub mod lanczos;
pub mod operator;
pub mod outcome;
pub mod space;
pub mod sparse;
pub mod vcycle;

pub use operator::{LinearOperator, Preconditioner};
pub use outcome::{KrylovOutcome, KrylovStop};
pub use space::{HostSpace, VectorSpace};

/// CG for a symmetric operator, GMRES for any.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KrylovMethod {
    Cg,
    Gmres,
}
