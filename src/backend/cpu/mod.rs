//! The CPU backend: element kernels on all cores (rayon), scattered colour by colour so every
//! sum is deterministic, and the tangent assembled into a compressed-sparse-column matrix for
//! the faer factorisations in `linalg::direct`.

pub mod fbar;
pub mod kernels;
pub mod transport;

use super::{Backend, MechanicsProblem, SparseMatrix, StateError};
use crate::fem::dofs::DIM;
use crate::fem::element_matrix::{
    ELEMENT_MATRIX, ElementMatrices, PACKED_ELEMENT_MATRIX, rounded_whole, upper_triangle,
};
use crate::fem::galerkin;
use crate::fem::hex::{NODES, QPS};
use crate::mesh::Mesh;
use crate::mesh::hierarchy::Transfer;
use crate::physics::growth::TangentialGrowth;
use crate::physics::mechanics::StressForm;
use glam::DVec3;
use kernels::{Constitutive, ElementData};
use rayon::prelude::*;

pub struct CpuBackend {
    problem: MechanicsProblem,
    growth: Vec<TangentialGrowth>,
    /// The stretch of `growth`, as set.
    g: Vec<f64>,
    /// Full-length displacement (all dofs), the free values expanded.
    u_full: Vec<f64>,
    /// Full-length scratch vectors.
    work: Vec<f64>,
    v_full: Vec<f64>,
    /// Assembled at the first `assemble_tangent` (the matrix-free paths never need it: 0.7 GB
    /// with its pattern at n = 64).
    tangent: Option<SparseMatrix>,
    /// A tangent fixed element by element (24 × 24 row-major per element, all dofs), used in
    /// place of the kernels' K(u): a Galerkin coarse operator of `fem::galerkin`.
    frozen: Option<Vec<f64>>,
    /// K at one state, element by element, kept from the pass that formed it.
    kept: Option<Linearisation>,
    /// The last kept tangents' storage, once they no longer stand for K: the next ones are
    /// written into it (at n = 64 it is 0.9 GB, which a fresh allocation maps and zeroes at
    /// every Newton iteration).
    spare: Option<Linearisation>,
    /// Each element's place among the kept matrices: the order of the colour-by-colour passes,
    /// so that a product streams through them rather than striding (at n = 32, one thread:
    /// 565–620 ns per element against 660–930 in element order).
    slot: Vec<u32>,
    /// The elements the sums run over while focused (`Backend::focus`).
    focus: Option<Focus>,
}

/// A part of the mesh: its elements by colour and in order, and each one's place among the
/// kept matrices formed while focused (`u32::MAX` outside).
struct Focus {
    colours: Vec<Vec<u32>>,
    elements: Vec<u32>,
    slot: Vec<u32>,
}

/// The element tangents at the state `u_full` (and the growth when they were formed): their
/// upper triangles for the symmetric `consistent` tangent, else whole, in the passes' order
/// (`CpuBackend::slot`). The V-cycle's set-up
/// forms every element tangent at the Newton iterate (for the smoother's nodal blocks and for
/// the Galerkin product); kept, they turn each later tangent product at that iterate from a
/// pass through the constitutive law at 8 points per element into one 24 × 24 product per
/// element.
struct Linearisation {
    u_full: Vec<f64>,
    matrices: Vec<f64>,
    upper: bool,
    /// The whole symmetric matrices rounded to f32, for the smoothers' products
    /// (`apply_preconditioner_tangent`); empty for the full matrices.
    rounded: Vec<f32>,
}

/// Element matrices, and where each element's sits among them (in element order without).
#[derive(Clone, Copy)]
struct Stored<'a> {
    matrices: ElementMatrices<'a>,
    slot: Option<&'a [u32]>,
}

impl Stored<'_> {
    fn index(&self, e: usize) -> usize {
        self.slot.map_or(e, |slot| slot[e] as usize)
    }

    /// y = Kₑ v.
    fn product(&self, e: usize, v: &[f64; 24]) -> [f64; 24] {
        self.matrices.product(self.index(e), v)
    }

    /// Kₑ as a full matrix.
    fn matrix(&self, e: usize) -> Box<[[f64; 24]; 24]> {
        self.matrices.matrix(self.index(e))
    }
}

/// The most memory the kept element tangents may take (a mesh of 913k hexahedra for
/// `consistent`, with the rounded copy; 930k for `paper`); on larger meshes every product goes
/// through the kernels.
pub const KEPT_TANGENT_BYTES: usize = 4 << 30;

/// A write-only view of a slice that elements of one colour update in parallel: they touch
/// disjoint nodes, so no entry is written by two threads at once.
#[derive(Clone, Copy)]
struct DisjointWrites {
    ptr: *mut f64,
    len: usize,
}

unsafe impl Send for DisjointWrites {}
unsafe impl Sync for DisjointWrites {}

impl DisjointWrites {
    fn new(v: &mut [f64]) -> Self {
        DisjointWrites {
            ptr: v.as_mut_ptr(),
            len: v.len(),
        }
    }

    /// Safety: no other thread touches entry i while this runs (guaranteed by the colouring).
    unsafe fn add(self, i: usize, value: f64) {
        assert!(i < self.len);
        unsafe { *self.ptr.add(i) += value };
    }
}

impl CpuBackend {
    pub fn new(problem: MechanicsProblem) -> Self {
        let growth: Vec<TangentialGrowth> = (0..problem.n_qps())
            .map(|q| problem.growth_at(q, 1.0))
            .collect();
        let n = problem.dofs.n_dofs();
        let mut slot = vec![0; problem.mesh.n_elements()];
        for (s, &e) in problem.colours.iter().flatten().enumerate() {
            slot[e as usize] = s as u32;
        }
        CpuBackend {
            slot,
            focus: None,
            g: vec![1.0; growth.len()],
            problem,
            growth,
            u_full: vec![0.0; n],
            work: vec![0.0; n],
            v_full: vec![0.0; n],
            tangent: None,
            frozen: None,
            kept: None,
            spare: None,
        }
    }

    /// Replaces K(u) by the fixed element matrices `k` (ELEMENT_MATRIX values per element), or
    /// goes back to the kernels with None.
    pub fn freeze_tangent(&mut self, k: Option<Vec<f64>>) {
        if let Some(k) = &k {
            assert_eq!(k.len(), ELEMENT_MATRIX * self.problem.mesh.n_elements());
        }
        self.frozen = k;
    }

    /// The fixed element matrices of `freeze_tangent`, where there are some.
    pub fn frozen_tangent(&self) -> Option<&[f64]> {
        self.frozen.as_deref()
    }

    /// Whether element tangents are kept (`Linearisation`) for the state of the last call.
    pub fn keeps_tangents(&self) -> bool {
        self.kept.is_some()
    }

    /// The colours the element sums run over: the focus's, else the mesh's.
    fn colours(&self) -> &[Vec<u32>] {
        self.focus
            .as_ref()
            .map_or(&self.problem.colours, |f| &f.colours)
    }

    /// Each element's place among the kept matrices.
    fn slot(&self) -> &[u32] {
        self.focus.as_ref().map_or(&self.slot, |f| &f.slot)
    }

    /// u_full = u expanded; the kept tangents are dropped unless they are K at u.
    fn set_state(&mut self, u: &[f64]) {
        self.problem.dofs.expand(u, &mut self.u_full);
        if self.kept.as_ref().is_some_and(|k| k.u_full != self.u_full) {
            self.spare = self.kept.take();
        }
    }

    /// The element matrices that stand for K at `u_full`: the frozen ones, or those kept.
    fn element_matrices(&self) -> Option<Stored<'_>> {
        let kept = |matrices| Stored {
            matrices,
            slot: Some(self.slot()),
        };
        match (&self.frozen, &self.kept) {
            (Some(k), _) => Some(Stored {
                matrices: ElementMatrices::Full(k),
                slot: None,
            }),
            (None, Some(k)) if k.upper => Some(kept(ElementMatrices::Upper(&k.matrices))),
            (None, Some(k)) => Some(kept(ElementMatrices::Full(&k.matrices))),
            (None, None) => None,
        }
    }

    /// Forms every element tangent at `u_full` and keeps them, where none stand for K there
    /// yet and they fit in `KEPT_TANGENT_BYTES`.
    fn keep_tangents(&mut self) -> Result<(), StateError> {
        let upper = self.problem.form == StressForm::Consistent;
        let (per_element, bytes) = if upper {
            let values = PACKED_ELEMENT_MATRIX;
            let rounded = ELEMENT_MATRIX * size_of::<f32>();
            (values, values * size_of::<f64>() + rounded)
        } else {
            (ELEMENT_MATRIX, ELEMENT_MATRIX * size_of::<f64>())
        };
        let n_elements: usize = self.colours().iter().map(Vec::len).sum();
        if self.element_matrices().is_some() || bytes * n_elements > KEPT_TANGENT_BYTES {
            return Ok(());
        }
        // Every value is written below.
        let spare = self.spare.take();
        let (mut matrices, mut rounded, mut u_full) = match spare {
            Some(s) if s.upper == upper => (s.matrices, s.rounded, s.u_full),
            _ => (Vec::new(), Vec::new(), Vec::new()),
        };
        matrices.resize(per_element * n_elements, 0.0);
        u_full.clone_from(&self.u_full);
        let c = self.constitutive();
        let order: Vec<u32> = self.colours().iter().flatten().copied().collect();
        matrices
            .par_chunks_mut(per_element)
            .zip(&order)
            .try_for_each(|(m, &e)| {
                let e = e as usize;
                let el = Self::element(&self.problem, &self.growth, &self.u_full, e);
                let k = kernels::element_tangent(c, &el)?;
                if upper {
                    m.iter_mut()
                        .zip(upper_triangle(k.as_flattened()))
                        .for_each(|(mi, ki)| *mi = ki);
                } else {
                    m.copy_from_slice(k.as_flattened());
                }
                Ok::<(), StateError>(())
            })?;
        if upper {
            rounded.resize(ELEMENT_MATRIX * n_elements, 0.0);
            (rounded
                .par_chunks_mut(ELEMENT_MATRIX)
                .zip(matrices.par_chunks(per_element)))
            .for_each(|(r, k)| rounded_whole(k, r));
        }
        self.kept = Some(Linearisation {
            u_full,
            matrices,
            upper,
            rounded,
        });
        Ok(())
    }

    /// y = K v at `u_full`: by the element matrices that stand for K there (the rounded
    /// copies where `rounded` and there are some), else by the kernels.
    fn product(&mut self, rounded: bool, v: &[f64], y: &mut [f64]) -> Result<(), StateError> {
        // Directions vanish at prescribed dofs.
        self.v_full.fill(0.0);
        for (f, &dof) in self.problem.dofs.dof_of_free().iter().enumerate() {
            self.v_full[dof as usize] = v[f];
        }
        let mut out = std::mem::take(&mut self.work);
        let matrices = match (&self.frozen, &self.kept) {
            (None, Some(k)) if rounded && !k.rounded.is_empty() => Some(Stored {
                matrices: ElementMatrices::RoundedSymmetric(&k.rounded),
                slot: Some(self.slot()),
            }),
            _ => self.element_matrices(),
        };
        let c = self.constitutive();
        let result = self.scatter_nodal(&mut out, |e| {
            let ve = nodal_vectors(&self.v_full, &self.problem.mesh.elements[e]);
            match matrices {
                Some(k) => {
                    let y = k.product(e, &std::array::from_fn(|l| ve[l / DIM][l % DIM]));
                    Ok(std::array::from_fn(|a| {
                        DVec3::new(y[DIM * a], y[DIM * a + 1], y[DIM * a + 2])
                    }))
                }
                None => {
                    let el = Self::element(&self.problem, &self.growth, &self.u_full, e);
                    kernels::element_tangent_product(c, &el, &ve)
                }
            }
        });
        self.problem.dofs.restrict(&out, y);
        self.work = out;
        result
    }

    /// Element e's tangent at `u_full`: from `element_matrices`, or the kernel's.
    fn tangent_of(&self, e: usize) -> Result<Box<[[f64; 24]; 24]>, StateError> {
        match self.element_matrices() {
            Some(k) => Ok(k.matrix(e)),
            None => kernels::element_tangent(
                self.constitutive(),
                &Self::element(&self.problem, &self.growth, &self.u_full, e),
            ),
        }
    }

    fn constitutive(&self) -> Constitutive<'_> {
        self.problem.constitutive()
    }

    fn element<'a>(
        problem: &'a MechanicsProblem,
        growth: &'a [TangentialGrowth],
        u_full: &[f64],
        e: usize,
    ) -> ElementData<'a> {
        ElementData {
            index: e,
            points: problem.geometry.element(e),
            growth: &growth[QPS * e..QPS * (e + 1)],
            u: nodal_vectors(u_full, &problem.mesh.elements[e]),
        }
    }

    /// Runs `kernel` on every element, colour by colour, and adds its `W` values per node to
    /// `out` (3 for a nodal vector, 9 for a nodal block).
    fn scatter<const W: usize, F>(&self, out: &mut [f64], kernel: F) -> Result<(), StateError>
    where
        F: Fn(usize) -> Result<[[f64; W]; NODES], StateError> + Sync,
    {
        out.fill(0.0);
        let target = DisjointWrites::new(out);
        let elements = &self.problem.mesh.elements;
        for colour in self.colours() {
            colour.par_iter().try_for_each(|&e| {
                let y = kernel(e as usize)?;
                for (a, &node) in elements[e as usize].iter().enumerate() {
                    for (l, &yl) in y[a].iter().enumerate() {
                        // Safety: elements of one colour share no node.
                        unsafe { target.add(W * node as usize + l, yl) };
                    }
                }
                Ok::<(), StateError>(())
            })?;
        }
        Ok(())
    }

    /// `scatter` of the nodal vectors `kernel` returns.
    fn scatter_nodal<F>(&self, out: &mut [f64], kernel: F) -> Result<(), StateError>
    where
        F: Fn(usize) -> Result<[DVec3; NODES], StateError> + Sync,
    {
        self.scatter::<DIM, _>(out, |e| kernel(e).map(|y| y.map(|v| v.to_array())))
    }
}

/// The element's nodal vectors of a full-length vector.
pub(crate) fn nodal_vectors(full: &[f64], nodes: &[u32; NODES]) -> [DVec3; NODES] {
    nodes.map(|n| {
        let i = DIM * n as usize;
        DVec3::new(full[i], full[i + 1], full[i + 2])
    })
}

impl Backend for CpuBackend {
    fn name(&self) -> &'static str {
        "cpu"
    }

    fn adapter(&self) -> String {
        format!(
            "CPU, {} threads (rayon), faer sparse factorisations",
            rayon::current_num_threads()
        )
    }

    fn problem(&self) -> &MechanicsProblem {
        &self.problem
    }

    fn set_growth_stretch(&mut self, g: &[f64]) {
        assert_eq!(g.len(), self.growth.len());
        self.g.copy_from_slice(g);
        for (q, (gq, &value)) in self.growth.iter_mut().zip(g).enumerate() {
            *gq = self.problem.growth_at(q, value);
        }
        if self.kept.is_some() {
            self.spare = self.kept.take();
        }
    }

    fn growth_stretch(&self) -> &[f64] {
        &self.g
    }

    fn residual(&mut self, u: &[f64], r: &mut [f64]) -> Result<(), StateError> {
        self.problem.dofs.expand(u, &mut self.u_full);
        let mut out = std::mem::take(&mut self.work);
        let c = self.constitutive();
        let result = self.scatter_nodal(&mut out, |e| {
            kernels::element_residual(
                c,
                &Self::element(&self.problem, &self.growth, &self.u_full, e),
            )
        });
        self.problem.dofs.restrict(&out, r);
        self.work = out;
        result
    }

    fn energy(&mut self, u: &[f64]) -> Result<f64, StateError> {
        self.problem.dofs.expand(u, &mut self.u_full);
        let c = self.constitutive();
        let energy = |e: usize| {
            kernels::element_energy(
                c,
                &Self::element(&self.problem, &self.growth, &self.u_full, e),
            )
        };
        let per_element: Vec<Result<f64, StateError>> = match &self.focus {
            Some(f) => f.elements.par_iter().map(|&e| energy(e as usize)).collect(),
            None => (0..self.problem.mesh.n_elements())
                .into_par_iter()
                .map(energy)
                .collect(),
        };
        // Summed in element order, and an inverted state reported by its lowest inverted
        // element (as the GPU backend does), so that neither depends on the thread count.
        per_element.into_iter().sum()
    }

    fn apply_tangent(&mut self, u: &[f64], v: &[f64], y: &mut [f64]) -> Result<(), StateError> {
        self.set_state(u);
        self.product(false, v, y)
    }

    fn focus(&mut self, elements: Option<&[u32]>) {
        self.spare = self.kept.take().or(self.spare.take());
        self.focus = elements.map(|elements| {
            let colours = self.problem.colours_within(elements);
            let mut slot = vec![u32::MAX; self.problem.mesh.n_elements()];
            for (s, &e) in colours.iter().flatten().enumerate() {
                slot[e as usize] = s as u32;
            }
            let mut elements = elements.to_vec();
            elements.sort_unstable();
            Focus {
                colours,
                elements,
                slot,
            }
        });
    }

    /// With the kept tangents rounded to f32 where there are some for u: within 1e-7 of K v,
    /// in a third of the time (`element_matrix`).
    fn apply_preconditioner_tangent(
        &mut self,
        u: &[f64],
        v: &[f64],
        y: &mut [f64],
    ) -> Result<(), StateError> {
        self.set_state(u);
        self.product(true, v, y)
    }

    fn block_diagonal(&mut self, u: &[f64], blocks: &mut [f64]) -> Result<(), StateError> {
        self.set_state(u);
        self.keep_tangents()?;
        let mut out = vec![0.0; 3 * self.u_full.len()];
        let result = self.scatter::<9, _>(&mut out, |e| {
            let k = self.tangent_of(e)?;
            Ok(std::array::from_fn(|a| {
                std::array::from_fn(|l| k[3 * a + l % 3][3 * a + l / 3])
            }))
        });
        blocks.copy_from_slice(&out);
        result
    }

    fn galerkin_operator(
        &mut self,
        u: &[f64],
        coarse: &Mesh,
        transfer: &Transfer,
    ) -> Option<Result<Vec<f64>, StateError>> {
        self.set_state(u);
        if let Err(e) = self.keep_tangents() {
            return Some(Err(e));
        }
        let p = &self.problem;
        Some(galerkin::coarsen(
            |e| self.tangent_of(e),
            &p.mesh,
            &p.dofs,
            coarse,
            transfer,
        ))
    }

    fn assemble_tangent(&mut self, u: &[f64]) -> Option<Result<&SparseMatrix, StateError>> {
        self.set_state(u);
        let mut tangent = (self.tangent.take())
            .unwrap_or_else(|| SparseMatrix::zeros(self.problem.pattern().clone()));
        tangent.values.fill(0.0);
        let target = DisjointWrites::new(&mut tangent.values);
        let problem = &self.problem;
        let result = problem.colours.iter().try_for_each(|colour| {
            colour.par_iter().try_for_each(|&e| {
                let e = e as usize;
                let k = self.tangent_of(e)?;
                let nodes = &problem.mesh.elements[e];
                let free: [Option<usize>; 24] = std::array::from_fn(|l| {
                    problem.dofs.free(DIM * nodes[l / DIM] as usize + l % DIM)
                });
                for (lb, col) in free.iter().enumerate() {
                    let Some(col) = *col else { continue };
                    for (la, row) in free.iter().enumerate() {
                        let Some(row) = *row else { continue };
                        // Safety: entry (row, col) couples two nodes of this element only.
                        unsafe { target.add(problem.pattern().position(row, col), k[la][lb]) };
                    }
                }
                Ok(())
            })
        });
        let tangent = self.tangent.insert(tangent);
        Some(result.map(|()| &*tangent))
    }
}
