//! Solvers over the backend trait: sparse direct factorisations, Krylov methods, Newton with a
//! line search, and adaptive time stepping.

pub mod contact;
pub mod coupled;
pub mod diagonal;
pub mod linear;
pub mod matrix_free;
pub mod multigrid;
pub mod newton;
pub mod relaxation;
pub mod stepping;
