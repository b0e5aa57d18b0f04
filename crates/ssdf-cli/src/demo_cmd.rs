//! `ssdf demo`: one tabletop problem end to end — generate it, plan with the uncertainty-unaware
//! baseline (RRT-Connect, 0 % inflation) and with the proposed planner, estimate both paths'
//! risk by Monte-Carlo, print a summary and write the problem, both paths, figures and the 3-D
//! view.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use nalgebra::Point3;
use serde::Serialize;
use ssdf_model::{DistanceEval, DistanceModel, NeuralSdf};
use ssdf_risk::{mc_risk, path_states, waypoint_state_indices, RiskSettings};
use ssdf_robot::RobotModel;
use ssdf_scene::{generate, state_sphere_risks, GenerateOutcome, GeneratorSettings, Obstacle, Primitive, Problem};
use ssdf_viz::viewer::{Solid, SolidShape, ViewerLink, ViewerPath, ViewerRobot, ViewerScene};
use ssdf_viz::{plot_panels, Panel, Series, BLUE, GREEN, ORANGE, RED};

use crate::model_cmd::default_model_dir;
use crate::plan_cmd::{self, Method, PathFile, PlanArgs};
use crate::scene_cmd::{render_with, Trace};

/// Arguments of `ssdf demo`.
///
/// Example: ssdf demo
///          ssdf demo --seed 3 --out demo3/ --samples 5000
#[derive(Args)]
pub struct DemoArgs {
    /// Problem seed (the generated tabletop problem `ssdf scene generate --seed N` makes).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder.
    #[arg(long, value_name = "DIR", default_value = "demo-out")]
    out: PathBuf,
    /// Monte-Carlo samples per path.
    #[arg(long, default_value_t = 20_000)]
    samples: usize,
    /// Path risk budget Δ of the proposed planner.
    #[arg(long, default_value_t = 0.1)]
    risk: f64,
    /// Stochastic SDF model folder (default: the shipped models/fetch), or `oracle` (exact robot
    /// geometry, σ = 2 cm: the planner with a perfect model).
    #[arg(long, value_name = "DIR")]
    model: Option<PathBuf>,
}

/// One row of the printed summary, also written to `summary.json`.
#[derive(Serialize)]
struct Summary {
    method: String,
    status: String,
    mc_risk: Option<f64>,
    ci95: Option<[f64; 2]>,
    risk_bound: Option<f64>,
    path_length_rad: f64,
    ee_displacement_m: f64,
    final_position_error_m: Option<f64>,
    planning_time_s: f64,
}

fn solid(o: &Obstacle) -> Solid {
    let shape = match o.shape {
        Primitive::Box { size_m } => SolidShape { r#box: Some(size_m), ..Default::default() },
        Primitive::Cylinder { radius_m, height_m } => {
            SolidShape { cylinder: Some([radius_m, height_m]), ..Default::default() }
        }
        Primitive::Sphere { radius_m } => SolidShape { sphere: Some(radius_m), ..Default::default() },
    };
    Solid { name: o.name.clone(), shape, position: o.pose.position, quaternion: o.pose.orientation_xyzw }
}

fn tip_trace(robot: &RobotModel, states: &[Vec<f64>]) -> Vec<[f64; 3]> {
    let Some(tip) = robot.tip_link() else { return Vec::new() };
    let mut poses = robot.new_poses();
    states
        .iter()
        .map(|q| {
            robot.fk_unchecked(q, &mut poses);
            poses.world_from_link(tip).translation.vector.into()
        })
        .collect()
}

/// Per state: the nearest (link, sphere) pair by the network's margin μ − r, with its σ and the
/// true margin of the same pair. Subsampled to at most `max` states.
fn nearest_margins(
    robot: &RobotModel,
    model: &dyn DistanceModel,
    p: &Problem,
    states: &[Vec<f64>],
    max: usize,
) -> Result<Vec<(f64, f64, f64, f64)>> {
    let pts: Vec<[f64; 3]> = p.sensed_spheres.iter().map(|s| s.centre).collect();
    let step = states.len().div_ceil(max.max(1)).max(1);
    let mut out = Vec::new();
    let mut e = DistanceEval::default();
    let mut poses = robot.new_poses();
    // The model's columns: links (the network), or single shapes (the exact geometry).
    let cols = ssdf_plan::model_columns(robot, model)?;
    for (i, q) in states.iter().enumerate().step_by(step) {
        model.eval_points_no_jacobian(q, &pts, &mut e)?;
        let mut best = (f64::INFINITY, 0.0, 0, 0);
        for (si, s) in p.sensed_spheres.iter().enumerate() {
            for k in 0..e.n_links {
                let m = e.mean(si, k) - s.radius_m;
                if m < best.0 {
                    best = (m, e.std(si, k), si, k);
                }
            }
        }
        robot.fk_unchecked(q, &mut poses);
        let s = &p.sensed_spheres[best.2];
        let truth = cols[best.3].distance(robot, &poses, &Point3::from(s.centre)) - s.radius_m;
        out.push((i as f64 / (states.len() - 1).max(1) as f64, best.0, best.1, truth));
    }
    Ok(out)
}

struct Planned {
    file: PathFile,
    states: Vec<Vec<f64>>,
    mc: Option<ssdf_risk::RiskEstimate>,
}

/// Runs the demo.
pub fn run(a: DemoArgs) -> Result<()> {
    if a.samples == 0 {
        bail!("--samples must be at least 1");
    }
    let t_all = Instant::now();
    std::fs::create_dir_all(&a.out).with_context(|| format!("--out: cannot create {}", a.out.display()))?;
    let robot = RobotModel::fetch();
    let model_dir = a.model.clone().unwrap_or_else(default_model_dir);
    let model: Box<dyn DistanceModel> = if model_dir.as_os_str() == "oracle" {
        // The generated problems sense with σ = 2 cm.
        Box::new(ssdf_plan::WholeRobotModel::exact_shapes_owned(robot.clone(), 0.02))
    } else {
        let m = NeuralSdf::load(&model_dir).with_context(|| format!("--model {}", model_dir.display()))?;
        Box::new(m.for_robot(&robot)?)
    };

    // 1. The problem.
    let t0 = Instant::now();
    let p = match generate(&robot, a.seed, &GeneratorSettings::default()) {
        GenerateOutcome::Generated(p, _) => *p,
        GenerateOutcome::Failed { tries, last_reason } => {
            bail!("--seed {}: no valid problem in {tries} tries ({last_reason})", a.seed)
        }
    };
    let problem_path = a.out.join("problem.json");
    p.write(&problem_path)?;
    eprintln!(
        "problem {}: {} sensed spheres (σ = {} cm) over {} objects, {} noise-free obstacles ({:.2} s)",
        p.name,
        p.sensed_spheres.len(),
        100.0 * p.sensing.sigma_m(),
        p.true_geometry.len(),
        p.noise_free.len(),
        t0.elapsed().as_secs_f64()
    );

    // 2. Both plans, 3. their Monte-Carlo risk.
    let spheres = p.sphere_list();
    let sigma = p.sensing.sigma_m();
    let mc_settings = RiskSettings { samples: a.samples, seed: a.seed, ..Default::default() };
    let mut planned = Vec::new();
    for (method, file_name) in [(Method::Inflated, "path_unaware.json"), (Method::Proposed, "path_proposed.json")] {
        let args = PlanArgs::new(problem_path.clone(), a.out.join(file_name), method, a.model.clone(), a.risk, a.seed);
        let file = plan_cmd::run(args)?;
        let ok = file.waypoints.len() >= 2;
        let states = if ok { path_states(&file.waypoints) } else { file.waypoints.clone() };
        let mc = ok.then(|| mc_risk(&robot, &p.noise_free, &spheres, sigma, &file.waypoints, &mc_settings));
        planned.push(Planned { file, states, mc });
    }

    // 4. The summary.
    let names = ["uncertainty-unaware (RRT-Connect, 0 % inflation)", "proposed (chance-constrained, Δ)"];
    let shorts = ["unaware", "proposed"];
    let summary: Vec<Summary> = planned
        .iter()
        .zip(shorts)
        .map(|(pl, short)| Summary {
            method: short.into(),
            status: pl.file.status.clone(),
            mc_risk: pl.mc.as_ref().map(|m| m.risk),
            ci95: pl.mc.as_ref().map(|m| m.ci95),
            risk_bound: pl.file.risk_bound,
            path_length_rad: pl.file.path_length_rad,
            ee_displacement_m: if pl.file.waypoints.len() >= 2 {
                ssdf_bench::ee_displacement(&robot, &pl.file.waypoints)
            } else {
                f64::NAN
            },
            final_position_error_m: pl.file.final_position_error_m,
            planning_time_s: pl.file.timings_s.get("total").copied().unwrap_or(f64::NAN),
        })
        .collect();
    ssdf_model::write_atomic(&a.out.join("summary.json"), serde_json::to_string_pretty(&summary)?.as_bytes())?;

    // 5. Figures: scene with both tip traces; risk and nearest-distance plots.
    let traces: Vec<Trace> = planned
        .iter()
        .zip([(RED, shorts[0]), (GREEN, shorts[1])])
        .filter(|(pl, _)| pl.states.len() >= 2)
        .map(|(pl, (color, short))| Trace {
            label: format!("tip path: {short} ({})", pl.file.status),
            color,
            points: tip_trace(&robot, &pl.states),
        })
        .collect();
    render_with(&p, &robot, &a.out.join("scene.png"), &traces)?;
    let mut per_state_risk = Vec::new();
    let mut sphere_risk = Vec::new();
    for pl in &planned {
        let mut state = Vec::with_capacity(pl.states.len());
        let mut worst = vec![0.0f64; spheres.len()];
        for q in &pl.states {
            let r = state_sphere_risks(&robot, q, &spheres, sigma);
            state.push(1.0 - r.iter().map(|x| 1.0 - x).product::<f64>());
            for (w, x) in worst.iter_mut().zip(&r) {
                *w = w.max(*x);
            }
        }
        per_state_risk.push(state);
        sphere_risk.push(worst);
    }
    let frac = |i: usize, n: usize| i as f64 / (n.max(2) - 1) as f64;
    let mut risk_series = Vec::new();
    for (k, pl) in planned.iter().enumerate() {
        let color = if k == 0 { RED } else { GREEN };
        risk_series.push(Series {
            label: format!("{}: state risk estimate (log10)", shorts[k]),
            points: per_state_risk[k]
                .iter()
                .enumerate()
                .map(|(i, r)| (frac(i, per_state_risk[k].len()), r.max(1e-12).log10()))
                .collect(),
            color,
            dashed: false,
        });
        if !pl.file.waypoint_risk.is_empty() {
            let idx = waypoint_state_indices(&pl.file.waypoints);
            let n = pl.states.len();
            risk_series.push(Series {
                label: format!("{}: planner's waypoint bound (log10)", shorts[k]),
                points: pl
                    .file
                    .waypoint_risk
                    .iter()
                    .zip(&idx)
                    .map(|(r, &i)| (frac(i, n), r.max(1e-12).log10()))
                    .collect(),
                color: BLUE,
                dashed: true,
            });
        }
    }
    let mut panels = vec![Panel {
        title: "Collision probability along the paths".into(),
        x_label: "fraction of the path".into(),
        y_label: "log10 probability".into(),
        series: risk_series,
    }];
    for (k, pl) in planned.iter().enumerate() {
        if pl.states.len() < 2 {
            continue;
        }
        let m = nearest_margins(&robot, model.as_ref(), &p, &pl.states, 150)?;
        let cm = |v: f64| 100.0 * v;
        panels.push(Panel {
            title: format!("{}: nearest link–sphere margin (network μ ± σ vs true)", shorts[k]),
            x_label: "fraction of the path".into(),
            y_label: "margin μ − r (cm)".into(),
            series: vec![
                Series {
                    label: "μ (network)".into(),
                    points: m.iter().map(|x| (x.0, cm(x.1))).collect(),
                    color: ORANGE,
                    dashed: false,
                },
                Series {
                    label: "μ ± σ".into(),
                    points: m.iter().map(|x| (x.0, cm(x.1 + x.2))).collect(),
                    color: ORANGE,
                    dashed: true,
                },
                Series {
                    label: "μ − σ".into(),
                    points: m.iter().map(|x| (x.0, cm(x.1 - x.2))).collect(),
                    color: ORANGE,
                    dashed: true,
                },
                Series {
                    label: "true margin (same pair)".into(),
                    points: m.iter().map(|x| (x.0, cm(x.3))).collect(),
                    color: BLUE,
                    dashed: false,
                },
            ],
        });
    }
    plot_panels(&a.out.join("risk.png"), &panels, 1, 1400, 420 * panels.len() as u32)?;

    // 6. The 3-D view.
    let view = viewer_scene(&robot, &p, &planned, &per_state_risk, &sphere_risk, &names, &shorts);
    ssdf_viz::viewer::write_viewer(&a.out.join("view.html"), &view)?;

    // Printed summary.
    println!("ssdf demo — problem {} (seed {}), Δ = {}, {} Monte-Carlo samples", p.name, a.seed, a.risk, a.samples);
    println!(
        "{:<10} {:<17} {:>9} {:>19} {:>9} {:>10} {:>8} {:>8}",
        "method", "status", "MC risk", "95 % interval", "bound", "length", "EE (m)", "time (s)"
    );
    for s in &summary {
        println!(
            "{:<10} {:<17} {:>9} {:>19} {:>9} {:>6.2} rad {:>8.2} {:>8.2}",
            s.method,
            s.status,
            s.mc_risk.map(|r| format!("{r:.4}")).unwrap_or("—".into()),
            s.ci95.map(|c| format!("[{:.4}, {:.4}]", c[0], c[1])).unwrap_or("—".into()),
            s.risk_bound.map(|r| format!("{r:.4}")).unwrap_or("—".into()),
            s.path_length_rad,
            s.ee_displacement_m,
            s.planning_time_s
        );
    }
    if let Some(e) = summary[1].final_position_error_m {
        if summary[1].status != "solved" {
            println!(
                "The proposed planner stopped {:.1} cm from the goal ({}); see docs/RESULTS.md for why.",
                100.0 * e,
                summary[1].status
            );
        }
    }
    println!(
        "wrote {}: problem.json, path_unaware.json, path_proposed.json, summary.json, scene.png, risk.png, view.html ({:.1} s)",
        a.out.display(),
        t_all.elapsed().as_secs_f64()
    );
    println!("open the 3-D view: {}", abs(&a.out.join("view.html")).display());
    Ok(())
}

fn abs(p: &Path) -> PathBuf {
    std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf())
}

fn viewer_scene(
    robot: &RobotModel,
    p: &Problem,
    planned: &[Planned],
    per_state_risk: &[Vec<f64>],
    sphere_risk: &[Vec<f64>],
    names: &[&str],
    shorts: &[&str],
) -> ViewerScene {
    let links: Vec<usize> = (0..robot.links().len()).filter(|&l| !robot.links()[l].shapes.is_empty()).collect();
    let robot_view = ViewerRobot {
        links: links
            .iter()
            .map(|&l| ViewerLink {
                name: robot.links()[l].name.clone(),
                spheres: robot.links()[l]
                    .shapes
                    .iter()
                    .map(|s| {
                        let (c, r) = s.bounding_sphere_in_link();
                        [c.x, c.y, c.z, r]
                    })
                    .collect(),
            })
            .collect(),
    };
    let mut poses = robot.new_poses();
    let colors = ["#d62728", "#2ca02c"];
    let paths = planned
        .iter()
        .enumerate()
        .filter(|(_, pl)| !pl.states.is_empty())
        .map(|(k, pl)| ViewerPath {
            name: format!("{} — {}", names[k], pl.file.status),
            short: shorts[k].to_string(),
            color: colors[k % 2].into(),
            poses: pl
                .states
                .iter()
                .map(|q| {
                    robot.fk_unchecked(q, &mut poses);
                    links
                        .iter()
                        .map(|&l| {
                            let w = poses.world_from_link(l);
                            let t = w.translation.vector;
                            let r = w.rotation.coords; // (i, j, k, w)
                            [t.x, t.y, t.z, r[0], r[1], r[2], r[3]]
                        })
                        .collect()
                })
                .collect(),
            state_risk: per_state_risk[k].clone(),
            waypoint_bound: (!pl.file.waypoint_risk.is_empty()).then(|| pl.file.waypoint_risk.clone()),
            waypoint_state: (!pl.file.waypoint_risk.is_empty()).then(|| waypoint_state_indices(&pl.file.waypoints)),
            sphere_risk: sphere_risk[k].clone(),
            tip: tip_trace(robot, &pl.states),
            mc_risk: pl.mc.as_ref().map(|m| m.risk),
            ci95: pl.mc.as_ref().map(|m| m.ci95),
            bound: pl.file.risk_bound,
            length_rad: pl.file.path_length_rad,
        })
        .collect();
    let sigma = p.sensing.sigma_m();
    let look_at = p
        .true_geometry
        .iter()
        .find(|o| o.name == "Can1")
        .or(p.noise_free.iter().find(|o| o.name == "Can1"))
        .map(|o| o.pose.position)
        .unwrap_or([0.7, 0.0, 0.8]);
    ViewerScene {
        title: format!("{} — {} sensed spheres, σ = {} cm", p.name, p.sensed_spheres.len(), 100.0 * sigma),
        look_at,
        noise_free: p.noise_free.iter().map(solid).collect(),
        true_geometry: p.true_geometry.iter().map(solid).collect(),
        sphere_centres: p.sensed_spheres.iter().map(|s| s.centre).collect(),
        sphere_radii: p.sensed_spheres.iter().map(|s| s.radius_m).collect(),
        sphere_sigma: vec![sigma; p.sensed_spheres.len()],
        sigma_min: sigma,
        sigma_max: sigma,
        robot: robot_view,
        paths,
    }
}
