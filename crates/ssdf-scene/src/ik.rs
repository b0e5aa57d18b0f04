//! Inverse kinematics of a tip link: damped least squares on the geometric Jacobian with seeded
//! random restarts, joint limits respected, the result collision-checked.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix6xX, Point3, Vector6};
use rand::Rng;
use serde::{Deserialize, Serialize};
use ssdf_robot::RobotModel;

use crate::collision::CollisionWorld;

/// IK settings (defaults: MotionBenchMaker's tolerances and restarts).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct IkSettings {
    /// Position tolerance (m).
    pub position_tolerance_m: f64,
    /// Orientation tolerance (rad).
    pub orientation_tolerance_rad: f64,
    /// Random restarts after the first attempt.
    pub restarts: usize,
    /// Iterations per attempt.
    pub max_iterations: usize,
    /// Damping λ of the least-squares step.
    pub damping: f64,
    /// Largest joint step per iteration (rad or m).
    pub max_step: f64,
}

impl Default for IkSettings {
    fn default() -> Self {
        Self {
            position_tolerance_m: 1e-4,
            orientation_tolerance_rad: 0.003,
            restarts: 200,
            max_iterations: 150,
            damping: 0.05,
            max_step: 0.3,
        }
    }
}

/// IK status.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IkStatus {
    /// A collision-free solution within tolerance.
    Solved,
    /// Every attempt failed to converge or ended in collision.
    NoSolution,
}

/// Result and statistics of an IK solve.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct IkOutcome {
    /// Status.
    pub status: IkStatus,
    /// The solution (planning-group order) when solved.
    pub q: Option<Vec<f64>>,
    /// Final position error of the best attempt (m).
    pub position_error_m: f64,
    /// Final orientation error of the best attempt (rad).
    pub orientation_error_rad: f64,
    /// Attempts made.
    pub attempts: usize,
    /// Converged attempts rejected for collision.
    pub collision_rejections: usize,
}

/// Pose error [position; rotation vector] of `current` towards `target`.
fn pose_error(current: &Isometry3<f64>, target: &Isometry3<f64>) -> Vector6<f64> {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// `q` with every revolute joint whose limits span more than 2π (a UR arm's ±2π) moved by whole
/// turns to the value nearest `reference` within its limits: the same pose (a revolute joint's
/// motion has period 2π), without a detour of a full turn from the reference. Other joints are
/// left as they are.
pub fn nearest_equivalent(robot: &RobotModel, q: &[f64], reference: &[f64]) -> Vec<f64> {
    use std::f64::consts::TAU;
    let mut out = q.to_vec();
    if reference.len() != q.len() {
        return out;
    }
    for (i, &j) in robot.group().iter().enumerate() {
        let joint = &robot.joints()[j];
        let Some(l) = joint.limits.as_ref().filter(|_| joint.kind == ssdf_robot::JointKind::Revolute) else { continue };
        if l.upper - l.lower <= TAU || !reference[i].is_finite() {
            continue;
        }
        let turns = ((reference[i] - q[i]) / TAU).round();
        // The whole-turn shift nearest the reference that stays within the limits.
        let best = [turns, turns - 1.0, turns + 1.0]
            .into_iter()
            .map(|k| q[i] + k * TAU)
            .filter(|v| (l.lower..=l.upper).contains(v))
            .min_by(|a, b| (a - reference[i]).abs().total_cmp(&(b - reference[i]).abs()));
        if let Some(v) = best {
            out[i] = v;
        }
    }
    out
}

/// Solves IK for link `tip` to reach `target` (base frame). The first attempt starts at
/// `initial` (if given), the others at random configurations from `rng`. With `world`, a
/// converged solution must also be collision-free. A solution is returned whole turns nearest
/// `initial` where joints allow several ([`nearest_equivalent`]).
pub fn solve_ik<R: Rng + ?Sized>(
    robot: &RobotModel,
    tip: usize,
    target: &Isometry3<f64>,
    world: Option<&CollisionWorld>,
    initial: Option<&[f64]>,
    settings: &IkSettings,
    rng: &mut R,
) -> IkOutcome {
    let n = robot.dof();
    let bounds = robot.group_bounds();
    let limited: Vec<bool> = robot.group().iter().map(|&j| robot.joints()[j].limits.is_some()).collect();
    let mut poses = robot.new_poses();
    let mut jac = Matrix6xX::zeros(n);
    let mut q = vec![0.0; n];
    let mut best = (f64::INFINITY, f64::INFINITY);
    let mut rejections = 0;
    for attempt in 0..=settings.restarts {
        match (attempt, initial) {
            (0, Some(q0)) if q0.len() == n => q.copy_from_slice(q0),
            _ => robot.sample_configuration(rng, &mut q),
        }
        let mut lambda = settings.damping;
        robot.fk_unchecked(&q, &mut poses);
        let mut err = pose_error(poses.world_from_link(tip), target);
        for _ in 0..settings.max_iterations {
            let (ep, er) = (err.fixed_rows::<3>(0).norm(), err.fixed_rows::<3>(3).norm());
            if ep <= settings.position_tolerance_m && er <= settings.orientation_tolerance_rad {
                break;
            }
            let p = Point3::from(poses.world_from_link(tip).translation.vector);
            robot.jacobian(&poses, tip, &p, &mut jac);
            let j = DMatrix::from_column_slice(6, n, jac.as_slice());
            let jjt = &j * j.transpose() + DMatrix::identity(6, 6) * (lambda * lambda);
            let Some(chol) = jjt.cholesky() else { break };
            let dq = j.transpose() * chol.solve(&DVector::from_column_slice(err.as_slice()));
            let scale = (settings.max_step / dq.amax().max(1e-12)).min(1.0);
            let old = q.clone();
            for i in 0..n {
                let mut v = q[i] + scale * dq[i];
                if limited[i] {
                    v = v.clamp(bounds[i].0, bounds[i].1);
                } else {
                    v = (v + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
                }
                q[i] = v;
            }
            robot.fk_unchecked(&q, &mut poses);
            let new_err = pose_error(poses.world_from_link(tip), target);
            if new_err.norm() < err.norm() {
                err = new_err;
                lambda = (lambda * 0.5).max(1e-4);
            } else {
                q = old;
                robot.fk_unchecked(&q, &mut poses);
                lambda *= 4.0;
                if lambda > 10.0 {
                    break;
                }
            }
        }
        let (ep, er) = (err.fixed_rows::<3>(0).norm(), err.fixed_rows::<3>(3).norm());
        if ep + er < best.0 + best.1 {
            best = (ep, er);
        }
        if ep <= settings.position_tolerance_m && er <= settings.orientation_tolerance_rad {
            if let Some(q0) = initial {
                q = nearest_equivalent(robot, &q, q0);
            }
            let ok = match world {
                Some(w) => w.config_valid(robot, &q, &mut poses),
                None => robot.within_limits(&q),
            };
            if ok {
                return IkOutcome {
                    status: IkStatus::Solved,
                    q: Some(q),
                    position_error_m: ep,
                    orientation_error_rad: er,
                    attempts: attempt + 1,
                    collision_rejections: rejections,
                };
            }
            rejections += 1;
        }
    }
    IkOutcome {
        status: IkStatus::NoSolution,
        q: None,
        position_error_m: best.0,
        orientation_error_rad: best.1,
        attempts: settings.restarts + 1,
        collision_rejections: rejections,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A two-joint arm: a ±2π revolute base (as on a UR arm) and a ±2.5 rad elbow.
    fn two_turn_arm() -> RobotModel {
        let urdf = r#"<robot name="arm">
  <link name="base"/><link name="upper"><collision><geometry><box size="0.1 0.1 0.4"/></geometry></collision></link>
  <link name="fore"><collision><geometry><cylinder radius="0.04" length="0.3"/></geometry></collision></link>
  <joint name="base_joint" type="revolute"><parent link="base"/><child link="upper"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="1" velocity="1"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/><origin xyz="0 0 0.4"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="1" velocity="1"/></joint>
</robot>"#;
        RobotModel::from_urdf_str(urdf, "arm.urdf", std::path::Path::new("."), &Default::default()).unwrap()
    }

    /// Whole turns move only the joints whose limits allow them, towards the reference, never
    /// out of the limits; the pose is the same (FK checked).
    #[test]
    fn nearest_equivalent_moves_whole_turns_within_limits() {
        use std::f64::consts::TAU;
        let robot = two_turn_arm();
        let q = [0.3 + TAU, 1.0];
        let near = nearest_equivalent(&robot, &q, &[0.0, 1.0 - TAU]);
        assert!((near[0] - 0.3).abs() < 1e-12, "{near:?}");
        assert_eq!(near[1], 1.0, "a ±2.5 rad joint has one equivalent only");
        // Near the upper limit the shift that stays inside is kept.
        assert!((nearest_equivalent(&robot, &[-6.0, 0.0], &[6.2, 0.0])[0] - (TAU - 6.0)).abs() < 1e-12);
        let (mut a, mut b) = (robot.new_poses(), robot.new_poses());
        robot.fk(&q, &mut a).unwrap();
        robot.fk(&near, &mut b).unwrap();
        let tip = robot.link_index("fore").unwrap();
        assert!((a.world_from_link(tip).translation.vector - b.world_from_link(tip).translation.vector).norm() < 1e-9);
        // The built-in Fetch has no such joint: its solutions are left alone.
        let fetch = RobotModel::fetch();
        let qf = vec![0.1, 1.0, 0.5, 3.0, 1.0, -3.0, 1.0, 2.0];
        assert_eq!(nearest_equivalent(&fetch, &qf, &[0.0; 8]), qf);
    }

    /// IK from a seed returns the solution a whole number of turns nearest the seed, whichever
    /// restart found it (from 6.0 rad the first attempt runs into the +2π limit; the restarts
    /// find 2.3 or 2.3 − 2π).
    #[test]
    fn ik_solutions_are_the_turn_nearest_the_seed() {
        use std::f64::consts::TAU;
        let robot = two_turn_arm();
        let tip = robot.link_index("fore").unwrap();
        let mut poses = robot.new_poses();
        robot.fk(&[2.3, 0.8], &mut poses).unwrap();
        let target = *poses.world_from_link(tip);
        let start = [6.0, 0.0];
        for seed in 0..20 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let out = solve_ik(&robot, tip, &target, None, Some(&start), &IkSettings::default(), &mut rng);
            let q = out.q.expect("reachable");
            for other in [q[0] - TAU, q[0] + TAU].into_iter().filter(|v| v.abs() <= TAU) {
                assert!(
                    (q[0] - start[0]).abs() <= (other - start[0]).abs(),
                    "seed {seed}: {} is nearer {} than the returned {}",
                    other,
                    start[0],
                    q[0]
                );
            }
        }
    }

    /// Reachable targets (FK of random configurations) must be solved to tolerance, and the
    /// solution's FK must hit the target (checked independently of the solver's own error).
    #[test]
    fn reaches_fk_targets() {
        let robot = RobotModel::fetch();
        let tip = robot.tip_link().unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut q = vec![0.0; 8];
        let mut poses = robot.new_poses();
        let settings = IkSettings { restarts: 30, ..Default::default() };
        let mut solved = 0;
        for _ in 0..20 {
            robot.sample_configuration(&mut rng, &mut q);
            robot.fk(&q, &mut poses).unwrap();
            let target = *poses.world_from_link(tip);
            let out = solve_ik(&robot, tip, &target, None, None, &settings, &mut rng);
            if let Some(sol) = out.q {
                robot.fk(&sol, &mut poses).unwrap();
                let got = poses.world_from_link(tip);
                assert!((got.translation.vector - target.translation.vector).norm() <= 1e-4 + 1e-12);
                assert!(got.rotation.angle_to(&target.rotation) <= 0.003 + 1e-12);
                assert!(robot.within_limits(&sol));
                solved += 1;
            }
        }
        assert!(solved >= 19, "solved {solved} of 20");
        // An unreachable target (3 m away) gives NoSolution, not a panic.
        let far = Isometry3::translation(3.0, 0.0, 1.0);
        let out = solve_ik(&robot, tip, &far, None, None, &IkSettings { restarts: 3, ..Default::default() }, &mut rng);
        assert_eq!(out.status, IkStatus::NoSolution);
        assert!(out.position_error_m > 1.0);
    }
}
