//! `sulcus run` end to end: the README's quick start, the summary.json contract, complete
//! outputs, and a numerically failed run that stops with its reason and exit status 1.

mod common;

use common::energy_column;
use std::path::Path;
use std::process::Command;

fn run(args: &[&str], out: &Path) -> (Option<i32>, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_sulcus"))
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    (
        output.status.code(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

/// `sulcus run CASE --backend cpu --set …` with small renders.
fn run_cpu(case: &str, sets: &[impl AsRef<str>], out: &Path) -> (Option<i32>, String) {
    let mut args = vec!["run", case, "--backend", "cpu"];
    for s in sets {
        args.extend(["--set", s.as_ref()]);
    }
    args.extend(["--set", "output.render_size=64"]);
    run(&args, out)
}

const QUICKSTART: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/cases/quickstart.toml");
const SLAB: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/cases/slab-film.toml");

/// The keys of design.md section 3 that users' scripts read.
const SUMMARY_KEYS: [&str; 17] = [
    "case",
    "status",
    "backend",
    "adapter",
    "precision",
    "n_nodes",
    "n_elements",
    "n_dofs",
    "steps",
    "t_final",
    "wall_seconds",
    "newton_iterations",
    "krylov_iterations",
    "energy",
    "u_pole",
    "c_pole",
    "max_displacement",
];

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn quickstart_writes_every_output_with_the_auto_backend() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("qs");
    let (code, stderr) = run(&["run", QUICKSTART, "--backend", "auto"], &out);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        stderr.contains("auto chose cpu"),
        "auto says which backend it picked: {stderr}"
    );
    let s = summary(&out);
    for key in SUMMARY_KEYS {
        assert!(s.get(key).is_some(), "summary.json lacks `{key}`");
    }
    assert_eq!(s["status"], "completed");
    assert_eq!(s["t_final"], 20.0);
    // `auto` on the CPU backend: the factorisation.
    if s["backend"] == "cpu" {
        assert_eq!(s["linear_solver"], "direct");
    }
    assert!(
        s["u_pole"][0].as_f64().unwrap() > 0.0,
        "the grown cortex pushes the pole outward"
    );
    // The quick start folds: d²E/dt² turns negative and the outer surface is no longer smooth.
    assert!(s["outer_normal_displacement_range"].as_f64().unwrap() > 2.0);
    let steps = s["steps"].as_u64().unwrap() as usize;
    let csv = std::fs::read_to_string(out.join("energy.csv")).unwrap();
    // The header, the initial state and one row per step.
    assert_eq!(csv.lines().count(), steps + 2);
    let last: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
    assert_eq!(
        last.len(),
        sulcus::output::energy::HEADER.split(',').count()
    );
    assert!(
        last[5].parse::<f64>().is_ok(),
        "d²E/dt² is written once four points exist"
    );
    assert!(
        csv.lines()
            .skip(1)
            .any(|l| l.split(',').nth(6) == Some("1")),
        "d²E/dt² turns negative somewhere"
    );
    let pvd = std::fs::read_to_string(out.join("fields.pvd")).unwrap();
    assert_eq!(pvd.matches("<DataSet").count(), steps + 1);
    for i in 0..=steps {
        let vtu = std::fs::read(out.join(format!("fields/step_{i:05}.vtu"))).unwrap();
        assert!(vtu.ends_with(b"</VTKFile>\n"));
    }
    assert!(
        std::fs::read(out.join("energy.png"))
            .unwrap()
            .starts_with(b"\x89PNG")
    );
    // The final state's pictures, listed in summary.json, and its morphometrics: folded, so
    // the surface exceeds its hull and a wavelength is found.
    let renders: Vec<&str> = s["renders"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_str().unwrap())
        .collect();
    assert_eq!(
        renders,
        [
            "renders/final_lateral.png",
            "renders/final_superior.png",
            "renders/final_isometric.png"
        ]
    );
    for r in renders {
        assert!(std::fs::read(out.join(r)).unwrap().starts_with(b"\x89PNG"));
    }
    assert!(s["gyrification_index"].as_f64().unwrap() > 1.0, "{s}");
    assert!(s["sulcal_depth_max"].as_f64().unwrap() > 1.0, "{s}");
    assert!(s["wavelength"].as_f64().unwrap() > 0.0, "{s}");
    assert!(s["fold_onset"].as_f64().unwrap() > 0.0, "{s}");
    // The quick start's folds stay apart: its walls do not meet.
    assert_eq!(s["self_intersections"], 0, "{s}");
    assert_eq!(s["beyond_basal_plane"], 0, "{s}");
    assert!(!stderr.contains("passes through itself"), "{stderr}");
    // `sulcus render` pictures a saved step from the run's case.toml and snapshot.
    let rendered = Command::new(env!("CARGO_BIN_EXE_sulcus"))
        .args(["render", "--step", "2", "--field", "mean-curvature"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(rendered.status.success(), "{rendered:?}");
    for view in ["lateral", "superior", "isometric"] {
        let png = out.join(format!("renders/step_00002_{view}.png"));
        assert!(
            std::fs::read(&png).unwrap().starts_with(b"\x89PNG"),
            "{png:?}"
        );
    }
    // A rerun into the same folder replaces the earlier run's output: stale snapshots go.
    std::fs::write(out.join("fields/step_99999.vtu"), b"stale").unwrap();
    let (code, _) = run(&["run", QUICKSTART, "--set", "time.t_end=0.5"], &out);
    assert_eq!(code, Some(0));
    assert!(
        !out.join("fields/step_99999.vtu").exists(),
        "stale snapshots are removed"
    );
    assert!(
        !out.join("renders/step_00002_lateral.png").exists(),
        "stale pictures are removed"
    );
    assert_eq!(summary(&out)["t_final"], 0.5);
    let leftovers: Vec<_> = walk(&out)
        .into_iter()
        .filter(|p| p.to_string_lossy().contains("partial"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    std::fs::read_dir(dir)
        .unwrap()
        .flat_map(|e| {
            let p = e.unwrap().path();
            if p.is_dir() { walk(&p) } else { vec![p] }
        })
        .collect()
}

#[test]
fn growth_past_f_max_stops_with_the_reason_and_no_nan() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("guard");
    let args = [
        "run",
        SLAB,
        "--set",
        "mesh.n=4",
        "--set",
        "growth.law=\"paper\"",
        "--set",
        "growth.prescribed_rate=2.0",
        "--set",
        "time.dt=0.2",
    ];
    let (code, stderr) = run(&args, &out);
    assert_eq!(code, Some(1), "{stderr}");
    let s = summary(&out);
    let status = s["status"].as_str().unwrap();
    assert!(
        status.starts_with("failed: growth law singular (f = "),
        "{status}"
    );
    assert!(
        s["t_final"].as_f64().unwrap() < 0.46,
        "stops before f = 1.9 at t = 0.45"
    );
    let csv = std::fs::read_to_string(out.join("energy.csv")).unwrap();
    assert!(
        !csv.to_lowercase().contains("nan") && !csv.contains("inf"),
        "{csv}"
    );
    assert!(
        !std::fs::read_to_string(out.join("summary.json"))
            .unwrap()
            .contains("NaN")
    );
}

#[test]
fn a_sweep_runs_every_value_and_tabulates_the_outputs() {
    let tmp = tempfile::tempdir().unwrap();
    let sweep = tmp.path().join("sweep.toml");
    std::fs::write(
        &sweep,
        format!(
            r#"base = "{QUICKSTART}"
outputs = ["gyrification_index", "u_pole", "max_displacement"]
[set]
"mesh.n" = 4
"time.t_end" = 1.0
"output.render_size" = 64
[parameters]
"geometry.cortex_fraction" = [0.1, 0.2]
[reference]
max_displacement = [1.5, 2.5]
"#
        ),
    )
    .unwrap();
    let out = tmp.path().join("out");
    let output = Command::new(env!("CARGO_BIN_EXE_sulcus"))
        .arg("sweep")
        .arg(&sweep)
        .args(["--jobs", "2", "--backend", "cpu", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(output.status.success(), "{output:?}");
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(
        lines[0],
        "run,geometry.cortex_fraction,status,gyrification_index,u_pole,max_displacement,reference_max_displacement"
    );
    assert_eq!(lines.len(), 3, "{csv}");
    for (line, fraction) in lines[1..].iter().zip(["0.1", "0.2"]) {
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells[1], fraction);
        assert_eq!(cells[2], "\"completed\"");
        assert!(cells[3].parse::<f64>().unwrap() > 0.9);
        // u_pole is a vector, not a number: an empty cell.
        assert_eq!(cells[4], "");
        assert!(cells[5].parse::<f64>().unwrap() > 0.0);
        assert!(cells[6] == "1.5" || cells[6] == "2.5");
    }
    // Each run is the base case with its overrides.
    let s = summary(&out.join("runs/001"));
    assert_eq!(s["t_final"], 1.0);
    assert_eq!(s["case"], "sweep-quickstart-001");
    for name in ["gyrification_index", "max_displacement"] {
        let png = std::fs::read(out.join(format!("sweep_{name}.png"))).unwrap();
        assert!(png.starts_with(b"\x89PNG"));
    }

    // Extended by a third value and resumed: the two completed runs are kept as they are.
    let first = std::fs::read_to_string(out.join("runs/000/summary.json")).unwrap();
    let text = std::fs::read_to_string(&sweep)
        .unwrap()
        .replace("[0.1, 0.2]", "[0.1, 0.2, 0.3]")
        .replace("[1.5, 2.5]", "[1.5, 2.5, 3.5]");
    std::fs::write(&sweep, text).unwrap();
    let output = Command::new(env!("CARGO_BIN_EXE_sulcus"))
        .arg("sweep")
        .arg(&sweep)
        .args(["--resume", "--backend", "cpu", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(output.status.success(), "{output:?}");
    let log = String::from_utf8_lossy(&output.stderr);
    assert!(
        log.contains("[1/3] kept") && log.contains("[2/3] kept"),
        "{log}"
    );
    assert!(log.contains("[3/3] started"), "{log}");
    assert_eq!(
        std::fs::read_to_string(out.join("runs/000/summary.json")).unwrap(),
        first
    );
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4, "{csv}");
    assert!(csv.lines().all(|l| !l.contains("failed")), "{csv}");
}

#[test]
fn a_multigrid_preconditioned_run_matches_the_block_jacobi_run() {
    // The same time steps, linear solves to the same tolerances: the states agree to the
    // solves' accuracy, with far fewer Krylov iterations under multigrid. Fixed steps, since
    // an inexact Newton iteration may take one iteration more under one preconditioner than
    // under the other, and that alone changes the adaptive step's growth.
    let tmp = tempfile::tempdir().unwrap();
    let mut results = Vec::new();
    for preconditioner in ["multigrid", "block_jacobi"] {
        let out = tmp.path().join(preconditioner);
        let set = [
            "mesh.n=8".to_string(),
            "time.t_end=4".into(),
            "time.adaptive=false".into(),
            "solver.newton_rtol=1e-12".into(),
            "solver.linear=\"krylov\"".into(),
            format!("solver.preconditioner=\"{preconditioner}\""),
        ];
        let (code, stderr) = run_cpu(QUICKSTART, &set, &out);
        assert_eq!(code, Some(0), "{preconditioner}: {stderr}");
        results.push(summary(&out));
    }
    let (mg, bj) = (&results[0], &results[1]);
    assert_eq!(
        mg["linear_solver"],
        "krylov (cg, multigrid over 2 levels, galerkin, degree 10 over [λ_max/1022, λ_max])"
    );
    assert_eq!(bj["linear_solver"], "krylov (cg, block_jacobi)");
    assert_eq!(mg["steps"], bj["steps"]);
    let pole = |s: &serde_json::Value| s["u_pole"][0].as_f64().unwrap();
    let relative = (pole(mg) - pole(bj)).abs() / pole(bj).abs();
    assert!(relative < 1e-8, "u_pole differs by {relative:.2e}");
    let energy = |s: &serde_json::Value| s["energy"].as_f64().unwrap();
    assert!((energy(mg) - energy(bj)).abs() < 1e-10 * energy(bj).abs());
    let krylov = |s: &serde_json::Value| s["krylov_iterations"].as_u64().unwrap();
    assert!(
        3 * krylov(mg) < krylov(bj),
        "multigrid {} against block Jacobi {} Krylov iterations",
        krylov(mg),
        krylov(bj)
    );
}

#[test]
fn a_multigrid_run_through_the_folds_keeps_galerkin_coarse_levels_definite() {
    // ellipsoid-radial-07 at n = 12 (levels 12, 6) snaps through its first folds at t ≈ 18 s.
    // There the re-discretised coarse tangent turns indefinite before the fine one, and with it
    // the V-cycle: rᵀVr < 0, which CG cannot use. Without the stop and the block-Jacobi
    // fallback one of those solves ran to CG's 4000-iteration limit (4163 Krylov iterations in
    // all); with them the run takes about 2300. The Galerkin coarse operator Pᵀ K P stays
    // positive definite while K does, so the V-cycle keeps working through the folds.
    let tmp = tempfile::tempdir().unwrap();
    let case = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/cases/ellipsoid-radial-07.toml"
    );
    let krylov = |operator: &str| {
        let out = tmp.path().join(operator);
        let operator = format!("solver.coarse_operator=\"{operator}\"");
        let set = [
            "mesh.n=12",
            "solver.linear=\"krylov\"",
            "solver.preconditioner=\"multigrid\"",
            &operator,
        ];
        let (code, stderr) = run_cpu(case, &set, &out);
        assert_eq!(code, Some(0), "{operator}: {stderr}");
        let s = summary(&out);
        assert_eq!(s["status"], "completed", "{operator}");
        assert_eq!(s["t_final"].as_f64(), Some(20.0), "{operator}");
        s["krylov_iterations"].as_u64().unwrap()
    };
    let (galerkin, rediscretised) = (krylov("galerkin"), krylov("rediscretised"));
    println!("Krylov iterations: Galerkin {galerkin}, re-discretised {rediscretised}");
    assert!(rediscretised < 3200, "re-discretised: {rediscretised}");
    assert!(2 * galerkin < rediscretised, "Galerkin {galerkin}");
}

#[test]
fn auto_on_the_cpu_factors_small_meshes_and_runs_multigrid_cg_on_large_ones() {
    // The quick start at n = 8 (small), at n = 24 (above sulcus::run::AUTO_KRYLOV_DOFS free
    // dofs; one short step), and at n = 8 with a matrix-free preconditioner named.
    let tmp = tempfile::tempdir().unwrap();
    let cases: [(&str, &[&str], &str); 3] = [
        ("small", &["mesh.n=8"], "direct"),
        (
            "large",
            &["mesh.n=24", "time.t_end=0.01", "time.dt=0.01"],
            "krylov (cg, multigrid over 3 levels, galerkin, degree 10 over [λ_max/1022, λ_max])",
        ),
        (
            "named",
            &["mesh.n=8", "solver.preconditioner=\"jacobi\""],
            "krylov (cg, jacobi)",
        ),
    ];
    for (name, set, expected) in cases {
        let out = tmp.path().join(name);
        let (code, stderr) = run_cpu(QUICKSTART, set, &out);
        assert_eq!(code, Some(0), "{name}: {stderr}");
        let s = summary(&out);
        assert_eq!(s["status"], "completed", "{name}");
        assert_eq!(s["linear_solver"], expected, "{name}");
    }
}

#[test]
fn matrix_free_newton_shifts_an_indefinite_tangent_and_finds_the_direct_solution() {
    // hemisphere-growth: the whole prescribed growth in one step from rest, no drag. The grown
    // cortex at rest is compressed and the tangent indefinite, so CG stops at negative
    // curvature on its first direction; Levenberg–Marquardt (K + σM) δ = −r gives Newton steps
    // of the right length (to this tolerance: 9 Newton iterations at n = 8 with it, 14 without).
    let case = concat!(env!("CARGO_MANIFEST_DIR"), "/cases/hemisphere-growth.toml");
    let tmp = tempfile::tempdir().unwrap();
    let mut results = Vec::new();
    for linear in ["direct", "krylov"] {
        let out = tmp.path().join(linear);
        let set = [
            "mesh.n=8".to_string(),
            "solver.newton_rtol=1e-11".into(),
            format!("solver.linear=\"{linear}\""),
        ];
        let (code, stderr) = run_cpu(case, &set, &out);
        assert_eq!(code, Some(0), "{linear}: {stderr}");
        results.push(summary(&out));
    }
    let (direct, krylov) = (&results[0], &results[1]);
    assert_eq!(krylov["step_cuts"], 0);
    let newton = krylov["newton_iterations"].as_u64().unwrap();
    assert!(newton <= 10, "{newton} Newton iterations");
    let pole = |s: &serde_json::Value| s["u_pole"][0].as_f64().unwrap();
    let relative = (pole(krylov) - pole(direct)).abs() / pole(direct).abs();
    assert!(relative < 1e-8, "u_pole differs by {relative:.2e}");
}

#[test]
fn contact_keeps_the_folds_from_passing_through_each_other() {
    // hemisphere-radial-10 at n = 12 folds at t ≈ 16.6 s; without contact its outer surface
    // then crosses itself (83 triangle pairs at step 12, 44 at t_end). With contact the walls
    // meet and press on each other: no crossing at any step, and pairs in contact at some. Nor
    // does any node pass the basal mirror plane; with `mechanics.contact.mirror` false, the
    // surface held off itself but not off its reflection, 3 do at t_end, down to x₁ = −2.0 mm
    // (that run also ends with pairs in contact, this one's folds move apart again).
    let tmp = tempfile::tempdir().unwrap();
    let case = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/cases/hemisphere-radial-10.toml"
    );
    let contact = |mirror: bool| {
        let out = tmp.path().join(format!("mirror-{mirror}"));
        let mirror = format!("mechanics.contact.mirror={mirror}");
        let set = ["mesh.n=12", "mechanics.contact.enabled=true", &mirror];
        let (code, stderr) = run_cpu(case, &set, &out);
        assert_eq!(code, Some(0), "{stderr}");
        (out, stderr)
    };
    let (out, stderr) = contact(false);
    let unmirrored = summary(&out);
    assert!(
        unmirrored["beyond_basal_plane"].as_u64() > Some(0),
        "{unmirrored}"
    );
    assert!(
        stderr.contains("beyond the basal plane")
            && stderr.contains("mechanics.contact.mirror=true"),
        "{stderr}"
    );
    let (out, _) = contact(true);
    let s = summary(&out);
    assert_eq!(s["status"], "completed");
    assert_eq!(s["t_final"].as_f64(), Some(20.0));
    assert!(s["contact_pairs"].is_u64(), "{s}");
    for column in ["self_intersections", "beyond_basal_plane"] {
        let by_step = energy_column(&out, column);
        assert!(by_step.iter().all(|v| v == "0"), "{column}: {by_step:?}");
    }
    let pairs = energy_column(&out, "contact_pairs");
    assert!(pairs.iter().any(|v| v.parse::<usize>().unwrap() > 0));
}

#[test]
fn summary_and_energy_csv_count_the_iterations_taken_with_the_cortex_relaxed() {
    // hemisphere-growth on a coarse hemi-ellipsoid with the cortex grown to f = 1.6 in one step
    // from rest: the first Newton steps are too long for the line search, so with
    // `solver.relax_cortex` some are taken with the cortex relaxed (1 of 25 when written).
    let case = concat!(env!("CARGO_MANIFEST_DIR"), "/cases/hemisphere-growth.toml");
    let tmp = tempfile::tempdir().unwrap();
    let relaxed = |relax: bool| {
        let out = tmp.path().join(relax.to_string());
        let relax = format!("solver.relax_cortex={relax}");
        let set = [
            "geometry.kind=\"hemi_ellipsoid\"",
            "geometry.axes=[1.0, 0.75, 1.0]",
            "mesh.n=4",
            "mesh.cortex_layers=2",
            "mesh.subcortex_layers=3",
            "growth.law=\"sqrt\"",
            "growth.prescribed_f=1.6",
            "solver.linear=\"krylov\"",
            &relax,
        ];
        let (code, stderr) = run_cpu(case, &set, &out);
        assert_eq!(code, Some(0), "{relax}: {stderr}");
        let s = summary(&out);
        assert_eq!(s["status"], "completed", "{relax}");
        let count = |key: &str| {
            let in_csv: u64 = (energy_column(&out, key).iter())
                .map(|v| v.parse::<u64>().unwrap())
                .sum();
            let in_summary = s[key].as_u64().unwrap();
            assert_eq!(in_csv, in_summary, "{relax}: {key}");
            in_summary
        };
        let (newton, krylov) = (
            count("relaxed_newton_iterations"),
            count("relaxation_krylov_iterations"),
        );
        assert!(newton < s["newton_iterations"].as_u64().unwrap());
        assert!(krylov < s["krylov_iterations"].as_u64().unwrap());
        (newton, krylov)
    };
    assert_eq!(relaxed(false), (0, 0));
    let (newton, krylov) = relaxed(true);
    assert!(
        newton > 0 && krylov > 0,
        "{newton} relaxed iterations, {krylov} of their Krylov"
    );
}

/// `--max-wall`: a run past its limit stops at the end of its step, or within the step at its
/// next Newton checkpoint, with every output and a checkpoint that resumes to the result of
/// the run left alone.
#[test]
fn a_run_stopped_at_its_wall_clock_limit_resumes_to_the_uninterrupted_result() {
    let tmp = tempfile::tempdir().unwrap();
    let whole = tmp.path().join("whole");
    let (code, stderr) = run_cpu(QUICKSTART, &[] as &[&str], &whole);
    assert_eq!(code, Some(0), "{stderr}");
    let reference = summary(&whole);
    // Past 1 s (of a run of seconds) at a step's end; past 1 ms within the first step.
    for (within, limit, sets) in [
        (false, "1", "output.checkpoint_newton_every=0"),
        (true, "0.001", "output.checkpoint_newton_every=1"),
    ] {
        let out = tmp.path().join(format!("stopped-{within}"));
        let args = [
            "run",
            QUICKSTART,
            "--backend",
            "cpu",
            "--max-wall",
            limit,
            "--set",
            sets,
        ];
        let (code, stderr) = run(&args, &out);
        assert_eq!(code, Some(1), "{stderr}");
        let s = summary(&out);
        let status = s["status"].as_str().unwrap();
        assert!(
            status.starts_with(&format!(
                "failed: stopped at the wall-clock limit (--max-wall {limit} s)"
            )),
            "{status}"
        );
        assert_eq!(status.contains("within step 1,"), within, "{status}");
        let steps = s["steps"].as_u64().unwrap();
        if within {
            assert_eq!(steps, 0);
        } else {
            // It stopped at the first step to end past the limit: the run had not reached it
            // when the step before ended, and the steps before took at least their own times.
            assert!(steps >= 1 && steps < reference["steps"].as_u64().unwrap());
            let walls = energy_column(&out, "wall_seconds");
            let before: f64 = walls[1..steps as usize]
                .iter()
                .map(|w| w.parse::<f64>().unwrap())
                .sum();
            assert!(before < 1.0, "steps 1 to {} took {before} s", steps - 1);
        }
        let checkpoint: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("checkpoint.json")).unwrap())
                .unwrap();
        assert_eq!(checkpoint["within_step"].is_null(), !within);
        for f in ["energy.csv", "energy.png", "fields.pvd"] {
            assert!(out.join(f).is_file(), "{f}");
        }

        let resumed = Command::new(env!("CARGO_BIN_EXE_sulcus"))
            .args(["run", QUICKSTART, "--backend", "cpu", "--set", sets])
            .arg("--resume")
            .arg(&out)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&resumed.stderr);
        assert_eq!(resumed.status.code(), Some(0), "{stderr}");
        let s = summary(&out);
        assert_eq!(s["status"], "completed");
        assert_eq!(s["steps"], reference["steps"]);
        for i in 0..3 {
            let (a, b) = (
                s["u_pole"][i].as_f64().unwrap(),
                reference["u_pole"][i].as_f64().unwrap(),
            );
            assert!(
                (a - b).abs() <= 1e-6 * b.abs().max(1e-3),
                "u_pole[{i}]: {a} against {b}"
            );
        }
    }
}

/// Resuming with a `time.t_end` before the checkpoint's time is refused as an input error: it
/// once did nothing and exited 0.
#[test]
fn resuming_with_an_end_before_the_checkpoint_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("qs");
    let sets = ["mesh.n=4", "time.t_end=2", "output.checkpoint_every=1"];
    let (code, stderr) = run_cpu(QUICKSTART, &sets, &out);
    assert_eq!(code, Some(0), "{stderr}");
    let dir = out.to_str().unwrap();
    let resume = [
        "run",
        QUICKSTART,
        "--backend",
        "cpu",
        "--set",
        "mesh.n=4",
        "--set",
        "time.t_end=1",
        "--resume",
        dir,
    ];
    let output = Command::new(env!("CARGO_BIN_EXE_sulcus"))
        .args(resume)
        .output()
        .unwrap();
    let (code, stderr) = (
        output.status.code(),
        String::from_utf8_lossy(&output.stderr),
    );
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains("time.t_end") && stderr.contains("quickstart.toml"),
        "{stderr}"
    );
}
