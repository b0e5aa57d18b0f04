//! Inputs that once crashed, hung or misled the CLI: each must give a clear error naming the
//! input (or the documented "no valid result" exit status 3), never a panic.

use std::io::Read;
use std::process::{Command, Stdio};

mod common;
use common::{fails_with, ok, ssdf};

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ssdf-cli-robust-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A reader that closes the pipe early (`| head`): the command stops quietly (status 141, as
/// if by SIGPIPE), with no "panicked" message.
#[test]
fn a_closed_pipe_ends_the_command_quietly() {
    let dir = temp_dir("pipe");
    // 20,000 points × 11 links of μ, σ and ∂μ/∂q: megabytes of JSON, far more than a pipe holds.
    let pts: Vec<[f64; 3]> = (0..20_000).map(|i| [0.5 + 1e-5 * i as f64, 0.0, 0.8]).collect();
    let pf = dir.join("pts.json");
    std::fs::write(&pf, serde_json::to_string(&pts).unwrap()).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_ssdf"))
        .args(["model", "query", "--q", "0.1,1.32,1.4,-0.2,1.72,0,1.66,0", "--points", pf.to_str().unwrap(), "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = [0u8; 16];
    child.stdout.as_mut().unwrap().read_exact(&mut first).unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked") && !err.contains("Broken pipe"), "stderr: {err}");
    assert_eq!(out.status.code(), Some(141), "stderr: {err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// `ssdf risk` checks a path against the problem: its joint names and every waypoint's limits
/// (a continuous joint at 1000 rad once made `densify` run out of memory).
#[test]
fn risk_refuses_foreign_or_out_of_limit_paths() {
    let dir = temp_dir("risk");
    let p = dir.join("p.json");
    let ps = p.to_str().unwrap();
    ok(&ssdf(&["scene", "generate", "--seed", "3", "--out", ps]));
    let problem: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    let start = problem["start"].clone();
    let names = ["torso_lift_joint", "shoulder_pan_joint", "shoulder_lift_joint", "upperarm_roll_joint"];
    let write_path = |name: &str, joint_names: serde_json::Value, waypoints: serde_json::Value| {
        let f = dir.join(name);
        let v = serde_json::json!({"joint_names": joint_names, "waypoints": waypoints});
        std::fs::write(&f, v.to_string()).unwrap();
        f
    };
    let foreign = write_path("foreign.json", serde_json::json!(names), serde_json::json!([start.clone()]));
    fails_with(&ssdf(&["risk", "--problem", ps, "--path", foreign.to_str().unwrap()]), "joint_names");
    for (i, bad) in [1000.0, 1e300].into_iter().enumerate() {
        let mut far = start.clone();
        far[3] = serde_json::json!(bad); // upperarm_roll_joint: continuous
        let f = write_path(&format!("far{i}.json"), serde_json::Value::Null, serde_json::json!([start.clone(), far]));
        fails_with(&ssdf(&["risk", "--problem", ps, "--path", f.to_str().unwrap()]), "upperarm_roll_joint");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Numeric options outside a sane range are refused with the option's name, before any work.
#[test]
fn absurd_numbers_are_refused_by_name() {
    let dir = temp_dir("numbers");
    let d = dir.join("d");
    fails_with(&ssdf(&["dataset", "--configs", "18446744073709551615", "--out", d.to_str().unwrap()]), "n_configs");
    assert!(!d.exists());
    let g = dir.join("g.json");
    fails_with(
        &ssdf(&["scene", "generate", "--seed", "0", "--overshoot=-1", "--out", g.to_str().unwrap()]),
        "--overshoot",
    );
    fails_with(
        &ssdf(&["scene", "generate", "--seed", "0", "--sigma", "1e300", "--out", g.to_str().unwrap()]),
        "--sigma",
    );
    assert!(!g.exists());
    std::fs::remove_dir_all(&dir).ok();
}

/// `scene check` with the start in collision (a sensed sphere inside the base) says so, names
/// the contact and exits with status 3 (no valid result); `plan` reports such a start as above
/// its budget before planning and exits 3 with the path file written; a far outlier sphere (the
/// collision grid must stay bounded) changes nothing.
#[test]
fn invalid_or_risky_endpoints_exit_with_no_result() {
    let dir = temp_dir("endpoints");
    let p = dir.join("p.json");
    ok(&ssdf(&["scene", "generate", "--seed", "3", "--out", p.to_str().unwrap()]));
    let mut problem: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    let spheres = problem["sensed_spheres"].as_array_mut().unwrap();
    spheres.push(serde_json::json!({"centre": [200.0, 200.0, 200.0], "radius_m": 0.02, "object": "outlier"}));
    // 1 cm in front of the base's front spheres, below the table: a start risk far above 0.1.
    spheres.push(serde_json::json!({"centre": [0.3227, 0.0, 0.16], "radius_m": 0.02, "object": "wall"}));
    let risky = dir.join("risky.json");
    std::fs::write(&risky, problem.to_string()).unwrap();
    let out_path = dir.join("path.json");
    let out =
        ssdf(&["plan", "--problem", risky.to_str().unwrap(), "--model", "oracle", "--out", out_path.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(3), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out_path).unwrap()).unwrap();
    assert_eq!(v["failure"], "start_above_budget", "{v}");
    assert!(v["start_bound"].as_f64().unwrap() > 0.1);
    // Inside the base: the start is in collision.
    let spheres = problem["sensed_spheres"].as_array_mut().unwrap();
    spheres.push(serde_json::json!({"centre": [0.1, 0.0, 0.3], "radius_m": 0.02, "object": "inside"}));
    let bad = dir.join("bad.json");
    std::fs::write(&bad, problem.to_string()).unwrap();
    let out = ssdf(&["scene", "check", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(3));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("start in collision") && !err.contains("panicked"), "stderr: {err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Generated problem 5025, the 0 % baseline: its shortcut once kept a re-interpolated piece of
/// its last segment that went 3e-5 m into the noise-free can, and `plan` called it solved. Every
/// state `ssdf risk` checks must now be clear of the noise-free obstacles.
#[test]
fn a_solved_baseline_path_is_valid_at_every_checked_state() {
    let dir = temp_dir("shortcut");
    let (p, path) = (dir.join("p.json"), dir.join("path.json"));
    let (ps, paths) = (p.to_str().unwrap(), path.to_str().unwrap());
    ok(&ssdf(&["scene", "generate", "--seed", "5025", "--out", ps]));
    ok(&ssdf(&["plan", "--problem", ps, "--method", "inflated", "--inflation", "0", "--out", paths]));
    let v: serde_json::Value =
        serde_json::from_str(&ok(&ssdf(&["risk", "--problem", ps, "--path", paths, "--samples", "200", "--json"])))
            .unwrap();
    assert_eq!(v["deterministic_collision"], false, "{v}");
    std::fs::remove_dir_all(&dir).ok();
}

/// A figure written into a folder that does not exist: the folder's own error, not the image
/// encoder's debug text (`ImageError(IoError(Os { … }))`), and no temporary file left.
#[test]
fn a_figure_into_a_missing_folder_names_it() {
    let dir = temp_dir("render");
    let p = dir.join("p.json");
    ok(&ssdf(&["scene", "generate", "--seed", "3", "--out", p.to_str().unwrap()]));
    let png = dir.join("missing").join("x.png");
    let out = ssdf(&["scene", "render", p.to_str().unwrap(), "--out", png.to_str().unwrap()]);
    fails_with(&out, "No such file or directory");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("ImageError") && !err.contains("Os {"), "{err}");
    let left: Vec<_> = std::fs::read_dir(&dir).unwrap().filter_map(|e| e.ok()).map(|e| e.file_name()).collect();
    assert_eq!(left.len(), 1, "{left:?}");
    std::fs::remove_dir_all(&dir).ok();
}

/// An existing folder given as an output file is refused before any work, naming the option.
#[test]
fn a_folder_as_an_output_file_is_refused_first() {
    let dir = temp_dir("outdir");
    let p = dir.join("p.json");
    ok(&ssdf(&["scene", "generate", "--seed", "3", "--out", p.to_str().unwrap()]));
    let (ps, ds) = (p.to_str().unwrap(), dir.to_str().unwrap());
    fails_with(&ssdf(&["plan", "--problem", ps, "--out", ds]), "is a folder");
    fails_with(&ssdf(&["scene", "render", ps, "--out", ds]), "is a folder");
    fails_with(&ssdf(&["scene", "sample-cloud", ps, "--out", ds]), "is a folder");
    std::fs::remove_dir_all(&dir).ok();
}
