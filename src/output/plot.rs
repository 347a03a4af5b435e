//! energy.png: the elastic energy E(t) of a run above, d²E/dt² below with the intervals where
//! it is negative (the paper's section 7 signature of instability) shaded.

use super::energy::{StepRecord, rates};
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

static FONT: Once = Once::new();

pub fn register_font() {
    FONT.call_once(|| {
        // The font ships with the binary, so plots render the same on every machine.
        let bytes: &'static [u8] = include_bytes!("../../assets/DejaVuSans.ttf");
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .unwrap_or_else(|_| panic!("the bundled font is valid"));
    });
}

/// (min, max) of the values, widened so that a constant series still spans a range.
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = 0.05 * (hi - lo).max(1e-12 * hi.abs().max(lo.abs()).max(1e-300));
    (lo - pad, hi + pad)
}

/// Plots the run into `path` (a .png), written whole through a temporary file.
pub fn energy_png(path: &Path, case: &str, records: &[StepRecord]) -> Result<(), String> {
    register_font();
    let tmp = path.with_extension("partial.png");
    let e = |err: DrawingAreaErrorKind<_>| err.to_string();
    {
        let root = BitMapBackend::new(&tmp, (900, 800)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let (top, bottom) = root.split_vertically(420);
        let t_max = records.iter().map(|r| r.t).fold(0.0, f64::max).max(1e-300);
        let energy: Vec<(f64, f64)> = records.iter().map(|r| (r.t, r.energy)).collect();
        let (e_lo, e_hi) = range(energy.iter().map(|p| p.1));
        let mut chart = ChartBuilder::on(&top)
            .caption(format!("{case}: elastic energy"), ("sans-serif", 24))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(90)
            .build_cartesian_2d(0.0..t_max, e_lo..e_hi)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("t [s]")
            .y_desc("E [nJ = Pa·mm³]")
            .y_label_formatter(&|v| format!("{v:.3e}"))
            .draw()
            .map_err(e)?;
        chart
            .draw_series(LineSeries::new(energy.clone(), BLUE.stroke_width(2)))
            .map_err(e)?;
        chart
            .draw_series(energy.iter().map(|&p| Circle::new(p, 3, BLUE.filled())))
            .map_err(e)?;

        let second: Vec<(f64, f64)> = records
            .iter()
            .zip(rates(records))
            .filter_map(|(r, rate)| rate.map(|(_, d2)| (r.t, d2)))
            .collect();
        let (d_lo, d_hi) = range(second.iter().map(|p| p.1).chain([0.0]));
        let mut chart = ChartBuilder::on(&bottom)
            .caption("d²E/dt² (shaded where negative)", ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(90)
            .build_cartesian_2d(0.0..t_max, d_lo..d_hi)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("t [s]")
            .y_desc("d²E/dt² [nJ/s²]")
            .y_label_formatter(&|v| format!("{v:.2e}"))
            .draw()
            .map_err(e)?;
        // Shade each interval between consecutive points whose second derivative is negative.
        let shade = RED.mix(0.2).filled();
        chart
            .draw_series(
                second
                    .windows(2)
                    .filter(|w| w[0].1 < 0.0 || w[1].1 < 0.0)
                    .map(|w| Rectangle::new([(w[0].0, d_lo), (w[1].0, d_hi)], shade)),
            )
            .map_err(e)?;
        chart
            .draw_series(LineSeries::new(
                [(0.0, 0.0), (t_max, 0.0)],
                BLACK.stroke_width(1),
            ))
            .map_err(e)?;
        chart
            .draw_series(LineSeries::new(second.clone(), RED.stroke_width(2)))
            .map_err(e)?;
        chart
            .draw_series(second.iter().map(|&p| Circle::new(p, 3, RED.filled())))
            .map_err(e)?;
        root.present().map_err(e)?;
    }
    std::fs::rename(&tmp, path).map_err(|e| e.to_string())
}
