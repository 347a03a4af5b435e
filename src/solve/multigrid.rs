//! The geometric multigrid V-cycle that preconditions the matrix-free Krylov solves.
//!
//! Levels come from `mesh::hierarchy`: the case's mesh, then coarser ones by every other grid
//! line. A coarser level's operator is one of (`CoarseOperator`)
//! - the Galerkin product Pᵀ K P of the next finer level's (`fem::galerkin`), held as element
//!   matrices: positive definite wherever the finest K is; formed from the finest level's
//!   element tangents once per set-up (on the host, for the GPU backend too);
//! - re-discretised: its own element kernels at the finer state restricted to it — u injected
//!   (coarse nodes are fine nodes), the growth stretch g averaged over the finer element at
//!   each coarse quadrature point. Matrix-free, with no pass over the finest elements; but
//!   after a fold snaps through, a coarse level's tangent turns indefinite before the fine one
//!   does.
//!
//! The drag's lumped diagonal (where there is one) is restricted by Pᵀ, which is the coarse
//! mesh's lumped mass again since P reproduces constants. On every level but the coarsest, the
//! smoother is the Chebyshev polynomial in the nodal-block-Jacobi-scaled tangent
//! (`matrix_free`); the coarsest is assembled and factored (faer).
//!
//! One V-cycle for K x = b, at each level from x = 0:
//!   x ← S b;  x ← x + P V(Pᵀ (b − K x));  x ← x + S (b − K x)
//! with S the same fixed polynomial before and after, so the cycle is a symmetric operator for
//! a symmetric K and CG can use it. Under device CG, `backend::gpu::multigrid` runs the same
//! cycle on the device from this set-up (`backend::levels::MultigridLevels`).

use super::diagonal::{Diagonal, add_to_product};
use super::matrix_free::{LAMBDA_MARGIN, LANCZOS_STEPS, MatrixFree, Preconditioner};
use crate::backend::cpu::CpuBackend;
use crate::backend::levels::{LevelState, MultigridLevels};
use crate::backend::{Backend, MechanicsProblem, StateError};
use crate::fem::dofs::{DIM, DofMap};
use crate::fem::hex::{NODES, QPS};
use crate::fem::ordering::nested_dissection;
use crate::linalg::HostSpace;
use crate::linalg::chebyshev::ChebyshevPolynomial;
use crate::linalg::direct::{DirectSolver, FactorError, Symmetry};
use crate::linalg::jacobi::Inverse;
use crate::linalg::lanczos;
use crate::linalg::vcycle::{Levels, VCycle};
use crate::mesh::hierarchy::{Hierarchy, Transfer};
use crate::physics::mechanics::StressForm;
use crate::solve::coupled::DragAssembly;

/// P between the free dofs of two levels: one row per finer free dof.
struct DofTransfer {
    offsets: Vec<u32>,
    coarse: Vec<u32>,
    weights: Vec<f64>,
}

impl DofTransfer {
    /// The nodal P of `t` per displacement component, over the free dofs (a prescribed coarse
    /// dof is zero in every correction, so it drops out).
    fn new(t: &Transfer, fine: &DofMap, coarse: &DofMap) -> Self {
        let mut offsets = vec![0];
        let (mut cols, mut weights) = (Vec::new(), Vec::new());
        for &dof in fine.dof_of_free() {
            let (node, c) = (dof as usize / DIM, dof as usize % DIM);
            for (j, w) in t.row(node) {
                if let Some(f) = coarse.free(DIM * j + c) {
                    cols.push(f as u32);
                    weights.push(w);
                }
            }
            offsets.push(cols.len() as u32);
        }
        DofTransfer {
            offsets,
            coarse: cols,
            weights,
        }
    }

    fn row(&self, i: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        let range = self.offsets[i] as usize..self.offsets[i + 1] as usize;
        self.coarse[range.clone()]
            .iter()
            .zip(&self.weights[range])
            .map(|(&c, &w)| (c as usize, w))
    }

    /// fine += P coarse.
    fn prolong_add(&self, coarse: &[f64], fine: &mut [f64]) {
        for (i, f) in fine.iter_mut().enumerate() {
            *f += self.row(i).map(|(j, w)| w * coarse[j]).sum::<f64>();
        }
    }

    /// coarse = Pᵀ fine.
    fn restrict(&self, fine: &[f64], coarse: &mut [f64]) {
        coarse.fill(0.0);
        for (i, &f) in fine.iter().enumerate() {
            for (j, w) in self.row(i) {
                coarse[j] += w * f;
            }
        }
    }
}

/// A coarser level: its own problem on the CPU, and what restricts the finer state to it.
struct CoarseLevel {
    backend: CpuBackend,
    /// From this level to the next finer one, over free dofs …
    transfer: DofTransfer,
    /// … and over nodes (the device's twin uses this one).
    nodal_transfer: Transfer,
    /// The finer free dof at each of this level's free dofs (same node, same component).
    injection: Vec<usize>,
    /// Per element, the finer element at each corner (the one holding quadrature point a).
    corner_child: Vec<[usize; NODES]>,
    u: Vec<f64>,
    g: Vec<f64>,
    /// The drag's diagonal, restricted.
    shift: Option<Vec<f64>>,
    /// The nodal 3 × 3 blocks of this level's tangent (drag excluded) that its smoother
    /// inverts, and their inverse with the drag; none on the coarsest level.
    blocks: Vec<f64>,
    inverse: Option<Inverse>,
}

/// What the V-cycle applies on the host (`linalg::vcycle`): the finest level's backend at u and
/// the coarser levels' CPU backends at their restricted states, each K as preconditioners
/// apply it (`Backend::apply_preconditioner_tangent`) with the drag's diagonal.
struct HostLevels<'a> {
    fine: &'a mut dyn Backend,
    u: &'a [f64],
    fine_inverse: &'a Inverse,
    coarse: &'a mut [CoarseLevel],
    direct: &'a DirectSolver,
}

impl Levels<HostSpace> for HostLevels<'_> {
    type Error = StateError;

    fn apply(
        &mut self,
        l: usize,
        _: &mut HostSpace,
        x: &Vec<f64>,
        y: &mut Vec<f64>,
    ) -> Result<(), StateError> {
        if l == 0 {
            return self.fine.apply_preconditioner_tangent(self.u, x, y);
        }
        let level = &mut self.coarse[l - 1];
        level.backend.apply_preconditioner_tangent(&level.u, x, y)?;
        if let Some(shift) = &level.shift {
            add_to_product(y, x, shift);
        }
        Ok(())
    }

    fn scale(&mut self, l: usize, _: &mut HostSpace, r: &Vec<f64>, z: &mut Vec<f64>) {
        let inverse = match l {
            0 => self.fine_inverse,
            l => self.coarse[l - 1]
                .inverse
                .as_ref()
                .expect("above the coarsest"),
        };
        inverse.apply(r, z);
    }

    fn restrict(
        &mut self,
        l: usize,
        (_, fine): (&mut HostSpace, &Vec<f64>),
        (_, coarse): (&mut HostSpace, &mut Vec<f64>),
    ) {
        self.coarse[l].transfer.restrict(fine, coarse);
    }

    fn prolong_add(
        &mut self,
        l: usize,
        (_, coarse): (&mut HostSpace, &Vec<f64>),
        (_, fine): (&mut HostSpace, &mut Vec<f64>),
    ) {
        self.coarse[l].transfer.prolong_add(coarse, fine);
    }

    fn solve_coarsest(&mut self, _: &mut HostSpace, b: &Vec<f64>, x: &mut Vec<f64>) {
        x.copy_from_slice(b);
        self.direct.solve_in_place(x);
    }
}

/// Why the V-cycle could not be set up at a state.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    #[error("{0}")]
    State(StateError),
    #[error("the coarsest level's {0}")]
    Factor(FactorError),
    #[error(
        "Galerkin coarse operators need the finest level's element tangents, which the {0} backend does not form: use solver.coarse_operator = \"rediscretised\""
    )]
    NoElementTangents(&'static str),
}

impl From<StateError> for SetupError {
    fn from(e: StateError) -> Self {
        SetupError::State(e)
    }
}

impl From<FactorError> for SetupError {
    fn from(e: FactorError) -> Self {
        SetupError::Factor(e)
    }
}

pub struct Multigrid {
    /// Coarser levels, the next coarser first.
    coarse: Vec<CoarseLevel>,
    /// The finest level's nodal-block-Jacobi inverse at the state of the last `prepare`.
    fine_inverse: Option<Inverse>,
    cycle: VCycle<HostSpace>,
    direct: DirectSolver,
    /// Room for the coarsest level's tangent with the drag.
    drag_assembly: Option<DragAssembly>,
    operator: CoarseOperator,
    /// Every smoother's polynomial.
    polynomial: ChebyshevPolynomial,
    /// `prepare` sets up at every `setup_every`-th call; `uses` counts the calls since the
    /// last set-up (none: no set-up yet, or `renew` called).
    setup_every: usize,
    uses: Option<usize>,
    setups: usize,
}

/// How a coarser level's tangent is made from the next finer level.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CoarseOperator {
    /// Pᵀ K P (`fem::galerkin`): positive definite wherever the finest tangent is.
    Galerkin,
    /// The level's own element kernels at the restricted state (matrix-free, on the device
    /// too).
    Rediscretised,
}

impl Multigrid {
    /// The levels of `hierarchy` below its finest, whose problem is `fine` (same material,
    /// stress form and element; the standard constraints on every level). At least two levels.
    /// The smoothers' polynomial is `ChebyshevPolynomial::for_material` (`with_polynomial`
    /// sets another).
    pub fn new(
        hierarchy: &Hierarchy,
        fine: &MechanicsProblem,
        operator: CoarseOperator,
    ) -> Result<Multigrid, String> {
        if hierarchy.levels.len() < 2 {
            return Err("the mesh does not coarsen: multigrid needs at least two levels".into());
        }
        let mut coarse = Vec::new();
        let mut finer_dofs = fine.dofs.clone();
        let mut finer_mesh = fine.mesh.clone();
        for pair in hierarchy.levels.windows(2) {
            let transfer = pair[0].from_coarser.as_ref().expect("a coarser level");
            let mesh = pair[1].mesh.clone();
            let dofs = DofMap::mechanics(&mesh);
            let mut problem = MechanicsProblem::new(mesh.clone(), dofs, fine.material, fine.form)
                .map_err(|e| format!("a coarse multigrid level: {e}"))?;
            problem.element = fine.element;
            let fine_node = transfer.injection();
            let injection = problem
                .dofs
                .dof_of_free()
                .iter()
                .map(|&d| {
                    let (node, c) = (d as usize / DIM, d as usize % DIM);
                    finer_dofs
                        .free(DIM * fine_node[node] + c)
                        .expect("the same constraints on the same point")
                })
                .collect();
            let mut corner_child = vec![[usize::MAX; NODES]; mesh.n_elements()];
            for (e, &parent) in transfer.parent.iter().enumerate() {
                for (a, &corner) in mesh.elements[parent as usize].iter().enumerate() {
                    if finer_mesh.elements[e][a] as usize == fine_node[corner as usize] {
                        corner_child[parent as usize][a] = e;
                    }
                }
            }
            let n = problem.dofs.n_free();
            let n_qps = problem.n_qps();
            coarse.push(CoarseLevel {
                transfer: DofTransfer::new(transfer, &finer_dofs, &problem.dofs),
                nodal_transfer: transfer.clone(),
                injection,
                corner_child,
                u: vec![0.0; n],
                g: vec![1.0; n_qps],
                shift: None,
                blocks: Vec::new(),
                inverse: None,
                backend: CpuBackend::new(problem),
            });
            finer_dofs = coarse
                .last()
                .expect("pushed")
                .backend
                .problem()
                .dofs
                .clone();
            finer_mesh = mesh;
        }
        let last = coarse.last().expect("two levels").backend.problem();
        let direct = match fine.form {
            StressForm::Consistent => DirectSolver::new(
                Symmetry::Symmetric,
                Some(nested_dissection(&last.mesh, &last.dofs)),
            ),
            StressForm::Paper => DirectSolver::new(Symmetry::General, None),
        };
        let polynomial = ChebyshevPolynomial::for_material(&fine.material);
        let spaces = (coarse.iter())
            .map(|level| HostSpace::new(level.u.len()))
            .collect();
        let cycle = VCycle::new(&mut HostSpace::new(fine.dofs.n_free()), spaces, polynomial);
        Ok(Multigrid {
            coarse,
            fine_inverse: None,
            cycle,
            setup_every: 1,
            uses: None,
            setups: 0,
            direct,
            drag_assembly: None,
            operator,
            polynomial,
        })
    }

    /// Set up at every `every`-th `prepare` only (at least 1).
    pub fn with_setup_every(mut self, every: usize) -> Self {
        self.setup_every = every.max(1);
        self
    }

    /// At every how many solves the V-cycle is set up.
    pub fn setup_every(&self) -> usize {
        self.setup_every
    }

    /// Set-ups so far.
    pub fn setups(&self) -> usize {
        self.setups
    }

    /// The V-cycle for a solve at u: set up there, or the last one where it is to be reused.
    pub fn prepare(&mut self, fine: &mut dyn Backend, u: &[f64]) -> Result<(), SetupError> {
        match self.uses {
            Some(uses) if uses < self.setup_every => {
                // The same polynomials over the fine blocks at u, as the device's do.
                self.uses = Some(uses + 1);
                let inverse = MatrixFree::inverse(Preconditioner::BlockJacobi, fine, u)?;
                self.fine_inverse = Some(inverse);
                Ok(())
            }
            _ => {
                self.setup(fine, u)?;
                self.uses = Some(1);
                Ok(())
            }
        }
    }

    /// The next `prepare` sets up afresh.
    pub fn renew(&mut self) {
        self.uses = None;
    }

    /// The same levels, smoothed by `polynomial`.
    pub fn with_polynomial(mut self, polynomial: ChebyshevPolynomial) -> Self {
        self.polynomial = polynomial;
        self
    }

    pub fn polynomial(&self) -> ChebyshevPolynomial {
        self.polynomial
    }

    pub fn operator(&self) -> CoarseOperator {
        self.operator
    }

    /// The level operators at the finest state u: states restricted, smoothers fitted, the
    /// coarsest tangent factored.
    pub fn setup(&mut self, fine: &mut dyn Backend, u: &[f64]) -> Result<(), SetupError> {
        self.setups += 1;
        self.fine_inverse = Some(MatrixFree::inverse(Preconditioner::BlockJacobi, fine, u)?);
        let mut finer_u = u.to_vec();
        let mut finer_g = fine.growth_stretch().to_vec();
        let mut finer_shift = fine.tangent_shift().map(<[f64]>::to_vec);
        let last = self.coarse.len() - 1;
        for l in 0..self.coarse.len() {
            let (finer, rest) = self.coarse.split_at_mut(l);
            let level = &mut rest[0];
            level.u = level.injection.iter().map(|&f| finer_u[f]).collect();
            for (e, children) in level.corner_child.iter().enumerate() {
                for (q, &child) in children.iter().enumerate() {
                    let g = &finer_g[QPS * child..QPS * (child + 1)];
                    level.g[QPS * e + q] = g.iter().sum::<f64>() / QPS as f64;
                }
            }
            level.backend.set_growth_stretch(&level.g);
            if self.operator == CoarseOperator::Galerkin {
                let mesh = level.backend.problem().mesh.clone();
                let k = match finer.last_mut() {
                    None => fine
                        .galerkin_operator(u, &mesh, &level.nodal_transfer)
                        .ok_or(SetupError::NoElementTangents(fine.name()))?,
                    Some(f) => f
                        .backend
                        .galerkin_operator(&f.u, &mesh, &level.nodal_transfer)
                        .expect("the CPU backend forms element tangents"),
                }?;
                level.backend.freeze_tangent(Some(k));
            }
            level.shift = finer_shift.as_ref().map(|s| {
                let mut c = vec![0.0; level.u.len()];
                level.transfer.restrict(s, &mut c);
                c
            });
            if l < last {
                level
                    .blocks
                    .resize(level.backend.problem().dofs.n_dofs() * 3, 0.0);
                level.backend.block_diagonal(&level.u, &mut level.blocks)?;
                let dofs = &level.backend.problem().dofs;
                level.inverse = Some(Inverse::blocks(dofs, &level.blocks, level.shift.as_deref()));
            }
            finer_u.clone_from(&level.u);
            finer_g.clone_from(&level.g);
            finer_shift.clone_from(&level.shift);
        }
        self.fit_smoothers(fine, u)?;
        let level = self.coarse.last_mut().expect("two levels");
        let zeros = vec![0.0; level.u.len()];
        let mut drag;
        let op: &mut dyn Backend = match &level.shift {
            Some(coefficient) => {
                drag = Diagonal::drag(
                    &mut level.backend,
                    coefficient,
                    &zeros,
                    &mut self.drag_assembly,
                );
                &mut drag
            }
            None => &mut level.backend,
        };
        let k = op
            .assemble_tangent(&level.u)
            .expect("the CPU backend assembles")?;
        self.direct.factor(k)?;
        Ok(())
    }

    /// Each smoother's λ_max of D⁻¹K, with a margin, by Lanczos on its level.
    fn fit_smoothers(&mut self, fine: &mut dyn Backend, u: &[f64]) -> Result<(), StateError> {
        let fine_space = &mut HostSpace::new(u.len());
        for l in 0..self.coarse.len() {
            let n = if l == 0 {
                u.len()
            } else {
                self.coarse[l - 1].u.len()
            };
            let mut levels = HostLevels {
                fine: &mut *fine,
                u,
                fine_inverse: self.fine_inverse.as_ref().expect("set above"),
                coarse: &mut self.coarse,
                direct: &self.direct,
            };
            let start = (l, lanczos::start(n));
            let largest =
                (self.cycle).largest_eigenvalue(fine_space, &mut levels, start, LANCZOS_STEPS)?;
            (self.cycle).set_lambda_max(l, self.polynomial, LAMBDA_MARGIN * largest);
        }
        Ok(())
    }

    /// z = V r: one V-cycle at the state of the last `setup`.
    pub fn apply(
        &mut self,
        fine: &mut dyn Backend,
        u: &[f64],
        r: &Vec<f64>,
        z: &mut Vec<f64>,
    ) -> Result<(), StateError> {
        let mut levels = HostLevels {
            fine,
            u,
            fine_inverse: self.fine_inverse.as_ref().expect("setup before apply"),
            coarse: &mut self.coarse,
            direct: &self.direct,
        };
        (self.cycle).apply(&mut HostSpace::new(r.len()), &mut levels, r, z)
    }
}

impl MultigridLevels for Multigrid {
    fn levels(&self) -> usize {
        self.coarse.len() + 1
    }

    fn fine_chebyshev(&self) -> (ChebyshevPolynomial, f64) {
        self.cycle.smoother(0)
    }

    fn coarse_levels(&self) -> Vec<LevelState<'_>> {
        let last = self.coarse.len() - 1;
        (self.coarse.iter().enumerate())
            .map(|(l, level)| LevelState {
                problem: level.backend.problem(),
                u: &level.u,
                g: &level.g,
                shift: level.shift.as_deref(),
                element_matrices: level.backend.frozen_tangent(),
                blocks: &level.blocks,
                chebyshev: (l < last).then(|| self.cycle.smoother(l + 1)),
                transfer: &level.nodal_transfer,
            })
            .collect()
    }

    fn solve_coarsest(&self, x: &mut [f64]) {
        self.direct.solve_in_place(x);
    }
}
