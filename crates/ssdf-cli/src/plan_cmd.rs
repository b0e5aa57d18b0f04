//! `ssdf plan`: the uncertainty-unaware / inflated baselines (RRT-Connect) and the proposed
//! chance-constrained hierarchical planner (Alg. 1).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use rand::SeedableRng;
use serde::Serialize;
use ssdf_model::{DistanceModel, NeuralSdf};
use ssdf_plan::{
    path_length, plan_safe_candidates, rrt_connect, ApproachSettings, CandidateOptions, ChainNormals, PairSigma,
    RiskAccounting, RiskBound, RrtSettings, SafePlanProblem, SafePlanSettings, SafePlanStatus, StepGradient,
    WholeRobotModel,
};
use ssdf_scene::CollisionWorld;

use crate::model_cmd::default_model_dir;
use crate::scene_cmd::load_problem;

/// Planning method.
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum Method {
    /// RRT-Connect candidate + the chance-constrained hierarchical planner.
    Proposed,
    /// RRT-Connect on the sensed spheres with radii × (1 + inflation).
    Inflated,
}

/// Per-pair risk bound.
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum BoundArg {
    /// Gaussian tail (exact Boole bound).
    Exact,
    /// The paper's logistic bound.
    Logistic,
}

/// How waypoint risks add up to the path bound.
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum AccountingArg {
    /// `chain`, for every model (the default's name, kept for scripts that pass it). The
    /// measurements behind it: docs/RESULTS.md point 4.
    Auto,
    /// Hunter's bound along the path: a sphere seen at consecutive waypoints, by several
    /// links, or again after the path swung away from it, is counted once.
    Chain,
    /// `chain` with parents only at the previous and the current waypoint: a path that swings
    /// back to a sphere pays its approach again.
    ChainPrevious,
    /// The paper's Boole sum over waypoints, links and spheres.
    Boole,
}

impl AccountingArg {
    /// The planner's setting.
    pub fn setting(self) -> RiskAccounting {
        match self {
            AccountingArg::Auto | AccountingArg::Chain => RiskAccounting::Chain,
            AccountingArg::Boole => RiskAccounting::Boole,
            AccountingArg::ChainPrevious => RiskAccounting::ChainPrevious,
        }
    }
}

/// What settles the proposed planner's risk bound (see `ssdf_plan::plan_safe_certified`).
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum CertifyArg {
    /// The distance model (`--model`) both chooses the steps and bounds their risk (the paper).
    Model,
    /// The model chooses the steps; the robot's exact geometry with the problem's σ bounds
    /// every waypoint's risk — the budgeted and reported bound — so it does not inherit the
    /// network's errors (a no-op with `--model oracle`).
    Exact,
}

/// Which end Alg. 1 starts from (see `ssdf_plan::PlanDirection`).
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum DirectionArg {
    /// `reverse` with a network, `both` with `--model oracle`: a network's forward runs after
    /// a failed reverse run stop in the grasp's clutter, where it errs, and end above their
    /// bound (docs/RESULTS.md point 4).
    Auto,
    /// From the goal back to the start, then (if that fails) from the start, on each candidate.
    Both,
    /// From the goal configuration back along the candidate to the start configuration.
    Reverse,
    /// From the start along the candidate onto the goal pose (Alg. 1 as written).
    Forward,
}

impl DirectionArg {
    /// The planner's setting; `oracle`: whether the distance model is the exact geometry.
    pub fn setting(self, oracle: bool) -> ssdf_plan::PlanDirection {
        match self {
            DirectionArg::Auto if oracle => ssdf_plan::PlanDirection::Both,
            DirectionArg::Auto => ssdf_plan::PlanDirection::Reverse,
            DirectionArg::Both => ssdf_plan::PlanDirection::Both,
            DirectionArg::Reverse => ssdf_plan::PlanDirection::Reverse,
            DirectionArg::Forward => ssdf_plan::PlanDirection::Forward,
        }
    }
}

/// Arguments of `ssdf plan`.
///
/// Example: ssdf plan --problem p.json --out path.json
///          ssdf plan --problem p.json --method inflated --inflation 0.2 --out base.json --json
#[derive(Args)]
pub struct PlanArgs {
    /// Problem file.
    #[arg(long, value_name = "FILE")]
    problem: PathBuf,
    /// Stochastic SDF model folder (default: the shipped models/fetch), or `oracle`: the robot's
    /// exact geometry with the problem's σ (isolates the planner from the network's errors).
    #[arg(long, value_name = "DIR")]
    model: Option<PathBuf>,
    /// Path risk budget Δ.
    #[arg(long, default_value_t = 0.1)]
    risk: f64,
    /// Method.
    #[arg(long, value_enum, default_value_t = Method::Proposed)]
    method: Method,
    /// Sphere radius inflation for the inflated method (0.2 = +20 %); the proposed method's
    /// candidates use `--candidate-inflation`.
    #[arg(long, default_value_t = 0.0)]
    inflation: f64,
    /// Sphere radius inflation of the world the proposed method's candidates are planned in
    /// (RRT-Connect and the approach line; 0.4 = radii × 1.4, 0 = the sensed spheres as they
    /// are, the paper). The risk is always computed for the sensed spheres as they are.
    #[arg(long, default_value_t = ssdf_plan::CANDIDATE_INFLATION_DEFAULT)]
    candidate_inflation: f64,
    /// Per-pair risk bound of the proposed method.
    #[arg(long, value_enum, default_value_t = BoundArg::Exact)]
    risk_bound: BoundArg,
    /// How the waypoints' risks add up to the path bound.
    #[arg(long, value_enum, default_value_t = AccountingArg::Auto)]
    risk_accounting: AccountingArg,
    /// Which end of each candidate Alg. 1 starts from: `both` = from the goal back to the
    /// start and, where that fails, from the start (measured with exact geometry on the paper
    /// set: forward 41 of 50 solved, both 49; docs/RESULTS.md); `auto` = `reverse` with a
    /// network, `both` with `--model oracle`.
    #[arg(long, value_enum, default_value_t = DirectionArg::Auto)]
    direction: DirectionArg,
    #[command(flatten)]
    overrides: PlannerOverrides,
    /// Weight h while the tip is driven onto the goal pose after the candidate's end.
    #[arg(long)]
    goal_risk_weight: Option<f64>,
    /// Margin (m) subtracted from the network's distances: its own error near contact (default
    /// 0 = the paper's formulation; the network's σ already widens where it errs).
    #[arg(long)]
    model_margin: Option<f64>,
    /// What bounds the risk: `model` (the paper) or `exact` (the robot's exact geometry settles
    /// every waypoint's bound while the model chooses the steps; docs/RESULTS.md point 4(g)).
    #[arg(long, value_enum, default_value_t = CertifyArg::Model)]
    certify: CertifyArg,
    /// Plan with a network whose recorded validation error of μ (`config.json`'s
    /// `last_epoch.val_mean_mae_m`) is above 30 mm, or that records no trained epoch: warn
    /// instead of refusing. Its bound then means little.
    #[arg(long)]
    allow_inaccurate_model: bool,
    /// Seed of the candidate planner.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Alg. 1 attempts for the proposed planner, until one is solved: attempt k plans a fresh
    /// RRT-Connect candidate (seed + k) ending with the straight approach at 1, 1.5, 0.6 × the
    /// `--approach` length (repeating), and runs Alg. 1 on it with the risk weight h × 1, 3
    /// (alternating; six attempts try every pairing). The path file's `seed` names the kept
    /// attempt (seed + k). More attempts trade time for success: with the shipped network on
    /// 250 generated problems 4 / 6 / 8 / 12 attempts solved 221 / 227 / 230 / 232, the
    /// paper set's p95 2.2 / 3.2 / 4.3 / 6.6 s (docs/RESULTS.md point 4(m)).
    #[arg(long, default_value_t = CANDIDATES_DEFAULT)]
    candidates: usize,
    /// Proposed method: the candidate ends with a straight approach of this length (m) along
    /// the tip's +x axis in the goal's orientation (RRT-Connect plans to the pre-grasp pose);
    /// 0 = RRT-Connect straight to the goal (the paper). Shortened where a joint limit or an
    /// obstacle ends the line (not below half), else skipped; the path file's `approach_m`
    /// records the tip travel used.
    #[arg(long, default_value_t = APPROACH_DEFAULT_M)]
    approach: f64,
    /// Output path file (JSON).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Also print the path file on stdout.
    #[arg(long)]
    json: bool,
}

/// Overrides of the proposed planner's settings, shared by `ssdf plan` and `ssdf bench`
/// (`None` = `SafePlanSettings`' default).
#[derive(Args, Clone, Debug, Default)]
pub struct PlannerOverrides {
    /// Waypoint spacing of the densified candidate (rad).
    #[arg(long)]
    pub spacing: Option<f64>,
    /// Trust region per CCIK step (rad).
    #[arg(long)]
    pub trust_region: Option<f64>,
    /// Weight h of each step's risk in its objective while following the candidate (default
    /// 3000; attempt k of `--candidates` uses h × 1, 3, 1, 3, …).
    #[arg(long)]
    pub risk_weight: Option<f64>,
    /// Weight (per rad²) of the pull towards the candidate's configurations while following it
    /// (default 30; 0 = the paper's tip-pose tracking only).
    #[arg(long)]
    pub candidate_weight: Option<f64>,
    /// Where the chain bound's unit normals come from (the correlation of two events of one
    /// sphere; the events' probabilities always come from the model): `geometry` = the robot's
    /// exact link geometry (default), `model` = the model's μ (docs/RESULTS.md point 4(k)).
    /// The same with `--model oracle`.
    #[arg(long, value_enum)]
    pub chain_normals: Option<NormalsArg>,
    /// How each CCIK step's ∂μ/∂q is taken (each pair's μ and σ always come from the model,
    /// and the bound never depends on the gradient): `geometry` = the rigid-body chain rule
    /// −n̂ᵀJ_link(x) with n̂ the robot's exact link normal at the sensed centre (default;
    /// measured on the paper set with the shipped network: 44 of 50 solved, none above its
    /// bound, mean Monte-Carlo risk 0.014; no reverse pass through the network), `rigid` = the
    /// same with n̂ = ∇ₓμ/|∇ₓμ| from the network (44, none above, 0.019), `model` = the model's
    /// own ∂μ/∂q (the paper's form: 43, none above, 0.029). All three are the same with
    /// `--model oracle`.
    #[arg(long, value_enum)]
    pub step_gradient: Option<GradientArg>,
    /// Which σ every (link, sphere) pair's tail uses, in the steps and in the bound: `model`
    /// (default, the paper) = the stochastic SDF's σ head, which also carries the network's
    /// own error (σ² ≈ σ*² + e²); `sensing` = the problem's sensing σ, with the network's μ —
    /// trusting its μ (measured with the shipped network on 250 generated problems: 237
    /// solved against 227, 1 solved path above its bound, mean Monte-Carlo risk 0.018–0.021
    /// against 0.013–0.015; on MotionBenchMaker's problems 4 of 19 above their bound against
    /// 1 of 18: not the default; docs/RESULTS.md point 4(n)). The same with `--model oracle`.
    #[arg(long, value_enum)]
    pub sigma_source: Option<SigmaSourceArg>,
    /// Which states the risk bound covers: `checked` (default) = every state `ssdf risk`
    /// checks, the waypoints and the states between them at 1/32 rad; `waypoints` = the
    /// waypoints only (the paper's sum; faster, but then the bound is approximate for what
    /// `ssdf risk` measures). Recorded as `"bound_states"`.
    #[arg(long, value_enum)]
    pub bound_states: Option<BoundStatesArg>,
}

/// `--bound-states` values.
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum BoundStatesArg {
    /// Every state `ssdf risk` checks.
    Checked,
    /// The waypoints only (approximate).
    Waypoints,
}

impl BoundStatesArg {
    /// The planner's setting.
    pub fn setting(self) -> ssdf_plan::BoundStates {
        match self {
            BoundStatesArg::Checked => ssdf_plan::BoundStates::Checked,
            BoundStatesArg::Waypoints => ssdf_plan::BoundStates::Waypoints,
        }
    }
}

/// `--sigma-source` values.
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum SigmaSourceArg {
    /// The stochastic SDF's σ head (the paper).
    Model,
    /// The problem's sensing σ (`sensing.sigma_m`).
    Sensing,
}

impl SigmaSourceArg {
    /// The planner setting for a problem sensed with σ = `sigma_m`.
    pub fn setting(self, sigma_m: f64) -> PairSigma {
        match self {
            SigmaSourceArg::Model => PairSigma::Model,
            SigmaSourceArg::Sensing => PairSigma::Sensing { sigma_m },
        }
    }
}

/// `--step-gradient` values.
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum GradientArg {
    /// −n̂ᵀJ_link(x), n̂ the model's ∇ₓμ normalised.
    Rigid,
    /// The model's own ∂μ/∂q.
    Model,
    /// −n̂ᵀJ_link(x), n̂ the robot's exact geometry's normal at the sensed centre.
    Geometry,
}

impl GradientArg {
    /// The planner's setting.
    pub fn setting(self) -> StepGradient {
        match self {
            GradientArg::Rigid => StepGradient::Rigid,
            GradientArg::Model => StepGradient::Model,
            GradientArg::Geometry => StepGradient::Geometry,
        }
    }
}

/// `--chain-normals` values.
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum NormalsArg {
    /// Forward differences (+5 mm) of the robot's exact link geometry.
    Geometry,
    /// Forward differences (+5 mm) of the distance model's μ.
    Model,
}

impl NormalsArg {
    /// The planner's setting.
    pub fn setting(self) -> ChainNormals {
        match self {
            NormalsArg::Geometry => ChainNormals::Geometry,
            NormalsArg::Model => ChainNormals::Model,
        }
    }
}

/// The path file (a stable contract; fields may be added).
#[derive(Serialize)]
pub struct PathFile {
    /// Planning-group joint names.
    pub joint_names: Vec<String>,
    /// The returned path.
    pub waypoints: Vec<Vec<f64>>,
    /// Path risk bound (proposed) or null.
    pub risk_bound: Option<f64>,
    /// Per-waypoint bounds (proposed) or empty.
    pub waypoint_risk: Vec<f64>,
    /// The RRT-Connect candidate.
    pub candidate: Vec<Vec<f64>>,
    /// solved | no_solution | timeout | invalid_endpoints | infeasible | goal_not_reached.
    pub status: String,
    /// Timings per phase (s): `candidate_plan` (RRT-Connect; for `proposed` also the approach
    /// and every attempt's candidate), `candidate_simplify` (inflated only: its share of the
    /// RRT-Connect time), `safe_plan` (Alg. 1 over all attempts), `model`, `ccik` (those of the
    /// kept attempt), `total` (wall).
    pub timings_s: BTreeMap<String, f64>,
    /// Method and settings.
    pub method: String,
    /// Sphere inflation used: the baseline's, or the one the proposed method's candidates were
    /// planned with (`--candidate-inflation`, or less where the start or goal touches the
    /// inflated spheres).
    pub inflation: f64,
    /// Seed.
    pub seed: u64,
    /// Final tip position error (m), proposed.
    pub final_position_error_m: Option<f64>,
    /// Final tip orientation error (rad), proposed.
    pub final_orientation_error_rad: Option<f64>,
    /// Joint-space length (rad).
    pub path_length_rad: f64,
    /// Median CCIK step time (s), proposed.
    pub ccik_median_s: Option<f64>,
    /// Proposed: tip travel (m) of the straight approach that ends the candidate, null when the
    /// candidate goes straight to the goal.
    pub approach_m: Option<f64>,
    /// Proposed: whether the kept run of Alg. 1 started from the goal (`--direction`). A solved
    /// path always runs start → goal; an unsolved reversed one ends at the goal configuration
    /// and does not begin at the start (its final errors are then its first waypoint's from
    /// the start's tip pose).
    pub reversed: Option<bool>,
    /// Proposed: what settled the risk bound: `model` (the distance model itself, the paper)
    /// or `exact_geometry` (`--certify exact`).
    pub risk_certified_by: Option<String>,
    /// Proposed: where the chain bound's normals came from (`geometry`: the robot's exact
    /// link geometry, the default; `model`: the distance model's μ; `--chain-normals`).
    #[serde(default)]
    pub chain_normals: Option<String>,
    /// Proposed: how the CCIK steps' ∂μ/∂q were taken (`geometry`: the rigid-body chain rule
    /// on the robot's exact link normals, the default; `rigid`: the same on the model's ∇ₓμ;
    /// `model`: the model's own ∂μ/∂q; `--step-gradient`).
    #[serde(default)]
    pub step_gradient: Option<String>,
    /// Proposed: which σ the pairs' tails used (`model`: the stochastic SDF's σ head, the
    /// default; `sensing`: the problem's sensing σ; `--sigma-source`).
    #[serde(default)]
    pub sigma_source: Option<String>,
    /// Proposed, not solved: why the kept run of Alg. 1 stopped (`budget_spent`,
    /// `step_infeasible`, `retries_exhausted`, `start_unreachable`, `step_limit`), or why
    /// nothing was planned (`start_above_budget`, `goal_above_budget`: that endpoint's own bound,
    /// `start_bound` / `goal_bound`, exceeds `--risk`); null otherwise.
    #[serde(default)]
    pub failure: Option<String>,
    /// Proposed: candidates tried (each with one run of Alg. 1 per direction), null for the
    /// baselines.
    #[serde(default)]
    pub attempts: Option<usize>,
    /// Proposed: why each failed attempt stopped, in order (the values of `failure`).
    #[serde(default)]
    pub attempt_failures: Vec<String>,
    /// Proposed: which states the bound covers: `checked` (every state `ssdf risk` checks) or
    /// `waypoints` (the waypoints only: approximate; `--bound-states`).
    #[serde(default)]
    pub bound_states: Option<String>,
    /// Proposed: the distance model planned with, its folder or `oracle`.
    #[serde(default)]
    pub model: Option<String>,
    /// Proposed, a network: FNV-1a 64 of its `model.safetensors` (16 hex digits).
    #[serde(default)]
    pub model_weights_fnv64: Option<String>,
    /// Proposed: the start configuration's own bound, every link of the robot (above `--risk`:
    /// status `infeasible`, failure `start_above_budget`, nothing planned).
    #[serde(default)]
    pub start_bound: Option<f64>,
    /// Proposed: the goal configuration's own bound (failure `goal_above_budget` above `--risk`).
    #[serde(default)]
    pub goal_bound: Option<f64>,
}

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

/// `", risk bound B"` for the summary line: a bound above 1 says only that (a probability is at
/// most 1), and one over the waypoints only says it is approximate.
fn describe_bound(r: f64, states: Option<&str>) -> String {
    let approx = if states == Some("waypoints") { " (waypoints only: approximate)" } else { "" };
    if r >= 1.0 {
        format!(", risk bound 1 (the sum of its terms is {r:.3}: no information){approx}")
    } else {
        format!(", risk bound {r:.4}{approx}")
    }
}

pub(crate) fn snake<T: Serialize>(v: &T) -> String {
    serde_json::to_value(v).ok().and_then(|x| x.as_str().map(str::to_string)).unwrap_or_default()
}

/// Default of `--approach` (m) on `plan` and `bench`.
pub const APPROACH_DEFAULT_M: f64 = ssdf_plan::approach::DEFAULT_DISTANCE_M;

/// Default Alg. 1 attempts of the proposed planner. Measured with exact geometry on the paper
/// set (docs/RESULTS.md): 1 attempt solved 29 of 50, 3 solved 36, 6 solved 41, 10 solved 42;
/// the median planning time stays ~0.7 s (the extra attempts run only where the first fails).
pub const CANDIDATES_DEFAULT: usize = 6;

/// Runs `ssdf plan` and returns the path file (also written to --out).
pub fn run(a: PlanArgs) -> Result<PathFile> {
    crate::check_out_file("--out", &a.out)?;
    if !(a.risk.is_finite() && a.risk > 0.0 && a.risk < 1.0) {
        bail!("--risk must be in (0, 1), got {}", a.risk);
    }
    if !(a.inflation.is_finite() && a.inflation >= 0.0) {
        bail!("--inflation must be ≥ 0, got {}", a.inflation);
    }
    let d = SafePlanSettings::default();
    let mut settings = SafePlanSettings {
        risk_budget: a.risk,
        bound: if a.risk_bound == BoundArg::Exact { RiskBound::Exact } else { RiskBound::Logistic },
        waypoint_spacing_rad: a.overrides.spacing.unwrap_or(d.waypoint_spacing_rad),
        trust_region: a.overrides.trust_region.unwrap_or(d.trust_region),
        risk_weight: a.overrides.risk_weight.unwrap_or(d.risk_weight),
        goal_risk_weight: a.goal_risk_weight.unwrap_or(d.goal_risk_weight),
        candidate_weight: a.overrides.candidate_weight.unwrap_or(d.candidate_weight),
        chain_normals: a.overrides.chain_normals.map_or(d.chain_normals, NormalsArg::setting),
        bound_states: a.overrides.bound_states.map_or(d.bound_states, BoundStatesArg::setting),
        step_gradient: a.overrides.step_gradient.map_or(d.step_gradient, GradientArg::setting),
        risk_accounting: a.risk_accounting.setting(),
        direction: a.direction.setting(a.model.as_deref() == Some(Path::new("oracle"))),
        model_margin_m: a.model_margin.unwrap_or(d.model_margin_m),
        ..d
    };
    settings.validate().context(
        "plan settings (--risk, --spacing, --trust-region, --risk-weight, --goal-risk-weight, --candidate-weight)",
    )?;
    if a.candidates == 0 {
        bail!("--candidates must be ≥ 1");
    }
    if !(a.candidate_inflation.is_finite() && a.candidate_inflation >= 0.0) {
        bail!("--candidate-inflation must be ≥ 0, got {}", a.candidate_inflation);
    }
    if !(a.approach.is_finite() && a.approach >= 0.0) {
        bail!("--approach must be ≥ 0 (m), got {}", a.approach);
    }
    let approach = (a.approach > 0.0).then(|| ApproachSettings { distance_m: a.approach, ..Default::default() });
    let (p, robot) = load_problem(&a.problem)?;
    if let Some(src) = a.overrides.sigma_source {
        settings.pair_sigma = src.setting(p.sensing.sigma_m());
        settings.validate().with_context(|| format!("--sigma-source with --problem {}", a.problem.display()))?;
    }
    let t0 = Instant::now();
    let spheres = p.sphere_list();
    // The proposed method's candidates: the asked inflation, or less where the start or the
    // goal touches the inflated spheres (`candidate_world`); the path file records the one used.
    let (world, inflation) = if a.method == Method::Inflated {
        (CollisionWorld::new(&p.noise_free, &spheres, a.inflation), a.inflation)
    } else {
        ssdf_plan::candidate_world(&robot, &p.noise_free, &spheres, &p.start, &p.goal, a.candidate_inflation)
    };
    let mut timings = BTreeMap::new();
    let mut file = PathFile {
        joint_names: robot.group_joint_names().iter().map(|s| s.to_string()).collect(),
        waypoints: Vec::new(),
        risk_bound: None,
        waypoint_risk: Vec::new(),
        candidate: Vec::new(),
        status: String::new(),
        timings_s: BTreeMap::new(),
        method: match a.method {
            Method::Proposed => "proposed".into(),
            Method::Inflated => "inflated".into(),
        },
        inflation,
        seed: a.seed,
        final_position_error_m: None,
        final_orientation_error_rad: None,
        path_length_rad: 0.0,
        ccik_median_s: None,
        approach_m: None,
        reversed: None,
        risk_certified_by: None,
        chain_normals: None,
        step_gradient: None,
        sigma_source: None,
        failure: None,
        attempts: None,
        attempt_failures: Vec::new(),
        bound_states: None,
        model: None,
        model_weights_fnv64: None,
        start_bound: None,
        goal_bound: None,
    };
    if a.method == Method::Inflated {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.seed);
        let rrt = rrt_connect(&robot, &world, &p.start, &p.goal, &RrtSettings::default(), &mut rng);
        timings.insert("candidate_plan".to_string(), rrt.plan_time_s);
        timings.insert("candidate_simplify".to_string(), rrt.simplify_time_s);
        file.path_length_rad = path_length(&rrt.path);
        file.waypoints = rrt.path.clone();
        file.candidate = rrt.path;
        file.status = snake(&rrt.status);
        file.timings_s = timings;
    } else {
        let model_dir = a.model.clone().unwrap_or_else(default_model_dir);
        let model: Box<dyn DistanceModel> = if model_dir.as_os_str() == "oracle" {
            Box::new(WholeRobotModel::exact_shapes_owned(robot.clone(), p.sensing.sigma_m()))
        } else {
            let m = NeuralSdf::load(&model_dir).with_context(|| format!("--model {}", model_dir.display()))?;
            let model_robot = m.robot_with_model_links(&robot)?;
            let m = m.for_robot(&model_robot)?;
            m.check_sigma(p.sensing.sigma_m())
                .with_context(|| format!("--model {} with --problem {}", model_dir.display(), a.problem.display()))?;
            if a.allow_inaccurate_model {
                if let Err(e) = m.check_accuracy(ssdf_model::MAX_PLANNING_VAL_MAE_M) {
                    eprintln!("warning: --model {}: {e}", model_dir.display());
                }
            } else {
                m.check_accuracy(ssdf_model::MAX_PLANNING_VAL_MAE_M)
                    .with_context(|| format!("--model {}", model_dir.display()))?;
            }
            file.model_weights_fnv64 = Some(ssdf_model::weights_fnv64(&model_dir)?);
            Box::new(m)
        };
        file.model = Some(model_dir.display().to_string());
        let tip = robot.tip_link().or_else(|| p.goal_pose.as_ref().and_then(|g| robot.link_index(&g.link).ok()));
        let Some(tip) = tip else {
            bail!("{}: the robot has no tip link and the problem no goal_pose", a.problem.display())
        };
        let mut poses = robot.new_poses();
        robot.fk(&p.goal, &mut poses)?;
        let goal_pose = *poses.world_from_link(tip);
        // The candidate (RRT-Connect to the pre-grasp state, or straight to the goal where no
        // approach is asked for or built) is planned inside.
        let exact = (a.certify == CertifyArg::Exact && model_dir.as_os_str() != "oracle")
            .then(|| WholeRobotModel::exact_shapes_owned(robot.clone(), p.sensing.sigma_m()));
        file.risk_certified_by =
            Some(if a.certify == CertifyArg::Exact { "exact_geometry" } else { "model" }.to_string());
        file.chain_normals = Some(snake(&settings.chain_normals));
        file.bound_states = Some(snake(&settings.bound_states));
        file.step_gradient = Some(snake(&settings.step_gradient));
        file.sigma_source = Some(if settings.pair_sigma == PairSigma::Model { "model" } else { "sensing" }.to_string());
        let problem = SafePlanProblem {
            robot: &robot,
            model: model.as_ref(),
            certifier: exact.as_ref().map(|c| c as &dyn DistanceModel),
            spheres: &spheres,
            sensing_sigma_m: p.sensing.sigma_m(),
            noise_free: &p.noise_free,
            world: &world,
            start: &p.start,
            goal: &p.goal,
            tip,
            goal_pose: &goal_pose,
        };
        let rrt_settings = RrtSettings::default();
        let options = CandidateOptions {
            first: None,
            seed: a.seed,
            max_attempts: a.candidates,
            rrt: &rrt_settings,
            approach: approach.as_ref(),
        };
        let multi = plan_safe_candidates(&problem, &options, &settings);
        if let Some(e) = &multi.outcome.model_error {
            bail!("--model {}: {e}", model_dir.display());
        }
        file.start_bound = Some(multi.start_bound);
        file.goal_bound = Some(multi.goal_bound);
        let out = multi.outcome;
        file.seed = multi.seed;
        file.timings_s.insert("candidate_plan".into(), multi.extra_candidate_time_s);
        if out.status == SafePlanStatus::NoCandidate {
            // The path-file contract: a failed candidate search reports RRT-Connect's status.
            file.status = snake(&multi.candidate_status);
        } else {
            file.candidate = multi.candidate;
            file.approach_m = multi.approach_m;
            file.reversed = Some(out.reversed);
            let mut t = out.ccik_step_times_s.clone();
            t.sort_by(|x, y| x.partial_cmp(y).unwrap_or(std::cmp::Ordering::Equal));
            file.ccik_median_s = t.get(t.len() / 2).copied();
            file.waypoints = out.path.clone();
            file.risk_bound = Some(out.risk_bound);
            file.waypoint_risk = out.waypoint_risk.clone();
            file.status = snake(&out.status);
            file.failure = out.failure.as_ref().map(snake);
            file.attempts = Some(multi.attempts);
            file.attempt_failures = multi.attempt_failures.iter().map(snake).collect();
            file.final_position_error_m = Some(out.final_position_error_m);
            file.final_orientation_error_rad = Some(out.final_orientation_error_rad);
            file.path_length_rad = path_length(&out.path);
            file.timings_s.insert("model".into(), out.model_time_s);
            file.timings_s.insert("ccik".into(), out.ccik_time_s);
            file.timings_s.insert("safe_plan".into(), multi.safe_time_s);
        }
    }
    file.timings_s.insert("total".into(), t0.elapsed().as_secs_f64());
    let text = serde_json::to_string_pretty(&file)?;
    ssdf_model::write_atomic(&a.out, text.as_bytes())?;
    if a.json {
        println!("{text}");
    } else {
        eprintln!(
            "{}: {} — {} waypoints, {:.2} rad{}, {:.3} s",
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The defaults measured in docs/RESULTS.md point 4: chain accounting for every model;
    /// from the goal back only with a network, both directions with exact geometry.
    #[test]
    fn auto_defaults_resolve_per_model() {
        assert_eq!(AccountingArg::Auto.setting(), RiskAccounting::Chain);
        assert_eq!(AccountingArg::Boole.setting(), RiskAccounting::Boole);
        assert_eq!(DirectionArg::Auto.setting(false), ssdf_plan::PlanDirection::Reverse);
        assert_eq!(DirectionArg::Auto.setting(true), ssdf_plan::PlanDirection::Both);
        assert_eq!(DirectionArg::Forward.setting(false), ssdf_plan::PlanDirection::Forward);
        assert_eq!(SafePlanSettings::default().model_margin_m, 0.0);
    }
}
