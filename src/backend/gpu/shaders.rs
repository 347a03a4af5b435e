//! The WGSL sources: each kernel file with the helper files it uses before it (WGSL has no
//! include), and the override constants that specialise a kernel to a scene.

use crate::fem::ElementKind;
use crate::physics::mechanics::StressForm;

/// `ln_1p` in f64 (its tests run it alone).
pub const LOG: &str = include_str!("../../../shaders/log.wgsl");

/// The vector kernels of the device-side Krylov solvers (self-contained).
pub const VECTOR: &str = include_str!("../../../shaders/vector.wgsl");

/// The multigrid grid transfers (self-contained).
pub const TRANSFER: &str = include_str!("../../../shaders/transfer.wgsl");

/// y ← y + A x for a sparse A by rows, the tangent's terms beyond the elements (self-contained).
pub const SPARSE_ROWS: &str = include_str!("../../../shaders/sparse_rows.wgsl");

/// The (block) Jacobi preconditioner formed on the device, after the tensor helpers.
pub const NODAL_INVERSE: &str = concat!(
    include_str!("../../../shaders/tensor.wgsl"),
    include_str!("../../../shaders/nodal_inverse.wgsl")
);

/// Copies between f64 and f32 vectors around the f32 products (self-contained).
pub const PRECISION: &str = include_str!("../../../shaders/precision.wgsl");

/// The product of fixed element matrices, multigrid's Galerkin levels (self-contained).
pub const ELEMENT_MATRIX: &str = include_str!("../../../shaders/element_matrix.wgsl");

/// Helpers first, kernels last; the order matters only for reading.
const MECHANICS_FILES: [(&str, &str); 9] = [
    ("tensor.wgsl", include_str!("../../../shaders/tensor.wgsl")),
    ("log.wgsl", LOG),
    ("growth.wgsl", include_str!("../../../shaders/growth.wgsl")),
    (
        "material.wgsl",
        include_str!("../../../shaders/material.wgsl"),
    ),
    (
        "mechanics.wgsl",
        include_str!("../../../shaders/mechanics.wgsl"),
    ),
    ("hex.wgsl", include_str!("../../../shaders/hex.wgsl")),
    ("fbar.wgsl", include_str!("../../../shaders/fbar.wgsl")),
    (
        "mechanics_kernels.wgsl",
        include_str!("../../../shaders/mechanics_kernels.wgsl"),
    ),
    (
        "galerkin.wgsl",
        include_str!("../../../shaders/galerkin.wgsl"),
    ),
];

const TRANSPORT_FILES: [(&str, &str); 4] = [
    ("tensor.wgsl", include_str!("../../../shaders/tensor.wgsl")),
    ("hex.wgsl", include_str!("../../../shaders/hex.wgsl")),
    (
        "transport.wgsl",
        include_str!("../../../shaders/transport.wgsl"),
    ),
    (
        "transport_kernels.wgsl",
        include_str!("../../../shaders/transport_kernels.wgsl"),
    ),
];

/// The transport kernels' module (entry points `transport_element` and `kept_product`).
pub fn transport_source() -> String {
    concatenate(&TRANSPORT_FILES)
}

/// What a transport pipeline computes (`OPERATION` in the shader).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TransportOperation {
    /// A x − b.
    Residual = 0,
    /// A x.
    Product = 1,
    /// diag A.
    Diagonal = 2,
    /// Keeps each element's A for `kept_product`; its output is diag A.
    Keep = 3,
}

impl TransportOperation {
    pub const ALL: [TransportOperation; 4] = [
        TransportOperation::Residual,
        TransportOperation::Product,
        TransportOperation::Diagonal,
        TransportOperation::Keep,
    ];
}

/// One specialisation of the transport kernel: the terms a scene has.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TransportVariant {
    pub diffusion: bool,
    pub advection: bool,
    pub reaction: bool,
    pub supg: bool,
    pub conservative: bool,
}

impl TransportVariant {
    /// Every variant the program can build: SUPG and the advection form only with advection.
    pub fn all() -> Vec<TransportVariant> {
        let mut out = Vec::new();
        for diffusion in [false, true] {
            for reaction in [false, true] {
                out.push(TransportVariant {
                    diffusion,
                    advection: false,
                    reaction,
                    supg: false,
                    conservative: false,
                });
                for supg in [false, true] {
                    for conservative in [false, true] {
                        out.push(TransportVariant {
                            diffusion,
                            advection: true,
                            reaction,
                            supg,
                            conservative,
                        });
                    }
                }
            }
        }
        out
    }

    /// Values of the module's `override` constants for one operation.
    pub fn constants(&self, operation: TransportOperation) -> [(&'static str, f64); 6] {
        let b = |x: bool| if x { 1.0 } else { 0.0 };
        [
            ("DIFFUSION", b(self.diffusion)),
            ("ADVECTION", b(self.advection)),
            ("REACTION", b(self.reaction)),
            ("SUPG", b(self.supg)),
            ("CONSERVATIVE", b(self.conservative)),
            ("OPERATION", operation as u32 as f64),
        ]
    }
}

/// The mechanics kernels' module.
pub fn mechanics_source() -> String {
    concatenate(&MECHANICS_FILES)
}

/// The mechanics module in f32 over f32 inputs, for the preconditioner's tangent products
/// (`backend::gpu::rounded`): the same text with every `f64` read as `f32` and the `lf` suffix
/// of its literals as `f`, so that one source serves both and the two cannot drift apart.
pub fn mechanics_source_f32() -> String {
    narrowed(&mechanics_source())
}

/// `source` with `f64` as `f32` and each literal's `lf` suffix (after a digit, before no
/// identifier character) as `f`.
fn narrowed(source: &str) -> String {
    let chars: Vec<char> = source.replace("f64", "f32").chars().collect();
    let identifier = |c: Option<&char>| c.is_some_and(|c| c.is_ascii_alphanumeric() || *c == '_');
    let mut out = String::with_capacity(chars.len());
    let mut i = 0;
    while i < chars.len() {
        let suffix = chars[i] == 'l'
            && i > 0
            && chars[i - 1].is_ascii_digit()
            && chars.get(i + 1) == Some(&'f')
            && !identifier(chars.get(i + 2));
        if suffix {
            out.push('f');
            i += 2;
        } else {
            out.push(chars[i]);
            i += 1;
        }
    }
    out
}

fn concatenate(files: &[(&str, &str)]) -> String {
    files
        .iter()
        .map(|(name, text)| format!("// ---- {name}\n{text}"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The entry points of the mechanics module.
pub const MECHANICS_ENTRY_POINTS: [&str; 4] = [
    "element_residual",
    "element_tangent_product",
    "element_block_diagonal",
    "element_energy",
];

/// The mechanics module's Galerkin pass (`shaders/galerkin.wgsl`), with its own bindings in
/// group 2.
pub const GALERKIN_ENTRY_POINT: &str = "galerkin_columns";

/// One specialisation of the mechanics kernels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MechanicsVariant {
    pub form: StressForm,
    pub growth: bool,
    pub element: ElementKind,
}

impl MechanicsVariant {
    /// Every variant the program can build.
    pub fn all() -> Vec<MechanicsVariant> {
        let mut out = Vec::new();
        for element in [ElementKind::Q1, ElementKind::Fbar] {
            for form in [StressForm::Consistent, StressForm::Paper] {
                for growth in [true, false] {
                    out.push(MechanicsVariant {
                        form,
                        growth,
                        element,
                    });
                }
            }
        }
        out
    }

    /// Values of the module's `override` constants.
    pub fn constants(&self) -> [(&'static str, f64); 3] {
        let form = match self.form {
            StressForm::Consistent => 0.0,
            StressForm::Paper => 1.0,
        };
        let element = match self.element {
            ElementKind::Q1 => 0.0,
            ElementKind::Fbar => 1.0,
        };
        [
            ("FORM", form),
            ("GROWTH", if self.growth { 1.0 } else { 0.0 }),
            ("ELEMENT", element),
        ]
    }
}
