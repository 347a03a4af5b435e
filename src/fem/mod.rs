//! Q1 hexahedral finite elements: shape functions, quadrature, reference geometry, dof maps and
//! element colouring.

pub mod colouring;
pub mod dofs;
pub mod geometry;
pub mod hex;
pub mod ordering;
pub mod sparsity;
