//! Sparse direct factorisations (faer 0.24) with the symbolic analysis kept across
//! refactorisations: intranode Bunch–Kaufman LBLᵀ for symmetric (possibly indefinite) tangents,
//! LU with partial pivoting for nonsymmetric ones.
//!
//! The factorisations index with usize: the factor of a paper-resolution tangent (a million
//! dofs) holds more than 2³¹ entries, past what 32-bit indices address.
//!
//! The LBLᵀ factor is computed and applied in f32: it serves as the preconditioner of an f64
//! GMRES (`solve::linear`), which restores full accuracy in a few iterations, and it halves the
//! factor's memory traffic and time.

use super::sparse::SparseMatrix;
use crate::fem::sparsity::Pattern;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::solvers::SolveCore;
use faer::perm::PermRef;
use faer::sparse::linalg::cholesky::{self, SymbolicCholesky, SymmetricOrdering};
use faer::sparse::linalg::solvers::{Lu, SymbolicLu};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Symmetry {
    Symmetric,
    General,
}

#[derive(Debug, Clone, PartialEq)]
pub struct FactorError(pub String);

impl std::fmt::Display for FactorError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "sparse factorisation failed: {}", self.0)
    }
}

enum Numeric {
    None,
    Lblt {
        l_values: Vec<f32>,
        subdiag: Vec<f32>,
        perm_fwd: Vec<usize>,
        perm_inv: Vec<usize>,
    },
    Lu(Box<Lu<usize, f64>>),
}

/// A factorisation of matrices that share one sparsity pattern.
pub struct DirectSolver {
    symmetry: Symmetry,
    par: Par,
    /// The shared pattern's column pointers and row indices, as the factorisations index.
    pattern: Option<(Vec<usize>, Vec<usize>)>,
    symbolic_cholesky: Option<SymbolicCholesky<usize>>,
    symbolic_lu: Option<SymbolicLu<usize>>,
    /// Fill-reducing order for the symmetric factorisation: entry k is the k-th pivot.
    ordering: Option<(Vec<usize>, Vec<usize>)>,
    numeric: Numeric,
    /// Number of numeric factorisations so far.
    pub factorizations: usize,
}

impl DirectSolver {
    /// `ordering` (the k-th pivot's index, for each k) replaces minimum degree in the symmetric
    /// factorisation; LU orders its columns itself (COLAMD).
    pub fn new(symmetry: Symmetry, ordering: Option<Vec<u32>>) -> Self {
        let ordering = ordering.map(|fwd| {
            let fwd: Vec<usize> = fwd.iter().map(|&i| i as usize).collect();
            let mut inv = vec![0; fwd.len()];
            for (k, &i) in fwd.iter().enumerate() {
                inv[i] = k;
            }
            (fwd, inv)
        });
        DirectSolver {
            symmetry,
            par: Par::rayon(rayon::current_num_threads()),
            pattern: None,
            symbolic_cholesky: None,
            symbolic_lu: None,
            ordering,
            numeric: Numeric::None,
            factorizations: 0,
        }
    }

    /// Entries of the LBLᵀ factor, once the symmetric analysis is done (4 bytes each, in f32).
    pub fn factor_entries(&self) -> Option<usize> {
        self.symbolic_cholesky.as_ref().map(|s| s.len_val())
    }

    pub fn is_factored(&self) -> bool {
        !matches!(self.numeric, Numeric::None)
    }

    /// The symbolic analysis of the pattern that every later `factor` shares (done by the first
    /// `factor` where not called before).
    pub fn analyse(&mut self, pattern: &Pattern) -> Result<(), FactorError> {
        let n = pattern.n;
        let (col_ptr, row_idx) = self.pattern.get_or_insert_with(|| {
            let wide = |v: &[u32]| v.iter().map(|&i| i as usize).collect();
            (wide(&pattern.col_ptr), wide(&pattern.row_idx))
        });
        let sym = SymbolicSparseColMatRef::new_checked(n, n, col_ptr, None, row_idx);
        let failed = |e: faer::sparse::FaerError| {
            FactorError(match e {
                faer::sparse::FaerError::OutOfMemory => {
                    format!("out of memory in the symbolic analysis of the {n} × {n} matrix")
                }
                e => format!("{e:?}"),
            })
        };
        match self.symmetry {
            Symmetry::Symmetric if self.symbolic_cholesky.is_none() => {
                let ordering = match &self.ordering {
                    // Safety: `new` built inv as the inverse of fwd.
                    Some((fwd, inv)) => {
                        SymmetricOrdering::Custom(unsafe { PermRef::new_unchecked(fwd, inv, n) })
                    }
                    None => SymmetricOrdering::Amd,
                };
                let s = cholesky::factorize_symbolic_cholesky(
                    sym,
                    Side::Lower,
                    ordering,
                    Default::default(),
                )
                .map_err(failed)?;
                self.symbolic_cholesky = Some(s);
            }
            Symmetry::General if self.symbolic_lu.is_none() => {
                self.symbolic_lu = Some(SymbolicLu::try_new(sym).map_err(failed)?);
            }
            _ => {}
        }
        Ok(())
    }

    /// Factors `a` (numeric phase only, after the first call).
    pub fn factor(&mut self, a: &SparseMatrix) -> Result<(), FactorError> {
        self.analyse(&a.pattern)?;
        let (col_ptr, row_idx) = self.pattern.as_ref().expect("analysed above");
        let n = a.pattern.n;
        let sym = SymbolicSparseColMatRef::new_checked(n, n, col_ptr, None, row_idx);
        let mat = SparseColMatRef::new(sym, &a.values);
        self.numeric = Numeric::None;
        match self.symmetry {
            Symmetry::Symmetric => {
                let symbolic = self.symbolic_cholesky.as_ref().unwrap();
                let values32: Vec<f32> = a.values.iter().map(|&v| v as f32).collect();
                let mat = SparseColMatRef::new(sym, &values32);
                let mut l_values = vec![0.0; symbolic.len_val()];
                let mut subdiag = vec![0.0; n];
                let mut perm_fwd = vec![0; n];
                let mut perm_inv = vec![0; n];
                let mut mem =
                    MemBuffer::try_new(symbolic.factorize_numeric_intranode_lblt_scratch::<f32>(
                        self.par,
                        Default::default(),
                    ))
                    .map_err(|e| FactorError(format!("out of memory: {e:?}")))?;
                symbolic.factorize_numeric_intranode_lblt(
                    &mut l_values,
                    &mut subdiag,
                    &mut perm_fwd,
                    &mut perm_inv,
                    mat,
                    Side::Lower,
                    self.par,
                    MemStack::new(&mut mem),
                    Default::default(),
                );
                self.numeric = Numeric::Lblt {
                    l_values,
                    subdiag,
                    perm_fwd,
                    perm_inv,
                };
            }
            Symmetry::General => {
                let lu = Lu::try_new_with_symbolic(self.symbolic_lu.clone().unwrap(), mat)
                    .map_err(|e| FactorError(format!("{e:?}")))?;
                self.numeric = Numeric::Lu(Box::new(lu));
            }
        }
        self.factorizations += 1;
        Ok(())
    }

    /// rhs ← A⁻¹ rhs with the last factorisation.
    pub fn solve_in_place(&self, rhs: &mut [f64]) {
        let n = rhs.len();
        match &self.numeric {
            Numeric::None => panic!("solve before factor"),
            Numeric::Lblt {
                l_values,
                subdiag,
                perm_fwd,
                perm_inv,
            } => {
                let symbolic = self.symbolic_cholesky.as_ref().unwrap();
                // Safety: perm_fwd and perm_inv were written by the factorisation as inverses.
                let perm = unsafe { PermRef::new_unchecked(perm_fwd, perm_inv, n) };
                let lblt = cholesky::IntranodeLbltRef::new(symbolic, l_values, subdiag, perm);
                let mut mem = MemBuffer::new(symbolic.solve_in_place_scratch::<f32>(1, self.par));
                let mut x: Vec<f32> = rhs.iter().map(|&v| v as f32).collect();
                let x_mat = MatMut::from_column_major_slice_mut(&mut x, n, 1);
                lblt.solve_in_place_with_conj(Conj::No, x_mat, self.par, MemStack::new(&mut mem));
                for (r, xi) in rhs.iter_mut().zip(&x) {
                    *r = *xi as f64;
                }
            }
            Numeric::Lu(lu) => lu
                .solve_in_place_with_conj(Conj::No, MatMut::from_column_major_slice_mut(rhs, n, 1)),
        }
    }
}
