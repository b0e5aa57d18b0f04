//! `ssdf scene ...`: generate, import, check and draw problems.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Subcommand;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use ssdf_robot::RobotModel;
use ssdf_scene::{
    from_mbm, generate, CollisionWorld, Contact, CoveringSettings, GenerateOutcome, GeneratorSettings, Problem,
    StartKind,
};

/// `ssdf scene` subcommands.
#[derive(Subcommand)]
pub enum SceneCommand {
    /// Generate tabletop problems with the paper's perturbations (problem i uses seed N + i).
    ///
    /// Example: ssdf scene generate --seed 0 --count 50 --out problems/
    ///          ssdf scene generate --seed 7 --out p7.json
    #[command(verbatim_doc_comment)]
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
    #[command(verbatim_doc_comment)]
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
    #[command(verbatim_doc_comment)]
    FromCloud(Box<crate::scene_cloud::FromCloudArgs>),
    /// Write a synthetic point cloud of a problem's surfaces (binary PLY; every face, no
    /// occlusion, optional per-point noise), to try `from-cloud` without a sensor.
    ///
    /// Example: ssdf scene sample-cloud p.json --out scan.ply --noise 0.002
    #[command(verbatim_doc_comment)]
    SampleCloud(crate::scene_cloud::SampleCloudArgs),
    /// Check a problem: start/goal validity, sphere count, clearance to the true geometry.
    ///
    /// Example: ssdf scene check p.json --json
    #[command(verbatim_doc_comment)]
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
    #[command(verbatim_doc_comment)]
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
            ssdf_bench::figures::render(&p, &robot, &out)?;
            eprintln!("wrote {}", out.display());
        }
    }
    Ok(())
}
