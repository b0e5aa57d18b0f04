//! `ssdf demo`: one tabletop problem end to end — generate it, plan with the uncertainty-unaware
//! baseline (RRT-Connect, 0 % inflation) and with the proposed planner, estimate both paths'
//! risk by Monte-Carlo, print a summary and write the problem, both paths, figures and the 3-D
//! view.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use serde::Serialize;
use ssdf_bench::figures::{
    path_colour, path_risks, render_with, risk_panels, tip_trace, viewer_scene, DemoPath, Trace,
};
use ssdf_model::{DistanceModel, NeuralSdf};
use ssdf_risk::{mc_risk, path_states, RiskSettings};
use ssdf_robot::RobotModel;
use ssdf_scene::{generate, GenerateOutcome, GeneratorSettings};
use ssdf_viz::plot_panels;

use crate::model_cmd::default_model_dir;
use crate::plan_cmd::{self, Method, PlanArgs};

/// Arguments of `ssdf demo`.
///
/// Example: ssdf demo
///          ssdf demo --seed 3 --out demo3/ --samples 5000
#[derive(Args)]
#[command(verbatim_doc_comment)]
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
    for (method, file_name, name, short) in [
        (Method::Inflated, "path_unaware.json", "uncertainty-unaware (RRT-Connect, 0 % inflation)", "unaware"),
        (Method::Proposed, "path_proposed.json", "proposed (chance-constrained, Δ)", "proposed"),
    ] {
        let args = PlanArgs::new(problem_path.clone(), a.out.join(file_name), method, a.model.clone(), a.risk, a.seed);
        let report = plan_cmd::run(args)?;
        let ok = report.waypoints.len() >= 2;
        let states = if ok { path_states(&report.waypoints) } else { report.waypoints.clone() };
        let mc = ok.then(|| mc_risk(&robot, &p.noise_free, &spheres, sigma, &report.waypoints, &mc_settings));
        planned.push(DemoPath { name: name.into(), short: short.into(), report, states, mc });
    }

    // 4. The summary.
    let summary: Vec<Summary> = planned
        .iter()
        .map(|pl| Summary {
            method: pl.short.clone(),
            status: pl.report.status.clone(),
            mc_risk: pl.mc.as_ref().map(|m| m.risk),
            ci95: pl.mc.as_ref().map(|m| m.ci95),
            risk_bound: pl.report.risk_bound,
            path_length_rad: pl.report.path_length_rad,
            ee_displacement_m: if pl.report.waypoints.len() >= 2 {
                ssdf_bench::ee_displacement(&robot, &pl.report.waypoints)
            } else {
                f64::NAN
            },
            final_position_error_m: pl.report.final_position_error_m,
            planning_time_s: pl.report.timings_s.get("total").copied().unwrap_or(f64::NAN),
        })
        .collect();
    ssdf_model::write_atomic(&a.out.join("summary.json"), serde_json::to_string_pretty(&summary)?.as_bytes())?;

    // 5. Figures: scene with both tip traces; risk and nearest-distance plots; 6. the 3-D view.
    let traces: Vec<Trace> = planned
        .iter()
        .filter(|pl| pl.states.len() >= 2)
        .map(|pl| Trace {
            label: format!("tip path: {} ({})", pl.short, pl.report.status),
            color: path_colour(pl),
            points: tip_trace(&robot, &pl.states),
        })
        .collect();
    render_with(&p, &robot, &a.out.join("scene.png"), &traces)?;
    let risks: Vec<_> = planned.iter().map(|pl| path_risks(&robot, &p, &pl.states)).collect();
    let panels = risk_panels(&robot, model.as_ref(), &p, &planned, &risks)?;
    plot_panels(&a.out.join("risk.png"), &panels, 1, 1400, 420 * panels.len() as u32)?;
    let view = viewer_scene(&robot, &p, &planned, &risks);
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
