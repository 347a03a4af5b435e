//! The frame around a rendered surface: the title (case, time) above, the colour bar with
//! the field's name and range on the right, the view's name below; written as PNG through a temporary
//! file.

use super::camera::Area;
use super::colour::{colour_at, table};
use super::{Image, Picture};
use crate::output::plot::register_font;
use plotters::backend::DrawingBackend;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// The part of a square canvas of `size` pixels the surface is drawn in: below the title,
/// left of the colour bar.
pub fn plot_area(size: u32) -> Area {
    let s = size as f64;
    Area {
        x: 0.02 * s,
        y: 0.08 * s,
        width: 0.76 * s,
        height: 0.88 * s,
    }
}

fn tick(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if (1e-2..1e4).contains(&v.abs()) {
        format!("{v:.3}")
    } else {
        format!("{v:.2e}")
    }
}

pub fn write_png(path: &Path, image: &Image, picture: &Picture) -> Result<(), String> {
    register_font();
    let tmp = path.with_extension("partial.png");
    let (w, h) = (image.width, image.height);
    {
        let mut backend = BitMapBackend::new(&tmp, (w, h));
        backend
            .blit_bitmap((0, 0), (w, h), &image.rgb)
            .map_err(|e| e.to_string())?;
        let root = backend.into_drawing_area();
        let e = |err: DrawingAreaErrorKind<_>| err.to_string();
        let s = w as f64;
        let px = |f: f64| (f * s).round() as i32;
        let font = ("sans-serif", (0.035 * s).max(10.0)).into_font();
        root.draw(&Text::new(
            picture.title.clone(),
            (px(0.03), px(0.02)),
            font.clone(),
        ))
        .map_err(e)?;
        // The bar: from the range's low end at the bottom to its high end at the top.
        let lut = table(picture.signed);
        let (x0, x1, y0, y1) = (px(0.83), px(0.87), px(0.15), px(0.85));
        for y in y0..y1 {
            let t = (y1 - 1 - y) as f32 / (y1 - y0 - 1).max(1) as f32;
            let [r, g, b] = colour_at(&lut, t).map(|c| (c * 255.0).round() as u8);
            root.draw(&Rectangle::new(
                [(x0, y), (x1, y + 1)],
                RGBColor(r, g, b).filled(),
            ))
            .map_err(e)?;
        }
        root.draw(&Rectangle::new([(x0, y0), (x1, y1)], BLACK.stroke_width(1)))
            .map_err(e)?;
        let small = ("sans-serif", (0.028 * s).max(9.0)).into_font();
        // The field's name over the bar, flush with the canvas's right edge.
        root.draw(&Text::new(
            picture.label.clone(),
            (px(0.97), px(0.085)),
            small
                .clone()
                .into_text_style(&root)
                .pos(Pos::new(HPos::Right, VPos::Top)),
        ))
        .map_err(e)?;
        let (lo, hi) = picture.range;
        for (v, y) in [(hi, y0), (0.5 * (lo + hi), (y0 + y1) / 2), (lo, y1)] {
            root.draw(&Text::new(
                tick(v),
                (x1 + px(0.01), y - px(0.012)),
                small.clone(),
            ))
            .map_err(e)?;
        }
        root.draw(&Text::new(picture.view.name(), (px(0.03), px(0.95)), small))
            .map_err(e)?;
        root.present().map_err(e)?;
    }
    std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))
}
