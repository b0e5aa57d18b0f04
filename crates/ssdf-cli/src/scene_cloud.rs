//! `ssdf scene from-cloud`: a depth sensor's point cloud as a planning problem.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use nalgebra::{Quaternion, UnitQuaternion};
use rand::SeedableRng;
use serde::Serialize;
use ssdf_robot::RobotModel;
use ssdf_scene::{
    least_risky_goal, read_cloud, sample_cloud, sense_cloud, state_risk_estimate, write_ply, CloudFormat,
    CloudSettings, CloudStats, CollisionWorld, Contact, GoalPose, GoalSearch, IkSettings, Obstacle, Pose, Problem,
    RobotSpec, SensedSphere, SensingModel,
};

use crate::robot_cmd::RobotArgs;

/// `--format` values.
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum CloudFormatArg {
    /// From the extension: .ply, .pcd, .xyz / .txt / .csv / .pts.
    Auto,
    /// Stanford PLY (ascii, binary little / big endian).
    Ply,
    /// PCL PCD (ascii, binary).
    Pcd,
    /// Text: x y z per line (spaces, tabs or commas; more columns ignored).
    Xyz,
}

/// Arguments of `ssdf scene from-cloud`.
///
/// Example: ssdf scene from-cloud --cloud scan.ply --noise-free table.yaml \
///              --goal 0.2,1.3,0.6,-1.2,1.5,0.2,1.2,0.1 --out p.json
///          ssdf scene from-cloud --cloud cam.pcd --base-from-cloud 0.1,0,1.2,0.5,-0.5,0.5,-0.5 \
///              --crop -0.5,-1,0.3,1.5,1,1.8 --goal-pose 0.7,0,0.9,0,0,0,1 --out p.json
#[derive(Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct FromCloudArgs {
    /// Point cloud file: PLY (ascii or binary), PCD (ascii or binary) or text (x y z per line).
    /// Points with a NaN or infinite coordinate (a pixel without a return) are skipped.
    #[arg(long, value_name = "FILE")]
    pub cloud: PathBuf,
    /// Cloud file format.
    #[arg(long, value_enum, default_value_t = CloudFormatArg::Auto)]
    pub format: CloudFormatArg,
    /// Pose of the cloud's frame in the robot's base frame, x,y,z,qx,qy,qz,qw (m; quaternion
    /// x, y, z, w), e.g. the camera's extrinsics (default: the points are in the base frame).
    #[arg(long, value_name = "X,Y,Z,QX,QY,QZ,QW", allow_hyphen_values = true)]
    pub base_from_cloud: Option<String>,
    /// Obstacles known exactly (the table): a MoveIt PlanningScene YAML whose objects are in
    /// the base frame (box, cylinder, sphere primitives; all of them noise-free), or an ssdf
    /// problem file (`.json`; its `noise_free` obstacles).
    #[arg(long, value_name = "FILE")]
    pub noise_free: Option<PathBuf>,
    /// Keep only points inside this box of the base frame: x_min,y_min,z_min,x_max,y_max,z_max (m).
    #[arg(long, value_name = "X0,Y0,Z0,X1,Y1,Z1", allow_hyphen_values = true)]
    pub crop: Option<String>,
    /// Drop points within this distance (m) of a noise-free obstacle (its own returns).
    #[arg(long, default_value_t = 0.02, allow_hyphen_values = true)]
    pub drop_near: f64,
    /// Drop points within this distance (m) of the robot's own collision geometry at the start
    /// configuration (its own returns: a head camera sees the arm); 0 keeps them.
    #[arg(long, default_value_t = 0.03, allow_hyphen_values = true)]
    pub self_filter: f64,
    /// Voxel cell edge (m): one sensed sphere per occupied cell, at the centroid of its points.
    #[arg(long, default_value_t = 0.04, allow_hyphen_values = true)]
    pub voxel: f64,
    /// Drop cells with fewer points than this (speckle).
    #[arg(long, default_value_t = 1)]
    pub min_points: usize,
    /// Added to each sphere's radius beyond its farthest point (m).
    #[arg(long, default_value_t = 0.01, allow_hyphen_values = true)]
    pub margin: f64,
    /// Sensing noise σ of the sphere centres (m, per axis). The shipped network was trained for
    /// 0.02 (`ssdf plan` refuses it for another σ; `--model oracle` takes any).
    #[arg(long, default_value_t = 0.02, allow_hyphen_values = true)]
    pub sigma: f64,
    #[command(flatten)]
    pub robot: RobotArgs,
    /// Start configuration, comma-separated in planning-group order (default for the built-in
    /// Fetch: its tuck configuration).
    #[arg(long, value_name = "Q1,...,QN", allow_hyphen_values = true)]
    pub start: Option<String>,
    /// Goal configuration, comma-separated in planning-group order.
    #[arg(long, value_name = "Q1,...,QN", allow_hyphen_values = true, conflicts_with = "goal_pose")]
    pub goal: Option<String>,
    /// Goal pose of the tip link, x,y,z,qx,qy,qz,qw (base frame), solved by IK: of up to
    /// `--goal-candidates` collision-free solutions the one with the smallest estimated
    /// collision probability is kept.
    #[arg(long, value_name = "X,Y,Z,QX,QY,QZ,QW", allow_hyphen_values = true)]
    pub goal_pose: Option<String>,
    /// Tip link of `--goal-pose` (default: the robot's tip, wrist_roll_link for the built-in Fetch).
    #[arg(long)]
    pub goal_link: Option<String>,
    /// IK solutions to draw for `--goal-pose`.
    #[arg(long, default_value_t = 8)]
    pub goal_candidates: usize,
    /// Seed of the IK restarts.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Problem name (default: the cloud file's name without extension).
    #[arg(long)]
    pub name: Option<String>,
    /// Output problem file.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct FromCloudJson {
    out: String,
    points_read: usize,
    invalid_points: usize,
    #[serde(flatten)]
    stats: CloudStats,
    sigma_m: f64,
    start_risk_estimate: f64,
    goal_risk_estimate: f64,
}

fn numbers(flag: &str, text: &str, n: Option<usize>) -> Result<Vec<f64>> {
    let v = text
        .split(',')
        .map(|s| {
            let s = s.trim();
            let x = s.parse::<f64>().with_context(|| format!("{flag}: '{s}' is not a number"))?;
            if !x.is_finite() {
                bail!("{flag}: '{s}' is not a finite number");
            }
            Ok(x)
        })
        .collect::<Result<Vec<_>>>()?;
    if let Some(n) = n {
        if v.len() != n {
            bail!("{flag}: expected {n} comma-separated values, got {}", v.len());
        }
    }
    Ok(v)
}

fn pose_arg(flag: &str, text: &str) -> Result<Pose> {
    let v = numbers(flag, text, Some(7))?;
    let p = Pose { position: [v[0], v[1], v[2]], orientation_xyzw: [v[3], v[4], v[5], v[6]] };
    p.validate(flag)?;
    Ok(p)
}

fn configuration(robot: &RobotModel, flag: &str, text: &str) -> Result<Vec<f64>> {
    let q = numbers(flag, text, None)?;
    robot.check_configuration(&q).with_context(|| flag.to_string())?;
    Ok(q)
}

fn contact_text(c: &Contact, robot: &RobotModel, noise_free: &[Obstacle], spheres: &[SensedSphere]) -> String {
    let link = |l: usize| robot.links()[l].name.clone();
    match *c {
        Contact::Obstacle { link: l, obstacle } => format!("{} touches {}", link(l), noise_free[obstacle].name),
        Contact::Sphere { link: l, sphere } => {
            let s = &spheres[sphere];
            format!(
                "{} touches the sensed sphere at ({:.3}, {:.3}, {:.3}), radius {:.3} m",
                link(l),
                s.centre[0],
                s.centre[1],
                s.centre[2],
                s.radius_m
            )
        }
        Contact::SelfCollision { a, b } => format!("{} touches {}", link(a), link(b)),
    }
}

/// Runs `ssdf scene from-cloud`.
pub fn run_from_cloud(a: FromCloudArgs) -> Result<()> {
    crate::check_out_file("--out", &a.out)?;
    if !(a.sigma.is_finite() && a.sigma >= 0.0) {
        bail!("--sigma must be a non-negative number of metres, got {}", a.sigma);
    }
    if a.goal.is_none() && a.goal_pose.is_none() {
        bail!("give the goal as --goal Q1,...,QN or as --goal-pose X,Y,Z,QX,QY,QZ,QW");
    }
    if a.goal_candidates == 0 {
        bail!("--goal-candidates must be at least 1");
    }
    let robot = a.robot.load()?;
    let spec = match &a.robot.urdf {
        None => RobotSpec::fetch(),
        Some(path) => RobotSpec::Urdf {
            path: std::path::absolute(path).unwrap_or_else(|_| path.clone()),
            package_root: a.robot.package_root.as_ref().map(|p| std::path::absolute(p).unwrap_or_else(|_| p.clone())),
            group: a.robot.group.clone(),
        },
    };
    let mut settings = CloudSettings {
        drop_near_noise_free_m: a.drop_near,
        drop_near_robot_m: a.self_filter,
        voxel_m: a.voxel,
        min_points: a.min_points,
        surface_margin_m: a.margin,
        ..Default::default()
    };
    if let Some(t) = &a.base_from_cloud {
        settings.base_from_cloud = pose_arg("--base-from-cloud", t)?;
    }
    if let Some(t) = &a.crop {
        let v = numbers("--crop", t, Some(6))?;
        settings.crop_m = Some([v[0], v[1], v[2], v[3], v[4], v[5]]);
    }
    settings
        .validate()
        .context("from-cloud settings (--crop, --drop-near, --self-filter, --voxel, --min-points, --margin)")?;
    let start = match &a.start {
        Some(t) => configuration(&robot, "--start", t)?,
        None if a.robot.urdf.is_none() => ssdf_robot::fetch::FETCH_TUCK.to_vec(),
        None => bail!("--start is needed for a URDF robot (the tuck default is the built-in Fetch's)"),
    };
    let goal_given = a.goal.as_deref().map(|t| configuration(&robot, "--goal", t)).transpose()?;
    let goal_target = a.goal_pose.as_deref().map(|t| pose_arg("--goal-pose", t)).transpose()?;
    let tip = match &a.goal_link {
        Some(name) => Some(robot.link_index(name).context("--goal-link")?),
        None => robot.tip_link(),
    };
    if goal_target.is_some() && tip.is_none() {
        bail!("--goal-pose needs --goal-link: this robot has no default tip link");
    }

    let format = match a.format {
        CloudFormatArg::Auto => CloudFormat::Auto,
        CloudFormatArg::Ply => CloudFormat::Ply,
        CloudFormatArg::Pcd => CloudFormat::Pcd,
        CloudFormatArg::Xyz => CloudFormat::Xyz,
    };
    let cloud = read_cloud(&a.cloud, format)?;
    let cname = a.cloud.display().to_string();
    if cloud.points.is_empty() {
        bail!("{cname}: no point with finite coordinates ({} invalid)", cloud.invalid);
    }
    let noise_free = match &a.noise_free {
        Some(f) if f.extension().is_some_and(|e| e == "json") => Problem::read(f)?.noise_free,
        Some(f) => ssdf_scene::mbm::read_scene(f)?,
        None => Vec::new(),
    };
    for o in &noise_free {
        o.validate(&a.noise_free.as_ref().map(|p| p.display().to_string()).unwrap_or_default())?;
    }
    let mut poses = robot.new_poses();
    robot.fk_unchecked(&start, &mut poses);
    let (spheres, stats) = sense_cloud(&cloud.points, &noise_free, Some((&robot, &poses)), &settings)?;
    if spheres.is_empty() {
        bail!(
            "{cname}: no point is left to make sensed spheres from ({} read: {} outside --crop, {} within --drop-near \
             of a noise-free obstacle, {} within --self-filter of the robot, {} in cells with fewer than \
             --min-points)",
            stats.points_in,
            stats.outside_crop,
            stats.near_noise_free,
            stats.near_robot,
            stats.in_sparse_cells
        );
    }
    let sphere_list: Vec<([f64; 3], f64)> = spheres.iter().map(|s| (s.centre, s.radius_m)).collect();
    let world = CollisionWorld::new(&noise_free, &sphere_list, 0.0);
    if let Some(c) = world.first_contact(&robot, &poses) {
        bail!("--start is in collision: {}", contact_text(&c, &robot, &noise_free, &spheres));
    }
    let goal = match (goal_given, goal_target) {
        (Some(q), _) => {
            robot.fk_unchecked(&q, &mut poses);
            if let Some(c) = world.first_contact(&robot, &poses) {
                bail!("--goal is in collision: {}", contact_text(&c, &robot, &noise_free, &spheres));
            }
            q
        }
        (None, Some(target)) => {
            let tip = tip.expect("checked above");
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.seed);
            let target = target.isometry();
            let choice = least_risky_goal(
                &GoalSearch {
                    robot: &robot,
                    tip,
                    target: &target,
                    world: &world,
                    start: &start,
                    spheres: &sphere_list,
                    sigma_m: a.sigma,
                    candidates: a.goal_candidates,
                    ik: &IkSettings::default(),
                    good_enough: None,
                },
                &mut rng,
            );
            let closest = (choice.closest_position_m, choice.closest_orientation_rad);
            let best = choice.best;
            match best {
                Some((_, q)) => q,
                None => bail!(
                    "--goal-pose: no collision-free IK solution for {} (closest: {:.4} m, {:.4} rad off; the \
                     sensed spheres or the noise-free obstacles may block it)",
                    robot.links()[tip].name,
                    closest.0,
                    closest.1
                ),
            }
        }
        (None, None) => unreachable!("checked above"),
    };
    let goal_pose = tip.map(|t| {
        robot.fk_unchecked(&goal, &mut poses);
        GoalPose {
            link: robot.links()[t].name.clone(),
            pose: Pose::from_isometry(poses.world_from_link(t)),
            approach_axis: Some(robot.approach_axis_in_tip()),
        }
    });
    let start_risk = state_risk_estimate(&robot, &start, &sphere_list, a.sigma);
    let goal_risk = state_risk_estimate(&robot, &goal, &sphere_list, a.sigma);
    let name = a.name.clone().unwrap_or_else(|| {
        a.cloud.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "cloud".into())
    });
    let problem = Problem {
        format: "ssdf-problem".into(),
        version: 1,
        name,
        source: format!(
            "point cloud {cname}: {} points ({} invalid skipped), {} kept, voxel {} m, margin {} m",
            stats.points_in, cloud.invalid, stats.points_kept, settings.voxel_m, settings.surface_margin_m
        ),
        robot: spec,
        world_from_base: Pose::at([0.0; 3]),
        noise_free,
        sensing: SensingModel::Isotropic { sigma_m: a.sigma },
        sensed_spheres: spheres,
        true_geometry: Vec::new(),
        start,
        goal,
        goal_pose,
    };
    problem.validate_for(&robot, &a.out.display().to_string())?;
    problem.write(&a.out)?;
    // The rotation of --base-from-cloud is only used through its isometry; say what it was.
    let r = settings.base_from_cloud.orientation_xyzw;
    let angle = UnitQuaternion::from_quaternion(Quaternion::new(r[3], r[0], r[1], r[2])).angle();
    eprintln!(
        "wrote {}: {} sensed spheres (radius {:.3}–{:.3} m, σ = {} m) from {} of {} points ({} outside --crop, {} \
         near noise-free obstacles, {} on the robot, {} in sparse cells, {} invalid); cloud frame rotated {:.1}° into \
         the base frame",
        a.out.display(),
        stats.spheres,
        stats.radius_range_m[0],
        stats.radius_range_m[1],
        a.sigma,
        stats.points_kept,
        stats.points_in,
        stats.outside_crop,
        stats.near_noise_free,
        stats.near_robot,
        stats.in_sparse_cells,
        cloud.invalid,
        angle.to_degrees()
    );
    eprintln!("estimated collision probability of the start alone {start_risk:.4}, of the goal alone {goal_risk:.4}");
    if goal_risk > 0.1 {
        eprintln!(
            "warning: the goal alone carries an estimated collision probability of {goal_risk:.3}, above the default \
             risk budget 0.1: the proposed planner cannot reach it within that budget"
        );
    }
    if a.json {
        let j = FromCloudJson {
            out: a.out.display().to_string(),
            points_read: stats.points_in + cloud.invalid,
            invalid_points: cloud.invalid,
            stats,
            sigma_m: a.sigma,
            start_risk_estimate: start_risk,
            goal_risk_estimate: goal_risk,
        };
        println!("{}", serde_json::to_string_pretty(&j)?);
    }
    Ok(())
}

/// Arguments of `ssdf scene sample-cloud`.
///
/// Example: ssdf scene sample-cloud p.json --out scan.ply --spacing 0.01 --noise 0.002
#[derive(Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct SampleCloudArgs {
    /// Problem file whose true objects (and noise-free obstacles) are sampled.
    pub file: PathBuf,
    /// Output cloud (binary PLY).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Mean distance between samples (m): 1 / spacing² points per m² of surface.
    #[arg(long, default_value_t = 0.01, allow_hyphen_values = true)]
    pub spacing: f64,
    /// Per-coordinate Gaussian noise of each point (m; a depth sensor's own noise).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub noise: f64,
    /// Sample only the true (sensed) objects, not the noise-free obstacles.
    #[arg(long)]
    pub objects_only: bool,
    /// Seed of the samples.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Runs `ssdf scene sample-cloud`: a synthetic point cloud of a problem's surfaces (every face,
/// no occlusion), to try `ssdf scene from-cloud` without a sensor.
pub fn run_sample_cloud(a: SampleCloudArgs) -> Result<()> {
    crate::check_out_file("--out", &a.out)?;
    if !(a.spacing.is_finite() && a.spacing >= 0.001) {
        bail!("--spacing must be at least 0.001 m, got {}", a.spacing);
    }
    if !(a.noise.is_finite() && a.noise >= 0.0) {
        bail!("--noise must be ≥ 0 m, got {}", a.noise);
    }
    let p = Problem::read(&a.file)?;
    let mut obstacles = p.true_geometry.clone();
    if !a.objects_only {
        obstacles.extend(p.noise_free.iter().cloned());
    }
    if obstacles.is_empty() {
        bail!("{}: the problem has no true geometry to sample", a.file.display());
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.seed);
    let pts = sample_cloud(&obstacles, 1.0 / (a.spacing * a.spacing), a.noise, &mut rng);
    write_ply(&a.out, &pts)?;
    eprintln!("wrote {}: {} points on {} obstacles", a.out.display(), pts.len(), obstacles.len());
    Ok(())
}
