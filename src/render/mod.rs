//! Pictures of the deformed outer surface, like the paper's figures: shaded, coloured by a
//! field, seen from the side (lateral), from above the pole (superior) or obliquely
//! (isometric), with a colour bar, the time and the field's name.
//!
//! A picture is rasterised by wgpu's render pipeline where an adapter exists (`gpu`; it runs
//! on lavapipe too) and by a CPU rasteriser everywhere else (`raster`); both project with the
//! same camera (`camera`), shade with the same light and colour through the same table
//! (`colour`). `frame` adds the colour bar and the labels and writes the PNG.

pub mod camera;
pub mod colour;
pub mod frame;
pub mod gpu;
pub mod raster;
pub mod saved;
pub mod scene;

use serde::{Deserialize, Serialize};

/// Where the camera looks from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum View {
    /// From +e₂ (perpendicular to the sagittal plane), e₁ (towards the pole) up.
    Lateral,
    /// From above the pole, along −e₁, e₃ up.
    Superior,
    /// From (1, 1, 1), e₁ up.
    Isometric,
}

impl View {
    pub const ALL: [View; 3] = [View::Lateral, View::Superior, View::Isometric];

    pub fn name(self) -> &'static str {
        match self {
            View::Lateral => "lateral",
            View::Superior => "superior",
            View::Isometric => "isometric",
        }
    }
}

/// The field a picture is coloured by.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RenderField {
    /// c where transport runs and c varies over the outer surface, else the normal
    /// displacement.
    Auto,
    /// Cell concentration.
    C,
    /// u · N, N the outward normal of the reference surface.
    NormalDisplacement,
    /// Mean curvature of the deformed surface (positive on crests).
    MeanCurvature,
}

impl RenderField {
    pub fn label(self) -> &'static str {
        match self {
            RenderField::Auto => "auto",
            RenderField::C => "c",
            RenderField::NormalDisplacement => "u·N [mm]",
            RenderField::MeanCurvature => "mean curvature [1/mm]",
        }
    }

    /// Signed fields get a diverging colour map centred on zero.
    pub fn signed(self) -> bool {
        matches!(
            self,
            RenderField::NormalDisplacement | RenderField::MeanCurvature
        )
    }
}

/// A triangulated surface with one value per vertex.
#[derive(Clone, Debug)]
pub struct Surface {
    pub positions: Vec<glam::DVec3>,
    /// Outward unit normals at the vertices (for the shading).
    pub normals: Vec<glam::DVec3>,
    pub triangles: Vec<[u32; 3]>,
    pub values: Vec<f64>,
}

/// What one picture shows and how.
#[derive(Clone, Debug)]
pub struct Picture {
    pub view: View,
    /// Width and height in pixels.
    pub size: u32,
    /// Values mapped to the ends of the colour bar.
    pub range: (f64, f64),
    pub signed: bool,
    pub title: String,
    pub label: String,
}

/// An RGB image, rows top to bottom.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

/// Both rasterisers draw at this many times the picture's size, for smooth edges.
pub const SUPERSAMPLE: u32 = 2;

/// The box filter from a supersampled image (`row` bytes per row, `channels` bytes per pixel,
/// the first three RGB) to a `size`² RGB picture.
fn downsample(src: &[u8], row: usize, channels: usize, size: u32, factor: u32) -> Image {
    let f = factor as usize;
    let n = size as usize;
    let mut rgb = Vec::with_capacity(3 * n * n);
    for y in 0..n {
        for x in 0..n {
            let mut sum = [0u32; 3];
            for dy in 0..f {
                for dx in 0..f {
                    let k = (y * f + dy) * row + channels * (x * f + dx);
                    for c in 0..3 {
                        sum[c] += src[k + c] as u32;
                    }
                }
            }
            let m = (f * f) as u32;
            rgb.extend(sum.map(|s| ((s + m / 2) / m) as u8));
        }
    }
    Image {
        width: size,
        height: size,
        rgb,
    }
}

/// The two rasterisers.
pub enum Renderer {
    Gpu(gpu::GpuRenderer),
    Cpu,
}

impl Renderer {
    /// wgpu's pipeline on the first adapter that opens, else the CPU rasteriser.
    pub fn pick() -> Renderer {
        match gpu::GpuRenderer::open() {
            Ok(r) => Renderer::Gpu(r),
            Err(_) => Renderer::Cpu,
        }
    }

    pub fn name(&self) -> String {
        match self {
            Renderer::Gpu(r) => format!("wgpu render pipeline on {}", r.adapter()),
            Renderer::Cpu => "CPU rasteriser".into(),
        }
    }

    /// The shaded, coloured surface alone, in the picture's plot area.
    pub fn draw(&self, surface: &Surface, picture: &Picture) -> Image {
        let camera = camera::Camera::fit(
            picture.view,
            &surface.positions,
            frame::plot_area(picture.size),
        );
        let lut = colour::table(picture.signed);
        match self {
            Renderer::Gpu(r) => r.draw(surface, &camera, &lut, picture),
            Renderer::Cpu => raster::draw(surface, &camera, &lut, picture),
        }
    }

    /// The whole picture, written to `path` (PNG) whole.
    pub fn render_png(
        &self,
        path: &std::path::Path,
        surface: &Surface,
        picture: &Picture,
    ) -> Result<(), String> {
        let image = self.draw(surface, picture);
        frame::write_png(path, &image, picture)
    }
}

/// A state to picture: the mesh, its displacement (3 values per node), c where transport runs,
/// and the time.
pub struct State<'a> {
    pub mesh: &'a crate::mesh::Mesh,
    pub u_full: &'a [f64],
    pub c: Option<&'a [f64]>,
    pub t: f64,
}

/// How a run's pictures look.
#[derive(Clone, Debug)]
pub struct Style {
    pub case: String,
    pub field: RenderField,
    pub views: Vec<View>,
    pub size: u32,
}

/// One PNG per view of the state, `dir/{stem}_{view}.png`; the paths written.
pub fn render_state(
    renderer: &Renderer,
    dir: &std::path::Path,
    stem: &str,
    state: &State,
    style: &Style,
) -> Result<Vec<std::path::PathBuf>, String> {
    let (surface, field) = scene::outer_surface(state.mesh, state.u_full, state.c, style.field)?;
    let range = scene::range(&surface.values, field.signed());
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    style
        .views
        .iter()
        .map(|&view| {
            let path = dir.join(format!("{stem}_{}.png", view.name()));
            let picture = Picture {
                view,
                size: style.size,
                range,
                signed: field.signed(),
                title: format!("{}   t = {:.4} s", style.case, state.t),
                label: field.label().into(),
            };
            renderer.render_png(&path, &surface, &picture)?;
            Ok(path)
        })
        .collect()
}
