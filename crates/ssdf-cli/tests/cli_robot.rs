//! End-to-end tests of `ssdf robot ...`: the JSON contracts and the error behaviour on bad input
//! (one clear line on stderr, non-zero exit, no panic).

/// Prints a skip reason straight to stderr (bypassing the test harness's output capture, so it
/// shows in CI logs).
macro_rules! skip_note {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}

use std::path::PathBuf;
use std::process::{Command, Output};

fn ssdf(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ssdf")).args(args).output().expect("run ssdf")
}

fn json(out: &Output) -> serde_json::Value {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("stdout is JSON")
}

fn assert_clean_error(out: &Output, needle: &str) {
    assert!(!out.status.success(), "expected failure");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "panic: {err}");
    assert!(err.starts_with("error"), "stderr: {err}");
    assert!(err.contains(needle), "stderr '{err}' lacks '{needle}'");
}

fn shared_fetch() -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/robots/fetch/fetch.urdf");
    if p.is_file() {
        Some(p)
    } else {
        skip_note!("SKIP: ../shared/robots/fetch/fetch.urdf absent (the project's shared data folder)");
        None
    }
}

const TUCK: &str = "0.1,1.32,1.4,-0.2,1.72,0,1.66,0";
const ARM: &str = "torso_lift_joint,shoulder_pan_joint,shoulder_lift_joint,upperarm_roll_joint,elbow_flex_joint,forearm_roll_joint,wrist_flex_joint,wrist_roll_joint";

#[test]
fn info_json_describes_builtin_fetch() {
    let v = json(&ssdf(&["robot", "info", "--json"]));
    assert_eq!(v["dof"], 8);
    assert_eq!(v["planning_group"][0], "torso_lift_joint");
    assert_eq!(v["distance_links"].as_array().unwrap().len(), 11);
    let shoulder = v["joints"].as_array().unwrap().iter().find(|j| j["name"] == "shoulder_pan_joint").unwrap();
    assert_eq!(shoulder["type"], "revolute");
    assert_eq!(shoulder["limits"]["upper"], 1.6056);
}

#[test]
fn fk_json_matches_reference_point() {
    let v = json(&ssdf(&["robot", "fk", "--q", TUCK, "--json"]));
    let g = &v["links"]["gripper_link"];
    let t: Vec<f64> = g["translation"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    // shared/reference/fetch.md: tuck puts gripper_link at (0.050, -0.128, 0.837).
    for (a, b) in t.iter().zip([0.050, -0.128, 0.837]) {
        assert!((a - b).abs() < 5e-4, "{t:?}");
    }
    let r: Vec<f64> = g["rotation_xyzw"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert!((r.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-9);
    assert_eq!(v["links"]["base_link"]["translation"], serde_json::json!([0.0, 0.0, 0.0]));
}

#[test]
fn distance_json_has_one_row_per_point() {
    let dir = std::env::temp_dir().join(format!("ssdf-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let pts = dir.join("pts.json");
    // The gripper_link origin at tuck, and a far point.
    std::fs::write(&pts, "[[0.050, -0.128, 0.837], [5, 5, 5]]").unwrap();
    let v = json(&ssdf(&["robot", "distance", "--q", TUCK, "--points", pts.to_str().unwrap(), "--json"]));
    let links = v["links"].as_array().unwrap();
    assert_eq!(links.len(), 11);
    let d = v["distances"].as_array().unwrap();
    assert_eq!(d.len(), 2);
    let gi = links.iter().position(|l| l == "gripper_link").unwrap();
    // gripper_link spheres: nearest centre (-0.07, ±0.02, 0) r 0.05 → distance √(0.07²+0.02²) − 0.05.
    let want = (0.07f64.powi(2) + 0.02f64.powi(2)).sqrt() - 0.05;
    assert!((d[0][gi].as_f64().unwrap() - want).abs() < 1e-3, "{}", d[0][gi]);
    assert!(d[1].as_array().unwrap().iter().all(|x| x.as_f64().unwrap() > 5.0));

    std::fs::write(&pts, "[[1, 2]]").unwrap();
    assert_clean_error(&ssdf(&["robot", "distance", "--q", TUCK, "--points", pts.to_str().unwrap(), "--json"]), "3");
    std::fs::write(&pts, "{not json").unwrap();
    assert_clean_error(
        &ssdf(&["robot", "distance", "--q", TUCK, "--points", pts.to_str().unwrap(), "--json"]),
        "pts.json",
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_inputs_fail_cleanly() {
    assert_clean_error(&ssdf(&["robot", "fk", "--q", "1,2", "--json"]), "8 joints");
    assert_clean_error(
        &ssdf(&["robot", "fk", "--q", "0.1,1.32,nan,-0.2,1.72,0,1.66,0", "--json"]),
        "shoulder_lift_joint",
    );
    assert_clean_error(&ssdf(&["robot", "fk", "--q", "0.1,1.32,abc,-0.2,1.72,0,1.66,0"]), "'abc'");
    assert_clean_error(&ssdf(&["robot", "fk", "--q", "0.9,1.32,1.4,-0.2,1.72,0,1.66,0"]), "outside its limits");
    assert_clean_error(&ssdf(&["robot", "info", "--urdf", "/nonexistent/robot.urdf"]), "/nonexistent/robot.urdf");
    let dir = std::env::temp_dir().join(format!("ssdf-cli-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let trunc = dir.join("trunc.urdf");
    std::fs::write(&trunc, "<robot name=\"x\"><link name=\"a\"><collision><geometry><box size=\"1 1").unwrap();
    assert_clean_error(&ssdf(&["robot", "info", "--urdf", trunc.to_str().unwrap()]), "trunc.urdf");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn shared_fetch_urdf_with_group_override() {
    let Some(urdf) = shared_fetch() else { return };
    let root = urdf.parent().unwrap().to_str().unwrap().to_string();
    let u = urdf.to_str().unwrap();
    let v = json(&ssdf(&["robot", "info", "--urdf", u, "--package-root", &root, "--json"]));
    assert_eq!(v["dof"], 15, "default group: every non-fixed joint");
    let q = "0.1229,-0.1563,-0.4243,3.1416,-2.2448,-0.1064,1.8194,3.1176";
    let v = json(&ssdf(&["robot", "fk", "--urdf", u, "--package-root", &root, "--group", ARM, "--q", q, "--json"]));
    let t: Vec<f64> =
        v["links"]["wrist_roll_link"]["translation"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    for (a, b) in t.iter().zip([0.5249, -0.0631, 0.7424]) {
        assert!((a - b).abs() < 1e-4, "{t:?}");
    }
    assert_clean_error(&ssdf(&["robot", "info", "--urdf", u, "--group", "torso_lift_joint,nope_joint"]), "nope_joint");
    // A URDF whose mesh is missing.
    let dir = std::env::temp_dir().join(format!("ssdf-cli-mesh-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(&urdf).unwrap().replace("wrist_roll_link_collision.STL", "missing.STL");
    let bad = dir.join("fetch_missing.urdf");
    std::fs::write(&bad, text).unwrap();
    assert_clean_error(
        &ssdf(&["robot", "info", "--urdf", bad.to_str().unwrap(), "--package-root", &root]),
        "missing.STL",
    );
    std::fs::remove_dir_all(&dir).ok();
}
