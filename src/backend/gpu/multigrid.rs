//! The levels of `linalg::vcycle`'s V-cycle on the device, under device CG. The host's
//! `Multigrid` (`backend::levels::MultigridLevels`) stays the source of every level's state: its `setup` restricts u, g and the drag
//! to the coarser levels, fits each smoother's λ_max and factors the coarsest level. Here the
//! levels above the coarsest are mirrored on the device — by GPU backends (re-discretised
//! levels) or by the host's Galerkin element matrices (`DeviceElementMatrices`) — each in a
//! space of its own that shares the Krylov method's batch, with the host's nodal blocks
//! inverted in it, joined by `DeviceTransfer`; one cycle reads back only the coarsest level's
//! right-hand side, solves it with the host's factorisation and writes the correction back.

use super::GpuBackend;
use super::device::GpuUnavailable;
use super::element_matrix::DeviceElementMatrices;
use super::space::{DeviceOperator, DeviceSpace, ElementOperator, Jacobi};
use super::transfer::DeviceTransfer;
use crate::backend::levels::MultigridLevels;
use crate::backend::{Backend, MechanicsProblem};
use crate::fem::dofs::{DIM, DofMap};
use crate::linalg::jacobi::nodal_inverse_blocks;
use crate::linalg::vcycle::{Levels, VCycle};
use crate::linalg::{LinearOperator, Preconditioner};
use std::convert::Infallible;

/// A level's tangent on the device.
enum LevelOperator {
    /// Its own element kernels at the restricted state.
    Rediscretised(Box<GpuBackend>),
    /// The host's Pᵀ K P.
    Galerkin(Box<DeviceElementMatrices>),
}

impl LevelOperator {
    fn as_operator(&self) -> &dyn DeviceOperator {
        match self {
            LevelOperator::Rediscretised(backend) => backend.as_ref(),
            LevelOperator::Galerkin(matrices) => matrices.as_ref(),
        }
    }
}

pub struct DeviceMultigrid {
    pub cycle: VCycle<DeviceSpace>,
    /// The operators of the levels between the finest and the coarsest.
    operators: Vec<LevelOperator>,
    /// transfers[l] joins level l + 1 to level l (level 0 the finest).
    transfers: Vec<DeviceTransfer>,
    coarsest: DofMap,
}

/// 1 at the free dofs of `dofs`, over all of them.
pub fn free_mask(dofs: &DofMap) -> Vec<f64> {
    let mut mask = vec![0.0; dofs.n_dofs()];
    for &d in dofs.dof_of_free() {
        mask[d as usize] = 1.0;
    }
    mask
}

impl DeviceMultigrid {
    /// The device levels of `host` below the finest level, whose space is `fine` (the Krylov
    /// method's).
    pub fn new(fine: &mut DeviceSpace, host: &dyn MultigridLevels) -> Result<Self, GpuUnavailable> {
        let states = host.coarse_levels();
        let (_, above) = states.split_last().expect("a coarser level");
        let mut operators = Vec::new();
        for state in above {
            let p = state.problem;
            operators.push(match state.element_matrices {
                Some(_) => LevelOperator::Galerkin(Box::new(DeviceElementMatrices::new(
                    fine.gpu(),
                    &p.mesh,
                    &p.colours,
                )?)),
                None => {
                    let mut problem =
                        MechanicsProblem::new(p.mesh.clone(), p.dofs.clone(), p.material, p.form)
                            .map_err(|e| GpuUnavailable(format!("a coarse multigrid level: {e}")))?;
                    problem.element = p.element;
                    LevelOperator::Rediscretised(Box::new(GpuBackend::new_on(
                        fine.gpu().clone(),
                        problem,
                    )?))
                }
            });
        }
        let mut spaces = Vec::new();
        for state in &states {
            let n = state.problem.dofs.n_dofs();
            let mut space = fine.coarser(n, 3 * n)?;
            let mask = space.mask.clone();
            space.upload(&mask, &free_mask(&state.problem.dofs));
            spaces.push(space);
        }
        let transfers = (states.iter())
            .map(|s| DeviceTransfer::new(fine.gpu(), s.transfer, DIM))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(DeviceMultigrid {
            cycle: VCycle::new(fine, spaces, host.fine_chebyshev().0),
            coarsest: states.last().expect("a coarser level").problem.dofs.clone(),
            operators,
            transfers,
        })
    }

    /// Whether these device levels mirror `host` (the same level sizes and coarse operators).
    pub fn mirrors(&self, host: &dyn MultigridLevels) -> bool {
        let sizes = (self.cycle.spaces()).map(|s| s.n);
        let host_sizes = host
            .coarse_levels()
            .into_iter()
            .map(|s| s.problem.dofs.n_dofs());
        let galerkin =
            (self.operators.iter()).map(|operator| matches!(operator, LevelOperator::Galerkin(_)));
        let host_galerkin = host
            .coarse_levels()
            .into_iter()
            .map(|s| s.element_matrices.is_some());
        self.cycle.levels() == host.levels()
            && sizes.eq(host_sizes)
            && galerkin.eq(host_galerkin.take(self.operators.len()))
    }

    /// Takes the levels' states (or Galerkin matrices), nodal blocks and smoothers from the
    /// host's last `setup`; the finest level's inverse blocks and shift are the Krylov
    /// method's (already in its space).
    pub fn update(&mut self, host: &dyn MultigridLevels) {
        let (polynomial, lambda) = host.fine_chebyshev();
        self.cycle.set_lambda_max(0, polynomial, lambda);
        for (l, (operator, state)) in (self.operators.iter_mut())
            .zip(host.coarse_levels())
            .enumerate()
        {
            let dofs = &state.problem.dofs;
            match operator {
                LevelOperator::Rediscretised(backend) => {
                    backend.set_growth_stretch(state.g);
                    backend.set_state(state.u);
                }
                LevelOperator::Galerkin(matrices) => {
                    matrices.set_matrices(state.element_matrices.expect("mirrored"));
                }
            }
            let inverse = nodal_inverse_blocks(dofs, state.blocks, state.shift, true);
            let mut shift = vec![0.0; dofs.n_dofs()];
            if let Some(s) = state.shift {
                dofs.expand(s, &mut shift);
            }
            let space = self.cycle.space_mut(l + 1);
            let (inverse_buffer, shift_buffer) = (space.inverse.clone(), space.shift.clone());
            space.upload(&inverse_buffer, &inverse);
            space.upload(&shift_buffer, &shift);
            let (polynomial, lambda) = state.chebyshev.expect("a smoother above the coarsest");
            self.cycle.set_lambda_max(l + 1, polynomial, lambda);
        }
    }

    /// The levels as the cycle applies them, the finest smoothing with `fine` and the coarsest
    /// solved by `host`'s factorisation.
    pub fn levels<'a>(
        &'a mut self,
        fine: &'a dyn DeviceOperator,
        host: &'a dyn MultigridLevels,
    ) -> (&'a mut VCycle<DeviceSpace>, DeviceLevels<'a>) {
        let levels = DeviceLevels {
            fine,
            operators: &self.operators,
            transfers: &mut self.transfers,
            coarsest: &self.coarsest,
            host,
        };
        (&mut self.cycle, levels)
    }
}

/// What the device's V-cycle applies (`linalg::vcycle::Levels`).
pub struct DeviceLevels<'a> {
    fine: &'a dyn DeviceOperator,
    operators: &'a [LevelOperator],
    transfers: &'a mut [DeviceTransfer],
    coarsest: &'a DofMap,
    host: &'a dyn MultigridLevels,
}

impl Levels<DeviceSpace> for DeviceLevels<'_> {
    type Error = Infallible;

    fn apply(
        &mut self,
        l: usize,
        space: &mut DeviceSpace,
        x: &wgpu::Buffer,
        y: &mut wgpu::Buffer,
    ) -> Result<(), Infallible> {
        let operator = match l {
            0 => self.fine,
            l => self.operators[l - 1].as_operator(),
        };
        ElementOperator(operator).apply(space, x, y)
    }

    fn scale(&mut self, _: usize, space: &mut DeviceSpace, r: &wgpu::Buffer, z: &mut wgpu::Buffer) {
        let Ok(()) = Jacobi { blocks: true }.apply(space, r, z);
    }

    fn restrict(
        &mut self,
        l: usize,
        (fine_space, fine): (&mut DeviceSpace, &wgpu::Buffer),
        (coarse_space, coarse): (&mut DeviceSpace, &mut wgpu::Buffer),
    ) {
        let gpu = fine_space.gpu().clone();
        let mask = coarse_space.mask.clone();
        let mut encoder = fine_space.encoder();
        self.transfers[l].record_restrict(&gpu, &mut encoder, [fine, coarse, &mask]);
    }

    fn prolong_add(
        &mut self,
        l: usize,
        (_, coarse): (&mut DeviceSpace, &wgpu::Buffer),
        (fine_space, fine): (&mut DeviceSpace, &mut wgpu::Buffer),
    ) {
        let gpu = fine_space.gpu().clone();
        let mask = fine_space.mask.clone();
        let mut encoder = fine_space.encoder();
        self.transfers[l].record_prolong_add(&gpu, &mut encoder, [coarse, fine, &mask]);
    }

    /// Submits the work so far, solves on the host and writes x.
    fn solve_coarsest(&mut self, space: &mut DeviceSpace, b: &wgpu::Buffer, x: &mut wgpu::Buffer) {
        let dofs = self.coarsest;
        let mut full = vec![0.0; dofs.n_dofs()];
        space.download(b, &mut full);
        let mut free = vec![0.0; dofs.n_free()];
        dofs.restrict(&full, &mut free);
        self.host.solve_coarsest(&mut free);
        dofs.expand(&free, &mut full);
        space.upload(x, &full);
    }
}
