//! Morphometrics of the deformed outer surface, the numbers the paper reads off its figures:
//!
//! - the gyrification index GI = A / A_env, the surface's area over that of its envelope (the
//!   convex hull, less its facets across the opening: `hull`), 1 for a smooth convex surface
//!   and larger the more it folds (paper section 1: about 2.55 for adult human brains);
//! - the sulcal depth, each point's distance to the envelope: its area-weighted mean and its
//!   maximum;
//! - the folding wavelength on a planar cut (section 6 a), by default the cut through the
//!   deepest point (the paper measures "at the locations of deepest sulcification"; half way
//!   along the surface's extent where no point lies below the envelope): `cut`;
//! - the fold onset (section 6 b): the largest coordinate along the cut normal (x₁ on the
//!   shells) of a point deeper than the sulcus threshold. Folding reaches from there down to the
//!   basal plane; a surface with no such point is smooth.
//!
//! - the surface's self-intersections: pairs of its triangles that pass through each other,
//!   where the walls of a fold have met and, with no contact in the model, gone on into each
//!   other (`self_intersection`);
//! - on a shell, the points beyond its basal plane: the plane is a mirror plane (u₁ = 0), so a
//!   point folded past it overlaps the shell's mirror image (the model allows it; its
//!   self-contact holds the surface off its reflection).
//!
//! A point counts as in a sulcus where it lies deeper than `sulcus_depth` below the envelope;
//! `run::morphometry` sets it to a quarter of the cortical thickness.

pub mod cell_grid;
pub mod curvature;
pub mod cut;
pub mod hull;
pub mod self_intersection;
pub mod surface;

use glam::DVec3;
use hull::{Envelope, HullError, Opening};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use surface::OuterSurface;

/// Where the wavelength is measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CutAt {
    /// Through the deepest point of the surface.
    DeepestSulcus,
    /// At this coordinate along the cut normal.
    At(f64),
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    pub opening: Opening,
    /// Normal of the cutting planes (e₁ on the shells: cuts in the e₂–e₃ plane).
    pub cut_normal: DVec3,
    pub cut_at: CutAt,
    pub sulcus_depth: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Morphometrics {
    pub gyrification_index: f64,
    pub sulcal_depth_mean: f64,
    pub sulcal_depth_max: f64,
    /// Coordinate of the cut along its normal (x₁ on the shells).
    pub wavelength_cut: f64,
    /// Mean crest-to-crest distance on the cut; None with fewer than two crests there.
    pub wavelength: Option<f64>,
    pub wavelength_crests: usize,
    /// Largest coordinate along the cut normal of a point in a sulcus; None on a smooth surface.
    pub fold_onset: Option<f64>,
    /// Pairs of the surface's triangles that pass through each other (`self_intersection`): 0
    /// for a physical state, since the model has no contact.
    #[serde(default)]
    pub self_intersections: usize,
    /// On a shell (`Opening::Rim`), the surface points beyond the plane of its rim, along
    /// `base`; None on a film.
    #[serde(default)]
    pub beyond_basal_plane: Option<usize>,
}

pub fn measure(surface: &OuterSurface, settings: &Settings) -> Result<Morphometrics, HullError> {
    let rim = surface.rim();
    let envelope = Envelope::of(&surface.points, &rim, settings.opening)?;
    // Depths at round-off (a point of a smooth convex surface lies on its hull) are zero, so
    // that a smooth surface has no deepest point to cut through.
    let (corner_lo, corner_hi) = surface.points.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), &p| (lo.min(p), hi.max(p)),
    );
    let round_off = 1e-9 * (corner_hi - corner_lo).length();
    let depth: Vec<f64> = surface
        .points
        .par_iter()
        .map(|&p| {
            Some(envelope.depth(p))
                .filter(|&d| d > round_off)
                .unwrap_or(0.0)
        })
        .collect();
    let areas = surface.point_areas();
    let area: f64 = areas.iter().sum();
    let sulcal_depth_mean = depth.iter().zip(&areas).map(|(d, a)| d * a).sum::<f64>() / area;
    let (deepest, sulcal_depth_max) =
        depth
            .iter()
            .copied()
            .enumerate()
            .fold(
                (None, 0.0),
                |(i, m), (j, d)| if d > m { (Some(j), d) } else { (i, m) },
            );
    let along = |p: DVec3| p.dot(settings.cut_normal);
    let fold_onset = surface
        .points
        .iter()
        .zip(&depth)
        .filter(|&(_, &d)| d > settings.sulcus_depth)
        .map(|(&p, _)| along(p))
        .reduce(f64::max);
    // The cut stays a little inside the surface's extent: a plane through its rim (the basal
    // plane) meets it only in edges.
    let (lo, hi) = surface
        .points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &p| {
            (lo.min(along(p)), hi.max(along(p)))
        });
    let margin = 1e-3 * (hi - lo);
    let wavelength_cut = match settings.cut_at {
        CutAt::DeepestSulcus => deepest.map_or(0.5 * (lo + hi), |i| along(surface.points[i])),
        CutAt::At(x) => x,
    }
    .clamp(lo + margin, hi - margin);
    let wavelength = cut::cut(surface, settings.cut_normal, wavelength_cut)
        .and_then(|curve| cut::wavelength(&curve, &envelope, settings.sulcus_depth));
    Ok(Morphometrics {
        gyrification_index: area / envelope.area(),
        sulcal_depth_mean,
        sulcal_depth_max,
        wavelength_cut,
        wavelength: wavelength.map(|w| w.mean),
        wavelength_crests: wavelength.map_or(0, |w| w.crests),
        fold_onset,
        self_intersections: self_intersection::self_intersections(surface),
        beyond_basal_plane: beyond_basal_plane(surface, &rim, settings.opening, round_off),
    })
}

/// The points of a shell's surface farther along `base` than the farthest of its rim by more
/// than `round_off` (the rim lies in the basal plane, held there by u₁ = 0); None on a film.
fn beyond_basal_plane(
    surface: &OuterSurface,
    rim: &[bool],
    opening: Opening,
    round_off: f64,
) -> Option<usize> {
    let Opening::Rim { base } = opening else {
        return None;
    };
    let along = |p: &DVec3| p.dot(base);
    let plane = (surface.points.iter().zip(rim))
        .filter(|&(_, &on_rim)| on_rim)
        .map(|(p, _)| along(p))
        .reduce(f64::max)?;
    Some(
        (surface.points.iter())
            .filter(|p| along(p) > plane + round_off)
            .count(),
    )
}
