//! Colour tables: viridis for fields of one sign, a blue–white–red diverging map (Moreland's
//! cool-warm end colours) for signed ones, both as 256 entries that the CPU rasteriser and the
//! fragment shader interpolate alike.

use plotters::style::RGBColor;
use plotters::style::colors::colormaps::{ColorMap, DerivedColorMap, ViridisRGB};

pub const ENTRIES: usize = 256;

/// RGBA in [0, 1] (alpha unused; vec4 keeps the WGSL array's stride plain).
pub type Table = [[f32; 4]; ENTRIES];

pub fn table(signed: bool) -> Table {
    let diverging = DerivedColorMap::new(&[
        RGBColor(59, 76, 192),
        RGBColor(221, 221, 221),
        RGBColor(180, 4, 38),
    ]);
    std::array::from_fn(|i| {
        let t = i as f64 / (ENTRIES - 1) as f64;
        let RGBColor(r, g, b) = if signed {
            diverging.get_color(t)
        } else {
            ViridisRGB::get_color(t)
        };
        let [r, g, b] = [r, g, b].map(|c| c as f32 / 255.0);
        [r, g, b, 1.0]
    })
}

/// The colour at t ∈ [0, 1], linear between entries (`colour_at` in shaders/render_surface.wgsl).
pub fn colour_at(table: &Table, t: f32) -> [f32; 3] {
    let s = t.clamp(0.0, 1.0) * (ENTRIES - 1) as f32;
    let i = (s.floor() as usize).min(ENTRIES - 2);
    let w = s - i as f32;
    let (a, b) = (table[i], table[i + 1]);
    [0, 1, 2].map(|k| a[k] + (b[k] - a[k]) * w)
}

/// Where a value falls on the colour bar.
pub fn normalised(value: f64, range: (f64, f64)) -> f32 {
    let span = range.1 - range.0;
    if span > 0.0 {
        ((value - range.0) / span) as f32
    } else {
        0.5
    }
}
