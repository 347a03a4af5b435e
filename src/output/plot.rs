//! energy.png: the elastic energy E(t) of a run.

use super::energy::StepRecord;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        // The font ships with the binary, so plots render the same on every machine.
        let bytes: &'static [u8] = include_bytes!("../../assets/DejaVuSans.ttf");
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .unwrap_or_else(|_| panic!("the bundled font is valid"));
    });
}

/// Plots E against t into `path` (a .png), written whole through a temporary file.
pub fn energy_png(path: &Path, case: &str, records: &[StepRecord]) -> Result<(), String> {
    register_font();
    let tmp = path.with_extension("partial.png");
    {
        let root = BitMapBackend::new(&tmp, (900, 600)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let t_max = records.iter().map(|r| r.t).fold(0.0, f64::max).max(1e-300);
        let (e_min, e_max) = records
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| {
                (lo.min(r.energy), hi.max(r.energy))
            });
        let (e_min, e_max) = if records.is_empty() {
            (0.0, 1.0)
        } else {
            (e_min.min(0.0), e_max.max(e_min + 1e-300))
        };
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("{case}: elastic energy"), ("sans-serif", 24))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(90)
            .build_cartesian_2d(0.0..t_max, e_min..e_max * 1.05)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("t [s]")
            .y_desc("E [nJ = Pa·mm³]")
            .y_label_formatter(&|v| format!("{v:.3e}"))
            .draw()
            .map_err(|e| e.to_string())?;
        let points: Vec<(f64, f64)> = std::iter::once((0.0, 0.0))
            .chain(records.iter().map(|r| (r.t, r.energy)))
            .collect();
        chart
            .draw_series(LineSeries::new(points.clone(), BLUE.stroke_width(2)))
            .map_err(|e| e.to_string())?;
        chart
            .draw_series(points.iter().map(|&p| Circle::new(p, 3, BLUE.filled())))
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    std::fs::rename(&tmp, path).map_err(|e| e.to_string())
}
