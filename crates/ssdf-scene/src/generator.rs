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
use crate::ik::{solve_ik, IkOutcome, IkSettings};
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
    /// Valid goal IK solutions to collect; the one with the smallest estimated collision
    /// probability ([`state_risk_estimate`]) is kept (1 = the first valid solution, as
    /// MotionBenchMaker does).
    pub goal_candidates: usize,
    /// Largest accepted estimated collision probability of the goal state
    /// ([`state_risk_estimate`]); a perturbation whose best goal exceeds it is redrawn. A goal
    /// that itself collides with probability above the planner's budget Δ makes the problem
    /// infeasible for every planner (a plan that misses the goal is not a success), so the set
    /// would measure nothing. The paper's proposed planner reached 1 % mean risk, so its goals
    /// were safe; MotionBenchMaker's nominal grasp puts the wrist in a 27 cm gap between
    /// Object3 and Object4, where with σ = 2 cm the goal alone often carries 30–50 % risk.
    /// `None` = no filter.
    pub max_goal_risk: Option<f64>,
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
            max_tries: 20_000,
            target_sensed: false,
            goal_candidates: 8,
            max_goal_risk: Some(0.01),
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

/// Observes precomputed coverings (`local[i]` = covering of `objects[i]` at the identity pose)
/// placed at each object's pose, each centre with isotropic noise. Same result as [`sense`]
/// without recomputing the covering (the generator draws thousands of poses of the same shapes).
fn sense_placed<R: Rng + ?Sized>(
    objects: &[Obstacle],
    local: &[crate::covering::Covering],
    sigma_m: f64,
    rng: &mut R,
) -> Vec<SensedSphere> {
    let mut out = Vec::new();
    for (o, c) in objects.iter().zip(local) {
        let iso = o.pose.isometry();
        for (centre, r) in c.centres.iter().zip(&c.radii_m) {
            let mut obs: [f64; 3] = (iso * nalgebra::Point3::from(*centre)).coords.into();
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

/// Upper tail of the standard normal, Q(x) = P(Z > x) (Abramowitz–Stegun 7.1.26 on erfc,
/// |error| < 1.5e-7).
fn normal_tail(x: f64) -> f64 {
    let z = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z);
    let poly =
        t * (0.254_829_592 + t * (-0.284_496_736 + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erfc = poly * (-z * z).exp();
    if x >= 0.0 {
        0.5 * erfc
    } else {
        1.0 - 0.5 * erfc
    }
}

/// Estimated collision probability of the single configuration `q` against sensed spheres whose
/// centres move by N(0, σ²I₃): 1 − Π_r (1 − Q(m_r/σ)), where m_r is the margin between sphere
/// r's observed surface and the nearest point of the robot's collision geometry (all links with
/// shapes). Q(m/σ) is exact for a half-space and an upper bound for a convex robot part; for the
/// union of parts it is an estimate (used to select and filter goals, not as a guarantee — the
/// Monte-Carlo estimator in `ssdf-risk` is the reference).
pub fn state_risk_estimate(robot: &RobotModel, q: &[f64], spheres: &[([f64; 3], f64)], sigma_m: f64) -> f64 {
    1.0 - state_sphere_risks(robot, q, spheres, sigma_m).iter().map(|p| 1.0 - p).product::<f64>()
}

/// What [`least_risky_goal`] searches: a tip pose among obstacles, from a start configuration.
pub struct GoalSearch<'a> {
    /// The robot.
    pub robot: &'a RobotModel,
    /// The tip link whose pose is the goal.
    pub tip: usize,
    /// The tip's target pose (base frame).
    pub target: &'a Isometry3<f64>,
    /// The collision world every solution must be free in.
    pub world: &'a CollisionWorld,
    /// The start configuration: the first IK solve starts there, the others at random ones.
    pub start: &'a [f64],
    /// The sensed spheres (observed centre, radius m) whose risk ranks the solutions.
    pub spheres: &'a [([f64; 3], f64)],
    /// Sensing σ of the centres (m).
    pub sigma_m: f64,
    /// IK solves (at least one).
    pub candidates: usize,
    /// IK settings.
    pub ik: &'a IkSettings,
    /// Stop early once a solution's estimated risk is at most this.
    pub good_enough: Option<f64>,
}

/// Result of [`least_risky_goal`].
pub struct GoalChoice {
    /// The least risky collision-free solution and its [`state_risk_estimate`].
    pub best: Option<(f64, Vec<f64>)>,
    /// The smallest position error (m) any solve reached.
    pub closest_position_m: f64,
    /// The smallest orientation error (rad) any solve reached.
    pub closest_orientation_rad: f64,
    /// The last solve's outcome (for the reason when none succeeded).
    pub last: Option<IkOutcome>,
}

/// The goal configuration for a tip pose: the least risky ([`state_risk_estimate`]) of up to
/// `candidates` collision-free IK solutions (the generator's and `ssdf scene from-cloud`'s rule).
pub fn least_risky_goal<R: Rng + ?Sized>(s: &GoalSearch, rng: &mut R) -> GoalChoice {
    let mut choice = GoalChoice {
        best: None,
        closest_position_m: f64::INFINITY,
        closest_orientation_rad: f64::INFINITY,
        last: None,
    };
    for c in 0..s.candidates.max(1) {
        let init = (c == 0).then_some(s.start);
        let out = solve_ik(s.robot, s.tip, s.target, Some(s.world), init, s.ik, rng);
        choice.closest_position_m = choice.closest_position_m.min(out.position_error_m);
        choice.closest_orientation_rad = choice.closest_orientation_rad.min(out.orientation_error_rad);
        if let Some(q) = out.q.as_ref().map(|q| crate::ik::nearest_equivalent(s.robot, q, s.start)) {
            let risk = state_risk_estimate(s.robot, &q, s.spheres, s.sigma_m);
            if choice.best.as_ref().is_none_or(|(b, _)| risk < *b) {
                choice.best = Some((risk, q));
            }
        }
        let done = choice.best.as_ref().is_some_and(|(b, _)| s.good_enough.is_some_and(|g| *b <= g));
        choice.last = Some(out);
        if done {
            break;
        }
    }
    choice
}

/// [`state_risk_estimate`] for the given links at the given poses only (a lower bound of the
/// whole-robot estimate: more geometry can only add risk).
fn links_risk_estimate(
    robot: &RobotModel,
    links: &[(usize, Isometry3<f64>)],
    spheres: &[([f64; 3], f64)],
    sigma_m: f64,
) -> f64 {
    1.0 - links_sphere_risks(robot, links, spheres, sigma_m).iter().map(|p| 1.0 - p).product::<f64>()
}

fn links_sphere_risks(
    robot: &RobotModel,
    links: &[(usize, Isometry3<f64>)],
    spheres: &[([f64; 3], f64)],
    sigma_m: f64,
) -> Vec<f64> {
    spheres
        .iter()
        .map(|(c, r)| {
            let p = nalgebra::Point3::from(*c);
            let m = links
                .iter()
                .map(|(l, w)| {
                    let local = w.inverse_transform_point(&p);
                    robot.links()[*l]
                        .shapes
                        .iter()
                        .map(|s| s.signed_distance_in_link(&local))
                        .fold(f64::INFINITY, f64::min)
                })
                .fold(f64::INFINITY, f64::min)
                - r;
            if sigma_m > 0.0 {
                normal_tail(m / sigma_m)
            } else if m <= 0.0 {
                1.0
            } else {
                0.0
            }
        })
        .collect()
}

/// Per sensed sphere, the estimated probability that it touches the robot at `q` (the factors
/// of [`state_risk_estimate`]: Q(m_r/σ)).
pub fn state_sphere_risks(robot: &RobotModel, q: &[f64], spheres: &[([f64; 3], f64)], sigma_m: f64) -> Vec<f64> {
    let mut poses = robot.new_poses();
    robot.fk_unchecked(q, &mut poses);
    let links: Vec<(usize, Isometry3<f64>)> = (0..robot.links().len())
        .filter(|&l| !robot.links()[l].shapes.is_empty())
        .map(|l| (l, *poses.world_from_link(l)))
        .collect();
    links_sphere_risks(robot, &links, spheres, sigma_m)
}

/// Links rigidly attached beyond `tip` (the tip itself and its descendants through fixed
/// joints and held joints outside the planning group) with their pose relative to the tip: once
/// the tip's pose is fixed by the goal, their poses are known without IK.
fn tip_rigid_links(robot: &RobotModel, tip: usize) -> Vec<(usize, Isometry3<f64>)> {
    let mut poses = robot.new_poses();
    let q0: Vec<f64> = robot.group_bounds().iter().map(|(lo, hi)| 0.5 * (lo + hi)).collect();
    robot.fk_unchecked(&q0, &mut poses);
    let tip_inv = poses.world_from_link(tip).inverse();
    let group = robot.group();
    let mut out = vec![(tip, Isometry3::identity())];
    let mut frontier = vec![tip];
    while let Some(l) = frontier.pop() {
        for (j, joint) in robot.joints().iter().enumerate() {
            if joint.parent == l && !group.contains(&j) {
                frontier.push(joint.child);
                out.push((joint.child, tip_inv * poses.world_from_link(joint.child)));
            }
        }
    }
    out.retain(|(l, _)| !robot.links()[*l].shapes.is_empty());
    out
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
    // Coverings depend on the shape only: compute them once at the identity pose.
    let local_covers: Vec<(String, crate::covering::Covering)> = nominal_scene()
        .into_iter()
        .enumerate()
        .filter(|(_, (_, sensed))| *sensed)
        .map(|(i, (o, _))| {
            let at_origin = Obstacle { pose: Pose::at([0.0; 3]), ..o };
            (at_origin.name.clone(), cover(&at_origin, &settings.covering, i as u64))
        })
        .collect();
    let tip_links = tip_rigid_links(robot, tip);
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
        let covers: Vec<crate::covering::Covering> = sensed
            .iter()
            .map(|o| {
                local_covers.iter().find(|(n, _)| *n == o.name).expect("sensed object in the nominal scene").1.clone()
            })
            .collect();
        let spheres = sense_placed(&sensed, &covers, settings.sigma_m, &mut rng);
        let sphere_list: Vec<([f64; 3], f64)> = spheres.iter().map(|s| (s.centre, s.radius_m)).collect();
        let can =
            sensed.iter().chain(&noise_free).find(|o| o.name == "Can1").expect("Can1 in the scene").pose.isometry();
        let target = can * Isometry3::translation(-0.2, 0.0, 0.025);
        if let Some(max) = settings.max_goal_risk {
            // The hand's pose is fixed by the grasp: reject unsafe grasps before any IK.
            let hand: Vec<(usize, Isometry3<f64>)> = tip_links.iter().map(|(l, t)| (*l, target * t)).collect();
            let risk = links_risk_estimate(robot, &hand, &sphere_list, settings.sigma_m);
            if risk > max {
                last_reason =
                    format!("the grasp pose's hand alone has estimated collision probability {risk:.3} > {max}");
                continue;
            }
        }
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
        let choice = least_risky_goal(
            &GoalSearch {
                robot,
                tip,
                target: &target,
                world: &world,
                start: &start,
                spheres: &sphere_list,
                sigma_m: settings.sigma_m,
                candidates: settings.goal_candidates,
                ik: &settings.ik,
                good_enough: settings.max_goal_risk.map(|m| 0.1 * m),
            },
            &mut rng,
        );
        let best = choice.best;
        let last_out = choice.last;
        if let (Some((risk, _)), Some(max)) = (&best, settings.max_goal_risk) {
            if *risk > max {
                last_reason = format!("goal state's estimated collision probability {risk:.3} > {max}");
                continue;
            }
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
            goal_pose: Some(GoalPose {
                link: "wrist_roll_link".into(),
                pose: Pose::from_isometry(&target),
                approach_axis: None,
            }),
        };
        return GenerateOutcome::Generated(Box::new(problem), tries);
    }
    GenerateOutcome::Failed { tries: settings.max_tries, last_reason }
}

/// Most sensed spheres [`from_mbm`] makes for one object.
pub const MAX_SENSED_SPHERES: usize = 50_000;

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
    // A covering places at least ~310 spheres per m² of surface (4 cm spheres): refuse a sensed
    // object that would need more than MAX_SENSED_SPHERES, before covering it.
    for o in &sensed {
        let estimate = o.shape.area() * 310.0;
        if estimate.is_nan() || estimate > MAX_SENSED_SPHERES as f64 {
            return Err(crate::error::field_err(
                &scene.display().to_string(),
                &format!("object '{}'", o.name),
                format!(
                    "a sensed object of {:.1} m² would need about {estimate:.0} spheres (at most {MAX_SENSED_SPHERES} \
                     are made): split it, or make it noise-free (an id starting with `table`)",
                    o.shape.area()
                ),
            ));
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let spheres = sense(&sensed, covering, sigma_m, &mut rng);
    let goal_pose = robot.tip_link().map(|tip| {
        let mut poses = robot.new_poses();
        robot.fk_unchecked(&goal, &mut poses);
        GoalPose {
            link: robot.links()[tip].name.clone(),
            pose: Pose::from_isometry(poses.world_from_link(tip)),
            approach_axis: None,
        }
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
