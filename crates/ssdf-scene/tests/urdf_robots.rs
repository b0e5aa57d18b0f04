//! URDF robots: the Franka Panda and the UR5e from `../shared/robots` (URDFs expanded from
//! their xacro) load with their collision meshes, and IK on the UR5e's ±2π joints returns the
//! solution a whole number of turns nearest the seed (these two need `../shared`; skipped with a
//! printed reason when absent); a problem file's relative URDF path is relative to the file.

use std::f64::consts::TAU;
use std::io::Write as _;
use std::path::PathBuf;

use rand::SeedableRng;
use ssdf_robot::{JointKind, RobotModel, UrdfOptions};
use ssdf_scene::{solve_ik, IkSettings};

fn robots() -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/robots");
    if p.is_dir() {
        Some(p)
    } else {
        let _ = writeln!(std::io::stderr(), "SKIP: ../shared/robots (the shared robot descriptions) is absent");
        None
    }
}

fn load(dir: &std::path::Path, name: &str) -> RobotModel {
    let options = UrdfOptions { package_root: Some(dir.join(name)) };
    RobotModel::from_urdf_file(&dir.join(name).join(format!("{name}.urdf")), &options)
        .unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[test]
fn the_expanded_panda_and_ur5e_urdfs_load_with_their_meshes() {
    let Some(dir) = robots() else { return };
    let panda = load(&dir, "panda");
    let names = panda.group_joint_names();
    for j in 1..=7 {
        assert!(names.contains(&format!("fer_joint{j}").as_str()), "{names:?}");
    }
    let ur = load(&dir, "ur5e");
    assert_eq!(
        ur.group_joint_names(),
        ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]
    );
    for (robot, links) in
        [(&panda, ["fer_link1", "fer_link4", "fer_hand"]), (&ur, ["shoulder_link", "forearm_link", "wrist_3_link"])]
    {
        for l in links {
            let k = robot.link_index(l).unwrap();
            assert!(!robot.links()[k].shapes.is_empty(), "{l}: its collision mesh was not loaded");
        }
    }
}

#[test]
fn ur5e_ik_returns_the_turn_nearest_the_seed() {
    let Some(dir) = robots() else { return };
    let robot = load(&dir, "ur5e");
    let tip = robot.link_index("tool0").unwrap();
    let wide: Vec<bool> = robot
        .group()
        .iter()
        .map(|&j| {
            let joint = &robot.joints()[j];
            joint.kind == JointKind::Revolute && joint.limits.as_ref().is_some_and(|l| l.upper - l.lower > TAU)
        })
        .collect();
    assert!(wide.iter().filter(|w| **w).count() >= 4, "the UR5e's ±2π joints: {wide:?}");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut poses = robot.new_poses();
    let (mut q, mut seed) = (vec![0.0; 6], vec![0.0; 6]);
    let mut checked = 0;
    for _ in 0..20 {
        robot.sample_configuration(&mut rng, &mut q);
        robot.sample_configuration(&mut rng, &mut seed);
        robot.fk(&q, &mut poses).unwrap();
        let target = *poses.world_from_link(tip);
        let out = solve_ik(&robot, tip, &target, None, Some(&seed), &IkSettings::default(), &mut rng);
        let Some(sol) = out.q else { continue };
        checked += 1;
        for i in (0..6).filter(|&i| wide[i]) {
            let b = robot.group_bounds()[i];
            for other in [sol[i] - TAU, sol[i] + TAU].into_iter().filter(|v| (b.0..=b.1).contains(v)) {
                assert!(
                    (sol[i] - seed[i]).abs() <= (other - seed[i]).abs(),
                    "joint {i}: {other} is a turn nearer the seed {} than the returned {}",
                    seed[i],
                    sol[i]
                );
            }
        }
    }
    assert!(checked >= 10, "only {checked} of 20 reachable targets solved");
}

/// A problem file's relative URDF path is relative to the file, not to the working directory
/// (the test runs in the crate's folder; the problem and its URDF lie in a temporary one).
#[test]
fn a_problem_files_relative_urdf_path_is_relative_to_the_file() {
    let dir = std::env::temp_dir().join(format!("ssdf-relative-urdf-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("robots")).unwrap();
    let urdf = r#"<robot name="one"><link name="base"/><link name="arm"><collision><geometry><sphere radius="0.05"/></geometry></collision></link>
  <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#;
    std::fs::write(dir.join("robots/one.urdf"), urdf).unwrap();
    let problem = ssdf_scene::Problem {
        format: "ssdf-problem".into(),
        version: 1,
        name: "relative".into(),
        source: "test".into(),
        robot: ssdf_scene::RobotSpec::Urdf { path: "robots/one.urdf".into(), package_root: None, group: None },
        world_from_base: ssdf_scene::Pose { position: [0.0; 3], orientation_xyzw: [0.0, 0.0, 0.0, 1.0] },
        noise_free: vec![],
        sensing: ssdf_scene::SensingModel::Isotropic { sigma_m: 0.02 },
        sensed_spheres: vec![],
        true_geometry: vec![],
        start: vec![0.0],
        goal: vec![0.5],
        goal_pose: None,
    };
    let file = dir.join("problem.json");
    problem.write(&file).unwrap();
    assert!(!std::path::Path::new("robots/one.urdf").exists(), "the working directory must not hold it");
    let back = ssdf_scene::Problem::read(&file).unwrap();
    let robot = back.robot.load().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(robot.dof(), 1);
    let _ = std::fs::remove_dir_all(&dir);
}
