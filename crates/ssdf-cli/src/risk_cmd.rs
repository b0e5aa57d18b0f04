//! `ssdf risk`: Monte-Carlo collision risk of a path file under the problem's sensing model.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use serde::Serialize;
use ssdf_risk::{mc_risk, path_states, per_sphere_risk, RiskSettings};
use ssdf_scene::CollisionWorld;

use crate::scene_cmd::load_problem;

/// Arguments of `ssdf risk`.
///
/// What it measures: the probability that the robot — every link with collision geometry (the
/// built-in Fetch's 111 spheres: base, torso and head included) — touches a sensed sphere whose
/// centre is drawn from N(observed centre, σ²I₃), at any state of the path: its waypoints and
/// the straight segments between them at the collision checker's resolution (1/32 rad), the
/// states `ssdf plan` checks. The noise-free obstacles and self-collision are deterministic (a
/// path touching them has risk 1). `ssdf plan`'s risk bound is a bound on this same quantity:
/// the same robot (every link: the network's links from the model, the others from their exact
/// geometry), the same states (with `--bound-states checked`, its default; `waypoints` bounds
/// the waypoints only and says so), the same obstacles and noise.
///
/// Example: ssdf risk --problem p.json --path path.json --samples 20000 --json
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct RiskArgs {
    /// Problem file.
    #[arg(long, value_name = "FILE")]
    problem: PathBuf,
    /// Path file written by `ssdf plan` (its `waypoints` are evaluated).
    #[arg(long, value_name = "FILE")]
    path: PathBuf,
    /// Monte-Carlo samples.
    #[arg(long, default_value_t = 20_000)]
    samples: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also run the independent per-sphere estimator and report it.
    #[arg(long)]
    cross_check: bool,
    /// Print JSON on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct RiskJson {
    risk: f64,
    ci95: [f64; 2],
    samples: usize,
    collides_with_true_geometry: bool,
    deterministic_collision: bool,
    spheres_near_path: usize,
    culled_tail_bound: f64,
    states_checked: usize,
    seed: u64,
    time_s: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    per_sphere: Option<PerSphere>,
}

#[derive(Serialize)]
struct PerSphere {
    risk: f64,
    ci95: [f64; 2],
}

/// Runs `ssdf risk`.
/// Most Monte-Carlo samples one call may draw.
const MAX_SAMPLES: usize = 100_000_000;

pub fn run(a: RiskArgs) -> Result<()> {
    if a.samples == 0 || a.samples > MAX_SAMPLES {
        bail!("--samples must be in [1, {MAX_SAMPLES}], got {}", a.samples);
    }
    let (p, robot) = load_problem(&a.problem)?;
    let text = std::fs::read_to_string(&a.path).with_context(|| format!("--path: cannot read {}", a.path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("--path {}: not JSON", a.path.display()))?;
    let waypoints: Vec<Vec<f64>> = serde_json::from_value(v["waypoints"].clone())
        .with_context(|| format!("--path {}: 'waypoints' must be an array of configurations", a.path.display()))?;
    if waypoints.is_empty() {
        bail!("--path {}: 'waypoints' is empty (the plan did not produce a path)", a.path.display());
    }
    if let Some(names) = v.get("joint_names").filter(|n| !n.is_null()) {
        let names: Vec<String> = serde_json::from_value(names.clone())
            .with_context(|| format!("--path {}: 'joint_names' must be an array of strings", a.path.display()))?;
        let group: Vec<String> = robot.group_joint_names().iter().map(|s| s.to_string()).collect();
        if names != group {
            bail!(
                "--path {}: its joint_names [{}] are not the problem's planning group [{}] (--problem {})",
                a.path.display(),
                names.join(", "),
                group.join(", "),
                a.problem.display()
            );
        }
    }
    for (i, q) in waypoints.iter().enumerate() {
        robot.check_configuration(q).with_context(|| format!("--path {}: waypoint {i}", a.path.display()))?;
    }
    let t0 = Instant::now();
    let s = RiskSettings { samples: a.samples, seed: a.seed, ..Default::default() };
    let sigma = p.sensing.sigma_m();
    let est = mc_risk(&robot, &p.noise_free, &p.sphere_list(), sigma, &waypoints, &s);
    let time_s = t0.elapsed().as_secs_f64();
    let truth = CollisionWorld::new(&p.true_geometry, &[], 0.0);
    let mut poses = robot.new_poses();
    let collides_true = path_states(&waypoints).iter().any(|q| {
        robot.fk_unchecked(q, &mut poses);
        !truth.state_valid(&robot, &poses)
    });
    let per_sphere = a.cross_check.then(|| {
        let b = per_sphere_risk(&robot, &p.noise_free, &p.sphere_list(), sigma, &waypoints, &s);
        PerSphere { risk: b.risk, ci95: b.ci95 }
    });
    let out = RiskJson {
        risk: est.risk,
        ci95: est.ci95,
        samples: est.samples,
        collides_with_true_geometry: collides_true,
        deterministic_collision: est.deterministic_collision,
        spheres_near_path: est.spheres_near,
        culled_tail_bound: est.culled_tail_bound,
        states_checked: est.states,
        seed: a.seed,
        time_s,
        per_sphere,
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "risk {:.4} (95 % CI {:.4}–{:.4}, {} samples, {} states, {} spheres near the path, {:.2} s); touches the true objects: {}",
            out.risk, out.ci95[0], out.ci95[1], out.samples, out.states_checked, out.spheres_near_path, time_s, collides_true
        );
        if let Some(ps) = &out.per_sphere {
            println!("per-sphere estimator: {:.4} (CI {:.4}–{:.4})", ps.risk, ps.ci95[0], ps.ci95[1]);
        }
    }
    Ok(())
}
