//! `ssdf plan`: the uncertainty-unaware / inflated baselines (RRT-Connect) and the proposed
//! chance-constrained hierarchical planner (Alg. 1).

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use serde::Serialize;
use ssdf_model::NeuralSdf;
use ssdf_plan::{Certify, DistanceSource, PlanMethod, PlannerConfig, RiskBound, SafePlanSettings, SafePlanner};

use crate::model_cmd::default_model_dir;
pub use crate::planner_args::*;
use crate::scene_cmd::load_problem;

/// Planning method.
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum Method {
    /// RRT-Connect candidate + the chance-constrained hierarchical planner.
    Proposed,
    /// RRT-Connect on the sensed spheres with radii × (1 + inflation).
    Inflated,
}

/// Arguments of `ssdf plan`.
#[derive(Args)]
pub struct PlanArgs {
    /// Problem file (`ssdf scene generate`, `ssdf scene from-mbm`, `ssdf scene from-cloud`).
    #[arg(long, value_name = "FILE")]
    problem: PathBuf,
    /// Distance model folder, or `oracle` (default: the shipped models/fetch).
    ///
    /// `oracle` is the robot's exact geometry with the problem's σ: it isolates the planner
    /// from a network's errors. A network is refused for a problem sensed with another σ than
    /// its training data's, and one whose recorded validation error is too large.
    #[arg(long, value_name = "DIR")]
    model: Option<PathBuf>,
    /// Path risk budget Δ.
    #[arg(long, default_value_t = 0.1)]
    risk: f64,
    /// Planner: the chance-constrained planner, or the inflated RRT-Connect baseline.
    #[arg(long, value_enum, default_value_t = Method::Proposed)]
    method: Method,
    /// Inflated method: sphere radius inflation (0.2 = +20 %).
    #[arg(long, default_value_t = 0.0)]
    inflation: f64,
    /// Output path file (JSON).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Also print the path file on stdout.
    #[arg(long)]
    json: bool,
    /// Seed of RRT-Connect (attempt k uses seed + k).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Alg. 1 attempts, until one is solved.
    ///
    /// Attempt k plans a fresh RRT-Connect candidate (seed + k) ending with the straight
    /// approach at 1, 1.5, 0.6 × `--approach` (repeating) and runs Alg. 1 with the risk weight
    /// × 1, 3 (alternating). The path file's `seed` names the kept attempt. More attempts
    /// trade time for success.
    #[arg(long, default_value_t = CANDIDATES_DEFAULT, help_heading = "Candidates")]
    candidates: usize,
    /// Length of the straight approach that ends each candidate (m; 0 = none, the paper).
    ///
    /// Along the tool's approach axis (`--approach-axis`) in the goal's orientation: RRT-Connect
    /// plans to the pre-grasp pose. Shortened where a joint limit or an obstacle ends the line (not below half), else
    /// skipped; the path file's `approach_m` records the tip travel used.
    #[arg(long, default_value_t = APPROACH_DEFAULT_M, help_heading = "Candidates")]
    approach: f64,
    /// Sphere radius inflation of the candidates' world (0.4 = radii × 1.4; 0 = the paper).
    ///
    /// RRT-Connect and the approach line plan among the sensed spheres with radii × (1 + X),
    /// or less where the start or goal touches them (the path file's `inflation` records it);
    /// the risk always uses the sensed radii.
    #[arg(long, default_value_t = ssdf_plan::CANDIDATE_INFLATION_DEFAULT, help_heading = "Candidates")]
    candidate_inflation: f64,
    /// Which end of each candidate Alg. 1 starts from.
    #[arg(long, value_enum, default_value_t = DirectionArg::Auto, help_heading = "Candidates")]
    direction: DirectionArg,
    /// The tool link tracked and approached with (default: the problem's goal_pose link).
    #[arg(long, value_name = "LINK", help_heading = "Candidates")]
    tool_link: Option<String>,
    /// The approach direction in the tool link's frame (default: the problem's, else +x for the
    /// built-in Fetch, +z for a URDF robot). The path file records both.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_axis, allow_hyphen_values = true, help_heading = "Candidates")]
    approach_axis: Option<[f64; 3]>,
    /// Per-pair risk bound.
    #[arg(long, value_enum, default_value_t = BoundArg::Exact, help_heading = "Risk bound")]
    risk_bound: BoundArg,
    /// How the waypoints' risks add up to the path bound.
    #[arg(long, value_enum, default_value_t = AccountingArg::Auto, help_heading = "Risk bound")]
    risk_accounting: AccountingArg,
    /// What settles the bound: the model (the paper), or the robot's exact geometry.
    ///
    /// `exact`: the model chooses the steps, the exact geometry with the problem's σ bounds
    /// every waypoint (the budgeted and reported bound), so the bound does not inherit the
    /// network's errors. Recorded as `risk_certified_by`.
    #[arg(long, value_enum, default_value_t = CertifyArg::Model, help_heading = "Risk bound")]
    certify: CertifyArg,
    #[command(flatten)]
    overrides: PlannerOverrides,
    /// Weight h while the tip is driven onto the goal pose after the candidate's end (default 1).
    #[arg(long, help_heading = "Tuning")]
    goal_risk_weight: Option<f64>,
    /// Margin subtracted from the network's distances (m; default 0, the paper).
    ///
    /// For the network's own error near contact; its σ head already widens where its μ errs.
    #[arg(long, help_heading = "Tuning")]
    model_margin: Option<f64>,
    /// Plan with a network whose recorded validation error is too large: warn, do not refuse.
    ///
    /// Refused by default: a network whose `config.json` records a validation error of μ
    /// (`last_epoch.val_mean_mae_m`) above 30 mm, or no trained epoch. Its bound means little.
    #[arg(long, help_heading = "Tuning")]
    allow_inaccurate_model: bool,
}

/// The path file `ssdf plan --out` writes: the library's [`ssdf_plan::PlanReport`] (a stable
/// contract; fields are only added).
pub type PathFile = ssdf_plan::PlanReport;

impl PlanArgs {
    /// The command's defaults for `problem` → `out` with `method` (used by `ssdf demo`).
    pub fn new(problem: PathBuf, out: PathBuf, method: Method, model: Option<PathBuf>, risk: f64, seed: u64) -> Self {
        Self {
            problem,
            model,
            risk,
            method,
            inflation: 0.0,
            candidate_inflation: ssdf_plan::CANDIDATE_INFLATION_DEFAULT,
            risk_bound: BoundArg::Exact,
            risk_accounting: AccountingArg::Auto,
            direction: DirectionArg::Auto,
            tool_link: None,
            approach_axis: None,
            overrides: PlannerOverrides::default(),
            goal_risk_weight: None,
            model_margin: None,
            certify: CertifyArg::Model,
            allow_inaccurate_model: false,
            seed,
            candidates: CANDIDATES_DEFAULT,
            approach: APPROACH_DEFAULT_M,
            out,
            json: false,
        }
    }
}

pub(crate) fn snake<T: Serialize>(v: &T) -> String {
    serde_json::to_value(v).ok().and_then(|x| x.as_str().map(str::to_string)).unwrap_or_default()
}

/// The planner configuration `a` asks for (`oracle`: whether the model is the exact geometry).
fn planner_config(a: &PlanArgs, oracle: bool) -> PlannerConfig {
    let d = PlannerConfig::default();
    let mut alg = SafePlanSettings {
        risk_budget: a.risk,
        bound: if a.risk_bound == BoundArg::Exact { RiskBound::Exact } else { RiskBound::Logistic },
        risk_accounting: a.risk_accounting.setting(),
        goal_risk_weight: a.goal_risk_weight.unwrap_or(d.alg.goal_risk_weight),
        model_margin_m: a.model_margin.unwrap_or(d.alg.model_margin_m),
        ..d.alg.clone()
    };
    a.overrides.apply(&mut alg);
    PlannerConfig {
        method: match a.method {
            Method::Proposed => PlanMethod::Proposed,
            Method::Inflated => PlanMethod::Inflated,
        },
        inflation: a.inflation,
        alg,
        direction: Some(a.direction.setting(oracle)),
        sigma_source: a.overrides.sigma_source().unwrap_or(d.sigma_source),
        candidates: a.candidates,
        approach_m: a.approach,
        candidate_inflation: a.candidate_inflation,
        tool_link: a.tool_link.clone(),
        approach_axis: a.approach_axis,
        certify: if a.certify == CertifyArg::Exact { Certify::ExactGeometry } else { Certify::Model },
        seed: a.seed,
        allow_inaccurate_model: a.allow_inaccurate_model,
        ..d
    }
}

/// Runs `ssdf plan` and returns the path file (also written to --out).
pub fn run(a: PlanArgs) -> Result<PathFile> {
    crate::check_out_file("--out", &a.out)?;
    if !(a.risk.is_finite() && a.risk > 0.0 && a.risk < 1.0) {
        bail!("--risk must be in (0, 1), got {}", a.risk);
    }
    let model_dir = a.model.clone().unwrap_or_else(default_model_dir);
    let oracle = model_dir.as_os_str() == "oracle";
    let config = planner_config(&a, oracle);
    config.validate().context(
        "plan settings (--risk, --inflation, --candidate-inflation, --approach, --candidates, --spacing, \
         --trust-region, --risk-weight, --goal-risk-weight, --candidate-weight, --model-margin)",
    )?;
    let (p, robot) = load_problem(&a.problem)?;
    let mut weights = None;
    let source = if a.method == Method::Inflated || oracle {
        DistanceSource::ExactGeometry
    } else {
        let m = NeuralSdf::load(&model_dir).with_context(|| format!("--model {}", model_dir.display()))?;
        if a.allow_inaccurate_model {
            if let Err(e) = m.check_accuracy(ssdf_model::MAX_PLANNING_VAL_MAE_M) {
                eprintln!("warning: --model {}: {e}", model_dir.display());
            }
        }
        weights = Some(ssdf_model::weights_fnv64(&model_dir)?);
        DistanceSource::Network(Box::new(m))
    };
    let context = || format!("--model {} with --problem {}", model_dir.display(), a.problem.display());
    let planner = SafePlanner::new(robot, source, config).with_context(context)?;
    let mut file = planner.plan(&p).with_context(context)?;
    if a.method == Method::Proposed {
        file.model = Some(model_dir.display().to_string());
        file.model_weights_fnv64 = weights;
    }
    let text = serde_json::to_string_pretty(&file)?;
    ssdf_model::write_atomic(&a.out, text.as_bytes())?;
    if a.json {
        println!("{text}");
    } else {
        let tool = match (&file.tool_link, file.approach_axis) {
            (Some(l), Some(a)) if file.approach_m.is_some() => {
                format!(", approach along ({:.2}, {:.2}, {:.2}) of {l}", a[0], a[1], a[2])
            }
            _ => String::new(),
        };
        eprintln!(
            "{}: {} — {} waypoints, {:.2} rad{}{tool}, {:.3} s",
            a.problem.display(),
            file.status,
            file.waypoints.len(),
            file.path_length_rad,
            file.risk_bound.map(|r| describe_bound(r, file.bound_states.as_deref())).unwrap_or_default(),
            file.timings_s["total"]
        );
    }
    Ok(file)
}
