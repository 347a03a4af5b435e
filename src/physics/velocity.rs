//! Directed migration velocity fields (paper section 5, design.md "Velocity fields"), evaluated
//! at the reference point X of the (hemi-)ellipsoidal shell ρ(X) ∈ [ri, Ro], with
//! ρ(X) = √((X₁/α)² + (X₂/β)² + (X₃/γ)²).
//!
//! - radial (eqs. 5–6): v = v_c q(d) d, d = X/|X|, q(d) = 1/√((d₁/α)² + (d₂/β)² + (d₃/γ)²), the
//!   shell thickness along the ray over Ro − ri (the paper's t^r_scale).
//! - normal (eqs. 9–10): v = v_c tⁿ n̂, n̂ = ∇ρ/|∇ρ|, tⁿ = (|x̃max| − |x̃min|)/(Ro − ri) with
//!   x̃max, x̃min where the line through X along n̂ meets the outer and inner ellipsoids. The
//!   paper's eq. 10 scales v^n by t^r; we read that as a typo for tⁿ (its eq. 9 defines tⁿ and
//!   nothing else uses it).
//!
//! On the sphere all three of radial, normal and v_c X/|X| coincide.

use super::growth::ellipsoidal_normal;
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// `transport.velocity`.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum VelocityKind {
    #[default]
    None,
    Radial,
    Normal,
}

/// The shell the fields are defined on: semi-axis factors and the two radii.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EllipsoidalShell {
    pub axes: DVec3,
    pub inner_radius: f64,
    pub outer_radius: f64,
}

impl EllipsoidalShell {
    /// ρ(X).
    pub fn rho(&self, x: DVec3) -> f64 {
        (x / self.axes).length()
    }

    /// q(d) = 1/ρ(d) for a unit direction d: the ray s d meets ρ = r at s = r q(d).
    pub fn radial_thickness_scale(&self, d: DVec3) -> f64 {
        1.0 / self.rho(d)
    }

    /// The parameters s of the points X + s n on the ellipsoid ρ = r (real roots of
    /// Σ ((Xᵢ + s nᵢ)/aᵢ)² = r²), smaller first; None where the line misses it.
    fn line_hits(&self, x: DVec3, n: DVec3, r: f64) -> Option<(f64, f64)> {
        let (xa, na) = (x / self.axes, n / self.axes);
        let a = na.dot(na);
        let b = 2.0 * xa.dot(na);
        let c = xa.dot(xa) - r * r;
        let disc = b * b - 4.0 * a * c;
        if disc < 0.0 {
            return None;
        }
        // The cancellation-free pair of roots.
        let q = -0.5 * (b + b.signum() * disc.sqrt());
        let (s1, s2) = if q == 0.0 { (0.0, 0.0) } else { (q / a, c / q) };
        Some((s1.min(s2), s1.max(s2)))
    }

    /// tⁿ at X for the unit normal n̂ there. Where the inward line passes beside the inner
    /// ellipsoid, x̃min is the line's point of least ρ (its closest approach).
    pub fn normal_thickness_scale(&self, x: DVec3, n: DVec3) -> f64 {
        let (_, s_out) = self
            .line_hits(x, n, self.outer_radius)
            .expect("X lies inside the outer ellipsoid");
        let s_in = match self.line_hits(x, n, self.inner_radius) {
            // Both roots lie behind X (X is outside the inner ellipsoid): the nearer one.
            Some((_, s)) if s <= 0.0 => s,
            Some((s, _)) => s.min(0.0),
            None => {
                let (xa, na) = (x / self.axes, n / self.axes);
                -xa.dot(na) / na.dot(na)
            }
        };
        ((x + n * s_out).length() - (x + n * s_in).length())
            / (self.outer_radius - self.inner_radius)
    }

    /// The unit normal of the concentric ellipsoid through X.
    pub fn normal(&self, x: DVec3) -> DVec3 {
        ellipsoidal_normal(self.axes, x)
    }

    /// The migration velocity v(X) of the chosen field with magnitude constant v_c.
    pub fn velocity(&self, kind: VelocityKind, v_c: f64, x: DVec3) -> DVec3 {
        match kind {
            VelocityKind::None => DVec3::ZERO,
            VelocityKind::Radial => {
                let d = x.normalize();
                d * (v_c * self.radial_thickness_scale(d))
            }
            VelocityKind::Normal => {
                let n = self.normal(x);
                n * (v_c * self.normal_thickness_scale(x, n))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PAPER: EllipsoidalShell = EllipsoidalShell {
        axes: DVec3::new(1.0, 0.75, 1.0),
        inner_radius: 10.0,
        outer_radius: 20.0,
    };

    /// Points of the paper's hemi-ellipsoidal shell, spread over it.
    fn samples(shell: &EllipsoidalShell) -> Vec<DVec3> {
        let mut points = Vec::new();
        for i in 0..7 {
            for j in 0..9 {
                for r in [0.0, 0.3, 0.7, 1.0] {
                    let theta = 0.05 + i as f64 * 0.24; // from the pole towards the basal plane
                    let phi = j as f64 * 0.7;
                    let d = DVec3::new(
                        theta.cos(),
                        theta.sin() * phi.cos(),
                        theta.sin() * phi.sin(),
                    );
                    let rho = shell.inner_radius + r * (shell.outer_radius - shell.inner_radius);
                    points.push(shell.axes * d * rho);
                }
            }
        }
        points
    }

    #[test]
    fn on_the_sphere_every_field_is_v_c_times_the_radial_direction() {
        let sphere = EllipsoidalShell {
            axes: DVec3::ONE,
            ..PAPER
        };
        for x in samples(&sphere) {
            let expected = x.normalize() * 0.1;
            for kind in [VelocityKind::Radial, VelocityKind::Normal] {
                let v = sphere.velocity(kind, 0.1, x);
                assert!(
                    (v - expected).length() < 1e-14,
                    "{kind:?} at {x}: {v} vs {expected}"
                );
            }
            assert_eq!(sphere.velocity(VelocityKind::None, 0.1, x), DVec3::ZERO);
        }
    }

    /// q(d) against the thickness along the ray found by bisection on ρ.
    #[test]
    fn radial_scale_is_the_shell_thickness_along_the_ray() {
        let along = |d: DVec3, r: f64| {
            let (mut lo, mut hi) = (0.0, 100.0);
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if PAPER.rho(d * mid) < r {
                    lo = mid
                } else {
                    hi = mid
                }
            }
            lo
        };
        for x in samples(&PAPER) {
            let d = x.normalize();
            let thickness = along(d, 20.0) - along(d, 10.0);
            let q = PAPER.radial_thickness_scale(d);
            assert!(
                (q - thickness / 10.0).abs() < 1e-12,
                "q = {q}, thickness/10 = {}",
                thickness / 10.0
            );
            assert!((0.75 - 1e-12..=1.0 + 1e-12).contains(&q));
        }
    }

    #[test]
    fn normal_field_is_normal_to_the_level_sets_of_rho() {
        for x in samples(&PAPER) {
            let v = PAPER.velocity(VelocityKind::Normal, 0.1, x);
            // Any tangent of the level set through X: ∇ρ · t = 0 for t ⟂ ∇ρ; check with ρ itself.
            let n = v.normalize();
            let t1 = n.any_orthonormal_vector();
            let t2 = n.cross(t1);
            let h = 1e-5;
            for t in [t1, t2] {
                let drho = (PAPER.rho(x + t * h) - PAPER.rho(x - t * h)) / (2.0 * h);
                assert!(
                    drho.abs() < 1e-8,
                    "ρ changes along a direction normal to v: {drho}"
                );
            }
            assert!(
                (PAPER.rho(x + n * h) - PAPER.rho(x - n * h)) > 0.0,
                "v points outward"
            );
        }
    }

    #[test]
    fn normal_scale_spans_the_shell_along_the_normal_line() {
        for x in samples(&PAPER) {
            let n = PAPER.normal(x);
            let t = PAPER.normal_thickness_scale(x, n);
            // Along a semi-axis the normal line is the axis: tⁿ is that axis's factor.
            assert!(t > 0.7 && t < 1.05, "tⁿ = {t} at {x}");
        }
        let on_axis = PAPER.normal_thickness_scale(DVec3::new(0.0, 12.0, 0.0), DVec3::Y);
        assert!((on_axis - 0.75).abs() < 1e-14, "{on_axis}");
        let pole = PAPER.normal_thickness_scale(DVec3::new(15.0, 0.0, 0.0), DVec3::X);
        assert!((pole - 1.0).abs() < 1e-14, "{pole}");
    }

    /// On a flatter shell (axes 1 : 0.5 : 1) some inward normal lines pass beside the inner
    /// ellipsoid (about 8 % of the shell); tⁿ then uses the closest approach and stays bounded.
    #[test]
    fn normal_scale_is_bounded_where_the_normal_line_misses_the_inner_ellipsoid() {
        let flat = EllipsoidalShell {
            axes: DVec3::new(1.0, 0.5, 1.0),
            ..PAPER
        };
        let mut missed = 0;
        for x in samples(&flat) {
            let n = flat.normal(x);
            if flat.line_hits(x, n, flat.inner_radius).is_none() {
                missed += 1;
            }
            let t = flat.normal_thickness_scale(x, n);
            assert!(t.is_finite() && t > 0.4 && t < 1.5, "tⁿ = {t} at {x}");
        }
        assert!(
            missed > 0,
            "the sample exercises the closest-approach branch"
        );
    }
}
