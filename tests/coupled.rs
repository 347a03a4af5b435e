//! Coupled runs end to end (`sulcus run` on the paper's scenes at reduced meshes): quick
//! versions of two scenes complete with every output; the f_max guard ends a run with the failed
//! status and its reason, never NaN; a run resumed from a checkpoint, written at a step's end
//! or part-way through its Newton solve, reproduces the uninterrupted one; the transport runs alone with mechanics off.

mod common;

use common::energy_column;
use std::path::Path;
use std::process::Command;

fn sulcus(args: &[&str]) -> (Option<i32>, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_sulcus"))
        .args(args)
        .output()
        .unwrap();
    (
        output.status.code(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

fn case(name: &str) -> String {
    format!("{}/cases/{name}.toml", env!("CARGO_MANIFEST_DIR"))
}

/// `sulcus run cases/<name>.toml --backend cpu --out <out> --set <each override>`.
fn run_scene(name: &str, out: &Path, sets: &[&str]) -> (Option<i32>, String) {
    run_scene_in(name, "--out", out, sets)
}

/// As `run_scene`, resuming the run in `out`.
fn run_scene_resumed(name: &str, out: &Path, sets: &[&str]) -> (Option<i32>, String) {
    run_scene_in(name, "--resume", out, sets)
}

fn run_scene_in(name: &str, flag: &str, out: &Path, sets: &[&str]) -> (Option<i32>, String) {
    let mut args = vec!["run".to_string(), case(name), "--backend".to_string()];
    args.extend(["cpu".to_string(), flag.to_string()]);
    args.push(out.to_str().unwrap().to_string());
    for s in sets {
        args.extend(["--set".to_string(), s.to_string()]);
    }
    sulcus(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

fn checkpoint(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("checkpoint.json")).unwrap()).unwrap()
}

/// The coupled summary keys of the issue, on top of design.md's.
const COUPLED_KEYS: [&str; 6] = [
    "c_pole",
    "max_f",
    "cell_mass",
    "outer_area_ratio",
    "outer_normal_displacement_rms",
    "outer_normal_displacement_range",
];

fn assert_complete_outputs(out: &Path) {
    for f in ["summary.json", "energy.csv", "energy.png", "fields.pvd"] {
        assert!(out.join(f).is_file(), "{f} missing in {}", out.display());
    }
    let csv = std::fs::read_to_string(out.join("energy.csv")).unwrap();
    assert!(!csv.to_lowercase().contains("nan"), "NaN in energy.csv");
    let json = std::fs::read_to_string(out.join("summary.json")).unwrap();
    assert!(!json.to_lowercase().contains("nan"), "NaN in summary.json");
    let header = csv.lines().next().unwrap();
    for col in [
        "t",
        "dt",
        "energy",
        "d2E_dt2",
        "max_f",
        "cell_mass",
        "wall_seconds",
    ] {
        assert!(
            header.split(',').any(|h| h == col),
            "energy.csv lacks {col}"
        );
    }
    // Each step's wall time by phase: the five parts make up its wall_seconds (to the csv's
    // four decimals); the initial state's row has none.
    let columns: Vec<&str> = header.split(',').collect();
    let at = |name: &str| columns.iter().position(|&c| c == name).unwrap();
    let phases = PHASES.map(|p| at(&format!("{p}_seconds")));
    for (k, line) in csv.lines().skip(1).enumerate() {
        let cells: Vec<&str> = line.split(',').collect();
        if k == 0 {
            assert!(phases.iter().all(|&i| cells[i].is_empty()), "{line}");
            continue;
        }
        let wall: f64 = cells[at("wall_seconds")].parse().unwrap();
        let parts: Vec<f64> = phases.iter().map(|&i| cells[i].parse().unwrap()).collect();
        assert!(parts.iter().all(|&s| s >= 0.0), "{line}");
        let sum: f64 = parts.iter().sum();
        assert!(
            (sum - wall).abs() <= 1e-3,
            "step {k}: {sum} s against {wall} s"
        );
    }
}

const PHASES: [&str; 5] = [
    "transport",
    "preconditioner_setup",
    "krylov",
    "line_search",
    "other",
];

#[test]
fn quick_scenes_run_to_their_end_with_every_output() {
    let tmp = tempfile::tempdir().unwrap();
    // The proliferation scene's cells neither diffuse nor move: its steps are pointwise.
    for (name, t_end, transport) in [
        (
            "ellipsoid-radial-07",
            "4.0",
            "sparse LU, reused across steps",
        ),
        ("ellipsoid-proliferation-07", "3.0", "pointwise"),
    ] {
        let out = tmp.path().join(name);
        let (code, stderr) = run_scene(name, &out, &["mesh.n=8", &format!("time.t_end={t_end}")]);
        assert_eq!(code, Some(0), "{name}: {stderr}");
        assert_complete_outputs(&out);
        let s = summary(&out);
        assert_eq!(s["status"], "completed");
        for key in COUPLED_KEYS {
            assert!(s[key].is_number(), "{name}: `{key}` = {}", s[key]);
        }
        // Cells have arrived and the cortex has grown and pushed the surface out.
        assert!(
            s["max_f"].as_f64().unwrap() > 1.05,
            "{name}: {}",
            s["max_f"]
        );
        assert!(s["outer_area_ratio"].as_f64().unwrap() > 1.0);
        assert!(s["u_pole"][0].as_f64().unwrap() > 0.0);
        let c_pole = s["c_pole"].as_f64().unwrap();
        assert!(c_pole > 0.5, "{name}: c_pole = {c_pole}");
        // Every phase took some time, and together they make up the run's.
        let phases = &s["phase_seconds"];
        let mut sum = 0.0;
        for phase in PHASES {
            let seconds = phases[phase].as_f64().unwrap();
            assert!(seconds > 0.0, "{name}: phase_seconds.{phase} = {seconds}");
            sum += seconds;
        }
        let wall = s["wall_seconds"].as_f64().unwrap();
        assert!(
            (sum - wall).abs() <= 1e-9 * wall,
            "{name}: {sum} s against {wall} s"
        );
        // mesh.n = 8 on the CPU: the transport's steps are factored.
        assert_eq!(s["transport_krylov_iterations"], 0, "{name}");
        assert_eq!(s["transport_solver"], transport, "{name}");
    }
}

#[test]
fn the_f_max_guard_stops_the_run_with_its_reason() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("guard");
    // Under the paper's law with f_max = 1.2 the guard trips in the first seconds.
    let (code, stderr) = run_scene(
        "ellipsoid-proliferation-07",
        &out,
        &[
            "mesh.n=6",
            "growth.law=\"paper\"",
            "growth.f_max=1.2",
            "time.dt_min=0.1",
        ],
    );
    assert_eq!(code, Some(1), "{stderr}");
    assert_complete_outputs(&out);
    let s = summary(&out);
    let status = s["status"].as_str().unwrap();
    assert!(
        status.starts_with("failed: growth law singular (f = "),
        "{status}"
    );
    assert!(status.contains("t = "), "{status}");
    // The last good state: f below the guard, time short of t_end.
    assert!(s["max_f"].as_f64().unwrap() <= 1.2);
    assert!(s["t_final"].as_f64().unwrap() < 2.0);
    assert!(stderr.contains("cut: growth law singular"), "{stderr}");
}

/// summary.json numbers that must not depend on an interruption.
fn results(s: &serde_json::Value) -> Vec<String> {
    [
        "status",
        "steps",
        "t_final",
        "newton_iterations",
        "krylov_iterations",
        "factorizations",
        "energy",
        "u_pole",
        "c_pole",
        "cell_mass",
        "max_f",
        "outer_normal_displacement_range",
        "step_cuts",
    ]
    .iter()
    .map(|k| format!("{k} = {}", s[k]))
    .collect()
}

/// Runs ellipsoid-radial-07 (n = 6, to t = 8 s) on `backend` with `sets`, then resumes it from
/// the checkpoint it wrote last, in a folder as the first run's stood when that was written,
/// and checks that the resumed run's results and energy.csv are the uninterrupted run's.
/// Returns the checkpoint, the resumed run's log and its energy.csv.
fn resume_from_the_last_checkpoint(
    backend: &str,
    sets: &[&str],
) -> (serde_json::Value, String, String) {
    let tmp = tempfile::tempdir().unwrap();
    let whole = tmp.path().join("whole");
    let args = |out: &Path| -> Vec<String> {
        let mut args = vec!["run".to_string(), case("ellipsoid-radial-07")];
        args.extend(["--backend".to_string(), backend.to_string()]);
        for s in ["mesh.n=6", "time.t_end=8.0"].iter().chain(sets) {
            args.extend(["--set".to_string(), s.to_string()]);
        }
        args.extend(["--out".to_string(), out.to_str().unwrap().to_string()]);
        args
    };
    let a = args(&whole);
    let (code, stderr) = sulcus(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(code, Some(0), "{stderr}");
    let reference = summary(&whole);
    let steps = reference["steps"].as_u64().unwrap();

    let resumed = tmp.path().join("resumed");
    std::fs::create_dir_all(resumed.join("fields")).unwrap();
    let checkpoint = checkpoint(&whole);
    let at = checkpoint["step"].as_u64().unwrap();
    assert!(at < steps, "checkpoint at step {at} of {steps}");
    std::fs::copy(
        whole.join("checkpoint.json"),
        resumed.join("checkpoint.json"),
    )
    .unwrap();
    for entry in checkpoint["series"].as_array().unwrap() {
        let file = entry[1].as_str().unwrap();
        std::fs::copy(whole.join(file), resumed.join(file)).unwrap();
    }
    let mut b: Vec<String> = a[..a.len() - 2].to_vec();
    b.extend([
        "--resume".to_string(),
        resumed.to_str().unwrap().to_string(),
    ]);
    let (code, stderr) = sulcus(&b.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        stderr.contains(&format!("resuming at step {at}")),
        "{stderr}"
    );
    assert_eq!(results(&summary(&resumed)), results(&reference));
    // energy.csv agrees row by row except for the times.
    let timed: Vec<bool> = (sulcus::output::energy::HEADER.split(','))
        .map(|c| c.ends_with("_seconds"))
        .collect();
    let rows = |dir: &Path| -> Vec<String> {
        std::fs::read_to_string(dir.join("energy.csv"))
            .unwrap()
            .lines()
            .map(|l| {
                let cells = l.split(',').zip(&timed).filter(|&(_, &t)| !t);
                cells.map(|(c, _)| c).collect::<Vec<_>>().join(",")
            })
            .collect()
    };
    assert_eq!(rows(&resumed), rows(&whole));
    assert_complete_outputs(&resumed);
    let csv = std::fs::read_to_string(resumed.join("energy.csv")).unwrap();
    (checkpoint, stderr, csv)
}

#[test]
fn a_resumed_run_reproduces_the_uninterrupted_one() {
    let (checkpoint, _, _) =
        resume_from_the_last_checkpoint("auto", &["output.checkpoint_every=4"]);
    assert!(checkpoint["within_step"].is_null());
}

/// Resumes from a checkpoint written part-way through the last step with two Newton
/// iterations or more (saved only within steps) and checks the log says so.
fn resume_within_a_step(backend: &str, linear: &[&str]) {
    let mut sets = vec!["output.checkpoint_newton_every=2"];
    sets.extend(linear);
    let (checkpoint, log, csv) = resume_from_the_last_checkpoint(backend, &sets);
    let within = &checkpoint["within_step"];
    let iteration = within["newton"]["iterations"].as_u64();
    assert!(
        iteration.is_some_and(|i| i > 0 && i % 2 == 0),
        "{backend} {linear:?}: {within}"
    );
    // The step's time so far by phase, which its record in the resumed run goes on from.
    let earlier = |phase: &str| within["phase_seconds"][phase].as_f64().unwrap();
    let sum: f64 = PHASES.iter().map(|p| earlier(p)).sum();
    let wall = within["wall_seconds"].as_f64().unwrap();
    assert!(
        (sum - wall).abs() <= 1e-9 * wall,
        "{sum} s against {wall} s"
    );
    let solved = earlier("preconditioner_setup") + earlier("krylov");
    assert!(solved > 0.0, "{backend} {linear:?}: {within}");
    let step = checkpoint["step"].as_u64().unwrap() as usize + 1;
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let row: Vec<&str> = csv.lines().nth(1 + step).unwrap().split(',').collect();
    let later = |phase: &str| {
        let i = header.iter().position(|&c| c == format!("{phase}_seconds"));
        row[i.unwrap()].parse::<f64>().unwrap()
    };
    assert!(
        later("preconditioner_setup") + later("krylov") >= solved - 1e-3,
        "{backend} {linear:?}: step {step} resumed at {solved} s solving: {row:?}"
    );
    assert!(
        log.contains(&format!(
            "step {} (Δt = {:.3e}) goes on from its Newton iteration {}",
            checkpoint["step"].as_u64().unwrap() + 1,
            within["dt"].as_f64().unwrap(),
            iteration.unwrap()
        )),
        "{backend} {linear:?}: {log}"
    );
}

#[test]
fn a_run_resumed_within_a_step_reproduces_the_uninterrupted_one() {
    resume_within_a_step("cpu", &["solver.linear=\"direct\""]);
    let krylov = ["solver.linear=\"krylov\"", "mechanics.contact.enabled=true"];
    resume_within_a_step("cpu", &krylov);
    if common::gpu_or_skip("a run resumed within a step on the GPU").is_some() {
        resume_within_a_step("gpu", &krylov);
    }
}

#[test]
fn a_step_caught_part_way_starts_over_where_a_new_t_end_changes_it() {
    // The checkpoint holds step k + 1 part-way; a t_end inside that step shortens it, and the
    // resumed run begins it afresh and ends at the new t_end.
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    let sets = [
        "mesh.n=6",
        "time.t_end=8.0",
        "output.checkpoint_newton_every=2",
    ];
    assert_eq!(run_scene("ellipsoid-radial-07", &out, &sets).0, Some(0));
    let checkpoint = checkpoint(&out);
    let t = checkpoint["state"]["t"].as_f64().unwrap();
    let dt = checkpoint["within_step"]["dt"].as_f64().unwrap();
    let t_end = format!("time.t_end={}", t + 0.5 * dt);
    let resumed = run_scene_resumed("ellipsoid-radial-07", &out, &[sets[0], &t_end, sets[2]]);
    assert_eq!(resumed.0, Some(0), "{}", resumed.1);
    assert!(resumed.1.contains("it starts over"), "{}", resumed.1);
    assert_eq!(summary(&out)["t_final"].as_f64(), Some(t + 0.5 * dt));
}

#[test]
fn a_checkpoint_from_before_a_key_was_added_resumes() {
    // A checkpoint records the case as TOML; one written before `[output]
    // checkpoint_newton_every`, `[solver] precision` and `[mechanics.contact] law` and `mirror`
    // existed lacks them, and their defaults are what it ran with (the contact keys' former
    // values, the penalty and no mirror, count for nothing with contact off).
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    let sets = ["mesh.n=6", "time.t_end=2.0", "output.checkpoint_every=1"];
    assert_eq!(run_scene("ellipsoid-radial-07", &out, &sets).0, Some(0));
    let added = [
        "checkpoint_newton_every",
        "precision",
        "law = \"barrier\"",
        "mirror = true",
    ];
    drop_from_the_checkpoints_case(&out, &added);
    let (code, stderr) =
        run_scene_resumed("ellipsoid-radial-07", &out, &[sets[0], "time.t_end=3.0"]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stderr.contains("resuming at step"), "{stderr}");
}

#[test]
fn a_checkpoint_from_before_the_step_phases_resumes_with_them_empty() {
    // Written part-way through a step, before the records and the step kept their phases: the
    // rows it carries have none, and the resumed step counts its earlier part as `other`.
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    let sets = [
        "mesh.n=6",
        "time.t_end=8.0",
        "output.checkpoint_newton_every=2",
        "solver.linear=\"direct\"",
    ];
    assert_eq!(run_scene("ellipsoid-radial-07", &out, &sets).0, Some(0));
    let mut older = checkpoint(&out);
    let earlier = older["within_step"]["wall_seconds"].as_f64().unwrap();
    older["within_step"]
        .as_object_mut()
        .unwrap()
        .remove("phase_seconds")
        .expect("the step's phases so far");
    for record in older["records"].as_array_mut().unwrap() {
        record.as_object_mut().unwrap().remove("phase_seconds");
    }
    std::fs::write(out.join("checkpoint.json"), older.to_string()).unwrap();
    let (code, stderr) = run_scene_resumed("ellipsoid-radial-07", &out, &sets);
    assert_eq!(code, Some(0), "{stderr}");
    let csv = std::fs::read_to_string(out.join("energy.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let at = |name: &str| header.iter().position(|&c| c == name).unwrap();
    let step = older["step"].as_u64().unwrap() as usize;
    for line in csv.lines().skip(1).take(step + 1) {
        let cells: Vec<&str> = line.split(',').collect();
        assert!(cells[at("krylov_seconds")].is_empty(), "{line}");
    }
    let resumed: Vec<&str> = csv.lines().nth(step + 2).unwrap().split(',').collect();
    let other: f64 = resumed[at("other_seconds")].parse().unwrap();
    assert!(
        other >= earlier - 1e-3,
        "{other} s, {earlier} s before the resume"
    );
}

/// Rewrites the checkpoint in `out` as one written before the keys on `lines` existed: the case
/// it records loses the one line that starts with each.
fn drop_from_the_checkpoints_case(out: &Path, lines: &[&str]) {
    let mut checkpoint = checkpoint(out);
    let case = checkpoint["case"].as_str().unwrap().to_string();
    let older: String = case
        .lines()
        .filter(|l| !lines.iter().any(|key| l.starts_with(key)))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_eq!(
        older.lines().count() + lines.len(),
        case.lines().count(),
        "{case}"
    );
    checkpoint["case"] = older.into();
    std::fs::write(out.join("checkpoint.json"), checkpoint.to_string()).unwrap();
}

/// Drops `line` from the case of a contact run's checkpoint, then resumes it: refused as it
/// stands, the message naming `difference`, and accepted with `former` set.
fn a_checkpoint_without(line: &str, difference: &str, former: &str) {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    let sets = [
        "mesh.n=6",
        "time.t_end=2.0",
        "output.checkpoint_every=1",
        "mechanics.contact.enabled=true",
    ];
    assert_eq!(run_scene("ellipsoid-radial-07", &out, &sets).0, Some(0));
    drop_from_the_checkpoints_case(&out, &[line]);
    let resumed = |set: Option<&str>| {
        let mut sets = vec![sets[0], sets[3], "time.t_end=3.0"];
        sets.extend(set);
        run_scene_resumed("ellipsoid-radial-07", &out, &sets)
    };
    let (code, stderr) = resumed(None);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains(difference), "{stderr}");
    let (code, stderr) = resumed(Some(former));
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stderr.contains("resuming at step"), "{stderr}");
}

#[test]
fn a_checkpoint_from_before_the_contact_law_existed_resumes_under_the_penalty() {
    // `mechanics.contact.law` came with the barrier, whose default it became later: a
    // checkpoint without the key ran under the penalty, and resuming it under the barrier would
    // change the run's physics part-way.
    a_checkpoint_without(
        "law = \"barrier\"",
        "`mechanics.contact.law` = \"penalty\" there, \"barrier\" here",
        "mechanics.contact.law=\"penalty\"",
    );
}

#[test]
fn a_checkpoint_from_before_the_mirror_key_existed_resumes_without_the_mirror() {
    // Likewise `mechanics.contact.mirror`, on by default: before the key, contact ran without it.
    a_checkpoint_without(
        "mirror = true",
        "`mechanics.contact.mirror` = false there, true here",
        "mechanics.contact.mirror=false",
    );
}

#[test]
fn a_resume_of_another_case_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    let base = [
        "run",
        &case("ellipsoid-proliferation-07"),
        "--set",
        "mesh.n=6",
        "--set",
        "time.t_end=2.0",
        "--set",
        "output.checkpoint_every=1",
    ];
    let mut a: Vec<&str> = base.to_vec();
    a.extend(["--out", out.to_str().unwrap()]);
    assert_eq!(sulcus(&a).0, Some(0));
    let mut b: Vec<&str> = base.to_vec();
    b.extend([
        "--set",
        "transport.R=0.2",
        "--resume",
        out.to_str().unwrap(),
    ]);
    let (code, stderr) = sulcus(&b);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("different case"), "{stderr}");
    // The message names the key that differs and both values.
    assert!(stderr.contains("`transport.R` = "), "{stderr}");
    assert!(stderr.contains("0.2 here"), "{stderr}");
    // A recorded case that no longer reads as one (another version's keys) is refused as such.
    let mut cp = checkpoint(&out);
    cp["case"] = "name = 3\n".into();
    std::fs::write(out.join("checkpoint.json"), cp.to_string()).unwrap();
    let (code, stderr) = sulcus(&b);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("no longer reads as a case"), "{stderr}");
}

#[test]
fn with_mechanics_off_the_cells_move_on_the_reference_mesh() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("cells");
    let (code, stderr) = run_scene(
        "ellipsoid-radial-07",
        &out,
        &["mesh.n=8", "mechanics.enabled=false", "time.t_end=5.0"],
    );
    assert_eq!(code, Some(0), "{stderr}");
    assert_complete_outputs(&out);
    let s = summary(&out);
    assert_eq!(s["newton_iterations"], 0);
    assert_eq!(s["max_displacement"], 0.0);
    assert_eq!(s["outer_area_ratio"], 1.0);
    assert!(s["c_pole"].as_f64().unwrap() > 0.5);
    assert!(s["max_f"].as_f64().unwrap() > 1.0);
}

#[test]
fn a_resume_without_a_checkpoint_is_an_input_error() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("never-ran");
    let (code, stderr) = sulcus(&[
        "run",
        &case("ellipsoid-radial-07"),
        "--resume",
        missing.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("checkpoint.json"), "{stderr}");
    assert!(!missing.exists(), "a refused resume created its folder");
}

#[test]
fn one_imperfection_seed_gives_one_run_and_another_seed_another() {
    let tmp = tempfile::tempdir().unwrap();
    let run_with = |seed: u64, dir: &str| -> serde_json::Value {
        let out = tmp.path().join(dir);
        let (code, stderr) = run_scene(
            "ellipsoid-proliferation-07",
            &out,
            &[
                "mesh.n=6",
                "time.t_end=3.0",
                &format!("growth.imperfection={{ amplitude = 0.05, seed = {seed} }}"),
            ],
        );
        assert_eq!(code, Some(0), "{stderr}");
        summary(&out)
    };
    let a = run_with(7, "a");
    let b = run_with(7, "b");
    let c = run_with(8, "c");
    assert_eq!(results(&a), results(&b));
    assert_ne!(a["u_pole"], c["u_pole"]);
}

#[test]
fn the_growth_increment_cap_cuts_steps_and_holds_every_step_below_it() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("cap");
    let (code, stderr) = run_scene(
        "ellipsoid-proliferation-07",
        &out,
        &[
            "mesh.n=6",
            "time.t_end=2.0",
            "time.max_growth_increment=0.05",
        ],
    );
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        stderr.contains("cut: growth increment Δf = "),
        "the first step (Δf = 0.1) is cut: {stderr}"
    );
    // f = 1 + 0.2 t in the cortex: no accepted step raises max f by more than the cap.
    let f: Vec<f64> = (energy_column(&out, "max_f").iter())
        .map(|v| v.parse().unwrap())
        .collect();
    assert!(f.len() > 3);
    for w in f.windows(2) {
        assert!(w[1] - w[0] <= 0.05 + 1e-9, "{} → {}", w[0], w[1]);
    }
}
