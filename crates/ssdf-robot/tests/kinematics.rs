//! Forward kinematics and Jacobians against independent references: the check values in
//! `shared/reference/fetch.md`, the real `fetch.urdf` (needs `../shared`; skipped with a printed
//! reason when absent) and central finite differences.

mod common;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use ssdf_robot::fetch::{FETCH_ARM_WITH_TORSO, FETCH_TUCK};
use ssdf_robot::{Matrix6xX, Point3, RobotModel, UrdfOptions};

fn link_pos(m: &RobotModel, q: &[f64], link: &str) -> Point3<f64> {
    let mut poses = m.new_poses();
    m.fk(q, &mut poses).unwrap();
    let l = m.link_index(link).unwrap();
    Point3::from(poses.world_from_link(l).translation.vector)
}

/// Goal of MotionBenchMaker table_pick request0025 (3.1416 is data, not π).
#[allow(clippy::approx_constant)]
const Q_GOAL_0025: [f64; 8] = [0.1229, -0.1563, -0.4243, 3.1416, -2.2448, -0.1064, 1.8194, 3.1176];

fn mesh_fetch() -> Option<RobotModel> {
    let urdf = common::shared_fetch_urdf("mesh fetch")?;
    let opts = UrdfOptions { package_root: Some(urdf.parent().unwrap().to_path_buf()) };
    Some(RobotModel::from_urdf_file(&urdf, &opts).unwrap().with_group(&FETCH_ARM_WITH_TORSO).unwrap())
}

#[test]
fn builtin_fetch_matches_reference_check_values() {
    let m = RobotModel::fetch();
    let p = link_pos(&m, &Q_GOAL_0025, "wrist_roll_link");
    let want = Point3::new(0.5249, -0.0631, 0.7424);
    // The reference gives 4 decimals: agreement to rounding (5e-5) plus 1e-4 slack.
    assert!((p - want).abs().max() < 1e-4, "wrist_roll_link at {p}, reference {want}");
    let g = link_pos(&m, &FETCH_TUCK, "gripper_link");
    let want = Point3::new(0.050, -0.128, 0.837);
    // 3 decimals in the reference.
    assert!((g - want).abs().max() < 5e-4, "gripper_link at {g}, reference {want}");
}

#[test]
fn mesh_fetch_matches_reference_and_builtin() {
    let Some(mesh) = mesh_fetch() else { return };
    assert_eq!(mesh.dof(), 8);
    let p = link_pos(&mesh, &Q_GOAL_0025, "wrist_roll_link");
    assert!((p - Point3::new(0.5249, -0.0631, 0.7424)).abs().max() < 1e-4, "{p}");
    let builtin = RobotModel::fetch();
    let arm = [
        "torso_lift_link",
        "shoulder_pan_link",
        "shoulder_lift_link",
        "upperarm_roll_link",
        "elbow_flex_link",
        "forearm_roll_link",
        "wrist_flex_link",
        "wrist_roll_link",
        "gripper_link",
        "head_pan_link",
        "torso_fixed_link",
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut q = vec![0.0; 8];
    let (mut pa, mut pb) = (builtin.new_poses(), mesh.new_poses());
    for _ in 0..200 {
        builtin.sample_configuration(&mut rng, &mut q);
        builtin.fk(&q, &mut pa).unwrap();
        mesh.fk(&q, &mut pb).unwrap();
        for name in arm {
            let a = pa.world_from_link(builtin.link_index(name).unwrap());
            let b = pb.world_from_link(mesh.link_index(name).unwrap());
            assert!((a.translation.vector - b.translation.vector).norm() < 1e-9, "{name}");
            assert!(a.rotation.angle_to(&b.rotation) < 1e-9, "{name}");
        }
    }
}

/// Central finite differences of FK against the analytic geometric Jacobian.
fn check_jacobian(m: &RobotModel, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut q = vec![0.0; m.dof()];
    let mut poses = m.new_poses();
    let mut jac = Matrix6xX::zeros(m.dof());
    let h = 1e-6;
    for _ in 0..50 {
        m.sample_configuration(&mut rng, &mut q);
        for &link in m.distance_links() {
            m.fk(&q, &mut poses).unwrap();
            let w = *poses.world_from_link(link);
            // A point fixed on the link, off its origin.
            let point_in_link = Point3::new(0.05, -0.03, 0.02);
            let p = w * point_in_link;
            m.jacobian(&poses, link, &p, &mut jac);
            for i in 0..m.dof() {
                let mut qp = q.clone();
                qp[i] += h;
                let mut qm = q.clone();
                qm[i] -= h;
                m.fk(&qp, &mut poses).unwrap();
                let wp = *poses.world_from_link(link);
                m.fk(&qm, &mut poses).unwrap();
                let wm = *poses.world_from_link(link);
                let dp = ((wp * point_in_link) - (wm * point_in_link)) / (2.0 * h);
                // Angular velocity from the rotation difference: log(Rp Rmᵀ) / 2h.
                let dr = (wp.rotation * wm.rotation.inverse()).scaled_axis() / (2.0 * h);
                for r in 0..3 {
                    assert!(
                        (jac[(r, i)] - dp[r]).abs() < 1e-6,
                        "lin link {link} joint {i}: {} vs {}",
                        jac[(r, i)],
                        dp[r]
                    );
                    assert!(
                        (jac[(r + 3, i)] - dr[r]).abs() < 1e-6,
                        "ang link {link} joint {i}: {} vs {}",
                        jac[(r + 3, i)],
                        dr[r]
                    );
                }
            }
        }
    }
}

#[test]
fn jacobian_matches_finite_differences_builtin() {
    check_jacobian(&RobotModel::fetch(), 1);
}

#[test]
fn jacobian_matches_finite_differences_mesh_urdf() {
    if let Some(m) = mesh_fetch() {
        check_jacobian(&m, 2);
    }
}

#[test]
fn fk_reuses_buffer_and_checks_input() {
    let m = RobotModel::fetch();
    let mut poses = m.new_poses();
    assert!(m.fk(&[0.0; 7], &mut poses).unwrap_err().to_string().contains("8 joints"));
    let mut q = FETCH_TUCK;
    q[2] = f64::NAN;
    assert!(m.fk(&q, &mut poses).unwrap_err().to_string().contains("shoulder_lift_joint"));
    let mut q = FETCH_TUCK;
    q[0] = 0.5;
    let e = m.check_configuration(&q).unwrap_err().to_string();
    assert!(e.contains("torso_lift_joint") && e.contains("outside"), "{e}");
    // Continuous joints accept any finite value (MotionBenchMaker uses 3.1416 > π).
    assert!(m.check_configuration(&Q_GOAL_0025).is_ok());
}

#[test]
fn sampling_is_seeded_and_within_limits() {
    let m = RobotModel::fetch();
    let mut a = vec![0.0; 8];
    let mut b = vec![0.0; 8];
    let mut r1 = ChaCha8Rng::seed_from_u64(3);
    let mut r2 = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..1000 {
        m.sample_configuration(&mut r1, &mut a);
        m.sample_configuration(&mut r2, &mut b);
        assert_eq!(a, b);
        assert!(m.within_limits(&a));
    }
}
