//! One run of Alg. 1 along a candidate, forward or from the goal back.

use super::*;

/// What every run of Alg. 1 on one problem shares: the robot, the distance model(s), the
/// sensed and noise-free obstacles, and the tip's goal.
#[derive(Clone, Copy)]
pub struct PlanScene<'a> {
    /// The robot.
    pub robot: &'a RobotModel,
    /// The stochastic distance model that linearises the CCIK steps (Prob. 2's μ, σ, ∂μ/∂q).
    pub model: &'a dyn DistanceModel,
    /// A second model that settles the risk ledger — every waypoint's fresh evaluation, hence
    /// the budgeted and reported bound — while `model` chooses the steps (with the exact
    /// geometry, the bound no longer depends on a network's errors); `None` = `model` does both
    /// (the paper).
    pub certifier: Option<&'a dyn DistanceModel>,
    /// Sensed spheres (observed centre in the world, radius m).
    pub spheres: &'a [([f64; 3], f64)],
    /// The sensing σ of the spheres' centres (m): the links the model does not cover are
    /// bounded from the exact geometry with it ([`crate::whole_robot`]).
    pub sensing_sigma_m: f64,
    /// Noise-free obstacles (the table).
    pub noise_free: &'a [Obstacle],
    /// The tip link whose pose Alg. 1 tracks.
    pub tip: usize,
    /// The tip's target pose at the end.
    pub goal_pose: &'a Isometry3<f64>,
}

/// One run of Alg. 1: the scene and the candidate it follows.
#[derive(Clone, Copy)]
pub struct AlgRun<'a> {
    /// The robot, models, obstacles and goal.
    pub scene: PlanScene<'a>,
    /// A collision-free candidate path from the start to the goal configuration.
    pub candidate: &'a [Vec<f64>],
}

/// Runs Alg. 1 once along `run.candidate` (in `settings.direction`).
pub fn plan_safe(run: &AlgRun, settings: &SafePlanSettings) -> SafePlanOutcome {
    plan_safe_cancellable(run, settings, &|| false)
}

/// [`plan_safe`] that stops at its next waypoint once `cancel` returns true (status
/// [`SafePlanStatus::GoalNotReached`], the partial path so far: a run whose outcome will not be
/// used).
pub(super) fn plan_safe_cancellable(
    run: &AlgRun,
    settings: &SafePlanSettings,
    cancel: &(dyn Fn() -> bool + Sync),
) -> SafePlanOutcome {
    let inputs = AlgInputs { run: *run, settings, cancel };
    let run = |reverse| plan_safe_one(&inputs, reverse);
    match settings.direction {
        PlanDirection::Forward => run(false),
        PlanDirection::Reverse => run(true),
        PlanDirection::Both => {
            let back = run(true);
            if back.status == SafePlanStatus::Solved || cancel() {
                return back;
            }
            let mut fwd = run(false);
            fwd.total_time_s += back.total_time_s;
            fwd.model_time_s += back.model_time_s;
            fwd.ccik_time_s += back.ccik_time_s;
            fwd
        }
    }
}

/// Joint-space weight of the steps that drive a reversed plan onto the start configuration.
pub(super) const REVERSE_JOINT_WEIGHT: f64 = 100.0;
/// A reversed plan within this of the start configuration (rad, every joint) steps onto it.
pub(super) const REVERSE_SNAP_RAD: f64 = 1e-3;

/// The inputs of [`plan_safe_one`]: the run, its settings, its cancellation.
#[derive(Clone, Copy)]
pub(super) struct AlgInputs<'a> {
    pub(super) run: AlgRun<'a>,
    pub(super) settings: &'a SafePlanSettings,
    /// Stops the run at its next waypoint once true (its outcome will not be used).
    pub(super) cancel: &'a (dyn Fn() -> bool + Sync),
}

/// One run of Alg. 1 in one direction ([`PlanDirection`]).
pub(super) fn plan_safe_one(inputs: &AlgInputs, reverse: bool) -> SafePlanOutcome {
    let AlgInputs {
        run:
            AlgRun {
                scene: PlanScene { robot, model, certifier, spheres, sensing_sigma_m, noise_free, tip, goal_pose },
                candidate,
            },
        settings,
        cancel,
    } = *inputs;
    let t_total = Instant::now();
    let n = robot.dof();
    // Every link with collision geometry is bounded: the distance links by the model, the
    // others by the exact geometry ([`crate::whole_robot`]).
    let whole = WholeRobotModel::wrap(robot, model, sensing_sigma_m);
    let whole_cert = certifier.and_then(|c| WholeRobotModel::wrap(robot, c, sensing_sigma_m));
    let model: &dyn DistanceModel = whole.as_ref().map_or(model, |w| w as &dyn DistanceModel);
    let certifier: Option<&dyn DistanceModel> = whole_cert.as_ref().map(|w| w as &dyn DistanceModel).or(certifier);
    let new_planner = |model| Planner::new(robot, model, spheres, noise_free, settings);
    let mut planner = new_planner(model);
    // The certifier's own evaluations settle the ledger (see [`PlanScene::certifier`]).
    let mut cert_planner = certifier.map(new_planner);
    let certified = cert_planner.is_some();
    let mut way = densify(candidate, settings.waypoint_spacing_rad);
    if reverse {
        way.reverse();
    }
    // The goal configuration: the candidate's end (the first waypoint when reversed).
    let goal_q = if reverse { way[0].clone() } else { way[way.len() - 1].clone() };
    let end_q = way[way.len() - 1].clone();
    let bounds = robot.group_bounds();
    let limited: Vec<bool> = robot.group().iter().map(|&j| robot.joints()[j].limits.is_some()).collect();
    let mut poses = robot.new_poses();
    let mut target_poses = robot.new_poses();
    let deterministic = ssdf_scene::CollisionWorld::new(noise_free, &[], 0.0);
    let mut check_poses = robot.new_poses();
    let mut jac = Matrix6xX::zeros(n);
    let mut q = way[0].clone();
    let mut path = vec![q.clone()];
    let mut waypoint_risk = vec![0.0];
    let mut spent = 0.0;
    let chain = if settings.risk_accounting == RiskAccounting::ChainPrevious {
        ChainBound::previous_only()
    } else {
        ChainBound::new()
    };
    let mut ledger = Ledger { chain, mode: settings.risk_accounting, budget: settings.risk_budget };
    let mut ccik_times = Vec::new();
    let mut pairs_total = 0usize;
    let d_diag = [
        settings.position_weight,
        settings.position_weight,
        settings.position_weight,
        settings.orientation_weight,
        settings.orientation_weight,
        settings.orientation_weight,
    ];
    let mut status = SafePlanStatus::GoalNotReached;
    let mut failed_step = None;
    let mut failure = None;
    let total_steps = way.len() - 1 + settings.max_goal_steps;
    // The goal configuration's clearances (the candidate ends there).
    robot.fk_unchecked(&goal_q, &mut target_poses);
    let goal_clearance = planner.clearances(&target_poses);
    // The start's own risk.
    robot.fk_unchecked(&q, &mut poses);
    let mut cur = planner.evaluate(&q, &poses, true);
    pairs_total += cur.pairs.len();
    match cert_planner.as_mut() {
        Some(c) => ledger.settle(&[], &c.evaluate(&q, &poses, false), &mut waypoint_risk, &mut spent, true),
        None => ledger.settle(&[], &cur, &mut waypoint_risk, &mut spent, false),
    };
    // Backtracking: a step whose new waypoint's fresh bound breaks the budget is retried from
    // the same waypoint with its risk allowance halved, up to MAX_RETRIES times.
    let mut shrink = 1.0;
    let mut retries = 0usize;
    let mut iterations = 0usize;
    loop {
        let i = path.len() - 1; // the current waypoint's index
        if i >= total_steps || iterations >= total_steps + 4 * MAX_RETRIES || cancel() {
            break;
        }
        iterations += 1;
        robot.fk_unchecked(&q, &mut poses);
        // Target: the next candidate waypoint's tip pose, then the goal pose.
        let following = i + 1 < way.len();
        let target = if following {
            robot.fk_unchecked(&way[i + 1], &mut target_poses);
            *target_poses.world_from_link(tip)
        } else {
            *goal_pose
        };
        let err = pose_error(poses.world_from_link(tip), goal_pose);
        let pos_err = (err[0] * err[0] + err[1] * err[1] + err[2] * err[2]).sqrt();
        let rot_err = (err[3] * err[3] + err[4] * err[4] + err[5] * err[5]).sqrt();
        // Reversed, after the candidate: within REVERSE_SNAP_RAD of the start, step onto it.
        let snap = reverse && !following && q.iter().zip(&end_q).all(|(a, b)| (a - b).abs() <= REVERSE_SNAP_RAD);
        if !following
            && !reverse
            && pos_err <= settings.goal_position_tolerance_m
            && rot_err <= settings.goal_orientation_tolerance_rad
        {
            status = SafePlanStatus::Solved;
            break;
        }
        let remaining = settings.risk_budget - spent;
        if remaining <= 0.0 {
            status = SafePlanStatus::Infeasible;
            failure = Some(SafePlanFailure::BudgetSpent);
            failed_step = Some(i);
            break;
        }
        let mut b = pose_error(poses.world_from_link(tip), &target);
        if !following && settings.goal_step_m > 0.0 {
            let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
            let scale = (settings.goal_step_m / norm(&b[..3]).max(1e-12))
                .min(settings.goal_step_rad / norm(&b[3..]).max(1e-12))
                .min(1.0);
            b.iter_mut().for_each(|x| *x *= scale);
        }
        let p_tip = Point3::from(poses.world_from_link(tip).translation.vector);
        robot.jacobian(&poses, tip, &p_tip, &mut jac);
        let j = DMatrix::from_column_slice(6, n, jac.as_slice());
        let (p_quad, p_lin) = if reverse && !following {
            // Joint-space tracking of the start: min Δqᵀ(w_q I)Δq + W‖Δq − (q_start − q)‖².
            let w = REVERSE_JOINT_WEIGHT;
            let p = DMatrix::from_diagonal_element(n, n, 2.0 * (settings.joint_weight + w));
            let lin = nalgebra::DVector::from_iterator(n, end_q.iter().zip(&q).map(|(a, b)| -2.0 * w * (a - b)));
            (p, lin)
        } else {
            let (mut p, mut lin) = CcikProblem::tracking(&vec![settings.joint_weight; n], &d_diag, &j, &b);
            if following && settings.candidate_weight > 0.0 {
                // + w_c‖q + Δq − q^c_{j+1}‖²: stay near the candidate's configuration.
                let w = settings.candidate_weight;
                for k in 0..n {
                    p[(k, k)] += 2.0 * w;
                    lin[k] -= 2.0 * w * (way[i + 1][k] - q[k]);
                }
            }
            (p, lin)
        };
        let mut lower = vec![0.0; n];
        let mut upper = vec![0.0; n];
        // A retried step also shrinks its trust box: its linearisation was too coarse.
        let tr = settings.trust_region * shrink;
        for k in 0..n {
            if limited[k] {
                lower[k] = (-tr).max(bounds[k].0 - q[k]).min(-1e-9);
                upper[k] = tr.min(bounds[k].1 - q[k]).max(1e-9);
            } else {
                lower[k] = -tr;
                upper[k] = tr;
            }
        }
        // Rows only for shapes closer than ROW_DISTANCE_M + tr/2: a heuristic reach for one step
        // (linearised rows are approximate anyway); no final path in the 50-problem benchmark
        // touched the table or itself (MC risk < 1 on all of them).
        let reach_all = tr * 0.5;
        let rows = planner.obstacle_rows(&poses, reach_all, &goal_clearance);
        // The step's allowance for its linearised Boole sum. Boole accounting: the remaining
        // budget. Chain accounting: the next waypoint pays only what its events add to the
        // chain, so its Boole sum may exceed the remaining budget by about the current
        // waypoint's own (already paid) sum; the fresh settlement below enforces the budget.
        let carry = match settings.risk_accounting {
            RiskAccounting::Boole => 0.0,
            RiskAccounting::Chain | RiskAccounting::ChainPrevious => cur.fresh_risk - cur.culled_mass,
        };
        let budget = ((remaining + carry) * shrink.max(0.25) - cur.culled_mass).max(0.0);
        let prob = CcikProblem {
            p_quad,
            p_lin,
            h: if following { settings.risk_weight } else { settings.goal_risk_weight },
            pairs: cur.pairs.clone(),
            lower,
            upper,
            rows,
            budget,
            bound: settings.bound,
        };
        let (dq, step_risk) = if snap {
            (end_q.iter().zip(&q).map(|(a, b)| a - b).collect::<Vec<f64>>(), 0.0)
        } else {
            let t0 = Instant::now();
            let sol = solve_ccik(&prob, &settings.ccik);
            ccik_times.push(t0.elapsed().as_secs_f64());
            if sol.status == CcikStatus::Infeasible {
                status = SafePlanStatus::Infeasible;
                failure = Some(SafePlanFailure::StepInfeasible);
                failed_step = Some(i);
                break;
            }
            (sol.dq, sol.risk)
        };
        // The box keeps a 1e-9 sliver beyond a limit the waypoint sits on (the barrier needs an
        // interior): clamp, so no waypoint leaves the joint limits.
        let q_new: Vec<f64> = q
            .iter()
            .zip(&dq)
            .enumerate()
            .map(|(k, (a, d))| if limited[k] { (a + d).clamp(bounds[k].0, bounds[k].1) } else { a + d })
            .collect();
        // The deterministic rows hold to first order only: a step whose segment touches a
        // noise-free obstacle or the robot itself (at the collision checker's resolution) is
        // retried with half the trust box, like one whose new waypoint breaks the budget.
        let accepted = deterministic.motion_valid(robot, &q, &q_new, &mut check_poses) && {
            robot.fk_unchecked(&q_new, &mut poses);
            let ev = planner.evaluate(&q_new, &poses, true);
            pairs_total += ev.pairs.len();
            // The states between q and q_new that `ssdf risk` checks (the segment as the
            // returned path holds it: reversed runs are returned end first), for the bound.
            let (from, to) = if reverse { (&q_new, &q) } else { (&q, &q_new) };
            let steps = match settings.bound_states {
                BoundStates::Checked => ssdf_scene::segment_steps(from, to, ssdf_scene::MOTION_RESOLUTION),
                BoundStates::Waypoints => 1,
            };
            let bounder = cert_planner.as_mut().unwrap_or(&mut planner);
            let between: Vec<Step> = (1..steps)
                .map(|i| {
                    let t = i as f64 / steps as f64;
                    let s: Vec<f64> = from.iter().zip(to.iter()).map(|(a, b)| a + t * (b - a)).collect();
                    robot.fk_unchecked(&s, &mut check_poses);
                    bounder.evaluate(&s, &check_poses, false)
                })
                .collect();
            robot.fk_unchecked(&q_new, &mut poses);
            // Provisional: the step's linearised bound; settled on the fresh evaluation.
            waypoint_risk.push(step_risk + cur.culled_mass);
            spent += step_risk + cur.culled_mass;
            let before = spent - waypoint_risk[waypoint_risk.len() - 1];
            let settled = match cert_planner.as_mut() {
                Some(c) => {
                    let end = c.evaluate(&q_new, &poses, false);
                    ledger.settle(&between, &end, &mut waypoint_risk, &mut spent, certified)
                }
                None => ledger.settle(&between, &ev, &mut waypoint_risk, &mut spent, false),
            };
            if settled {
                q = q_new;
                path.push(q.clone());
                cur = ev;
                true
            } else {
                // The new waypoint's fresh bound breaks the budget: drop it, so the path keeps
                // its bound within Δ.
                waypoint_risk.pop();
                spent = before;
                false
            }
        };
        if accepted && snap {
            status = SafePlanStatus::Solved;
            break;
        } else if accepted {
            shrink = 1.0;
            retries = 0;
        } else if snap {
            status = SafePlanStatus::Infeasible;
            failure = Some(SafePlanFailure::StartUnreachable);
            failed_step = Some(i);
            break;
        } else {
            if retries >= MAX_RETRIES {
                status = SafePlanStatus::Infeasible;
                failure = Some(SafePlanFailure::RetriesExhausted);
                failed_step = Some(i);
                break;
            }
            retries += 1;
            shrink *= 0.5;
        }
    }
    if status == SafePlanStatus::GoalNotReached {
        failure = Some(SafePlanFailure::StepLimit);
    }
    let model_error = planner.model_error.take().or_else(|| cert_planner.as_mut().and_then(|c| c.model_error.take()));
    if model_error.is_some() {
        status = SafePlanStatus::Infeasible;
        failure = Some(SafePlanFailure::ModelError);
    }
    if reverse {
        path.reverse();
        waypoint_risk.reverse();
        failed_step = failed_step.map(|f| path.len() - 1 - f.min(path.len() - 1));
    }
    let err = if reverse && status != SafePlanStatus::Solved {
        // The loose end (the first waypoint) against the start's tip pose.
        robot.fk_unchecked(&end_q, &mut target_poses);
        robot.fk_unchecked(&path[0], &mut poses);
        pose_error(poses.world_from_link(tip), target_poses.world_from_link(tip))
    } else {
        robot.fk_unchecked(&path[path.len() - 1], &mut poses);
        pose_error(poses.world_from_link(tip), goal_pose)
    };
    let steps = ccik_times.len();
    SafePlanOutcome {
        status,
        risk_bound: waypoint_risk.iter().sum(),
        path,
        waypoint_risk,
        failed_step,
        failure,
        final_position_error_m: (err[0] * err[0] + err[1] * err[1] + err[2] * err[2]).sqrt(),
        final_orientation_error_rad: (err[3] * err[3] + err[4] * err[4] + err[5] * err[5]).sqrt(),
        steps,
        model_time_s: planner.model_time + cert_planner.as_ref().map_or(0.0, |c| c.model_time),
        ccik_time_s: ccik_times.iter().sum(),
        ccik_step_times_s: ccik_times,
        total_time_s: t_total.elapsed().as_secs_f64(),
        mean_pairs_per_step: pairs_total as f64 / (steps.max(1)) as f64,
        reversed: reverse,
        model_error,
    }
}
