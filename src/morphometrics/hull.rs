//! The enveloping surface of the gyrification index: the convex hull of the deformed outer
//! surface (Quickhull, by the `chull` crate), less the hull facets that close the surface's
//! opening rather than envelope it.

use glam::DVec3;

/// How the outer surface is open, and so which hull facets are not part of its envelope.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Opening {
    /// Open along its rim, at a base whose outward normal is `base` (−e₁ for the shells'
    /// basal plane X₁ = 0): the hull facets closing the opening are left out, those with all
    /// three corners on the rim and those facing the base (n · base > 1/2, where folds next
    /// to the rim dip below the base plane). A smooth hemisphere would otherwise have an
    /// envelope 3/2 its area.
    Rim { base: DVec3 },
    /// A film's top: only the hull facets facing along `up` envelope it (the rest of its hull
    /// spans the sides and the underside of the troughs).
    Facing { up: DVec3 },
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Facet {
    /// Unit outward normal.
    normal: DVec3,
    /// Support distance: the facet's plane is x · normal = offset.
    offset: f64,
    area: f64,
}

/// The envelope's facets.
#[derive(Clone, Debug)]
pub struct Envelope {
    facets: Vec<Facet>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
#[error("the convex hull of the outer surface failed: {0}")]
pub struct HullError(String);

impl Envelope {
    /// The envelope of `points`, `on_rim[i]` telling whether point i lies on the surface's open
    /// boundary.
    pub fn of(points: &[DVec3], on_rim: &[bool], opening: Opening) -> Result<Envelope, HullError> {
        if points.is_empty() {
            return Err(HullError("no points".into()));
        }
        // chull's tolerance is absolute: work in a box of unit size about the centroid.
        let centroid = points.iter().copied().sum::<DVec3>() / points.len() as f64;
        let scale = points
            .iter()
            .map(|p| (*p - centroid).abs().max_element())
            .fold(0.0, f64::max);
        if !(scale > 0.0 && scale.is_finite()) {
            return Err(HullError("the points are not finite and distinct".into()));
        }
        let scaled: Vec<Vec<f64>> = points
            .iter()
            .map(|p| ((*p - centroid) / scale).to_array().to_vec())
            .collect();
        let hull = chull::ConvexHull::try_new(&scaled, 1e-12, None)
            .map_err(|e| HullError(e.to_string()))?;
        let (vertices, indices) = hull.vertices_indices();
        // The hull's vertices are copies of the scaled points: find each one's point by its bits.
        let bits = |p: &[f64]| [p[0].to_bits(), p[1].to_bits(), p[2].to_bits()];
        let index: std::collections::HashMap<[u64; 3], usize> = scaled
            .iter()
            .enumerate()
            .map(|(i, p)| (bits(p), i))
            .collect();
        let point_of = |i: usize| {
            index
                .get(&bits(&vertices[i]))
                .copied()
                .ok_or_else(|| HullError("a hull vertex is none of the points".into()))
        };
        // chull's order of facets and of their corners varies from run to run (it iterates
        // hash sets): each facet starts at its smallest point and the facets are sorted, so
        // that the same points give the same envelope to the last bit.
        let mut triangles = indices
            .chunks_exact(3)
            .map(|t| {
                let t = [point_of(t[0])?, point_of(t[1])?, point_of(t[2])?];
                let first = (0..3).min_by_key(|&k| t[k]).expect("three corners");
                Ok([0, 1, 2].map(|k| t[(first + k) % 3]))
            })
            .collect::<Result<Vec<[usize; 3]>, HullError>>()?;
        triangles.sort_unstable();
        let mut corners: Vec<usize> = triangles.iter().flatten().copied().collect();
        corners.sort_unstable();
        corners.dedup();
        let inside = corners.iter().map(|&p| points[p]).sum::<DVec3>() / corners.len() as f64;
        let facets = triangles
            .iter()
            .filter(|t| !matches!(opening, Opening::Rim { .. }) || !t.iter().all(|&p| on_rim[p]))
            .filter_map(|t| {
                let [a, b, c] = t.map(|p| points[p]);
                let cross = (b - a).cross(c - a);
                let area = 0.5 * cross.length();
                if area == 0.0 {
                    return None;
                }
                // A convex hull's facets face away from any interior point.
                let mut normal = cross.normalize();
                if normal.dot(a - inside) < 0.0 {
                    normal = -normal;
                }
                Some(Facet {
                    normal,
                    offset: normal.dot(a),
                    area,
                })
            })
            .filter(|f| match opening {
                Opening::Rim { base } => f.normal.dot(base) <= 0.5,
                // Facets in a vertical plane have n · up = 0 to round-off.
                Opening::Facing { up } => f.normal.dot(up) > 1e-9,
            })
            .collect();
        Ok(Envelope { facets })
    }

    pub fn area(&self) -> f64 {
        self.facets.iter().map(|f| f.area).sum()
    }

    /// Distance from a point of the surface (inside the hull) to the envelope: the smallest
    /// distance to the planes of its facets.
    pub fn depth(&self, x: DVec3) -> f64 {
        self.facets
            .iter()
            .map(|f| f.offset - f.normal.dot(x))
            .fold(f64::INFINITY, f64::min)
            .max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube() -> Vec<DVec3> {
        let mut p = Vec::new();
        for i in 0..=4 {
            for j in 0..=4 {
                for k in 0..=4 {
                    p.push(DVec3::new(i as f64, j as f64, k as f64) * 0.5);
                }
            }
        }
        p
    }

    #[test]
    fn the_envelope_of_a_cube_with_coplanar_points_is_its_faces() {
        let cube = cube();
        let none = vec![false; cube.len()];
        let top = Envelope::of(&cube, &none, Opening::Facing { up: DVec3::Z }).unwrap();
        assert!((top.area() - 4.0).abs() < 1e-12, "{}", top.area());
        // Open at x = 0: the face there closes the opening, by its normal or by its rim.
        let base = Opening::Rim { base: DVec3::NEG_X };
        let by_normal = Envelope::of(&cube, &none, base).unwrap();
        assert!(
            (by_normal.area() - 20.0).abs() < 1e-12,
            "{}",
            by_normal.area()
        );
        let rim: Vec<bool> = cube.iter().map(|p| p.x == 0.0).collect();
        let down = Opening::Rim { base: DVec3::NEG_Z };
        let by_rim = Envelope::of(&cube, &rim, down).unwrap();
        assert!((by_rim.area() - 16.0).abs() < 1e-12, "{}", by_rim.area());
        let open = Envelope::of(&cube, &rim, base).unwrap();
        assert!((open.area() - 20.0).abs() < 1e-12, "{}", open.area());
        assert!((open.depth(DVec3::new(0.5, 0.8, 1.0)) - 0.8).abs() < 1e-12);
        // The open face is no part of the envelope: depth is measured to the others.
        assert!((open.depth(DVec3::new(0.1, 1.0, 1.0)) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn the_same_points_give_the_same_envelope_to_the_last_bit() {
        // A bumpy dome: many nearly coplanar hull facets, whose order chull varies.
        let mut points = Vec::new();
        for i in 0..40 {
            for j in 0..20 {
                let (phi, theta) = (i as f64 * 0.157, j as f64 * 0.078);
                let r = 20.0 + 0.3 * (5.0 * phi).sin() * (7.0 * theta).cos();
                points.push(
                    r * DVec3::new(
                        theta.cos(),
                        theta.sin() * phi.cos(),
                        theta.sin() * phi.sin(),
                    ),
                );
            }
        }
        let rim = vec![false; points.len()];
        let opening = Opening::Rim { base: DVec3::NEG_X };
        let measure = || {
            let e = Envelope::of(&points, &rim, opening).unwrap();
            let depths: Vec<u64> = points.iter().map(|&p| e.depth(p).to_bits()).collect();
            (e.area().to_bits(), depths)
        };
        let first = measure();
        for _ in 0..8 {
            assert!(measure() == first, "the envelope changed between calls");
        }
    }

    #[test]
    fn no_points_is_an_error_not_a_panic() {
        let base = Opening::Rim { base: DVec3::NEG_X };
        assert!(Envelope::of(&[], &[], base).is_err());
        let flat = [DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::ONE.with_z(0.0)];
        assert!(Envelope::of(&flat, &[false; 4], base).is_err());
    }
}
