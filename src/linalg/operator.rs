//! Operators and preconditioners over a vector space. Either may fail (a tangent product at a
//! state where an element inverts): the failure is the caller's type, and a Krylov method hands
//! it back unchanged.

use super::space::VectorSpace;

/// y = A x.
pub trait LinearOperator<S: VectorSpace> {
    type Error;
    fn apply(&mut self, space: &mut S, x: &S::Vector, y: &mut S::Vector)
    -> Result<(), Self::Error>;
}

/// z = M⁻¹ r.
pub trait Preconditioner<S: VectorSpace> {
    type Error;
    fn apply(&mut self, space: &mut S, r: &S::Vector, z: &mut S::Vector)
    -> Result<(), Self::Error>;
}

/// An operator, or a preconditioner, from a closure over host vectors that cannot fail.
pub struct HostFn<F>(pub F);

impl<F: FnMut(&[f64], &mut [f64])> LinearOperator<super::HostSpace> for HostFn<F> {
    type Error = std::convert::Infallible;
    fn apply(
        &mut self,
        _: &mut super::HostSpace,
        x: &Vec<f64>,
        y: &mut Vec<f64>,
    ) -> Result<(), Self::Error> {
        (self.0)(x, y);
        Ok(())
    }
}

impl<F: FnMut(&[f64], &mut [f64])> Preconditioner<super::HostSpace> for HostFn<F> {
    type Error = std::convert::Infallible;
    fn apply(
        &mut self,
        _: &mut super::HostSpace,
        r: &Vec<f64>,
        z: &mut Vec<f64>,
    ) -> Result<(), Self::Error> {
        (self.0)(r, z);
        Ok(())
    }
}

/// A x with the entries outside `mask` (where it is 0) zeroed, for x zero there: A restricted
/// to the entries that move (the cortex relaxation's K_BB), the others held at zero. As a
/// preconditioner, M⁻¹ r so restricted.
pub struct Masked<'a, S: VectorSpace, A> {
    pub inner: A,
    pub mask: &'a S::Vector,
}

impl<S: VectorSpace, A: LinearOperator<S>> LinearOperator<S> for Masked<'_, S, A> {
    type Error = A::Error;
    fn apply(&mut self, space: &mut S, x: &S::Vector, y: &mut S::Vector) -> Result<(), A::Error> {
        self.inner.apply(space, x, y)?;
        space.mask(self.mask, y);
        Ok(())
    }
}

impl<S: VectorSpace, M: Preconditioner<S>> Preconditioner<S> for Masked<'_, S, M> {
    type Error = M::Error;
    fn apply(&mut self, space: &mut S, r: &S::Vector, z: &mut S::Vector) -> Result<(), M::Error> {
        self.inner.apply(space, r, z)?;
        space.mask(self.mask, z);
        Ok(())
    }
}
