//! Faults a run meets on its way: numerical trouble that a valid-looking case file provokes.
//! Each must end with an exit status of 0 or 1, a summary.json that says why, and no NaN or ∞
//! in the outputs — never a panic.

use std::path::Path;
use std::process::Command;

/// Runs the quick start at n = 6 on the CPU backend with `set` and `extra` arguments into `out`;
/// returns the exit status and stderr.
fn quickstart_with(set: &str, extra: &[&str], out: &Path) -> (Option<i32>, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_sulcus"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["run", "cases/quickstart.toml", "--backend", "cpu"])
        .args(["--set", "mesh.n=6", "--set", set])
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    (output.status.code(), stderr)
}

/// Every number in summary.json and energy.csv is finite.
fn assert_finite_outputs(out: &Path, what: &str) {
    let summary = std::fs::read_to_string(out.join("summary.json"))
        .unwrap_or_else(|e| panic!("{what}: no summary.json: {e}"));
    let json: serde_json::Value = serde_json::from_str(&summary).unwrap();
    assert!(json["status"].is_string(), "{what}: {summary}");
    let energy = std::fs::read_to_string(out.join("energy.csv")).unwrap();
    for (i, line) in energy.lines().enumerate().skip(1) {
        for cell in line.split(',').filter(|c| !c.is_empty()) {
            let value: f64 = cell
                .parse()
                .unwrap_or_else(|_| panic!("{what}: energy.csv row {i}: {cell:?}"));
            assert!(value.is_finite(), "{what}: energy.csv row {i}: {line}");
        }
    }
}

/// Values that pass validation but make the cell transport's GMRES (and so far its
/// concentration) overflow: they once panicked inside GMRES (a NaN skipped a basis vector and
/// the next iteration indexed past the basis), exit 101 and no summary.json. Now the solve stops
/// on the non-finite value, the step is cut, and the run ends with its reason.
#[test]
fn non_finite_krylov_quantities_end_the_run_with_a_reason_and_whole_outputs() {
    let tmp = tempfile::tempdir().unwrap();
    for (set, extra, expect) in [
        ("transport.v_c=1e308", &[][..], Some(1)),
        ("transport.R=-1e300", &[][..], Some(0)),
        ("time.dt=1e-300", &["--max-wall", "3"][..], Some(1)),
    ] {
        let out = tmp.path().join(set);
        let (status, stderr) = quickstart_with(set, extra, &out);
        assert!(!stderr.contains("panicked"), "{set}: {stderr}");
        assert_eq!(status, expect, "{set}: {stderr}");
        assert_finite_outputs(&out, set);
    }
}

/// Cells migrating in a shell without mechanics: f passes the paper law's singular 2, but
/// nothing grows, so no growth guard stops the run (it once failed with "growth law singular");
/// f is still reported.
#[test]
fn a_transport_only_scene_runs_to_t_end_past_f_max() {
    let tmp = tempfile::tempdir().unwrap();
    let case = tmp.path().join("transport-only.toml");
    std::fs::write(
        &case,
        r#"name = "transport-only"
[geometry]
kind = "hemisphere"
cortex_fraction = 0.2
[mesh]
n = 6
[mechanics]
enabled = false
[transport]
enabled = true
D = 0.1
velocity = "radial"
v_c = 0.1
R = 0.0
[time]
t_end = 30.0
dt = 0.05
"#,
    )
    .unwrap();
    let out = tmp.path().join("out");
    let output = Command::new(env!("CARGO_BIN_EXE_sulcus"))
        .arg("run")
        .arg(&case)
        .args(["--backend", "cpu", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(0), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["status"], "completed");
    assert_eq!(summary["t_final"], 30.0);
    let max_f = summary["max_f"].as_f64().unwrap();
    assert!(
        max_f > 2.0,
        "f = {max_f} stays below the paper law's singularity"
    );
    assert_finite_outputs(&out, "transport only");
}

/// Closed standard streams (`sulcus run … 2>&1 | head -c10`, `sulcus info | head -c1`): the log
/// lines that cannot be written are dropped. Both once panicked with exit 101, the run without
/// its summary.json.
#[test]
fn closed_standard_streams_neither_stop_a_run_nor_panic() {
    use std::process::Stdio;
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let spawn = |args: &[&str]| {
        let mut child = Command::new(env!("CARGO_BIN_EXE_sulcus"))
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // The reader goes away before the first line is written.
        drop(child.stdout.take());
        drop(child.stderr.take());
        child.wait().unwrap().code()
    };
    let out_arg = out.to_str().unwrap();
    let run = [
        "run",
        "cases/quickstart.toml",
        "--backend",
        "cpu",
        "--set",
        "mesh.n=4",
        "--set",
        "time.t_end=2",
        "--out",
        out_arg,
    ];
    assert_eq!(spawn(&run), Some(0));
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    assert!(summary.contains("\"completed\""), "{summary}");
    assert_eq!(spawn(&["info"]), Some(0));
}
