//! Vertex normals and the mean curvature of a triangulated surface, by the cotangent Laplace–
//! Beltrami operator (Meyer, Desbrun, Schröder & Barr 2003): at vertex i,
//! Δx_i = 1/(2 A_i) Σ_j (cot α_ij + cot β_ij)(x_j − x_i) = −2 H_i n_i,
//! A_i the mixed Voronoi area of vertex i (Meyer et al., section 3.3: Voronoi where a triangle
//! is not obtuse, a half or a quarter of its area where it is). H > 0 where the surface bulges outward
//! (on a sphere of radius R, H = 1/R: within 4 % on the
//! n = 16 shell, except 60 % high at the cube-sphere's three valence-3 corners).

use glam::DVec3;

/// Area-weighted unit normals at the vertices; triangles wound counter-clockwise seen from
/// outside.
pub fn vertex_normals(points: &[DVec3], triangles: &[[usize; 3]]) -> Vec<DVec3> {
    let mut n = vec![DVec3::ZERO; points.len()];
    for t in triangles {
        let [a, b, c] = t.map(|i| points[i]);
        let twice_area_normal = (b - a).cross(c - a);
        for &i in t {
            n[i] += twice_area_normal;
        }
    }
    n.into_iter().map(|v| v.normalize_or_zero()).collect()
}

/// Mean curvature at each vertex (0 on the rim, where the stencil is open, and on isolated
/// points).
pub fn mean_curvature(points: &[DVec3], triangles: &[[usize; 3]]) -> Vec<f64> {
    let mut laplace = vec![DVec3::ZERO; points.len()];
    let mut area = vec![0.0; points.len()];
    let mut edge_uses = std::collections::HashMap::new();
    for t in triangles {
        let x = t.map(|i| points[i]);
        let a = 0.5 * (x[1] - x[0]).cross(x[2] - x[0]).length();
        let corner_cot = |k: usize| {
            let (u, v) = (x[(k + 1) % 3] - x[k], x[(k + 2) % 3] - x[k]);
            u.dot(v) / u.cross(v).length().max(1e-300)
        };
        let cots = [0, 1, 2].map(corner_cot);
        let obtuse = cots.iter().position(|&c| c < 0.0);
        for k in 0..3 {
            area[t[k]] += match obtuse {
                None => {
                    // (|x_k x_{k+1}|² cot ∠_{k+2} + |x_k x_{k+2}|² cot ∠_{k+1}) / 8
                    let (n1, n2) = ((k + 1) % 3, (k + 2) % 3);
                    (x[k].distance_squared(x[n1]) * cots[n2]
                        + x[k].distance_squared(x[n2]) * cots[n1])
                        / 8.0
                }
                Some(o) if o == k => a / 2.0,
                Some(_) => a / 4.0,
            };
            // The angle at corner k weighs the opposite edge (i, j).
            let (i, j) = (t[(k + 1) % 3], t[(k + 2) % 3]);
            let cot = cots[k];
            laplace[i] += cot * (points[j] - points[i]);
            laplace[j] += cot * (points[i] - points[j]);
            *edge_uses.entry((i.min(j), i.max(j))).or_insert(0u8) += 1;
        }
    }
    let mut on_rim = vec![false; points.len()];
    for (&(i, j), &uses) in &edge_uses {
        if uses < 2 {
            on_rim[i] = true;
            on_rim[j] = true;
        }
    }
    let normals = vertex_normals(points, triangles);
    (0..points.len())
        .map(|i| {
            if on_rim[i] || area[i] == 0.0 {
                return 0.0;
            }
            // Σ cot weights (x_j − x_i) / (2 A_i) = Δx = −2 H n.
            -(laplace[i] / (2.0 * area[i])).dot(normals[i]) / 2.0
        })
        .collect()
}
