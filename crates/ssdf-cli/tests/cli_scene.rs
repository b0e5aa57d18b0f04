//! End-to-end tests of `ssdf scene ...`: generate → check → render, MotionBenchMaker import
//! (needs `../shared`; skipped with a printed reason when absent), and clean errors.

use std::io::Write as _;
use std::path::PathBuf;

mod common;
use common::{fails_with, ok, ran, ssdf};

#[test]
fn generate_check_render() {
    let dir = std::env::temp_dir().join(format!("ssdf-cli-scene-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let set = dir.join("set");
    ok(&ssdf(&["scene", "generate", "--seed", "10", "--count", "3", "--out", set.to_str().unwrap()]));
    for s in 10..13 {
        assert!(set.join(format!("problem_{s:04}.json")).is_file());
    }
    let f = set.join("problem_0011.json");
    let v: serde_json::Value =
        serde_json::from_str(&ok(&ssdf(&["scene", "check", f.to_str().unwrap(), "--json"]))).unwrap();
    assert_eq!(v["start_valid"], true);
    assert_eq!(v["goal_valid"], true);
    assert!(v["sensed_spheres"].as_u64().unwrap() > 300);
    assert!(v["goal_clearance_true_m"].as_f64().unwrap() > 0.0);
    let png = dir.join("p.png");
    ok(&ssdf(&["scene", "render", f.to_str().unwrap(), "--out", png.to_str().unwrap()]));
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    assert!(bytes.len() > 20_000);

    // A start moved into the table is reported, not fatal.
    let mut p: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&f).unwrap()).unwrap();
    p["start"] = serde_json::json!([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let moved = dir.join("moved.json");
    std::fs::write(&moved, serde_json::to_string(&p).unwrap()).unwrap();
    let (code, text) = ran(&ssdf(&["scene", "check", moved.to_str().unwrap(), "--json"]));
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    // Exit 3 (no valid result) exactly when an endpoint is in collision.
    let valid = v["start_valid"].as_bool().unwrap() && v["goal_valid"].as_bool().unwrap();
    assert_eq!(code, if valid { 0 } else { 3 });

    // Bad input: malformed JSON, negative dimension, wrong dof.
    let bad = dir.join("bad.json");
    std::fs::write(&bad, "{\"format\": \"ssdf-problem\", ").unwrap();
    fails_with(&ssdf(&["scene", "check", bad.to_str().unwrap()]), "bad.json");
    let mut p2 = p.clone();
    p2["noise_free"][0]["shape"]["size_m"][2] = serde_json::json!(-0.04);
    std::fs::write(&bad, serde_json::to_string(&p2).unwrap()).unwrap();
    fails_with(&ssdf(&["scene", "check", bad.to_str().unwrap()]), "size_m.z");
    let mut p3 = p.clone();
    p3["goal"] = serde_json::json!([0.1, 0.2]);
    std::fs::write(&bad, serde_json::to_string(&p3).unwrap()).unwrap();
    fails_with(&ssdf(&["scene", "check", bad.to_str().unwrap()]), "goal");
    fails_with(
        &ssdf(&["scene", "render", bad.to_str().unwrap(), "--out", dir.join("x.png").to_str().unwrap()]),
        "goal",
    );
    assert!(!dir.join("x.png").exists());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn from_mbm_imports_real_problems() {
    let shared = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/benchmarks/motionbenchmaker-fetch/table_pick_fetch");
    if !shared.is_dir() {
        let _ = writeln!(
            std::io::stderr(),
            "SKIP from_mbm_imports_real_problems: ../shared (MotionBenchMaker problems) is absent"
        );
        return;
    }
    let dir = std::env::temp_dir().join(format!("ssdf-cli-mbm-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("p.json");
    let scene = shared.join("scene0002.yaml");
    let request = shared.join("request0002.yaml");
    ok(&ssdf(&[
        "scene",
        "from-mbm",
        "--scene",
        scene.to_str().unwrap(),
        "--request",
        request.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]));
    let (code, text) = ran(&ssdf(&["scene", "check", out.to_str().unwrap(), "--json"]));
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(code, if v["start_valid"] == true && v["goal_valid"] == true { 0 } else { 3 });
    assert!(v["sensed_spheres"].as_u64().unwrap() > 300);
    let p: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    // The tuck start, in arm_with_torso order, by joint name from the request.
    assert_eq!(p["start"], serde_json::json!([0.1, 1.32, 1.4, -0.2, 1.72, 0.0, 1.66, 0.0]));
    let bad = dir.join("bad.yaml");
    std::fs::write(&bad, "world:\n  collision_objects:\n    - id: A\n      primitives:\n        - type: cylinder\n          dimensions: [0.1]\n      primitive_poses:\n        - position: [0, 0, 0]\n          orientation: [0, 0, 0, 1]\n").unwrap();
    fails_with(
        &ssdf(&[
            "scene",
            "from-mbm",
            "--scene",
            bad.to_str().unwrap(),
            "--request",
            request.to_str().unwrap(),
            "--out",
            dir.join("o.json").to_str().unwrap(),
        ]),
        "dimensions",
    );
    assert!(!dir.join("o.json").exists());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bench_writes_its_outputs() {
    let dir = std::env::temp_dir().join(format!("ssdf-cli-bench-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    ok(&ssdf(&[
        "bench",
        "--set",
        "paper",
        "--count",
        "1",
        "--samples",
        "500",
        "--no-proposed",
        "--out",
        dir.to_str().unwrap(),
    ]));
    let csv = std::fs::read_to_string(dir.join("raw.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 4, "{csv}");
    assert!(csv.lines().nth(1).unwrap().starts_with("tabletop-0000,inflated_0,"));
    let md = std::fs::read_to_string(dir.join("summary.md")).unwrap();
    assert!(md.contains("| inflated_60 |") && md.contains("0.60 ± 0.33"));
    for f in ["risk_cdf.png", "calibration.png"] {
        assert!(std::fs::metadata(dir.join(f)).unwrap().len() > 5000, "{f}");
    }
    fails_with(&ssdf(&["bench", "--count", "0", "--out", dir.to_str().unwrap()]), "--count");
    // A bad planner override is refused before anything is written.
    let bad = dir.with_extension("bad");
    std::fs::remove_dir_all(&bad).ok();
    fails_with(
        &ssdf(&["bench", "--count", "1", "--spacing=-1", "--out", bad.to_str().unwrap()]),
        "waypoint_spacing_rad",
    );
    assert!(!bad.exists(), "no output folder for refused settings");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bench_reads_a_folder_of_problems() {
    let dir = std::env::temp_dir().join(format!("ssdf-cli-bench-dir-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let set = dir.join("set");
    ok(&ssdf(&["scene", "generate", "--seed", "7", "--count", "2", "--out", set.to_str().unwrap()]));
    std::fs::write(set.join("notes.txt"), "not a problem").unwrap();
    let name = |f: &str| -> String {
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(set.join(f)).unwrap()).unwrap();
        v["name"].as_str().unwrap().to_string()
    };
    let rows = |out: &std::path::Path| -> Vec<Vec<String>> {
        std::fs::read_to_string(out.join("raw.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(str::to_string).collect())
            .collect()
    };
    let bench = |extra: &[&str], out: &std::path::Path| {
        let mut args = vec!["bench", "--no-proposed", "--samples", "300"];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--out", out.to_str().unwrap()]);
        ssdf(&args)
    };
    // Every *.json in name order (the .txt is not a problem), from --first on.
    let all = dir.join("all");
    ok(&bench(&["--set", "dir", "--problems", set.to_str().unwrap()], &all));
    let r = rows(&all);
    assert_eq!(r.len(), 2 * 4, "two problems × four baselines");
    assert_eq!(r[0][0], name("problem_0007.json"));
    assert_eq!(r[4][0], name("problem_0008.json"));
    let second = dir.join("second");
    ok(&bench(&["--set", "dir", "--problems", set.to_str().unwrap(), "--first", "1"], &second));
    assert_eq!(rows(&second).iter().map(|r| r[0].clone()).collect::<Vec<_>>(), vec![name("problem_0008.json"); 4]);
    // `--set paper --first 8` generates the same problem in process: the same baseline paths.
    let gen = dir.join("gen");
    ok(&bench(&["--set", "paper", "--first", "8", "--count", "1"], &gen));
    let (a, b) = (rows(&gen), rows(&second));
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x[..6], y[..6], "problem, method, status, success, tip and joint path length");
    }
    // Bad input: a clear error naming it, nothing written.
    let out = dir.join("refused");
    fails_with(&bench(&["--set", "dir", "--problems", dir.join("none").to_str().unwrap()], &out), "none");
    fails_with(&bench(&["--set", "dir"], &out), "--problems");
    fails_with(&bench(&["--set", "paper", "--problems", set.to_str().unwrap()], &out), "--set dir");
    fails_with(&bench(&["--set", "dir", "--problems", set.to_str().unwrap(), "--first", "2"], &out), "--first 2");
    let bad = dir.join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::write(bad.join("broken.json"), "{\"format\": ").unwrap();
    fails_with(&bench(&["--set", "dir", "--problems", bad.to_str().unwrap()], &out), "broken.json");
    let mut p: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(set.join("problem_0007.json")).unwrap()).unwrap();
    p["robot"] = serde_json::json!({"kind": "urdf", "path": "/nowhere/robot.urdf"});
    std::fs::write(bad.join("broken.json"), serde_json::to_string(&p).unwrap()).unwrap();
    fails_with(&bench(&["--set", "dir", "--problems", bad.to_str().unwrap()], &out), "built-in Fetch");
    assert!(!out.exists(), "no output folder for refused input");
    std::fs::remove_dir_all(&dir).ok();
}
