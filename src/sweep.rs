//! `sulcus sweep SWEEP.toml`: a parameter study. A base case, fixed overrides and lists of
//! values for dotted keys; every combination runs as its own `sulcus run` process (at most
//! `--jobs` at once; `combine = "zip"` pairs the lists' values instead, the first of each,
//! the second of each, …), then `sweep.csv` collects each run's swept values, status and chosen
//! summary.json outputs, and one plot per output shows it against the first swept key, beside
//! reference values where the file gives them (one per run, in run order).
//!
//! ```toml
//! base = "ellipsoid-radial-07.toml"          # relative to the sweep file
//! outputs = ["wavelength", "fold_onset"]      # summary.json keys
//! [set]                                       # overrides every run shares
//! "mesh.n" = 16
//! [parameters]                                # swept keys: every combination runs
//! "geometry.cortex_fraction" = [0.07, 0.10, 0.14, 0.18]
//! [reference]                                 # optional: expected values per output
//! wavelength = [19.3, 22.1, 25.8, 38.7]
//! ```

use crate::case::{Case, InputError};
use crate::output::plot::register_font;
use crate::output::write_atomic;
use crate::run::BackendChoice;
use plotters::prelude::*;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    base: PathBuf,
    #[serde(default)]
    name: Option<String>,
    #[serde(default)]
    outputs: Vec<String>,
    #[serde(default)]
    combine: Combine,
    #[serde(default)]
    set: toml::Table,
    parameters: toml::Table,
    #[serde(default)]
    reference: std::collections::BTreeMap<String, Vec<f64>>,
}

/// How the swept lists make runs.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
enum Combine {
    /// Every combination, the last key varying fastest.
    #[default]
    Product,
    /// The i-th values of every list together (the lists must be equally long).
    Zip,
}

/// A loaded, checked sweep.
#[derive(Clone, Debug)]
pub struct Sweep {
    pub name: String,
    pub base: PathBuf,
    pub outputs: Vec<String>,
    /// Swept keys, in the file's order.
    pub keys: Vec<String>,
    /// One `--set` list per run: the fixed overrides, then this run's swept values.
    pub points: Vec<Point>,
    /// The swept keys vary together (`combine = "zip"`): one line per plot.
    pub zipped: bool,
    /// Reference values of outputs, one per run.
    pub reference: Vec<(String, Vec<f64>)>,
}

#[derive(Clone, Debug)]
pub struct Point {
    /// The swept values, one per key, as TOML literals.
    pub values: Vec<toml::Value>,
    pub overrides: Vec<String>,
    /// The case this run resolves to, as `sulcus run` writes it to case.toml.
    pub case: String,
}

impl Sweep {
    pub fn load(path: &Path) -> Result<Sweep, InputError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| InputError(format!("{file}: cannot read the sweep file: {e}")))?;
        let raw: SweepFile =
            toml::from_str(&text).map_err(|e| InputError(format!("{file}: {}", e.message())))?;
        let base = path.parent().unwrap_or(Path::new(".")).join(&raw.base);
        if raw.parameters.is_empty() {
            return Err(InputError(format!(
                "{file}: `[parameters]` names no key to sweep"
            )));
        }
        let fixed: Vec<String> = raw.set.iter().map(|(k, v)| format!("{k}={v}")).collect();
        let mut keys = Vec::new();
        let mut lists = Vec::new();
        for (key, values) in &raw.parameters {
            let list = values.as_array().filter(|a| !a.is_empty()).ok_or_else(|| {
                InputError(format!(
                    "{file}: `parameters.\"{key}\"` must be a non-empty list of values"
                ))
            })?;
            keys.push(key.clone());
            lists.push(list.clone());
        }
        let mut points: Vec<Vec<toml::Value>> = vec![Vec::new()];
        match raw.combine {
            Combine::Product => {
                for list in &lists {
                    points = points
                        .into_iter()
                        .flat_map(|p| {
                            list.iter().map(move |v| {
                                let mut q = p.clone();
                                q.push(v.clone());
                                q
                            })
                        })
                        .collect();
                }
            }
            Combine::Zip => {
                let n = lists[0].len();
                if let Some((k, l)) = keys.iter().zip(&lists).find(|(_, l)| l.len() != n) {
                    return Err(InputError(format!(
                        "{file}: combine = \"zip\" needs lists of one length: `parameters.\"{}\"` has {n} values, `parameters.\"{k}\"` {}",
                        keys[0],
                        l.len()
                    )));
                }
                points = (0..n)
                    .map(|i| lists.iter().map(|l| l[i].clone()).collect())
                    .collect();
            }
        }
        let base_case = Case::load(&base, &fixed)
            .map_err(|e| InputError(format!("{file}: `base`: {}", e.0)))?;
        let name = raw.name.unwrap_or(format!("sweep-{}", base_case.name));
        // Each run is named after the sweep and its number, so its summary.json says which it is.
        let points: Vec<Point> = points
            .into_iter()
            .enumerate()
            .map(|(i, values)| {
                let mut overrides = fixed.clone();
                overrides.extend(keys.iter().zip(&values).map(|(k, v)| format!("{k}={v}")));
                overrides.push(format!("name=\"{name}-{i:03}\""));
                // Every run's case must load before any runs.
                let case = Case::load(&base, &overrides).map_err(|e| {
                    InputError(format!("{file}: with {}: {}", overrides.join(" "), e.0))
                })?;
                let case = toml::to_string(&case).expect("a case serialises");
                Ok(Point {
                    values,
                    overrides,
                    case,
                })
            })
            .collect::<Result<_, InputError>>()?;
        for (output, values) in &raw.reference {
            if !raw.outputs.contains(output) {
                return Err(InputError(format!(
                    "{file}: `reference.{output}`: not one of the `outputs`"
                )));
            }
            if values.len() != points.len() {
                return Err(InputError(format!(
                    "{file}: `reference.{output}` has {} values for {} runs",
                    values.len(),
                    points.len()
                )));
            }
        }
        Ok(Sweep {
            zipped: raw.combine == Combine::Zip,
            reference: raw.reference.into_iter().collect(),
            name,
            base,
            outputs: raw.outputs,
            keys,
            points,
        })
    }
}

/// One run's outcome: its status and the chosen outputs (None where its summary lacks them).
#[derive(Clone, Debug)]
pub struct Outcome {
    pub status: String,
    pub outputs: Vec<Option<f64>>,
}

fn backend_flag(b: BackendChoice) -> &'static str {
    match b {
        BackendChoice::Auto => "auto",
        BackendChoice::Cpu => "cpu",
        BackendChoice::Gpu => "gpu",
    }
}

/// Whether `dir` holds a completed run of exactly `case` (its case.toml and summary.json).
fn completed_before(dir: &Path, case: &str) -> bool {
    let same_case = std::fs::read_to_string(dir.join("case.toml")).is_ok_and(|c| c == case);
    same_case && outcome(dir, &[]).status == "completed"
}

/// Runs every point (each its own process, `jobs` at once; logs in `out/runs/NNN.log`), then
/// writes `out/sweep.csv` and `out/sweep_<output>.png`. With `resume`, a point whose folder
/// already holds a completed run of the same case is kept, not run again.
pub fn run(
    sweep: &Sweep,
    out: &Path,
    jobs: usize,
    backend: BackendChoice,
    resume: bool,
) -> Result<Vec<Outcome>, String> {
    let exe = std::env::current_exe().map_err(|e| format!("cannot find the sulcus binary: {e}"))?;
    let runs = out.join("runs");
    std::fs::create_dir_all(&runs).map_err(|e| format!("{}: {e}", runs.display()))?;
    let dir = |i: usize| runs.join(format!("{i:03}"));
    let mut running: Vec<(usize, Child)> = Vec::new();
    let mut next = 0;
    let n = sweep.points.len();
    while next < n || !running.is_empty() {
        while next < n && running.len() < jobs.max(1) {
            let p = &sweep.points[next];
            if resume && completed_before(&dir(next), &p.case) {
                crate::say!(
                    "[{}/{n}] kept: {} holds a completed run of this case",
                    next + 1,
                    dir(next).display()
                );
                next += 1;
                continue;
            }
            let log_path = runs.join(format!("{next:03}.log"));
            let log = std::fs::File::create(&log_path)
                .map_err(|e| format!("{}: {e}", log_path.display()))?;
            let err = log.try_clone().map_err(|e| e.to_string())?;
            let mut cmd = Command::new(&exe);
            cmd.arg("run")
                .arg(&sweep.base)
                .arg("--backend")
                .arg(backend_flag(backend))
                .arg("--out")
                .arg(dir(next));
            for o in &p.overrides {
                cmd.arg("--set").arg(o);
            }
            let child = cmd
                .stdin(Stdio::null())
                .stdout(log)
                .stderr(err)
                .spawn()
                .map_err(|e| format!("cannot start {}: {e}", exe.display()))?;
            crate::say!("[{}/{n}] started: {}", next + 1, p.overrides.join(" "));
            running.push((next, child));
            next += 1;
        }
        std::thread::sleep(std::time::Duration::from_millis(200));
        let mut still = Vec::new();
        for (i, mut child) in running {
            match child.try_wait().map_err(|e| e.to_string())? {
                Some(status) => crate::say!(
                    "[{}/{n}] finished ({}): log in {}",
                    i + 1,
                    status,
                    runs.join(format!("{i:03}.log")).display()
                ),
                None => still.push((i, child)),
            }
        }
        running = still;
    }
    let outcomes: Vec<Outcome> = (0..n).map(|i| outcome(&dir(i), &sweep.outputs)).collect();
    let csv = out.join("sweep.csv");
    write_atomic(&csv, table(sweep, &outcomes).as_bytes())
        .map_err(|e| format!("{}: {e}", csv.display()))?;
    for (k, name) in sweep.outputs.iter().enumerate() {
        let png = out.join(format!("sweep_{name}.png"));
        plot(&png, sweep, &outcomes, k).map_err(|e| format!("{}: {e}", png.display()))?;
    }
    Ok(outcomes)
}

fn outcome(dir: &Path, outputs: &[String]) -> Outcome {
    let summary: Option<serde_json::Value> = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    match summary {
        Some(s) => Outcome {
            status: s["status"].as_str().unwrap_or("unknown").to_string(),
            outputs: outputs.iter().map(|k| s[k].as_f64()).collect(),
        },
        None => Outcome {
            status: "failed: no summary.json (bad input or a crash; see the run's log)".into(),
            outputs: vec![None; outputs.len()],
        },
    }
}

/// sweep.csv: run, the swept keys, status, the outputs (empty where a run has none).
fn table(sweep: &Sweep, outcomes: &[Outcome]) -> String {
    let quote = |s: &str| format!("\"{}\"", s.replace('"', "\"\""));
    let mut s = std::iter::once("run".to_string())
        .chain(sweep.keys.iter().cloned())
        .chain(["status".to_string()])
        .chain(sweep.outputs.iter().cloned())
        .chain(
            sweep
                .reference
                .iter()
                .map(|(o, _)| format!("reference_{o}")),
        )
        .collect::<Vec<_>>()
        .join(",");
    s.push('\n');
    for (i, (p, o)) in sweep.points.iter().zip(outcomes).enumerate() {
        let mut row = vec![format!("{i:03}")];
        row.extend(p.values.iter().map(|v| match v {
            toml::Value::String(t) => quote(t),
            v => v.to_string(),
        }));
        row.push(quote(&o.status));
        row.extend(
            o.outputs
                .iter()
                .map(|v| v.map_or(String::new(), |v| format!("{v:.9e}"))),
        );
        row.extend(sweep.reference.iter().map(|(_, r)| r[i].to_string()));
        s.push_str(&row.join(","));
        s.push('\n');
    }
    s
}

/// A swept value as a number, where it is one.
fn number(v: &toml::Value) -> Option<f64> {
    v.as_float().or(v.as_integer().map(|i| i as f64))
}

/// The unit of a summary.json number, for the plots' axes.
fn unit(key: &str) -> Option<&'static str> {
    match key {
        "wavelength"
        | "wavelength_cut"
        | "fold_onset"
        | "sulcal_depth_mean"
        | "sulcal_depth_max"
        | "max_displacement"
        | "outer_normal_displacement_rms"
        | "outer_normal_displacement_range" => Some("mm"),
        "energy" => Some("nJ"),
        "t_final" | "wall_seconds" => Some("s"),
        _ => None,
    }
}

/// Output `k` against the first swept key (numeric values only), one line per combination of
/// the other keys.
fn plot(path: &Path, sweep: &Sweep, outcomes: &[Outcome], k: usize) -> Result<(), String> {
    register_font();
    let name = &sweep.outputs[k];
    let mut series: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for (p, o) in sweep.points.iter().zip(outcomes) {
        let (Some(x), Some(y)) = (number(&p.values[0]), o.outputs[k]) else {
            continue;
        };
        let label = if sweep.zipped {
            "sulcus".to_string()
        } else {
            sweep.keys[1..]
                .iter()
                .zip(&p.values[1..])
                .map(|(k, v)| format!("{k} = {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        match series.iter_mut().find(|(l, _)| *l == label) {
            Some((_, pts)) => pts.push((x, y)),
            None => series.push((label, vec![(x, y)])),
        }
    }
    if let Some((_, r)) = sweep.reference.iter().find(|(o, _)| o == name) {
        let pts = sweep
            .points
            .iter()
            .zip(r)
            .filter_map(|(p, &y)| Some((number(&p.values[0])?, y)))
            .collect();
        series.push(("reference".into(), pts));
    }
    let all = series.iter().flat_map(|(_, p)| p.iter());
    let (x0, x1, y0, y1) = all.fold(
        (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ),
        |(a, b, c, d), &(x, y)| (a.min(x), b.max(x), c.min(y), d.max(y)),
    );
    let pad = |lo: f64, hi: f64| {
        if lo.is_finite() {
            let p = 0.08 * (hi - lo).max(1e-9 * hi.abs().max(1.0));
            (lo - p, hi + p)
        } else {
            (0.0, 1.0)
        }
    };
    let ((x0, x1), (y0, y1)) = (pad(x0, x1), pad(y0, y1));
    let tmp = path.with_extension("partial.png");
    let e = |err: DrawingAreaErrorKind<_>| err.to_string();
    {
        let root = BitMapBackend::new(&tmp, (800, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("{}: {name}", sweep.name), ("sans-serif", 22))
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(80)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc(sweep.keys[0].as_str())
            .y_desc(match unit(name) {
                Some(u) => format!("{name} [{u}]"),
                None => name.clone(),
            })
            .label_style(("sans-serif", 15))
            .draw()
            .map_err(e)?;
        let series_count = series.len();
        for (i, (label, mut pts)) in series.into_iter().enumerate() {
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let colour = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
                .map_err(e)?
                .label(label)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], colour));
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, colour.filled())))
                .map_err(e)?;
        }
        if series_count > 1 {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(e)?;
        }
        root.present().map_err(e)?;
    }
    std::fs::rename(&tmp, path).map_err(|e| e.to_string())
}
