//! The model's constitutive and kinematic formulas: the Rust reference.
//!
//! Every function here is evaluated at one quadrature point and has (or will have) a WGSL twin
//! under the same name in `shaders/`. Doc comments carry the equation and the paper's number.
//! The exception is `contact`, which acts on pairs of surface nodes and triangles on the host.

pub mod contact;
pub mod energy;
pub mod growth;
pub mod log;
pub mod material;
pub mod mechanics;
pub mod tensor;
pub mod transport;
pub mod velocity;
