//! Self-contact of the outer surface: a penalty on the gap between an outer node and an outer
//! triangle it is not a corner of, and between two outer edges that share no node. The
//! reference paper has no contact; without it our folds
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
//! other with κ (d̂ − d)/d̂) and A_p the node's share of the reference surface. That force is
//! bounded (κ A_p at d = 0), so a fold that presses harder is stopped only by the line search's
//! crossing test, and Newton, whose equilibrium then lies beyond it, stalls against the wall
//! (docs/history.md, twenty-fourth cut). The barrier law of Incremental Potential Contact (Li et
//! al. 2020) grows without bound instead:
//!
//!   b(d) = −C_b (d − d̂)² ln(d / d̂)  for d < d̂,   C_b = C / (ln 2 + ½),
//!
//! twice continuously differentiable at d̂ (b = b′ = b″ = 0 there), scaled so that the walls
//! press with κ/2 at d = d̂/2, as under the penalty. The barrier is the default: over the folding
//! scenes it takes as many Newton iterations as the penalty or fewer, to the same folds, and at
//! n = 64 it carries the snap-through past the penalty's stall (BENCHMARKS.md, twenty-fifth cut).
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
//!
//! Two walls can also cross edge over edge with every node far from the other wall's
//! triangles (two creases meeting crosswise, at gaps well below an edge's length), which no
//! node–triangle term resists. For edges (p₁, q₁) and (p₂, q₂) the gap is the distance between
//! the segments, r = x₁(s) − x₂(t) at their closest points, with the same penalty (A the mean
//! of the two edges' shares of the surface) and the same derivatives, θ the parameters s, t
//! not at an end. Where the edges turn parallel the closest points stop being unique and
//! V_θθ singular, so that term is multiplied by the mollifier of Li et al. (Incremental
//! Potential Contact, 2020): m(c) = (2 − c/ε×) c/ε× for c = |e₁ × e₂|² < ε× = 10⁻³ |e₁|²|e₂|²
//! at rest, 1 beyond; m e stays continuously differentiable as the edges pass parallel.

use glam::DVec3;
use serde::{Deserialize, Serialize};

/// The dofs of a pair, node–triangle (p, a, b, c) or edge–edge (p₁, q₁, p₂, q₂): three each.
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

/// `mechanics.contact.law`: the energy of a gap d < d̂ (module doc).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactLaw {
    /// e(d) = C (d̂ − d)².
    Penalty,
    /// b(d) = −C_b (d − d̂)² ln(d / d̂), unbounded as d → 0.
    #[default]
    Barrier,
}

/// The energy of a gap d < d̂: the penalty C (d̂ − d)² or the barrier.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GapPenalty {
    /// d̂.
    pub distance: f64,
    /// C = κ A_p / (2 d̂).
    pub coefficient: f64,
    pub law: ContactLaw,
}

impl GapPenalty {
    /// For contact stiffness κ, distance d̂ and the node's reference area A_p.
    pub fn new(stiffness: f64, distance: f64, area: f64, law: ContactLaw) -> Self {
        GapPenalty {
            distance,
            coefficient: stiffness * area / (2.0 * distance),
            law,
        }
    }

    /// (e, e′, e″) at gap d < d̂; the barrier is +∞ at d = 0.
    fn at(&self, d: f64) -> (f64, f64, f64) {
        let c = self.coefficient;
        match self.law {
            ContactLaw::Penalty => {
                let gap = self.distance - d;
                (c * gap * gap, -2.0 * c * gap, 2.0 * c)
            }
            ContactLaw::Barrier => {
                let c = c / (std::f64::consts::LN_2 + 0.5);
                let (s, log) = (d - self.distance, (d / self.distance).ln());
                (
                    -c * s * s * log,
                    -c * (2.0 * s * log + s * s / d),
                    -c * (2.0 * log + 4.0 * s / d - s * s / (d * d)),
                )
            }
        }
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
    /// The terms of a pair whose triangle (or second edge) was reflected in the plane through
    /// the origin with unit normal m before they were formed: with R = I − 2 m mᵀ applied to
    /// those corners, the derivatives in the unreflected coordinates are S g and S H S,
    /// S = diag(I, R, R, R) (R is orthogonal and symmetric), the first `first` corners the
    /// unreflected side.
    pub fn reflected_back(mut self, m: DVec3, first: usize) -> PairTerms {
        let r = |i: usize, j: usize| f64::from(u8::from(i == j)) - 2.0 * m[i] * m[j];
        let side = |block: usize| block >= first;
        let map = |v: &mut [f64; PAIR_DOFS]| {
            for block in (0..4).filter(|&b| side(b)) {
                let w: [f64; 3] = std::array::from_fn(|i| v[3 * block + i]);
                for i in 0..3 {
                    v[3 * block + i] = (0..3).map(|j| r(i, j) * w[j]).sum();
                }
            }
        };
        map(&mut self.gap_gradient);
        map(&mut self.gradient);
        // S H S: the columns' blocks, then the rows'.
        for row in self.hessian.iter_mut() {
            map(row);
        }
        for j in 0..PAIR_DOFS {
            let mut column: [f64; PAIR_DOFS] = std::array::from_fn(|i| self.hessian[i][j]);
            map(&mut column);
            for (i, c) in column.into_iter().enumerate() {
                self.hessian[i][j] = c;
            }
        }
        self
    }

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

/// The squared gap V = |r|², r = Σₘ cₘ xₘ, with its gradient and Hessian in x at the closest
/// points (`coefficients` c), where those points slide along the feature's free parameters θ,
/// ∂c/∂θ_k the `directions` (so ∂r/∂θ_k = R_k = Σₘ ∂cₘ/∂θ_k xₘ, V_θθ = 2 RᵀR).
fn squared_gap(
    x: [DVec3; 4],
    coefficients: [f64; 4],
    directions: &[[f64; 4]],
) -> (DVec3, [f64; PAIR_DOFS], [[f64; PAIR_DOFS]; PAIR_DOFS]) {
    let combine = |c: &[f64; 4]| gap_vector(x, c);
    let r = combine(&coefficients);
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
    if directions.is_empty() {
        return (r, grad_v, hess_v);
    }
    let slides: Vec<DVec3> = directions.iter().map(combine).collect();
    // V_xθ_k = 2 (∂A/∂θ_k)ᵀ r + 2 Aᵀ R_k.
    let v_xtheta: Vec<[f64; PAIR_DOFS]> = directions
        .iter()
        .zip(&slides)
        .map(|(dc, rk)| {
            let mut col = [0.0; PAIR_DOFS];
            for m in 0..4 {
                for i in 0..3 {
                    col[3 * m + i] = 2.0 * (dc[m] * r[i] + coefficients[m] * rk[i]);
                }
            }
            col
        })
        .collect();
    let g = |k: usize, l: usize| 2.0 * slides[k].dot(slides[l]);
    // V_θθ⁻¹ for one or two parameters.
    let inverse: Vec<Vec<f64>> = if slides.len() == 1 {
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
            for k in 0..slides.len() {
                for l in 0..slides.len() {
                    *h -= v_xtheta[k][i] * inverse[k][l] * v_xtheta[l][j];
                }
            }
        }
    }
    (r, grad_v, hess_v)
}

/// r = Σₘ cₘ xₘ for the closest points' node coefficients c.
fn gap_vector(x: [DVec3; 4], coefficients: &[f64; 4]) -> DVec3 {
    (0..4).fold(DVec3::ZERO, |s, m| s + coefficients[m] * x[m])
}

/// Whether the gap |r| is below d̂ (and positive: at d = 0 the walls touch). Checked before any
/// derivative is formed: nearly all candidate pairs of the broad phase lie beyond d̂.
fn within(r: DVec3, penalty: &GapPenalty) -> bool {
    let d = r.length();
    d < penalty.distance && d > 0.0
}

/// e(d) from V = d² and its derivatives: None beyond d̂ (or at d = 0, where the walls touch).
fn penalty_terms(
    (r, grad_v, hess_v): (DVec3, [f64; PAIR_DOFS], [[f64; PAIR_DOFS]; PAIR_DOFS]),
    penalty: &GapPenalty,
) -> Option<PairTerms> {
    if !within(r, penalty) {
        return None;
    }
    let d = r.length();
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

/// e(d(x)) with its gradient and Hessian for x = (p, a, b, c), where the gap d is below d̂ (and
/// positive): None beyond d̂.
pub fn gap_penalty(x: [DVec3; 4], penalty: &GapPenalty) -> Option<PairTerms> {
    let [p, a, b, c] = x;
    let closest = closest_point(p, [a, b, c]);
    let w = closest.weights;
    // r = p − q = A x with A's node coefficients (1, −w₀, −w₁, −w₂); the feature's free
    // parameters θ move the weights by ∂w/∂θ.
    let coefficients = [1.0, -w[0], -w[1], -w[2]];
    if !within(gap_vector(x, &coefficients), penalty) {
        return None;
    }
    let directions: Vec<[f64; 4]> = match closest.feature {
        Feature::Vertex(_) => vec![],
        Feature::Edge(i, j) => {
            let mut dc = [0.0; 4];
            dc[1 + i] = 1.0;
            dc[1 + j] = -1.0;
            vec![dc]
        }
        Feature::Face => vec![[0.0, 1.0, -1.0, 0.0], [0.0, 1.0, 0.0, -1.0]],
    };
    penalty_terms(squared_gap(x, coefficients, &directions), penalty)
}

/// The closest points of segments p₁q₁ and p₂q₂, x₁(s) = p₁ + s (q₁ − p₁) and
/// x₂(t) = p₂ + t (q₂ − p₂), s and t in [0, 1] (Ericson, Real-Time Collision Detection, §5.1.9):
/// (s, t). Parallel segments take s = 0.
pub fn closest_points_of_segments([p1, q1, p2, q2]: [DVec3; 4]) -> (f64, f64) {
    let (d1, d2, r) = (q1 - p1, q2 - p2, p1 - p2);
    let (a, e, f) = (d1.dot(d1), d2.dot(d2), d2.dot(r));
    let (b, c) = (d1.dot(d2), d1.dot(r));
    let denominator = a * e - b * b;
    let mut s = match denominator > 0.0 {
        true => ((b * f - c * e) / denominator).clamp(0.0, 1.0),
        false => 0.0,
    };
    let mut t = (b * s + f) / e;
    if t < 0.0 {
        t = 0.0;
        s = (-c / a).clamp(0.0, 1.0);
    } else if t > 1.0 {
        t = 1.0;
        s = ((b - c) / a).clamp(0.0, 1.0);
    }
    (s, t)
}

/// The penalty of two edges: the gap penalty of their distance, times a mollifier that takes
/// it to zero as the edges turn parallel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EdgePenalty {
    pub gap: GapPenalty,
    /// ε× = 10⁻³ |e₁|² |e₂|² at rest: below it, c = |e₁ × e₂|² mollifies.
    pub parallel: f64,
}

impl EdgePenalty {
    /// For the edges' reference lengths.
    pub fn new(gap: GapPenalty, lengths: [f64; 2]) -> Self {
        EdgePenalty {
            gap,
            parallel: 1e-3 * (lengths[0] * lengths[1]).powi(2),
        }
    }
}

/// The mollifier m(c) = (2 − c/ε×) c/ε× below ε×, 1 beyond (Li et al., IPC, 2020, eq. 14), with
/// c = |e₁ × e₂|² = |e₁|²|e₂|² − (e₁·e₂)² of x = (p₁, q₁, p₂, q₂): (m, ∇m, ∇²m), or None at 1.
#[allow(clippy::type_complexity)]
fn parallel_mollifier(
    x: [DVec3; 4],
    epsilon: f64,
) -> Option<(f64, [f64; PAIR_DOFS], [[f64; PAIR_DOFS]; PAIR_DOFS])> {
    let (u, v) = (x[1] - x[0], x[3] - x[2]);
    let (uu, vv, uv) = (u.dot(u), v.dot(v), u.dot(v));
    let c = uu * vv - uv * uv;
    if c >= epsilon {
        return None;
    }
    let (m, dm, ddm) = (
        (2.0 - c / epsilon) * c / epsilon,
        2.0 / epsilon - 2.0 * c / (epsilon * epsilon),
        -2.0 / (epsilon * epsilon),
    );
    // ∂c/∂u, ∂c/∂v and the blocks of ∇²c in (u, v).
    let (cu, cv) = (2.0 * vv * u - 2.0 * uv * v, 2.0 * uu * v - 2.0 * uv * u);
    let huu = |i: usize, j: usize| 2.0 * vv * f64::from(u8::from(i == j)) - 2.0 * v[i] * v[j];
    let hvv = |i: usize, j: usize| 2.0 * uu * f64::from(u8::from(i == j)) - 2.0 * u[i] * u[j];
    let huv = |i: usize, j: usize| {
        4.0 * u[i] * v[j] - 2.0 * v[i] * u[j] - 2.0 * uv * f64::from(u8::from(i == j))
    };
    // u = q₁ − p₁ and v = q₂ − p₂: each node's sign in each.
    let su = [-1.0, 1.0, 0.0, 0.0];
    let sv = [0.0, 0.0, -1.0, 1.0];
    let grad_c: [f64; PAIR_DOFS] =
        std::array::from_fn(|k| su[k / 3] * cu[k % 3] + sv[k / 3] * cv[k % 3]);
    let hessian = std::array::from_fn(|k| {
        std::array::from_fn(|l| {
            let (m1, i, m2, j) = (k / 3, k % 3, l / 3, l % 3);
            let hcc = su[m1] * su[m2] * huu(i, j)
                + su[m1] * sv[m2] * huv(i, j)
                + sv[m1] * su[m2] * huv(j, i)
                + sv[m1] * sv[m2] * hvv(i, j);
            ddm * grad_c[k] * grad_c[l] + dm * hcc
        })
    });
    Some((m, grad_c.map(|g| dm * g), hessian))
}

/// The penalty of edges (p₁, q₁) and (p₂, q₂) that share no node, x = (p₁, q₁, p₂, q₂): m(x) e(d(x))
/// with its gradient and Hessian, d the distance between the segments. It holds off two walls
/// crossing edge over edge, which no node–triangle pair sees while the nodes stay apart.
/// None beyond d̂.
pub fn edge_gap_penalty(x: [DVec3; 4], penalty: &EdgePenalty) -> Option<PairTerms> {
    let (s, t) = closest_points_of_segments(x);
    // r = x₁(s) − x₂(t); the parameters not at an end slide.
    let coefficients = [1.0 - s, s, t - 1.0, -t];
    if !within(gap_vector(x, &coefficients), &penalty.gap) {
        return None;
    }
    let mut directions = Vec::new();
    if s > 0.0 && s < 1.0 {
        directions.push([-1.0, 1.0, 0.0, 0.0]);
    }
    if t > 0.0 && t < 1.0 {
        directions.push([0.0, 0.0, 1.0, -1.0]);
    }
    let terms = penalty_terms(squared_gap(x, coefficients, &directions), &penalty.gap)?;
    let Some((m, grad_m, hess_m)) = parallel_mollifier(x, penalty.parallel) else {
        return Some(terms);
    };
    // ∇(m e) = m ∇e + e ∇m, ∇²(m e) = m ∇²e + ∇e ∇mᵀ + ∇m ∇eᵀ + e ∇²m.
    let (e, ge) = (terms.energy, terms.gradient);
    Some(PairTerms {
        energy: m * e,
        gradient: std::array::from_fn(|k| m * ge[k] + e * grad_m[k]),
        hessian: std::array::from_fn(|k| {
            std::array::from_fn(|l| {
                m * terms.hessian[k][l] + ge[k] * grad_m[l] + grad_m[k] * ge[l] + e * hess_m[k][l]
            })
        }),
        curvature: m * terms.curvature,
        ..terms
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

    /// The gradient and the Hessian of `terms` at x against central differences.
    fn check_derivatives(
        terms: impl Fn([DVec3; 4]) -> Option<PairTerms>,
        x: [DVec3; 4],
        label: &str,
    ) {
        let h = 1e-6;
        let at = terms(x).expect("within d̂");
        let energy = |y| terms(y).map_or(0.0, |t: PairTerms| t.energy);
        let scale = at.gradient.iter().fold(0.0, |m: f64, g| m.max(g.abs()));
        let hscale = at
            .hessian
            .iter()
            .flatten()
            .fold(0.0, |m: f64, g| m.max(g.abs()));
        for k in 0..PAIR_DOFS {
            let fd = (energy(moved(x, k, h)) - energy(moved(x, k, -h))) / (2.0 * h);
            assert!(
                (at.gradient[k] - fd).abs() <= 1e-7 * scale,
                "{label} ∂e/∂x{k}: {} against {fd}",
                at.gradient[k]
            );
            let up = terms(moved(x, k, h)).expect("within d̂");
            let down = terms(moved(x, k, -h)).expect("within d̂");
            for i in 0..PAIR_DOFS {
                let fd = (up.gradient[i] - down.gradient[i]) / (2.0 * h);
                assert!(
                    (at.hessian[i][k] - fd).abs() <= 1e-6 * hscale,
                    "{label} ∂²e/∂x{i}∂x{k}: {} against {fd}",
                    at.hessian[i][k]
                );
            }
        }
    }

    #[test]
    fn the_gradient_and_the_hessian_match_finite_differences_on_each_feature() {
        for law in [ContactLaw::Penalty, ContactLaw::Barrier] {
            let penalty = GapPenalty::new(3.0, 0.5, 0.7, law);
            for (p, feature) in cases() {
                check_derivatives(
                    |x| gap_penalty(x, &penalty),
                    pair(p),
                    &format!("{law:?} {feature:?}"),
                );
            }
        }
    }

    #[test]
    fn the_barrier_presses_as_the_penalty_at_half_the_distance_and_grows_without_bound() {
        let [penalty, barrier] = [ContactLaw::Penalty, ContactLaw::Barrier]
            .map(|law| GapPenalty::new(3.0, 0.5, 0.7, law));
        let (_, p, _) = penalty.at(0.25);
        let (_, b, _) = barrier.at(0.25);
        assert!((b - p).abs() <= 1e-14 * p.abs(), "{b} against {p}");
        // Twice continuously differentiable at d̂, where the penalty is once.
        let (e, de, dde) = barrier.at(0.5);
        assert!(e == 0.0 && de == 0.0 && dde == 0.0, "{e} {de} {dde}");
        assert!(penalty.at(0.5).2 > 0.0);
        // The penalty's force is bounded by 2 C d̂; the barrier's passes any bound as d → 0.
        let bound = 2.0 * penalty.coefficient * 0.5;
        assert!(-penalty.at(1e-9).1 <= bound);
        assert!(-barrier.at(1e-6).1 > 1e4 * bound && barrier.at(1e-6).0 > barrier.at(1e-3).0);
        assert_eq!(barrier.at(0.0).0, f64::INFINITY);
    }

    /// Edge pairs (p₁, q₁, p₂, q₂) within d̂ = 0.5 of each other: crossing (both closest points
    /// inside), beyond one's end, end to end, and nearly parallel (mollified).
    fn edge_cases() -> [(&'static str, [DVec3; 4]); 4] {
        let (p1, q1) = (DVec3::ZERO, DVec3::new(1.0, 0.05, -0.02));
        let with = |p2: [f64; 3], q2: [f64; 3]| [p1, q1, DVec3::from(p2), DVec3::from(q2)];
        [
            ("crossing", with([0.5, -0.5, 0.2], [0.4, 0.5, 0.25])),
            ("beyond an end", with([1.2, -0.5, 0.1], [1.25, 0.5, 0.15])),
            ("end to end", with([1.2, 0.1, 0.1], [2.0, 0.5, 0.3])),
            (
                "nearly parallel",
                with([0.1, 0.02, 0.2], [0.9, 0.06, 0.195]),
            ),
        ]
    }

    fn edge_penalty(x: [DVec3; 4], law: ContactLaw) -> EdgePenalty {
        EdgePenalty::new(
            GapPenalty::new(3.0, 0.5, 0.7, law),
            [(x[1] - x[0]).length(), (x[3] - x[2]).length()],
        )
    }

    #[test]
    fn the_closest_points_of_two_segments_are_closer_than_any_others() {
        for (label, x) in edge_cases() {
            let (s, t) = closest_points_of_segments(x);
            let at = |s: f64, t: f64| (x[0].lerp(x[1], s) - x[2].lerp(x[3], t)).length();
            for i in 0..=40 {
                for j in 0..=40 {
                    let (si, tj) = (i as f64 / 40.0, j as f64 / 40.0);
                    assert!(at(s, t) <= at(si, tj) + 1e-12, "{label}");
                }
            }
        }
        let (s, t) = closest_points_of_segments(edge_cases()[0].1);
        assert!(s > 0.0 && s < 1.0 && t > 0.0 && t < 1.0, "{s} {t}");
    }

    #[test]
    fn the_edge_penalty_matches_finite_differences_on_each_feature() {
        for law in [ContactLaw::Penalty, ContactLaw::Barrier] {
            for (label, x) in edge_cases() {
                let penalty = edge_penalty(x, law);
                let (u, v) = (x[1] - x[0], x[3] - x[2]);
                let mollified = u.cross(v).length_squared() < penalty.parallel;
                assert_eq!(mollified, label == "nearly parallel", "{label}");
                let label = format!("{law:?} {label}");
                check_derivatives(|y| edge_gap_penalty(y, &penalty), x, &label);
            }
        }
    }

    #[test]
    fn the_edge_penalty_pushes_crossing_edges_apart_and_fades_as_they_turn_parallel() {
        let x = edge_cases()[0].1;
        let penalty = edge_penalty(x, ContactLaw::Penalty);
        let terms = edge_gap_penalty(x, &penalty).expect("within d̂");
        // The upper edge is pushed up, the lower one down, and the forces balance.
        assert!(-(terms.gradient[8] + terms.gradient[11]) > 0.0);
        assert!(-(terms.gradient[2] + terms.gradient[5]) < 0.0);
        for i in 0..3 {
            let sum: f64 = (0..4).map(|m| terms.gradient[3 * m + i]).sum();
            assert!(sum.abs() <= 1e-12 * terms.gradient[8].abs(), "{sum}");
        }
        // Parallel edges 0.2 apart: no penalty, and it grows from zero as they turn.
        let (p1, q1) = (DVec3::ZERO, DVec3::X);
        let turned = |angle: f64| {
            let v = 0.8 * DVec3::new(angle.cos(), angle.sin(), 0.0);
            let p2 = DVec3::new(0.5, 0.0, 0.2) - 0.5 * v;
            [p1, q1, p2, p2 + v]
        };
        let penalty = edge_penalty(turned(0.0), ContactLaw::Penalty);
        let energy = |angle| edge_gap_penalty(turned(angle), &penalty).map_or(0.0, |t| t.energy);
        assert_eq!(energy(0.0), 0.0);
        let full = penalty.gap.coefficient * 0.3 * 0.3;
        let (small, beyond) = (energy(0.005), energy(0.1));
        assert!(small > 0.0 && small < 0.1 * full, "{small} against {full}");
        assert!(
            (beyond - full).abs() <= 1e-12 * full,
            "{beyond} against {full}"
        );
    }

    #[test]
    fn the_projected_hessian_is_the_positive_part_of_the_hessian() {
        let penalty = GapPenalty::new(3.0, 0.5, 0.7, ContactLaw::Penalty);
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
        let penalty = GapPenalty::new(3.0, 0.5, 0.7, ContactLaw::Penalty);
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
