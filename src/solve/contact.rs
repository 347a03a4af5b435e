//! The self-contact of `mechanics.contact` (`physics::contact`) as a backend wrapping another,
//! as `solve::diagonal` wraps the drag, so that it serves both backends and every linear solver.
//!
//! Each outer node is held off every outer triangle it is not a corner of: one penalty term per
//! node and triangle within d̂ of each other; and each outer edge off every edge it shares no
//! node with, so that two creases meeting crosswise do not pass through each other between the
//! nodes. The folds cross themselves mostly where the surface creases within an element or two
//! (of the crossing pairs of ellipsoid-radial-10 at n = 16 without contact, three in four lie
//! less than two edges apart on the reference surface), so no wider neighbourhood is left out;
//! d̂ must then stay below the gap between a node and the triangles beyond its own at rest,
//! about 0.7 of an edge. The distance to a triangle is continuously differentiable away from
//! it, and each term vanishes with its slope at d̂, so the sum is too (taking only each node's
//! nearest triangle instead left a kink wherever the nearest one changed, and Newton stalled on
//! it at n = 24).
//!
//! The shells are half of a whole, mirrored in the basal plane X₁ = 0 (u₁ = 0 there): with
//! `ContactSettings::mirror` each outer node is also held off every triangle of the surface's
//! reflection, and each outer edge off every reflected edge, its pairs with the other half
//! (`SurfaceContact::mirror_pairs`). Without them the rim's first rings fold down through the
//! plane (ellipsoid-radial-07 at n = 32: 115 nodes, to x₁ = −2.2 mm).
//!
//! A penalty alone lets a large Newton step jump a node through a wall, so a trial state whose
//! outer surface crosses itself at more triangle pairs, or has more points beyond the mirror
//! plane, than the step's start did is not admissible (`StateError::SurfaceCrossing`): the line search backs off it as it backs off an
//! inverted element.
//!
//! The tangent of each pair is its Hessian's positive part (`PairTerms::projected_hessian`), so
//! that Newton's directions stay descent directions, until the residual has fallen below
//! `EXACT_BELOW` of the step's first: from there on the Krylov method's operator holds the exact
//! Hessians, and Newton converges quadratically again (the preconditioners and the factored
//! matrix keep the positive parts). Where a linear solve fails on the exact Hessians, Newton
//! has the rest of the step solved on the positive parts (`Backend::convexify_tangent`).
//!
//! The pairs couple nodes on opposite walls, which share no element: those entries of the
//! tangent lie outside the assembled sparsity pattern. The matrix `assemble_tangent` returns,
//! which the direct solve factors, holds each pair's tangent block-diagonally instead
//! (`assembled_share`), and `tangent_beyond_assembly` hands over the difference, which the
//! direct solve's GMRES applies on top of it. The Galerkin coarse levels of the multigrid
//! V-cycle hold the same share, Pᵀ restricted: each side lies in one fine element, and so in
//! its parent coarse element. A device solve gets the pairs' entries with it (`ExtraTangent`):
//! the GPU backend adds them to its products and nodal blocks there, so that CG and the V-cycle
//! stay on the device while pairs are in contact.

use crate::backend::{
    Backend, DeviceSolve, ExtraTangent, MechanicsProblem, SparseMatrix, StateError,
};
use crate::fem::dofs::{DIM, DofMap};
use crate::fem::element_matrix::ELEMENT_MATRIX;
use crate::fem::galerkin;
use crate::fem::hex::NODES;
use crate::linalg::KrylovOutcome;
use crate::mesh::Mesh;
use crate::mesh::hierarchy::Transfer;
use crate::morphometrics::cell_grid::CellGrid;
use crate::morphometrics::self_intersection::self_intersections;
use crate::morphometrics::surface::OuterSurface;
use crate::physics::contact::{
    ContactLaw, EdgePenalty, GapPenalty, PAIR_DOFS, PairTerms, edge_gap_penalty, gap_penalty,
};
use glam::DVec3;
use rayon::prelude::*;
use std::collections::HashMap;
use std::rc::Rc;

/// `mechanics.contact`: the stiffness κ (Pa) and the distance d̂ (mm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactSettings {
    pub stiffness: f64,
    pub distance: f64,
    pub law: ContactLaw,
    /// The unit normal of a mirror plane through the origin (e₁ for the shells' basal plane,
    /// where u₁ = 0): the surface is held off its reflection in it too.
    pub mirror: Option<DVec3>,
}

/// The outer surface's contact geometry, made once per mesh.
pub struct SurfaceContact {
    /// The reference surface.
    surface: OuterSurface,
    triangles: Vec<[usize; 3]>,
    /// The gap penalty of each surface point (its reference area in it).
    penalties: Vec<GapPenalty>,
    /// The surface's edges (surface points), each once.
    edges: Vec<[usize; 2]>,
    /// The reference length and the share of the reference surface of each edge.
    edge_lengths: Vec<f64>,
    edge_areas: Vec<f64>,
    settings: ContactSettings,
    /// Whether each surface point lies on the mirror plane at rest (and stays there).
    on_mirror: Vec<bool>,
    /// The elements around each outer node.
    elements_at: HashMap<usize, Vec<usize>>,
}

/// One pair in contact: mesh nodes (p, a, b, c) of a node and a triangle or (p₁, q₁, p₂, q₂) of
/// two edges, its penalty terms and the tangent it adds (`PairTerms::projected_hessian`).
#[derive(Clone, Debug)]
pub struct ActivePair {
    pub nodes: [usize; 4],
    /// How many of the nodes are on the first side: 1 (a node) or 2 (an edge).
    pub first: usize,
    pub terms: PairTerms,
    pub tangent: [[f64; PAIR_DOFS]; PAIR_DOFS],
}

/// Each box grown by d.
fn grown(boxes: impl Iterator<Item = (DVec3, DVec3)>, d: f64) -> Vec<(DVec3, DVec3)> {
    boxes
        .map(|(lo, hi)| (lo - DVec3::splat(d), hi + DVec3::splat(d)))
        .collect()
}

impl SurfaceContact {
    pub fn new(mesh: &Mesh, settings: ContactSettings) -> Self {
        let surface = OuterSurface::deformed(mesh, &vec![0.0; DIM * mesh.n_nodes()]);
        let triangles: Vec<[usize; 3]> = surface.triangles().collect();
        let areas = surface.point_areas();
        // Each triangle gives a third of its area to each of its edges.
        let mut shares: HashMap<[usize; 2], f64> = HashMap::new();
        for t in &triangles {
            let [a, b, c] = t.map(|i| surface.points[i]);
            let third = (b - a).cross(c - a).length() / 6.0;
            for k in 0..3 {
                let (i, j) = (t[k], t[(k + 1) % 3]);
                *shares.entry([i.min(j), i.max(j)]).or_default() += third;
            }
        }
        let mut edges: Vec<[usize; 2]> = shares.keys().copied().collect();
        edges.sort_unstable();
        let mut elements_at: HashMap<usize, Vec<usize>> =
            surface.nodes.iter().map(|&n| (n, Vec::new())).collect();
        for (e, element) in mesh.elements.iter().enumerate() {
            for &n in element {
                if let Some(around) = elements_at.get_mut(&(n as usize)) {
                    around.push(e);
                }
            }
        }
        let on_mirror = (surface.points.iter())
            .map(|p| settings.mirror.is_some_and(|m| p.dot(m) == 0.0))
            .collect();
        SurfaceContact {
            on_mirror,
            elements_at,
            penalties: areas
                .iter()
                .map(|&a| GapPenalty::new(settings.stiffness, settings.distance, a, settings.law))
                .collect(),
            edge_lengths: edges
                .iter()
                .map(|e| (surface.points[e[0]] - surface.points[e[1]]).length())
                .collect(),
            edge_areas: edges.iter().map(|e| shares[e]).collect(),
            edges,
            triangles,
            surface,
            settings,
        }
    }

    /// The mean edge length of the reference outer surface: the default d̂ is a quarter of it.
    pub fn mean_edge(mesh: &Mesh) -> f64 {
        let surface = OuterSurface::deformed(mesh, &vec![0.0; DIM * mesh.n_nodes()]);
        let (sum, count) = surface.quads.iter().fold((0.0, 0), |(s, n), q| {
            let edges: f64 = (0..4)
                .map(|k| (surface.points[q[k]] - surface.points[q[(k + 1) % 4]]).length())
                .sum();
            (s + edges, n + 4)
        });
        sum / count.max(1) as f64
    }

    /// An element with all of `nodes` (outer nodes of one side of a pair) among its corners.
    fn element_holding(&self, mesh: &Mesh, nodes: &[usize]) -> usize {
        *self.elements_at[&nodes[0]]
            .iter()
            .find(|&&e| {
                let corners = &mesh.elements[e];
                nodes.iter().all(|&n| corners.contains(&(n as u32)))
            })
            .expect("a node, an edge or a triangle of the outer surface lies in one element")
    }

    /// The outer surface displaced by `u_full`.
    fn deformed(&self, mesh: &Mesh, u_full: &[f64]) -> OuterSurface {
        let mut surface = self.surface.clone();
        for (point, &n) in surface.points.iter_mut().zip(&surface.nodes) {
            *point = mesh.nodes[n] + DVec3::from_slice(&u_full[DIM * n..DIM * n + 3]);
        }
        surface
    }

    /// Crossing triangle pairs of the outer surface displaced by `u_full`, and with a mirror
    /// plane the surface points beyond it (each overlaps the surface's mirror image).
    pub fn crossings(&self, mesh: &Mesh, u_full: &[f64]) -> usize {
        let deformed = self.deformed(mesh, u_full);
        let beyond = self.settings.mirror.map_or(0, |m| {
            deformed.points.iter().filter(|p| p.dot(m) < 0.0).count()
        });
        self_intersections(&deformed) + beyond
    }

    /// The pairs within d̂ at `u_full`: each outer node with every triangle it is not a corner
    /// of, and each outer edge with every edge it shares no node with. The nodes and the edges
    /// are searched in parallel, the pairs listed in the same order on any number of threads
    /// (node by node, then edge by edge), so that their sums repeat bit for bit. Every trial
    /// state of a line search comes here: serial, the search held a fifth of the CPU samples in
    /// one phase of a snap-through at n = 64 on 2 cores (BENCHMARKS.md, "The contact search in
    /// parallel").
    pub fn pairs(&self, mesh: &Mesh, u_full: &[f64]) -> Vec<ActivePair> {
        let deformed = self.deformed(mesh, u_full);
        let x = &deformed.points;
        let distance = self.settings.distance;
        let active = |points: [usize; 4], first: usize, terms: PairTerms| ActivePair {
            nodes: points.map(|i| deformed.nodes[i]),
            first,
            tangent: terms.projected_hessian(),
            terms,
        };
        // A point within d̂ of a triangle lies in the triangle's box grown by d̂.
        let triangle_boxes = grown(
            self.triangles.iter().map(|t| {
                let [a, b, c] = t.map(|i| x[i]);
                (a.min(b).min(c), a.max(b).max(c))
            }),
            distance,
        );
        let grid = CellGrid::new(&triangle_boxes);
        let mut pairs: Vec<ActivePair> = x
            .par_iter()
            .enumerate()
            .flat_map_iter(|(p, &xp)| {
                let (grid, active) = (&grid, &active);
                grid.near(xp, xp).into_iter().filter_map(move |k| {
                    let t = self.triangles[k];
                    if t.contains(&p) {
                        return None;
                    }
                    let corners = [xp, x[t[0]], x[t[1]], x[t[2]]];
                    gap_penalty(corners, &self.penalties[p])
                        .map(|terms| active([p, t[0], t[1], t[2]], 1, terms))
                })
            })
            .collect();
        let edge_box = |e: &[usize; 2]| (x[e[0]].min(x[e[1]]), x[e[0]].max(x[e[1]]));
        let grid = CellGrid::new(&grown(self.edges.iter().map(edge_box), distance));
        let edge_pairs: Vec<ActivePair> = self
            .edges
            .par_iter()
            .enumerate()
            .flat_map_iter(|(k, e)| {
                let (grid, active) = (&grid, &active);
                let (lo, hi) = edge_box(e);
                grid.near(lo, hi).into_iter().filter_map(move |l| {
                    let f = self.edges[l];
                    if l <= k || f.contains(&e[0]) || f.contains(&e[1]) {
                        return None;
                    }
                    let area = 0.5 * (self.edge_areas[k] + self.edge_areas[l]);
                    let penalty = EdgePenalty::new(
                        GapPenalty::new(self.settings.stiffness, distance, area, self.settings.law),
                        [self.edge_lengths[k], self.edge_lengths[l]],
                    );
                    let ends = [x[e[0]], x[e[1]], x[f[0]], x[f[1]]];
                    edge_gap_penalty(ends, &penalty)
                        .map(|terms| active([e[0], e[1], f[0], f[1]], 2, terms))
                })
            })
            .collect();
        pairs.extend(edge_pairs);
        if let Some(m) = self.settings.mirror {
            pairs.extend(self.mirror_pairs(x, m, &active));
        }
        pairs
    }

    /// Each outer node with every triangle of the surface's reflection in the mirror plane
    /// within d̂, and each outer edge with every reflected edge: in the whole shell, of which
    /// the mesh is half, those are its pairs with the other half. A node on the plane is its
    /// own image, so its own reflected triangles are left out, and the reflected edges at it
    /// (and two edges on the plane, a pair of the surface itself); any other node keeps them (as it nears the plane its gap to them is 2 x · m).
    ///
    /// The half's contact energy is half the whole's. A node and a reflected triangle (p, T′)
    /// and its image (p′, T) are two pairs of the whole, each half holding one; but the edge
    /// pairs (e, f′) and (f, e′) are each other's images, one pair of the half for both, and an
    /// edge with its own image (e, e′) holds half its pair's energy.
    fn mirror_pairs(
        &self,
        x: &[DVec3],
        m: DVec3,
        active: &(impl Fn([usize; 4], usize, PairTerms) -> ActivePair + Sync),
    ) -> Vec<ActivePair> {
        let distance = self.settings.distance;
        let reflect_at = |i: usize| x[i] - 2.0 * x[i].dot(m) * m;
        // A point q′ of the reflection has q′ · m ≤ −s, s the least x · m (or 0), so only points
        // with x · m < d̂ − s have pairs with it, and only triangles and edges with such a corner.
        let reach = distance - x.iter().map(|p| p.dot(m)).fold(0.0, f64::min);
        let near = |i: usize| x[i].dot(m) < reach;
        let (triangles, reflected) = reflected_near(&self.triangles, near, reflect_at);
        let boxes = grown(
            reflected
                .iter()
                .map(|&[a, b, c]| (a.min(b).min(c), a.max(b).max(c))),
            distance,
        );
        let grid = CellGrid::new(&boxes);
        let mut pairs: Vec<ActivePair> = (0..x.len())
            .into_par_iter()
            .filter(|&p| near(p))
            .flat_map_iter(|p| {
                let (grid, reflected, triangles) = (&grid, &reflected, &triangles);
                grid.near(x[p], x[p]).into_iter().filter_map(move |j| {
                    let t = self.triangles[triangles[j]];
                    if self.on_mirror[p] && t.contains(&p) {
                        return None;
                    }
                    let [a, b, c] = reflected[j];
                    gap_penalty([x[p], a, b, c], &self.penalties[p])
                        .map(|terms| active([p, t[0], t[1], t[2]], 1, terms.reflected_back(m, 1)))
                })
            })
            .collect();
        let (edges, reflected) = reflected_near(&self.edges, near, reflect_at);
        let grid = CellGrid::new(&grown(
            reflected.iter().map(|&[a, b]| (a.min(b), a.max(b))),
            distance,
        ));
        let edge_pairs: Vec<ActivePair> = (0..edges.len())
            .into_par_iter()
            .flat_map_iter(|i| {
                let (grid, reflected, edges) = (&grid, &reflected, &edges);
                let (k, e) = (edges[i], self.edges[edges[i]]);
                let (lo, hi) = (x[e[0]].min(x[e[1]]), x[e[0]].max(x[e[1]]));
                grid.near(lo, hi).into_iter().filter_map(move |j| {
                    let (l, f) = (edges[j], self.edges[edges[j]]);
                    let at_plane = |n: usize| self.on_mirror[n] && f.contains(&n);
                    // An edge on the plane is its own image: that pair is one of the surface's.
                    let on_plane = |g: [usize; 2]| g.iter().all(|&n| self.on_mirror[n]);
                    if l < k || at_plane(e[0]) || at_plane(e[1]) || (on_plane(e) && on_plane(f)) {
                        return None;
                    }
                    let share = if l == k { 0.5 } else { 1.0 };
                    let area = share * 0.5 * (self.edge_areas[k] + self.edge_areas[l]);
                    let penalty = EdgePenalty::new(
                        GapPenalty::new(self.settings.stiffness, distance, area, self.settings.law),
                        [self.edge_lengths[k], self.edge_lengths[l]],
                    );
                    let [a, b] = reflected[j];
                    edge_gap_penalty([x[e[0]], x[e[1]], a, b], &penalty).map(|terms| {
                        active([e[0], e[1], f[0], f[1]], 2, terms.reflected_back(m, 2))
                    })
                })
            })
            .collect();
        pairs.extend(edge_pairs);
        pairs
    }
}

/// The triangles or edges with a corner that is `near`, by index, and their corners reflected.
fn reflected_near<const N: usize>(
    simplices: &[[usize; N]],
    near: impl Fn(usize) -> bool,
    reflect_at: impl Fn(usize) -> DVec3,
) -> (Vec<usize>, Vec<[DVec3; N]>) {
    (0..simplices.len())
        .filter(|&k| simplices[k].iter().any(|&i| near(i)))
        .map(|k| (k, simplices[k].map(&reflect_at)))
        .unzip()
}

/// How much of a pair tangent's entry (i, j) the assembled matrix holds: twice the blocks of
/// each side (the node's or the first edge's, the triangle's or the second edge's: nodes of one
/// element each), none of the blocks between them. For the positive semidefinite
/// T = [[A, B], [Bᵀ, C]], 2 diag(A, C) − T = S T S with S = diag(I, −I) is positive semidefinite
/// too, so the factored matrix bounds the tangent it preconditions within a factor 2 on the
/// contact's part, and needs no entries outside the element pattern.
fn assembled_share(pair: &ActivePair, i: usize, j: usize) -> f64 {
    let side = DIM * pair.first;
    if (i < side) == (j < side) { 2.0 } else { 0.0 }
}

/// The share of the assembled matrix (`assembled_share`) in the block of the pair's nodes
/// `side` (the first side or the second), as a 24 × 24 matrix on `corners`, an element's,
/// which holds them.
fn side_on_element(
    pair: &ActivePair,
    side: std::ops::Range<usize>,
    corners: &[u32; NODES],
) -> Box<[[f64; 24]; 24]> {
    let corner = |m: usize| {
        corners
            .iter()
            .position(|&c| c as usize == pair.nodes[m])
            .expect("the element holds the side")
    };
    let mut k = Box::new([[0.0; 24]; 24]);
    for m in side.clone() {
        for l in side.clone() {
            let (a, b) = (corner(m), corner(l));
            for i in 0..DIM {
                for j in 0..DIM {
                    let (pi, pj) = (DIM * m + i, DIM * l + j);
                    k[DIM * a + i][DIM * b + j] +=
                        assembled_share(pair, pi, pj) * pair.tangent[pi][pj];
                }
            }
        }
    }
    k
}

/// The free dof of each of a pair's 12 (None where prescribed).
pub fn pair_dofs(dofs: &DofMap, nodes: &[usize; 4]) -> [Option<usize>; PAIR_DOFS] {
    std::array::from_fn(|k| dofs.free(DIM * nodes[k / DIM] + k % DIM))
}

/// Below this fraction of the step's first residual the tangent carries the pairs' exact
/// Hessians. Far from the solution their projections keep the Newton directions descent
/// directions (the exact Hessians from the first iteration on cost hemisphere-radial-10 at
/// n = 16 334 Newton iterations against 259, on another branch); near it they are not the
/// Hessian, and Newton converges only linearly (ellipsoid-radial-07 at n = 24, the first
/// folding step: |r| falling a third per iteration over its last 30 of 71; with the switch,
/// 1.2 → 5e-4 → 5e-6 and done in 44; BENCHMARKS.md, "Exact pair Hessians near convergence").
pub const EXACT_BELOW: f64 = 1e-3;

/// The pairs at a state, and its residual's norm once it has been evaluated.
struct AtState {
    u: Vec<f64>,
    pairs: Rc<Vec<ActivePair>>,
    residual_norm: Option<f64>,
}

/// A backend with the contact penalty added.
pub struct Contacting<'a> {
    pub inner: &'a mut dyn Backend,
    pub contact: &'a SurfaceContact,
    /// Crossing pairs of the step's start; a state with more is not admissible.
    pub allowed_crossings: usize,
    /// The tangent at a state whose residual is below `exact_below` times the first residual
    /// evaluated holds the pairs' Hessians, elsewhere their positive parts (`EXACT_BELOW`).
    pub exact_below: f64,
    /// The first residual's norm: the step's start.
    reference_norm: Option<f64>,
    /// The last state asked about.
    cache: Option<AtState>,
    assembly: Option<SparseMatrix>,
}

impl<'a> Contacting<'a> {
    pub fn new(
        inner: &'a mut dyn Backend,
        contact: &'a SurfaceContact,
        allowed_crossings: usize,
    ) -> Self {
        Contacting {
            inner,
            contact,
            allowed_crossings,
            exact_below: EXACT_BELOW,
            reference_norm: None,
            cache: None,
            assembly: None,
        }
    }

    /// The pairs in contact at u, or the crossing that makes u inadmissible.
    pub fn pairs(&mut self, u: &[f64]) -> Result<Rc<Vec<ActivePair>>, StateError> {
        if let Some(at) = &self.cache
            && at.u == u
        {
            return Ok(at.pairs.clone());
        }
        let problem = self.inner.problem();
        let mut full = vec![0.0; problem.dofs.n_dofs()];
        problem.dofs.expand(u, &mut full);
        let crossings = self.contact.crossings(&problem.mesh, &full);
        if crossings > self.allowed_crossings {
            return Err(StateError::SurfaceCrossing { pairs: crossings });
        }
        let pairs = Rc::new(self.contact.pairs(&problem.mesh, &full));
        self.cache = Some(AtState {
            u: u.to_vec(),
            pairs: pairs.clone(),
            residual_norm: None,
        });
        Ok(pairs)
    }

    /// Whether the tangent at u holds the pairs' exact Hessians (`exact_below`).
    fn exact_at(&self, u: &[f64]) -> bool {
        match (&self.cache, self.reference_norm) {
            (Some(at), Some(reference)) if at.u == u => at
                .residual_norm
                .is_some_and(|norm| norm < self.exact_below * reference),
            _ => false,
        }
    }

    /// Each pair's block of the tangent at u: its Hessian or its positive part (`exact_at`).
    fn tangent_of(&self, u: &[f64]) -> fn(&ActivePair) -> &[[f64; PAIR_DOFS]; PAIR_DOFS] {
        if self.exact_at(u) {
            |p| &p.terms.hessian
        } else {
            |p| &p.tangent
        }
    }

    /// The pairs' entries over free dofs for a device solve at u: their positive parts, and
    /// where the tangent at u holds the Hessians (`exact_at`), the Hessians' differences from
    /// them.
    fn extra_tangent(&self, u: &[f64], pairs: &[ActivePair]) -> ExtraTangent {
        let exact = self.exact_at(u);
        let dofs = &self.inner.problem().dofs;
        let mut extra = ExtraTangent::default();
        for pair in pairs {
            let free = pair_dofs(dofs, &pair.nodes);
            for (i, fi) in free.iter().enumerate() {
                for (j, fj) in free.iter().enumerate() {
                    let (Some(fi), Some(fj)) = (*fi, *fj) else {
                        continue;
                    };
                    let (row, column) = (fi as u32, fj as u32);
                    let positive = pair.tangent[i][j];
                    if positive != 0.0 {
                        extra.preconditioner.push((row, column, positive));
                    }
                    let beyond = pair.terms.hessian[i][j] - positive;
                    if exact && beyond != 0.0 {
                        extra.krylov.push((row, column, beyond));
                    }
                }
            }
        }
        extra
    }

    /// y += T v over the pairs, T each pair's `matrix` (its Hessian or its tangent).
    fn add_product(
        &self,
        pairs: &[ActivePair],
        matrix: impl Fn(&ActivePair) -> &[[f64; PAIR_DOFS]; PAIR_DOFS],
        v: &[f64],
        y: &mut [f64],
    ) {
        let dofs = &self.inner.problem().dofs;
        for pair in pairs {
            let (free, t) = (pair_dofs(dofs, &pair.nodes), matrix(pair));
            for (i, fi) in free.iter().enumerate() {
                let Some(fi) = *fi else { continue };
                for (j, fj) in free.iter().enumerate() {
                    if let Some(fj) = *fj {
                        y[fi] += t[i][j] * v[fj];
                    }
                }
            }
        }
    }
}

impl Backend for Contacting<'_> {
    fn name(&self) -> &'static str {
        self.inner.name()
    }

    fn adapter(&self) -> String {
        self.inner.adapter()
    }

    fn problem(&self) -> &MechanicsProblem {
        self.inner.problem()
    }

    fn set_growth_stretch(&mut self, g: &[f64]) {
        self.inner.set_growth_stretch(g);
    }

    fn growth_stretch(&self) -> &[f64] {
        self.inner.growth_stretch()
    }

    fn tangent_shift(&self) -> Option<&[f64]> {
        self.inner.tangent_shift()
    }

    fn residual(&mut self, u: &[f64], r: &mut [f64]) -> Result<(), StateError> {
        let pairs = self.pairs(u)?;
        self.inner.residual(u, r)?;
        let dofs = &self.inner.problem().dofs;
        for pair in pairs.iter() {
            for (k, f) in pair_dofs(dofs, &pair.nodes).iter().enumerate() {
                if let Some(f) = *f {
                    r[f] += pair.terms.gradient[k];
                }
            }
        }
        let norm = crate::linalg::space::norm(r);
        self.reference_norm.get_or_insert(norm);
        if let Some(at) = self.cache.as_mut() {
            at.residual_norm = Some(norm);
        }
        Ok(())
    }

    fn energy(&mut self, u: &[f64]) -> Result<f64, StateError> {
        // The bulk first: most trial states a snap-through's line search refuses invert an
        // element (docs/history.md, "What limits a snap-through's Newton steps"), and those need
        // no search of the surface.
        let bulk = self.inner.energy(u)?;
        let pairs = self.pairs(u)?;
        let penalty: f64 = pairs.iter().map(|p| p.terms.energy).sum();
        Ok(bulk + penalty)
    }

    fn apply_tangent(&mut self, u: &[f64], v: &[f64], y: &mut [f64]) -> Result<(), StateError> {
        let pairs = self.pairs(u)?;
        self.inner.apply_tangent(u, v, y)?;
        self.add_product(&pairs, self.tangent_of(u), v, y);
        Ok(())
    }

    fn apply_preconditioner_tangent(
        &mut self,
        u: &[f64],
        v: &[f64],
        y: &mut [f64],
    ) -> Result<(), StateError> {
        let pairs = self.pairs(u)?;
        self.inner.apply_preconditioner_tangent(u, v, y)?;
        self.add_product(&pairs, |p| &p.tangent, v, y);
        Ok(())
    }

    fn focus(&mut self, elements: Option<&[u32]>) {
        self.inner.focus(elements)
    }

    fn block_diagonal(&mut self, u: &[f64], blocks: &mut [f64]) -> Result<(), StateError> {
        let pairs = self.pairs(u)?;
        self.inner.block_diagonal(u, blocks)?;
        for pair in pairs.iter() {
            for (m, &node) in pair.nodes.iter().enumerate() {
                for j in 0..DIM {
                    for i in 0..DIM {
                        blocks[9 * node + 3 * j + i] += pair.tangent[3 * m + i][3 * m + j];
                    }
                }
            }
        }
        Ok(())
    }

    fn device_krylov(
        &mut self,
        request: &DeviceSolve,
        x: &mut [f64],
    ) -> Option<Result<KrylovOutcome, StateError>> {
        let pairs = match self.pairs(request.u) {
            Ok(pairs) => pairs,
            Err(e) => return Some(Err(e)),
        };
        if pairs.is_empty() {
            return self.inner.device_krylov(request, x);
        }
        // A backend that cannot add the pairs' entries on the device returns None, and the host
        // runs the Krylov method on this wrapper's products.
        let extra = self.extra_tangent(request.u, &pairs);
        let with_pairs = DeviceSolve {
            extra: Some(&extra),
            ..*request
        };
        self.inner.device_krylov(&with_pairs, x)
    }

    fn assemble_tangent(&mut self, u: &[f64]) -> Option<Result<&SparseMatrix, StateError>> {
        let pairs = match self.pairs(u) {
            Ok(p) => p,
            Err(e) => return Some(Err(e)),
        };
        let k = match self.inner.assemble_tangent(u)? {
            Ok(k) => k,
            Err(e) => return Some(Err(e)),
        };
        let assembly = self.assembly.get_or_insert_with(|| k.clone());
        assembly.values.copy_from_slice(&k.values);
        let problem = self.inner.problem();
        let pattern = assembly.pattern.clone();
        for pair in pairs.iter() {
            let free = pair_dofs(&problem.dofs, &pair.nodes);
            for (i, fi) in free.iter().enumerate() {
                for (j, fj) in free.iter().enumerate() {
                    if let (Some(fi), Some(fj)) = (*fi, *fj)
                        && let Some(at) = pattern.find(fi, fj)
                    {
                        assembly.values[at] += assembled_share(pair, i, j) * pair.tangent[i][j];
                    }
                }
            }
        }
        Some(Ok(assembly))
    }

    fn tangent_beyond_assembly(&mut self, u: &[f64]) -> Result<Vec<(u32, u32, f64)>, StateError> {
        let pairs = self.pairs(u)?;
        let mut entries = self.inner.tangent_beyond_assembly(u)?;
        let tangent = self.tangent_of(u);
        let problem = self.inner.problem();
        let pattern = problem.pattern();
        for pair in pairs.iter() {
            let (free, t) = (pair_dofs(&problem.dofs, &pair.nodes), tangent(pair));
            for (i, fi) in free.iter().enumerate() {
                for (j, fj) in free.iter().enumerate() {
                    if let (Some(fi), Some(fj)) = (*fi, *fj) {
                        let assembled = match pattern.find(fi, fj) {
                            Some(_) => assembled_share(pair, i, j),
                            None => 0.0,
                        };
                        let value = t[i][j] - assembled * pair.tangent[i][j];
                        if value != 0.0 {
                            entries.push((fi as u32, fj as u32, value));
                        }
                    }
                }
            }
        }
        Ok(entries)
    }

    fn convexify_tangent(&mut self) -> bool {
        let was_exact = self.cache.as_ref().is_some_and(|at| self.exact_at(&at.u));
        self.exact_below = 0.0;
        self.inner.convexify_tangent() || was_exact
    }

    fn galerkin_operator(
        &mut self,
        u: &[f64],
        coarse: &Mesh,
        transfer: &Transfer,
    ) -> Option<Result<Vec<f64>, StateError>> {
        let pairs = match self.pairs(u) {
            Ok(p) => p,
            Err(e) => return Some(Err(e)),
        };
        let mut k_c = match self.inner.galerkin_operator(u, coarse, transfer)? {
            Ok(k) => k,
            Err(e) => return Some(Err(e)),
        };
        // Each side's doubled block (`assembled_share`) lies in one fine element, so in that
        // element's parent; the blocks between the sides stay out, as in the factored matrix.
        let problem = self.inner.problem();
        for pair in pairs.iter() {
            for side in [0..pair.first, pair.first..4] {
                let e = self
                    .contact
                    .element_holding(&problem.mesh, &pair.nodes[side.clone()]);
                let k = side_on_element(pair, side, &problem.mesh.elements[e]);
                let parent = transfer.parent[e] as usize;
                galerkin::add_restricted(
                    &k,
                    e,
                    &problem.mesh,
                    &problem.dofs,
                    coarse,
                    transfer,
                    &mut k_c[ELEMENT_MATRIX * parent..ELEMENT_MATRIX * (parent + 1)],
                );
            }
        }
        Some(Ok(k_c))
    }
}
