//! The tabletop problem generator: MotionBenchMaker's table scene with the paper's
//! perturbations (§V-B): objects ±2.5 cm in x, y, z and ±15° yaw; the robot base relative to the
//! table ±10 cm in x, y, z and ±90° yaw. Goal: IK of `wrist_roll_link` to Can1 ∘ translation
//! (−0.2, 0, 0.025) with Can1's orientation; start: the tuck configuration or MotionBenchMaker's
//! "under the table" start. A problem is kept only if start and goal are valid (limits,
//! collisions with the table and the observed spheres, self-collision); otherwise the same seeded
//! stream draws a new perturbation. The table and (by default, see
//! [`GeneratorSettings::target_sensed`]) the grasp target are noise-free; the other objects are
//! sensed.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use ssdf_robot::fetch::FETCH_TUCK;
use ssdf_robot::RobotModel;

use crate::collision::CollisionWorld;
use crate::covering::{cover, CoveringSettings};
use crate::ik::{solve_ik, IkSettings};
use crate::primitives::{Obstacle, Pose, Primitive};
use crate::problem::{GoalPose, Problem, RobotSpec, SensedSphere, SensingModel};

/// Where the robot starts.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum StartKind {
    /// The tuck configuration (table_pick).
    Tuck,
    /// IK of the wrist to (table_top) ∘ translation (−0.5, 0, −0.3) (table_under_pick).
    UnderTable,
}

/// Generator settings; defaults are the paper's perturbations and sensing.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct GeneratorSettings {
    /// Object position perturbation, ± per axis (m).
    pub object_offset_m: f64,
    /// Object yaw perturbation, ± (rad).
    pub object_yaw_rad: f64,
    /// Base position perturbation relative to the table, ± per axis (m).
    pub base_offset_m: f64,
    /// Base yaw perturbation, ± (rad).
    pub base_yaw_rad: f64,
    /// Sensing noise σ of sphere centres (m).
    pub sigma_m: f64,
    /// Start kind.
    pub start: StartKind,
    /// Sphere covering settings.
    pub covering: CoveringSettings,
    /// IK settings for the goal (and the under-table start).
    pub ik: IkSettings,
    /// Perturbations drawn before giving up on a seed.
    pub max_tries: usize,
    /// Whether the grasp target (Can1) is sensed like the other objects. Default `false`: the
    /// target's geometry is known (noise-free). The grasp goal puts the fingers within ~1.7 cm of
    /// the can's true surface, so with σ = 2 cm noise on the target's own spheres every plan's
    /// final state would carry an irreducible collision probability far above Δ = 0.1 — the
    /// paper's reported 1 % mean risk implies a noise-free target.
    pub target_sensed: bool,
    /// Valid goal IK solutions to collect; the one with the largest clearance between the
    /// robot's distance links and the observed spheres is kept (1 = the first valid solution,
    /// as MotionBenchMaker does).
    pub goal_candidates: usize,
}

impl Default for GeneratorSettings {
    fn default() -> Self {
        Self {
            object_offset_m: 0.025,
            object_yaw_rad: 15f64.to_radians(),
            base_offset_m: 0.10,
            base_yaw_rad: std::f64::consts::FRAC_PI_2,
            sigma_m: 0.02,
            start: StartKind::Tuck,
            covering: CoveringSettings::default(),
            ik: IkSettings { restarts: 60, ..Default::default() },
            max_tries: 100,
            target_sensed: false,
            goal_candidates: 1,
        }
    }
}

/// The nominal MotionBenchMaker table scene (base frame, identity orientations):
/// (name, shape, centre, sensed).
pub fn nominal_scene() -> Vec<(Obstacle, bool)> {
    let b = |name: &str, size: [f64; 3], c: [f64; 3], sensed| {
        (Obstacle { name: name.into(), shape: Primitive::Box { size_m: size }, pose: Pose::at(c) }, sensed)
    };
    let cyl = |name: &str, h: f64, r: f64, c: [f64; 3]| {
        (
            Obstacle { name: name.into(), shape: Primitive::Cylinder { radius_m: r, height_m: h }, pose: Pose::at(c) },
            true,
        )
    };
    vec![
        b("table_top", [1.2, 2.0, 0.04], [1.05, 0.0, 0.70], false),
        b("table_leg_left_back", [0.05, 0.05, 0.7], [1.5, 0.85, 0.35], false),
        b("table_leg_left_front", [0.05, 0.05, 0.7], [0.6, 0.85, 0.35], false),
        b("table_leg_right_back", [0.05, 0.05, 0.7], [1.5, -0.85, 0.35], false),
        b("table_leg_right_front", [0.05, 0.05, 0.7], [0.6, -0.85, 0.35], false),
        cyl("Can1", 0.12, 0.03, [0.85, 0.0, 0.80]),
        b("Cube", [0.25, 0.25, 0.25], [0.75, 0.4, 0.85], true),
        cyl("Object1", 0.35, 0.05, [1.35, 0.0, 0.85]),
        b("Object2", [0.2, 0.02, 0.4], [1.05, -0.2, 0.9], true),
        b("Object3", [0.02, 0.2, 0.4], [0.65, 0.2, 0.9], true),
        b("Object4", [0.2, 0.05, 0.35], [0.65, -0.2, 0.9], true),
        b("Object5", [0.2, 0.05, 0.35], [1.05, 0.2, 0.9], true),
    ]
}

/// Covers sensed objects with spheres and observes each centre with isotropic noise.
pub fn sense<R: Rng + ?Sized>(
    objects: &[Obstacle],
    covering: &CoveringSettings,
    sigma_m: f64,
    rng: &mut R,
) -> Vec<SensedSphere> {
    let mut out = Vec::new();
    for (i, o) in objects.iter().enumerate() {
        let c = cover(o, covering, i as u64);
        for (centre, r) in c.centres.iter().zip(&c.radii_m) {
            let mut obs = *centre;
            for v in obs.iter_mut() {
                let z: f64 = StandardNormal.sample(rng);
                *v += sigma_m * z;
            }
            out.push(SensedSphere { centre: obs, radius_m: *r, object: o.name.clone() });
        }
    }
    out
}

/// Smallest distance (m) between the robot's distance links at `q` and the spheres' surfaces.
pub fn link_clearance(robot: &RobotModel, q: &[f64], spheres: &[([f64; 3], f64)]) -> f64 {
    let mut poses = robot.new_poses();
    robot.fk_unchecked(q, &mut poses);
    let mut best = f64::INFINITY;
    for (c, r) in spheres {
        let p = nalgebra::Point3::from(*c);
        for &l in robot.distance_links() {
            best = best.min(robot.signed_distance(&poses, l, &p) - r);
        }
    }
    best
}

/// The outcome of generating one problem.
#[derive(Clone, Debug)]
pub enum GenerateOutcome {
    /// A valid problem, and the number of perturbations drawn.
    Generated(Box<Problem>, usize),
    /// No valid problem within `max_tries`.
    Failed {
        /// Perturbations tried.
        tries: usize,
        /// Why the last one failed.
        last_reason: String,
    },
}

fn yaw(a: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a)
}

/// Generates the problem for `seed` (problem `i` of a set generated from seed `s` uses seed
/// `s + i`, so it is the same on every machine).
pub fn generate(robot: &RobotModel, seed: u64, settings: &GeneratorSettings) -> GenerateOutcome {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let tip = match robot.link_index("wrist_roll_link") {
        Ok(t) => t,
        Err(e) => return GenerateOutcome::Failed { tries: 0, last_reason: e.to_string() },
    };
    let mut last_reason = String::new();
    let u = |rng: &mut ChaCha8Rng, a: f64| if a > 0.0 { rng.gen_range(-a..=a) } else { 0.0 };
    for tries in 1..=settings.max_tries {
        let t = Isometry3::from_parts(
            Translation3::new(
                u(&mut rng, settings.base_offset_m),
                u(&mut rng, settings.base_offset_m),
                u(&mut rng, settings.base_offset_m),
            ),
            yaw(u(&mut rng, settings.base_yaw_rad)),
        );
        let mut noise_free = Vec::new();
        let mut sensed = Vec::new();
        for (o, is_sensed) in nominal_scene() {
            let c = o.pose.position;
            let perturbed = is_sensed;
            let is_sensed = is_sensed && (settings.target_sensed || o.name != "Can1");
            let local = if perturbed {
                Isometry3::from_parts(
                    Translation3::new(
                        c[0] + u(&mut rng, settings.object_offset_m),
                        c[1] + u(&mut rng, settings.object_offset_m),
                        c[2] + u(&mut rng, settings.object_offset_m),
                    ),
                    yaw(u(&mut rng, settings.object_yaw_rad)),
                )
            } else {
                o.pose.isometry()
            };
            let placed = Obstacle { pose: Pose::from_isometry(&(t * local)), ..o };
            if is_sensed {
                sensed.push(placed);
            } else {
                noise_free.push(placed);
            }
        }
        let spheres = sense(&sensed, &settings.covering, settings.sigma_m, &mut rng);
        let sphere_list: Vec<([f64; 3], f64)> = spheres.iter().map(|s| (s.centre, s.radius_m)).collect();
        let world = CollisionWorld::new(&noise_free, &sphere_list, 0.0);
        let mut poses = robot.new_poses();
        let start = match settings.start {
            StartKind::Tuck => FETCH_TUCK.to_vec(),
            StartKind::UnderTable => {
                let table = noise_free[0].pose.isometry();
                let target = table * Isometry3::translation(-0.5, 0.0, -0.3);
                let out = solve_ik(robot, tip, &target, Some(&world), None, &settings.ik, &mut rng);
                match out.q {
                    Some(q) => q,
                    None => {
                        last_reason = "no valid IK for the under-table start".into();
                        continue;
                    }
                }
            }
        };
        if !world.config_valid(robot, &start, &mut poses) {
            last_reason = "start in collision".into();
            continue;
        }
        let can =
            sensed.iter().chain(&noise_free).find(|o| o.name == "Can1").expect("Can1 in the scene").pose.isometry();
        let target = can * Isometry3::translation(-0.2, 0.0, 0.025);
        let mut best: Option<(f64, Vec<f64>)> = None;
        let mut last_out = None;
        for c in 0..settings.goal_candidates.max(1) {
            let init = if c == 0 { Some(&start[..]) } else { None };
            let out = solve_ik(robot, tip, &target, Some(&world), init, &settings.ik, &mut rng);
            if let Some(q) = out.q.clone() {
                let clearance = link_clearance(robot, &q, &sphere_list);
                if best.as_ref().is_none_or(|(b, _)| clearance > *b) {
                    best = Some((clearance, q));
                }
            }
            last_out = Some(out);
        }
        let Some((_, goal)) = best else {
            let out = last_out.expect("at least one IK attempt");
            last_reason = format!(
                "no valid goal IK (best error {:.1} mm / {:.3} rad, {} in collision)",
                1e3 * out.position_error_m,
                out.orientation_error_rad,
                out.collision_rejections
            );
            continue;
        };
        let problem = Problem {
            format: "ssdf-problem".into(),
            version: 1,
            name: format!("tabletop-{seed:04}"),
            source: format!("ssdf scene generate --seed {seed} (paper perturbations, attempt {tries})"),
            robot: RobotSpec::fetch(),
            world_from_base: Pose::from_isometry(&t.inverse()),
            noise_free,
            sensing: SensingModel::Isotropic { sigma_m: settings.sigma_m },
            sensed_spheres: spheres,
            true_geometry: sensed,
            start,
            goal,
            goal_pose: Some(GoalPose { link: "wrist_roll_link".into(), pose: Pose::from_isometry(&target) }),
        };
        return GenerateOutcome::Generated(Box::new(problem), tries);
    }
    GenerateOutcome::Failed { tries: settings.max_tries, last_reason }
}

/// Builds a problem from MotionBenchMaker files: objects whose id starts with `table` and the
/// grasp target `Can1` are noise-free (as in the generator, see
/// [`GeneratorSettings::target_sensed`]); all others are sensed (sphere-covered, centres
/// perturbed with `seed`).
pub fn from_mbm(
    robot: &RobotModel,
    scene: &std::path::Path,
    request: &std::path::Path,
    sigma_m: f64,
    covering: &CoveringSettings,
    seed: u64,
) -> Result<Problem, crate::SceneError> {
    let objects = crate::mbm::read_scene(scene)?;
    let (start, goal) = crate::mbm::read_request(request, robot)?;
    let (noise_free, sensed): (Vec<Obstacle>, Vec<Obstacle>) =
        objects.into_iter().partition(|o| o.name.starts_with("table") || o.name == "Can1");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let spheres = sense(&sensed, covering, sigma_m, &mut rng);
    let goal_pose = robot.tip_link().map(|tip| {
        let mut poses = robot.new_poses();
        robot.fk_unchecked(&goal, &mut poses);
        GoalPose { link: robot.links()[tip].name.clone(), pose: Pose::from_isometry(poses.world_from_link(tip)) }
    });
    Ok(Problem {
        format: "ssdf-problem".into(),
        version: 1,
        name: scene.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
        source: format!("MotionBenchMaker {} + {} (sensing seed {seed})", scene.display(), request.display()),
        robot: RobotSpec::fetch(),
        world_from_base: Pose::at([0.0; 3]),
        noise_free,
        sensing: SensingModel::Isotropic { sigma_m },
        sensed_spheres: spheres,
        true_geometry: sensed,
        start,
        goal,
        goal_pose,
    })
}
