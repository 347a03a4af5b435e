//! Whole runs on the GPU backend against the CPU backend: the prescribed-growth hemisphere and
//! a quick coupled scene (cells, growth, drag, adaptive steps), and two GPU runs that must agree
//! bit for bit. On lavapipe in CI (`SULCUS_REQUIRE_GPU=1`), skipped with a line elsewhere.

mod common;

use common::energy_column;
use serde_json::Value;
use std::path::Path;
use std::process::Command;

const HEMISPHERE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/cases/hemisphere-growth.toml");
const QUICKSTART: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/cases/quickstart.toml");

fn run(case: &str, args: &[&str], out: &Path) -> Value {
    run_logged(case, args, out).0
}

/// The run's summary and what it wrote to stderr.
fn run_logged(case: &str, args: &[&str], out: &Path) -> (Value, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_sulcus"))
        .arg("run")
        .arg(case)
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert_eq!(
        output.status.code(),
        Some(0),
        "{case} {args:?}: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    (
        summary,
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

/// energy.csv's `krylov_iterations`, step by step.
fn krylov_by_step(out: &Path) -> Vec<String> {
    energy_column(out, "krylov_iterations")
}

fn relative(a: &Value, b: &Value) -> f64 {
    let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
    (a - b).abs() / b.abs()
}

/// The pole displacement (x₁) and the energy of the two runs agree to the given tolerances.
fn assert_agree(gpu: &Value, cpu: &Value, pole_tol: f64, energy_tol: f64) {
    assert_eq!(gpu["backend"], "gpu");
    assert_eq!(cpu["backend"], "cpu");
    assert_eq!(gpu["status"], "completed");
    assert_eq!(gpu["steps"], cpu["steps"]);
    let pole = relative(&gpu["u_pole"][0], &cpu["u_pole"][0]);
    let energy = relative(&gpu["energy"], &cpu["energy"]);
    eprintln!(
        "{}: u_pole {pole:.2e}, energy {energy:.2e} relative",
        gpu["case"]
    );
    assert!(pole <= pole_tol, "u_pole differs by {pole:e}");
    assert!(energy <= energy_tol, "energy differs by {energy:e}");
    // Each Newton iteration at least uploads a state and reads back a residual.
    let full_vector = 8 * gpu["n_dofs"].as_u64().unwrap();
    for key in ["device_bytes_uploaded", "device_bytes_read_back"] {
        assert!(cpu[key].is_null(), "{key} on the CPU: {}", cpu[key]);
        let bytes = gpu[key].as_u64().unwrap_or(0);
        assert!(bytes >= full_vector, "{key} = {bytes}");
    }
}

#[test]
fn hemisphere_growth_on_the_gpu_matches_the_cpu_direct_solve() {
    if common::gpu_or_skip("hemisphere growth on the GPU").is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // The case's F-bar element, a small mesh, Newton to 1e-11.
    let set = ["--set", "mesh.n=8", "--set", "solver.newton_rtol=1e-11"];
    let gpu = run(
        HEMISPHERE,
        &[&["--backend", "gpu"][..], &set].concat(),
        &dir.path().join("gpu"),
    );
    let cpu = run(
        HEMISPHERE,
        &[&["--backend", "cpu"][..], &set].concat(),
        &dir.path().join("cpu"),
    );
    assert_agree(&gpu, &cpu, 1e-8, 1e-10);
}

#[test]
fn a_coupled_scene_on_the_gpu_matches_the_cpu_matrix_free_path_and_repeats_bit_for_bit() {
    if common::gpu_or_skip("coupled scene on the GPU").is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // Transport, cell-driven growth, drag and adaptive steps; the CPU takes the same Krylov
    // path, so both make the same step decisions.
    let set = [
        "--set",
        "mesh.n=8",
        "--set",
        "time.t_end=4",
        "--set",
        "solver.linear=krylov",
    ];
    let (gpu, gpu_log) = run_logged(
        QUICKSTART,
        &[&["--backend", "gpu"][..], &set].concat(),
        &dir.path().join("gpu"),
    );
    let (cpu, cpu_log) = run_logged(
        QUICKSTART,
        &[&["--backend", "cpu"][..], &set].concat(),
        &dir.path().join("cpu"),
    );
    assert_agree(&gpu, &cpu, 1e-8, 1e-10);
    // The first line says how the transport is solved: the GPU keeps the small mesh's element
    // matrices.
    let first = |log: &str| log.lines().next().unwrap_or_default().to_string();
    assert!(
        first(&gpu_log)
            .ends_with("; transport: GMRES with Jacobi, the step's element matrices kept"),
        "{gpu_log}"
    );
    assert!(
        first(&cpu_log).ends_with("; transport: sparse LU, reused across steps"),
        "{cpu_log}"
    );
    assert!(gpu["c_pole"].as_f64().unwrap() > 0.5, "cells moved");
    // The GPU's transport steps run GMRES with Jacobi; at mesh.n = 8 the CPU's are factored.
    let transport = gpu["transport_krylov_iterations"].as_u64().unwrap();
    assert!(transport > 0, "{transport}");
    assert_eq!(cpu["transport_krylov_iterations"], 0);
    assert_eq!(
        gpu["transport_solver"],
        "GMRES with Jacobi, the step's element matrices kept"
    );

    let again = run(
        QUICKSTART,
        &[&["--backend", "gpu"][..], &set].concat(),
        &dir.path().join("again"),
    );
    for key in [
        "energy",
        "u_pole",
        "c_pole",
        "max_displacement",
        "krylov_iterations",
        "transport_krylov_iterations",
        "steps",
        "device_bytes_uploaded",
        "device_bytes_read_back",
    ] {
        assert_eq!(gpu[key], again[key], "{key} differs between two GPU runs");
    }
}

#[test]
fn multigrid_over_the_gpu_fine_level_matches_the_cpu_run() {
    // Device CG under the device V-cycle (smoothing, transfers and the finer levels on the
    // device, the coarsest factored on the host): the same run as with the CPU backend.
    if common::gpu_or_skip("multigrid on the GPU").is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut args = vec!["--set", "mesh.n=8", "--set", "time.t_end=4"];
    args.extend([
        "--set",
        "solver.newton_rtol=1e-12",
        "--set",
        "solver.linear=\"krylov\"",
    ]);
    // Three levels (n = 8, 4, 2), so that a level between the finest and the coarsest, with the
    // drag's restricted diagonal, runs on the device too.
    args.extend(["--set", "solver.preconditioner=\"multigrid\""]);
    args.extend(["--set", "solver.multigrid_levels=3"]);
    args.extend(["--set", "output.render_size=64"]);
    // Re-discretised levels (the device's element kernels) and Galerkin ones (element matrices
    // formed on the host, applied on the device), and the Galerkin V-cycle set up at every
    // third solve only (reused on the device between).
    let mut every_solve = None;
    for (operator, setup_every) in [
        ("solver.coarse_operator=\"rediscretised\"", 1),
        ("solver.coarse_operator=\"galerkin\"", 1),
        ("solver.coarse_operator=\"galerkin\"", 3),
    ] {
        let every = format!("solver.multigrid_setup_every={setup_every}");
        let with = |backend: &'static str| {
            let mut a = args.clone();
            a.extend(["--set", operator, "--set", &every, "--backend", backend]);
            run(QUICKSTART, &a, &dir.path().join(backend))
        };
        let (gpu, cpu) = (with("gpu"), with("cpu"));
        assert_agree(&gpu, &cpu, 1e-8, 1e-10);
        assert_eq!(
            gpu["krylov_iterations"], cpu["krylov_iterations"],
            "{operator} {every}"
        );
        let krylov_by_step = krylov_by_step(&dir.path().join("cpu"));
        let solver = gpu["linear_solver"].as_str().unwrap();
        assert!(
            solver.contains(if operator.contains("galerkin") {
                "galerkin"
            } else {
                "rediscretised"
            }),
            "{solver}"
        );
        match setup_every {
            1 if operator.contains("galerkin") => every_solve = Some((cpu, krylov_by_step)),
            1 => {}
            _ => {
                assert!(solver.contains("set up every 3 solves"), "{solver}");
                // The same state to Newton's tolerance, by other Krylov iterations.
                let (reference, reference_krylov) = every_solve.as_ref().expect("run before");
                assert_agree(&gpu, reference, 1e-8, 1e-10);
                assert_ne!(&krylov_by_step, reference_krylov);
            }
        }
    }
}

/// A folding scene with self-contact on the GPU backend, on the defaults every adapter runs
/// (a software one too): multigrid CG with the first Galerkin level formed on the device, the
/// smoothers' products in f32, the contact pairs' terms on the device. It follows the CPU
/// matrix-free run step for step.
#[test]
fn a_contact_scene_on_the_gpu_defaults_matches_the_cpu_run() {
    if common::gpu_or_skip("contact scene on the GPU").is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let case = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/cases/ellipsoid-radial-07.toml"
    );
    let set = [
        "--set",
        "mesh.n=8",
        "--set",
        "time.t_end=6",
        "--set",
        "mechanics.contact.enabled=true",
        "--set",
        "solver.linear=\"krylov\"",
        "--set",
        "solver.newton_rtol=1e-11",
        "--set",
        "output.render_size=64",
    ];
    let with = |backend: &str| {
        let args = [&["--backend", backend][..], &set].concat();
        run(case, &args, &dir.path().join(backend))
    };
    let (gpu, cpu) = (with("gpu"), with("cpu"));
    assert_agree(&gpu, &cpu, 1e-8, 1e-10);
    let solver = gpu["linear_solver"].as_str().unwrap();
    assert!(
        solver.contains("multigrid") && solver.contains("galerkin"),
        "{solver}"
    );
    assert!(gpu["contact_pairs"].is_u64(), "{}", gpu["contact_pairs"]);
    assert_eq!(gpu["newton_iterations"], cpu["newton_iterations"]);
}

#[test]
fn info_lists_the_adapter_and_bench_measures_both_backends() {
    let gpu = common::gpu_or_skip("info and bench").is_some();
    // Headless, as in CI: Mesa's device-select layer would print its failed display
    // connection, and sulcus switches it off there.
    let info = Command::new(env!("CARGO_BIN_EXE_sulcus"))
        .arg("info")
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("NODEVICE_SELECT")
        .env_remove("MESA_VK_DEVICE_SELECT")
        .output()
        .unwrap();
    assert_eq!(info.status.code(), Some(0));
    let text = String::from_utf8_lossy(&info.stdout);
    assert!(text.starts_with("cpu: "), "{text}");
    let errors = String::from_utf8_lossy(&info.stderr);
    assert!(errors.is_empty(), "info wrote to stderr: {errors}");
    if gpu {
        assert!(text.contains("f64 yes"), "{text}");
        assert!(text.contains("--backend gpu would use: "), "{text}");
    }

    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_sulcus"))
        .args(["bench", "--sizes", "4,8", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: Vec<Value> =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("bench.json")).unwrap())
            .unwrap();
    let backends: Vec<&str> = rows
        .iter()
        .map(|r| r["backend"].as_str().unwrap())
        .collect();
    let expected: &[&str] = if gpu {
        &["cpu", "gpu", "cpu", "gpu"]
    } else {
        &["cpu", "cpu"]
    };
    assert_eq!(backends, expected);
    for r in &rows {
        assert!(r["residual_dofs_per_s"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["jv_dofs_per_s"].as_f64().unwrap() > 0.0, "{r}");
        assert!(
            r["newton_iterations"].as_u64().unwrap() > 0,
            "the Newton solve converged: {r}"
        );
        assert!(r["krylov_per_newton"].as_f64().unwrap() >= 1.0, "{r}");
        // n = 8 coarsens once (to n = 4, the coarsest), n = 4 not at all; the GPU forms the
        // level on the device and on the host.
        assert_eq!(
            r["galerkin_seconds"].as_f64().is_some_and(|t| t > 0.0),
            r["mesh_n"] == 8,
            "{r}"
        );
        assert_eq!(
            r["galerkin_host_seconds"].as_f64().is_some_and(|t| t > 0.0),
            r["mesh_n"] == 8 && r["backend"] == "gpu",
            "{r}"
        );
        // GPU rows only: the tangent product's kernel, the kept element matrices' (the
        // bench's small meshes fit one binding) and the f32 one, the cortex relaxation's
        // masked CG on the device and on the host, and the transport's step and product with
        // its element matrices kept and matrix-free.
        for key in [
            "jv_kernel_dofs_per_s",
            "jv_element_matrix_kernel_dofs_per_s",
            "jv_f32_kernel_dofs_per_s",
            "relaxation_device_seconds_per_cg",
            "relaxation_host_seconds_per_cg",
            "transport_step_seconds",
            "transport_step_matrix_free_seconds",
            "transport_gmres_iterations",
            "transport_kept_product_kernel_nodes_per_s",
            "transport_product_kernel_nodes_per_s",
        ] {
            assert_eq!(
                r[key].as_f64().is_some_and(|t| t > 0.0),
                r["backend"] == "gpu",
                "{key}: {r}"
            );
        }
    }
    // The mesh grows with n.
    assert!(rows[0]["n_free_dofs"].as_u64() < rows[rows.len() - 1]["n_free_dofs"].as_u64());
}

#[test]
fn the_gpu_backend_refuses_a_direct_solve_with_exit_status_2() {
    if common::gpu_or_skip("GPU input errors").is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("direct");
    let output = Command::new(env!("CARGO_BIN_EXE_sulcus"))
        .args(["run", QUICKSTART, "--backend", "gpu"])
        .args(["--set", "solver.linear=\"direct\"", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("solver.linear"), "{stderr}");
    assert!(!out.exists(), "left an output folder");
}
