//! `sulcus run` end to end: the README's quick start, the summary.json contract, complete
//! outputs, and a numerically failed run that stops with its reason and exit status 1.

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
    // A rerun into the same folder replaces the earlier run's output: stale snapshots go.
    std::fs::write(out.join("fields/step_99999.vtu"), b"stale").unwrap();
    let (code, _) = run(&["run", QUICKSTART, "--set", "time.t_end=0.5"], &out);
    assert_eq!(code, Some(0));
    assert!(
        !out.join("fields/step_99999.vtu").exists(),
        "stale snapshots are removed"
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
