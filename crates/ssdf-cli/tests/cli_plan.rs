//! `ssdf plan`'s candidate inflation: the proposed method's candidate is planned in a world of
//! inflated spheres (default radii × 1.4), so every state of the candidate keeps that clearance
//! — checked here independently, with the brute-force collision checker (no broad phase) at
//! the motion checker's resolution — while the risk bound is still computed for the sensed
//! radii (the path stays within its bound).

mod common;
use common::{fails_with, ok, ssdf};
use ssdf_scene::{CollisionWorld, Problem};

#[test]
fn candidate_keeps_the_inflated_clearance() {
    let dir = std::env::temp_dir().join(format!("ssdf-cli-plan-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    let problem = dir.join("p.json");
    ok(&ssdf(&["scene", "generate", "--seed", "3", "--out", problem.to_str().unwrap()]));
    let out = dir.join("path.json");
    let v: serde_json::Value = serde_json::from_str(&ok(&ssdf(&[
        "plan",
        "--problem",
        problem.to_str().unwrap(),
        "--model",
        "oracle",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ])))
    .unwrap();
    assert_eq!(v["inflation"], 0.4, "the default candidate inflation is recorded");
    assert_eq!(v["status"], "solved", "{v}");
    assert!(v["risk_bound"].as_f64().unwrap() <= 0.1 + 1e-12);
    let p = Problem::read(&problem).unwrap();
    let robot = p.robot.load().unwrap();
    let inflated = CollisionWorld::new(&p.noise_free, &p.sphere_list(), 0.4);
    let candidate: Vec<Vec<f64>> = serde_json::from_value(v["candidate"].clone()).unwrap();
    assert!(candidate.len() >= 2);
    let mut poses = robot.new_poses();
    for q in ssdf_scene::densify(&candidate, ssdf_scene::MOTION_RESOLUTION) {
        robot.fk(&q, &mut poses).unwrap();
        assert!(inflated.state_valid_brute_force(&robot, &poses), "candidate state {q:?} inside an inflated sphere");
    }
    // With radii × 2 the same candidate is not free everywhere on this problem: the check
    // above is not vacuous.
    let wider = CollisionWorld::new(&p.noise_free, &p.sphere_list(), 1.0);
    let touches = ssdf_scene::densify(&candidate, ssdf_scene::MOTION_RESOLUTION).iter().any(|q| {
        robot.fk(q, &mut poses).unwrap();
        !wider.state_valid_brute_force(&robot, &poses)
    });
    assert!(touches, "radii × 2 should touch the candidate somewhere (else the test proves nothing)");
    fails_with(
        &ssdf(&[
            "plan",
            "--problem",
            problem.to_str().unwrap(),
            "--candidate-inflation=-0.1",
            "--out",
            dir.join("x.json").to_str().unwrap(),
        ]),
        "--candidate-inflation",
    );
    assert!(!dir.join("x.json").exists());
    std::fs::remove_dir_all(&dir).ok();
}

/// `--certify exact` with the shipped network: the path file records what settled the bound,
/// the bound is within Δ, and `ssdf risk` (Monte-Carlo, independent of the planner) finds the
/// path's risk within it; the default records `model`. The file also records where the chain
/// bound's normals came from (`geometry` by default, `--chain-normals model`).
#[test]
fn certified_plan_records_and_keeps_its_bound() {
    let dir = std::env::temp_dir().join(format!("ssdf-cli-certify-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    let problem = dir.join("p.json");
    ok(&ssdf(&["scene", "generate", "--seed", "0", "--out", problem.to_str().unwrap()]));
    let out = dir.join("path.json");
    let (ps, os) = (problem.to_str().unwrap(), out.to_str().unwrap());
    let v: serde_json::Value =
        serde_json::from_str(&ok(&ssdf(&["plan", "--problem", ps, "--certify", "exact", "--out", os, "--json"])))
            .unwrap();
    assert_eq!(v["risk_certified_by"], "exact_geometry", "{}", v["risk_certified_by"]);
    assert_eq!(v["chain_normals"], "geometry", "{}", v["chain_normals"]);
    assert_eq!(v["step_gradient"], "geometry", "{}", v["step_gradient"]);
    assert_eq!(v["sigma_source"], "model", "{}", v["sigma_source"]);
    let bound = v["risk_bound"].as_f64().unwrap();
    assert!(bound <= 0.1 + 1e-12, "bound {bound}");
    let r: serde_json::Value = serde_json::from_str(&ok(&ssdf(&[
        "risk",
        "--problem",
        ps,
        "--path",
        os,
        "--samples",
        "5000",
        "--seed",
        "1",
        "--json",
    ])))
    .unwrap();
    let lo = r["ci95"][0].as_f64().unwrap();
    assert!(lo <= bound, "Monte-Carlo {r} above the certified bound {bound}");
    let oracle_plan = |extra: &[&str]| -> serde_json::Value {
        let mut args = vec![
            "plan",
            "--problem",
            ps,
            "--model",
            "oracle",
            "--candidates",
            "1",
            "--chain-normals",
            "model",
            "--step-gradient",
            "model",
            "--out",
            os,
            "--json",
        ];
        args.extend_from_slice(extra);
        serde_json::from_str(&ok(&ssdf(&args))).unwrap()
    };
    let v = oracle_plan(&["--sigma-source", "sensing"]);
    assert_eq!(v["risk_certified_by"], "model");
    assert_eq!(v["chain_normals"], "model");
    assert_eq!(v["step_gradient"], "model");
    assert_eq!(v["sigma_source"], "sensing");
    // The exact geometry's σ is the problem's: the sensing σ changes nothing there.
    let w = oracle_plan(&[]);
    assert_eq!(w["sigma_source"], "model");
    assert_eq!(w["waypoints"], v["waypoints"]);
    assert_eq!(w["risk_bound"], v["risk_bound"]);
    std::fs::remove_dir_all(&dir).ok();
}

/// The shipped network was trained for σ = 2 cm (its `config.json` records its dataset's σ): a
/// problem sensed with another σ is refused, naming both, before anything is written; the exact
/// geometry (`--model oracle`) takes the problem's own σ and plans it.
#[test]
fn a_network_refuses_a_problem_with_another_sensing_sigma() {
    let dir = std::env::temp_dir().join(format!("ssdf-cli-sigma-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let set = dir.join("set");
    // (The generator finds no grasp safe enough at σ = 3 cm: a 2 cm problem, its sensing edited.)
    ok(&ssdf(&["scene", "generate", "--seed", "4", "--count", "1", "--out", set.to_str().unwrap()]));
    let problem = set.join("problem_0004.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&problem).unwrap()).unwrap();
    v["sensing"]["sigma_m"] = serde_json::json!(0.03);
    std::fs::write(&problem, serde_json::to_string(&v).unwrap()).unwrap();
    assert_eq!(Problem::read(&problem).unwrap().sensing.sigma_m(), 0.03, "setup: the problem's σ");
    let out = dir.join("path.json");
    let (ps, os) = (problem.to_str().unwrap(), out.to_str().unwrap());
    let config: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/fetch/config.json"),
        )
        .unwrap(),
    )
    .unwrap();
    let trained = config["dataset"]["settings"]["sigma_m"].as_f64().unwrap();
    assert_eq!(trained, 0.02);
    let refused = ssdf(&["plan", "--problem", ps, "--out", os]);
    fails_with(&refused, "σ = 0.03 m");
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(err.contains(&format!("σ = {trained} m")), "{err}");
    assert!(!out.exists(), "no path file for a refused problem");
    let bench_out = dir.join("bench");
    fails_with(
        &ssdf(&["bench", "--set", "dir", "--problems", set.to_str().unwrap(), "--out", bench_out.to_str().unwrap()]),
        "σ = 0.03 m",
    );
    assert!(!bench_out.exists(), "no benchmark folder for a refused problem");
    // Planned (at σ = 3 cm its grasp goal's own bound is above Δ: reported as such, exit 3).
    let planned = ssdf(&["plan", "--problem", ps, "--model", "oracle", "--out", os, "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&planned.stdout).expect("the path file on stdout");
    assert_eq!(planned.status.code(), Some(if v["status"] == "solved" { 0 } else { 3 }), "{v}");
    assert!(v["goal_bound"].as_f64().is_some());
    std::fs::remove_dir_all(&dir).ok();
}
