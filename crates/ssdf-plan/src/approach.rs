//! Candidates that end with a straight approach to the grasp: RRT-Connect plans to a
//! *pre-grasp* configuration (the goal pose backed off along the gripper's approach axis) and
//! the candidate then moves the tip along that axis, in the goal's orientation, onto the goal.
//!
//! Why: Alg. 1 is local. It follows its candidate's tip poses, and a candidate from
//! RRT-Connect reaches a grasp goal from whatever direction its tree grew; where the goal sits
//! between objects (MotionBenchMaker's grasp puts the wrist in a 27 cm gap), a hand that arrives
//! turned sideways sweeps both objects, and the last ~10 cm cost 0.02–0.03 of risk per waypoint
//! with exact distances — the 0.1 budget runs out before the goal (measured on paper-set problem
//! 0: states 10 cm before the goal had collision probability 0.025–0.034, the goal itself 0.008).
//! The approach keeps the hand in the goal's own orientation, whose clearance the problem
//! generator has checked, for its last `distance_m`.

use nalgebra::{Isometry3, Translation3, Vector3};
use serde::{Deserialize, Serialize};
use ssdf_robot::{JointKind, RobotModel};
use ssdf_scene::ik::{solve_ik, IkSettings};
use ssdf_scene::CollisionWorld;

use crate::rrt_connect::{rrt_connect, RrtOutcome, RrtSettings, RrtStatus};

/// Default approach length (m). Measured with exact distances on the 50-problem paper set, one
/// candidate each: no approach 19 solved, 0.12 m 18, **0.2 m 28**, 0.3 m 25 (before lines
/// stopped by a joint limit were kept; with them, 0.2 m: 29).
pub const DEFAULT_DISTANCE_M: f64 = 0.2;

/// Settings of the straight approach.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct ApproachSettings {
    /// How far before the goal the approach starts, along the axis (m); the pre-grasp pose is
    /// the goal pose moved back by this much.
    pub distance_m: f64,
    /// Spacing of the approach's IK states (m).
    pub step_m: f64,
    /// The approach direction in the tip link's frame (unit vector after normalisation): the
    /// tip moves along +axis onto the goal. Fetch's `wrist_roll_link`: +x (towards the fingers).
    pub axis_in_tip: [f64; 3],
    /// Largest joint change allowed between consecutive approach states (rad or m): a larger
    /// jump means the IK switched branches, and the approach is not built.
    pub max_joint_jump: f64,
    /// Where the line along `axis_in_tip` cannot be built, try a vertical one: the tip comes
    /// straight down (world −z) onto the goal pose, in the goal's orientation — a lift when
    /// read backwards. On the 50-problem paper set the gripper-axis line could not be built on
    /// 3 problems (problems 6, 12, 22: the local IK leaves the joint limits or the line meets
    /// an object within 4–14 cm); a vertical line could on all three.
    pub lift_fallback: bool,
}

impl Default for ApproachSettings {
    fn default() -> Self {
        Self {
            distance_m: DEFAULT_DISTANCE_M,
            step_m: 0.02,
            axis_in_tip: [1.0, 0.0, 0.0],
            max_joint_jump: 0.3,
            lift_fallback: true,
        }
    }
}

impl ApproachSettings {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), crate::PlanError> {
        use crate::error::check;
        check(self.distance_m.is_finite() && self.distance_m > 0.0, "approach.distance_m", || {
            format!("must be > 0, got {}", self.distance_m)
        })?;
        check(self.step_m.is_finite() && self.step_m > 0.0, "approach.step_m", || {
            format!("must be > 0, got {}", self.step_m)
        })?;
        check(ssdf_robot::unit_axis(self.axis_in_tip).is_some(), "approach.axis_in_tip", || {
            format!("must be a non-zero finite vector, got {:?}", self.axis_in_tip)
        })?;
        check(self.max_joint_jump.is_finite() && self.max_joint_jump > 0.0, "approach.max_joint_jump", || {
            format!("must be > 0, got {}", self.max_joint_jump)
        })
    }
}

/// The approach states from the pre-grasp configuration to `goal` (inclusive), each an IK
/// solution of the tip pose `goal_pose` moved back along the axis by a multiple of the step
/// (`distance_m / ceil(distance_m / step_m)`), solved locally from its neighbour nearer the
/// goal; every state and segment valid in `world`. Where the local IK stalls (a joint limit),
/// jumps branches or the line collides, the approach ends there if it is at least half of
/// `distance_m` long; otherwise the vertical line of [`ApproachSettings::lift_fallback`] is
/// tried the same way, and `None` if neither can be built.
pub fn approach_states(
    robot: &RobotModel,
    world: &CollisionWorld,
    tip: usize,
    goal: &[f64],
    goal_pose: &Isometry3<f64>,
    s: &ApproachSettings,
) -> Option<Vec<Vec<f64>>> {
    let axis = Vector3::from(s.axis_in_tip).normalize();
    let along_axis = |back: f64| goal_pose * Translation3::from(-back * axis);
    approach_line(robot, world, tip, goal, s, &along_axis).or_else(|| {
        let lift = |back: f64| Translation3::new(0.0, 0.0, back) * goal_pose;
        s.lift_fallback.then(|| approach_line(robot, world, tip, goal, s, &lift)).flatten()
    })
}

/// [`approach_states`] along one line: `pose_at(back)` is the tip pose `back` metres before
/// the goal.
fn approach_line(
    robot: &RobotModel,
    world: &CollisionWorld,
    tip: usize,
    goal: &[f64],
    s: &ApproachSettings,
    pose_at: &dyn Fn(f64) -> Isometry3<f64>,
) -> Option<Vec<Vec<f64>>> {
    let n_steps = (s.distance_m / s.step_m).ceil().max(1.0) as usize;
    // Candidate waypoints, not the goal: 1 mm / 0.01 rad is plenty (tighter tolerances made the
    // local solve stall ~1 mm short where a joint nears its limit).
    let ik = IkSettings {
        restarts: 0,
        max_iterations: 300,
        position_tolerance_m: 1e-3,
        orientation_tolerance_rad: 0.01,
        ..IkSettings::default()
    };
    let continuous: Vec<bool> =
        robot.group().iter().map(|&j| robot.joints()[j].kind == JointKind::Continuous).collect();
    let mut poses = robot.new_poses();
    let mut states = vec![goal.to_vec()];
    for k in 1..=n_steps {
        let back = s.distance_m * k as f64 / n_steps as f64;
        let target = pose_at(back);
        let prev = states.last().expect("starts with the goal");
        match next_state(robot, world, tip, prev, &target, &continuous, &ik, s.max_joint_jump, &mut poses) {
            Some(q) => states.push(q),
            // Joint limits or an obstacle end the straight line early: keep what was built if
            // it is at least half the asked length.
            None if 2 * (k - 1) >= n_steps => break,
            None => return None,
        }
    }
    states.reverse();
    Some(states)
}

/// Distance the tip travels between the first and the last of `states` (m).
pub fn tip_travel_m(robot: &RobotModel, tip: usize, states: &[Vec<f64>]) -> f64 {
    let mut poses = robot.new_poses();
    let mut at = |q: &[f64]| {
        robot.fk_unchecked(q, &mut poses);
        poses.world_from_link(tip).translation.vector
    };
    match (states.first(), states.last()) {
        (Some(a), Some(b)) => (at(a) - at(b)).norm(),
        _ => 0.0,
    }
}

/// One approach state: local IK of `target` from `prev`, continuous joints unwrapped next to
/// `prev`, no joint jump above `max_jump`, the segment from `prev` collision-free.
#[allow(clippy::too_many_arguments)]
fn next_state(
    robot: &RobotModel,
    world: &CollisionWorld,
    tip: usize,
    prev: &[f64],
    target: &Isometry3<f64>,
    continuous: &[bool],
    ik: &IkSettings,
    max_jump: f64,
    poses: &mut ssdf_robot::LinkPoses,
) -> Option<Vec<f64>> {
    // Deterministic: no restarts, so the generator is never drawn from.
    let mut rng = rand::rngs::mock::StepRng::new(0, 0);
    let out = solve_ik(robot, tip, target, Some(world), Some(prev), ik, &mut rng);
    let mut q = out.q?;
    // The IK wraps continuous joints into [−π, π]: unwrap next to the previous state.
    for i in 0..q.len() {
        if continuous[i] {
            let d = (q[i] - prev[i] + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
            q[i] = prev[i] + d;
        }
    }
    if q.iter().zip(prev).any(|(a, b)| (a - b).abs() > max_jump) {
        return None;
    }
    world.motion_valid(robot, prev, &q, poses).then_some(q)
}

/// RRT-Connect from `start` to the first of the approach `states` (the pre-grasp state), the
/// rest of `states` appended when it is solved.
pub fn plan_to_approach<R: rand::Rng + ?Sized>(
    robot: &RobotModel,
    world: &CollisionWorld,
    start: &[f64],
    states: &[Vec<f64>],
    rrt: &RrtSettings,
    rng: &mut R,
) -> RrtOutcome {
    plan_to_approach_cancellable(robot, world, start, states, rrt, rng, &|| false)
}

/// [`plan_to_approach`] with [`crate::rrt_connect`]'s cancellation hook.
pub(crate) fn plan_to_approach_cancellable<R: rand::Rng + ?Sized>(
    robot: &RobotModel,
    world: &CollisionWorld,
    start: &[f64],
    states: &[Vec<f64>],
    rrt: &RrtSettings,
    rng: &mut R,
    cancel: &dyn Fn() -> bool,
) -> RrtOutcome {
    let mut out = crate::rrt_connect::rrt_connect_cancellable(robot, world, start, &states[0], rrt, rng, cancel);
    if out.status == RrtStatus::Solved {
        out.path.extend(states.iter().skip(1).cloned());
    }
    out
}

/// A candidate path ending with the straight approach: RRT-Connect from `start` to the
/// pre-grasp state, then the approach states onto `goal`; the second value is the approach's
/// tip travel (m). Falls back to RRT-Connect straight to `goal` (second value `None`) when the
/// approach cannot be built or no route to the pre-grasp state is found.
#[allow(clippy::too_many_arguments)]
pub fn candidate_with_approach<R: rand::Rng + ?Sized>(
    robot: &RobotModel,
    world: &CollisionWorld,
    start: &[f64],
    goal: &[f64],
    tip: usize,
    goal_pose: &Isometry3<f64>,
    approach: &ApproachSettings,
    rrt: &RrtSettings,
    rng: &mut R,
) -> (RrtOutcome, Option<f64>) {
    if let Some(states) = approach_states(robot, world, tip, goal, goal_pose, approach) {
        let out = plan_to_approach(robot, world, start, &states, rrt, rng);
        if out.status == RrtStatus::Solved {
            return (out, Some(tip_travel_m(robot, tip, &states)));
        }
        // No route to the pre-grasp state within the limits: plan to the goal itself.
        let mut plain = rrt_connect(robot, world, start, goal, rrt, rng);
        plain.plan_time_s += out.plan_time_s;
        plain.simplify_time_s += out.simplify_time_s;
        return (plain, None);
    }
    (rrt_connect(robot, world, start, goal, rrt, rng), None)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// Along the approach the tip keeps the goal's orientation and moves along its +x axis:
    /// checked against the goal pose directly (FK of every state), not against the IK's own
    /// residuals.
    #[test]
    fn approach_is_a_straight_line_in_the_goal_orientation() {
        let robot = RobotModel::fetch();
        let tip = robot.tip_link().expect("tip");
        let world = CollisionWorld::new(&[], &[], 0.0);
        // The grasp goal of paper-set problem 0 (`ssdf scene generate --seed 0`).
        let goal = vec![0.33752, -0.63967, 0.95878, -2.31141, 1.05875, -1.84187, 0.36199, -1.74993];
        let mut poses = robot.new_poses();
        robot.fk(&goal, &mut poses).expect("fk");
        let goal_pose = *poses.world_from_link(tip);
        let s = ApproachSettings::default();
        let states = approach_states(&robot, &world, tip, &goal, &goal_pose, &s).expect("approach");
        // 2 cm steps; a joint limit may end the line early, but never before half of it.
        assert!(states.len() >= 6 && states.len() <= 11, "{} states", states.len());
        assert_eq!(states.last().expect("goal"), &goal);
        let x_axis = goal_pose.rotation * Vector3::x();
        for (i, q) in states.iter().enumerate() {
            robot.fk(q, &mut poses).expect("fk");
            let w = poses.world_from_link(tip);
            let back = 0.02 * (states.len() - 1 - i) as f64;
            let expected = goal_pose.translation.vector - back * x_axis;
            assert!((w.translation.vector - expected).norm() < 1.01e-3, "state {i}: {:?}", w.translation.vector);
            assert!((w.rotation.inverse() * goal_pose.rotation).angle() < 0.0101, "state {i}");
        }
        // The approach ends the candidate.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let start = vec![0.1, 1.32, 1.4, -0.2, 1.72, 0.0, 1.66, 0.0];
        let (out, used) = candidate_with_approach(
            &robot,
            &world,
            &start,
            &goal,
            tip,
            &goal_pose,
            &s,
            &RrtSettings::default(),
            &mut rng,
        );
        let travel = used.expect("approach used");
        assert!((travel - 0.02 * (states.len() - 1) as f64).abs() < 2e-3, "travel {travel}");
        assert_eq!(out.status, RrtStatus::Solved);
        assert_eq!(out.path.first().expect("start"), &start);
        assert_eq!(out.path.last().expect("goal"), &goal);
    }

    #[test]
    fn bad_settings_are_named() {
        let s = ApproachSettings { axis_in_tip: [0.0; 3], ..Default::default() };
        assert!(s.validate().unwrap_err().to_string().contains("axis_in_tip"));
        let s = ApproachSettings { distance_m: f64::NAN, ..Default::default() };
        assert!(s.validate().unwrap_err().to_string().contains("distance_m"));
    }
}
