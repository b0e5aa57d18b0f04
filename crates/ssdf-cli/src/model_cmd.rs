//! `ssdf model query|eval`: inference and the paper's accuracy protocol.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Subcommand;
use serde::Serialize;
use ssdf_model::{evaluate, DistanceEval, DistanceModel, EvalSettings, NeuralSdf};
use ssdf_viz::{plot_panels, Panel, Series, BLUE, ORANGE};

use crate::robot_cmd::{parse_q, RobotArgs};

/// The shipped model for the built-in Fetch ([`ssdf_model::shipped_model_dir`]): the same from
/// any working directory (a `models/fetch` folder there is not used unless named).
pub fn default_model_dir() -> PathBuf {
    ssdf_model::shipped_model_dir()
}

/// `ssdf model` subcommands.
#[derive(Subcommand)]
pub enum ModelCommand {
    /// μ, σ and ∂μ/∂q of every link for one configuration and a file of points.
    ///
    /// Example: ssdf model query --q 0.1,1.32,1.4,-0.2,1.72,0,1.66,0 --points pts.json --json
    #[command(verbatim_doc_comment)]
    Query {
        /// Model folder (default: the shipped models/fetch).
        #[arg(long, value_name = "DIR")]
        model: Option<PathBuf>,
        #[command(flatten)]
        robot: RobotArgs,
        /// Configuration, one value per planning-group joint.
        #[arg(long, value_name = "V1,...,VN", allow_hyphen_values = true)]
        q: String,
        /// JSON array of [x, y, z] points (base frame, m).
        #[arg(long, value_name = "FILE")]
        points: PathBuf,
        /// Print JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// The paper's accuracy protocol: per-link errors of μ and σ on random discretised paths,
    /// and a Fig. 2-style plot (true vs predicted μ and σ along one path, gripper and elbow).
    ///
    /// Example: ssdf model eval --model models/fetch --paths 1000
    #[command(verbatim_doc_comment)]
    Eval {
        /// Model folder (default: the shipped models/fetch).
        #[arg(long, value_name = "DIR")]
        model: Option<PathBuf>,
        #[command(flatten)]
        robot: RobotArgs,
        /// Random paths.
        #[arg(long, default_value_t = 1000)]
        paths: usize,
        /// Waypoints per path.
        #[arg(long, default_value_t = 500)]
        waypoints: usize,
        /// Seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// A true distance |d| at most this is "near" (m).
        #[arg(long, value_name = "M", default_value_t = 0.15)]
        near: f64,
        /// Folder for eval.json and eval.png (default: the model folder).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Print the JSON report on stdout.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Serialize)]
struct QueryJson<'a> {
    links: &'a [String],
    mean: Vec<Vec<f64>>,
    std: Vec<Vec<f64>>,
    dmean_dq: Vec<Vec<Vec<f64>>>,
}

fn load(model: &Option<PathBuf>) -> Result<(PathBuf, NeuralSdf)> {
    let dir = model.clone().unwrap_or_else(default_model_dir);
    let m = NeuralSdf::load(&dir).with_context(|| format!("--model {}", dir.display()))?;
    Ok((dir, m))
}

/// Runs a `model` subcommand.
pub fn run(cmd: ModelCommand) -> Result<()> {
    match cmd {
        ModelCommand::Query { model, robot, q, points, json } => {
            let robot = robot.load()?;
            let (_, m) = load(&model)?;
            let robot = m.robot_with_model_links(&robot)?;
            let m = m.for_robot(&robot)?;
            let q = parse_q(&robot, &q)?;
            let pts: Vec<[f64; 3]> = crate::robot_cmd::read_points(&points)?.iter().map(|p| [p.x, p.y, p.z]).collect();
            // Every pair through its network (the planner's calls skip far pairs of a link-frame
            // model; a query answers them all).
            let mut e = DistanceEval::default();
            let qs: Vec<f64> = q.iter().copied().cycle().take(q.len() * pts.len()).collect();
            m.eval_rows(&qs, &pts, &mut e)?;
            let k = e.n_links;
            let out = QueryJson {
                links: m.link_names(),
                mean: (0..e.rows).map(|r| (0..k).map(|j| e.mean(r, j)).collect()).collect(),
                std: (0..e.rows).map(|r| (0..k).map(|j| e.std(r, j)).collect()).collect(),
                dmean_dq: (0..e.rows).map(|r| (0..k).map(|j| e.dmean_dq(r, j).to_vec()).collect()).collect(),
            };
            if json {
                println!("{}", serde_json::to_string(&out)?);
            } else {
                for r in 0..e.rows {
                    let (j, v) =
                        (0..k)
                            .map(|j| (j, e.mean(r, j)))
                            .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
                    println!("point {r}: nearest link {} μ {v:+.4} m σ {:.4} m", out.links[j], e.std(r, j));
                }
            }
        }
        ModelCommand::Eval { model, robot, paths, waypoints, seed, near, out, json } => {
            let robot = robot.load()?;
            let (dir, m) = load(&model)?;
            let robot = m.robot_with_model_links(&robot)?;
            let dir_for_log = dir.clone();
            let settings =
                EvalSettings { n_paths: paths, waypoints, seed, near_threshold_m: near, ..Default::default() };
            let ds = &m.config.dataset.settings;
            let report = evaluate(&m, &robot, ds.sigma_m, (ds.workspace_min_m, ds.workspace_max_m), &settings)?;
            let out_dir = out.unwrap_or(dir);
            std::fs::create_dir_all(&out_dir).with_context(|| format!("cannot create {}", out_dir.display()))?;
            let jpath = out_dir.join("eval.json");
            ssdf_model::write_atomic(&jpath, serde_json::to_string_pretty(&report)?.as_bytes())?;
            let ppath = out_dir.join("eval.png");
            plot_eval(&ppath, &report)?;
            if let Ok(text) = std::fs::read_to_string(dir_for_log.join("train_log.json")) {
                if let Ok(history) = serde_json::from_str::<Vec<ssdf_model::EpochReport>>(&text) {
                    crate::train_cmd::plot_loss(&out_dir.join("loss.png"), &history)?;
                }
            }
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                println!(
                    "{} evaluations per link ({} paths × {} waypoints), true σ = {} mm",
                    report.n_evaluations,
                    paths,
                    waypoints,
                    1e3 * report.true_sigma_m
                );
                println!("{} model; near: |d| ≤ {} m; errors in mm", m.kind(), near);
                println!(
                    "{:<24} {:>8} {:>8} {:>10} {:>10} {:>11} {:>8}",
                    "link", "|μ−d|", "|σ−σ*|", "near |μ−d|", "near p99", "near |σ−σ*|", "near n"
                );
                for l in &report.links {
                    println!(
                        "{:<24} {:>8.3} {:>8.3} {:>10.3} {:>10.3} {:>11.3} {:>8}",
                        l.link,
                        1e3 * l.mean_mae_m,
                        1e3 * l.std_mae_m,
                        1e3 * l.near_mean_mae_m,
                        1e3 * l.near_p99_mean_err_m,
                        1e3 * l.near_std_mae_m,
                        l.n_near
                    );
                }
                eprintln!("wrote {} and {}", jpath.display(), ppath.display());
            }
        }
    }
    Ok(())
}

fn plot_eval(path: &Path, r: &ssdf_model::EvalReport) -> Result<()> {
    let find = |name: &str| r.links.iter().position(|l| l.link == name);
    let picks: Vec<usize> = match (find("gripper_link"), find("elbow_flex_link")) {
        (Some(g), Some(e)) => vec![g, e],
        _ => vec![r.links.len() - 1, 0],
    };
    let mut panels = Vec::new();
    for (what, unit) in [("mean", "μ"), ("std", "σ")] {
        for &j in &picks {
            let name = &r.links[j].link;
            let pred = if what == "mean" { &r.example.mean_m[j] } else { &r.example.std_m[j] };
            let truth: Vec<(f64, f64)> = if what == "mean" {
                r.example.true_distance_m[j].iter().enumerate().map(|(i, &d)| (i as f64, 1e3 * d)).collect()
            } else {
                (0..pred.len()).map(|i| (i as f64, 1e3 * r.true_sigma_m)).collect()
            };
            panels.push(Panel {
                title: format!("{name}: {unit} along one path"),
                x_label: "waypoint".into(),
                y_label: format!("{unit} of distance (mm)"),
                series: vec![
                    Series { label: "true".into(), points: truth, color: BLUE, dashed: false },
                    Series {
                        label: "predicted".into(),
                        points: pred.iter().enumerate().map(|(i, &v)| (i as f64, 1e3 * v)).collect(),
                        color: ORANGE,
                        dashed: false,
                    },
                ],
            });
        }
    }
    plot_panels(path, &panels, 2, 1200, 800)?;
    Ok(())
}
