//! `run_problem` with the baselines skipped: the proposed planner must plan its own candidate
//! (no 0 % baseline path to reuse) and still solve a generated problem (seed 0, exact geometry),
//! with its Monte-Carlo risk — an independent estimate — within its bound.
use ssdf_bench::{run_problem, BenchSettings};
use ssdf_plan::{DistanceSource, OracleDistance, RiskAccounting, SafePlanner};
use ssdf_scene::generator::{generate, GenerateOutcome, GeneratorSettings};

#[test]
fn proposed_alone_plans_its_own_candidate() {
    let robot = ssdf_scene::RobotSpec::fetch().load().unwrap();
    let GenerateOutcome::Generated(p, _) = generate(&robot, 0, &GeneratorSettings::default()) else {
        panic!("problem 0 must generate");
    };
    let oracle = OracleDistance::new(robot.clone(), p.sensing.sigma_m());
    let s = BenchSettings {
        inflations: Vec::new(),
        mc_samples: 4000,
        model_margin_m: 0.0,
        risk_accounting: RiskAccounting::Chain,
        ..Default::default()
    };
    let planner =
        SafePlanner::new(robot.clone(), DistanceSource::Custom(Box::new(oracle)), s.planner_config()).unwrap();
    let rows = run_problem(&robot, Some(&planner), &p, &s).unwrap();
    assert_eq!(rows.len(), 1, "only the proposed row");
    let r = &rows[0];
    assert_eq!(r.method, "proposed");
    assert_eq!(r.status, "solved", "{r:?}");
    assert!(r.success && r.goal_error_m <= 1e-3, "{r:?}");
    assert!(r.time_candidate_s > 0.0 && r.time_total_s >= r.time_candidate_s + r.time_safe_s - 1e-9, "{r:?}");
    assert!(r.approach_m > 0.1, "the candidate ends with the straight approach: {r:?}");
    assert!(r.initial_risk.is_finite(), "the candidate's own risk is estimated: {r:?}");
    assert!(r.mc_ci_lo <= r.risk_bound && r.risk_bound <= s.risk_budget + 1e-12, "{r:?}");
    // Every waypoint after the first is one solved CCIK step (rejected steps are solved too,
    // and a reversed run's final step onto the start needs none).
    assert!(r.waypoints >= 2 && r.ccik_steps + 2 >= r.waypoints, "{r:?}");
    assert!(r.ccik_step_median_s > 0.0 && r.ccik_step_median_s < 1.0, "{r:?}");
}
