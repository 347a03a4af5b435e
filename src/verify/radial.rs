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
//!
//! The solution keeps (R, r, λr) at every RK4 node: u(R) between nodes by cubic Hermite
//! interpolation (r′ = λr is known at the nodes), and the energy E = 2π ∫ w R² dR over the
//! hemispherical shell by Simpson's rule, with w = Jg W(Fe) (`consistent`) or W(Fe) (`paper`)
//! and W = λ/4 (Je² − 1) − (λ/2 + μ) ln Je + μ/2 (a² + 2b² − 3), design.md's neo-Hookean energy.

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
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

/// (R, r, Tr) at each RK4 node, per region (subcortex, cortex).
type Nodes = [Vec<(f64, f64, f64)>; 2];

/// RK4 steps per region of the reference: u(Ro) is converged to 1e-10 relative at 500.
pub const REFERENCE_STEPS: usize = 4000;

/// One RK4 node of the reference.
#[derive(Clone, Copy, Debug)]
pub struct RadialPoint {
    pub big_r: f64,
    pub r: f64,
    /// λr = dr/dR.
    pub lr: f64,
}

/// The reference at its RK4 nodes per region (subcortex, cortex), and its energy.
#[derive(Clone, Debug)]
pub struct RadialSolution {
    pub points: [Vec<RadialPoint>; 2],
    pub energy: f64,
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

    /// The energy density of the stress form: Jg W(Fe) (`consistent`) or W(Fe) (`paper`).
    fn energy_density(&self, lr: f64, lt: f64, g: f64) -> f64 {
        let (a, b) = (lr, lt / g);
        let je = a * b * b;
        let w = self.lambda / 4.0 * (je * je - 1.0) - (self.lambda / 2.0 + self.mu) * je.ln()
            + self.mu / 2.0 * (a * a + 2.0 * b * b - 3.0);
        match self.form {
            Form::Consistent => g * g * w,
            Form::Paper => w,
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

    /// (r, Tr) at Ro from Tr(ri) = tr0; with `nodes`, every RK4 node's (R, r, Tr) per region.
    fn integrate(&self, tr0: f64, steps: usize, mut nodes: Option<&mut Nodes>) -> (f64, f64) {
        let (mut r, mut tr) = (self.ri, tr0);
        let regions = [(self.ri, self.rc, 1.0), (self.rc, self.ro, self.g)];
        for (region, (a, b, g)) in regions.into_iter().enumerate() {
            let h = (b - a) / steps as f64;
            if let Some(nodes) = nodes.as_deref_mut() {
                nodes[region].push((a, r, tr));
            }
            for k in 0..steps {
                let x = a + k as f64 * h;
                let k1 = self.rhs(x, r, tr, g);
                let k2 = self.rhs(x + h / 2.0, r + h / 2.0 * k1.0, tr + h / 2.0 * k1.1, g);
                let k3 = self.rhs(x + h / 2.0, r + h / 2.0 * k2.0, tr + h / 2.0 * k2.1, g);
                let k4 = self.rhs(x + h, r + h * k3.0, tr + h * k3.1, g);
                r += h / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0);
                tr += h / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
                if let Some(nodes) = nodes.as_deref_mut() {
                    nodes[region].push((x + h, r, tr));
                }
            }
        }
        (r, tr)
    }

    /// The Tr(ri) that makes Tr(Ro) = 0, by the secant method.
    fn inner_traction(&self, steps: usize) -> f64 {
        let (mut s0, mut s1) = (0.0, -self.mu);
        let (mut f0, mut f1) = (
            self.integrate(s0, steps, None).1,
            self.integrate(s1, steps, None).1,
        );
        for _ in 0..60 {
            if f1 == f0 {
                break;
            }
            let s2 = s1 - f1 * (s1 - s0) / (f1 - f0);
            (s0, f0) = (s1, f1);
            s1 = s2;
            f1 = self.integrate(s1, steps, None).1;
            if f1.abs() < 1e-13 * self.lambda {
                break;
            }
        }
        s1
    }

    /// The outer surface's radial displacement r(Ro) − Ro, integrating with `steps` RK4 steps
    /// per region.
    pub fn outer_displacement_with(&self, steps: usize) -> f64 {
        self.integrate(self.inner_traction(steps), steps, None).0 - self.ro
    }

    pub fn outer_displacement(&self) -> f64 {
        self.outer_displacement_with(REFERENCE_STEPS)
    }

    /// The solution with `steps` RK4 steps per region (even, for Simpson's rule).
    pub fn solve_with(&self, steps: usize) -> RadialSolution {
        assert!(
            steps >= 2 && steps.is_multiple_of(2),
            "Simpson's rule needs an even step count"
        );
        let mut nodes = [Vec::new(), Vec::new()];
        self.integrate(self.inner_traction(steps), steps, Some(&mut nodes));
        let mut points = [Vec::new(), Vec::new()];
        let mut energy = 0.0;
        for (k, (region, g)) in nodes.iter().zip([1.0, self.g]).enumerate() {
            let h = (region[steps].0 - region[0].0) / steps as f64;
            let mut integral = 0.0;
            for (i, &(big_r, r, tr)) in region.iter().enumerate() {
                let lt = r / big_r;
                let lr = self.radial_stretch(tr, lt, g);
                points[k].push(RadialPoint { big_r, r, lr });
                let weight = match i {
                    0 => 1.0,
                    i if i == steps => 1.0,
                    i if i % 2 == 1 => 4.0,
                    _ => 2.0,
                };
                integral += weight * self.energy_density(lr, lt, g) * big_r * big_r;
            }
            energy += 2.0 * std::f64::consts::PI * integral * h / 3.0;
        }
        RadialSolution { points, energy }
    }

    pub fn solve(&self) -> RadialSolution {
        self.solve_with(REFERENCE_STEPS)
    }
}

impl RadialSolution {
    /// u(R) = r(R) − R for ri ≤ R ≤ Ro (clamped outside), by cubic Hermite interpolation.
    pub fn displacement(&self, big_r: f64) -> f64 {
        let region = usize::from(big_r >= self.points[1][0].big_r);
        let p = &self.points[region];
        let (first, last) = (p[0].big_r, p[p.len() - 1].big_r);
        let h = (last - first) / (p.len() - 1) as f64;
        let k = (((big_r - first) / h).floor().max(0.0) as usize).min(p.len() - 2);
        let (a, b) = (p[k], p[k + 1]);
        let t = ((big_r - a.big_r) / h).clamp(0.0, 1.0);
        let (t2, t3) = (t * t, t * t * t);
        let r = (2.0 * t3 - 3.0 * t2 + 1.0) * a.r
            + (t3 - 2.0 * t2 + t) * h * a.lr
            + (-2.0 * t3 + 3.0 * t2) * b.r
            + (t3 - t2) * h * b.lr;
        r - (a.big_r + t * h)
    }

    /// u(Ro).
    pub fn outer_displacement(&self) -> f64 {
        let p = self.points[1][self.points[1].len() - 1];
        p.r - p.big_r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper(form: Form) -> RadialProblem {
        RadialProblem {
            lambda: 8.2e4,
            mu: 1.67e3,
            ri: 10.0,
            ro: 20.0,
            rc: 18.0,
            g: 1.0 / 0.9,
            form,
        }
    }

    #[test]
    fn interpolated_displacement_matches_a_finer_reference_and_the_nodes() {
        for form in [Form::Consistent, Form::Paper] {
            let p = paper(form);
            let coarse = p.solve_with(400);
            let fine = p.solve_with(4000);
            let scale = fine.outer_displacement().abs();
            let worst = (0..=97)
                .map(|k| 10.0 + 10.0 * k as f64 / 97.0)
                .map(|r| (coarse.displacement(r) - fine.displacement(r)).abs())
                .fold(0.0, f64::max);
            assert!(worst < 1e-9 * scale, "{form:?}: {worst:e}");
            assert_eq!(fine.outer_displacement(), p.outer_displacement());
            let relative = (coarse.energy - fine.energy).abs() / fine.energy.abs();
            assert!(relative < 1e-9, "{form:?}: energy {relative:e}");
            assert!(fine.energy > 0.0);
        }
    }

    /// Without growth nothing moves and nothing is stored.
    #[test]
    fn no_growth_no_displacement_no_energy() {
        let p = RadialProblem {
            g: 1.0,
            ..paper(Form::Consistent)
        };
        let s = p.solve_with(100);
        assert!(s.outer_displacement().abs() < 1e-12);
        assert!(s.energy.abs() < 1e-9);
    }
}
