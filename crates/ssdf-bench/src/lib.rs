//! # ssdf-bench
//!
//! The paper's experiment (§V-B): for every problem, RRT-Connect on the sensed spheres inflated
//! by 0 / 20 / 40 / 60 % and the proposed planner (Δ = 0.1); per method and problem: success,
//! end-effector displacement, joint-space length, Monte-Carlo risk with its interval, the risk
//! bound and the candidate's risk (proposed), planning time by phase, seed. Writes `raw.csv`,
//! `summary.md` (Table I layout with the paper's numbers beside ours), `risk_cdf.png` (Fig. 4) and
//! `calibration.png` (bound vs Monte-Carlo risk).

pub mod figures;

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use nalgebra::Point3;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use ssdf_plan::{
    path_length, rrt_connect, Certify, ChainNormals, PlanDirection, PlannerConfig, RiskAccounting, RrtSettings,
    RrtStatus, SafePlanSettings, SafePlanner, SigmaSource, StepGradient,
};
use ssdf_risk::{mc_risk, path_states, RiskSettings};
use ssdf_robot::RobotModel;
use ssdf_scene::{CollisionWorld, Problem};
use ssdf_viz::{palette, plot_panels, Panel, Series};

/// Errors of the benchmark: a refused problem, a failed model, a file not written.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The planner refused a problem, or its distance model failed.
    #[error("{problem}: {source}")]
    Plan {
        /// The problem's name.
        problem: String,
        /// The planner's error.
        source: ssdf_plan::PlanError,
    },
    /// A file could not be written.
    #[error("{path}: {message}")]
    Write {
        /// The file.
        path: String,
        /// The problem.
        message: String,
    },
    /// A figure could not be drawn.
    #[error(transparent)]
    Draw(#[from] ssdf_viz::VizError),
    /// The distance model failed.
    #[error("distance model: {0}")]
    Model(#[from] ssdf_model::ModelError),
    /// A kinematics call failed (a configuration outside the robot's limits).
    #[error(transparent)]
    Robot(#[from] ssdf_robot::RobotError),
}

/// Benchmark settings.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct BenchSettings {
    /// Inflations of the baselines.
    pub inflations: Vec<f64>,
    /// Risk budget of the proposed planner.
    pub risk_budget: f64,
    /// Monte-Carlo samples per path.
    pub mc_samples: usize,
    /// Seed of planners and Monte-Carlo (each row records its own).
    pub seed: u64,
    /// Run the proposed planner.
    pub proposed: bool,
    /// The proposed planner's model-error margin (m), see `SafePlanSettings::model_margin_m`.
    #[serde(default)]
    pub model_margin_m: f64,
    /// How the proposed planner adds up waypoint risks.
    #[serde(default = "boole")]
    pub risk_accounting: RiskAccounting,
    /// Alg. 1 attempts per problem (see `ssdf_plan::plan_safe_candidates`: attempt k plans
    /// with seed + k and the approach length scaled by 1, 1.5, 0.6, …) until one is solved
    /// (1 = the paper's single candidate; a settings file without the field means 1).
    #[serde(default = "one")]
    pub candidates: usize,
    /// Length of the straight approach that ends the proposed planner's candidates (m; 0 =
    /// RRT-Connect straight to the goal), see `ssdf_plan::approach`.
    #[serde(default = "approach_default")]
    pub approach_m: f64,
    /// Which end of each candidate the proposed planner starts from (a settings file without
    /// the field means forward, Alg. 1 as written).
    #[serde(default = "forward")]
    pub direction: PlanDirection,
    /// Sphere radius inflation of the world the proposed planner's candidates are planned in
    /// (0 = the sensed spheres as they are, the paper; then the 0 % baseline's path is reused
    /// as the first candidate where no approach is built; a settings file without the field
    /// means 0).
    #[serde(default)]
    pub candidate_inflation: f64,
    /// Settle the proposed planner's risk ledger with the robot's exact geometry and the
    /// problem's σ instead of the model (`ssdf_plan::PlanScene::certifier`): the model still
    /// chooses the steps, the budgeted and reported bound no longer depends on its errors
    /// (false = the model does both, the paper).
    #[serde(default)]
    pub certify_exact: bool,
    /// Overrides of the proposed planner's settings (`None` = `SafePlanSettings`' default):
    /// waypoint spacing (rad), trust region (rad), risk weight h, candidate weight w_c — the
    /// same as `ssdf plan --spacing / --trust-region / --risk-weight / --candidate-weight`.
    #[serde(default)]
    pub spacing_rad: Option<f64>,
    /// See [`Self::spacing_rad`].
    #[serde(default)]
    pub trust_region: Option<f64>,
    /// See [`Self::spacing_rad`].
    #[serde(default)]
    pub risk_weight: Option<f64>,
    /// See [`Self::spacing_rad`].
    #[serde(default)]
    pub candidate_weight: Option<f64>,
    /// Where the chain bound's normals come from (`None` = `SafePlanSettings`' default, the
    /// robot's exact geometry; `ssdf plan --chain-normals`).
    #[serde(default)]
    pub chain_normals: Option<ChainNormals>,
    /// How the CCIK steps' ∂μ/∂q are taken (`None` = `SafePlanSettings`' default, the
    /// rigid-body chain rule on the robot's exact link normals; `ssdf plan --step-gradient`).
    #[serde(default)]
    pub step_gradient: Option<StepGradient>,
    /// Whether every pair's σ is each problem's sensing σ instead of the model's σ head
    /// (`ssdf plan --sigma-source sensing`; false = the paper).
    #[serde(default)]
    pub sensing_sigma: bool,
    /// Which states the bound covers (`None` = `SafePlanSettings`' default, every checked
    /// state; `ssdf plan --bound-states`).
    #[serde(default)]
    pub bound_states: Option<ssdf_plan::BoundStates>,
}

fn forward() -> PlanDirection {
    PlanDirection::Forward
}

fn one() -> usize {
    1
}

fn approach_default() -> f64 {
    ssdf_plan::ApproachSettings::default().distance_m
}

fn boole() -> RiskAccounting {
    RiskAccounting::Boole
}

impl Default for BenchSettings {
    fn default() -> Self {
        Self {
            inflations: vec![0.0, 0.2, 0.4, 0.6],
            risk_budget: 0.1,
            mc_samples: 20_000,
            seed: 0,
            proposed: true,
            model_margin_m: 0.0,
            risk_accounting: RiskAccounting::Chain,
            candidates: ssdf_plan::CANDIDATES_DEFAULT,
            approach_m: approach_default(),
            direction: PlanDirection::Both,
            candidate_inflation: ssdf_plan::CANDIDATE_INFLATION_DEFAULT,
            certify_exact: false,
            spacing_rad: None,
            trust_region: None,
            risk_weight: None,
            candidate_weight: None,
            chain_normals: None,
            step_gradient: None,
            sensing_sigma: false,
            bound_states: None,
        }
    }
}

impl BenchSettings {
    /// The proposed planner's configuration these bench settings ask for (a network's recorded
    /// accuracy is not checked: the benchmark measures whatever it is given).
    pub fn planner_config(&self) -> PlannerConfig {
        PlannerConfig {
            alg: self.planner_settings(),
            direction: Some(self.direction),
            sigma_source: if self.sensing_sigma { SigmaSource::Sensing } else { SigmaSource::Model },
            candidates: self.candidates,
            approach_m: self.approach_m,
            candidate_inflation: self.candidate_inflation,
            certify: if self.certify_exact { Certify::ExactGeometry } else { Certify::Model },
            seed: self.seed,
            allow_inaccurate_model: true,
            ..PlannerConfig::default()
        }
    }

    /// The Alg. 1 settings these bench settings ask for.
    pub fn planner_settings(&self) -> SafePlanSettings {
        let d = SafePlanSettings::default();
        SafePlanSettings {
            risk_budget: self.risk_budget,
            model_margin_m: self.model_margin_m,
            risk_accounting: self.risk_accounting,
            direction: self.direction,
            waypoint_spacing_rad: self.spacing_rad.unwrap_or(d.waypoint_spacing_rad),
            trust_region: self.trust_region.unwrap_or(d.trust_region),
            risk_weight: self.risk_weight.unwrap_or(d.risk_weight),
            candidate_weight: self.candidate_weight.unwrap_or(d.candidate_weight),
            chain_normals: self.chain_normals.unwrap_or(d.chain_normals),
            step_gradient: self.step_gradient.unwrap_or(d.step_gradient),
            bound_states: self.bound_states.unwrap_or(d.bound_states),
            ..d
        }
    }
}

/// One (problem, method) row.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Row {
    /// Problem name.
    pub problem: String,
    /// `inflated_0`, `inflated_20`, ..., `proposed`.
    pub method: String,
    /// Status string of the planner.
    pub status: String,
    /// Success (a path reaching the goal).
    pub success: bool,
    /// Tip path length (m).
    pub ee_displacement_m: f64,
    /// Joint-space path length (rad).
    pub path_length_rad: f64,
    /// Monte-Carlo risk.
    pub mc_risk: f64,
    /// Its 95 % interval.
    pub mc_ci_lo: f64,
    /// Its 95 % interval.
    pub mc_ci_hi: f64,
    /// Risk bound (proposed).
    pub risk_bound: f64,
    /// Monte-Carlo risk of the candidate (proposed).
    pub initial_risk: f64,
    /// Candidate planning + simplification time (s).
    pub time_candidate_s: f64,
    /// Time in the safe planner (s).
    pub time_safe_s: f64,
    /// Total planning time (s).
    pub time_total_s: f64,
    /// Seed: the planner's RRT-Connect seed (for the proposed method the kept candidate's,
    /// seed + k after k failed attempts with `--candidates`); Monte-Carlo uses the benchmark
    /// seed.
    pub seed: u64,
    /// Proposed: distance of the path's final tip position from the goal pose (m); NaN for the
    /// baselines (their paths end at the goal configuration).
    pub goal_error_m: f64,
    /// Proposed: tip travel of the straight approach that ends its candidate (m); NaN when the
    /// candidate goes straight to the goal, and for the baselines.
    #[serde(default = "nan")]
    pub approach_m: f64,
    /// Proposed: the kept Alg. 1 run started from the goal (`PlanDirection`); false for the
    /// baselines.
    #[serde(default)]
    pub reversed: bool,
    /// Proposed: the sphere inflation its candidates were planned with (the asked one, or less
    /// where the start or goal touches the inflated spheres, see `ssdf_plan::candidate_world`);
    /// the baselines: their own inflation.
    #[serde(default)]
    pub candidate_inflation: f64,
    /// Proposed: Monte-Carlo collision probability of the goal configuration alone (the same
    /// samples and seed as the paths'); above Δ, no path ending at that configuration is within
    /// Δ (a path reaching the goal pose in another arm configuration may be). NaN for the
    /// baselines.
    #[serde(default = "nan")]
    pub goal_risk: f64,
    /// Proposed, not solved: why the kept run of Alg. 1 stopped (`budget_spent`,
    /// `step_infeasible`, `retries_exhausted`, `start_unreachable`, `step_limit`,
    /// `ssdf_plan::SafePlanFailure`); empty otherwise.
    #[serde(default)]
    pub failure: String,
    /// Proposed: candidates tried; 0 for the baselines.
    #[serde(default)]
    pub attempts: usize,
    /// Waypoints of the returned path (proposed: Alg. 1's, start and goal included; the
    /// baselines: the simplified RRT-Connect path's vertices); 0 without a path.
    #[serde(default)]
    pub waypoints: usize,
    /// Proposed: CCIK steps (Prob. 2) solved by the kept run of Alg. 1; 0 for the baselines.
    #[serde(default)]
    pub ccik_steps: usize,
    /// Proposed: median time of those steps (s); NaN for the baselines. (Last CSV column.)
    #[serde(default = "nan")]
    pub ccik_step_median_s: f64,
}

fn nan() -> f64 {
    f64::NAN
}

fn snake<T: Serialize>(v: &T) -> String {
    serde_json::to_value(v).ok().and_then(|x| x.as_str().map(str::to_string)).unwrap_or_default()
}

/// Nearest-rank percentile: the ⌈p·n⌉-th smallest value (p in (0, 1]; NaN for no values).
pub fn percentile(values: &[f64], p: f64) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let rank = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[rank - 1]
}

/// The tip's path length (m) along `path` at the collision checker's resolution.
pub fn ee_displacement(robot: &RobotModel, path: &[Vec<f64>]) -> f64 {
    let Some(tip) = robot.tip_link() else { return f64::NAN };
    let mut poses = robot.new_poses();
    let mut prev: Option<Point3<f64>> = None;
    let mut total = 0.0;
    for q in path_states(path) {
        robot.fk_unchecked(&q, &mut poses);
        let p = Point3::from(poses.world_from_link(tip).translation.vector);
        if let Some(pp) = prev {
            total += (p - pp).norm();
        }
        prev = Some(p);
    }
    total
}

/// Runs every method on one problem: the inflated baselines (`s.inflations`) and, with
/// `planner` (its configuration from [`BenchSettings::planner_config`]), the proposed planner.
/// `Err`: the planner refused the problem or its distance model failed.
pub fn run_problem(
    robot: &RobotModel,
    planner: Option<&SafePlanner>,
    p: &Problem,
    s: &BenchSettings,
) -> Result<Vec<Row>, BenchError> {
    let spheres = p.sphere_list();
    let sigma = p.sensing.sigma_m();
    let mc = RiskSettings { samples: s.mc_samples, seed: s.seed, ..Default::default() };
    let mut rows = Vec::new();
    let mut candidate0: Option<(Vec<Vec<f64>>, f64)> = None;
    let mut t_cand = 0.0;
    for &inf in &s.inflations {
        let t0 = Instant::now();
        let world = CollisionWorld::new(&p.noise_free, &spheres, inf);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(s.seed);
        let out = rrt_connect(robot, &world, &p.start, &p.goal, &RrtSettings::default(), &mut rng);
        let t = t0.elapsed().as_secs_f64();
        let ok = out.status == RrtStatus::Solved;
        let est = ok.then(|| mc_risk(robot, &p.noise_free, &spheres, sigma, &out.path, &mc));
        if inf == 0.0 {
            t_cand = t;
            if ok {
                candidate0 = Some((out.path.clone(), est.as_ref().map(|e| e.risk).unwrap_or(f64::NAN)));
            }
        }
        rows.push(Row {
            problem: p.name.clone(),
            method: format!("inflated_{}", (inf * 100.0).round() as i64),
            status: snake(&out.status),
            success: ok,
            ee_displacement_m: if ok { ee_displacement(robot, &out.path) } else { f64::NAN },
            path_length_rad: if ok { path_length(&out.path) } else { f64::NAN },
            mc_risk: est.as_ref().map(|e| e.risk).unwrap_or(f64::NAN),
            mc_ci_lo: est.as_ref().map(|e| e.ci95[0]).unwrap_or(f64::NAN),
            mc_ci_hi: est.as_ref().map(|e| e.ci95[1]).unwrap_or(f64::NAN),
            risk_bound: f64::NAN,
            initial_risk: f64::NAN,
            time_candidate_s: t,
            time_safe_s: 0.0,
            time_total_s: t,
            seed: s.seed,
            goal_error_m: f64::NAN,
            approach_m: f64::NAN,
            reversed: false,
            candidate_inflation: inf,
            goal_risk: f64::NAN,
            failure: String::new(),
            attempts: 0,
            waypoints: if ok { out.path.len() } else { 0 },
            ccik_steps: 0,
            ccik_step_median_s: f64::NAN,
        });
    }
    if let (true, Some(planner)) = (s.proposed, planner) {
        let mut row = Row {
            problem: p.name.clone(),
            method: "proposed".into(),
            status: "no_candidate".into(),
            success: false,
            ee_displacement_m: f64::NAN,
            path_length_rad: f64::NAN,
            mc_risk: f64::NAN,
            mc_ci_lo: f64::NAN,
            mc_ci_hi: f64::NAN,
            risk_bound: f64::NAN,
            initial_risk: f64::NAN,
            time_candidate_s: t_cand,
            time_safe_s: 0.0,
            time_total_s: t_cand,
            seed: s.seed,
            goal_error_m: f64::NAN,
            approach_m: f64::NAN,
            reversed: false,
            candidate_inflation: f64::NAN,
            goal_risk: mc_risk(robot, &p.noise_free, &spheres, sigma, std::slice::from_ref(&p.goal), &mc).risk,
            failure: String::new(),
            attempts: 0,
            waypoints: 0,
            ccik_steps: 0,
            ccik_step_median_s: f64::NAN,
        };
        // The 0 % baseline's path is the straight candidate (same seed, same world): the planner
        // uses it where its candidate world's inflation comes out 0 and no approach is built.
        let first = candidate0.as_ref().map(|(c, _)| &c[..]);
        let rep = planner.plan_from(p, first).map_err(|source| BenchError::Plan { problem: p.name.clone(), source })?;
        let reused = first.is_some_and(|f| rep.candidate == f);
        let time = |k: &str| rep.timings_s.get(k).copied().unwrap_or(0.0);
        row.candidate_inflation = rep.inflation;
        // The 0 % run's time counts only where its path is the candidate used.
        row.time_candidate_s = time("candidate_plan") + if reused { t_cand } else { 0.0 };
        // Wall clock: two attempts run at a time, so the phases' sums may exceed it.
        row.time_total_s = time("total") + if reused { t_cand } else { 0.0 };
        if rep.attempts.is_none() {
            // No candidate: RRT-Connect found none.
            rows.push(row);
            return Ok(rows);
        }
        row.initial_risk = match (&candidate0, reused) {
            (Some((_, init)), true) => *init,
            _ => mc_risk(robot, &p.noise_free, &spheres, sigma, &rep.candidate, &mc).risk,
        };
        row.success = rep.solved();
        row.status = rep.status.clone();
        row.risk_bound = rep.risk_bound.unwrap_or(f64::NAN);
        row.goal_error_m = rep.final_position_error_m.unwrap_or(f64::NAN);
        row.approach_m = rep.approach_m.unwrap_or(f64::NAN);
        row.reversed = rep.reversed.unwrap_or(false);
        row.seed = rep.seed;
        row.failure = rep.failure.clone().unwrap_or_default();
        row.attempts = rep.attempts.unwrap_or(0);
        row.waypoints = rep.waypoints.len();
        row.ccik_steps = rep.ccik_steps.unwrap_or(0);
        row.ccik_step_median_s = rep.ccik_median_s.unwrap_or(f64::NAN);
        row.time_safe_s = time("safe_plan");
        if rep.waypoints.len() >= 2 {
            let est = mc_risk(robot, &p.noise_free, &spheres, sigma, &rep.waypoints, &mc);
            row.mc_risk = est.risk;
            row.mc_ci_lo = est.ci95[0];
            row.mc_ci_hi = est.ci95[1];
            row.ee_displacement_m = ee_displacement(robot, &rep.waypoints);
            row.path_length_rad = rep.path_length_rad;
        }
        rows.push(row);
    }
    Ok(rows)
}

fn mean_sd(v: &[f64]) -> (f64, f64, usize) {
    let x: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if x.is_empty() {
        return (f64::NAN, f64::NAN, 0);
    }
    let m = x.iter().sum::<f64>() / x.len() as f64;
    let sd = (x.iter().map(|a| (a - m).powi(2)).sum::<f64>() / x.len() as f64).sqrt();
    (m, sd, x.len())
}

/// The paper's Table I (mean ± sd): EE displacement, path length, path risk, planning time.
pub const PAPER_TABLE: [(&str, &str); 5] = [
    ("inflated_0", "2.32 ± 0.82 | 7.91 ± 2.53 | 0.60 ± 0.33 | 3.51 ± 10.42"),
    ("inflated_20", "2.39 ± 0.76 | 8.34 ± 2.74 | 0.48 ± 0.29 | 3.61 ± 9.55"),
    ("inflated_40", "2.33 ± 0.79 | 8.27 ± 2.86 | 0.42 ± 0.26 | 5.85 ± 13.73"),
    ("inflated_60", "2.38 ± 0.85 | 8.57 ± 3.18 | 0.28 ± 0.25 | 5.69 ± 12.95"),
    ("proposed", "2.16 ± 0.60 | 6.93 ± 2.26 | 0.01 ± 0.02 | 150.63 ± 55.38"),
];

/// Writes raw.csv, summary.md, risk_cdf.png and calibration.png into `dir`; `risk_budget` is
/// the proposed planner's Δ (for the summary's goal-risk line).
pub fn write_outputs(dir: &Path, rows: &[Row], header: &str, risk_budget: f64) -> Result<(), BenchError> {
    let werr = |p: &Path, e: String| BenchError::Write { path: p.display().to_string(), message: e };
    let mut csv = String::from("problem,method,status,success,ee_displacement_m,path_length_rad,mc_risk,mc_ci_lo,mc_ci_hi,risk_bound,initial_risk,time_candidate_s,time_safe_s,time_total_s,seed,goal_error_m,approach_m,reversed,candidate_inflation,goal_risk,failure,attempts,waypoints,ccik_steps,ccik_step_median_s\n");
    for r in rows {
        let _ = writeln!(
            csv,
            "{},{},{},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{},{:.6},{:.6},{},{:.6},{:.6},{},{},{},{},{:.6}",
            r.problem,
            r.method,
            r.status,
            r.success,
            r.ee_displacement_m,
            r.path_length_rad,
            r.mc_risk,
            r.mc_ci_lo,
            r.mc_ci_hi,
            r.risk_bound,
            r.initial_risk,
            r.time_candidate_s,
            r.time_safe_s,
            r.time_total_s,
            r.seed,
            r.goal_error_m,
            r.approach_m,
            r.reversed,
            r.candidate_inflation,
            r.goal_risk,
            r.failure,
            r.attempts,
            r.waypoints,
            r.ccik_steps,
            r.ccik_step_median_s
        );
    }
    let p = dir.join("raw.csv");
    std::fs::write(&p, csv).map_err(|e| werr(&p, e.to_string()))?;
    let mut methods: Vec<String> = Vec::new();
    for r in rows {
        if !methods.contains(&r.method) {
            methods.push(r.method.clone());
        }
    }
    let mut md = format!(
        "# Benchmark summary\n\n{header}\n\nMean ± sd over solved problems (success = a path reaching the goal).\n\n"
    );
    md.push_str("| method | success | EE disp. (m) | path length (rad) | MC path risk | planning time (s) | paper: EE disp. \\| length \\| risk \\| time |\n|---|---|---|---|---|---|---|\n");
    for m in &methods {
        let rs: Vec<&Row> = rows.iter().filter(|r| &r.method == m).collect();
        let ok: Vec<&&Row> = rs.iter().filter(|r| r.success).collect();
        let f = |g: &dyn Fn(&Row) -> f64| {
            let (a, b, _) = mean_sd(&ok.iter().map(|r| g(r)).collect::<Vec<_>>());
            format!("{a:.2} ± {b:.2}")
        };
        let paper = PAPER_TABLE.iter().find(|(k, _)| k == m).map(|(_, v)| *v).unwrap_or("—");
        let _ = writeln!(
            md,
            "| {m} | {}/{} | {} | {} | {} | {} | {paper} |",
            ok.len(),
            rs.len(),
            f(&|r| r.ee_displacement_m),
            f(&|r| r.path_length_rad),
            f(&|r| r.mc_risk),
            f(&|r| r.time_total_s)
        );
    }
    let prop: Vec<&Row> = rows.iter().filter(|r| r.method == "proposed").collect();
    if !prop.is_empty() {
        let statuses: Vec<String> = prop.iter().map(|r| r.status.clone()).collect();
        let mut counts: Vec<(String, usize)> = Vec::new();
        for st in statuses {
            match counts.iter_mut().find(|(k, _)| *k == st) {
                Some(c) => c.1 += 1,
                None => counts.push((st, 1)),
            }
        }
        let _ = writeln!(
            md,
            "\nProposed planner statuses: {}.",
            counts.iter().map(|(k, v)| format!("{k} {v}")).collect::<Vec<_>>().join(", ")
        );
        let times: Vec<f64> = prop.iter().map(|r| r.time_total_s).collect();
        let safe: Vec<f64> = prop.iter().map(|r| r.time_safe_s).collect();
        let _ = writeln!(
            md,
            "Proposed planning time per problem (all {} runs, solved or not; nearest-rank percentiles): total median {:.2} s, p95 {:.2} s, max {:.2} s; Alg. 1 alone median {:.2} s, p95 {:.2} s.",
            prop.len(),
            percentile(&times, 0.5),
            percentile(&times, 0.95),
            percentile(&times, 1.0),
            percentile(&safe, 0.5),
            percentile(&safe, 0.95)
        );
        let run_medians: Vec<f64> = prop.iter().map(|r| r.ccik_step_median_s).filter(|v| v.is_finite()).collect();
        if !run_medians.is_empty() {
            let steps: Vec<f64> = prop.iter().filter(|r| r.ccik_steps > 0).map(|r| r.ccik_steps as f64).collect();
            let wp = |solved_only: bool| -> Vec<f64> {
                prop.iter()
                    .filter(|r| r.waypoints > 0 && (r.success || !solved_only))
                    .map(|r| r.waypoints as f64)
                    .collect()
            };
            let _ = writeln!(
                md,
                "CCIK steps (Prob. 2) of the kept runs: {} in all, median {} per run; step time median {:.2} ms (the median of the {} runs' own medians; from {:.2} to {:.2} ms). Waypoints per returned path: median {} (solved: {}).",
                steps.iter().sum::<f64>(),
                percentile(&steps, 0.5),
                1e3 * percentile(&run_medians, 0.5),
                run_medians.len(),
                1e3 * percentile(&run_medians, 0.0),
                1e3 * percentile(&run_medians, 1.0),
                percentile(&wp(false), 0.5),
                percentile(&wp(true), 0.5)
            );
        }
        let within = prop.iter().filter(|r| r.success && r.mc_ci_lo <= r.risk_bound).count();
        let solved = prop.iter().filter(|r| r.success).count();
        let _ = writeln!(md, "MC risk ≤ bound (within the 95 % interval) on {within} of {solved} solved problems.");
        let approached: Vec<f64> = prop.iter().map(|r| r.approach_m).filter(|a| a.is_finite()).collect();
        if !approached.is_empty() {
            let (mean, _, _) = mean_sd(&approached);
            let _ = writeln!(
                md,
                "Candidates ending with the straight approach: {} of {} (mean tip travel {mean:.3} m; solved among them: {}).",
                approached.len(),
                prop.len(),
                prop.iter().filter(|r| r.approach_m.is_finite() && r.success).count()
            );
        }
        let goals: Vec<f64> = prop.iter().map(|r| r.goal_risk).filter(|g| g.is_finite()).collect();
        if !goals.is_empty() {
            let _ = writeln!(
                md,
                "Goal configurations whose own Monte-Carlo risk is within the budget Δ = {risk_budget}: {} of {} (a path ending at the goal configuration cannot solve the others within Δ; one reaching the goal pose in another arm configuration may); median goal risk {:.4}.",
                goals.iter().filter(|&&g| g <= risk_budget).count(),
                goals.len(),
                percentile(&goals, 0.5)
            );
        }
        // Inflation the candidates were planned with (less than asked where an endpoint
        // touches the inflated spheres).
        let mut used: Vec<(f64, usize)> = Vec::new();
        for r in prop.iter().filter(|r| r.candidate_inflation.is_finite()) {
            match used.iter_mut().find(|(v, _)| *v == r.candidate_inflation) {
                Some(e) => e.1 += 1,
                None => used.push((r.candidate_inflation, 1)),
            }
        }
        used.sort_by(|a, b| b.0.total_cmp(&a.0));
        if !used.is_empty() {
            let _ = writeln!(
                md,
                "Candidate sphere inflation used: {} (less than asked where the start or goal touches the inflated spheres).",
                used.iter().map(|(v, n)| format!("{v} on {n}")).collect::<Vec<_>>().join(", ")
            );
        }
        let reversed = prop.iter().filter(|r| r.reversed).count();
        let _ = writeln!(
            md,
            "Kept runs planned from the goal back: {reversed} of {} (solved among them: {}).",
            prop.len(),
            prop.iter().filter(|r| r.reversed && r.success).count()
        );
        // Unsolved runs still return the path up to where they stopped: how far, and how safe.
        let partial: Vec<&&Row> = prop.iter().filter(|r| !r.success && r.mc_risk.is_finite()).collect();
        if !partial.is_empty() {
            let med = |mut v: Vec<f64>| {
                v.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
                v[v.len() / 2]
            };
            let within = partial.iter().filter(|r| r.mc_ci_lo <= r.risk_bound).count();
            let _ = writeln!(
                md,
                "Unsolved proposed runs ({}): median distance left to the goal {:.3} m; their partial paths' MC risk {:.4} (median), ≤ bound (within the 95 % interval) on {within} of {}.",
                partial.len(),
                med(partial.iter().map(|r| r.goal_error_m).collect()),
                med(partial.iter().map(|r| r.mc_risk).collect()),
                partial.len()
            );
        }
        // Why the unsolved runs of Alg. 1 stopped (raw.csv `failure`), most frequent first; runs
        // without a candidate have no reason (their status says it).
        let mut reasons: Vec<(String, usize)> = Vec::new();
        for r in prop.iter().filter(|r| !r.success && !r.failure.is_empty()) {
            match reasons.iter_mut().find(|(g, _)| *g == r.failure) {
                Some((_, c)) => *c += 1,
                None => reasons.push((r.failure.clone(), 1)),
            }
        }
        if !reasons.is_empty() {
            reasons.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
            let list: Vec<String> = reasons.iter().map(|(f, c)| format!("{f} {c}")).collect();
            let _ = writeln!(md, "Unsolved runs of Alg. 1 stopped for: {}.", list.join(", "));
        }
    }
    let p = dir.join("summary.md");
    std::fs::write(&p, md).map_err(|e| werr(&p, e.to_string()))?;
    // The figures' palette: the proposed planner green, the baselines shades of the unaware red.
    let baseline_shades = [palette::UNAWARE, (150, 25, 30), (250, 120, 110), (90, 10, 15)];
    let mut cdf = Vec::new();
    let mut baselines = 0;
    for m in &methods {
        let mut v: Vec<f64> = rows.iter().filter(|r| &r.method == m && r.success).map(|r| r.mc_risk).collect();
        v.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
        let n = rows.iter().filter(|r| &r.method == m).count().max(1) as f64;
        let mut pts = vec![(0.0, 0.0)];
        for (k, x) in v.iter().enumerate() {
            pts.push((*x, k as f64 / n));
            pts.push((*x, (k + 1) as f64 / n));
        }
        pts.push((1.0, v.len() as f64 / n));
        let color = if m == "proposed" {
            palette::PROPOSED
        } else {
            baselines += 1;
            baseline_shades[(baselines - 1) % baseline_shades.len()]
        };
        cdf.push(Series { label: m.clone(), points: pts, color, dashed: false });
    }
    let p = dir.join("risk_cdf.png");
    plot_panels(
        &p,
        &[Panel {
            title: "empirical CDF of Monte-Carlo path risk (unsolved count as missing mass)".into(),
            x_label: "path risk".into(),
            y_label: "fraction of problems".into(),
            series: cdf,
        }],
        1,
        900,
        600,
    )
    .map_err(|e| werr(&p, e.to_string()))?;
    let cal: Vec<(f64, f64)> = prop
        .iter()
        .filter(|r| r.risk_bound.is_finite() && r.mc_risk.is_finite())
        .map(|r| (r.risk_bound, r.mc_risk))
        .collect();
    let maxv = cal.iter().map(|(a, b)| a.max(*b)).fold(0.1f64, f64::max);
    let p = dir.join("calibration.png");
    plot_panels(
        &p,
        &[Panel {
            title: "proposed: risk bound vs Monte-Carlo risk".into(),
            x_label: "risk bound".into(),
            y_label: "Monte-Carlo risk".into(),
            series: vec![
                Series {
                    label: "y = x".into(),
                    points: vec![(0.0, 0.0), (maxv, maxv)],
                    color: (120, 120, 120),
                    dashed: false,
                },
                Series {
                    label: "one problem's (bound, Monte-Carlo risk)".into(),
                    points: if cal.is_empty() { vec![(0.0, 0.0)] } else { cal },
                    color: palette::BOUND,
                    dashed: true,
                },
            ],
        }],
        1,
        700,
        600,
    )
    .map_err(|e| werr(&p, e.to_string()))?;
    Ok(())
}
