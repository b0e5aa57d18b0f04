//! Scene integration tests: generator ranges and validity, collision checking against a brute
//! force reference, problem files, and the real MotionBenchMaker problems (needs `../shared`;
//! skipped with a printed reason when absent).

use std::io::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use nalgebra::Point3;
use rand::SeedableRng;
use ssdf_robot::{fetch::FETCH_ARM_WITH_TORSO, RobotModel, UrdfOptions};
use ssdf_scene::{
    from_mbm, generate, nominal_scene, CollisionWorld, CoveringSettings, GenerateOutcome, GeneratorSettings, Problem,
};

fn note(msg: &str) {
    let _ = writeln!(std::io::stderr(), "{msg}");
}

fn shared() -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared");
    if p.is_dir() {
        Some(p)
    } else {
        note("SKIP: ../shared (the project's shared data folder) is absent");
        None
    }
}

fn problems(n: u64) -> Vec<Problem> {
    let robot = RobotModel::fetch();
    let s = GeneratorSettings::default();
    (0..n)
        .map(|seed| match generate(&robot, seed, &s) {
            GenerateOutcome::Generated(p, _) => *p,
            GenerateOutcome::Failed { last_reason, .. } => panic!("seed {seed}: {last_reason}"),
        })
        .collect()
}

#[test]
fn generator_respects_the_paper_perturbations_and_validity() {
    let t0 = Instant::now();
    let set = problems(50);
    note(&format!("generated 50 problems in {:.2} s", t0.elapsed().as_secs_f64()));
    let robot = RobotModel::fetch();
    let nominal = nominal_scene();
    let mut poses = robot.new_poses();
    let mut spheres = 0;
    for p in &set {
        let table_from_base = p.world_from_base.isometry();
        // Base perturbation: ±10 cm per axis, ±90° yaw (checked on base_from_table = T).
        let t = table_from_base.inverse();
        for v in t.translation.vector.iter() {
            assert!(v.abs() <= 0.1 + 1e-9, "{v}");
        }
        let (roll, pitch, yaw) = t.rotation.euler_angles();
        assert!(roll.abs() < 1e-9 && pitch.abs() < 1e-9 && yaw.abs() <= std::f64::consts::FRAC_PI_2 + 1e-9);
        // Object perturbations, in the table frame.
        for o in p.true_geometry.iter().chain(p.noise_free.iter().filter(|o| o.name == "Can1")) {
            let (nom, _) = nominal.iter().find(|(n, _)| n.name == o.name).unwrap();
            let in_table = table_from_base * o.pose.isometry();
            let d = in_table.translation.vector - nalgebra::Vector3::from(nom.pose.position);
            assert!(d.amax() <= 0.025 + 1e-9, "{} moved {d}", o.name);
            let (r, pi, y) = in_table.rotation.euler_angles();
            assert!(r.abs() < 1e-9 && pi.abs() < 1e-9 && y.abs() <= 15f64.to_radians() + 1e-9, "{} yaw {y}", o.name);
        }
        // Table is where the nominal table is, in the table frame.
        let table = table_from_base * p.noise_free[0].pose.isometry();
        assert!((table.translation.vector - nalgebra::Vector3::new(1.05, 0.0, 0.70)).norm() < 1e-9);
        // Start and goal valid in the planner's world; goal reaches its pose.
        let world = CollisionWorld::new(&p.noise_free, &p.sphere_list(), 0.0);
        assert!(world.config_valid(&robot, &p.start, &mut poses));
        assert!(world.config_valid(&robot, &p.goal, &mut poses));
        let g = p.goal_pose.as_ref().unwrap();
        robot.fk(&p.goal, &mut poses).unwrap();
        let tip = poses.world_from_link(robot.link_index(&g.link).unwrap());
        let want = g.pose.isometry();
        assert!((tip.translation.vector - want.translation.vector).norm() <= 1e-4 + 1e-9);
        assert!(tip.rotation.angle_to(&want.rotation) <= 0.003 + 1e-9);
        spheres += p.sensed_spheres.len();
    }
    note(&format!("mean sensed spheres per problem: {}", spheres / set.len()));
    // Determinism: problem 7 is the same when generated alone.
    assert!(problems(8)[7] == set[7], "problem 7 differs when generated alone");
}

/// `states` random configurations checked by the grid checker and by the brute-force reference,
/// which must agree; returns how many were free.
fn free_states_agreeing_with_brute_force(
    world: &CollisionWorld,
    robot: &RobotModel,
    rng: &mut rand_chacha::ChaCha8Rng,
    states: usize,
    what: &str,
) -> usize {
    let mut q = vec![0.0; robot.dof()];
    let mut poses = robot.new_poses();
    let mut free = 0;
    for _ in 0..states {
        robot.sample_configuration(rng, &mut q);
        robot.fk(&q, &mut poses).unwrap();
        let fast = world.state_valid(robot, &poses);
        assert_eq!(fast, world.state_valid_brute_force(robot, &poses), "q={q:?} {what}");
        free += fast as usize;
    }
    note(&format!("{what}: {free} of {states} random states free"));
    free
}

#[test]
fn collision_checker_agrees_with_brute_force() {
    let p = &problems(1)[0];
    let robot = RobotModel::fetch();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    // 2 × 5000 = 10,000 random configurations in all.
    for inflation in [0.0, 0.4] {
        let world = CollisionWorld::new(&p.noise_free, &p.sphere_list(), inflation);
        let free =
            free_states_agreeing_with_brute_force(&world, &robot, &mut rng, 5_000, &format!("inflation {inflation}"));
        assert!(free > 500 && free < 5_000 - 500);
    }
}

/// The same check in a dense cloud of 3000 small spheres around the arm's workspace (many per
/// grid cell, each filed in several), with the table as well.
#[test]
fn collision_checker_agrees_with_brute_force_in_a_dense_cloud() {
    use rand::Rng;
    let p = &problems(1)[0];
    let robot = RobotModel::fetch();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let spheres: Vec<([f64; 3], f64)> = (0..3000)
        .map(|_| {
            let c = [rng.gen_range(0.2..1.0), rng.gen_range(-0.5..0.5), rng.gen_range(0.5..1.3)];
            (c, rng.gen_range(0.003..0.012))
        })
        .collect();
    let world = CollisionWorld::new(&p.noise_free, &spheres, 0.0);
    let free = free_states_agreeing_with_brute_force(&world, &robot, &mut rng, 1_000, "dense cloud");
    assert!(free > 50 && free < 1_000 - 50);
}

/// Far sensed spheres (a point-cloud outlier at 100 m, spheres at 10⁴, 10⁵ and 10³⁰ m, a 5 m
/// sphere): the world builds in bounded memory (it once asked for 18.9 GB at 100 m and
/// panicked beyond) and still agrees with the brute-force checker, the generated problem's
/// spheres included.
#[test]
fn far_and_huge_spheres_keep_the_checker_bounded_and_exact() {
    let p = &problems(1)[0];
    let robot = RobotModel::fetch();
    let mut spheres = p.sphere_list();
    for far in [100.0, 200.0, 1e4, 1e5, 1e30, -1e30] {
        spheres.push(([far, far, far], 0.02));
    }
    spheres.push(([0.0, 2.0, 0.0], 5.0));
    let t = std::time::Instant::now();
    let world = CollisionWorld::new(&p.noise_free, &spheres, 0.0);
    assert!(t.elapsed().as_secs_f64() < 30.0, "world build took {:?}", t.elapsed());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    free_states_agreeing_with_brute_force(&world, &robot, &mut rng, 500, "far and huge spheres");
    // Without the 5 m sphere (which touches every state), some states are free.
    spheres.pop();
    let world = CollisionWorld::new(&p.noise_free, &spheres, 0.0);
    let free = free_states_agreeing_with_brute_force(&world, &robot, &mut rng, 1_000, "far spheres");
    assert!(free > 50, "{free} free");
}

#[test]
fn problem_files_round_trip_and_reject_bad_input() {
    let p = &problems(1)[0];
    let dir = std::env::temp_dir().join(format!("ssdf-scene-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("p.json");
    p.write(&f).unwrap();
    assert!(&Problem::read(&f).unwrap() == p, "problem file round trip is not lossless");
    let text = std::fs::read_to_string(&f).unwrap();
    std::fs::write(&f, &text[..text.len() / 2]).unwrap();
    let e = Problem::read(&f).unwrap_err().to_string();
    assert!(e.contains("p.json"), "{e}");
    let mut bad = p.clone();
    bad.noise_free[0].shape = ssdf_scene::Primitive::Box { size_m: [1.0, -2.0, 0.04] };
    bad.write(&f).unwrap();
    let e = Problem::read(&f).unwrap_err().to_string();
    assert!(e.contains("table_top") && e.contains("size_m.y"), "{e}");
    let mut bad = p.clone();
    bad.start.pop();
    assert!(bad.validate_for(&RobotModel::fetch(), "x").unwrap_err().to_string().contains("start"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn motionbenchmaker_problems_load() {
    let Some(shared) = shared() else { return };
    let builtin = RobotModel::fetch();
    let urdf = shared.join("robots/fetch/fetch.urdf");
    let mut mesh = RobotModel::from_urdf_file(&urdf, &UrdfOptions { package_root: Some(shared.join("robots/fetch")) })
        .unwrap()
        .with_group(&FETCH_ARM_WITH_TORSO)
        .unwrap();
    // As in the requests' start states: fingers open (0.05 m), the rest at 0.
    mesh.set_held_value("l_gripper_finger_joint", 0.05).unwrap();
    mesh.set_held_value("r_gripper_finger_joint", 0.05).unwrap();
    for family in ["table_pick_fetch", "table_under_pick_fetch"] {
        let dir = shared.join("benchmarks/motionbenchmaker-fetch").join(family);
        let (mut ok_builtin, mut ok_mesh, mut n) = (0, 0, 0);
        for i in 1..=50 {
            let scene = dir.join(format!("scene{i:04}.yaml"));
            let request = dir.join(format!("request{i:04}.yaml"));
            let p = from_mbm(&builtin, &scene, &request, 0.02, &CoveringSettings::default(), 0).unwrap();
            p.validate_for(&builtin, "mbm").unwrap();
            n += 1;
            // Validity against the true scene (table + true object shapes as noise-free).
            let all: Vec<_> = p.noise_free.iter().chain(&p.true_geometry).cloned().collect();
            let mut world = CollisionWorld::new(&all, &[], 0.0);
            for (robot, count) in [(&builtin, &mut ok_builtin), (&mesh, &mut ok_mesh)] {
                // The mesh model's convex-hull torso swallows the tucked arm (see ssdf-robot's
                // tests), so its self-collision is not meaningful here: environment only.
                world.check_self = std::ptr::eq(robot, &builtin);
                let mut poses = robot.new_poses();
                if world.config_valid(robot, &p.start, &mut poses) && world.config_valid(robot, &p.goal, &mut poses) {
                    *count += 1;
                }
            }
        }
        note(&format!("{family}: {n} loaded; collision-free start and goal: built-in {ok_builtin}, mesh {ok_mesh}"));
        assert_eq!(n, 50);
        assert!(ok_builtin >= 40, "{family}: only {ok_builtin} valid under the built-in Fetch");
    }
    // Malformed input names the file and field.
    let tmp = std::env::temp_dir().join(format!("ssdf-mbm-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let s = tmp.join("scene.yaml");
    std::fs::write(&s, "world:\n  collision_objects:\n    - id: X\n      primitives:\n        - type: box\n          dimensions: [0.1, -0.2, 0.3]\n      primitive_poses:\n        - position: [0, 0, 0]\n          orientation: [0, 0, 0, 1]\n").unwrap();
    let e = ssdf_scene::mbm::read_scene(&s).unwrap_err().to_string();
    assert!(e.contains("scene.yaml") && e.contains("'X'") && e.contains("size_m.y"), "{e}");
    std::fs::write(&s, "world: [unclosed").unwrap();
    assert!(ssdf_scene::mbm::read_scene(&s).unwrap_err().to_string().contains("scene.yaml"));
    let r = tmp.join("request.yaml");
    let text =
        std::fs::read_to_string(shared.join("benchmarks/motionbenchmaker-fetch/table_pick_fetch/request0001.yaml"))
            .unwrap()
            .replace("joint_name: elbow_flex_joint", "joint_name: elbow_bend_joint");
    assert!(text.contains("elbow_bend_joint"));
    std::fs::write(&r, text).unwrap();
    let e = ssdf_scene::mbm::read_request(&r, &builtin).unwrap_err().to_string();
    assert!(e.contains("request.yaml") && e.contains("elbow_bend_joint"), "{e}");
    let _ = Point3::<f64>::origin();
    std::fs::remove_dir_all(&tmp).ok();
}

/// MoveIt scene objects are imported or refused, never dropped: a mesh object, a pose in
/// another frame and a sensed object too large to cover are refused by name; a 1e300 m box is
/// refused as a size (it once hung the covering).
#[test]
fn motionbenchmaker_objects_are_imported_or_refused_never_dropped() {
    let dir = std::env::temp_dir().join(format!("ssdf-scene-mbm-refuse-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let request = dir.join("request.yaml");
    std::fs::write(
        &request,
        "start_state:\n  joint_state:\n    name: [torso_lift_joint, shoulder_pan_joint, shoulder_lift_joint, upperarm_roll_joint, elbow_flex_joint, forearm_roll_joint, wrist_flex_joint, wrist_roll_joint]\n    position: [0.1, 1.32, 1.4, -0.2, 1.72, 0, 1.66, 0]\ngoal_constraints:\n  - joint_constraints:\n      - {joint_name: torso_lift_joint, position: 0.2}\n      - {joint_name: shoulder_pan_joint, position: 0.1}\n      - {joint_name: shoulder_lift_joint, position: 0.2}\n      - {joint_name: upperarm_roll_joint, position: 0.0}\n      - {joint_name: elbow_flex_joint, position: 1.0}\n      - {joint_name: forearm_roll_joint, position: 0.0}\n      - {joint_name: wrist_flex_joint, position: 0.5}\n      - {joint_name: wrist_roll_joint, position: 0.0}\n",
    )
    .unwrap();
    let object = |extra: &str, dims: &str| {
        format!(
            "world:\n  collision_objects:\n    - id: Thing\n{extra}      primitives:\n        - type: box\n          dimensions: {dims}\n      primitive_poses:\n        - position: [0.8, 0, 0.8]\n          orientation: [0, 0, 0, 1]\n"
        )
    };
    let robot = RobotModel::fetch();
    let covering = ssdf_scene::CoveringSettings::default();
    let run = |text: String| {
        let scene = dir.join("scene.yaml");
        std::fs::write(&scene, text).unwrap();
        ssdf_scene::from_mbm(&robot, &scene, &request, 0.02, &covering, 0)
    };
    let ok = run(object("      header:\n        frame_id: base_link\n", "[0.1, 0.1, 0.1]")).unwrap();
    assert!(!ok.sensed_spheres.is_empty());
    for (extra, dims, needle) in [
        ("      meshes:\n        - {vertices: [[0, 0, 0]]}\n", "[0.1, 0.1, 0.1]", "meshes"),
        ("      header:\n        frame_id: odom\n", "[0.1, 0.1, 0.1]", "frame_id"),
        ("", "[10, 10, 10]", "spheres"),
        ("", "[1e300, 1, 1]", "size_m"),
    ] {
        let e = run(object(extra, dims)).unwrap_err().to_string();
        assert!(e.contains("Thing") || e.contains(needle), "{e}");
        assert!(e.contains(needle), "{e}");
    }
    std::fs::remove_dir_all(&dir).ok();
}
