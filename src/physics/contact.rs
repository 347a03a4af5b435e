//! Self-contact of the outer surface: a penalty on the gap between an outer node and an outer
//! triangle it is not a corner of. The reference paper has no contact; without it our folds
//! pass through each other from n = 24 on (`morphometrics::self_intersection`), and
//! Tallinen et al. (Nature Physics 2016) keep the walls of their sulci apart by penalising the
//! same gap. Host-side only: it acts on the surface's few hundred close pairs, not per
//! quadrature point, so it has no WGSL twin.
//!
//! For a node p and a triangle (a, b, c), with q = w₀a + w₁b + w₂c the triangle's closest point
//! to p, the gap is d = |p − q| and the penalty
//!
//!   e(d) = C (d̂ − d)²  for d < d̂, 0 beyond,   C = κ A_p / (2 d̂),
//!
//! with d̂ the contact distance, κ the contact stiffness (a pressure: the walls press on each
//! other with κ (d̂ − d)/d̂) and A_p the node's share of the reference surface.
//!
//! Derivatives, with x = (p, a, b, c) and V = d² = min over the closest feature's weights of
//! |p − Σ wᵢ xᵢ|²: at fixed weights r = p − q = A x with A = [I, −w₀I, −w₁I, −w₂I], so by the
//! envelope theorem ∇V = 2 Aᵀ r, and, with θ the feature's free parameters (none on a vertex,
//! one along an edge, two on the face),
//!
//!   ∇²V = 2 AᵀA − V_xθ V_θθ⁻¹ V_θx,
//!
//! the Schur complement that accounts for q sliding along the feature as x moves. Then
//! ∇d = ∇V / (2d), ∇²d = ∇²V / (2d) − ∇V ∇Vᵀ / (4d³), ∇e = e′ ∇d, ∇²e = e″ ∇d ∇dᵀ + e′ ∇²d.

use glam::DVec3;

/// The dofs of a node–triangle pair: (p, a, b, c), three each.
pub const PAIR_DOFS: usize = 12;

/// Where on a triangle its closest point to p lies.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Feature {
    /// Corner i.
    Vertex(usize),
    /// On the edge from corner i to corner j.
    Edge(usize, usize),
    Face,
}

/// The closest point of a triangle to a point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Closest {
    /// q = Σ wᵢ xᵢ.
    pub weights: [f64; 3],
    pub feature: Feature,
}

/// The closest point of triangle t to p (Ericson, Real-Time Collision Detection, §5.1.5): by the
/// Voronoi region of p among the corners, the edges and the face.
pub fn closest_point(p: DVec3, [a, b, c]: [DVec3; 3]) -> Closest {
    let vertex = |i: usize| {
        let mut weights = [0.0; 3];
        weights[i] = 1.0;
        Closest {
            weights,
            feature: Feature::Vertex(i),
        }
    };
    let edge = |i: usize, j: usize, s: f64| {
        let mut weights = [0.0; 3];
        weights[i] = 1.0 - s;
        weights[j] = s;
        Closest {
            weights,
            feature: Feature::Edge(i, j),
        }
    };
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return vertex(0);
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return vertex(1);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return edge(0, 1, d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return vertex(2);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return edge(0, 2, d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return edge(1, 2, (d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denominator = 1.0 / (va + vb + vc);
    let (v, w) = (vb * denominator, vc * denominator);
    Closest {
        weights: [1.0 - v - w, v, w],
        feature: Feature::Face,
    }
}

/// The gap penalty e(d) = C (d̂ − d)² for d < d̂.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GapPenalty {
    /// d̂.
    pub distance: f64,
    /// C = κ A_p / (2 d̂).
    pub coefficient: f64,
}

impl GapPenalty {
    /// For contact stiffness κ, distance d̂ and the node's reference area A_p.
    pub fn new(stiffness: f64, distance: f64, area: f64) -> Self {
        GapPenalty {
            distance,
            coefficient: stiffness * area / (2.0 * distance),
        }
    }

    /// (e, e′, e″) at gap d < d̂.
    fn at(&self, d: f64) -> (f64, f64, f64) {
        let gap = self.distance - d;
        let c = self.coefficient;
        (c * gap * gap, -2.0 * c * gap, 2.0 * c)
    }
}

/// The penalty of one node–triangle pair and its derivatives in x = (p, a, b, c).
#[derive(Clone, Debug, PartialEq)]
pub struct PairTerms {
    pub gap: f64,
    /// ∇d and e″.
    pub gap_gradient: [f64; PAIR_DOFS],
    pub curvature: f64,
    pub energy: f64,
    pub gradient: [f64; PAIR_DOFS],
    /// Symmetric, row-major.
    pub hessian: [[f64; PAIR_DOFS]; PAIR_DOFS],
}

impl PairTerms {
    /// The Hessian with its negative eigenvalues set to zero, the nearest positive semidefinite
    /// matrix: the tangent Newton uses. e′ < 0 below d̂, so e′ ∇²d turns the exact Hessian
    /// indefinite wherever d curves (around a corner, a triangle turning about p), which CG and
    /// the nodal-block smoothers cannot take; the projection keeps every Newton direction a
    /// descent direction of the energy (Li et al., Incremental Potential Contact, 2020, project
    /// theirs the same way). Where the eigensolver fails, the Gauss–Newton part e″ ∇d ∇dᵀ.
    pub fn projected_hessian(&self) -> [[f64; PAIR_DOFS]; PAIR_DOFS] {
        let h = faer::Mat::<f64>::from_fn(PAIR_DOFS, PAIR_DOFS, |i, j| self.hessian[i][j]);
        match h.self_adjoint_eigen(faer::Side::Lower) {
            Ok(eigen) => {
                let (u, s) = (eigen.U(), eigen.S().column_vector());
                std::array::from_fn(|i| {
                    std::array::from_fn(|j| {
                        (0..PAIR_DOFS)
                            .map(|k| s[k].max(0.0) * u[(i, k)] * u[(j, k)])
                            .sum()
                    })
                })
            }
            Err(_) => {
                let g = &self.gap_gradient;
                std::array::from_fn(|i| std::array::from_fn(|j| self.curvature * g[i] * g[j]))
            }
        }
    }
}

/// e(d(x)) with its gradient and Hessian for x = (p, a, b, c), where the gap d is below d̂ (and
/// positive): None beyond d̂.
pub fn gap_penalty(x: [DVec3; 4], penalty: &GapPenalty) -> Option<PairTerms> {
    let [p, a, b, c] = x;
    let closest = closest_point(p, [a, b, c]);
    let w = closest.weights;
    let q = w[0] * a + w[1] * b + w[2] * c;
    let r = p - q;
    let d = r.length();
    if d >= penalty.distance || d <= 0.0 {
        return None;
    }
    // r = A x with A's node coefficients (1, −w₀, −w₁, −w₂).
    let coefficients = [1.0, -w[0], -w[1], -w[2]];
    let mut grad_v = [0.0; PAIR_DOFS];
    for (m, cm) in coefficients.iter().enumerate() {
        for i in 0..3 {
            grad_v[3 * m + i] = 2.0 * cm * r[i];
        }
    }
    let mut hess_v = [[0.0; PAIR_DOFS]; PAIR_DOFS];
    for m in 0..4 {
        for n in 0..4 {
            for i in 0..3 {
                hess_v[3 * m + i][3 * n + i] = 2.0 * coefficients[m] * coefficients[n];
            }
        }
    }
    // The feature's free parameters θ: each moves the weights by ∂w/∂θ.
    let directions: Vec<[f64; 3]> = match closest.feature {
        Feature::Vertex(_) => vec![],
        Feature::Edge(i, j) => {
            let mut dw = [0.0; 3];
            dw[i] = -1.0;
            dw[j] = 1.0;
            vec![dw]
        }
        Feature::Face => vec![[-1.0, 1.0, 0.0], [-1.0, 0.0, 1.0]],
    };
    if !directions.is_empty() {
        let corners = [a, b, c];
        // E_k = Σ (∂wₘ/∂θ_k) xₘ, so ∂r/∂θ_k = −E_k and V_θθ = 2 EᵀE.
        let e: Vec<DVec3> = directions
            .iter()
            .map(|dw| dw[0] * corners[0] + dw[1] * corners[1] + dw[2] * corners[2])
            .collect();
        // V_xθ_k = 2 (∂A/∂θ_k)ᵀ r + 2 Aᵀ ∂r/∂θ_k.
        let v_xtheta: Vec<[f64; PAIR_DOFS]> = directions
            .iter()
            .zip(&e)
            .map(|(dw, ek)| {
                let dc = [0.0, -dw[0], -dw[1], -dw[2]];
                let mut col = [0.0; PAIR_DOFS];
                for m in 0..4 {
                    for i in 0..3 {
                        col[3 * m + i] = 2.0 * (dc[m] * r[i] - coefficients[m] * ek[i]);
                    }
                }
                col
            })
            .collect();
        let g = |k: usize, l: usize| 2.0 * e[k].dot(e[l]);
        // V_θθ⁻¹ for one or two parameters.
        let inverse: Vec<Vec<f64>> = if e.len() == 1 {
            vec![vec![1.0 / g(0, 0)]]
        } else {
            let det = g(0, 0) * g(1, 1) - g(0, 1) * g(1, 0);
            vec![
                vec![g(1, 1) / det, -g(0, 1) / det],
                vec![-g(1, 0) / det, g(0, 0) / det],
            ]
        };
        for (i, row) in hess_v.iter_mut().enumerate() {
            for (j, h) in row.iter_mut().enumerate() {
                for k in 0..e.len() {
                    for l in 0..e.len() {
                        *h -= v_xtheta[k][i] * inverse[k][l] * v_xtheta[l][j];
                    }
                }
            }
        }
    }
    let (energy, de, dde) = penalty.at(d);
    let grad_d = grad_v.map(|g| g / (2.0 * d));
    let mut hessian = [[0.0; PAIR_DOFS]; PAIR_DOFS];
    for i in 0..PAIR_DOFS {
        for j in 0..PAIR_DOFS {
            let hess_d = hess_v[i][j] / (2.0 * d) - grad_v[i] * grad_v[j] / (4.0 * d * d * d);
            hessian[i][j] = dde * grad_d[i] * grad_d[j] + de * hess_d;
        }
    }
    Some(PairTerms {
        gap: d,
        gap_gradient: grad_d,
        curvature: dde,
        energy,
        gradient: grad_d.map(|g| de * g),
        hessian,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const TRIANGLE: [DVec3; 3] = [
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(1.0, 0.1, 0.05),
        DVec3::new(0.2, 0.9, -0.1),
    ];

    fn pair(p: DVec3) -> [DVec3; 4] {
        [p, TRIANGLE[0], TRIANGLE[1], TRIANGLE[2]]
    }

    fn moved(x: [DVec3; 4], k: usize, h: f64) -> [DVec3; 4] {
        let mut y = x;
        y[k / 3][k % 3] += h;
        y
    }

    fn energy(x: [DVec3; 4], penalty: &GapPenalty) -> f64 {
        gap_penalty(x, penalty).map_or(0.0, |t| t.energy)
    }

    /// Points above the face, beside an edge and beyond a corner, each within d̂ = 0.5.
    fn cases() -> [(DVec3, Feature); 3] {
        [
            (DVec3::new(0.4, 0.3, 0.3), Feature::Face),
            (DVec3::new(0.5, -0.2, 0.2), Feature::Edge(0, 1)),
            (DVec3::new(-0.2, -0.15, 0.1), Feature::Vertex(0)),
        ]
    }

    #[test]
    fn the_closest_point_is_closer_than_any_other_point_of_the_triangle() {
        for (p, feature) in cases() {
            let closest = closest_point(p, TRIANGLE);
            assert_eq!(closest.feature, feature);
            let w = closest.weights;
            let q = w[0] * TRIANGLE[0] + w[1] * TRIANGLE[1] + w[2] * TRIANGLE[2];
            for i in 0..=20 {
                for j in 0..=(20 - i) {
                    let (s, t) = (i as f64 / 20.0, j as f64 / 20.0);
                    let y = (1.0 - s - t) * TRIANGLE[0] + s * TRIANGLE[1] + t * TRIANGLE[2];
                    assert!((p - q).length() <= (p - y).length() + 1e-12);
                }
            }
        }
    }

    #[test]
    fn the_gradient_and_the_hessian_match_finite_differences_on_each_feature() {
        let penalty = GapPenalty::new(3.0, 0.5, 0.7);
        let h = 1e-6;
        for (p, feature) in cases() {
            let x = pair(p);
            let terms = gap_penalty(x, &penalty).expect("within d̂");
            for k in 0..PAIR_DOFS {
                let fd = (energy(moved(x, k, h), &penalty) - energy(moved(x, k, -h), &penalty))
                    / (2.0 * h);
                let scale = terms.gradient.iter().fold(0.0, |m: f64, g| m.max(g.abs()));
                assert!(
                    (terms.gradient[k] - fd).abs() <= 1e-7 * scale,
                    "{feature:?} ∂e/∂x{k}: {} against {fd}",
                    terms.gradient[k]
                );
                let up = gap_penalty(moved(x, k, h), &penalty).expect("within d̂");
                let down = gap_penalty(moved(x, k, -h), &penalty).expect("within d̂");
                let hscale = terms
                    .hessian
                    .iter()
                    .flatten()
                    .fold(0.0, |m: f64, g| m.max(g.abs()));
                for i in 0..PAIR_DOFS {
                    let fd = (up.gradient[i] - down.gradient[i]) / (2.0 * h);
                    assert!(
                        (terms.hessian[i][k] - fd).abs() <= 1e-6 * hscale,
                        "{feature:?} ∂²e/∂x{i}∂x{k}: {} against {fd}",
                        terms.hessian[i][k]
                    );
                }
            }
        }
    }

    #[test]
    fn the_projected_hessian_is_the_positive_part_of_the_hessian() {
        let penalty = GapPenalty::new(3.0, 0.5, 0.7);
        let eigenvalues = |h: &[[f64; PAIR_DOFS]; PAIR_DOFS]| {
            faer::Mat::<f64>::from_fn(PAIR_DOFS, PAIR_DOFS, |i, j| h[i][j])
                .self_adjoint_eigenvalues(faer::Side::Lower)
                .unwrap()
        };
        let mut indefinite = 0;
        for (p, feature) in cases() {
            let terms = gap_penalty(pair(p), &penalty).expect("within d̂");
            let exact = eigenvalues(&terms.hessian);
            let projected = terms.projected_hessian();
            let scale = exact.iter().fold(0.0, |m: f64, e| m.max(e.abs()));
            // The same positive eigenvalues, the negative ones gone.
            let mut kept: Vec<f64> = exact.iter().map(|e| e.max(0.0)).collect();
            kept.sort_by(f64::total_cmp);
            for (a, b) in eigenvalues(&projected).iter().zip(&kept) {
                assert!(
                    (a - b).abs() <= 1e-10 * scale,
                    "{feature:?}: {a} against {b}"
                );
            }
            indefinite += usize::from(exact[0] < -1e-10 * scale);
            // H − P(H) is negative semidefinite.
            let mut difference = terms.hessian;
            for (row, prow) in difference.iter_mut().zip(&projected) {
                for (d, p) in row.iter_mut().zip(prow) {
                    *d -= p;
                }
            }
            assert!(eigenvalues(&difference).iter().all(|e| *e <= 1e-10 * scale));
        }
        // The edge and corner cases curve: their exact Hessians are indefinite.
        assert!(indefinite >= 2, "{indefinite}");
    }

    #[test]
    fn the_penalty_vanishes_beyond_the_contact_distance_and_pushes_the_node_off() {
        let penalty = GapPenalty::new(3.0, 0.5, 0.7);
        assert!(gap_penalty(pair(DVec3::new(0.4, 0.3, 0.6)), &penalty).is_none());
        let terms = gap_penalty(pair(DVec3::new(0.4, 0.3, 0.3)), &penalty).expect("within d̂");
        // The force on p, −∂e/∂p, points away from the face (up its normal, here roughly +z),
        // and the forces on the four nodes balance.
        assert!(-terms.gradient[2] > 0.0);
        for i in 0..3 {
            let sum: f64 = (0..4).map(|m| terms.gradient[3 * m + i]).sum();
            assert!(sum.abs() <= 1e-12 * terms.gradient[2].abs(), "{sum}");
        }
        // e = C (d̂ − d)².
        let expected = penalty.coefficient * (0.5 - terms.gap).powi(2);
        assert!((terms.energy - expected).abs() <= 1e-15 * expected);
    }
}
