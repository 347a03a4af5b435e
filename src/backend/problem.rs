//! The discrete growth-mechanics problem every backend evaluates: mesh, reference geometry, dof
//! map, material, stress form and the per-quadrature-point growth normals.

use super::cpu::kernels::Constitutive;
use crate::fem::ElementKind;
use crate::fem::colouring::colour_elements;
use crate::fem::dofs::DofMap;
use crate::fem::geometry::{DegenerateElement, ReferenceGeometry};
use crate::fem::hex::QPS;
use crate::fem::sparsity::Pattern;
use crate::mesh::{Mesh, Region};
use crate::physics::growth::TangentialGrowth;
use crate::physics::material::NeoHookean;
use crate::physics::mechanics::StressForm;
use glam::DVec3;
use std::sync::{Arc, OnceLock};

pub struct MechanicsProblem {
    /// Shared with the transport problem of a coupled run.
    pub mesh: Arc<Mesh>,
    pub geometry: Arc<ReferenceGeometry>,
    pub dofs: DofMap,
    pub material: NeoHookean,
    pub form: StressForm,
    /// Q1 by default; set to `Fbar` after construction for the F-bar element.
    pub element: ElementKind,
    /// Growth normal N at each quadrature point, element-major.
    pub normals: Vec<DVec3>,
    /// Element colours: no two elements of one colour share a node.
    pub colours: Vec<Vec<u32>>,
    /// The tangent's sparsity over the free dofs, built at first use: matrix-free (GPU) runs
    /// never need it.
    pattern: OnceLock<Arc<Pattern>>,
}

impl MechanicsProblem {
    pub fn new(
        mesh: impl Into<Arc<Mesh>>,
        dofs: DofMap,
        material: NeoHookean,
        form: StressForm,
    ) -> Result<Self, DegenerateElement> {
        let mesh = mesh.into();
        let geometry = Arc::new(ReferenceGeometry::new(&mesh)?);
        let normals = geometry
            .points
            .iter()
            .map(|q| mesh.normals.at(q.x))
            .collect();
        let colours = colour_elements(&mesh);
        Ok(MechanicsProblem {
            mesh,
            geometry,
            dofs,
            material,
            form,
            element: ElementKind::Q1,
            normals,
            colours,
            pattern: OnceLock::new(),
        })
    }

    /// The standard boundary conditions of the shells and the slab (`DofMap::mechanics`).
    pub fn with_standard_constraints(
        mesh: impl Into<Arc<Mesh>>,
        material: NeoHookean,
        form: StressForm,
    ) -> Result<Self, DegenerateElement> {
        let mesh = mesh.into();
        let dofs = DofMap::mechanics(&mesh);
        Self::new(mesh, dofs, material, form)
    }

    /// The sparsity pattern of the assembled tangent over the free dofs.
    pub fn pattern(&self) -> &Arc<Pattern> {
        self.pattern
            .get_or_init(|| Arc::new(Pattern::new(&self.mesh, &self.dofs)))
    }

    /// What the element kernels read of the problem.
    pub fn constitutive(&self) -> Constitutive<'_> {
        Constitutive {
            form: self.form,
            element: self.element,
            material: &self.material,
        }
    }

    pub fn n_qps(&self) -> usize {
        QPS * self.mesh.n_elements()
    }

    /// The growth tensor at quadrature point `q` (global index) for in-plane stretch g.
    pub fn growth_at(&self, q: usize, g: f64) -> TangentialGrowth {
        TangentialGrowth {
            g,
            normal: self.normals[q],
        }
    }

    /// The lumped volume Σₑ ∫ Nₐ dV of each free dof's node.
    pub fn lumped_volumes(&self) -> Vec<f64> {
        let shape = crate::fem::hex::gauss_points().map(crate::fem::hex::shape_values);
        let mut nodal = vec![0.0; self.mesh.n_nodes()];
        for (e, nodes) in self.mesh.elements.iter().enumerate() {
            for (q, qp) in self.geometry.element(e).iter().enumerate() {
                for (a, &n) in nodes.iter().enumerate() {
                    nodal[n as usize] += shape[q][a] * qp.dv;
                }
            }
        }
        self.dofs
            .dof_of_free()
            .iter()
            .map(|&d| nodal[d as usize / crate::fem::dofs::DIM])
            .collect()
    }

    /// The element colours restricted to `elements` (a focus, `Backend::focus`): each colour's
    /// elements among them, in the colour's order.
    pub fn colours_within(&self, elements: &[u32]) -> Vec<Vec<u32>> {
        let mut inside = vec![false; self.mesh.n_elements()];
        elements.iter().for_each(|&e| inside[e as usize] = true);
        (self.colours.iter())
            .map(|c| c.iter().copied().filter(|&e| inside[e as usize]).collect())
            .collect()
    }

    /// g at each quadrature point for a uniform f in the cortex and f = 1 elsewhere.
    pub fn uniform_cortex_stretch(&self, g_cortex: f64) -> Vec<f64> {
        let mut g = vec![1.0; self.n_qps()];
        for (e, region) in self.mesh.regions.iter().enumerate() {
            if *region == Region::Cortex {
                g[QPS * e..QPS * (e + 1)].fill(g_cortex);
            }
        }
        g
    }
}
