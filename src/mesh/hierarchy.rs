//! The mesh hierarchy of geometric multigrid: the structured shells and slab coarsened by
//! keeping every other grid line, with the transfer between each pair of levels.
//!
//! A coarsening halves the surface grid (the shells' cube-face grids, the slab's x and y) and,
//! where a region has an even number of layers, that region's layers, so the cortex interface
//! stays an element face on every level. The coarse nodes are fine nodes (the same points, bit
//! for bit), so a nodal state is restricted by injection, and the prolongation P interpolates
//! trilinearly in each coarse element's grid coordinates: weight ½ at a fine node half way
//! along a halved grid line, and along the layers the fraction of the coarse layer's thickness
//! (exact for fields linear in the radius). Restriction is Pᵀ.

use super::Mesh;
use super::shell::{ShellSpec, SurfaceGrid, extrude, surface_grid};
use super::slab::{SlabSpec, grid_box};
use glam::DVec3;
use std::sync::Arc;

/// The map from a coarse level's nodes to the next finer level's: P, row per fine node.
#[derive(Clone, Debug)]
pub struct Transfer {
    offsets: Vec<u32>,
    coarse: Vec<u32>,
    weights: Vec<f64>,
    /// The coarse element each fine element lies in.
    pub parent: Vec<u32>,
    n_coarse: usize,
}

impl Transfer {
    pub fn n_fine(&self) -> usize {
        self.offsets.len() - 1
    }

    pub fn n_coarse(&self) -> usize {
        self.n_coarse
    }

    /// The coarse nodes fine node `i` is interpolated from, with their weights.
    pub fn row(&self, i: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        let range = self.offsets[i] as usize..self.offsets[i + 1] as usize;
        self.coarse[range.clone()]
            .iter()
            .zip(&self.weights[range])
            .map(|(&c, &w)| (c as usize, w))
    }

    /// P in compressed rows (offsets, coarse nodes, weights), one row per fine node.
    pub fn rows(&self) -> (&[u32], &[u32], &[f64]) {
        (&self.offsets, &self.coarse, &self.weights)
    }

    /// Pᵀ in compressed rows, one row per coarse node, its fine nodes in increasing order (the
    /// order in which `restrict` adds them up).
    pub fn transposed_rows(&self) -> (Vec<u32>, Vec<u32>, Vec<f64>) {
        let mut offsets = vec![0u32; self.n_coarse + 1];
        for &j in &self.coarse {
            offsets[j as usize + 1] += 1;
        }
        for j in 0..self.n_coarse {
            offsets[j + 1] += offsets[j];
        }
        let mut next: Vec<usize> = offsets[..self.n_coarse]
            .iter()
            .map(|&o| o as usize)
            .collect();
        let (mut fine, mut weights) = (vec![0u32; self.coarse.len()], vec![0.0; self.coarse.len()]);
        for i in 0..self.n_fine() {
            for (j, w) in self.row(i) {
                fine[next[j]] = i as u32;
                weights[next[j]] = w;
                next[j] += 1;
            }
        }
        (offsets, fine, weights)
    }

    /// The fine node at each coarse node (the same point).
    pub fn injection(&self) -> Vec<usize> {
        let mut fine_of = vec![usize::MAX; self.n_coarse];
        for i in 0..self.n_fine() {
            let mut row = self.row(i);
            if let (Some((c, w)), None) = (row.next(), row.next())
                && w == 1.0
            {
                fine_of[c] = i;
            }
        }
        fine_of
    }

    /// fine = P coarse, for nodal vectors of `components` values per node.
    pub fn prolong(&self, coarse: &[f64], fine: &mut [f64], components: usize) {
        for i in 0..self.n_fine() {
            for c in 0..components {
                fine[components * i + c] = self
                    .row(i)
                    .map(|(j, w)| w * coarse[components * j + c])
                    .sum();
            }
        }
    }

    /// coarse = Pᵀ fine, for nodal vectors of `components` values per node.
    pub fn restrict(&self, fine: &[f64], coarse: &mut [f64], components: usize) {
        coarse.fill(0.0);
        for i in 0..self.n_fine() {
            for (j, w) in self.row(i) {
                for c in 0..components {
                    coarse[components * j + c] += w * fine[components * i + c];
                }
            }
        }
    }
}

/// One level: its mesh, and the transfer from the next coarser level (none on the coarsest).
#[derive(Clone, Debug)]
pub struct Level {
    pub mesh: Arc<Mesh>,
    pub from_coarser: Option<Transfer>,
}

/// Levels from the finest (the mesh of the case) to the coarsest.
#[derive(Clone, Debug)]
pub struct Hierarchy {
    pub levels: Vec<Level>,
}

/// With `levels = 0`, coarsening stops before the surface grid has fewer than this many cells
/// along an edge (the shells' cube-face edge, the slab's x): coarser grids no longer resolve the
/// shell's curvature, and the coarsest level is cheap to factor already.
pub const AUTO_COARSEST_CELLS: usize = 4;

impl Hierarchy {
    /// `levels` levels of the shell of `spec` (0: as many as keep `AUTO_COARSEST_CELLS`), fewer
    /// where its grid stops halving (a cube-face grid needs n divisible by 4 to halve with its
    /// pole kept a node).
    pub fn shell(spec: &ShellSpec, levels: usize) -> Hierarchy {
        let finest = ShellGrid {
            surface: surface_grid(spec.n),
            radii: spec.layer_radii(),
            regions: [spec.subcortex_layers, spec.cortex_layers],
            axes: DVec3::from_array(spec.axes),
        };
        let cells = |g: &ShellGrid| g.surface.faces[0][0].len() - 1;
        Self::build(finest, levels, cells, ShellGrid::mesh, ShellGrid::coarsen)
    }

    /// `levels` levels of the slab of `spec` (0: as many as keep `AUTO_COARSEST_CELLS`).
    pub fn slab(spec: &SlabSpec, levels: usize) -> Hierarchy {
        let mesh = super::slab::slab(spec);
        let nz = spec.substrate_layers + spec.film_layers;
        let plane = |axis: usize, count: usize| -> Vec<f64> {
            let stride = [1, spec.nx + 1, (spec.nx + 1) * (spec.ny + 1)][axis];
            (0..=count).map(|k| mesh.nodes[k * stride][axis]).collect()
        };
        let finest = BoxGrid {
            x: plane(0, spec.nx),
            y: plane(1, spec.ny),
            z: plane(2, nz),
            regions: [spec.substrate_layers, spec.film_layers],
        };
        let cells = |g: &BoxGrid| g.x.len() - 1;
        Self::build(finest, levels, cells, BoxGrid::mesh, BoxGrid::coarsen)
    }

    fn build<G>(
        finest: G,
        levels: usize,
        cells: fn(&G) -> usize,
        mesh: fn(&G) -> Mesh,
        coarsen: fn(&G) -> Option<(G, Transfer)>,
    ) -> Hierarchy {
        let wanted = if levels == 0 { usize::MAX } else { levels };
        let mut built = vec![Level {
            mesh: Arc::new(mesh(&finest)),
            from_coarser: None,
        }];
        let mut grid = finest;
        while built.len() < wanted {
            let Some((coarse, transfer)) = coarsen(&grid) else {
                break;
            };
            if levels == 0 && cells(&coarse) < AUTO_COARSEST_CELLS {
                break;
            }
            built.last_mut().expect("a level").from_coarser = Some(transfer);
            built.push(Level {
                mesh: Arc::new(mesh(&coarse)),
                from_coarser: None,
            });
            grid = coarse;
        }
        Hierarchy { levels: built }
    }
}

/// Interpolation along one grid direction: each fine grid line from the coarse lines kept.
struct AxisMap {
    /// The fine indices kept as coarse lines, in order.
    kept: Vec<usize>,
    /// Per fine line: (coarse line, weight), one or two.
    weights: Vec<Vec<(usize, f64)>>,
    /// Per fine cell: the coarse cell it lies in.
    cell: Vec<usize>,
}

/// Halves the lines `coords` region by region (`regions`: consecutive cell counts), each region
/// whose count is even; None where no region halves. The weights are the fine line's fraction
/// of its coarse cell in `coords`.
fn coarsen_axis(coords: &[f64], regions: &[usize]) -> Option<AxisMap> {
    let mut kept = vec![0];
    let mut start = 0;
    for &count in regions {
        let step = if count.is_multiple_of(2) { 2 } else { 1 };
        kept.extend((start + step..=start + count).step_by(step));
        start += count;
    }
    if kept.len() == coords.len() {
        return None;
    }
    let mut weights = Vec::with_capacity(coords.len());
    let mut cell = Vec::with_capacity(coords.len() - 1);
    for (c, pair) in kept.windows(2).enumerate() {
        let (a, b) = (pair[0], pair[1]);
        for i in a..b {
            if i == a {
                weights.push(vec![(c, 1.0)]);
            } else {
                let w = (coords[i] - coords[a]) / (coords[b] - coords[a]);
                weights.push(vec![(c, 1.0 - w), (c + 1, w)]);
            }
            cell.push(c);
        }
    }
    weights.push(vec![(kept.len() - 1, 1.0)]);
    Some(AxisMap {
        kept,
        weights,
        cell,
    })
}

/// Tensor products of per-direction weights, as the rows of a Transfer.
struct RowBuilder {
    offsets: Vec<u32>,
    coarse: Vec<u32>,
    weights: Vec<f64>,
}

impl RowBuilder {
    fn new() -> Self {
        RowBuilder {
            offsets: vec![0],
            coarse: Vec::new(),
            weights: Vec::new(),
        }
    }

    fn push(&mut self, row: impl Iterator<Item = (usize, f64)>) {
        for (c, w) in row {
            self.coarse.push(c as u32);
            self.weights.push(w);
        }
        self.offsets.push(self.coarse.len() as u32);
    }

    fn finish(self, parent: Vec<u32>, n_coarse: usize) -> Transfer {
        Transfer {
            offsets: self.offsets,
            coarse: self.coarse,
            weights: self.weights,
            parent,
            n_coarse,
        }
    }
}

/// A shell as its generator sees it: surface grid, layer radii, layers per region.
struct ShellGrid {
    surface: SurfaceGrid,
    radii: Vec<f64>,
    /// Subcortex and cortex layers.
    regions: [usize; 2],
    axes: DVec3,
}

impl ShellGrid {
    fn mesh(&self) -> Mesh {
        extrude(&self.surface, &self.radii, self.regions[0], self.axes)
    }

    fn coarsen(&self) -> Option<(ShellGrid, Transfer)> {
        let faces = &self.surface.faces;
        let halves = |k: usize| k >= 2 && k.is_multiple_of(2);
        if !faces
            .iter()
            .all(|ids| halves(ids.len() - 1) && halves(ids[0].len() - 1))
        {
            return None;
        }
        // The coarse surface: the fine directions at even rows and columns of every face.
        let n_fine_dirs = self.surface.directions.len();
        let mut coarse_of = vec![u32::MAX; n_fine_dirs];
        let mut directions = Vec::new();
        let coarse_faces: Vec<Vec<Vec<u32>>> = faces
            .iter()
            .map(|ids| {
                ids.iter()
                    .step_by(2)
                    .map(|row| {
                        row.iter()
                            .step_by(2)
                            .map(|&f| {
                                if coarse_of[f as usize] == u32::MAX {
                                    coarse_of[f as usize] = directions.len() as u32;
                                    directions.push(self.surface.directions[f as usize]);
                                }
                                coarse_of[f as usize]
                            })
                            .collect()
                    })
                    .collect()
            })
            .collect();
        let surface = SurfaceGrid::from_faces(directions, coarse_faces);
        // Surface weights per fine direction, and the coarse quadrilateral of each fine one.
        let half = |i: usize| -> Vec<(usize, f64)> {
            if i.is_multiple_of(2) {
                vec![(i / 2, 1.0)]
            } else {
                vec![(i / 2, 0.5), (i / 2 + 1, 0.5)]
            }
        };
        let mut surface_rows: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n_fine_dirs];
        let mut quad_parent = Vec::with_capacity(self.surface.quads.len());
        let (mut fine_offset, mut coarse_offset) = (0, 0);
        for (ids, coarse_ids) in faces.iter().zip(&surface.faces) {
            let (rows, cols) = (ids.len(), ids[0].len());
            for (i, row) in ids.iter().enumerate() {
                for (j, &f) in row.iter().enumerate() {
                    if surface_rows[f as usize].is_empty() {
                        surface_rows[f as usize] = half(i)
                            .iter()
                            .flat_map(|&(a, wa)| {
                                half(j)
                                    .into_iter()
                                    .map(move |(b, wb)| (coarse_ids[a][b] as usize, wa * wb))
                            })
                            .collect();
                    }
                }
            }
            let coarse_cols = coarse_ids[0].len() - 1;
            for i in 0..rows - 1 {
                for j in 0..cols - 1 {
                    quad_parent.push(coarse_offset + (i / 2) * coarse_cols + j / 2);
                }
            }
            fine_offset += (rows - 1) * (cols - 1);
            coarse_offset += (coarse_ids.len() - 1) * coarse_cols;
        }
        debug_assert_eq!(fine_offset, self.surface.quads.len());
        // The layers: by radius, region by region.
        let radial = coarsen_axis(&self.radii, &self.regions).unwrap_or_else(|| AxisMap {
            kept: (0..self.radii.len()).collect(),
            weights: (0..self.radii.len()).map(|k| vec![(k, 1.0)]).collect(),
            cell: (0..self.radii.len() - 1).collect(),
        });
        let coarse_regions = self
            .regions
            .map(|m| if m.is_multiple_of(2) { m / 2 } else { m });
        let n_surf = surface.directions.len();
        let mut rows = RowBuilder::new();
        for radial_row in &radial.weights {
            for surface_row in &surface_rows {
                rows.push(radial_row.iter().flat_map(|&(k, wk)| {
                    surface_row
                        .iter()
                        .map(move |&(s, ws)| (k * n_surf + s, wk * ws))
                }));
            }
        }
        let n_quads = surface.quads.len();
        let parent = radial
            .cell
            .iter()
            .flat_map(|&layer| {
                quad_parent
                    .iter()
                    .map(move |&q| (layer * n_quads + q) as u32)
            })
            .collect();
        let radii: Vec<f64> = radial.kept.iter().map(|&k| self.radii[k]).collect();
        let n_coarse = radii.len() * n_surf;
        let coarse = ShellGrid {
            surface,
            radii,
            regions: coarse_regions,
            axes: self.axes,
        };
        Some((coarse, rows.finish(parent, n_coarse)))
    }
}

/// The slab as its generator sees it: its grid planes and the layers per region in z.
struct BoxGrid {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    /// Substrate and film layers.
    regions: [usize; 2],
}

impl BoxGrid {
    fn mesh(&self) -> Mesh {
        grid_box(&self.x, &self.y, &self.z, self.regions[0])
    }

    fn coarsen(&self) -> Option<(BoxGrid, Transfer)> {
        let identity = |coords: &[f64]| AxisMap {
            kept: (0..coords.len()).collect(),
            weights: (0..coords.len()).map(|k| vec![(k, 1.0)]).collect(),
            cell: (0..coords.len() - 1).collect(),
        };
        // The surface grid must halve (else the level would hardly be coarser); z where it can.
        let mx = coarsen_axis(&self.x, &[self.x.len() - 1])?;
        let my = coarsen_axis(&self.y, &[self.y.len() - 1])?;
        let mz = coarsen_axis(&self.z, &self.regions).unwrap_or_else(|| identity(&self.z));
        let (cx, cy) = (mx.kept.len(), my.kept.len());
        let mut rows = RowBuilder::new();
        for wz in &mz.weights {
            for wy in &my.weights {
                for wx in &mx.weights {
                    rows.push(wz.iter().flat_map(|&(k, a)| {
                        wy.iter().flat_map(move |&(j, b)| {
                            wx.iter()
                                .map(move |&(i, c)| ((k * cy + j) * cx + i, a * b * c))
                        })
                    }));
                }
            }
        }
        let (ex, ey) = (cx - 1, cy - 1);
        let mut parent = Vec::new();
        for &k in &mz.cell {
            for &j in &my.cell {
                for &i in &mx.cell {
                    parent.push(((k * ey + j) * ex + i) as u32);
                }
            }
        }
        let pick = |coords: &[f64], m: &AxisMap| m.kept.iter().map(|&k| coords[k]).collect();
        let coarse = BoxGrid {
            x: pick(&self.x, &mx),
            y: pick(&self.y, &my),
            z: pick(&self.z, &mz),
            regions: self
                .regions
                .map(|m| if m.is_multiple_of(2) { m / 2 } else { m }),
        };
        let n_coarse = cx * cy * mz.kept.len();
        Some((coarse, rows.finish(parent, n_coarse)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shell(n: usize, cortex_layers: usize, subcortex_layers: usize) -> ShellSpec {
        ShellSpec {
            outer_radius: 20.0,
            inner_radius: 10.0,
            axes: [1.0, 0.75, 1.0],
            cortex_fraction: 0.1,
            n,
            cortex_layers,
            subcortex_layers,
            grading: 2.0,
        }
    }

    fn slab() -> SlabSpec {
        SlabSpec {
            size: [4.0, 2.0, 1.0],
            film_fraction: 0.25,
            nx: 8,
            ny: 4,
            film_layers: 2,
            substrate_layers: 3,
        }
    }

    /// Coarse nodes are fine nodes, rows are convex combinations, and each coarse element's
    /// corner a is corner a of one of its children.
    fn check_structure(h: &Hierarchy) {
        for pair in h.levels.windows(2) {
            let (fine, coarse) = (&pair[0].mesh, &pair[1].mesh);
            let p = pair[0].from_coarser.as_ref().unwrap();
            assert_eq!(p.n_fine(), fine.n_nodes());
            assert_eq!(p.n_coarse(), coarse.n_nodes());
            let mut injected = vec![None; coarse.n_nodes()];
            for i in 0..p.n_fine() {
                let row: Vec<(usize, f64)> = p.row(i).collect();
                let sum: f64 = row.iter().map(|r| r.1).sum();
                assert!((sum - 1.0).abs() < 1e-14, "row {i} sums to {sum}");
                assert!(row.iter().all(|&(_, w)| w > 0.0 && w <= 1.0));
                if let [(c, w)] = row[..] {
                    assert_eq!(w, 1.0);
                    assert_eq!(fine.nodes[i], coarse.nodes[c], "coarse node {c}");
                    assert_eq!(fine.node_tags[i], coarse.node_tags[c]);
                    injected[c] = Some(i);
                }
            }
            assert!(
                injected.iter().all(Option::is_some),
                "a coarse node is no fine node"
            );
            let mut children = vec![Vec::new(); coarse.n_elements()];
            for (e, &parent) in p.parent.iter().enumerate() {
                children[parent as usize].push(e);
                assert_eq!(fine.regions[e], coarse.regions[parent as usize]);
            }
            for (big, kids) in children.iter().enumerate() {
                assert!(
                    kids.len() == 8 || kids.len() == 4,
                    "{} children",
                    kids.len()
                );
                for (a, &corner) in coarse.elements[big].iter().enumerate() {
                    let fine_corner = injected[corner as usize].unwrap() as u32;
                    assert!(
                        kids.iter().any(|&e| fine.elements[e][a] == fine_corner),
                        "corner {a} of coarse element {big}"
                    );
                }
            }
        }
    }

    /// max |P X_coarse − X_fine| over the fine nodes of the first transfer.
    fn geometry_error(h: &Hierarchy) -> f64 {
        let (fine, coarse) = (&h.levels[0].mesh, &h.levels[1].mesh);
        let xc: Vec<f64> = coarse.nodes.iter().flat_map(|x| x.to_array()).collect();
        let mut xf = vec![0.0; 3 * fine.n_nodes()];
        h.levels[0]
            .from_coarser
            .as_ref()
            .unwrap()
            .prolong(&xc, &mut xf, 3);
        fine.nodes
            .iter()
            .enumerate()
            .map(|(i, x)| x.distance(DVec3::from_slice(&xf[3 * i..3 * i + 3])))
            .fold(0.0, f64::max)
    }

    #[test]
    fn shells_halve_while_the_pole_stays_a_node() {
        let h = Hierarchy::shell(&shell(16, 2, 4), 8);
        let n_elements: Vec<usize> = h.levels.iter().map(|l| l.mesh.n_elements()).collect();
        // n = 16, 8, 4, 2 with 6, 3, 2, 2 layers (odd layer counts are kept).
        let quads = |n: usize| n * n + 4 * n * n / 2;
        assert_eq!(
            n_elements,
            vec![quads(16) * 6, quads(8) * 3, quads(4) * 2, quads(2) * 2]
        );
        check_structure(&h);
        assert_eq!(Hierarchy::shell(&shell(16, 2, 4), 2).levels.len(), 2);
        assert_eq!(Hierarchy::shell(&shell(6, 2, 4), 8).levels.len(), 1);
        // Automatic: down to n = 4.
        assert_eq!(Hierarchy::shell(&shell(16, 2, 4), 0).levels.len(), 3);
        assert_eq!(Hierarchy::shell(&shell(12, 2, 4), 0).levels.len(), 2);
    }

    #[test]
    fn the_slab_halves_its_grid_and_its_even_regions() {
        let h = Hierarchy::slab(&slab(), 8);
        let sizes: Vec<usize> = h.levels.iter().map(|l| l.mesh.n_elements()).collect();
        // 8 × 4 × (3 + 2), 4 × 2 × (3 + 1), 2 × 1 × (3 + 1).
        assert_eq!(sizes, vec![160, 32, 8]);
        check_structure(&h);
        // An affine map: the prolongation reproduces the coordinates.
        assert!(geometry_error(&h) < 1e-14, "{}", geometry_error(&h));
    }

    #[test]
    fn prolongation_reproduces_the_curved_shell_to_second_order() {
        // Radially exact (weights by radius); along the surface the fine node lies on the
        // ellipsoid and its interpolant on the chord, an error O(h²).
        let e8 = geometry_error(&Hierarchy::shell(&shell(8, 2, 2), 2));
        let e16 = geometry_error(&Hierarchy::shell(&shell(16, 2, 2), 2));
        // The sagitta of a coarse element's diagonal, about R θ² / 4 for θ = π/16.
        assert!(e16 < 0.25, "{e16}");
        let rate = (e8 / e16).log2();
        assert!(rate > 1.8, "errors {e8:.3e}, {e16:.3e}: order {rate:.2}");
    }

    #[test]
    fn restriction_is_the_transpose_of_prolongation() {
        let h = Hierarchy::shell(&shell(8, 2, 2), 2);
        let p = h.levels[0].from_coarser.as_ref().unwrap();
        let x: Vec<f64> = (0..3 * p.n_coarse())
            .map(|i| (i as f64 * 0.37).sin())
            .collect();
        let y: Vec<f64> = (0..3 * p.n_fine())
            .map(|i| (i as f64 * 0.71).cos())
            .collect();
        let (mut px, mut pty) = (vec![0.0; y.len()], vec![0.0; x.len()]);
        p.prolong(&x, &mut px, 3);
        p.restrict(&y, &mut pty, 3);
        let a: f64 = px.iter().zip(&y).map(|(a, b)| a * b).sum();
        let b: f64 = x.iter().zip(&pty).map(|(a, b)| a * b).sum();
        assert!((a - b).abs() < 1e-12 * a.abs(), "{a} vs {b}");
    }
}
