//! Seeded mutation fuzzing of every parser and problem builder: valid examples (made here)
//! mutated byte-wise and number-wise (flips, cuts, repeats, extreme values such as 1e300, −1,
//! NaN, 2⁶⁴ − 1), each parsed in-process. Every input must give `Ok` or a clean `Err` — never
//! a panic — within a time cap per input and a memory cap on the whole test process (its
//! address space, Linux: an input that asks for more fails its allocation and aborts the test
//! instead of eating the machine). A crash input is written to `target/fuzz-crashes/` (to
//! become a regression test) and fails the test.
//!
//! Budget: `SSDF_FUZZ_CASES` inputs per target (default 150, what CI runs); a longer run:
//! `SSDF_FUZZ_CASES=20000 cargo test --release -p ssdf-cli --test fuzz_parsers`.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod common;
use common::ssdf;

/// Largest time one input may take (s), in a release build.
const TIME_CAP: Duration = Duration::from_secs(20);

/// The test process's address-space cap (bytes).
const MEMORY_CAP: u64 = 8 << 30;

/// Caps this process's address space at [`MEMORY_CAP`] (Linux; the `ssdf` children inherit it).
#[allow(unsafe_code)]
fn cap_memory() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        #[cfg(target_os = "linux")]
        {
            let limit = libc::rlimit { rlim_cur: MEMORY_CAP as libc::rlim_t, rlim_max: MEMORY_CAP as libc::rlim_t };
            // SAFETY: `setrlimit` reads the initialised struct behind a valid pointer.
            let rc = unsafe { libc::setrlimit(libc::RLIMIT_AS, &limit) };
            assert_eq!(rc, 0, "setrlimit(RLIMIT_AS) failed");
        }
    });
}

fn cases() -> usize {
    std::env::var("SSDF_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(150)
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ssdf-fuzz-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

const EXTREMES: [&str; 10] = ["1e300", "-1", "NaN", "0", "18446744073709551615", "1e-300", "-0", "1e30", "inf", "3"];

/// One mutation of `seed`.
fn mutate(seed: &[u8], rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut v = seed.to_vec();
    for _ in 0..rng.gen_range(1..4) {
        if v.is_empty() {
            v.push(b'0');
        }
        let at = rng.gen_range(0..v.len());
        match rng.gen_range(0..7) {
            0 => v[at] ^= 1 << rng.gen_range(0..8),
            1 => v[at] = rng.gen(),
            2 => {
                let end = (at + rng.gen_range(1..32)).min(v.len());
                v.drain(at..end);
            }
            3 => {
                let end = (at + rng.gen_range(1..32)).min(v.len());
                let piece = v[at..end].to_vec();
                v.splice(at..at, piece);
            }
            4 => v.truncate(at),
            _ => {
                // Replace the number around `at` (or insert one) by an extreme value.
                let is_num = |b: u8| b.is_ascii_digit() || b == b'.' || b == b'-' || b == b'e';
                let (mut s, mut e) = (at, at);
                while s > 0 && is_num(v[s - 1]) {
                    s -= 1;
                }
                while e < v.len() && is_num(v[e]) {
                    e += 1;
                }
                let x = EXTREMES[rng.gen_range(0..EXTREMES.len())].as_bytes().to_vec();
                v.splice(s..e, x);
            }
        }
    }
    v
}

/// Runs `parse` on `cases()` mutations of each seed: no panic, each within [`TIME_CAP`].
fn fuzz(target: &str, seeds: &[Vec<u8>], parse: impl Fn(&[u8])) {
    cap_memory();
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed ^ target.len() as u64);
    let (mut ok_inputs, n) = (0usize, cases());
    for i in 0..n {
        let input = if i < seeds.len() { seeds[i].clone() } else { mutate(&seeds[i % seeds.len()], &mut rng) };
        let t = Instant::now();
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| parse(&input)));
        let took = t.elapsed();
        if result.is_err() || took > TIME_CAP {
            let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/fuzz-crashes");
            std::fs::create_dir_all(&dir).unwrap();
            let f = dir.join(format!("{target}-{i}"));
            std::fs::write(&f, &input).unwrap();
            panic!(
                "{target}: input {i} {} ({took:?}); written to {}",
                if result.is_err() { "panicked" } else { "took too long" },
                f.display()
            );
        }
        ok_inputs += 1;
    }
    eprintln!("{target}: {ok_inputs} inputs, no panic");
}

/// Writes `bytes` to `dir/name` and returns the path.
fn put(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn problem_files_and_the_worlds_built_from_them() {
    let dir = temp_dir("problem");
    let p = dir.join("p.json");
    common::ok(&ssdf(&["scene", "generate", "--seed", "1", "--out", p.to_str().unwrap()]));
    // A short version (a few spheres) keeps each case fast; the full one once.
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    v["sensed_spheres"].as_array_mut().unwrap().truncate(12);
    v["true_geometry"].as_array_mut().unwrap().truncate(2);
    let short = serde_json::to_vec_pretty(&v).unwrap();
    let robot = ssdf_robot::RobotModel::fetch();
    fuzz("problem", &[short, std::fs::read(&p).unwrap()], |bytes| {
        let f = put(&dir, "m.json", bytes);
        if let Ok(p) = ssdf_scene::Problem::read(&f) {
            if p.validate_for(&robot, "m.json").is_ok() {
                let world = ssdf_scene::CollisionWorld::new(&p.noise_free, &p.sphere_list(), 0.4);
                let mut poses = robot.new_poses();
                let _ = world.config_valid(&robot, &p.start, &mut poses);
                let _ = world.motion_valid(&robot, &p.start, &p.goal, &mut poses);
            }
        }
    });
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn path_files_given_to_risk() {
    let dir = temp_dir("path");
    let p = dir.join("p.json");
    let path = dir.join("path.json");
    let (ps, paths) = (p.to_str().unwrap(), path.to_str().unwrap());
    common::ok(&ssdf(&["scene", "generate", "--seed", "2", "--out", ps]));
    common::ok(&ssdf(&["plan", "--problem", ps, "--method", "inflated", "--out", paths]));
    let seed = std::fs::read(&path).unwrap();
    cap_memory();
    // A subprocess per input: fewer cases.
    let n = (cases() / 10).max(10);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for i in 0..n {
        let input = mutate(&seed, &mut rng);
        let f = put(&dir, "m.json", &input);
        let out = ssdf(&["risk", "--problem", ps, "--path", f.to_str().unwrap(), "--samples", "50"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(matches!(out.status.code(), Some(0 | 1)) && !err.contains("panicked"), "input {i}: {err}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn motionbenchmaker_scene_and_request_files() {
    let dir = temp_dir("mbm");
    let scene = b"world:
  collision_objects:
    - id: table_top
      header:
        frame_id: base_link
      primitives:
        - type: box
          dimensions: [0.6, 1.2, 0.04]
      primitive_poses:
        - position: [0.8, 0.0, 0.7]
          orientation: [0, 0, 0, 1]
    - id: Can1
      primitives:
        - type: cylinder
          dimensions: [0.12, 0.03]
      primitive_poses:
        - position: [0.7, 0.1, 0.78]
          orientation: [0, 0, 0, 1]
    - id: Object1
      primitives:
        - type: box
          dimensions: [0.1, 0.1, 0.2]
        - type: sphere
          dimensions: [0.04]
      primitive_poses:
        - position: [0.75, -0.3, 0.82]
          orientation: [0, 0, 0.38, 0.92]
        - position: [0.75, -0.3, 0.96]
          orientation: [0, 0, 0, 1]
"
    .to_vec();
    let request = b"start_state:
  joint_state:
    name: [torso_lift_joint, shoulder_pan_joint, shoulder_lift_joint, upperarm_roll_joint, elbow_flex_joint, forearm_roll_joint, wrist_flex_joint, wrist_roll_joint]
    position: [0.1, 1.32, 1.4, -0.2, 1.72, 0, 1.66, 0]
goal_constraints:
  - joint_constraints:
      - {joint_name: torso_lift_joint, position: 0.2}
      - {joint_name: shoulder_pan_joint, position: 0.1}
      - {joint_name: shoulder_lift_joint, position: 0.2}
      - {joint_name: upperarm_roll_joint, position: 0.0}
      - {joint_name: elbow_flex_joint, position: 1.0}
      - {joint_name: forearm_roll_joint, position: 0.0}
      - {joint_name: wrist_flex_joint, position: 0.5}
      - {joint_name: wrist_roll_joint, position: 0.0}
"
    .to_vec();
    let robot = ssdf_robot::RobotModel::fetch();
    let good_request = put(&dir, "good_request.yaml", &request);
    let good_scene = put(&dir, "good_scene.yaml", &scene);
    let covering = ssdf_scene::CoveringSettings::default();
    fuzz("mbm-scene", &[scene], |bytes| {
        let s = put(&dir, "scene.yaml", bytes);
        let _ = ssdf_scene::from_mbm(&robot, &s, &good_request, 0.02, &covering, 0);
    });
    fuzz("mbm-request", &[request], |bytes| {
        let r = put(&dir, "request.yaml", bytes);
        let _ = ssdf_scene::from_mbm(&robot, &good_scene, &r, 0.02, &covering, 0);
    });
    std::fs::remove_dir_all(&dir).ok();
}

/// A binary STL of a tetrahedron (four facets).
fn tetrahedron_stl() -> Vec<u8> {
    let v = [[0.0f32, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]];
    let faces = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
    let mut b = vec![0u8; 80];
    b.extend_from_slice(&(faces.len() as u32).to_le_bytes());
    for f in faces {
        b.extend_from_slice(&[0u8; 12]);
        for i in f {
            for c in v[i] {
                b.extend_from_slice(&c.to_le_bytes());
            }
        }
        b.extend_from_slice(&[0, 0]);
    }
    b
}

#[test]
fn urdf_and_stl_files() {
    let dir = temp_dir("urdf");
    put(&dir, "tet.stl", &tetrahedron_stl());
    let urdf = br#"<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"><collision><geometry><box size="0.2 0.2 0.1"/></geometry></collision></link>
  <link name="upper">
    <collision><origin xyz="0 0 0.2" rpy="0 0 0"/><geometry><cylinder radius="0.04" length="0.4"/></geometry></collision>
  </link>
  <link name="hand"><collision><geometry><mesh filename="tet.stl" scale="1 1 1"/></geometry></collision>
    <collision><origin xyz="0 0 0.05"/><geometry><sphere radius="0.03"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="upper"/><origin xyz="0 0 0.05"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="continuous"><parent link="upper"/><child link="hand"/><origin xyz="0 0 0.4" rpy="0 1.57 0"/>
    <axis xyz="0 1 0"/></joint>
</robot>
"#
    .to_vec();
    let options = ssdf_robot::UrdfOptions::default();
    let exercise = |m: &ssdf_robot::RobotModel| {
        let q = vec![0.3; m.dof()];
        let mut poses = m.new_poses();
        if m.fk(&q, &mut poses).is_ok() {
            for l in 0..m.links().len() {
                let _ = m.signed_distance(&poses, l, &nalgebra::Point3::new(0.1, 0.2, 0.3));
            }
        }
    };
    fuzz("urdf", std::slice::from_ref(&urdf), |bytes| {
        let text = String::from_utf8_lossy(bytes);
        if let Ok(m) = ssdf_robot::RobotModel::from_urdf_str(&text, "m.urdf", &dir, &options) {
            exercise(&m);
        }
    });
    let text = String::from_utf8_lossy(&urdf).into_owned();
    fuzz("stl", &[tetrahedron_stl()], |bytes| {
        put(&dir, "tet.stl", bytes);
        if let Ok(m) = ssdf_robot::RobotModel::from_urdf_str(&text, "m.urdf", &dir, &options) {
            exercise(&m);
        }
    });
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn point_clouds() {
    use ssdf_scene::CloudFormat;
    let pts: Vec<[f32; 3]> = (0..40).map(|i| [0.6 + 0.01 * i as f32, 0.1, 0.8]).collect();
    let mut ply_ascii = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
        pts.len()
    );
    let mut xyz = String::new();
    for p in &pts {
        ply_ascii += &format!("{} {} {}\n", p[0], p[1], p[2]);
        xyz += &format!("{}, {}, {}\n", p[0], p[1], p[2]);
    }
    let mut ply_bin = format!("ply\nformat binary_little_endian 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n", pts.len()).into_bytes();
    for p in &pts {
        for c in p {
            ply_bin.extend_from_slice(&c.to_le_bytes());
        }
    }
    let pcd_head = |data: &str| {
        format!("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n", n = pts.len())
    };
    let mut pcd_ascii = pcd_head("ascii");
    for p in &pts {
        pcd_ascii += &format!("{} {} {}\n", p[0], p[1], p[2]);
    }
    let mut pcd_bin = pcd_head("binary").into_bytes();
    for p in &pts {
        for c in p {
            pcd_bin.extend_from_slice(&c.to_le_bytes());
        }
    }
    let settings = ssdf_scene::CloudSettings::default();
    let robot = ssdf_robot::RobotModel::fetch();
    let mut poses = robot.new_poses();
    robot.fk(&[0.1, 1.32, 1.4, -0.2, 1.72, 0.0, 1.66, 0.0], &mut poses).unwrap();
    let sense = |cloud: ssdf_scene::Cloud| {
        let _ = ssdf_scene::sense_cloud(&cloud.points, &[], Some((&robot, &poses)), &settings);
    };
    fuzz("ply", &[ply_ascii.into_bytes(), ply_bin], |b| {
        if let Ok(c) = ssdf_scene::parse_cloud(b, CloudFormat::Ply, "m.ply") {
            sense(c);
        }
    });
    fuzz("pcd", &[pcd_ascii.into_bytes(), pcd_bin], |b| {
        if let Ok(c) = ssdf_scene::parse_cloud(b, CloudFormat::Pcd, "m.pcd") {
            sense(c);
        }
    });
    fuzz("xyz", &[xyz.into_bytes()], |b| {
        if let Ok(c) = ssdf_scene::parse_cloud(b, CloudFormat::Xyz, "m.xyz") {
            sense(c);
        }
    });
}

#[test]
fn model_folders_and_datasets() {
    let dir = temp_dir("model");
    let (d, m) = (dir.join("data"), dir.join("model"));
    common::ok(&ssdf(&[
        "dataset",
        "--configs",
        "3",
        "--random",
        "10",
        "--near",
        "1",
        "--inside",
        "1",
        "--out",
        d.to_str().unwrap(),
    ]));
    common::ok(&ssdf(&["train", "--data", d.to_str().unwrap(), "--out", m.to_str().unwrap(), "--epochs", "1"]));
    let query = |dir: &Path| {
        if let Ok(net) = ssdf_model::NeuralSdf::load(dir) {
            use ssdf_model::DistanceModel;
            let mut e = ssdf_model::DistanceEval::default();
            let q = vec![0.1; net.dof()];
            let _ = net.eval_points(&q, &[[0.6, 0.0, 0.8]], &mut e);
        }
    };
    let config = std::fs::read(m.join("config.json")).unwrap();
    let weights = std::fs::read(m.join("model.safetensors")).unwrap();
    fuzz("model-config", std::slice::from_ref(&config), |b| {
        put(&m, "config.json", b);
        query(&m);
    });
    // Without the recorded checkpoint hashes (which refuse any edited weights at once), so the
    // mutations reach the safetensors reader.
    let mut c: serde_json::Value = serde_json::from_slice(&config).unwrap();
    c.as_object_mut().unwrap().remove("checkpoint");
    put(&m, "config.json", c.to_string().as_bytes());
    fuzz("model-weights", &[weights], |b| {
        put(&m, "model.safetensors", b);
        query(&m);
    });
    // The link-frame architecture: its config (architecture kind, link regions, settings) and
    // its per-link tensors.
    let lf = dir.join("link-frame");
    common::ok(&ssdf(&[
        "train",
        "--out",
        lf.to_str().unwrap(),
        "--rows-per-link",
        "2000",
        "--epochs",
        "1",
        "--hidden",
        "8",
        "--depth",
        "1",
    ]));
    let fetch = ssdf_robot::RobotModel::fetch();
    let query_lf = |dir: &Path| {
        if let Ok(net) = ssdf_model::NeuralSdf::load(dir).and_then(|n| n.for_robot(&fetch)) {
            use ssdf_model::DistanceModel;
            let mut e = ssdf_model::DistanceEval::default();
            let _ = net.eval_points(&[0.1; 8], &[[0.6, 0.0, 0.8], [9.0, 0.0, 0.0]], &mut e);
        }
    };
    let config = std::fs::read(lf.join("config.json")).unwrap();
    let weights = std::fs::read(lf.join("model.safetensors")).unwrap();
    fuzz("link-frame-config", std::slice::from_ref(&config), |b| {
        put(&lf, "config.json", b);
        query_lf(&lf);
    });
    let mut c: serde_json::Value = serde_json::from_slice(&config).unwrap();
    c.as_object_mut().unwrap().remove("checkpoint");
    put(&lf, "config.json", c.to_string().as_bytes());
    fuzz("link-frame-weights", &[weights], |b| {
        put(&lf, "model.safetensors", b);
        query_lf(&lf);
    });
    let data = std::fs::read(d.join("dataset.ssdfd")).unwrap();
    fuzz("dataset", &[data], |b| {
        let f = put(&dir, "m.ssdfd", b);
        let _ = ssdf_model::Dataset::read(&f);
    });
    std::fs::remove_dir_all(&dir).ok();
}

/// The memory cap holds: under it, asking for twice its size fails (instead of succeeding on a
/// machine with that much memory, or swapping).
#[test]
#[cfg(target_os = "linux")]
fn the_memory_cap_holds() {
    cap_memory();
    let mut v: Vec<u8> = Vec::new();
    assert!(v.try_reserve_exact(2 * MEMORY_CAP as usize).is_err());
}
