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
    for method in [vec!["--method", "inflated", "--inflation", "0"], vec!["--model", ms]] {
        let mut args = vec!["plan", "--problem", prob.to_str().unwrap(), "--out", path.to_str().unwrap(), "--json"];
        args.extend(method.iter().copied());
        let v: serde_json::Value = serde_json::from_str(&ok(&ssdf(&args))).unwrap();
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
        }
    }
    fails_with(
        &ssdf(&["plan", "--problem", prob.to_str().unwrap(), "--out", path.to_str().unwrap(), "--risk", "1.5"]),
        "--risk",
    );
    for (flag, field) in [
        ("--spacing=0", "waypoint_spacing_rad"),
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
    std::fs::write(m.join("model.safetensors"), b"not weights").unwrap();
    fails_with(
        &ssdf(&["model", "query", "--model", ms, "--q", q, "--points", pts.to_str().unwrap()]),
        "model.safetensors",
    );
    assert!(!Path::new(&m.join("model.partial")).exists());
    std::fs::remove_dir_all(&dir).ok();
}
