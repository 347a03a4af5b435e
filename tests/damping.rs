//! The drag of `mechanics.damping`: the damped residual is the gradient of the damped energy and
//! its tangent (assembled and matrix-free) the derivative of the residual; in smooth growth the
//! drag of the scenes barely moves the solution.

mod common;

use common::{Lcg, shell_problem, small_shell};
use std::process::Command;
use sulcus::backend::Backend;
use sulcus::backend::cpu::CpuBackend;
use sulcus::linalg::space::{dot, norm};
use sulcus::physics::growth::{GrowthLaw, growth_stretch};
use sulcus::physics::mechanics::StressForm;
use sulcus::solve::coupled::Drag;
use sulcus::solve::diagonal::Diagonal;
use sulcus::solve::matrix_free::tangent_diagonal;

#[test]
fn damped_residual_and_tangent_are_derivatives_of_the_damped_energy() {
    let spec = small_shell(4, 1, 2, [1.0, 0.75, 1.0]);
    let problem = shell_problem(&spec, StressForm::Consistent);
    let mut drag = Drag::new(&problem, 10.0);
    let g = problem.uniform_cortex_stretch(growth_stretch(GrowthLaw::Sqrt, 1.5));
    let n = problem.dofs.n_free();
    let mut inner = CpuBackend::new(problem);
    inner.set_growth_stretch(&g);
    let mut rng = Lcg(11);
    let start: Vec<f64> = (0..n).map(|_| 0.05 * rng.next()).collect();
    let u: Vec<f64> = start.iter().map(|s| s + 0.05 * rng.next()).collect();
    let v: Vec<f64> = (0..n).map(|_| rng.next()).collect();
    let dt = 0.1;
    let coefficient: Vec<f64> = drag.xi_volume.iter().map(|x| x / dt).collect();
    let mut damped = Diagonal::drag(&mut inner, &coefficient, &start, &mut drag.assembly);
    let h = 1e-6;
    let shifted = |s: f64| -> Vec<f64> { u.iter().zip(&v).map(|(u, v)| u + s * v).collect() };
    let (up, um) = (shifted(h), shifted(-h));

    let mut r = vec![0.0; n];
    damped.residual(&u, &mut r).unwrap();
    let de = (damped.energy(&up).unwrap() - damped.energy(&um).unwrap()) / (2.0 * h);
    assert!(
        (de - dot(&r, &v)).abs() < 1e-7 * de.abs(),
        "{de} vs {}",
        dot(&r, &v)
    );

    let (mut rp, mut rm) = (vec![0.0; n], vec![0.0; n]);
    damped.residual(&up, &mut rp).unwrap();
    damped.residual(&um, &mut rm).unwrap();
    let fd: Vec<f64> = rp
        .iter()
        .zip(&rm)
        .map(|(p, m)| (p - m) / (2.0 * h))
        .collect();
    let mut kv = vec![0.0; n];
    damped.apply_tangent(&u, &v, &mut kv).unwrap();
    let diff: Vec<f64> = kv.iter().zip(&fd).map(|(a, b)| a - b).collect();
    assert!(
        norm(&diff) < 1e-7 * norm(&fd),
        "{}",
        norm(&diff) / norm(&fd)
    );
    let mut assembled = vec![0.0; n];
    damped
        .assemble_tangent(&u)
        .unwrap()
        .unwrap()
        .mul_vec(&v, &mut assembled);
    let diff: Vec<f64> = kv.iter().zip(&assembled).map(|(a, b)| a - b).collect();
    assert!(norm(&diff) < 1e-12 * norm(&kv));
    let mut d = vec![0.0; n];
    tangent_diagonal(&mut damped, &u, &mut d).unwrap();
    let mut plain = vec![0.0; n];
    tangent_diagonal(&mut inner, &u, &mut plain).unwrap();
    for i in 0..n {
        assert!((d[i] - plain[i] - coefficient[i]).abs() <= 1e-12 * d[i].abs());
    }
}

fn pole_after(t_end: &str, damping: &str) -> f64 {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    let status = Command::new(env!("CARGO_BIN_EXE_sulcus"))
        .args([
            "run",
            concat!(env!("CARGO_MANIFEST_DIR"), "/cases/quickstart.toml"),
            "--set",
            "mesh.n=8",
            "--set",
            &format!("time.t_end={t_end}"),
            "--set",
            &format!("mechanics.damping={damping}"),
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(status.status.code(), Some(0));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    s["u_pole"][0].as_f64().unwrap()
}

#[test]
fn in_smooth_growth_the_scenes_drag_barely_moves_the_solution() {
    // Before any fold (t = 8 s, f ≈ 2.3 at the surface) the quasi-static and the damped runs of
    // the quick start agree to a fraction of a per cent at the pole.
    let quasi_static = pole_after("8.0", "0.0");
    let damped = pole_after("8.0", "10.0");
    let rel = (damped - quasi_static).abs() / quasi_static.abs();
    eprintln!("u_pole: quasi-static {quasi_static:.6e}, damped {damped:.6e}, relative {rel:.2e}");
    assert!(rel < 5e-3, "{rel}");
    assert!(rel > 0.0, "the drag acts");
}
