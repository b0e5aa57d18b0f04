//! The multi-attempt driver: candidates (RRT-Connect, the straight approach), Alg. 1 on each
//! until one is solved, the endpoints' own bounds.

use super::*;

/// The problem [`plan_safe_candidates`] plans: the scene, the candidates' world, the endpoints.
#[derive(Clone, Copy)]
pub struct SafePlanProblem<'a> {
    /// The robot, models, obstacles and goal pose.
    pub scene: PlanScene<'a>,
    /// The candidate planner's collision world (sensed spheres at the candidate inflation).
    pub world: &'a ssdf_scene::CollisionWorld,
    /// Start configuration (planning group).
    pub start: &'a [f64],
    /// Goal configuration.
    pub goal: &'a [f64],
}

/// How [`plan_safe_candidates`] makes its candidates.
#[derive(Clone, Copy)]
pub struct CandidateOptions<'a> {
    /// A candidate already planned to the goal with `seed`, used where no straight approach is
    /// asked for or built; `None` = planned here when needed.
    pub first: Option<&'a [Vec<f64>]>,
    /// RRT-Connect seed of the first attempt (attempt k uses seed + k).
    pub seed: u64,
    /// Alg. 1 attempts (≥ 1).
    pub max_attempts: usize,
    /// RRT-Connect settings.
    pub rrt: &'a crate::RrtSettings,
    /// The straight approach to the goal, if wanted.
    pub approach: Option<&'a crate::ApproachSettings>,
}

/// The settings attempt `k` of [`plan_safe_candidates`] runs Alg. 1 with: `settings` with the
/// risk weight scaled by [`ATTEMPT_RISK_WEIGHT_SCALES`]`[k % 2]`.
pub fn attempt_settings(settings: &SafePlanSettings, k: usize) -> SafePlanSettings {
    SafePlanSettings {
        risk_weight: settings.risk_weight * ATTEMPT_RISK_WEIGHT_SCALES[k % ATTEMPT_RISK_WEIGHT_SCALES.len()],
        ..settings.clone()
    }
}

/// The world the proposed planner's candidates are planned in: the sensed spheres with radii ×
/// (1 + `inflation`), or, where the start or the goal configuration touches those inflated
/// spheres (a grasp goal beside its object: 30 of MotionBenchMaker's 50 `table_pick` goals
/// at 0.4, 16 even at 0), half that inflation, then none. Returns the world and the inflation
/// used. Inflation is a preference for clearance, never a reason to find no candidate: with 0
/// the endpoints may still be invalid, and RRT-Connect reports that.
pub fn candidate_world(
    robot: &RobotModel,
    noise_free: &[ssdf_scene::Obstacle],
    spheres: &[([f64; 3], f64)],
    start: &[f64],
    goal: &[f64],
    inflation: f64,
) -> (ssdf_scene::CollisionWorld, f64) {
    let mut poses = robot.new_poses();
    for inf in [inflation, 0.5 * inflation] {
        if inf <= 0.0 {
            break;
        }
        let w = ssdf_scene::CollisionWorld::new(noise_free, spheres, inf);
        if w.config_valid(robot, start, &mut poses) && w.config_valid(robot, goal, &mut poses) {
            return (w, inf);
        }
    }
    (ssdf_scene::CollisionWorld::new(noise_free, spheres, 0.0), 0.0)
}

/// An approach's states (pre-grasp first, goal last) and its tip travel (m).
pub(super) type ApproachLine = (Vec<Vec<f64>>, f64);

/// Result of [`plan_safe_candidates`].
#[derive(Clone, Debug)]
pub struct CandidatesOutcome {
    /// The kept attempt: the first solved one, else the one ending nearest the goal; status
    /// [`SafePlanStatus::NoCandidate`] (path = the start) when RRT-Connect found no candidate.
    pub outcome: SafePlanOutcome,
    /// Its candidate path (empty without a candidate).
    pub candidate: Vec<Vec<f64>>,
    /// Status of the RRT-Connect run behind the kept candidate (the failed run's status when
    /// there is no candidate; `Solved` for a `first` passed in).
    pub candidate_status: crate::RrtStatus,
    /// Its RRT-Connect seed.
    pub seed: u64,
    /// Tip travel of the straight approach that ends the candidate (m), `None` when the
    /// candidate goes straight to the goal (no approach asked for, or it could not be built).
    pub approach_m: Option<f64>,
    /// Candidates tried (each with one Alg. 1 run, or two with [`PlanDirection::Both`] where the
    /// reversed run fails).
    pub attempts: usize,
    /// Why each failed attempt's Alg. 1 run stopped, in order (a run without a reason — no
    /// candidate — is left out).
    pub attempt_failures: Vec<SafePlanFailure>,
    /// Time spent here planning candidates: the approach, RRT-Connect runs (s).
    pub extra_candidate_time_s: f64,
    /// Time spent in Alg. 1 over all attempts (s).
    pub safe_time_s: f64,
    /// Wall-clock time of the whole call (s). Two attempts run at a time, so this may be less
    /// than `extra_candidate_time_s + safe_time_s`, which sum the durations of the attempts
    /// up to the one kept.
    pub wall_time_s: f64,
    /// The start configuration's own bound, every link (the planner's accounting, as its first
    /// waypoint): above Δ, the call returns [`SafePlanFailure::StartAboveBudget`] at once.
    pub start_bound: f64,
    /// The goal configuration's own bound, likewise ([`SafePlanFailure::GoalAboveBudget`]).
    pub goal_bound: f64,
}

impl CandidatesOutcome {
    /// One attempt's outcome, before the driver fills in the counts, times and endpoint bounds.
    fn new(
        outcome: SafePlanOutcome,
        candidate: Vec<Vec<f64>>,
        candidate_status: crate::RrtStatus,
        seed: u64,
        approach_m: Option<f64>,
    ) -> Self {
        Self {
            outcome,
            candidate,
            candidate_status,
            seed,
            approach_m,
            attempts: 0,
            attempt_failures: Vec::new(),
            extra_candidate_time_s: 0.0,
            safe_time_s: 0.0,
            wall_time_s: 0.0,
            start_bound: 0.0,
            goal_bound: 0.0,
        }
    }
}

/// The bounds of `p`'s start and goal configurations alone, over every link of the robot (the
/// model's links and the residual links from the exact geometry, [`crate::whole_robot`]), in
/// `settings`' accounting; the certifier's where `p` has one. `Err`: the model's error.
pub fn endpoint_bounds(p: &SafePlanProblem, settings: &SafePlanSettings) -> Result<(f64, f64), String> {
    let sc = &p.scene;
    let model = sc.certifier.unwrap_or(sc.model);
    let whole = WholeRobotModel::wrap(sc.robot, model, sc.sensing_sigma_m);
    let model: &dyn DistanceModel = whole.as_ref().map_or(model, |w| w as &dyn DistanceModel);
    let mut planner = Planner::new(sc.robot, model, sc.spheres, sc.noise_free, settings);
    let bounds = (planner.state_bound(p.start), planner.state_bound(p.goal));
    match planner.model_error {
        Some(e) => Err(e),
        None => Ok(bounds),
    }
}

/// The outcome of a call that planned nothing: the start alone, status
/// [`SafePlanStatus::NoCandidate`], the tip's error from the goal pose at the start.
pub(super) fn no_candidate(
    robot: &RobotModel,
    start: &[f64],
    tip: usize,
    goal_pose: &Isometry3<f64>,
    seed: u64,
    candidate_status: crate::RrtStatus,
) -> CandidatesOutcome {
    let mut poses = robot.new_poses();
    robot.fk_unchecked(start, &mut poses);
    let e = pose_error(poses.world_from_link(tip), goal_pose);
    let outcome = SafePlanOutcome {
        status: SafePlanStatus::NoCandidate,
        path: vec![start.to_vec()],
        waypoint_risk: vec![0.0],
        risk_bound: 0.0,
        failed_step: None,
        failure: None,
        final_position_error_m: (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt(),
        final_orientation_error_rad: (e[3] * e[3] + e[4] * e[4] + e[5] * e[5]).sqrt(),
        steps: 0,
        model_time_s: 0.0,
        ccik_time_s: 0.0,
        ccik_step_times_s: Vec::new(),
        total_time_s: 0.0,
        mean_pairs_per_step: 0.0,
        reversed: false,
        model_error: None,
    };
    CandidatesOutcome::new(outcome, Vec::new(), candidate_status, seed, None)
}

/// Alg. 1 over up to `max_attempts` RRT-Connect candidates: the first planned with `seed`,
/// then fresh candidates with seeds `seed + 1`, `seed + 2`, … on `world`, until one is solved.
/// Alg. 1 is local: a candidate whose approach to the goal is risky fails where another
/// route may not. With `approach`, every attempt's candidate (the first included, planned
/// with `seed`) is RRT-Connect to the pre-grasp state followed by the straight approach of
/// [`crate::approach`], attempt k with the length scaled by [`ATTEMPT_APPROACH_SCALES`]`[k % 3]`
/// and Alg. 1's risk weight by [`ATTEMPT_RISK_WEIGHT_SCALES`]`[k % 2]` ([`attempt_settings`]);
/// a candidate straight to the goal (`first`, or planned here with `seed`) is used only where
/// the approach cannot be built or the first attempt finds no route to the pre-grasp state.
/// An RRT-Connect run that times out ends the attempts.
///
/// Two workers (`rayon::join`) take the attempts in order, each the next one not yet taken as
/// soon as it is free, so attempt 1 runs beside attempt 0 and a short attempt never waits for a
/// long one (an attempt's RRT-Connect run uses one core, its Alg. 1 about 1.2 of 2). An attempt
/// above the lowest one solved so far, or above an RRT-Connect timeout, is not started, or is
/// stopped at its next sample or waypoint; the results are read in attempt order, so the
/// outcome is the sequential one (test `concurrent_attempts_equal_sequential_ones`), and the
/// call returns as soon as the lowest solved attempt's predecessors are done.
/// [`CandidatesOutcome::wall_time_s`] is the call's wall-clock time (against attempts in
/// pairs that wait for each other: the same paths, paper-set p95 about 25 % lower;
/// `docs/history.md`).
pub fn plan_safe_candidates(
    p: &SafePlanProblem,
    c: &CandidateOptions,
    settings: &SafePlanSettings,
) -> CandidatesOutcome {
    use rand::SeedableRng;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::{Mutex, OnceLock};
    let SafePlanProblem { scene, world, start, goal } = *p;
    let PlanScene { robot, tip, goal_pose, .. } = scene;
    let wall = Instant::now();
    // The endpoints' own bounds, over every link: an endpoint above Δ is reported before any
    // planning (no path through it is within Δ by the planner's own bound).
    let (start_bound, goal_bound) = match endpoint_bounds(p, settings) {
        Ok(b) => b,
        Err(e) => {
            let mut b = no_candidate(robot, start, tip, goal_pose, c.seed, crate::RrtStatus::Solved);
            b.outcome.status = SafePlanStatus::Infeasible;
            b.outcome.failure = Some(SafePlanFailure::ModelError);
            b.outcome.model_error = Some(e);
            return b;
        }
    };
    let endpoint_failure = if start_bound > settings.risk_budget {
        Some(SafePlanFailure::StartAboveBudget)
    } else if goal_bound > settings.risk_budget {
        Some(SafePlanFailure::GoalAboveBudget)
    } else {
        None
    };
    if let Some(failure) = endpoint_failure {
        let mut b = no_candidate(robot, start, tip, goal_pose, c.seed, crate::RrtStatus::Solved);
        b.outcome.status = SafePlanStatus::Infeasible;
        b.outcome.failure = Some(failure);
        b.outcome.waypoint_risk = vec![start_bound];
        b.outcome.risk_bound = start_bound;
        b.start_bound = start_bound;
        b.goal_bound = goal_bound;
        b.wall_time_s = wall.elapsed().as_secs_f64();
        return b;
    }
    let n_attempts = c.max_attempts.max(1);
    // The approach states of each length in the schedule (the goal fixes them), built on
    // first use by whichever attempt needs them first: None inside = could not be built.
    // (`approach_states` runs no rayon jobs, so a worker never waits inside another's
    // initialisation on the same thread: a rayon thread that waits may run queued jobs, and a
    // second `get_or_init` of one slot on one thread would deadlock.)
    let approaches: Vec<OnceLock<Option<ApproachLine>>> =
        (0..ATTEMPT_APPROACH_SCALES.len()).map(|_| OnceLock::new()).collect();
    let approach_time = Mutex::new(0.0f64);
    let approach_for = |k: usize| -> Option<ApproachLine> {
        let a = c.approach?;
        let slot = k % ATTEMPT_APPROACH_SCALES.len();
        approaches[slot]
            .get_or_init(|| {
                let t = Instant::now();
                let a =
                    crate::ApproachSettings { distance_m: a.distance_m * ATTEMPT_APPROACH_SCALES[slot], ..a.clone() };
                let st = crate::approach_states(robot, world, tip, goal, goal_pose, &a)
                    .map(|st| (st.clone(), crate::approach::tip_travel_m(robot, tip, &st)));
                *approach_time.lock().expect("no panics inside") += t.elapsed().as_secs_f64();
                st
            })
            .clone()
    };
    // The lowest attempt solved so far, and the lowest whose RRT-Connect run hit its time limit
    // (the attempts after it would not have run): attempts above either are not needed.
    let solved_at = AtomicUsize::new(usize::MAX);
    let timeout_at = AtomicUsize::new(usize::MAX);
    let not_needed = |k: usize| solved_at.load(Ordering::Relaxed) < k || timeout_at.load(Ordering::Relaxed) < k;
    // Alg. 1 on a candidate, stopped early once its attempt is not needed.
    let alg1 = |k: usize, path: &[Vec<f64>], sk: &SafePlanSettings| -> SafePlanOutcome {
        let run = AlgRun { scene, candidate: path };
        plan_safe_cancellable(&run, sk, &|| not_needed(k))
    };
    // Attempt k: RRT-Connect (seed + k) to the pre-grasp state of attempt k's approach (or to
    // the goal), then Alg. 1 on it. Independent of every other attempt (its own seed, shared
    // inputs read only), so attempts may run at once.
    let run_attempt = |k: usize, states: &Option<ApproachLine>| -> Attempt {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(c.seed + k as u64);
        let cancel = || not_needed(k);
        let out = match states {
            Some((st, _)) => {
                crate::approach::plan_to_approach_cancellable(robot, world, start, st, c.rrt, &mut rng, &cancel)
            }
            None => crate::rrt_connect::rrt_connect_cancellable(robot, world, start, goal, c.rrt, &mut rng, &cancel),
        };
        let extra = out.plan_time_s + out.simplify_time_s;
        if out.status != crate::RrtStatus::Solved {
            return Attempt { rrt_status: out.status, candidate: None, extra, safe: 0.0 };
        }
        let run = alg1(k, &out.path, &attempt_settings(settings, k));
        let safe = run.total_time_s;
        let approach_m = states.as_ref().map(|(_, m)| *m);
        Attempt { rrt_status: out.status, candidate: Some((out.path, approach_m, run)), extra, safe }
    };
    // Attempt 0; its candidate straight to the goal (`first`, or planned here with `seed`) where
    // the approach cannot be built or no route to its pre-grasp state is found.
    let first_attempt = || -> Attempt {
        let states = approach_for(0);
        let mut extra = 0.0;
        if states.is_some() {
            let a = run_attempt(0, &states);
            if a.candidate.is_some() {
                return a;
            }
            extra = a.extra;
        }
        let (path, status) = match c.first {
            Some(f) => (Some(f.to_vec()), crate::RrtStatus::Solved),
            None => {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(c.seed);
                let cancel = || not_needed(0);
                let out =
                    crate::rrt_connect::rrt_connect_cancellable(robot, world, start, goal, c.rrt, &mut rng, &cancel);
                extra += out.plan_time_s + out.simplify_time_s;
                ((out.status == crate::RrtStatus::Solved).then_some(out.path), out.status)
            }
        };
        let Some(path) = path else {
            return Attempt { rrt_status: status, candidate: None, extra, safe: 0.0 };
        };
        let run = alg1(0, &path, settings);
        let safe = run.total_time_s;
        Attempt { rrt_status: status, candidate: Some((path, None, run)), extra, safe }
    };
    // Two workers take the attempts in order, each the next one not yet taken, as soon as it is
    // free; an attempt above the lowest solved one (or above an RRT-Connect timeout) is not
    // started, or is stopped where it is. Results are read in attempt order below, exactly as if
    // the attempts had run one after the other.
    let next = AtomicUsize::new(0);
    let results: Vec<Mutex<Option<Attempt>>> = (0..n_attempts).map(|_| Mutex::new(None)).collect();
    let worker = || loop {
        let k = next.fetch_add(1, Ordering::Relaxed);
        if k >= n_attempts || not_needed(k) {
            return;
        }
        let a = if k == 0 { first_attempt() } else { run_attempt(k, &approach_for(k)) };
        if a.rrt_status == crate::RrtStatus::Timeout {
            timeout_at.fetch_min(k, Ordering::Relaxed);
        }
        if a.candidate.as_ref().is_some_and(|(_, _, o)| o.status == SafePlanStatus::Solved) {
            solved_at.fetch_min(k, Ordering::Relaxed);
        }
        *results[k].lock().expect("no panics inside") = Some(a);
    };
    rayon::join(worker, worker);
    let mut extra = *approach_time.lock().expect("no panics inside");
    let mut safe = 0.0;
    let mut best: Option<CandidatesOutcome> = None;
    let mut tried = 0;
    let mut failures = Vec::new();
    let mut last_status = crate::RrtStatus::Solved;
    for (kk, slot) in results.into_iter().enumerate() {
        // An RRT-Connect run that hit its time limit ends the attempts: the next seeds face the
        // same scene (MotionBenchMaker table_pick scene 25 spent 6 × 10 s without this).
        if last_status == crate::RrtStatus::Timeout {
            break;
        }
        let a = slot.into_inner().expect("no panics inside").expect("every attempt up to the first solved one ran");
        tried = kk + 1;
        extra += a.extra;
        safe += a.safe;
        last_status = a.rrt_status;
        let Some((cand, approach_m, out)) = a.candidate else { continue };
        failures.extend(out.failure);
        let solved = out.status == SafePlanStatus::Solved;
        // A reversed partial path does not start at the start: any forward one is kept first.
        let key = |o: &SafePlanOutcome| (o.reversed, o.final_position_error_m);
        let better = best.as_ref().is_none_or(|b| key(&out) < key(&b.outcome));
        if solved || better {
            best = Some(CandidatesOutcome::new(out, cand, crate::RrtStatus::Solved, c.seed + kk as u64, approach_m));
        }
        if solved {
            break;
        }
    }
    let mut b = best.unwrap_or_else(|| no_candidate(robot, start, tip, goal_pose, c.seed, last_status));
    // The attempts up to the first solved one (all of them tried otherwise); none without a candidate.
    b.attempts = if b.candidate.is_empty() { 0 } else { tried };
    b.start_bound = start_bound;
    b.goal_bound = goal_bound;
    b.attempt_failures = failures;
    b.extra_candidate_time_s = extra;
    b.safe_time_s = safe;
    b.wall_time_s = wall.elapsed().as_secs_f64();
    b
}

/// One attempt of [`plan_safe_candidates`]: its RRT-Connect status, its candidate with the
/// approach's tip travel and its Alg. 1 run (none without a candidate), and its times (s).
pub(super) struct Attempt {
    pub(super) rrt_status: crate::RrtStatus,
    pub(super) candidate: Option<(Vec<Vec<f64>>, Option<f64>, SafePlanOutcome)>,
    pub(super) extra: f64,
    pub(super) safe: f64,
}
