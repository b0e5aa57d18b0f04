//! The link-frame model end to end: ∂μ/∂q against finite differences through the kinematics,
//! the link-frame transform against the robot's forward kinematics, a tiny model against the
//! analytic distance of a sphere link (and the conservative answer beyond its training
//! region), resume, and refused folders (wrong robot, wrong links, wrong σ, corrupt weights).

use std::path::{Path, PathBuf};

use nalgebra::Point3;
use ssdf_model::{DistanceEval, DistanceModel, LinkFrameSettings, LinkFrameTrainer, NeuralSdf, PairGradients};
use ssdf_robot::RobotModel;

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ssdf-lf-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    d
}

/// A small, quickly trained Fetch model (accuracy does not matter for the gradient tests).
fn tiny_fetch(dir: &Path) -> NeuralSdf {
    let s = LinkFrameSettings {
        rows_per_link: 20_000,
        validation_rows_per_link: 2_000,
        epochs: 1,
        hidden: 24,
        depth: 2,
        octaves: 3,
        ..Default::default()
    };
    let mut t = LinkFrameTrainer::new(&RobotModel::fetch(), s).unwrap();
    t.run_epoch(&|_, _| {});
    t.save(dir).unwrap();
    NeuralSdf::load(dir).unwrap().for_robot(&RobotModel::fetch()).unwrap()
}

/// A one-joint robot whose only moving link is a sphere of radius 0.1 m at (0.3, 0, 0.2) in
/// its frame, on a revolute joint about z.
const SPHERE_URDF: &str = r#"<robot name="sphere_arm">
  <link name="base"/>
  <link name="ball"><collision><origin xyz="0.3 0 0.2"/><geometry><sphere radius="0.1"/></geometry></collision></link>
  <joint name="turn" type="revolute"><parent link="base"/><child link="ball"/><origin xyz="0 0 0.5"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>"#;

fn sphere_robot() -> RobotModel {
    RobotModel::from_urdf_str(SPHERE_URDF, "sphere_arm", Path::new("."), &Default::default()).unwrap()
}

#[test]
fn dmean_dq_matches_finite_differences_through_the_kinematics() {
    let dir = temp_dir("fd");
    let model = tiny_fetch(&dir);
    let q = [0.1, 1.32, 1.4, -0.2, 1.72, 0.0, 1.66, 0.0];
    let pts = [[0.6, 0.1, 0.8], [0.2, -0.3, 1.1], [0.05, -0.13, 0.84], [0.9, 0.4, 0.6], [3.0, -2.5, 3.0]];
    let mut e = DistanceEval::default();
    model.eval_points(&q, &pts, &mut e).unwrap();
    let h = 2e-4;
    let (mut checked, mut bad) = (0, Vec::new());
    for i in 0..8 {
        let (mut ep, mut em) = (DistanceEval::default(), DistanceEval::default());
        let (mut qp, mut qm) = (q, q);
        qp[i] += h;
        qm[i] -= h;
        model.eval_points(&qp, &pts, &mut ep).unwrap();
        model.eval_points(&qm, &pts, &mut em).unwrap();
        for r in 0..pts.len() {
            for k in 0..11 {
                let fd = (ep.mean(r, k) - em.mean(r, k)) / (2.0 * h);
                let an = e.dmean_dq(r, k)[i];
                checked += 1;
                if (fd - an).abs() > 2e-3 + 0.02 * fd.abs() {
                    bad.push((i, r, k, fd, an));
                }
            }
        }
    }
    // A ReLU kink inside ±h breaks a difference quotient now and then: allow 1 %.
    assert!(bad.len() * 100 <= checked, "{} of {checked} mismatched: {:?}", bad.len(), &bad[..bad.len().min(8)]);

    // The per-pair path (the planner's) gives the same ∂μ/∂q, and ∂μ/∂x against differences in x.
    let pairs: Vec<(usize, usize)> = (0..pts.len()).flat_map(|r| [(r, 0), (r, 4), (r, 8)]).collect();
    let (mut out, mut g) = (DistanceEval::default(), PairGradients::default());
    model.eval_pair_jacobians(&q, &pts, &pairs, &mut out, &mut g).unwrap();
    for (p, &(r, k)) in pairs.iter().enumerate() {
        for i in 0..8 {
            assert!((g.dq(p)[i] - e.dmean_dq(r, k)[i]).abs() < 1e-6, "pair {p} joint {i}");
        }
        assert!((out.mean(r, k) - e.mean(r, k)).abs() < 1e-7);
        for a in 0..3 {
            let (mut xp, mut xm) = (pts[r], pts[r]);
            xp[a] += h;
            xm[a] -= h;
            let (mut ep, mut em) = (DistanceEval::default(), DistanceEval::default());
            model.eval_points_no_jacobian(&q, &[xp], &mut ep).unwrap();
            model.eval_points_no_jacobian(&q, &[xm], &mut em).unwrap();
            let fd = (ep.mean(0, k) - em.mean(0, k)) / (2.0 * h);
            let an = g.dmean_dx[p * 3 + a];
            assert!((fd - an).abs() < 5e-3 + 0.03 * fd.abs(), "pair {p} axis {a}: fd {fd} vs {an}");
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn link_frame_transform_matches_the_robot_kinematics() {
    // A point given in a link's frame, put into the world by the robot's FK, is evaluated by
    // the model exactly as that link-frame point fed to the link's network directly.
    let dir = temp_dir("tf");
    let model = tiny_fetch(&dir);
    let robot = RobotModel::fetch();
    let lf = model.link_frame().expect("a link-frame model");
    let q = [0.2, -0.4, 0.3, 1.0, -1.2, 0.5, 0.8, -0.3];
    let mut poses = robot.new_poses();
    robot.fk(&q, &mut poses).unwrap();
    for (k, &l) in robot.distance_links().iter().enumerate() {
        let y = Point3::new(0.05, -0.02, 0.07);
        let x = poses.world_from_link(l) * y;
        let mut e = DistanceEval::default();
        model.eval_points_no_jacobian(&q, &[[x.x, x.y, x.z]], &mut e).unwrap();
        let direct = lf.eval_link_frame_points(k, &[[0.05, -0.02, 0.07]]);
        assert!((e.mean(0, k) - direct[0].0).abs() < 1e-5, "link {k}: {} vs {}", e.mean(0, k), direct[0].0);
        assert!((e.std(0, k) - direct[0].1).abs() < 1e-6);
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn tiny_model_learns_a_sphere_link_and_is_conservative_beyond_its_region() {
    let robot = sphere_robot();
    assert_eq!(robot.distance_links().len(), 1, "the ball is the only link with geometry");
    let s = LinkFrameSettings {
        rows_per_link: 60_000,
        validation_rows_per_link: 5_000,
        epochs: 6,
        hidden: 32,
        depth: 2,
        octaves: 3,
        reach_m: 1.5,
        ..Default::default()
    };
    let dir = temp_dir("sphere");
    let mut t = LinkFrameTrainer::new(&robot, s).unwrap();
    for _ in 0..6 {
        t.run_epoch(&|_, _| {});
    }
    t.save(&dir).unwrap();
    let model = NeuralSdf::load(&dir).unwrap().for_robot(&robot).unwrap();
    let q = [0.7];
    // The sphere's centre in the world: base → joint at z 0.5, rotated 0.7 rad about z.
    let c = [0.3 * 0.7f64.cos(), 0.3 * 0.7f64.sin(), 0.7];
    let mut rng_pts = Vec::new();
    for i in 0..400 {
        let t = i as f64 * 0.618_033_988_75;
        let r = 0.02 + 0.5 * ((i * 37) % 100) as f64 / 100.0;
        let (th, ph) = (std::f64::consts::TAU * t.fract(), (1.0 - 2.0 * ((i * 53) % 97) as f64 / 96.0).acos());
        rng_pts.push([c[0] + r * ph.sin() * th.cos(), c[1] + r * ph.sin() * th.sin(), c[2] + r * ph.cos()]);
    }
    // Every pair through the network (the accuracy protocol's path).
    let mut e = DistanceEval::default();
    let qs = vec![q[0]; rng_pts.len()];
    model.eval_rows(&qs, &rng_pts, &mut e).unwrap();
    let mut err = 0.0;
    for (i, p) in rng_pts.iter().enumerate() {
        let d = ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt() - 0.1;
        err += (e.mean(i, 0) - d).abs();
        // σ learns the sensing noise.
        assert!((e.std(i, 0) - 0.02).abs() < 0.004, "σ {} at point {i}", e.std(i, 0));
    }
    let mae = err / rng_pts.len() as f64;
    assert!(mae < 2e-3, "mean |μ − d| {mae} m within 0.5 m of the sphere");
    // The planner's call skips the networks of pairs over 0.3 m from the enclosing sphere:
    // their μ is that sphere's distance (here the link's own), with the trained σ.
    let mid = [c[0], c[1] + 0.6, c[2]];
    model.eval_points(&q, &[mid], &mut e).unwrap();
    assert!((e.mean(0, 0) - 0.5).abs() < 1e-5 && (e.std(0, 0) - 0.02).abs() < 1e-6, "{} {}", e.mean(0, 0), e.std(0, 0));
    // Beyond the 1.5 m region: the distance to the enclosing sphere (here the sphere itself),
    // never above the true distance.
    let far = [c[0] + 2.5, c[1], c[2] + 1.0];
    model.eval_points(&q, &[far], &mut e).unwrap();
    let d = (2.5f64.powi(2) + 1.0).sqrt() - 0.1;
    assert!(e.mean(0, 0) <= d + 1e-5 && e.mean(0, 0) > d - 1e-3, "far μ {} vs true {d}", e.mean(0, 0));
    // ∂μ/∂q there is the analytic one of the sphere distance: −(x − c)·(ω × (c − o))/|x − c|.
    let u = [2.5 / (d + 0.1), 0.0, 1.0 / (d + 0.1)];
    let v = [-c[1], c[0], 0.0]; // ω = z, o on the z axis
    let want = -(u[0] * v[0] + u[1] * v[1] + u[2] * v[2]);
    assert!((e.dmean_dq(0, 0)[0] - want).abs() < 1e-4, "far ∂μ/∂q {} vs {want}", e.dmean_dq(0, 0)[0]);

    // Resume continues from the saved state.
    let mut r = LinkFrameTrainer::resume(&dir, &robot, Some(7)).unwrap();
    assert_eq!(r.epochs_done(), 6);
    r.run_epoch(&|_, _| {});
    assert_eq!(r.epochs_done(), 7);

    // Mismatched robots are refused with a clear error.
    let err = NeuralSdf::load(&dir).unwrap().for_robot(&RobotModel::fetch()).unwrap_err().to_string();
    assert!(err.contains("trained for robot 'sphere_arm'"), "{err}");
    let bigger = RobotModel::from_urdf_str(
        &SPHERE_URDF.replace("radius=\"0.1\"", "radius=\"0.2\""),
        "sphere_arm",
        Path::new("."),
        &Default::default(),
    )
    .unwrap();
    let err = NeuralSdf::load(&dir).unwrap().for_robot(&bigger).unwrap_err().to_string();
    assert!(err.contains("reaches outside the sphere the model was trained on"), "{err}");
    // Wrong σ.
    let err = model.check_sigma(0.05).unwrap_err().to_string();
    assert!(err.contains("trained for sensing noise σ = 0.02 m"), "{err}");
    // Wrong link names in config.json.
    let cfg = std::fs::read_to_string(dir.join("config.json")).unwrap();
    std::fs::write(dir.join("config.json"), cfg.replacen("\"ball\"", "\"bowl\"", 1)).unwrap();
    let err = NeuralSdf::load(&dir).unwrap_err().to_string();
    assert!(err.contains("differ from link_names"), "{err}");
    std::fs::write(dir.join("config.json"), &cfg).unwrap();
    // Corrupt weights.
    let w = dir.join("model.safetensors");
    let bytes = std::fs::read(&w).unwrap();
    std::fs::write(&w, &bytes[..bytes.len() / 2]).unwrap();
    let err = NeuralSdf::load(&dir).unwrap_err().to_string();
    assert!(err.contains("model.safetensors"), "{err}");
    // Evaluating without the robot attached is an error, not a panic.
    std::fs::write(&w, &bytes).unwrap();
    let bare = NeuralSdf::load(&dir).unwrap();
    let err = bare.eval_points(&q, &[far], &mut e).unwrap_err().to_string();
    assert!(err.contains("needs its robot"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
