//! Malformed case files and command lines: each exits with status 2, prints one message that
//! names the file and the offending key, and leaves no output folder behind.
//! Each file in tests/bad_cases/ starts with `# expect: <text the message must contain>`.

use std::path::Path;
use std::process::Command;

fn sulcus() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sulcus"))
}

fn check_rejected(args: &[&str], out: &Path, expect: &[&str]) {
    check_rejected_with_env(args, &[], out, expect);
}

fn check_rejected_with_env(args: &[&str], env: &[(&str, &str)], out: &Path, expect: &[&str]) {
    let output = sulcus()
        .args(args)
        .envs(env.iter().copied())
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(
        output.status.code(),
        Some(2),
        "{args:?}: status {:?}, stderr: {stderr}",
        output.status
    );
    for e in expect {
        assert!(
            stderr.contains(e),
            "{args:?}: message does not name `{e}`: {stderr}"
        );
    }
    assert!(!stderr.contains("panicked"), "{args:?} panicked: {stderr}");
    assert_eq!(
        stderr
            .trim()
            .lines()
            // Mesa's Wayland client complains on headless machines when Vulkan starts.
            .filter(|l| l.starts_with("error") && !l.contains("XDG_RUNTIME_DIR"))
            .count(),
        1,
        "{args:?}: one message, got {stderr}"
    );
    assert!(!out.exists(), "{args:?}: left an output folder behind");
}

#[test]
fn every_bad_case_file_is_rejected_with_a_message_naming_the_file_and_key() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/bad_cases");
    let tmp = tempfile::tempdir().unwrap();
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    assert!(
        files.len() >= 15,
        "at least 15 kinds of malformed case files"
    );
    for file in files {
        let text = std::fs::read_to_string(&file).unwrap();
        let expect = text
            .lines()
            .next()
            .and_then(|l| l.strip_prefix("# expect: "))
            .unwrap_or_else(|| panic!("{} lacks its `# expect:` line", file.display()))
            .to_string();
        let out = tmp.path().join(file.file_stem().unwrap());
        let name = file.file_name().unwrap().to_string_lossy().into_owned();
        check_rejected(&["run", file.to_str().unwrap()], &out, &[&name, &expect]);
    }
}

#[test]
fn missing_file_bad_override_and_missing_gpu_are_input_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let quick = concat!(env!("CARGO_MANIFEST_DIR"), "/cases/quickstart.toml");
    check_rejected(
        &["run", "no/such/case.toml"],
        &out,
        &["no/such/case.toml", "cannot read"],
    );
    check_rejected(
        &["run", quick, "--set", "mesh.n"],
        &out,
        &["mesh.n", "KEY=VALUE"],
    );
    check_rejected(
        &["run", quick, "--set", "mesh.n=odd"],
        &out,
        &["quickstart.toml", "mesh.n"],
    );
    check_rejected(&["run", quick, "--set", "mesh.bogus=1"], &out, &["bogus"]);
    // No adapter matches: the message says what is missing and how to get the software one.
    check_rejected_with_env(
        &["run", quick, "--backend", "gpu"],
        &[("SULCUS_ADAPTER", "no-such-adapter")],
        &out,
        &["--backend gpu", "apt-get install mesa-vulkan-drivers"],
    );
    check_rejected(
        &["run", quick, "--set", "geometry.kind.x=1"],
        &out,
        &["geometry.kind"],
    );
}

#[test]
fn verify_refuses_a_gpu_only_study_and_an_unwritable_folder_before_running() {
    let tmp = tempfile::tempdir().unwrap();
    check_rejected(
        &["verify", "--quick", "--backend", "gpu"],
        &tmp.path().join("out"),
        &["--backend gpu"],
    );
    let file = tmp.path().join("file");
    std::fs::write(&file, "").unwrap();
    check_rejected(&["verify", "--quick"], &file.join("out"), &["--out"]);
}

#[test]
fn bad_sweeps_and_renders_are_refused_before_anything_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let quick = concat!(env!("CARGO_MANIFEST_DIR"), "/cases/quickstart.toml");
    let out = tmp.path().join("out");
    let cases = [
        (
            "no-base.toml",
            "[parameters]\n\"mesh.n\" = [4]\n".to_string(),
            "base",
        ),
        (
            "empty-list.toml",
            format!("base = \"{quick}\"\n[parameters]\n\"mesh.n\" = []\n"),
            "parameters.\"mesh.n\"",
        ),
        (
            "zip-lengths.toml",
            format!(
                "base = \"{quick}\"\ncombine = \"zip\"\n[parameters]\n\"mesh.n\" = [4, 8]\n\"time.t_end\" = [1.0]\n"
            ),
            "zip",
        ),
        (
            "bad-value.toml",
            format!("base = \"{quick}\"\n[parameters]\n\"mesh.n\" = [4, -8]\n"),
            "mesh.n",
        ),
        (
            "reference-length.toml",
            format!(
                "base = \"{quick}\"\noutputs = [\"energy\"]\n[parameters]\n\"mesh.n\" = [4, 8]\n[reference]\nenergy = [1.0]\n"
            ),
            "reference.energy",
        ),
        (
            "missing-base.toml",
            "base = \"no-such-case.toml\"\n[parameters]\n\"mesh.n\" = [4]\n".to_string(),
            "no-such-case.toml",
        ),
    ];
    for (name, text, expect) in cases {
        let path = tmp.path().join(name);
        std::fs::write(&path, text).unwrap();
        check_rejected(&["sweep", path.to_str().unwrap()], &out, &[name, expect]);
    }
    // A GPU sweep where no adapter opens: refused before any run starts (each run once failed
    // on its own and the sweep exited 1).
    let gpu_sweep = tmp.path().join("gpu-sweep.toml");
    let text = format!("base = \"{quick}\"\n[parameters]\n\"mesh.n\" = [4, 6]\n");
    std::fs::write(&gpu_sweep, text).unwrap();
    check_rejected_with_env(
        &["sweep", gpu_sweep.to_str().unwrap(), "--backend", "gpu"],
        &[("SULCUS_ADAPTER", "no-such-adapter")],
        &out,
        &["--backend gpu", "no-such-adapter"],
    );
    // `render` of a folder that holds no run, and of a step that was not saved.
    let output = sulcus().arg("render").arg(tmp.path()).output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("case.toml"), "{stderr}");
    let run = tmp.path().join("run");
    let status = sulcus()
        .args([
            "run",
            quick,
            "--set",
            "mesh.n=4",
            "--set",
            "time.t_end=1.0",
            "--out",
        ])
        .arg(&run)
        .output()
        .unwrap()
        .status;
    assert!(status.success());
    let output = sulcus()
        .args(["render", "--step", "77"])
        .arg(&run)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("--step 77") && stderr.contains("saved steps: 0"),
        "{stderr}"
    );
}
