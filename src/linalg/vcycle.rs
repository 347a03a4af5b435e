//! The multigrid V-cycle over a vector space, written once for every backend: the levels'
//! operators, their (block) Jacobi scalings, the grid transfers and the coarsest solve are the
//! caller's (`Levels`); the recursion, the Chebyshev smoothers (`linalg::chebyshev`) and the
//! levels' work vectors are here.
//!
//! One V-cycle for K x = b, at each level from x = 0:
//!   x ← S b;  x ← x + P V(Pᵀ (b − K x));  x ← x + S (b − K x)
//! with S the same fixed polynomial before and after, so the cycle is a symmetric operator for
//! a symmetric K and CG can use it. Level 0 is the finest and lives in the Krylov method's
//! space; each coarser level has a space of its own, which a device shares batches with.

use super::chebyshev::{Chebyshev, ChebyshevPolynomial};
use super::lanczos;
use super::operator::{LinearOperator, Preconditioner};
use super::space::VectorSpace;
use std::cell::RefCell;

/// What the cycle applies on each level; level 0 is the finest, level `coarsest` the last.
pub trait Levels<S: VectorSpace> {
    type Error;
    /// y = K_l x, K as the smoothers apply it.
    fn apply(
        &mut self,
        l: usize,
        space: &mut S,
        x: &S::Vector,
        y: &mut S::Vector,
    ) -> Result<(), Self::Error>;
    /// z = D_l⁻¹ r, the smoother's (block) Jacobi scaling.
    fn scale(&mut self, l: usize, space: &mut S, r: &S::Vector, z: &mut S::Vector);
    /// coarse = Pᵀ fine, from level l to level l + 1.
    fn restrict(&mut self, l: usize, fine: (&mut S, &S::Vector), coarse: (&mut S, &mut S::Vector));
    /// fine ← fine + P coarse, from level l + 1 to level l.
    fn prolong_add(
        &mut self,
        l: usize,
        coarse: (&mut S, &S::Vector),
        fine: (&mut S, &mut S::Vector),
    );
    /// x = K⁻¹ b on the coarsest level.
    fn solve_coarsest(&mut self, space: &mut S, b: &S::Vector, x: &mut S::Vector);
}

/// Level l's K (`Levels::apply`) as an operator, and its D⁻¹ (`Levels::scale`) as a
/// preconditioner: the Chebyshev recurrence and Lanczos take both at once.
pub struct LevelOperator<'r, L>(pub &'r RefCell<L>, pub usize);
pub struct LevelScaling<'r, L>(pub &'r RefCell<L>, pub usize);

impl<S: VectorSpace, L: Levels<S>> LinearOperator<S> for LevelOperator<'_, L> {
    type Error = L::Error;
    fn apply(&mut self, space: &mut S, x: &S::Vector, y: &mut S::Vector) -> Result<(), L::Error> {
        self.0.borrow_mut().apply(self.1, space, x, y)
    }
}

impl<S: VectorSpace, L: Levels<S>> Preconditioner<S> for LevelScaling<'_, L> {
    type Error = std::convert::Infallible;
    fn apply(
        &mut self,
        space: &mut S,
        r: &S::Vector,
        z: &mut S::Vector,
    ) -> Result<(), Self::Error> {
        self.0.borrow_mut().scale(self.1, space, r, z);
        Ok(())
    }
}

impl<S: VectorSpace, L: Levels<S>> Levels<S> for &mut L {
    type Error = L::Error;
    fn apply(
        &mut self,
        l: usize,
        space: &mut S,
        x: &S::Vector,
        y: &mut S::Vector,
    ) -> Result<(), L::Error> {
        (**self).apply(l, space, x, y)
    }
    fn scale(&mut self, l: usize, space: &mut S, r: &S::Vector, z: &mut S::Vector) {
        (**self).scale(l, space, r, z)
    }
    fn restrict(&mut self, l: usize, fine: (&mut S, &S::Vector), coarse: (&mut S, &mut S::Vector)) {
        (**self).restrict(l, fine, coarse)
    }
    fn prolong_add(
        &mut self,
        l: usize,
        coarse: (&mut S, &S::Vector),
        fine: (&mut S, &mut S::Vector),
    ) {
        (**self).prolong_add(l, coarse, fine)
    }
    fn solve_coarsest(&mut self, space: &mut S, b: &S::Vector, x: &mut S::Vector) {
        (**self).solve_coarsest(space, b, x)
    }
}

/// A level above the coarsest: its smoother and the residual and correction it works in.
struct Smoothing<S: VectorSpace> {
    chebyshev: Chebyshev<S>,
    residual: S::Vector,
    correction: S::Vector,
}

/// A level below the finest: its space and its right-hand side and solution.
struct Coarse<S: VectorSpace> {
    space: S,
    b: S::Vector,
    x: S::Vector,
}

pub struct VCycle<S: VectorSpace> {
    /// smoothing[l] for each level l above the coarsest.
    smoothing: Vec<Smoothing<S>>,
    /// coarse[l] for level l + 1.
    coarse: Vec<Coarse<S>>,
}

impl<S: VectorSpace> VCycle<S> {
    /// Over the finest level's space `fine` and the coarser levels' `coarse` (the next coarser
    /// first, at least one), each smoother `polynomial` for λ_max = 1 until `set_lambda_max`.
    pub fn new(fine: &mut S, coarse: Vec<S>, polynomial: ChebyshevPolynomial) -> Self {
        let mut smoothing = Vec::new();
        let mut coarse: Vec<Coarse<S>> = (coarse.into_iter())
            .map(|mut space| Coarse {
                b: space.zeros(),
                x: space.zeros(),
                space,
            })
            .collect();
        assert!(!coarse.is_empty(), "a V-cycle of one level");
        let smoothing_on = |space: &mut S| Smoothing {
            chebyshev: Chebyshev::new(space, polynomial, 1.0),
            residual: space.zeros(),
            correction: space.zeros(),
        };
        smoothing.push(smoothing_on(fine));
        let above_coarsest = coarse.len() - 1;
        for level in &mut coarse[..above_coarsest] {
            smoothing.push(smoothing_on(&mut level.space));
        }
        VCycle { smoothing, coarse }
    }

    /// Levels, the finest included.
    pub fn levels(&self) -> usize {
        self.coarse.len() + 1
    }

    /// The coarser levels' spaces, the next coarser first.
    pub fn spaces(&self) -> impl Iterator<Item = &S> {
        self.coarse.iter().map(|level| &level.space)
    }

    /// Level l's space, l ≥ 1 (level 0's is the caller's).
    pub fn space_mut(&mut self, l: usize) -> &mut S {
        &mut self.coarse[l - 1].space
    }

    /// Level l's smoother: `polynomial` for this λ_max of D⁻¹K.
    pub fn set_lambda_max(&mut self, l: usize, polynomial: ChebyshevPolynomial, lambda_max: f64) {
        self.smoothing[l].chebyshev.set(polynomial, lambda_max);
    }

    /// Level l's smoother: its polynomial and λ_max.
    pub fn smoother(&self, l: usize) -> (ChebyshevPolynomial, f64) {
        let chebyshev = &self.smoothing[l].chebyshev;
        (chebyshev.polynomial(), chebyshev.lambda_max())
    }

    /// λ_max of D_l⁻¹K_l on level l above the coarsest, by `steps` of Lanczos from `start`
    /// (`fine` is level 0's space).
    pub fn largest_eigenvalue<L: Levels<S>>(
        &mut self,
        fine: &mut S,
        levels: &mut L,
        (l, start): (usize, S::Vector),
        steps: usize,
    ) -> Result<f64, L::Error>
    where
        L::Error: From<std::convert::Infallible>,
    {
        let space = match l {
            0 => fine,
            l => &mut self.coarse[l - 1].space,
        };
        let levels = RefCell::new(levels);
        lanczos::largest_eigenvalue(
            space,
            &mut LevelOperator(&levels, l),
            &mut LevelScaling(&levels, l),
            start,
            steps,
        )
    }

    /// z = V r on the finest level, in `space` (level 0's).
    pub fn apply<L: Levels<S>>(
        &mut self,
        space: &mut S,
        levels: &mut L,
        r: &S::Vector,
        z: &mut S::Vector,
    ) -> Result<(), L::Error>
    where
        L::Error: From<std::convert::Infallible>,
    {
        let levels = RefCell::new(levels);
        cycle(
            &levels,
            0,
            space,
            &mut self.smoothing,
            &mut self.coarse,
            r,
            z,
        )
    }
}

/// One V-cycle from x = 0 on level l (in `space`), `coarse` below it.
fn cycle<S: VectorSpace, L: Levels<S>>(
    levels: &RefCell<&mut L>,
    l: usize,
    space: &mut S,
    smoothing: &mut [Smoothing<S>],
    coarse: &mut [Coarse<S>],
    b: &S::Vector,
    x: &mut S::Vector,
) -> Result<(), L::Error>
where
    L::Error: From<std::convert::Infallible>,
{
    let (here, smoothing) = smoothing.split_first_mut().expect("a level to smooth");
    let (next, coarser) = coarse.split_first_mut().expect("a coarser level");
    let Smoothing {
        chebyshev,
        residual,
        correction,
    } = here;
    let (mut k, mut d_inv) = (LevelOperator(levels, l), LevelScaling(levels, l));
    chebyshev.apply(space, &mut k, &mut d_inv, b, x)?;
    k.apply(space, x, residual)?;
    space.xpay(b, -1.0, residual);
    let Coarse {
        space: coarse_space,
        b: coarse_b,
        x: coarse_x,
    } = next;
    (levels.borrow_mut()).restrict(l, (space, residual), (coarse_space, coarse_b));
    match coarser.is_empty() {
        true => (levels.borrow_mut()).solve_coarsest(coarse_space, coarse_b, coarse_x),
        false => cycle(
            levels,
            l + 1,
            coarse_space,
            smoothing,
            coarser,
            coarse_b,
            coarse_x,
        )?,
    }
    (levels.borrow_mut()).prolong_add(l, (coarse_space, coarse_x), (space, x));
    k.apply(space, x, residual)?;
    space.xpay(b, -1.0, residual);
    chebyshev.apply(space, &mut k, &mut d_inv, residual, correction)?;
    space.axpy(1.0, correction, x);
    Ok(())
}

/// The V-cycle with its levels as a preconditioner.
pub struct VCyclePreconditioner<'a, S: VectorSpace, L> {
    pub cycle: &'a mut VCycle<S>,
    pub levels: L,
}

impl<S: VectorSpace, L: Levels<S>> Preconditioner<S> for VCyclePreconditioner<'_, S, L>
where
    L::Error: From<std::convert::Infallible>,
{
    type Error = L::Error;
    fn apply(&mut self, space: &mut S, r: &S::Vector, z: &mut S::Vector) -> Result<(), L::Error> {
        self.cycle.apply(space, &mut self.levels, r, z)
    }
}
