//! `sulcus render DIR [--step N]`: pictures of a state a run saved. The run's `case.toml` gives
//! the mesh and the picture style, its `fields.pvd` the snapshots; the state's u (and c) come
//! from the snapshot's .vtu.

use super::{RenderField, Renderer, State, Style, render_state};
use crate::case::{Case, InputError};
use crate::output::vtu::{read_collection, read_f64_array};
use std::path::{Path, PathBuf};

/// The resolved case a run writes beside its outputs.
pub const CASE_FILE: &str = "case.toml";

/// Why a saved state cannot be rendered: bad input (exit 2) or a failed write (exit 1).
#[derive(Debug)]
pub enum SavedError {
    Input(InputError),
    Io(String),
}

/// What `sulcus render` may change of the case's picture style.
#[derive(Clone, Copy, Debug, Default)]
pub struct Overrides {
    pub field: Option<RenderField>,
    pub size: Option<u32>,
}

/// Renders snapshot `step` (the last one where None) of the run in `dir` into
/// `dir/renders/step_NNNNN_<view>.png`.
pub fn render_saved(
    dir: &Path,
    step: Option<usize>,
    overrides: Overrides,
) -> Result<Vec<PathBuf>, SavedError> {
    let input = |m: String| SavedError::Input(InputError(m));
    let case_path = dir.join(CASE_FILE);
    let text = std::fs::read_to_string(&case_path).map_err(|e| {
        input(format!(
            "{}: {e} (is {} the output folder of a sulcus run?)",
            case_path.display(),
            dir.display()
        ))
    })?;
    let case = Case::from_toml(&text, &case_path.display().to_string(), "", &[])
        .map_err(SavedError::Input)?;
    let pvd = dir.join("fields.pvd");
    let series = std::fs::read_to_string(&pvd)
        .map(|t| read_collection(&t))
        .map_err(|e| input(format!("{}: {e}", pvd.display())))?;
    let step_of = |file: &str| -> Option<usize> {
        file.strip_prefix("fields/step_")?
            .strip_suffix(".vtu")?
            .parse()
            .ok()
    };
    let (t, file) = match step {
        Some(n) => series
            .iter()
            .find(|(_, f)| step_of(f) == Some(n))
            .ok_or_else(|| {
                let saved: Vec<String> = series
                    .iter()
                    .filter_map(|(_, f)| step_of(f).map(|s| s.to_string()))
                    .collect();
                input(format!(
                    "--step {n}: {} has no snapshot of step {n}; saved steps: {}",
                    pvd.display(),
                    saved.join(", ")
                ))
            })?,
        None => series
            .last()
            .ok_or_else(|| input(format!("{}: no snapshots", pvd.display())))?,
    };
    let stem = format!("step_{:05}", step_of(file).unwrap_or_default());
    let vtu_path = dir.join(file);
    let bytes =
        std::fs::read(&vtu_path).map_err(|e| input(format!("{}: {e}", vtu_path.display())))?;
    let mesh = crate::run::build_mesh(&case);
    let array = |name: &str, per_node: usize| -> Result<Option<Vec<f64>>, SavedError> {
        let values = read_f64_array(&bytes, name)
            .map_err(|e| input(format!("{}: {e}", vtu_path.display())))?;
        match values {
            Some(v) if v.len() != per_node * mesh.n_nodes() => Err(input(format!(
                "{}: `{name}` has {} values, the case's mesh {} nodes",
                vtu_path.display(),
                v.len(),
                mesh.n_nodes()
            ))),
            v => Ok(v),
        }
    };
    let u = array("u", 3)?.ok_or_else(|| {
        input(format!(
            "{}: no displacement `u` (the run's output.fields left it out)",
            vtu_path.display()
        ))
    })?;
    let c = array("c", 1)?;
    let style = Style {
        case: case.name.clone(),
        field: overrides.field.unwrap_or(case.output.render_field),
        views: case.output.render_views.clone(),
        size: overrides.size.unwrap_or(case.output.render_size),
    };
    if !(64..=4096).contains(&style.size) {
        return Err(input(format!(
            "--size {}: must lie in 64..=4096 (pixels)",
            style.size
        )));
    }
    if style.field == RenderField::C && c.is_none() {
        return Err(input(format!(
            "--field c: {} holds no `c`",
            vtu_path.display()
        )));
    }
    let state = State {
        mesh: &mesh,
        u_full: &u,
        c: c.as_deref(),
        t: *t,
    };
    let renderer = Renderer::pick();
    crate::say!("rendering {} with the {}", file, renderer.name());
    render_state(&renderer, &dir.join("renders"), &stem, &state, &style).map_err(SavedError::Io)
}
