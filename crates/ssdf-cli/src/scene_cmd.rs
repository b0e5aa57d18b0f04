//! `ssdf scene ...`: generate, import, check and draw problems.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Subcommand;
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::Point3;
use serde::Serialize;
use ssdf_robot::{LinkPoses, RobotModel};
use ssdf_scene::{
    from_mbm, generate, CollisionWorld, Contact, CoveringSettings, GenerateOutcome, GeneratorSettings, Obstacle,
    Primitive, Problem, StartKind,
};
use ssdf_viz::{plot_views, Layer, Shape2, View};

/// `ssdf scene` subcommands.
#[derive(Subcommand)]
pub enum SceneCommand {
    /// Generate tabletop problems with the paper's perturbations (problem i uses seed N + i).
    ///
    /// Example: ssdf scene generate --seed 0 --count 50 --out problems/
    ///          ssdf scene generate --seed 7 --out p7.json
    Generate {
        /// Seed of the first problem.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Number of problems (seeds N, N+1, ...).
        #[arg(long, default_value_t = 1)]
        count: usize,
        /// Output: a folder (problem_SEED.json per problem) or, with --count 1, a .json file.
        #[arg(long, value_name = "DIR|FILE")]
        out: PathBuf,
        /// Start from under the table (MotionBenchMaker's table_under_pick) instead of tucked.
        #[arg(long)]
        under_table: bool,
        /// Sensing noise σ of sphere centres (m).
        #[arg(long, default_value_t = 0.02, allow_hyphen_values = true)]
        sigma: f64,
        /// Valid goal IK solutions to draw; the one with the smallest estimated collision
        /// probability is kept (1 = the first valid one, as MotionBenchMaker does).
        #[arg(long, default_value_t = 8)]
        goal_candidates: usize,
        /// Redraw a perturbation whose goal state's estimated collision probability exceeds this
        /// (1 = keep every goal). A goal riskier than the planner's budget makes the problem
        /// infeasible for every planner.
        #[arg(long, default_value_t = 0.01)]
        max_goal_risk: f64,
        /// Perturbations drawn per seed before giving up.
        #[arg(long, default_value_t = 20_000)]
        max_tries: usize,
        /// Largest distance a covering sphere may stick out beyond the true surface (m);
        /// default: half its radius (1.5–2 cm).
        #[arg(long)]
        overshoot: Option<f64>,
        /// Largest covering sphere radius (m).
        #[arg(long, default_value_t = 0.04)]
        max_sphere_radius: f64,
    },
    /// Turn a MotionBenchMaker scene + request into a problem (objects named table* are
    /// noise-free, the others are sphere-covered and sensed with noise).
    ///
    /// Example: ssdf scene from-mbm --scene scene0001.yaml --request request0001.yaml --out p.json
    FromMbm {
        /// MoveIt PlanningScene YAML.
        #[arg(long, value_name = "FILE")]
        scene: PathBuf,
        /// MoveIt MotionPlanRequest YAML.
        #[arg(long, value_name = "FILE")]
        request: PathBuf,
        /// Output problem file.
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
        /// Sensing noise σ (m).
        #[arg(long, default_value_t = 0.02, allow_hyphen_values = true)]
        sigma: f64,
        /// Seed of the sensing noise.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Turn a depth sensor's point cloud (PLY, PCD, XYZ text) into a problem: one sensed
    /// sphere per occupied voxel cell (at the centroid of its points, reaching every one of
    /// them), noise-free obstacles from a MoveIt scene, start and goal (or a goal pose by IK).
    ///
    /// Example: ssdf scene from-cloud --cloud scan.ply --noise-free table.yaml --goal-pose 0.7,0,0.9,0,0,0,1 --out p.json
    FromCloud(Box<crate::scene_cloud::FromCloudArgs>),
    /// Write a synthetic point cloud of a problem's surfaces (binary PLY; every face, no
    /// occlusion, optional per-point noise), to try `from-cloud` without a sensor.
    ///
    /// Example: ssdf scene sample-cloud p.json --out scan.ply --noise 0.002
    SampleCloud(crate::scene_cloud::SampleCloudArgs),
    /// Check a problem: start/goal validity, sphere count, clearance to the true geometry.
    ///
    /// Example: ssdf scene check p.json --json
    Check {
        /// Problem file.
        file: PathBuf,
        /// Print JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Draw a problem: top and side orthographic views of the table, objects, sensed spheres and
    /// the robot at start and goal.
    ///
    /// Example: ssdf scene render p.json --out p.png
    Render {
        /// Problem file.
        file: PathBuf,
        /// Output PNG.
        #[arg(long, value_name = "PNG")]
        out: PathBuf,
    },
}

#[derive(Serialize)]
struct CheckJson {
    name: String,
    start_valid: bool,
    goal_valid: bool,
    start_contact: Option<String>,
    goal_contact: Option<String>,
    sensed_spheres: usize,
    sigma_m: f64,
    start_clearance_true_m: f64,
    goal_clearance_true_m: f64,
}

fn describe(c: &Contact, robot: &RobotModel, p: &Problem) -> String {
    let link = |l: usize| robot.links()[l].name.clone();
    match *c {
        Contact::Obstacle { link: l, obstacle } => format!("{} touches {}", link(l), p.noise_free[obstacle].name),
        Contact::Sphere { link: l, sphere } => {
            format!("{} touches sensed sphere {sphere} ({})", link(l), p.sensed_spheres[sphere].object)
        }
        Contact::SelfCollision { a, b } => format!("{} touches {}", link(a), link(b)),
    }
}

/// Loads a problem and its robot, checking one against the other.
pub fn load_problem(path: &Path) -> Result<(Problem, RobotModel)> {
    let p = Problem::read(path)?;
    let robot = p.robot.load().with_context(|| format!("{}: robot", path.display()))?;
    p.validate_for(&robot, &path.display().to_string())?;
    Ok((p, robot))
}

/// Runs a `scene` subcommand.
pub fn run(cmd: SceneCommand) -> Result<()> {
    match cmd {
        SceneCommand::Generate {
            seed,
            count,
            out,
            under_table,
            sigma,
            goal_candidates,
            max_goal_risk,
            max_tries,
            overshoot,
            max_sphere_radius,
        } => {
            if !(max_goal_risk.is_finite() && max_goal_risk > 0.0) {
                bail!("--max-goal-risk must be a probability in (0, 1], got {max_goal_risk}");
            }
            if !(max_sphere_radius.is_finite() && (0.01..=1.0).contains(&max_sphere_radius)) {
                bail!("--max-sphere-radius must be in [0.01, 1] m, got {max_sphere_radius}");
            }
            if let Some(o) = overshoot {
                // Each sphere may reach at most this far beyond the surface: below a few millimetres the
                // covering needs ever smaller spheres and does not end.
                if !(o.is_finite() && (0.005..=0.5).contains(&o)) {
                    bail!("--overshoot must be in [0.005, 0.5] m, got {o}");
                }
            }
            if count == 0 || count > 100_000 {
                bail!("--count must be in [1, 100000], got {count}");
            }
            if !(sigma.is_finite() && (0.0..=ssdf_scene::problem::MAX_SIGMA_M).contains(&sigma)) {
                bail!("--sigma must be in [0, {}] m, got {sigma}", ssdf_scene::problem::MAX_SIGMA_M);
            }
            if goal_candidates == 0 || goal_candidates > 1000 {
                bail!("--goal-candidates must be in [1, 1000], got {goal_candidates}");
            }
            let robot = RobotModel::fetch();
            let settings = GeneratorSettings {
                start: if under_table { StartKind::UnderTable } else { StartKind::Tuck },
                sigma_m: sigma,
                goal_candidates,
                max_goal_risk: (max_goal_risk < 1.0).then_some(max_goal_risk),
                max_tries: max_tries.max(1),
                covering: CoveringSettings {
                    max_overshoot_m: overshoot,
                    max_radius_m: max_sphere_radius,
                    ..Default::default()
                },
                ..Default::default()
            };
            let single_file = count == 1 && out.extension().is_some_and(|e| e == "json");
            if !single_file {
                std::fs::create_dir_all(&out).with_context(|| format!("--out: cannot create {}", out.display()))?;
            }
            let bar = ProgressBar::new(count as u64);
            bar.set_style(
                ProgressStyle::with_template("problems [{bar:30}] {pos}/{len} ({eta})")
                    .expect("template")
                    .progress_chars("=> "),
            );
            let t0 = Instant::now();
            let mut failed = Vec::new();
            let mut draws = 0;
            for i in 0..count {
                let s = seed + i as u64;
                match generate(&robot, s, &settings) {
                    GenerateOutcome::Generated(p, tries) => {
                        draws += tries;
                        let path = if single_file { out.clone() } else { out.join(format!("problem_{s:04}.json")) };
                        p.write(&path)?;
                    }
                    GenerateOutcome::Failed { tries, last_reason } => {
                        failed.push(format!("seed {s}: {tries} tries, {last_reason}"))
                    }
                }
                bar.inc(1);
            }
            bar.finish_and_clear();
            eprintln!(
                "generated {} of {count} problems in {:.2} s into {} ({draws} perturbations drawn for them)",
                count - failed.len(),
                t0.elapsed().as_secs_f64(),
                out.display()
            );
            if !failed.is_empty() {
                bail!("no valid problem for {} seed(s): {}", failed.len(), failed.join("; "));
            }
        }
        SceneCommand::FromMbm { scene, request, out, sigma, seed } => {
            crate::check_out_file("--out", &out)?;
            let robot = RobotModel::fetch();
            let p = from_mbm(&robot, &scene, &request, sigma, &CoveringSettings::default(), seed)?;
            p.validate_for(&robot, &out.display().to_string())?;
            p.write(&out)?;
            eprintln!("wrote {} ({} sensed spheres)", out.display(), p.sensed_spheres.len());
        }
        SceneCommand::FromCloud(args) => crate::scene_cloud::run_from_cloud(*args)?,
        SceneCommand::SampleCloud(args) => crate::scene_cloud::run_sample_cloud(args)?,
        SceneCommand::Check { file, json } => {
            let (p, robot) = load_problem(&file)?;
            let world = CollisionWorld::new(&p.noise_free, &p.sphere_list(), 0.0);
            let mut poses = robot.new_poses();
            let mut state = |q: &[f64]| -> (Option<String>, f64) {
                robot.fk_unchecked(q, &mut poses);
                let c = world.first_contact(&robot, &poses).map(|c| describe(&c, &robot, &p));
                (c, CollisionWorld::clearance(&robot, &poses, &p.true_geometry))
            };
            let (sc, scl) = state(&p.start);
            let (gc, gcl) = state(&p.goal);
            let out = CheckJson {
                name: p.name.clone(),
                start_valid: sc.is_none(),
                goal_valid: gc.is_none(),
                start_contact: sc,
                goal_contact: gc,
                sensed_spheres: p.sensed_spheres.len(),
                sigma_m: p.sensing.sigma_m(),
                start_clearance_true_m: scl,
                goal_clearance_true_m: gcl,
            };
            if json {
                println!("{}", serde_json::to_string_pretty(&out)?);
            } else {
                println!("{}: {} sensed spheres (σ = {} m)", out.name, out.sensed_spheres, out.sigma_m);
                for (what, ok, c, cl) in [
                    ("start", out.start_valid, &out.start_contact, scl),
                    ("goal", out.goal_valid, &out.goal_contact, gcl),
                ] {
                    let clearance = if p.true_geometry.is_empty() {
                        "no true geometry in this problem".to_string()
                    } else {
                        format!("clearance to the true objects {cl:.3} m")
                    };
                    println!(
                        "  {what}: {} ({clearance})",
                        if ok { "valid".to_string() } else { format!("IN COLLISION: {}", c.as_deref().unwrap_or("")) },
                    );
                }
            }
            let invalid: Vec<String> = [("start", &out.start_contact), ("goal", &out.goal_contact)]
                .iter()
                .filter_map(|(what, c)| c.as_ref().map(|c| format!("{what} in collision: {c}")))
                .collect();
            if !invalid.is_empty() {
                return Err(anyhow::Error::new(crate::NoResult(format!("{}: {}", file.display(), invalid.join("; ")))));
            }
        }
        SceneCommand::Render { file, out } => {
            crate::check_out_file("--out", &out)?;
            let (p, robot) = load_problem(&file)?;
            render(&p, &robot, &out)?;
            eprintln!("wrote {}", out.display());
        }
    }
    Ok(())
}

/// 2-D convex hull (monotone chain).
fn hull2(mut pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    pts.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0);
    let mut lower: Vec<(f64, f64)> = Vec::new();
    for &p in &pts {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], p) <= 0.0 {
            lower.pop();
        }
        lower.push(p);
    }
    let mut upper: Vec<(f64, f64)> = Vec::new();
    for &p in pts.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], p) <= 0.0 {
            upper.pop();
        }
        upper.push(p);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

/// Points on an obstacle's surface outline (corners of boxes, rims of cylinders), base frame.
fn outline_points(o: &Obstacle) -> Vec<Point3<f64>> {
    let iso = o.pose.isometry();
    let local: Vec<Point3<f64>> = match o.shape {
        Primitive::Box { size_m } => {
            let h = [0.5 * size_m[0], 0.5 * size_m[1], 0.5 * size_m[2]];
            (0..8)
                .map(|i| {
                    Point3::new(
                        if i & 1 == 0 { -h[0] } else { h[0] },
                        if i & 2 == 0 { -h[1] } else { h[1] },
                        if i & 4 == 0 { -h[2] } else { h[2] },
                    )
                })
                .collect()
        }
        Primitive::Cylinder { radius_m, height_m } => (0..48)
            .map(|i| {
                let a = (i % 24) as f64 / 24.0 * std::f64::consts::TAU;
                Point3::new(
                    radius_m * a.cos(),
                    radius_m * a.sin(),
                    if i < 24 { -0.5 * height_m } else { 0.5 * height_m },
                )
            })
            .collect(),
        Primitive::Sphere { radius_m } => (0..64)
            .map(|i| {
                let a = i as f64 / 64.0 * std::f64::consts::TAU;
                Point3::new(radius_m * a.cos(), radius_m * a.sin(), 0.0)
            })
            .chain((0..64).map(|i| {
                let a = i as f64 / 64.0 * std::f64::consts::TAU;
                Point3::new(radius_m * a.cos(), 0.0, radius_m * a.sin())
            }))
            .collect(),
    };
    local.iter().map(|p| iso * p).collect()
}

fn robot_circles(robot: &RobotModel, poses: &LinkPoses, axes: (usize, usize)) -> Vec<Shape2> {
    let mut out = Vec::new();
    for l in 0..robot.links().len() {
        let w = poses.world_from_link(l);
        for s in &robot.links()[l].shapes {
            let (c, r) = s.bounding_sphere_in_link();
            let c = w * c;
            out.push(Shape2::Circle { centre: (c[axes.0], c[axes.1]), radius: r });
        }
    }
    out
}

/// Draws the top (x–y) and side (x–z) views of a problem.
pub fn render(p: &Problem, robot: &RobotModel, out: &Path) -> Result<()> {
    render_with(p, robot, out, &[])
}

/// A path drawn over the scene views: its tip trace (base frame, m), legend label and colour.
pub struct Trace {
    /// Legend label.
    pub label: String,
    /// RGB colour.
    pub color: (u8, u8, u8),
    /// Tip positions.
    pub points: Vec<[f64; 3]>,
}

/// [`render`] with tip traces of paths drawn on top.
pub fn render_with(p: &Problem, robot: &RobotModel, out: &Path, traces: &[Trace]) -> Result<()> {
    let mut poses_start = robot.new_poses();
    let mut poses_goal = robot.new_poses();
    robot.fk(&p.start, &mut poses_start)?;
    robot.fk(&p.goal, &mut poses_goal)?;
    let view = |title: &str, axes: (usize, usize), ylab: &str| {
        let poly =
            |o: &Obstacle| Shape2::Polygon(hull2(outline_points(o).iter().map(|q| (q[axes.0], q[axes.1])).collect()));
        View {
            title: title.into(),
            x_label: "x (m, robot base frame)".into(),
            y_label: ylab.into(),
            layers: vec![
                Layer {
                    label: "table (noise-free)".into(),
                    color: (120, 85, 60),
                    fill_alpha: 0.25,
                    shapes: p.noise_free.iter().map(poly).collect(),
                },
                Layer {
                    label: "true objects (hidden from the planner)".into(),
                    color: (40, 40, 40),
                    fill_alpha: 0.0,
                    shapes: p.true_geometry.iter().map(poly).collect(),
                },
                Layer {
                    label: format!(
                        "sensed spheres ({}, σ = {} cm)",
                        p.sensed_spheres.len(),
                        100.0 * p.sensing.sigma_m()
                    ),
                    color: (31, 119, 180),
                    fill_alpha: 0.2,
                    shapes: p
                        .sensed_spheres
                        .iter()
                        .map(|s| Shape2::Circle { centre: (s.centre[axes.0], s.centre[axes.1]), radius: s.radius_m })
                        .collect(),
                },
                Layer {
                    label: "robot at start".into(),
                    color: (44, 160, 44),
                    fill_alpha: 0.15,
                    shapes: robot_circles(robot, &poses_start, axes),
                },
                Layer {
                    label: "robot at goal".into(),
                    color: (214, 39, 40),
                    fill_alpha: 0.15,
                    shapes: robot_circles(robot, &poses_goal, axes),
                },
            ]
            .into_iter()
            .chain(traces.iter().map(|t| Layer {
                label: t.label.clone(),
                color: t.color,
                fill_alpha: 0.0,
                shapes: vec![Shape2::Polyline(t.points.iter().map(|q| (q[axes.0], q[axes.1])).collect())],
            }))
            .collect(),
        }
    };
    let views = [view(&format!("{}: top view", p.name), (0, 1), "y (m)"), view("side view", (0, 2), "z (m)")];
    plot_views(out, &views, 1600, 800)?;
    Ok(())
}
