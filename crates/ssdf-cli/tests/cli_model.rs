//! End-to-end: `ssdf dataset` → `ssdf train` → `ssdf model query|eval` on a tiny set, the JSON
//! contract of `model query`, and clean errors for corrupt or mismatched inputs.

use std::path::Path;

mod common;
use common::{fails_with, ok, ssdf};

#[test]
fn dataset_train_query_eval_pipeline() {
    let dir = std::env::temp_dir().join(format!("ssdf-cli-model-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let d = dir.join("data");
    let m = dir.join("model");
    let (ds, ms) = (d.to_str().unwrap(), m.to_str().unwrap());
    ok(&ssdf(&["dataset", "--configs", "12", "--random", "40", "--near", "2", "--inside", "2", "--out", ds]));
    assert!(d.join("dataset.ssdfd").is_file() && d.join("dataset.json").is_file());
    ok(&ssdf(&["train", "--data", ds, "--out", ms, "--epochs", "2", "--lr", "1e-3"]));
    for f in ["model.safetensors", "config.json", "optimizer.safetensors", "train_log.json", "loss.png"] {
        assert!(m.join(f).is_file(), "{f} missing");
    }
    // A second run into the same folder needs --resume.
    fails_with(&ssdf(&["train", "--data", ds, "--out", ms, "--epochs", "2"]), "--resume");
    ok(&ssdf(&["train", "--data", ds, "--out", ms, "--epochs", "3", "--resume"]));
    // Fine-tuning from another model's weights: the first epoch starts from its loss level.
    let m2 = dir.join("model2");
    ok(&ssdf(&["train", "--data", ds, "--out", m2.to_str().unwrap(), "--epochs", "1", "--init-from", ms]));
    let log1: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(m.join("train_log.json")).unwrap()).unwrap();
    let log2: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(m2.join("train_log.json")).unwrap()).unwrap();
    assert!(log2[0]["val_loss"].as_f64().unwrap() < log1[0]["val_loss"].as_f64().unwrap());
    // A save interrupted between its files (other weights under this config.json): refused on
    // load and on resume, naming the file, instead of a silent mix of two epochs.
    let mixed = dir.join("mixed");
    std::fs::create_dir_all(&mixed).unwrap();
    for f in ["config.json", "optimizer.safetensors", "train_log.json"] {
        std::fs::copy(m.join(f), mixed.join(f)).unwrap();
    }
    std::fs::copy(m2.join("model.safetensors"), mixed.join("model.safetensors")).unwrap();
    let pts0 = dir.join("pts0.json");
    std::fs::write(&pts0, "[[0.6, 0.0, 0.8]]").unwrap();
    let (mx, p0) = (mixed.to_str().unwrap(), pts0.to_str().unwrap());
    let q0 = "0.1,1.32,1.4,-0.2,1.72,0,1.66,0";
    fails_with(&ssdf(&["model", "query", "--model", mx, "--q", q0, "--points", p0]), "does not match config.json");
    fails_with(&ssdf(&["train", "--data", ds, "--out", mx, "--epochs", "4", "--resume"]), "does not match config.json");
    // A diverging run (absurd learning rate) stops at the first non-finite loss and writes
    // nothing.
    let nan = dir.join("nan");
    fails_with(
        &ssdf(&["train", "--data", ds, "--out", nan.to_str().unwrap(), "--epochs", "3", "--lr", "1e30"]),
        "not finite",
    );
    assert!(!nan.join("model.safetensors").exists());
    // The far-field loss weight is recorded in config.json; a non-positive one is refused
    // before anything is written.
    let m3 = dir.join("model3");
    let m3s = m3.to_str().unwrap();
    fails_with(&ssdf(&["train", "--data", ds, "--out", m3s, "--epochs", "1", "--far-weight", "0"]), "far weight");
    assert!(!m3.join("model.safetensors").exists());
    let args = ["train", "--data", ds, "--out", m3s, "--epochs", "1", "--far-weight", "0.5", "--far-distance", "0.1"];
    ok(&ssdf(&args));
    let c: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(m3.join("config.json")).unwrap()).unwrap();
    assert_eq!(c["training"]["far_loss"]["distance_m"].as_f64().unwrap() as f32, 0.1);
    assert_eq!(c["training"]["far_loss"]["weight"].as_f64().unwrap() as f32, 0.5);

    let pts = dir.join("pts.json");
    std::fs::write(&pts, "[[0.6, 0.0, 0.8], [0.1, 0.2, 1.0]]").unwrap();
    let q = "0.1,1.32,1.4,-0.2,1.72,0,1.66,0";
    let v: serde_json::Value = serde_json::from_str(&ok(&ssdf(&[
        "model",
        "query",
        "--model",
        ms,
        "--q",
        q,
        "--points",
        pts.to_str().unwrap(),
        "--json",
    ])))
    .unwrap();
    assert_eq!(v["links"].as_array().unwrap().len(), 11);
    assert_eq!(v["mean"].as_array().unwrap().len(), 2);
    assert_eq!(v["std"][1].as_array().unwrap().len(), 11);
    assert_eq!(v["dmean_dq"][0][3].as_array().unwrap().len(), 8);
    assert!(v["std"][0].as_array().unwrap().iter().all(|s| s.as_f64().unwrap() > 0.0));

    // `ssdf plan` on a generated problem: the path-file contract, both methods.
    let prob = dir.join("p.json");
    ok(&ssdf(&["scene", "generate", "--seed", "4", "--out", prob.to_str().unwrap()]));
    let path = dir.join("path.json");
    // The 3-epoch model's recorded validation error is far above what planning accepts: refused,
    // naming the model and its error; `--allow-inaccurate-model` plans with a warning.
    let (ps, paths) = (prob.to_str().unwrap(), path.to_str().unwrap());
    fails_with(&ssdf(&["plan", "--problem", ps, "--model", ms, "--out", paths]), "validation error");
    for method in [vec!["--method", "inflated", "--inflation", "0"], vec!["--model", ms, "--allow-inaccurate-model"]] {
        let mut args = vec!["plan", "--problem", ps, "--out", paths, "--json"];
        args.extend(method.iter().copied());
        let out = ssdf(&args);
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("the path file on stdout");
        // Exit 0 exactly when solved, 3 (no valid result) otherwise.
        let code = out.status.code();
        assert_eq!(code, Some(if v["status"] == "solved" { 0 } else { 3 }), "{v:?}");
        for key in ["joint_names", "waypoints", "risk_bound", "waypoint_risk", "candidate", "status", "timings_s"] {
            assert!(v.get(key).is_some(), "path file lacks '{key}'");
        }
        let status = v["status"].as_str().unwrap();
        assert!(
            ["solved", "no_solution", "timeout", "invalid_endpoints", "infeasible", "goal_not_reached"]
                .contains(&status),
            "{status}"
        );
        if method[0] == "--method" {
            assert_eq!(status, "solved");
            assert!(v["risk_bound"].is_null());
            let w = v["waypoints"].as_array().unwrap();
            assert_eq!(w.first().unwrap(), &v["candidate"][0]);
        } else {
            let r: f64 = v["waypoint_risk"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).sum();
            assert!((r - v["risk_bound"].as_f64().unwrap()).abs() < 1e-9);
            assert!(v["risk_bound"].as_f64().unwrap() <= 0.1 + 1e-9);
            // Why it stopped: null exactly when solved; one reason per failed attempt (no
            // candidate at all: RRT-Connect's status, no attempts recorded).
            if v["attempts"].is_null() {
                assert!(["no_solution", "timeout", "invalid_endpoints"].contains(&status), "{status}");
                continue;
            }
            let attempts = v["attempts"].as_u64().expect("attempts") as usize;
            let failures = v["attempt_failures"].as_array().expect("attempt_failures");
            assert!(attempts >= 1 && failures.len() <= attempts, "{attempts} attempts, {failures:?}");
            let reasons = [
                "budget_spent",
                "step_infeasible",
                "retries_exhausted",
                "start_unreachable",
                "step_limit",
                "start_above_budget",
                "goal_above_budget",
            ];
            assert!(failures.iter().all(|f| reasons.contains(&f.as_str().unwrap())), "{failures:?}");
            if status == "solved" {
                assert!(v["failure"].is_null());
                assert_eq!(failures.len(), attempts - 1);
            } else {
                assert!(reasons.contains(&v["failure"].as_str().expect("an unsolved plan names its reason")));
            }
        }
    }
    fails_with(
        &ssdf(&["plan", "--problem", prob.to_str().unwrap(), "--out", path.to_str().unwrap(), "--risk", "1.5"]),
        "--risk",
    );
    for (flag, field) in [
        ("--spacing=0", "waypoint_spacing_rad"),
        ("--spacing=1e-9", "waypoint_spacing_rad"),
        ("--trust-region=-0.1", "trust_region"),
        ("--risk-weight=NaN", "risk_weight"),
        ("--candidates=0", "--candidates"),
        ("--approach=-0.1", "--approach"),
    ] {
        let _ = std::fs::remove_file(&path);
        fails_with(&ssdf(&["plan", "--problem", prob.to_str().unwrap(), "--out", path.to_str().unwrap(), flag]), field);
        assert!(!path.exists(), "no path file after a bad {flag}");
    }

    let out = dir.join("eval");
    ok(&ssdf(&["model", "eval", "--model", ms, "--paths", "4", "--waypoints", "20", "--out", out.to_str().unwrap()]));
    assert!(out.join("eval.json").is_file() && out.join("eval.png").is_file());

    // Errors: an unknown --near-link name (refused, no folder left behind), corrupt dataset,
    // corrupt weights, wrong robot.
    let nd = dir.join("no-data");
    fails_with(
        &ssdf(&["dataset", "--configs", "2", "--near-link", "no_such_link=3", "--out", nd.to_str().unwrap()]),
        "no_such_link",
    );
    assert!(!nd.exists(), "a refused dataset request left {}", nd.display());
    let bad = dir.join("bad.ssdfd");
    std::fs::write(&bad, b"SSDFDATA garbage").unwrap();
    fails_with(
        &ssdf(&["train", "--data", bad.to_str().unwrap(), "--out", dir.join("m2").to_str().unwrap()]),
        "bad.ssdfd",
    );
    fails_with(
        &ssdf(&[
            "model",
            "query",
            "--model",
            ms,
            "--group",
            "shoulder_pan_joint,shoulder_lift_joint",
            "--q",
            "0,0",
            "--points",
            pts.to_str().unwrap(),
        ]),
        "trained for robot",
    );
    // A NaN in the weights (the first value of the data block, after the 8-byte header length
    // and the JSON header): refused on load, naming the tensor (in a folder without recorded
    // checkpoint hashes, which would refuse any edited file first).
    let mut c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(m.join("config.json")).unwrap()).unwrap();
    c.as_object_mut().unwrap().remove("checkpoint");
    std::fs::write(m.join("config.json"), c.to_string()).unwrap();
    let mut w = std::fs::read(m.join("model.safetensors")).unwrap();
    let data_at = 8 + u64::from_le_bytes(w[..8].try_into().unwrap()) as usize;
    w[data_at..data_at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(m.join("model.safetensors"), &w).unwrap();
    fails_with(&ssdf(&["model", "query", "--model", ms, "--q", q, "--points", pts.to_str().unwrap()]), "non-finite");
    std::fs::write(m.join("model.safetensors"), b"not weights").unwrap();
    fails_with(
        &ssdf(&["model", "query", "--model", ms, "--q", q, "--points", pts.to_str().unwrap()]),
        "model.safetensors",
    );
    let partial = std::fs::read_dir(&m)
        .unwrap()
        .filter_map(|e| e.ok())
        .any(|e| e.file_name().to_string_lossy().ends_with(".partial"));
    assert!(!partial, "a temporary file was left in {}", m.display());
    std::fs::remove_dir_all(&dir).ok();
}

/// Reads the configuration of each configuration block of a dataset file (format: module docs of
/// `ssdf_model::dataset`), independently of the library's reader.
fn dataset_configurations(path: &Path) -> Vec<Vec<f32>> {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[..8], b"SSDFDATA");
    let hlen = u64::from_le_bytes(bytes[12..20].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[20..20 + hlen]).unwrap();
    let w = header["row_floats"].as_u64().unwrap() as usize;
    let n = header["joint_names"].as_array().unwrap().len();
    let f = |i: usize| f32::from_le_bytes(bytes[20 + hlen + 4 * i..20 + hlen + 4 * i + 4].try_into().unwrap());
    let mut row = 0;
    let mut out = Vec::new();
    for c in header["rows_per_config"].as_array().unwrap() {
        out.push((0..n).map(|j| f(row * w + j)).collect());
        row += c.as_u64().unwrap() as usize;
    }
    out
}

#[test]
fn dataset_focus_configurations_from_path_files() {
    let dir = std::env::temp_dir().join(format!("ssdf-cli-focus-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    // The planning group's joint names, from the robot's own description.
    let info: serde_json::Value = serde_json::from_str(&ok(&ssdf(&["robot", "info", "--json"]))).unwrap();
    let names = info["planning_group"].clone();
    assert_eq!(names.as_array().map(Vec::len), Some(8));
    let a = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8];
    let b = [0.2, -0.5, 0.1, -1.0, 1.2, 2.0, -0.4, 0.0];
    let path = dir.join("path.json");
    let doc = serde_json::json!({"joint_names": names, "waypoints": [a], "candidate": [b], "status": "solved"});
    std::fs::write(&path, doc.to_string()).unwrap();
    let d = dir.join("data");
    let common = ["dataset", "--configs", "20", "--random", "3", "--near", "0", "--inside", "0"];
    let mut args: Vec<&str> = common.to_vec();
    let (ps, ds) = (path.to_str().unwrap(), d.to_str().unwrap());
    args.extend(["--focus-configs", ps, "--focus-fraction", "1", "--focus-jitter", "0", "--out", ds]);
    ok(&ssdf(&args));
    // Every configuration is one of the file's two (jitter 0, fraction 1), both occur.
    let qs = dataset_configurations(&d.join("dataset.ssdfd"));
    assert_eq!(qs.len(), 20);
    let near = |q: &[f32], r: &[f64]| q.iter().zip(r).all(|(x, y)| (*x as f64 - y).abs() < 1e-6);
    let n_a = qs.iter().filter(|q| near(q, &a)).count();
    let n_b = qs.iter().filter(|q| near(q, &b)).count();
    assert_eq!(n_a + n_b, 20, "{qs:?}");
    assert!(n_a > 0 && n_b > 0);
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(meta["settings"]["focus"]["count"], 2);
    assert!(meta["settings"]["focus"]["source"].as_str().unwrap().contains("path.json"));

    // Bad focus files: named, refused, no folder left behind.
    let cases = [
        (serde_json::json!({"joint_names": ["a", "b"], "waypoints": [[0.0, 0.0]]}), "joint_names"),
        (serde_json::json!([[0.1, 0.2, 0.3]]), "3 values"),
        (serde_json::json!({"points": []}), "expected an array"),
        (serde_json::json!([[0.1, 9.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]]), "shoulder_pan_joint"),
    ];
    for (i, (doc, want)) in cases.iter().enumerate() {
        let f = dir.join(format!("bad{i}.json"));
        std::fs::write(&f, doc.to_string()).unwrap();
        let out = dir.join(format!("out{i}"));
        let mut args: Vec<&str> = common.to_vec();
        args.extend(["--focus-configs", f.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        fails_with(&ssdf(&args), want);
        assert!(!out.exists(), "case {i} left {}", out.display());
    }
    let not_json = dir.join("not.json");
    std::fs::write(&not_json, "{").unwrap();
    let o = dir.join("o");
    let mut args: Vec<&str> = common.to_vec();
    args.extend(["--focus-configs", not_json.to_str().unwrap(), "--out", o.to_str().unwrap()]);
    fails_with(&ssdf(&args), "not.json");
    std::fs::remove_dir_all(&dir).ok();
}
