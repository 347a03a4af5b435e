//! An independent 1D reference for spherically symmetric growth of a shell ri ≤ R ≤ Ro with a
//! grown cortex R > Rc: u = (r(R) − R) e_R.
//!
//! With principal stretches λr = r′ and λθ = r / R, and Fg = diag(1, g, g) in the cortex,
//! Fe = diag(a, b, b) with a = λr, b = λθ / g, Je = a b², and the neo-Hookean principal stresses
//!   Per = μ (a − 1/a) + λ/2 (Je² − 1)/a,   Peθ = μ (b − 1/b) + λ/2 (Je² − 1)/b.
//! The total stress is Tr = g² Per, Tθ = g Peθ (`consistent`: P = Jg Pe Fg⁻ᵀ) or Tr = Per,
//! Tθ = Peθ (`paper`), and equilibrium reads dTr/dR + 2 (Tr − Tθ)/R = 0.
//! State (r, Tr) is continuous across R = Rc; a scalar Newton solve gives λr from (Tr, r/R).
//! RK4 integrates from r(ri) = ri with a trial Tr(ri); a secant iteration finds the Tr(ri) that
//! makes Tr(Ro) = 0. Nothing here is shared with the 3D code.

#[derive(Clone, Copy, Debug)]
pub enum Form {
    Consistent,
    Paper,
}

#[derive(Clone, Copy, Debug)]
pub struct RadialProblem {
    pub lambda: f64,
    pub mu: f64,
    pub ri: f64,
    pub ro: f64,
    pub rc: f64,
    /// In-plane growth stretch in the cortex.
    pub g: f64,
    pub form: Form,
}

impl RadialProblem {
    fn stresses(&self, lr: f64, lt: f64, g: f64) -> (f64, f64) {
        let (a, b) = (lr, lt / g);
        let je = a * b * b;
        let vol = self.lambda / 2.0 * (je * je - 1.0);
        let per = self.mu * (a - 1.0 / a) + vol / a;
        let pet = self.mu * (b - 1.0 / b) + vol / b;
        match self.form {
            Form::Consistent => (g * g * per, g * pet),
            Form::Paper => (per, pet),
        }
    }

    /// λr such that Tr(λr, λθ) = tr (Tr is increasing in λr).
    fn radial_stretch(&self, tr: f64, lt: f64, g: f64) -> f64 {
        let mut lr: f64 = 1.0;
        for _ in 0..100 {
            let (t, _) = self.stresses(lr, lt, g);
            let h = 1e-7 * lr;
            let dt = (self.stresses(lr + h, lt, g).0 - self.stresses(lr - h, lt, g).0) / (2.0 * h);
            let step = (t - tr) / dt;
            lr = (lr - step).max(0.5 * lr);
            if step.abs() < 1e-15 * lr {
                break;
            }
        }
        lr
    }

    /// d(r, Tr)/dR.
    fn rhs(&self, big_r: f64, r: f64, tr: f64, g: f64) -> (f64, f64) {
        let lt = r / big_r;
        let lr = self.radial_stretch(tr, lt, g);
        let (_, tt) = self.stresses(lr, lt, g);
        (lr, -2.0 * (tr - tt) / big_r)
    }

    fn integrate(&self, tr0: f64, steps: usize) -> (f64, f64) {
        let (mut r, mut tr) = (self.ri, tr0);
        for (a, b, g) in [(self.ri, self.rc, 1.0), (self.rc, self.ro, self.g)] {
            let h = (b - a) / steps as f64;
            for k in 0..steps {
                let x = a + k as f64 * h;
                let k1 = self.rhs(x, r, tr, g);
                let k2 = self.rhs(x + h / 2.0, r + h / 2.0 * k1.0, tr + h / 2.0 * k1.1, g);
                let k3 = self.rhs(x + h / 2.0, r + h / 2.0 * k2.0, tr + h / 2.0 * k2.1, g);
                let k4 = self.rhs(x + h, r + h * k3.0, tr + h * k3.1, g);
                r += h / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0);
                tr += h / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
            }
        }
        (r, tr)
    }

    /// The outer surface's radial displacement r(Ro) − Ro, integrating with `steps` RK4 steps
    /// per region.
    pub fn outer_displacement_with(&self, steps: usize) -> f64 {
        let (mut s0, mut s1) = (0.0, -self.mu);
        let (mut f0, mut f1) = (self.integrate(s0, steps).1, self.integrate(s1, steps).1);
        for _ in 0..60 {
            if f1 == f0 {
                break;
            }
            let s2 = s1 - f1 * (s1 - s0) / (f1 - f0);
            (s0, f0) = (s1, f1);
            s1 = s2;
            f1 = self.integrate(s1, steps).1;
            if f1.abs() < 1e-13 * self.lambda {
                break;
            }
        }
        self.integrate(s1, steps).0 - self.ro
    }

    pub fn outer_displacement(&self) -> f64 {
        self.outer_displacement_with(4000)
    }
}
