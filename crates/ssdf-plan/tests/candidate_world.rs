//! `candidate_world`'s fallback: one sphere placed at a known clearance D from the robot at its
//! goal configuration (measured with the robot's exact signed distance, independent of the
//! collision checker), with radius r chosen so that r × 1.4, r × 1.2 or r itself is the first
//! inflation that leaves the goal free.
use nalgebra::{Point3, Vector3};
use ssdf_plan::candidate_world;
use ssdf_robot::RobotModel;

#[test]
fn inflation_falls_back_where_the_goal_touches_the_inflated_sphere() {
    let robot = RobotModel::fetch();
    let start = vec![0.1, 1.32, 1.4, -0.2, 1.72, 0.0, 1.66, 0.0];
    // Paper-set problem 0's goal configuration.
    let goal = vec![0.33752, -0.63967, 0.95878, -2.31141, 1.05875, -1.84187, 0.36199, -1.74993];
    let mut poses = robot.new_poses();
    robot.fk(&goal, &mut poses).unwrap();
    let tip = robot.tip_link().unwrap();
    let p = poses.world_from_link(tip) * Point3::origin() + Vector3::new(0.0, 0.0, 0.25);
    let clearance = |poses: &ssdf_robot::LinkPoses| {
        (0..robot.links().len()).map(|l| robot.signed_distance(poses, l, &p)).fold(f64::INFINITY, f64::min)
    };
    let d_goal = clearance(&poses);
    robot.fk(&start, &mut poses).unwrap();
    let d_start = clearance(&poses);
    assert!(d_goal > 0.05 && d_start > 2.0 * d_goal, "setup: goal {d_goal} m, start {d_start} m from the point");
    // (radius, expected inflation): r × 1.4 < D; r × 1.2 < D < r × 1.4; r < D < r × 1.2.
    for (r, want) in [(d_goal / 1.5, 0.4), (d_goal / 1.3, 0.2), (d_goal / 1.1, 0.0)] {
        let (world, used) = candidate_world(&robot, &[], &[([p.x, p.y, p.z], r)], &start, &goal, 0.4);
        assert_eq!(used, want, "radius {r} m at clearance {d_goal} m");
        assert!(world.config_valid(&robot, &goal, &mut poses), "the world returned leaves the goal free");
    }
    // A sphere the goal touches even at its sensed radius: no inflation, the endpoint stays
    // invalid (RRT-Connect reports that).
    let (world, used) = candidate_world(&robot, &[], &[([p.x, p.y, p.z], d_goal * 1.05)], &start, &goal, 0.4);
    assert_eq!(used, 0.0);
    assert!(!world.config_valid(&robot, &goal, &mut poses));
}
