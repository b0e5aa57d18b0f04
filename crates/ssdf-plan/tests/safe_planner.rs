//! The entry point `SafePlanner`: with its default configuration and the exact geometry it
//! solves a generated problem with a bound the Monte-Carlo risk (an independent estimate) does
//! not exceed; bad configurations and a failing user model are errors, never panics; the path
//! file (its serde form) reads files without the fields added later.

use ssdf_model::{DistanceEval, DistanceModel, ModelError};
use ssdf_plan::{DistanceSource, OracleDistance, PlanError, PlanMethod, PlanReport, PlannerConfig, SafePlanner};
use ssdf_risk::{mc_risk, RiskSettings};
use ssdf_robot::RobotModel;
use ssdf_scene::{generate, GenerateOutcome, GeneratorSettings, Problem};

fn problem(seed: u64) -> (RobotModel, Problem) {
    let robot = RobotModel::fetch();
    let GenerateOutcome::Generated(p, _) = generate(&robot, seed, &GeneratorSettings::default()) else { panic!() };
    (robot, *p)
}

#[test]
fn default_config_with_exact_geometry_solves_within_its_bound() {
    let (robot, p) = problem(0);
    let planner = SafePlanner::new(robot.clone(), DistanceSource::ExactGeometry, PlannerConfig::default()).unwrap();
    let r = planner.plan(&p).unwrap();
    assert!(r.solved(), "{:?} {:?}", r.status, r.failure);
    let bound = r.risk_bound.unwrap();
    assert!(bound <= 0.1 + 1e-12, "bound {bound} within Δ");
    assert_eq!(r.model.as_deref(), Some("oracle"));
    assert_eq!(r.bound_states.as_deref(), Some("checked"));
    assert_eq!(r.waypoints.first().unwrap(), &p.start);
    let mc = mc_risk(
        &robot,
        &p.noise_free,
        &p.sphere_list(),
        p.sensing.sigma_m(),
        &r.waypoints,
        &RiskSettings { samples: 4000, ..Default::default() },
    );
    assert!(mc.ci95[0] <= bound, "Monte-Carlo {:?} above the bound {bound}", mc.ci95);
    // The path file round-trips through its serde form.
    let text = serde_json::to_string(&r).unwrap();
    let back: PlanReport = serde_json::from_str(&text).unwrap();
    assert_eq!(back, r);
}

#[test]
fn the_inflated_baseline_needs_no_model() {
    let (robot, p) = problem(1);
    let config = PlannerConfig { method: PlanMethod::Inflated, inflation: 0.2, ..PlannerConfig::default() };
    let r = SafePlanner::new(robot, DistanceSource::ExactGeometry, config).unwrap().plan(&p).unwrap();
    assert_eq!(r.method, "inflated");
    assert_eq!(r.inflation, 0.2);
    assert!(r.risk_bound.is_none() && r.model.is_none());
    if r.solved() {
        assert_eq!(r.waypoints.last().unwrap(), &p.goal);
    }
}

#[test]
fn bad_configurations_name_their_field() {
    let robot = RobotModel::fetch();
    let cases: Vec<(PlannerConfig, &str)> = vec![
        (PlannerConfig { candidates: 0, ..PlannerConfig::default() }, "candidates"),
        (PlannerConfig { approach_m: f64::NAN, ..PlannerConfig::default() }, "approach_m"),
        (PlannerConfig { candidate_inflation: -0.1, ..PlannerConfig::default() }, "candidate_inflation"),
        (PlannerConfig { inflation: 1e300, ..PlannerConfig::default() }, "inflation"),
        (PlannerConfig { approach_axis: Some([0.0, 0.0, 0.0]), ..PlannerConfig::default() }, "approach_axis"),
        (
            PlannerConfig {
                alg: ssdf_plan::SafePlanSettings { risk_budget: 1.5, ..Default::default() },
                ..PlannerConfig::default()
            },
            "risk_budget",
        ),
    ];
    for (config, field) in cases {
        match SafePlanner::new(robot.clone(), DistanceSource::ExactGeometry, config) {
            Err(PlanError::Settings { field: f, .. }) => assert_eq!(f, field),
            Err(e) => panic!("{field}: wrong error {e}"),
            Ok(_) => panic!("{field}: accepted"),
        }
    }
    assert!(PlannerConfig::paper().validate().is_ok());
}

/// The exact geometry that fails once it is asked about a configuration away from the start.
struct FailingModel(OracleDistance, Vec<f64>);

impl DistanceModel for FailingModel {
    fn link_names(&self) -> &[String] {
        self.0.link_names()
    }
    fn dof(&self) -> usize {
        self.0.dof()
    }
    fn eval_points(&self, q: &[f64], points: &[[f64; 3]], out: &mut DistanceEval) -> Result<(), ModelError> {
        if q.iter().zip(&self.1).any(|(a, b)| (a - b).abs() > 1e-9) {
            return Err(ModelError::Format { path: "test".into(), message: "the user's model failed".into() });
        }
        self.0.eval_points(q, points, out)
    }
}

#[test]
fn a_failing_user_model_is_an_error_not_a_panic() {
    let (robot, p) = problem(0);
    let model = FailingModel(OracleDistance::new(robot.clone(), p.sensing.sigma_m()), p.start.clone());
    let planner =
        SafePlanner::new(robot.clone(), DistanceSource::Custom(Box::new(model)), PlannerConfig::default()).unwrap();
    match planner.plan(&p) {
        Err(PlanError::Model(m)) => assert!(m.contains("the user's model failed"), "{m}"),
        other => panic!("expected PlanError::Model, got {other:?}"),
    }
    // A model for another number of joints is refused on construction.
    let seven = RobotModel::fetch().with_group(&robot.group_joint_names()[1..]).unwrap();
    let model = OracleDistance::new(seven, 0.02);
    match SafePlanner::new(robot, DistanceSource::Custom(Box::new(model)), PlannerConfig::default()) {
        Err(PlanError::Model(m)) => assert!(m.contains("joints"), "{m}"),
        other => panic!("expected PlanError::Model, got {:?}", other.err()),
    }
}

#[test]
fn a_problem_for_another_robot_is_refused() {
    let (robot, mut p) = problem(0);
    p.start.pop();
    let planner = SafePlanner::new(robot, DistanceSource::ExactGeometry, PlannerConfig::default()).unwrap();
    assert!(matches!(planner.plan(&p), Err(PlanError::Problem(_))));
}

#[test]
fn path_files_without_the_later_fields_still_read() {
    let old = r#"{"joint_names": ["a"], "waypoints": [[0.0], [1.0]], "risk_bound": 0.05,
        "waypoint_risk": [0.01, 0.04], "candidate": [[0.0], [1.0]], "status": "solved",
        "timings_s": {"total": 0.5}, "method": "proposed", "inflation": 0.4, "seed": 0,
        "final_position_error_m": 0.0, "final_orientation_error_rad": 0.0, "path_length_rad": 1.0,
        "ccik_median_s": 0.001, "approach_m": null, "reversed": true, "risk_certified_by": "model"}"#;
    let r: PlanReport = serde_json::from_str(old).unwrap();
    assert!(r.solved() && r.ccik_steps.is_none() && r.attempt_failures.is_empty());
}

/// The straight approach runs along the tool's approach axis in the goal's orientation: +x of
/// the built-in Fetch's `wrist_roll_link` by default, the config's axis when given (the
/// candidate's last states, by FK — independent of the planner's own bookkeeping).
#[test]
fn the_approach_runs_along_the_tools_axis() {
    let (robot, p) = problem(0);
    let tip = robot.link_index("wrist_roll_link").unwrap();
    let direction = |r: &PlanReport| {
        let mut poses = robot.new_poses();
        let n = r.candidate.len();
        robot.fk(&r.candidate[n - 2], &mut poses).unwrap();
        let a = poses.world_from_link(tip).translation.vector;
        robot.fk(&r.candidate[n - 1], &mut poses).unwrap();
        let b = poses.world_from_link(tip);
        ((b.translation.vector - a).normalize(), b.rotation)
    };
    let planner = SafePlanner::new(robot.clone(), DistanceSource::ExactGeometry, PlannerConfig::default()).unwrap();
    let r = planner.plan(&p).unwrap();
    assert_eq!(r.tool_link.as_deref(), Some("wrist_roll_link"));
    assert_eq!(r.approach_axis, Some([1.0, 0.0, 0.0]));
    assert!(r.approach_m.is_some(), "an approach was built");
    let (d, rot) = direction(&r);
    let along = rot * nalgebra::Vector3::x();
    assert!(d.dot(&along) > 0.99, "the tip moves along {d:?}, the tool's +x is {along:?}");
    // Another axis is used and recorded; where its line is built the tip follows it.
    let config = PlannerConfig { approach_axis: Some([0.0, 0.0, 2.0]), ..PlannerConfig::default() };
    let r = SafePlanner::new(robot.clone(), DistanceSource::ExactGeometry, config).unwrap().plan(&p).unwrap();
    assert_eq!(r.approach_axis, Some([0.0, 0.0, 1.0]), "normalised");
    if r.approach_m.is_some() {
        let (d, rot) = direction(&r);
        let z = rot * nalgebra::Vector3::z();
        assert!(
            d.dot(&z) > 0.99 || d.z < -0.99,
            "the tip moves along {d:?}: neither the tool's +z {z:?} nor the vertical fallback"
        );
    }
}
