//! `ssdf train` (link-frame) → `ssdf model eval|query` → `ssdf plan` for a URDF robot the test
//! writes itself (primitives only), and the shipped default model's architecture.

use std::path::Path;

mod common;
use common::{fails_with, ok, ran, ssdf};

/// A three-joint arm of primitives: a fixed box base, a cylinder upper arm, a box forearm and a
/// sphere hand.
const ARM_URDF: &str = r#"<robot name="toy_arm">
  <link name="base"><collision><geometry><box size="0.3 0.3 0.1"/></geometry></collision></link>
  <link name="upper"><collision><origin xyz="0 0 0.2"/><geometry><cylinder radius="0.04" length="0.4"/></geometry></collision></link>
  <link name="fore"><collision><origin xyz="0.15 0 0"/><geometry><box size="0.3 0.05 0.05"/></geometry></collision></link>
  <link name="hand"><collision><geometry><sphere radius="0.05"/></geometry></collision></link>
  <joint name="yaw" type="revolute"><parent link="base"/><child link="upper"/><origin xyz="0 0 0.05"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/><origin xyz="0 0 0.4"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="wrist" type="revolute"><parent link="fore"/><child link="hand"/><origin xyz="0.35 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
</robot>"#;

#[test]
fn a_urdf_robot_trains_evaluates_and_plans_with_a_link_frame_model() {
    let dir = std::env::temp_dir().join(format!("ssdf-cli-lf-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    let urdf = dir.join("arm.urdf");
    std::fs::write(&urdf, ARM_URDF).unwrap();
    let (u, m) = (urdf.to_str().unwrap(), dir.join("model"));
    let ms = m.to_str().unwrap();
    let train = ["train", "--urdf", u, "--out", ms, "--rows-per-link", "40000", "--epochs", "3", "--hidden", "48"];
    ok(&ssdf(&train));
    for f in ["model.safetensors", "config.json", "optimizer.safetensors", "train_log.json", "loss.png"] {
        assert!(m.join(f).is_file(), "{f} missing");
    }
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(m.join("config.json")).unwrap()).unwrap();
    assert_eq!(config["architecture"]["kind"], "link-frame");
    // The links the group moves (the fixed base is left to the exact geometry).
    assert_eq!(config["link_names"], serde_json::json!(["upper", "fore", "hand"]));
    // Self-explaining weight names, PyTorch nn.Linear layout.
    let bytes = std::fs::read(m.join("model.safetensors")).unwrap();
    let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + header_len]).unwrap();
    assert_eq!(header["links.hand.layers.0.weight"]["shape"], serde_json::json!([48, 39]));
    assert_eq!(header["links.hand.mean.weight"]["shape"], serde_json::json!([1, 48]));
    // A second run needs --resume; --resume extends it.
    fails_with(&ssdf(&train), "--resume");
    ok(&ssdf(&["train", "--urdf", u, "--out", ms, "--resume", "--epochs", "4"]));
    let log: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(m.join("train_log.json")).unwrap()).unwrap();
    assert_eq!(log.len(), 4);
    // Paper-only settings are refused for the link-frame architecture, and vice versa.
    fails_with(&ssdf(&["train", "--out", dir.join("x").to_str().unwrap(), "--link-weight", "hand=2"]), "paper");
    fails_with(&ssdf(&["train", "--arch", "paper", "--out", dir.join("y").to_str().unwrap()]), "--data");

    // The paper's accuracy protocol on the robot.
    let eval = ok(&ssdf(&[
        "model",
        "eval",
        "--urdf",
        u,
        "--model",
        ms,
        "--paths",
        "30",
        "--waypoints",
        "40",
        "--out",
        dir.join("eval").to_str().unwrap(),
        "--json",
    ]));
    let report: serde_json::Value = serde_json::from_str(&eval).unwrap();
    for l in report["links"].as_array().unwrap() {
        let near = l["near_mean_mae_m"].as_f64().unwrap_or(0.0);
        assert!(near < 0.01, "{}: near |μ − d| {near} m after 4 short epochs", l["link"]);
    }
    // A query at a point 10 cm above the hand at q = 0 (hand centre (0.35, 0, 0.45), radius
    // 5 cm): μ ≈ 0.10 m.
    let pts = dir.join("pts.json");
    std::fs::write(&pts, "[[0.35, 0.0, 0.6]]").unwrap();
    let q = ok(&ssdf(&[
        "model",
        "query",
        "--urdf",
        u,
        "--model",
        ms,
        "--q",
        "0,0,0",
        "--points",
        pts.to_str().unwrap(),
        "--json",
    ]));
    let v: serde_json::Value = serde_json::from_str(&q).unwrap();
    let hand = v["mean"][0][2].as_f64().unwrap();
    assert!((hand - 0.10).abs() < 0.01, "hand μ {hand}");

    // Plan with it: a sphere above the hand's path; the goal pose from `ssdf robot fk`.
    let fk = ok(&ssdf(&["robot", "fk", "--urdf", u, "--q", "1.4,0.3,0", "--json"]));
    let fk: serde_json::Value = serde_json::from_str(&fk).unwrap();
    let hand_pose = &fk["links"]["hand"];
    let problem = serde_json::json!({
        "format": "ssdf-problem", "version": 1, "name": "toy", "source": "test",
        "robot": {"kind": "urdf", "path": u},
        "world_from_base": {"position": [0, 0, 0], "orientation_xyzw": [0, 0, 0, 1]},
        "noise_free": [], "true_geometry": [],
        "sensing": {"type": "isotropic", "sigma_m": 0.02},
        "sensed_spheres": [{"centre": [0.35, 0.35, 0.75], "radius_m": 0.03, "object": "ball"}],
        "start": [0.0, 0.3, 0.0], "goal": [1.4, 0.3, 0.0],
        "goal_pose": {"link": "hand", "pose": {
            "position": hand_pose["translation"], "orientation_xyzw": hand_pose["rotation_xyzw"]}},
    });
    let pf = dir.join("problem.json");
    std::fs::write(&pf, serde_json::to_string(&problem).unwrap()).unwrap();
    let out = dir.join("path.json");
    let (code, stdout) = ran(&ssdf(&[
        "plan",
        "--problem",
        pf.to_str().unwrap(),
        "--model",
        ms,
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]));
    let path: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(code, 0, "{path}");
    assert_eq!(path["status"], "solved", "{path}");
    assert!(path["risk_bound"].as_f64().unwrap() <= 0.1);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_shipped_default_model_is_link_frame_and_the_paper_model_is_kept() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models");
    for (dir, kind) in [("fetch", "link-frame"), ("fetch-paper", "paper")] {
        let c: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(root.join(dir).join("config.json")).unwrap()).unwrap();
        assert_eq!(c["architecture"]["kind"].as_str().unwrap_or("paper"), kind, "models/{dir}");
        assert!(root.join(dir).join("MODEL_CARD.md").is_file());
    }
    // Both load and answer for the built-in Fetch.
    let pts = std::env::temp_dir().join(format!("ssdf-cli-lf-pts-{}.json", std::process::id()));
    std::fs::write(&pts, "[[0.6, 0.0, 0.8]]").unwrap();
    let q = "0.1,1.32,1.4,-0.2,1.72,0,1.66,0";
    let a = ok(&ssdf(&["model", "query", "--q", q, "--points", pts.to_str().unwrap(), "--json"]));
    let paper = root.join("fetch-paper");
    let b = ok(&ssdf(&[
        "model",
        "query",
        "--model",
        paper.to_str().unwrap(),
        "--q",
        q,
        "--points",
        pts.to_str().unwrap(),
        "--json",
    ]));
    let (a, b): (serde_json::Value, serde_json::Value) =
        (serde_json::from_str(&a).unwrap(), serde_json::from_str(&b).unwrap());
    // The two models agree on the distances to within the paper network's error.
    for k in 0..11 {
        let (x, y) = (a["mean"][0][k].as_f64().unwrap(), b["mean"][0][k].as_f64().unwrap());
        assert!((x - y).abs() < 0.05, "link {k}: {x} vs {y}");
    }
    std::fs::remove_file(&pts).ok();
}
