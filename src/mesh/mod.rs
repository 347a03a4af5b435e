//! Meshes of hexahedra: the hemispherical and hemi-ellipsoidal shells, the slab, their region
//! and boundary tags, and the element quality measure.

pub mod hierarchy;
pub mod quality;
pub mod shell;
pub mod slab;

use crate::physics::growth::ellipsoidal_normal;
use glam::DVec3;

/// Boundary tags on nodes, as bit flags.
pub mod tags {
    /// The inner (ventricular) surface: u = 0, c = c_inner.
    pub const INNER: u8 = 1;
    /// The outer (pial) surface: traction-free, zero total cell flux.
    pub const OUTER: u8 = 2;
    /// A symmetry plane X₁ = 0 (the shells' basal plane): u₁ = 0.
    pub const SYMMETRY_X1: u8 = 4;
    /// A symmetry plane X₂ = 0 (the slab's side): u₂ = 0.
    pub const SYMMETRY_X2: u8 = 8;
}

/// Which tissue an element belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Region {
    Subcortex = 0,
    Cortex = 1,
}

/// The growth normal N of design.md: the unit normal of the concentric ellipsoid through X for
/// shells, the film normal for the slab.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum NormalField {
    /// N = ∇ρ / |∇ρ| with ρ(X) = √((X₁/α)² + (X₂/β)² + (X₃/γ)²).
    Ellipsoidal {
        axes: DVec3,
    },
    Constant(DVec3),
}

impl NormalField {
    pub fn at(&self, x: DVec3) -> DVec3 {
        match *self {
            NormalField::Ellipsoidal { axes } => ellipsoidal_normal(axes, x),
            NormalField::Constant(n) => n,
        }
    }
}

#[derive(Clone, Debug)]
pub struct Mesh {
    pub nodes: Vec<DVec3>,
    /// Node indices of each hexahedron, in VTK order.
    pub elements: Vec<[u32; 8]>,
    pub regions: Vec<Region>,
    pub node_tags: Vec<u8>,
    /// The node whose displacement summary.json reports as `u_pole`.
    pub pole: usize,
    pub normals: NormalField,
}

impl Mesh {
    pub fn n_nodes(&self) -> usize {
        self.nodes.len()
    }

    pub fn n_elements(&self) -> usize {
        self.elements.len()
    }

    pub fn element_coordinates(&self, e: usize) -> [DVec3; 8] {
        self.elements[e].map(|n| self.nodes[n as usize])
    }

    pub fn count_tagged(&self, tag: u8) -> usize {
        self.node_tags.iter().filter(|&&t| t & tag != 0).count()
    }
}

/// The six faces of a VTK hexahedron as local node indices.
const HEX_FACES: [[usize; 4]; 6] = [
    [0, 3, 2, 1],
    [4, 5, 6, 7],
    [0, 1, 5, 4],
    [1, 2, 6, 5],
    [2, 3, 7, 6],
    [3, 0, 4, 7],
];

impl Mesh {
    /// The element faces whose four nodes all lie on the outer surface.
    pub fn outer_faces(&self) -> Vec<[u32; 4]> {
        let outer = |n: u32| self.node_tags[n as usize] & tags::OUTER != 0;
        self.elements
            .iter()
            .flat_map(|nodes| {
                HEX_FACES
                    .iter()
                    .map(move |f| f.map(|a| nodes[a]))
                    .filter(|f| f.iter().all(|&n| outer(n)))
            })
            .collect()
    }
}
