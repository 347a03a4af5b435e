//! The vector space a Krylov method runs in: the few primitives the methods need, on vectors
//! whose memory the space owns (host memory here; a device's buffers elsewhere). Updates may be
//! recorded and run later; `dots` is the only call that returns numbers, so it is where a
//! device space synchronises, and a method batches the products it needs into one call.

/// Vectors of one length and the operations on them.
pub trait VectorSpace {
    type Vector;
    /// A vector of zeros.
    fn zeros(&mut self) -> Self::Vector;
    /// x ← 0.
    fn clear(&mut self, x: &mut Self::Vector);
    /// to ← from.
    fn copy(&mut self, from: &Self::Vector, to: &mut Self::Vector);
    /// y ← a x + b y.
    fn axpby(&mut self, a: f64, x: &Self::Vector, b: f64, y: &mut Self::Vector);
    /// x ← a x.
    fn scale(&mut self, a: f64, x: &mut Self::Vector);
    /// x ← 0 where `mask` is 0, x elsewhere (whatever x holds there: NaN outside the mask
    /// does not survive it).
    fn mask(&mut self, mask: &Self::Vector, x: &mut Self::Vector);
    /// aᵢ · bᵢ for each pair, in one synchronisation.
    fn dots(&mut self, pairs: &[(&Self::Vector, &Self::Vector)]) -> Vec<f64>;

    /// y ← y + a x.
    fn axpy(&mut self, a: f64, x: &Self::Vector, y: &mut Self::Vector) {
        self.axpby(a, x, 1.0, y);
    }

    /// y ← x + a y.
    fn xpay(&mut self, x: &Self::Vector, a: f64, y: &mut Self::Vector) {
        self.axpby(1.0, x, a, y);
    }

    fn dot(&mut self, a: &Self::Vector, b: &Self::Vector) -> f64 {
        self.dots(&[(a, b)])[0]
    }

    fn norm(&mut self, a: &Self::Vector) -> f64 {
        self.dot(a, a).sqrt()
    }
}

/// Host vectors of `len` f64 entries; sums run in index order, so results repeat bit for bit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HostSpace {
    pub len: usize,
}

impl HostSpace {
    pub fn new(len: usize) -> Self {
        HostSpace { len }
    }
}

/// a · b, summed in index order.
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// ‖a‖₂.
pub fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

impl VectorSpace for HostSpace {
    type Vector = Vec<f64>;

    fn zeros(&mut self) -> Vec<f64> {
        vec![0.0; self.len]
    }

    fn clear(&mut self, x: &mut Vec<f64>) {
        x.fill(0.0);
    }

    fn copy(&mut self, from: &Vec<f64>, to: &mut Vec<f64>) {
        to.copy_from_slice(from);
    }

    fn axpby(&mut self, a: f64, x: &Vec<f64>, b: f64, y: &mut Vec<f64>) {
        y.iter_mut()
            .zip(x)
            .for_each(|(yi, xi)| *yi = a * xi + b * *yi);
    }

    fn axpy(&mut self, a: f64, x: &Vec<f64>, y: &mut Vec<f64>) {
        y.iter_mut().zip(x).for_each(|(yi, xi)| *yi += a * xi);
    }

    fn xpay(&mut self, x: &Vec<f64>, a: f64, y: &mut Vec<f64>) {
        y.iter_mut().zip(x).for_each(|(yi, xi)| *yi = xi + a * *yi);
    }

    fn scale(&mut self, a: f64, x: &mut Vec<f64>) {
        x.iter_mut().for_each(|xi| *xi *= a);
    }

    fn mask(&mut self, mask: &Vec<f64>, x: &mut Vec<f64>) {
        (x.iter_mut().zip(mask))
            .filter(|(_, m)| **m == 0.0)
            .for_each(|(xi, _)| *xi = 0.0);
    }

    fn dots(&mut self, pairs: &[(&Vec<f64>, &Vec<f64>)]) -> Vec<f64> {
        pairs.iter().map(|(a, b)| dot(a, b)).collect()
    }
}
