//! Q1 hexahedral finite elements: shape functions, quadrature, reference geometry, dof maps and
//! element colouring.

pub mod colouring;
pub mod dofs;
pub mod element_matrix;
pub mod galerkin;
pub mod geometry;
pub mod hex;
pub mod ordering;
pub mod sparsity;

use serde::{Deserialize, Serialize};

/// The element formulation (`mechanics.element`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ElementKind {
    /// Trilinear hexahedron, full 2×2×2 Gauss integration (the paper's element).
    #[default]
    Q1,
    /// Q1 with the F-bar deformation gradient F̄ = (J̄/J)^{1/3} F, J̄ the element's mean J.
    Fbar,
}
