//! Alg. 1 end to end with the oracle distance model (no training involved): on a generated
//! problem thinned to the far objects, the planner must reach the goal pose with a bound ≤ Δ,
//! the bound must be the sum of the waypoint bounds, and the Monte-Carlo risk of the returned
//! path must not exceed the bound (beyond its 95 % interval).

use rand::SeedableRng;
use ssdf_plan::{plan_safe, rrt_connect, OracleDistance, RrtSettings, RrtStatus, SafePlanSettings, SafePlanStatus};
use ssdf_risk::{mc_risk, RiskSettings};
use ssdf_robot::RobotModel;
use ssdf_scene::{generate, CollisionWorld, GenerateOutcome, GeneratorSettings};

/// A test double: the exact geometry ([`OracleDistance`]) whose every evaluation is then edited
/// by `$edit` (`|out| …` on the [`ssdf_model::DistanceEval`]); further trait methods may follow.
macro_rules! oracle_double {
    ($(#[$doc:meta])* $name:ident, $edit:expr $(, $($extra:tt)*)?) => {
        $(#[$doc])*
        struct $name(OracleDistance);

        impl ssdf_model::DistanceModel for $name {
            fn link_names(&self) -> &[String] {
                self.0.link_names()
            }
            fn dof(&self) -> usize {
                self.0.dof()
            }
            fn eval_points(
                &self,
                q: &[f64],
                points: &[[f64; 3]],
                out: &mut ssdf_model::DistanceEval,
            ) -> Result<(), ssdf_model::ModelError> {
                self.0.eval_points(q, points, out)?;
                let edit: fn(&mut ssdf_model::DistanceEval) = $edit;
                edit(out);
                Ok(())
            }
            $($($extra)*)?
        }
    };
}

/// A generated problem (objects filtered by `keep`), its RRT-Connect candidate (seed 0, no
/// time limit), the oracle, the tip link and the goal's tip pose.
struct Setup {
    robot: RobotModel,
    p: ssdf_scene::Problem,
    spheres: Vec<([f64; 3], f64)>,
    cand: Vec<Vec<f64>>,
    oracle: OracleDistance,
    tip: usize,
    goal_pose: nalgebra::Isometry3<f64>,
}

fn setup(seed: u64, keep: impl Fn(&str) -> bool) -> Setup {
    let robot = RobotModel::fetch();
    let GenerateOutcome::Generated(mut p, _) = generate(&robot, seed, &GeneratorSettings::default()) else { panic!() };
    p.sensed_spheres.retain(|s| keep(&s.object));
    let spheres = p.sphere_list();
    let world = CollisionWorld::new(&p.noise_free, &spheres, 0.0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let settings = RrtSettings { time_limit_s: f64::INFINITY, ..Default::default() };
    let cand = rrt_connect(&robot, &world, &p.start, &p.goal, &settings, &mut rng);
    assert_eq!(cand.status, RrtStatus::Solved);
    let oracle = OracleDistance::new(robot.clone(), p.sensing.sigma_m());
    let tip = robot.tip_link().unwrap();
    let mut poses = robot.new_poses();
    robot.fk(&p.goal, &mut poses).unwrap();
    let goal_pose = *poses.world_from_link(tip);
    Setup { robot, p: *p, spheres, cand: cand.path, oracle, tip, goal_pose }
}

/// The planning problem of `p` for [`ssdf_plan::plan_safe_candidates`] and
/// [`ssdf_plan::endpoint_bounds`]: its sensed spheres, σ, table, endpoints and goal pose.
fn safe_problem<'a>(
    robot: &'a RobotModel,
    model: &'a dyn ssdf_model::DistanceModel,
    p: &'a ssdf_scene::Problem,
    spheres: &'a [([f64; 3], f64)],
    world: &'a CollisionWorld,
    tip: usize,
    goal_pose: &'a nalgebra::Isometry3<f64>,
) -> ssdf_plan::SafePlanProblem<'a> {
    ssdf_plan::SafePlanProblem {
        scene: scene(robot, model, p, spheres, tip, goal_pose),
        world,
        start: &p.start,
        goal: &p.goal,
    }
}

/// `p`'s sensed spheres, σ and table with `model` and the tip's goal, without a certifier.
fn scene<'a>(
    robot: &'a RobotModel,
    model: &'a dyn ssdf_model::DistanceModel,
    p: &'a ssdf_scene::Problem,
    spheres: &'a [([f64; 3], f64)],
    tip: usize,
    goal_pose: &'a nalgebra::Isometry3<f64>,
) -> ssdf_plan::PlanScene<'a> {
    ssdf_plan::PlanScene {
        robot,
        model,
        certifier: None,
        spheres,
        sensing_sigma_m: p.sensing.sigma_m(),
        noise_free: &p.noise_free,
        tip,
        goal_pose,
    }
}

/// The run of Alg. 1 along `candidate` on `p`'s sensed spheres, σ and table, without a certifier.
fn alg_run<'a>(
    robot: &'a RobotModel,
    model: &'a dyn ssdf_model::DistanceModel,
    p: &'a ssdf_scene::Problem,
    spheres: &'a [([f64; 3], f64)],
    candidate: &'a [Vec<f64>],
    tip: usize,
    goal_pose: &'a nalgebra::Isometry3<f64>,
) -> ssdf_plan::AlgRun<'a> {
    ssdf_plan::AlgRun { scene: scene(robot, model, p, spheres, tip, goal_pose), candidate }
}

/// Monte-Carlo risk of `path` on `p`'s sensed spheres (an estimate independent of the planner).
fn mc(robot: &RobotModel, p: &ssdf_scene::Problem, path: &[Vec<f64>], samples: usize) -> ssdf_risk::RiskEstimate {
    let s = RiskSettings { samples, ..Default::default() };
    mc_risk(robot, &p.noise_free, &p.sphere_list(), p.sensing.sigma_m(), path, &s)
}

/// Every waypoint within the joint limits, every segment clear of the noise-free obstacles and
/// of the robot itself at the collision checker's resolution (the deterministic part that the
/// risk bound does not cover; Monte-Carlo would count a violation as risk 1).
fn assert_deterministically_valid(robot: &RobotModel, p: &ssdf_scene::Problem, path: &[Vec<f64>]) {
    let world = CollisionWorld::new(&p.noise_free, &[], 0.0);
    let mut poses = robot.new_poses();
    for (i, q) in path.iter().enumerate() {
        assert!(robot.within_limits(q), "waypoint {i} outside the joint limits: {q:?}");
        if i + 1 < path.len() {
            assert!(world.motion_valid(robot, q, &path[i + 1], &mut poses), "segment {i} touches the table or itself");
        }
    }
}

/// Two paths with the same waypoints, joint by joint within `tol` (rad or m).
fn same_path(a: &[Vec<f64>], b: &[Vec<f64>], tol: f64) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(u, v)| u.iter().zip(v).all(|(x, y)| (x - y).abs() < tol))
}

#[test]
fn oracle_plan_reaches_goal_within_budget() {
    // Keep the two objects farthest from the can: a feasible but non-trivial set.
    let Setup { robot, p, spheres, cand, oracle, tip, goal_pose } = setup(2, |o| o == "Object1" || o == "Object5");
    let s = SafePlanSettings::default();
    let out = plan_safe(&alg_run(&robot, &oracle, &p, &spheres, &cand, tip, &goal_pose), &s);
    assert_eq!(out.status, SafePlanStatus::Solved, "{:?} at step {:?}", out.status, out.failed_step);
    assert!(out.final_position_error_m <= s.goal_position_tolerance_m);
    assert!(out.final_orientation_error_rad <= s.goal_orientation_tolerance_rad);
    assert!(out.risk_bound <= s.risk_budget + 1e-12);
    assert!((out.waypoint_risk.iter().sum::<f64>() - out.risk_bound).abs() < 1e-12);
    assert_eq!(out.waypoint_risk.len(), out.path.len());
    assert_deterministically_valid(&robot, &p, &out.path);
    let mc = mc(&robot, &p, &out.path, 5000);
    assert!(mc.ci95[0] <= out.risk_bound, "MC risk {:?} above the bound {}", mc, out.risk_bound);
    eprintln!(
        "oracle plan: {} waypoints, bound {:.2e}, MC {:.4} {:?}, {:.3} s (model {:.3}, ccik {:.3})",
        out.path.len(),
        out.risk_bound,
        mc.risk,
        mc.ci95,
        out.total_time_s,
        out.model_time_s,
        out.ccik_time_s
    );
}

/// The chain (Hunter) accounting on a full generated problem, exact geometry: the path's
/// bound must cover its Monte-Carlo risk (an independent estimate, segments included) and
/// be well below the sum over waypoints of each state's own collision probability (what any
/// per-waypoint sum, the paper's Boole accounting included, must at least charge).
#[test]
fn chain_bound_covers_monte_carlo_and_beats_per_waypoint_sums() {
    let Setup { robot, p, spheres, cand, oracle, tip, goal_pose } = setup(3, |_| true);
    let sigma = p.sensing.sigma_m();
    let s = SafePlanSettings {
        model_margin_m: 0.0,
        risk_accounting: ssdf_plan::RiskAccounting::Chain,
        ..Default::default()
    };
    let out = plan_safe(&alg_run(&robot, &oracle, &p, &spheres, &cand, tip, &goal_pose), &s);
    assert!(out.risk_bound <= s.risk_budget + 1e-12);
    assert!((out.waypoint_risk.iter().sum::<f64>() - out.risk_bound).abs() < 1e-12);
    assert_deterministically_valid(&robot, &p, &out.path);
    let mc = mc(&robot, &p, &out.path, 8000);
    let per_state: f64 = out.path.iter().map(|q| ssdf_scene::state_risk_estimate(&robot, q, &spheres, sigma)).sum();
    eprintln!(
        "chain: {:?}, {} waypoints, bound {:.4}, MC {:.4} {:?}, Σ state risks {:.4}",
        out.status,
        out.path.len(),
        out.risk_bound,
        mc.risk,
        mc.ci95,
        per_state
    );
    assert!(mc.risk > 1e-3, "the problem should carry real risk");
    assert!(mc.ci95[0] <= out.risk_bound, "MC risk {:?} above the chain bound {}", mc, out.risk_bound);
    assert!(out.risk_bound < 0.7 * per_state, "chain bound {} vs per-waypoint sum {per_state}", out.risk_bound);
}

/// The straight approach ([`ssdf_plan::approach`]) on a full generated problem whose grasp sits
/// between two objects, exact geometry, chain accounting (the CLI's defaults for
/// `--model oracle`): the candidate must end with the approach (its last state the goal, the
/// tip 0.2 m back along the gripper axis at the pre-grasp state), Alg. 1 must reach the goal
/// within Δ, and the Monte-Carlo risk of the path must not exceed its bound. (Measured: the same
/// problem with the plain RRT-Connect candidate of seed 0 ends infeasible, bound 0.1.)
#[test]
fn approach_candidate_reaches_a_grasp_between_objects() {
    let Setup { robot, p, spheres, cand, oracle, tip, goal_pose } = setup(5, |_| true);
    let s = SafePlanSettings {
        model_margin_m: 0.0,
        risk_accounting: ssdf_plan::RiskAccounting::Chain,
        ..Default::default()
    };
    let world = CollisionWorld::new(&p.noise_free, &spheres, 0.0);
    let rrt = RrtSettings { time_limit_s: f64::INFINITY, ..Default::default() };
    let approach = ssdf_plan::ApproachSettings::default();
    let problem = safe_problem(&robot, &oracle, &p, &spheres, &world, tip, &goal_pose);
    let options = ssdf_plan::CandidateOptions {
        first: Some(&cand),
        seed: 0,
        max_attempts: 1,
        rrt: &rrt,
        approach: Some(&approach),
    };
    let multi = ssdf_plan::plan_safe_candidates(&problem, &options, &s);
    let out = &multi.outcome;
    let c = &multi.candidate;
    assert_eq!(c.last().unwrap(), &p.goal);
    let mut poses = robot.new_poses();
    let pre = &c[c.len() - 11];
    robot.fk(pre, &mut poses).unwrap();
    let back = goal_pose.translation.vector - poses.world_from_link(tip).translation.vector;
    let axis = goal_pose.rotation * nalgebra::Vector3::x();
    assert!((back - approach.distance_m * axis).norm() < 1e-3, "pre-grasp offset {back:?}");
    assert_eq!(out.status, SafePlanStatus::Solved, "{:?} at step {:?}", out.status, out.failed_step);
    assert!(out.risk_bound <= s.risk_budget + 1e-12);
    assert_deterministically_valid(&robot, &p, &out.path);
    let mc = mc(&robot, &p, &out.path, 8000);
    eprintln!("approach: {} waypoints, bound {:.4}, MC {:.4} {:?}", out.path.len(), out.risk_bound, mc.risk, mc.ci95);
    assert!(mc.ci95[0] <= out.risk_bound, "MC risk {:?} above the bound {}", mc, out.risk_bound);
}

/// Problem 32 (all objects, exact geometry, chain accounting): a long candidate (8 waypoints,
/// 14 rad) that swings the hand low over the table. Its linearised table rows once let a
/// 0.15 rad step put a finger through the table (Monte-Carlo risk 1 against a bound of 4e-4);
/// every returned path must be free of the noise-free obstacles and of itself, and its
/// Monte-Carlo risk within its bound, whether or not it reaches the goal.
#[test]
fn steps_never_cross_the_table() {
    let Setup { robot, p, spheres, cand, oracle, tip, goal_pose } = setup(32, |_| true);
    let s = SafePlanSettings {
        model_margin_m: 0.0,
        risk_accounting: ssdf_plan::RiskAccounting::Chain,
        ..Default::default()
    };
    let out = plan_safe(&alg_run(&robot, &oracle, &p, &spheres, &cand, tip, &goal_pose), &s);
    assert!(out.path.len() > 20, "the plan must get going: {:?}", out.status);
    assert_deterministically_valid(&robot, &p, &out.path);
    let mc = mc(&robot, &p, &out.path, 5000);
    assert!(mc.ci95[0] <= out.risk_bound, "MC risk {:?} above the bound {}", mc, out.risk_bound);
}

/// Planning from the goal back ([`ssdf_plan::PlanDirection::Reverse`]) on problem 0 (all
/// objects, exact geometry, chain accounting, the plain RRT-Connect candidate of seed 0): run
/// forward, Alg. 1 spends the budget on the last steps into the grasp and ends infeasible;
/// reversed, it starts at the exact goal configuration and must return a solved path that
/// begins exactly at the start configuration, ends exactly at the goal configuration, keeps
/// its bound within Δ, is free of the table and itself, and whose Monte-Carlo risk (an
/// independent estimate, segments included) is within the bound. (Measured with the CLI:
/// forward infeasible at bound 0.096, reverse solved at 0.024.)
#[test]
fn reverse_plan_runs_from_the_start_to_the_goal_within_its_bound() {
    let Setup { robot, p, spheres, cand, oracle, tip, goal_pose } = setup(0, |_| true);
    let settings = |direction| SafePlanSettings {
        model_margin_m: 0.0,
        risk_accounting: ssdf_plan::RiskAccounting::Chain,
        direction,
        ..Default::default()
    };
    let forward = settings(ssdf_plan::PlanDirection::Forward);
    let fwd = plan_safe(&alg_run(&robot, &oracle, &p, &spheres, &cand, tip, &goal_pose), &forward);
    assert_ne!(fwd.status, SafePlanStatus::Solved, "forward was expected to fail on this candidate");
    assert!(!fwd.reversed);
    let s = settings(ssdf_plan::PlanDirection::Reverse);
    let out = plan_safe(&alg_run(&robot, &oracle, &p, &spheres, &cand, tip, &goal_pose), &s);
    assert_eq!(out.status, SafePlanStatus::Solved, "{:?} at step {:?}", out.status, out.failed_step);
    assert!(out.reversed);
    assert_eq!(out.path.first().unwrap(), &p.start, "a reversed path must begin at the start");
    assert_eq!(out.path.last().unwrap(), &p.goal, "a reversed path must end at the goal configuration");
    let mut poses = robot.new_poses();
    robot.fk(out.path.last().unwrap(), &mut poses).unwrap();
    let tip_error = (poses.world_from_link(tip).translation.vector - goal_pose.translation.vector).norm();
    assert!(tip_error < 1e-9 && out.final_position_error_m <= s.goal_position_tolerance_m);
    assert!(out.risk_bound <= s.risk_budget + 1e-12);
    assert_eq!(out.waypoint_risk.len(), out.path.len());
    assert!((out.waypoint_risk.iter().sum::<f64>() - out.risk_bound).abs() < 1e-12);
    assert_deterministically_valid(&robot, &p, &out.path);
    let mc = mc(&robot, &p, &out.path, 8000);
    eprintln!("reverse: {} waypoints, bound {:.4}, MC {:.4} {:?}", out.path.len(), out.risk_bound, mc.risk, mc.ci95);
    assert!(mc.risk > 1e-3, "the problem should carry real risk");
    assert!(mc.ci95[0] <= out.risk_bound, "MC risk {:?} above the bound {}", mc, out.risk_bound);
    // Both directions: the reversed run is solved, so it is the one returned.
    let both = plan_safe(
        &alg_run(&robot, &oracle, &p, &spheres, &cand, tip, &goal_pose),
        &settings(ssdf_plan::PlanDirection::Both),
    );
    assert_eq!(both.path, out.path);
}

/// The goal-step limit ([`SafePlanSettings::goal_step_m`]): with a candidate that is only the
/// start, every step is a goal step, and the tip must move at most about the limit per step
/// (the target is clipped; the linearised step may overshoot slightly), while without the
/// limit the first step moves much further.
#[test]
fn goal_steps_move_the_tip_at_most_the_step_limit() {
    let Setup { robot, p, spheres, oracle, tip, goal_pose, .. } = setup(2, |o| o == "Object1" || o == "Object5");
    let only_start = vec![p.start.clone()];
    let tip_moves = |goal_step_m: f64| {
        let s = SafePlanSettings {
            model_margin_m: 0.0,
            direction: ssdf_plan::PlanDirection::Forward,
            goal_step_m,
            max_goal_steps: 12,
            ..Default::default()
        };
        let out = plan_safe(&alg_run(&robot, &oracle, &p, &spheres, &only_start, tip, &goal_pose), &s);
        let mut poses = robot.new_poses();
        let at: Vec<_> = out
            .path
            .iter()
            .map(|q| {
                robot.fk(q, &mut poses).unwrap();
                poses.world_from_link(tip).translation.vector
            })
            .collect();
        at.windows(2).map(|w| (w[1] - w[0]).norm()).collect::<Vec<f64>>()
    };
    let limited = tip_moves(0.03);
    assert!(limited.len() >= 10, "the steps must get going: {limited:?}");
    let worst = limited.iter().cloned().fold(0.0, f64::max);
    assert!(worst <= 0.03 * 1.25, "a goal step moved the tip {worst} m (limit 0.03): {limited:?}");
    let free = tip_moves(0.0);
    assert!(free[0] > 0.06, "without the limit the first step should move further: {free:?}");
}

/// The vertical approach ([`ssdf_plan::ApproachSettings::lift_fallback`]) on problem 6, whose
/// grasp cannot be backed out along the gripper axis (the local IK leaves the joint limits
/// within 4 cm): without the fallback no approach is built; with it, every approach state's
/// tip lies on the vertical line above the goal position in the goal's orientation, from the
/// pre-grasp state at least half the asked length up down to the goal configuration itself.
#[test]
fn approach_falls_back_to_a_vertical_line() {
    let Setup { robot, p, spheres, tip, goal_pose, .. } = setup(6, |_| true);
    let world = CollisionWorld::new(&p.noise_free, &spheres, 0.0);
    let plain = ssdf_plan::ApproachSettings { lift_fallback: false, ..Default::default() };
    assert!(ssdf_plan::approach_states(&robot, &world, tip, &p.goal, &goal_pose, &plain).is_none());
    let a = ssdf_plan::ApproachSettings::default();
    let states = ssdf_plan::approach_states(&robot, &world, tip, &p.goal, &goal_pose, &a).expect("a vertical approach");
    assert_eq!(states.last().unwrap(), &p.goal);
    let mut poses = robot.new_poses();
    let mut heights = Vec::new();
    for q in &states {
        robot.fk(q, &mut poses).unwrap();
        let t = poses.world_from_link(tip);
        let d = t.translation.vector - goal_pose.translation.vector;
        assert!((d.x * d.x + d.y * d.y).sqrt() < 2e-3, "off the vertical line by {d:?}");
        assert!(t.rotation.angle_to(&goal_pose.rotation) < 0.02, "orientation off the goal's");
        heights.push(d.z);
    }
    assert!(heights.windows(2).all(|w| w[1] < w[0]), "the tip must come straight down: {heights:?}");
    assert!(heights[0] >= 0.5 * a.distance_m - 1e-3, "approach only {} m long", heights[0]);
}

oracle_double!(
    /// The exact geometry with every distance overstated by 3 cm (1.5 σ): a model that errs the
    /// way a network does where the planner exploits it (optimistic).
    Optimistic,
    |out| out.mean.iter_mut().for_each(|m| *m += 0.03)
);

/// A certifier (`PlanScene::certifier`): planning with a model that overstates every distance by 3 cm
/// (1.5 σ) yields a bound far below the path's Monte-Carlo risk; the same model certified by
/// the exact geometry returns a path whose bound covers its Monte-Carlo risk (an independent
/// estimate) and stays within Δ.
#[test]
fn exact_certification_keeps_the_bound_of_an_optimistic_model() {
    let Setup { robot, p, spheres, cand, oracle, tip, goal_pose } = setup(3, |_| true);
    let s = SafePlanSettings {
        risk_accounting: ssdf_plan::RiskAccounting::Chain,
        direction: ssdf_plan::PlanDirection::Reverse,
        ..Default::default()
    };
    let biased = Optimistic(OracleDistance::new(robot.clone(), p.sensing.sigma_m()));
    let alone = plan_safe(&alg_run(&robot, &biased, &p, &spheres, &cand, tip, &goal_pose), &s);
    let mc_alone = mc(&robot, &p, &alone.path, 8000);
    let certified = ssdf_plan::plan_safe(
        &ssdf_plan::AlgRun {
            scene: ssdf_plan::PlanScene {
                certifier: Some(&oracle),
                ..scene(&robot, &biased, &p, &spheres, tip, &goal_pose)
            },
            candidate: &cand,
        },
        &s,
    );
    let mc_cert = mc(&robot, &p, &certified.path, 8000);
    eprintln!(
        "optimistic alone: {:?}, bound {:.4}, MC {:.4} {:?}; certified: {:?}, {} waypoints, bound {:.4}, MC {:.4} {:?}",
        alone.status,
        alone.risk_bound,
        mc_alone.risk,
        mc_alone.ci95,
        certified.status,
        certified.path.len(),
        certified.risk_bound,
        mc_cert.risk,
        mc_cert.ci95
    );
    assert!(mc_alone.ci95[0] > 2.0 * alone.risk_bound, "the biased model's own bound should fail: {mc_alone:?}");
    assert!(certified.risk_bound <= s.risk_budget + 1e-12);
    assert!((certified.waypoint_risk.iter().sum::<f64>() - certified.risk_bound).abs() < 1e-12);
    assert_deterministically_valid(&robot, &p, &certified.path);
    assert!(mc_cert.risk > 1e-3, "the certified path should carry real risk");
    assert!(
        mc_cert.ci95[0] <= certified.risk_bound,
        "MC {mc_cert:?} above the certified bound {}",
        certified.risk_bound
    );
}

/// Tight budgets on a cluttered problem stop Alg. 1 early: every unsolved run must say why
/// (`failure`) and where (`failed_step`, except when the step limit ran out), keep its bound
/// within Δ (or the goal's own risk, where that alone exceeds Δ), and a solved run must carry
/// no reason.
#[test]
fn failures_name_their_reason_and_keep_the_bound() {
    let Setup { robot, p, spheres, cand, oracle, tip, goal_pose } = setup(0, |_| true);
    let mut reasons = Vec::new();
    for budget in [0.004, 0.008, 0.015, 0.03] {
        let s = SafePlanSettings {
            risk_budget: budget,
            risk_accounting: ssdf_plan::RiskAccounting::Chain,
            direction: ssdf_plan::PlanDirection::Reverse,
            ..Default::default()
        };
        let out = plan_safe(&alg_run(&robot, &oracle, &p, &spheres, &cand, tip, &goal_pose), &s);
        // The run's first waypoint (reversed: the goal configuration, the path's last) is
        // charged whatever its own risk; nothing after it may break Δ.
        let own = *out.waypoint_risk.last().unwrap();
        assert!(out.risk_bound <= budget.max(own) + 1e-12, "bound {} above Δ = {budget} (goal: {own})", out.risk_bound);
        match out.status {
            SafePlanStatus::Solved => assert_eq!(out.failure, None),
            _ => {
                let f = out.failure.expect("an unsolved run names its reason");
                if f != ssdf_plan::SafePlanFailure::StepLimit {
                    assert!(out.failed_step.is_some(), "Δ = {budget}: {f:?} without a failing step");
                }
                reasons.push(f);
            }
        }
    }
    eprintln!("reasons: {reasons:?}");
    assert!(!reasons.is_empty(), "the tight budgets were expected to stop at least one run");
}

/// The chain bound's normals from the robot's exact geometry (`ChainNormals::Geometry`, the
/// default) must be those the exact-distance model's own forward differences give
/// (`ChainNormals::Model` on the oracle, an independent code path: the model interface, its
/// per-shape minimum, the centre distance taken from the pair's margin): the same path and
/// bound. A wrong link, pose or sign in the geometry normals changes the parents and so the
/// bound.
#[test]
fn geometry_normals_equal_the_exact_models_own() {
    let Setup { robot, p, spheres, cand, oracle, tip, goal_pose } = setup(3, |_| true);
    let base = SafePlanSettings {
        risk_accounting: ssdf_plan::RiskAccounting::Chain,
        direction: ssdf_plan::PlanDirection::Reverse,
        ..Default::default()
    };
    assert_eq!(base.chain_normals, ssdf_plan::ChainNormals::Geometry);
    let geo = plan_safe(&alg_run(&robot, &oracle, &p, &spheres, &cand, tip, &goal_pose), &base);
    let s = SafePlanSettings { chain_normals: ssdf_plan::ChainNormals::Model, ..base.clone() };
    let model = plan_safe(&alg_run(&robot, &oracle, &p, &spheres, &cand, tip, &goal_pose), &s);
    // And a bound that does depend on the normals: without parents (Boole) it is larger.
    let s = SafePlanSettings { risk_accounting: ssdf_plan::RiskAccounting::Boole, ..base.clone() };
    let boole = plan_safe(&alg_run(&robot, &oracle, &p, &spheres, &cand, tip, &goal_pose), &s);
    eprintln!(
        "geometry normals: {:?} bound {:.6} ({} waypoints); model normals: {:?} bound {:.6}; Boole: {:?} bound {:.6}",
        geo.status,
        geo.risk_bound,
        geo.path.len(),
        model.status,
        model.risk_bound,
        boole.status,
        boole.risk_bound
    );
    assert_eq!(geo.status, model.status);
    assert!(same_path(&geo.path, &model.path, 1e-6), "paths differ: {:?} vs {:?}", geo.path, model.path);
    assert!((geo.risk_bound - model.risk_bound).abs() <= 1e-9 * geo.risk_bound.max(1e-12));
    assert!(geo.risk_bound > 1e-4, "the problem should carry real risk");
    assert!(boole.risk_bound > 2.0 * geo.risk_bound, "parents should matter here: Boole {}", boole.risk_bound);
}

oracle_double!(
    /// A distance model that knows μ, σ and ∇ₓμ exactly (the oracle's, ∇ₓμ by central
    /// differences of its distances) but whose own ∂μ/∂q is useless (zero): what
    /// `StepGradient::Rigid` needs and `StepGradient::Model` lacks.
    SpatialOnly,
    |out| out.dmean_dq.iter_mut().for_each(|v| *v = 0.0),
    fn eval_pair_jacobians(
        &self,
        q: &[f64],
        points: &[[f64; 3]],
        pairs: &[(usize, usize)],
        out: &mut ssdf_model::DistanceEval,
        grads: &mut ssdf_model::PairGradients,
    ) -> Result<(), ssdf_model::ModelError> {
        self.eval_points(q, points, out)?;
        grads.dof = out.dof;
        grads.dmean_dq = vec![0.0; pairs.len() * out.dof];
        grads.dmean_dx.clear();
        let h = 1e-6;
        let mut e = ssdf_model::DistanceEval::default();
        for &(r, k) in pairs {
            for a in 0..3 {
                let (mut plus, mut minus) = (points[r], points[r]);
                plus[a] += h;
                minus[a] -= h;
                self.0.eval_points(q, &[plus, minus], &mut e)?;
                grads.dmean_dx.push((e.mean(0, k) - e.mean(1, k)) / (2.0 * h));
            }
        }
        Ok(())
    }
);

/// `StepGradient::Rigid` (the default until `docs/history.md`) builds each step's ∂μ/∂q from the model's spatial
/// gradient and the robot's kinematics, −n̂ᵀJ_link(x). Given exact ∇ₓμ and nothing else, it
/// must reproduce the plan that the oracle's own analytic ∂d/∂q gives (an independent code
/// path, checked against finite differences in q in `oracle.rs`): the same path and bound.
/// With `StepGradient::Model` the same wrapper's zero ∂μ/∂q leaves the steps blind to the
/// risk, and the plan differs. A wrong link, point, sign or Jacobian in the rigid form breaks
/// the first comparison.
#[test]
fn rigid_step_gradient_equals_the_exact_one() {
    let Setup { robot, p, spheres, cand, oracle, tip, goal_pose } = setup(3, |_| true);
    let base = SafePlanSettings {
        risk_accounting: ssdf_plan::RiskAccounting::Chain,
        direction: ssdf_plan::PlanDirection::Reverse,
        step_gradient: ssdf_plan::StepGradient::Model,
        ..Default::default()
    };
    let exact = plan_safe(&alg_run(&robot, &oracle, &p, &spheres, &cand, tip, &goal_pose), &base);
    let spatial = SpatialOnly(OracleDistance::new(robot.clone(), p.sensing.sigma_m()));
    let s = SafePlanSettings { step_gradient: ssdf_plan::StepGradient::Rigid, ..base.clone() };
    let rigid = plan_safe(&alg_run(&robot, &spatial, &p, &spheres, &cand, tip, &goal_pose), &s);
    let blind = plan_safe(&alg_run(&robot, &spatial, &p, &spheres, &cand, tip, &goal_pose), &base);
    eprintln!(
        "exact ∂d/∂q: {:?} bound {:.6} ({} waypoints); rigid from ∇ₓμ: {:?} bound {:.6} ({}); zero ∂μ/∂q: {:?} bound {:.6} ({})",
        exact.status,
        exact.risk_bound,
        exact.path.len(),
        rigid.status,
        rigid.risk_bound,
        rigid.path.len(),
        blind.status,
        blind.risk_bound,
        blind.path.len()
    );
    assert_eq!(exact.status, SafePlanStatus::Solved);
    assert_eq!(rigid.status, exact.status);
    assert!(same_path(&rigid.path, &exact.path, 1e-5), "paths differ: {:?} vs {:?}", rigid.path, exact.path);
    assert!((rigid.risk_bound - exact.risk_bound).abs() <= 1e-6 * exact.risk_bound.max(1e-12));
    assert!(exact.risk_bound > 1e-4, "the problem should carry real risk");
    assert!(!same_path(&blind.path, &exact.path, 1e-5), "the zero ∂μ/∂q should change the plan");
}

oracle_double!(
    /// A distance model that knows μ and σ exactly (the oracle's) and refuses to give any
    /// gradient: what `StepGradient::Geometry` needs — it must not ask the model for one.
    ValuesOnly,
    |out| out.dmean_dq.iter_mut().for_each(|v| *v = f64::NAN),
    fn eval_pair_jacobians(
        &self,
        _q: &[f64],
        _points: &[[f64; 3]],
        pairs: &[(usize, usize)],
        _out: &mut ssdf_model::DistanceEval,
        _grads: &mut ssdf_model::PairGradients,
    ) -> Result<(), ssdf_model::ModelError> {
        panic!("StepGradient::Geometry asked the model for {} pair gradients", pairs.len());
    }
);

/// `StepGradient::Geometry` (the default) builds each step's ∂μ/∂q from the robot's exact link
/// normal at the sensed centre and its kinematics, −n̂ᵀJ_link(x), and asks the model only for μ
/// and σ. Given a model with exact μ and σ and no gradients at all, it must reproduce the plan
/// that the oracle's own analytic ∂d/∂q gives (an independent code path, checked against
/// finite differences in q in `oracle.rs`): the same path and bound. A wrong link, point, sign
/// or Jacobian in the geometric form breaks the comparison; a request for model gradients
/// panics in the wrapper.
#[test]
fn geometry_step_gradient_equals_the_exact_one() {
    let Setup { robot, p, spheres, cand, oracle, tip, goal_pose } = setup(3, |_| true);
    let base = SafePlanSettings {
        risk_accounting: ssdf_plan::RiskAccounting::Chain,
        direction: ssdf_plan::PlanDirection::Reverse,
        step_gradient: ssdf_plan::StepGradient::Model,
        ..Default::default()
    };
    assert_eq!(SafePlanSettings::default().step_gradient, ssdf_plan::StepGradient::Geometry);
    let exact = plan_safe(&alg_run(&robot, &oracle, &p, &spheres, &cand, tip, &goal_pose), &base);
    let values = ValuesOnly(OracleDistance::new(robot.clone(), p.sensing.sigma_m()));
    let s = SafePlanSettings { step_gradient: ssdf_plan::StepGradient::Geometry, ..base.clone() };
    let geometry = plan_safe(&alg_run(&robot, &values, &p, &spheres, &cand, tip, &goal_pose), &s);
    eprintln!(
        "exact ∂d/∂q: {:?} bound {:.6} ({} waypoints); geometry normals: {:?} bound {:.6} ({})",
        exact.status,
        exact.risk_bound,
        exact.path.len(),
        geometry.status,
        geometry.risk_bound,
        geometry.path.len()
    );
    assert_eq!(exact.status, SafePlanStatus::Solved);
    assert_eq!(geometry.status, exact.status);
    assert!(same_path(&geometry.path, &exact.path, 1e-5), "paths differ: {:?} vs {:?}", geometry.path, exact.path);
    assert!((geometry.risk_bound - exact.risk_bound).abs() <= 1e-6 * exact.risk_bound.max(1e-12));
    assert!(exact.risk_bound > 1e-4, "the problem should carry real risk");
}

/// `plan_safe_candidates` runs two attempts at a time, each worker taking the next attempt as
/// soon as it is free and stopping those above the lowest solved one; the outcome must be
/// what running them one after the other gives (an independent reference built here from the
/// public pieces: attempt k = RRT-Connect with seed + k to the pre-grasp state of the approach
/// scaled by `ATTEMPT_APPROACH_SCALES[k % 3]`, then Alg. 1 with the risk weight scaled by
/// `ATTEMPT_RISK_WEIGHT_SCALES[k % 2]`): the first solved attempt in order, else the partial
/// path ending nearest the goal, with the same attempt count, seed, path, bound and
/// per-attempt failures. Exact geometry, Δ = 0.02 (tight: measured, problem 3's second and
/// third attempts both solve it — they run together, the third may finish first, and the
/// second must be kept —, problems 9 and 4 are solved by none). Fails when the results are
/// taken in the wrong order, and when the attempts ignore the risk-weight schedule.
#[test]
fn concurrent_attempts_equal_sequential_ones() {
    use rand::SeedableRng;
    for seed in [3u64, 9, 4] {
        let Setup { robot, p, spheres, oracle, tip, goal_pose, .. } = setup(seed, |_| true);
        let s = SafePlanSettings {
            risk_budget: 0.02,
            risk_accounting: ssdf_plan::RiskAccounting::Chain,
            direction: ssdf_plan::PlanDirection::Reverse,
            ..Default::default()
        };
        let (world, _) = ssdf_plan::candidate_world(
            &robot,
            &p.noise_free,
            &spheres,
            &p.start,
            &p.goal,
            ssdf_plan::CANDIDATE_INFLATION_DEFAULT,
        );
        let rrt = RrtSettings { time_limit_s: f64::INFINITY, ..Default::default() };
        let approach = ssdf_plan::ApproachSettings::default();
        let problem = safe_problem(&robot, &oracle, &p, &spheres, &world, tip, &goal_pose);
        let attempts = 6;
        let options = ssdf_plan::CandidateOptions {
            first: None,
            seed: 0,
            max_attempts: attempts,
            rrt: &rrt,
            approach: Some(&approach),
        };
        let multi = ssdf_plan::plan_safe_candidates(&problem, &options, &s);
        // The reference, one attempt after the other.
        let mut failures = Vec::new();
        let mut best: Option<(usize, ssdf_plan::SafePlanOutcome)> = None;
        for k in 0..attempts {
            let a = ssdf_plan::ApproachSettings {
                distance_m: approach.distance_m * ssdf_plan::ATTEMPT_APPROACH_SCALES[k % 3],
                ..approach.clone()
            };
            let states = ssdf_plan::approach_states(&robot, &world, tip, &p.goal, &goal_pose, &a).expect("approach");
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(k as u64);
            let cand = ssdf_plan::plan_to_approach(&robot, &world, &p.start, &states, &rrt, &mut rng);
            assert_eq!(cand.status, RrtStatus::Solved);
            // Attempt k's risk weight: h × [1, 3][k % 2].
            let sk = SafePlanSettings {
                risk_weight: s.risk_weight * ssdf_plan::ATTEMPT_RISK_WEIGHT_SCALES[k % 2],
                ..s.clone()
            };
            let out = ssdf_plan::plan_safe(&alg_run(&robot, &oracle, &p, &spheres, &cand.path, tip, &goal_pose), &sk);
            failures.extend(out.failure);
            let solved = out.status == SafePlanStatus::Solved;
            let key = |o: &ssdf_plan::SafePlanOutcome| (o.reversed, o.final_position_error_m);
            if solved || best.as_ref().is_none_or(|(_, b)| key(&out) < key(b)) {
                best = Some((k, out));
            }
            if solved {
                break;
            }
        }
        let (k, reference) = best.expect("a candidate");
        eprintln!(
            "problem {seed}: reference keeps attempt {} ({:?}, bound {:.5}); concurrent: seed {} after {} attempts ({:?}, bound {:.5})",
            k + 1,
            reference.status,
            reference.risk_bound,
            multi.seed,
            multi.attempts,
            multi.outcome.status,
            multi.outcome.risk_bound
        );
        assert_eq!(multi.seed, k as u64);
        assert_eq!(multi.outcome.status, reference.status);
        let tried = if reference.status == SafePlanStatus::Solved { k + 1 } else { attempts };
        assert_eq!(multi.attempts, tried);
        assert_eq!(multi.attempt_failures, failures);
        assert_eq!(multi.outcome.path, reference.path);
        assert_eq!(multi.outcome.risk_bound, reference.risk_bound);
        assert!(multi.wall_time_s > 0.0 && multi.wall_time_s.is_finite());
    }
}

oracle_double!(
    /// The exact geometry with every σ widened by half: a σ head that also carries a model's own
    /// error (σ² ≈ σ*² + e²).
    WideSigma, |out| out.std.iter_mut().for_each(|s| *s *= 1.5));

/// `PairSigma::Sensing` replaces the model's σ by the problem's sensing σ in every tail the
/// planner takes (screening, the steps, the bound): with a model whose μ is exact and whose σ
/// is 1.5× too wide, it must give exactly the oracle's plan (same path, same bound), while
/// the model's own σ gives a larger bound. Fails when any of the three uses keeps the model's σ.
#[test]
fn sensing_sigma_replaces_the_models_sigma_everywhere() {
    let Setup { robot, p, spheres, cand, oracle, tip, goal_pose } = setup(3, |_| true);
    let sigma = p.sensing.sigma_m();
    let base = SafePlanSettings {
        risk_accounting: ssdf_plan::RiskAccounting::Chain,
        direction: ssdf_plan::PlanDirection::Reverse,
        ..Default::default()
    };
    assert_eq!(base.pair_sigma, ssdf_plan::PairSigma::Model);
    let exact = plan_safe(&alg_run(&robot, &oracle, &p, &spheres, &cand, tip, &goal_pose), &base);
    let wide = WideSigma(OracleDistance::new(robot.clone(), sigma));
    let own = plan_safe(&alg_run(&robot, &wide, &p, &spheres, &cand, tip, &goal_pose), &base);
    let s = SafePlanSettings { pair_sigma: ssdf_plan::PairSigma::Sensing { sigma_m: sigma }, ..base.clone() };
    assert!(s.validate().is_ok());
    let sensed = plan_safe(&alg_run(&robot, &wide, &p, &spheres, &cand, tip, &goal_pose), &s);
    eprintln!(
        "exact: {:?} bound {:.6}; model σ × 1.5: {:?} bound {:.6}; sensing σ: {:?} bound {:.6}",
        exact.status, exact.risk_bound, own.status, own.risk_bound, sensed.status, sensed.risk_bound
    );
    assert_eq!(exact.status, SafePlanStatus::Solved);
    assert_eq!(sensed.status, exact.status);
    assert!(same_path(&sensed.path, &exact.path, 1e-9), "paths differ");
    assert!((sensed.risk_bound - exact.risk_bound).abs() <= 1e-9 * exact.risk_bound.max(1e-12));
    assert!(own.risk_bound > 1.5 * exact.risk_bound, "a wider σ should raise the bound");
    let bad = SafePlanSettings { pair_sigma: ssdf_plan::PairSigma::Sensing { sigma_m: 0.0 }, ..base };
    assert!(bad.validate().unwrap_err().to_string().contains("pair_sigma"));
}

/// `setup(2, Object1 | Object5)` with one more sensed sphere (radius 2 cm) in front of the
/// Fetch base, below the table, `gap_m` from the base's front sphere (base frame (0.08, 0.06,
/// 0.16), radius 0.22 m): a risk that no distance link sees — the base never moves.
fn setup_with_sphere_at_base(gap_m: f64) -> Setup {
    let mut s = setup(2, |o| o == "Object1" || o == "Object5");
    // |c − (0.08, ±0.06, 0.16)| = 0.22 + 0.02 + gap along x.
    let x = 0.08 + ((0.24 + gap_m).powi(2) - 0.06f64.powi(2)).sqrt();
    s.p.sensed_spheres.push(ssdf_scene::SensedSphere { centre: [x, 0.0, 0.16], radius_m: 0.02, object: "wall".into() });
    s.spheres = s.p.sphere_list();
    s
}

/// The bound covers the whole robot, as `ssdf risk` does: a sensed sphere 3.8 cm in front of
/// the base (which no distance link models) carries a few per cent of collision probability at
/// every state. The planner's bound must cover the path's Monte-Carlo risk (independent: every
/// one of the 111 robot spheres, every state at the checker's resolution) — with the 11
/// distance links alone it was the bound of the problem without that sphere (≈ 0.01).
#[test]
fn bound_covers_a_sphere_near_the_base() {
    let Setup { robot, p, spheres, cand, oracle, tip, goal_pose } = setup_with_sphere_at_base(0.038);
    let start_mc = mc(&robot, &p, std::slice::from_ref(&p.start), 20_000);
    assert!(start_mc.ci95[0] > 0.01, "the sphere at the base must carry risk at the start: {start_mc:?}");
    let s = SafePlanSettings { risk_accounting: ssdf_plan::RiskAccounting::Chain, ..Default::default() };
    let out = plan_safe(&alg_run(&robot, &oracle, &p, &spheres, &cand, tip, &goal_pose), &s);
    assert_eq!(out.status, SafePlanStatus::Solved, "{:?} at step {:?}", out.status, out.failed_step);
    let mc = mc(&robot, &p, &out.path, 20_000);
    eprintln!(
        "sphere at the base: start MC {:.4} {:?}; path bound {:.4}, MC {:.4} {:?}",
        start_mc.risk, start_mc.ci95, out.risk_bound, mc.risk, mc.ci95
    );
    assert!(mc.ci95[0] <= out.risk_bound, "MC risk {mc:?} above the bound {}", out.risk_bound);
    assert!(start_mc.ci95[0] <= out.risk_bound, "the bound {} misses the start's own risk", out.risk_bound);
}

/// A start whose own risk exceeds Δ (a sensed sphere 5 mm from the base: MC risk ≈ 0.4 at the
/// start alone) is reported as such before any planning, with the start's bound.
#[test]
fn start_above_budget_is_reported_before_planning() {
    let Setup { robot, p, spheres, cand, oracle, tip, goal_pose } = setup_with_sphere_at_base(0.005);
    let start_mc = mc(&robot, &p, std::slice::from_ref(&p.start), 20_000);
    assert!(start_mc.ci95[0] > 0.1, "{start_mc:?}");
    let world = CollisionWorld::new(&p.noise_free, &spheres, 0.0);
    let rrt = RrtSettings { time_limit_s: f64::INFINITY, ..Default::default() };
    let problem = safe_problem(&robot, &oracle, &p, &spheres, &world, tip, &goal_pose);
    let options =
        ssdf_plan::CandidateOptions { first: Some(&cand), seed: 0, max_attempts: 6, rrt: &rrt, approach: None };
    let s = SafePlanSettings { risk_accounting: ssdf_plan::RiskAccounting::Chain, ..Default::default() };
    let multi = ssdf_plan::plan_safe_candidates(&problem, &options, &s);
    assert_eq!(multi.outcome.status, SafePlanStatus::Infeasible);
    assert_eq!(multi.outcome.failure, Some(ssdf_plan::SafePlanFailure::StartAboveBudget));
    assert_eq!(multi.attempts, 0, "nothing is planned");
    assert!(multi.start_bound >= start_mc.ci95[0], "start bound {} below its MC risk {start_mc:?}", multi.start_bound);
    assert!(multi.start_bound > s.risk_budget);
}

/// The bound covers every state `ssdf risk` checks, not only the waypoints. A candidate that is
/// not densified (spacing π) and steps as long as the trust box allows (π) make each segment
/// long; a sensed sphere 2 cm from the robot at the middle of the longest segment is seen only
/// by the states between its waypoints. With [`ssdf_plan::BoundStates::Waypoints`] (the
/// paper's sum) the bound misses it; with the default, every solved path's Monte-Carlo risk
/// (independent: every state at the checker's resolution) is within its bound.
#[test]
fn bound_covers_the_states_between_waypoints() {
    let Setup { robot, mut p, cand, oracle, tip, goal_pose, .. } = setup(2, |o| o == "Object1" || o == "Object5");
    // The candidate segment whose middle state is farthest (tip) from both its ends.
    let mut poses = robot.new_poses();
    let mut tip_at = |q: &[f64]| {
        robot.fk(q, &mut poses).unwrap();
        poses.world_from_link(tip).translation.vector
    };
    let (mut best, mut mid_q) = (0.0, cand[0].clone());
    for w in cand.windows(2) {
        let m: Vec<f64> = w[0].iter().zip(&w[1]).map(|(a, b)| 0.5 * (a + b)).collect();
        let (a, b, c) = (tip_at(&w[0]), tip_at(&w[1]), tip_at(&m));
        let away = (c - a).norm().min((c - b).norm());
        if away > best {
            best = away;
            mid_q = m;
        }
    }
    assert!(best > 0.1, "the longest segment's middle is only {best} m from its ends");
    // A sphere (radius 2 cm) 2 cm above the robot's geometry at that middle state.
    let mut poses = robot.new_poses();
    robot.fk(&mid_q, &mut poses).unwrap();
    let base = nalgebra::Point3::from(poses.world_from_link(tip).translation.vector);
    let gap = |c: &nalgebra::Point3<f64>| {
        (0..robot.links().len())
            .filter(|&l| !robot.links()[l].shapes.is_empty())
            .map(|l| robot.signed_distance(&poses, l, c))
            .fold(f64::INFINITY, f64::min)
            - 0.02
    };
    let mut c = base;
    while gap(&c) < 0.02 {
        c.z += 0.002;
    }
    p.sensed_spheres.push(ssdf_scene::SensedSphere { centre: c.coords.into(), radius_m: 0.02, object: "mid".into() });
    let spheres = p.sphere_list();
    let plan = |bound_states| {
        let s = SafePlanSettings {
            risk_accounting: ssdf_plan::RiskAccounting::Chain,
            waypoint_spacing_rad: std::f64::consts::PI,
            trust_region: std::f64::consts::PI,
            bound_states,
            ..Default::default()
        };
        plan_safe(&alg_run(&robot, &oracle, &p, &spheres, &cand, tip, &goal_pose), &s)
    };
    let waypoints = plan(ssdf_plan::BoundStates::Waypoints);
    let mc_w = mc(&robot, &p, &waypoints.path, 20_000);
    let checked = plan(ssdf_plan::BoundStates::Checked);
    let mc_c = mc(&robot, &p, &checked.path, 20_000);
    eprintln!(
        "waypoints only: {:?}, bound {:.4}, MC {:.4} {:?}; checked states: {:?}, bound {:.4}, MC {:.4} {:?}",
        waypoints.status,
        waypoints.risk_bound,
        mc_w.risk,
        mc_w.ci95,
        checked.status,
        checked.risk_bound,
        mc_c.risk,
        mc_c.ci95
    );
    assert!(mc_w.ci95[0] > waypoints.risk_bound, "setup: the waypoints-only bound should miss the sphere");
    assert!(mc_c.ci95[0] <= checked.risk_bound, "MC {mc_c:?} above the bound {}", checked.risk_bound);
}

/// The exact geometry as a distance model is a bound only shape by shape: a sensed sphere 5 mm
/// behind the Fetch torso, between two of its spheres (a concave junction of the union), has a
/// Monte-Carlo risk above the tail of its distance to the torso link (the per-link oracle's
/// pair), but within the bound of [`ssdf_plan::WholeRobotModel::exact_shapes`] (one pair per
/// shape), which `--model oracle` and `--certify exact` use.
#[test]
fn exact_shapes_bound_a_sphere_at_a_concave_junction() {
    let Setup { robot, mut p, oracle, tip, goal_pose, .. } = setup(2, |o| o == "Object1" || o == "Object5");
    let torso = robot.link_index("torso_lift_link").unwrap();
    let mut poses = robot.new_poses();
    robot.fk(&p.start, &mut poses).unwrap();
    // Torso spheres 0 and 1: (−0.1, ∓0.05, 0.15), radius 0.15 (link frame); the sensed sphere
    // (radius 2 cm) behind their junction, 5 mm from both.
    let t = (0.175f64.powi(2) - 0.05f64.powi(2)).sqrt();
    let c = poses.world_from_link(torso) * nalgebra::Point3::new(-0.1 - t, 0.0, 0.15);
    p.sensed_spheres.push(ssdf_scene::SensedSphere {
        centre: c.coords.into(),
        radius_m: 0.02,
        object: "junction".into(),
    });
    let spheres = p.sphere_list();
    let start_mc = mc(&robot, &p, std::slice::from_ref(&p.start), 20_000);
    let world = CollisionWorld::new(&p.noise_free, &spheres, 0.0);
    let exact = ssdf_plan::WholeRobotModel::exact_shapes(&robot, p.sensing.sigma_m());
    let bound = |model: &dyn ssdf_model::DistanceModel| {
        let problem = safe_problem(&robot, model, &p, &spheres, &world, tip, &goal_pose);
        ssdf_plan::endpoint_bounds(&problem, &SafePlanSettings::default()).unwrap().0
    };
    let (per_link, per_shape) = (bound(&oracle), bound(&exact));
    eprintln!(
        "junction: start MC {:.4} {:?}; bound per link {per_link:.4}, per shape {per_shape:.4}",
        start_mc.risk, start_mc.ci95
    );
    assert!(per_link < start_mc.ci95[0], "setup: the per-link tail should miss the junction");
    assert!(per_shape >= start_mc.ci95[0], "per-shape bound {per_shape} below MC {start_mc:?}");
}
