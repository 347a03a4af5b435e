//! The folding wavelength on a planar cut (paper section 6 a: measured in the e₂–e₃ plane at the
//! x₁ of deepest sulcification): the curve where a plane cuts the deformed outer surface, its
//! crests (where it touches the envelope between sulci), and their mean spacing.

use super::hull::Envelope;
use super::surface::OuterSurface;
use glam::DVec3;
use std::collections::HashMap;

/// A polyline on the surface; `closed` when its last point joins its first.
#[derive(Clone, Debug)]
pub struct Curve {
    pub points: Vec<DVec3>,
    pub closed: bool,
}

/// The curve where the plane x · normal = offset cuts the surface: each triangle that the plane
/// crosses contributes a segment between two of its edges, and segments sharing an edge are
/// chained. Where the cut falls apart into several curves the longest one is returned.
pub fn cut(surface: &OuterSurface, normal: DVec3, offset: f64) -> Option<Curve> {
    // A point on the plane counts as above it, so every crossing is through an edge's interior
    // or its lower end and every segment has two distinct ends.
    let side: Vec<f64> = surface
        .points
        .iter()
        .map(|p| p.dot(normal) - offset)
        .collect();
    let above = |i: usize| side[i] >= 0.0;
    let key = |a: usize, b: usize| (a.min(b), a.max(b));
    let mut ends_of: HashMap<(usize, usize), Vec<usize>> = HashMap::new();
    let mut segments: Vec<[(usize, usize); 2]> = Vec::new();
    for t in surface.triangles() {
        let crossing: Vec<(usize, usize)> = [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])]
            .into_iter()
            .filter(|&(a, b)| above(a) != above(b))
            .map(|(a, b)| key(a, b))
            .collect();
        if let [e0, e1] = crossing[..] {
            for e in [e0, e1] {
                ends_of.entry(e).or_default().push(segments.len());
            }
            segments.push([e0, e1]);
        }
    }
    let point_on = |(a, b): (usize, usize)| {
        let t = side[a] / (side[a] - side[b]);
        surface.points[a] + (surface.points[b] - surface.points[a]) * t
    };
    let mut used = vec![false; segments.len()];
    let mut best: Option<Curve> = None;
    let mut best_length = 0.0;
    for start in 0..segments.len() {
        if used[start] {
            continue;
        }
        // Walk from the start segment both ways, edge to edge.
        used[start] = true;
        let mut chain: Vec<(usize, usize)> = vec![segments[start][0], segments[start][1]];
        let mut closed = false;
        for direction in 0..2 {
            loop {
                let end = *chain.last().expect("two ends");
                let next = ends_of[&end].iter().copied().find(|&s| !used[s]);
                let Some(s) = next else { break };
                used[s] = true;
                let [e0, e1] = segments[s];
                let other = if e0 == end { e1 } else { e0 };
                if other == chain[0] {
                    closed = true;
                    break;
                }
                chain.push(other);
            }
            if closed {
                break;
            }
            if direction == 0 {
                chain.reverse();
            }
        }
        let points: Vec<DVec3> = chain.into_iter().map(point_on).collect();
        let length = polyline_length(&points, closed);
        if length > best_length {
            best_length = length;
            best = Some(Curve { points, closed });
        }
    }
    best
}

fn polyline_length(points: &[DVec3], closed: bool) -> f64 {
    let open: f64 = points.windows(2).map(|w| w[0].distance(w[1])).sum();
    match (closed, points.first(), points.last()) {
        (true, Some(a), Some(b)) => open + a.distance(*b),
        _ => open,
    }
}

/// The folding wavelength on a cut.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Wavelength {
    /// Mean straight-line distance between consecutive crests.
    pub mean: f64,
    pub crests: usize,
}

/// Crests of the curve: between each pair of consecutive sulci (runs of points deeper than
/// `sulcus_depth` below the envelope), the point that comes closest to the envelope (the middle
/// one where several come equally close). On an open curve the stretches before the first and
/// after the last sulcus hold a crest too.
pub fn crests(curve: &Curve, envelope: &Envelope, sulcus_depth: f64) -> Vec<DVec3> {
    let depth: Vec<f64> = curve.points.iter().map(|&p| envelope.depth(p)).collect();
    let n = depth.len();
    let deep = |i: usize| depth[i % n] > sulcus_depth;
    // Stretches between sulci, as index ranges (on a closed curve, starting after a sulcus).
    let mut gaps: Vec<Vec<usize>> = Vec::new();
    if curve.closed {
        let Some(first_deep) = (0..n).find(|&i| deep(i)) else {
            return Vec::new();
        };
        let mut gap = Vec::new();
        for i in first_deep..first_deep + n {
            if deep(i) {
                if !gap.is_empty() {
                    gaps.push(std::mem::take(&mut gap));
                }
            } else {
                gap.push(i % n);
            }
        }
        if !gap.is_empty() {
            gaps.push(gap);
        }
    } else {
        if !(0..n).any(deep) {
            return Vec::new();
        }
        let mut gap = Vec::new();
        for i in 0..n {
            if deep(i) {
                if !gap.is_empty() {
                    gaps.push(std::mem::take(&mut gap));
                }
            } else {
                gap.push(i);
            }
        }
        if !gap.is_empty() {
            gaps.push(gap);
        }
    }
    gaps.iter()
        .map(|gap| {
            let least = gap.iter().map(|&i| depth[i]).fold(f64::INFINITY, f64::min);
            // "Equally close": within a hundredth of the sulcus threshold.
            let touching: Vec<usize> = gap
                .iter()
                .copied()
                .filter(|&i| depth[i] <= least + 0.01 * sulcus_depth)
                .collect();
            curve.points[touching[touching.len() / 2]]
        })
        .collect()
}

/// The mean crest-to-crest distance on the cut; None with fewer than two crests (on a closed
/// curve, one crest between one sulcus gives no spacing either).
pub fn wavelength(curve: &Curve, envelope: &Envelope, sulcus_depth: f64) -> Option<Wavelength> {
    let crests = crests(curve, envelope, sulcus_depth);
    let mut spacings: Vec<f64> = crests.windows(2).map(|w| w[0].distance(w[1])).collect();
    if curve.closed && crests.len() > 2 {
        spacings.push(crests[crests.len() - 1].distance(crests[0]));
    }
    if spacings.is_empty() || (curve.closed && crests.len() < 2) {
        return None;
    }
    Some(Wavelength {
        mean: spacings.iter().sum::<f64>() / spacings.len() as f64,
        crests: crests.len(),
    })
}
