//! The planner's one entry point: [`SafePlanner::new`] checks the robot, the distance source and
//! the [`PlannerConfig`]; [`SafePlanner::plan`] plans one [`Problem`] and returns its
//! [`PlanReport`] (the serde form is the path file `ssdf plan --out` writes).
//!
//! ```no_run
//! use ssdf_plan::{DistanceSource, PlannerConfig, SafePlanner};
//! let problem = ssdf_scene::Problem::read(std::path::Path::new("problem.json"))?;
//! let robot = problem.robot.load()?;
//! let model = ssdf_model::NeuralSdf::load(&ssdf_model::shipped_model_dir())?;
//! let planner = SafePlanner::new(robot, DistanceSource::Network(Box::new(model)), PlannerConfig::default())?;
//! let report = planner.plan(&problem)?;
//! println!("{}: bound {:?}, {} waypoints", report.status, report.risk_bound, report.waypoints.len());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::collections::BTreeMap;
use std::time::Instant;

use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use ssdf_model::{DistanceModel, NeuralSdf};
use ssdf_robot::RobotModel;

use ssdf_scene::{CollisionWorld, Problem};

use crate::hierarchical::{
    candidate_world, plan_safe_candidates, CandidateOptions, PairSigma, PlanDirection, PlanScene, SafePlanProblem,
    SafePlanSettings, SafePlanStatus, CANDIDATE_INFLATION_DEFAULT,
};
use crate::{path_length, rrt_connect, ApproachSettings, PlanError, RrtSettings, WholeRobotModel};

/// Where the planner's stochastic distances come from.
pub enum DistanceSource {
    /// A trained stochastic SDF (`models/fetch`, either architecture): checked against the
    /// robot on [`SafePlanner::new`] and against each problem's sensing σ on
    /// [`SafePlanner::plan`].
    Network(Box<NeuralSdf>),
    /// The robot's exact geometry with each problem's sensing σ, one term per collision shape
    /// (`--model oracle`: isolates the planner from a network's errors).
    ExactGeometry,
    /// Any other model behind the [`DistanceModel`] seam (its links must be robot links, its
    /// joints the planning group's). Its errors end the plan with [`PlanError::Model`].
    Custom(Box<dyn DistanceModel + Send>),
}

/// Which planner [`SafePlanner::plan`] runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlanMethod {
    /// An RRT-Connect candidate, then the chance-constrained hierarchical planner (Alg. 1).
    #[default]
    Proposed,
    /// The baseline: RRT-Connect among the sensed spheres with radii × (1 + `inflation`).
    Inflated,
}

/// What settles the proposed planner's risk bound.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Certify {
    /// The distance source both chooses the steps and bounds their risk (the paper).
    #[default]
    Model,
    /// The source chooses the steps; the robot's exact geometry with the problem's σ bounds
    /// every waypoint (the budgeted and reported bound). The same as `Model` for
    /// [`DistanceSource::ExactGeometry`].
    ExactGeometry,
}

/// Which σ every (link, sphere) pair's tail uses, in the steps and in the bound.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SigmaSource {
    /// The stochastic SDF's σ head (the paper).
    #[default]
    Model,
    /// The problem's sensing σ, with the model's μ.
    Sensing,
}

/// Everything [`SafePlanner`] is configured by. `Default` is the measured default of `ssdf
/// plan` and `ssdf bench` (`docs/RESULTS.md`); [`PlannerConfig::paper`] is the paper's setup.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PlannerConfig {
    /// The planner to run.
    pub method: PlanMethod,
    /// [`PlanMethod::Inflated`]: sphere radius inflation (0.2 = +20 %). Default 0.
    pub inflation: f64,
    /// Settings of each run of Alg. 1 (`risk_budget` is Δ). Its `direction` and `pair_sigma`
    /// are set from [`Self::direction`] and [`Self::sigma_source`] for each problem.
    pub alg: SafePlanSettings,
    /// Which end of each candidate Alg. 1 starts from; `None` (default) = from the goal back
    /// ([`PlanDirection::Reverse`]) with a network, both ends with the exact geometry.
    pub direction: Option<PlanDirection>,
    /// Which σ the pairs' tails use. Default [`SigmaSource::Model`].
    pub sigma_source: SigmaSource,
    /// Alg. 1 attempts, until one is solved: attempt k plans a fresh RRT-Connect candidate
    /// (seed + k) ending with the approach at 1, 1.5, 0.6 × [`Self::approach_m`] (repeating),
    /// with the risk weight × 1, 3 (alternating). Default 6.
    pub candidates: usize,
    /// The candidate ends with a straight approach of this length along the tip's approach
    /// axis in the goal's orientation (m; 0 = RRT-Connect straight to the goal, the paper).
    /// Default 0.2.
    pub approach_m: f64,
    /// Sphere radius inflation of the world the candidates are planned in (0.4 = radii × 1.4,
    /// the default; 0 = the paper). The risk always uses the sensed radii.
    pub candidate_inflation: f64,
    /// The tool link Alg. 1 tracks and the approach ends at; `None` (default) = the problem's
    /// `goal_pose.link`, else the robot's tip link.
    pub tool_link: Option<String>,
    /// The approach direction in the tool link's frame; `None` (default) = the problem's
    /// `goal_pose.approach_axis`, else the robot's ([`RobotModel::approach_axis_in_tip`]: +x for
    /// the built-in Fetch, +z for a URDF robot).
    pub approach_axis: Option<[f64; 3]>,
    /// What settles the bound. Default [`Certify::Model`].
    pub certify: Certify,
    /// RRT-Connect's settings (the candidates and the inflated baseline).
    pub rrt: RrtSettings,
    /// Seed of RRT-Connect (attempt k uses seed + k). Default 0.
    pub seed: u64,
    /// Plan with a network whose recorded validation error of μ is above
    /// [`ssdf_model::MAX_PLANNING_VAL_MAE_M`] or that records no trained epoch (refused by
    /// default: its bound would mean little).
    pub allow_inaccurate_model: bool,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            method: PlanMethod::Proposed,
            inflation: 0.0,
            alg: SafePlanSettings { risk_accounting: crate::RiskAccounting::Chain, ..SafePlanSettings::default() },
            direction: None,
            sigma_source: SigmaSource::Model,
            candidates: crate::hierarchical::CANDIDATES_DEFAULT,
            approach_m: crate::approach::DEFAULT_DISTANCE_M,
            candidate_inflation: CANDIDATE_INFLATION_DEFAULT,
            tool_link: None,
            approach_axis: None,
            certify: Certify::Model,
            rrt: RrtSettings::default(),
            seed: 0,
            allow_inaccurate_model: false,
        }
    }
}

impl PlannerConfig {
    /// The paper's setup (§IV, §V-B): one candidate straight to the goal among the sensed
    /// spheres as they are, Alg. 1 forward along it tracking the tip pose only, the model's own
    /// ∂μ/∂q, the logistic per-pair bound, the Boole sum over the waypoints.
    pub fn paper() -> Self {
        let d = SafePlanSettings::default();
        Self {
            alg: SafePlanSettings {
                bound: crate::RiskBound::Logistic,
                risk_accounting: crate::RiskAccounting::Boole,
                bound_states: crate::BoundStates::Waypoints,
                step_gradient: crate::StepGradient::Model,
                candidate_weight: 0.0,
                goal_step_m: 0.0,
                ..d
            },
            direction: Some(PlanDirection::Forward),
            candidates: 1,
            approach_m: 0.0,
            candidate_inflation: 0.0,
            ..Self::default()
        }
    }

    /// Checks every field's range ([`PlanError::Settings`] names the field).
    pub fn validate(&self) -> Result<(), PlanError> {
        use crate::error::check;
        self.alg.validate()?;
        let fin = |v: f64, hi: f64| v.is_finite() && (0.0..=hi).contains(&v);
        check(fin(self.inflation, 100.0), "inflation", || format!("must be in [0, 100], got {}", self.inflation))?;
        check(fin(self.candidate_inflation, 100.0), "candidate_inflation", || {
            format!("must be in [0, 100], got {}", self.candidate_inflation)
        })?;
        check(fin(self.approach_m, 2.0), "approach_m", || format!("must be in [0, 2] m, got {}", self.approach_m))?;
        check((1..=1000).contains(&self.candidates), "candidates", || {
            format!("must be in [1, 1000], got {}", self.candidates)
        })?;
        check(self.rrt.range.is_finite() && self.rrt.range > 0.0, "rrt.range", || {
            format!("must be > 0 rad, got {}", self.rrt.range)
        })?;
        if let Some(a) = self.approach_axis {
            check(ssdf_robot::unit_axis(a).is_some(), "approach_axis", || {
                format!("{a:?} must be a non-zero finite vector")
            })?;
        }
        check(self.rrt.time_limit_s.is_finite() && self.rrt.time_limit_s > 0.0, "rrt.time_limit_s", || {
            format!("must be > 0 s, got {}", self.rrt.time_limit_s)
        })
    }
}

/// The result of one plan; its serde form is the path file (a stable contract: fields are only
/// added). Optional fields are `null` for the inflated baseline.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct PlanReport {
    /// Planning-group joint names.
    pub joint_names: Vec<String>,
    /// The returned path, start first (planning-group order, rad or m).
    pub waypoints: Vec<Vec<f64>>,
    /// Proposed: the path's risk bound.
    pub risk_bound: Option<f64>,
    /// Proposed: each waypoint's share of the bound (empty for the baseline).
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
    /// `proposed` or `inflated`.
    pub method: String,
    /// Sphere inflation used: the baseline's, or the one the proposed method's candidates were
    /// planned with (the asked one, or less where the start or goal touches the inflated spheres).
    pub inflation: f64,
    /// RRT-Connect seed of the kept candidate (seed + k after k failed attempts).
    pub seed: u64,
    /// Proposed: final tip position error (m).
    pub final_position_error_m: Option<f64>,
    /// Proposed: final tip orientation error (rad).
    pub final_orientation_error_rad: Option<f64>,
    /// Joint-space path length (rad).
    pub path_length_rad: f64,
    /// Proposed: median CCIK step time (s).
    pub ccik_median_s: Option<f64>,
    /// Proposed: tip travel (m) of the straight approach that ends the candidate, null when the
    /// candidate goes straight to the goal.
    pub approach_m: Option<f64>,
    /// Proposed: whether the kept run of Alg. 1 started from the goal. A solved path always
    /// runs start → goal; an unsolved reversed one ends at the goal configuration and does not
    /// begin at the start (its final errors are then its first waypoint's from the start's tip
    /// pose).
    pub reversed: Option<bool>,
    /// Proposed: what settled the bound: `model` or `exact_geometry`.
    pub risk_certified_by: Option<String>,
    /// Proposed: where the chain bound's normals came from (`geometry` or `model`).
    #[serde(default)]
    pub chain_normals: Option<String>,
    /// Proposed: how the CCIK steps' ∂μ/∂q were taken (`geometry`, `rigid` or `model`).
    #[serde(default)]
    pub step_gradient: Option<String>,
    /// Proposed: which σ the pairs' tails used (`model` or `sensing`).
    #[serde(default)]
    pub sigma_source: Option<String>,
    /// Proposed, not solved: why the kept run of Alg. 1 stopped (`budget_spent`,
    /// `step_infeasible`, `retries_exhausted`, `start_unreachable`, `step_limit`), or why
    /// nothing was planned (`start_above_budget`, `goal_above_budget`: that endpoint's own bound
    /// exceeds Δ); null otherwise.
    #[serde(default)]
    pub failure: Option<String>,
    /// Proposed: candidates tried.
    #[serde(default)]
    pub attempts: Option<usize>,
    /// Proposed: why each failed attempt stopped, in order (the values of `failure`).
    #[serde(default)]
    pub attempt_failures: Vec<String>,
    /// Proposed: which states the bound covers: `checked` (every state `ssdf risk` checks) or
    /// `waypoints` (the waypoints only: approximate).
    #[serde(default)]
    pub bound_states: Option<String>,
    /// Proposed: the distance model planned with: its folder (set by the caller), `oracle`
    /// (the exact geometry) or `custom`.
    #[serde(default)]
    pub model: Option<String>,
    /// Proposed, a network: FNV-1a 64 of its `model.safetensors` (set by the caller).
    #[serde(default)]
    pub model_weights_fnv64: Option<String>,
    /// Proposed: the start configuration's own bound, every link.
    #[serde(default)]
    pub start_bound: Option<f64>,
    /// Proposed: the goal configuration's own bound.
    #[serde(default)]
    pub goal_bound: Option<f64>,
    /// Proposed: CCIK steps (Prob. 2) solved by the kept run of Alg. 1.
    #[serde(default)]
    pub ccik_steps: Option<usize>,
    /// Proposed: the tool link tracked and approached with.
    #[serde(default)]
    pub tool_link: Option<String>,
    /// Proposed: the approach direction in the tool link's frame (unit).
    #[serde(default)]
    pub approach_axis: Option<[f64; 3]>,
}

impl PlanReport {
    /// Whether the plan reached the goal within its budget (the baseline: found a path).
    pub fn solved(&self) -> bool {
        self.status == "solved"
    }
}

/// The resolved distance source.
enum Source {
    Network(Box<NeuralSdf>),
    Exact,
    Custom(Box<dyn DistanceModel + Send>),
}

/// The chance-constrained hierarchical planner (Alg. 1 with its candidates), or the inflated
/// baseline, for one robot and one distance source.
pub struct SafePlanner {
    robot: RobotModel,
    source: Source,
    config: PlannerConfig,
}

fn snake<T: Serialize>(v: &T) -> String {
    serde_json::to_value(v).ok().and_then(|x| x.as_str().map(str::to_string)).unwrap_or_default()
}

impl SafePlanner {
    /// Checks `config` and attaches `source` to `robot` (a network must have been trained for
    /// this robot's geometry and joints; see [`NeuralSdf::for_robot`]).
    pub fn new(robot: RobotModel, source: DistanceSource, config: PlannerConfig) -> Result<Self, PlanError> {
        config.validate()?;
        let source = match source {
            DistanceSource::Network(m) => {
                let model_robot = m.robot_with_model_links(&robot)?;
                let m = m.for_robot(&model_robot)?;
                if !config.allow_inaccurate_model {
                    m.check_accuracy(ssdf_model::MAX_PLANNING_VAL_MAE_M)?;
                }
                Source::Network(Box::new(m))
            }
            DistanceSource::ExactGeometry => Source::Exact,
            DistanceSource::Custom(m) => {
                if m.dof() != robot.dof() {
                    return Err(PlanError::Model(format!(
                        "the custom model takes {} joints, the robot's planning group has {}",
                        m.dof(),
                        robot.dof()
                    )));
                }
                if let Some(n) = m.link_names().iter().find(|n| robot.link_index(n).is_err()) {
                    return Err(PlanError::Model(format!("the custom model's link '{n}' is not a robot link")));
                }
                Source::Custom(m)
            }
        };
        Ok(Self { robot, source, config })
    }

    /// The robot planned for.
    pub fn robot(&self) -> &RobotModel {
        &self.robot
    }

    /// The configuration planned with.
    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }

    /// Whether the distance source is the exact geometry.
    pub fn is_exact_geometry(&self) -> bool {
        matches!(self.source, Source::Exact)
    }

    /// The Alg. 1 settings for a problem sensed with σ = `sigma_m` (direction and pair σ
    /// resolved).
    pub fn alg_settings(&self, sigma_m: f64) -> SafePlanSettings {
        let c = &self.config;
        let auto = if self.is_exact_geometry() { PlanDirection::Both } else { PlanDirection::Reverse };
        SafePlanSettings {
            direction: c.direction.unwrap_or(auto),
            pair_sigma: match c.sigma_source {
                SigmaSource::Model => PairSigma::Model,
                SigmaSource::Sensing => PairSigma::Sensing { sigma_m },
            },
            ..c.alg.clone()
        }
    }

    /// Plans `problem` (its robot must be this planner's: the same planning group).
    pub fn plan(&self, problem: &Problem) -> Result<PlanReport, PlanError> {
        self.plan_from(problem, None)
    }

    /// [`Self::plan`], with a first candidate already planned from the start to the goal
    /// configuration among the sensed spheres as they are (RRT-Connect with the config's seed):
    /// used as attempt 0's candidate where the candidate world's inflation comes out 0 and no
    /// approach is built (`ssdf bench` reuses its 0 % baseline this way).
    pub fn plan_from(&self, p: &Problem, first: Option<&[Vec<f64>]>) -> Result<PlanReport, PlanError> {
        let robot = &self.robot;
        p.validate_for(robot, &p.name)?;
        let c = &self.config;
        let t0 = Instant::now();
        let spheres = p.sphere_list();
        let sigma = p.sensing.sigma_m();
        let mut r = PlanReport {
            joint_names: robot.group_joint_names().iter().map(|s| s.to_string()).collect(),
            method: snake(&c.method),
            seed: c.seed,
            ..PlanReport::default()
        };
        if c.method == PlanMethod::Inflated {
            let world = CollisionWorld::new(&p.noise_free, &spheres, c.inflation);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(c.seed);
            let rrt = rrt_connect(robot, &world, &p.start, &p.goal, &c.rrt, &mut rng);
            r.inflation = c.inflation;
            r.timings_s.insert("candidate_plan".into(), rrt.plan_time_s);
            r.timings_s.insert("candidate_simplify".into(), rrt.simplify_time_s);
            r.path_length_rad = path_length(&rrt.path);
            r.waypoints = rrt.path.clone();
            r.candidate = rrt.path;
            r.status = snake(&rrt.status);
            r.timings_s.insert("total".into(), t0.elapsed().as_secs_f64());
            return Ok(r);
        }
        let exact_model;
        let model: &dyn DistanceModel = match &self.source {
            Source::Network(m) => {
                m.check_sigma(sigma)?;
                r.model = None;
                m.as_ref()
            }
            Source::Exact => {
                exact_model = WholeRobotModel::exact_shapes(robot, sigma);
                r.model = Some("oracle".into());
                &exact_model
            }
            Source::Custom(m) => {
                r.model = Some("custom".into());
                m.as_ref()
            }
        };
        // The tool: the config's, else the problem's goal-pose link, else the robot's tip.
        let tip = match (&c.tool_link, &p.goal_pose) {
            (Some(name), _) => Some(robot.link_index(name)?),
            (None, Some(g)) => Some(robot.link_index(&g.link)?),
            (None, None) => robot.tip_link(),
        };
        let Some(tip) = tip else {
            return Err(PlanError::Problem(format!(
                "{}: the robot has no tip link and the problem no goal_pose (name the tool link)",
                p.name
            )));
        };
        // Each source was checked non-zero and finite (config, problem, robot).
        let axis = c
            .approach_axis
            .or_else(|| p.goal_pose.as_ref().and_then(|g| g.approach_axis))
            .and_then(ssdf_robot::unit_axis)
            .unwrap_or_else(|| robot.approach_axis_in_tip());
        r.tool_link = Some(robot.links()[tip].name.clone());
        r.approach_axis = Some(axis);
        let mut poses = robot.new_poses();
        robot.fk(&p.goal, &mut poses)?;
        let goal_pose = *poses.world_from_link(tip);
        let settings = self.alg_settings(sigma);
        settings.validate()?;
        let (world, inflation) =
            candidate_world(robot, &p.noise_free, &spheres, &p.start, &p.goal, c.candidate_inflation);
        r.inflation = inflation;
        let certify_exact = c.certify == Certify::ExactGeometry && !self.is_exact_geometry();
        let certifier = certify_exact.then(|| WholeRobotModel::exact_shapes(robot, sigma));
        r.risk_certified_by =
            Some(if c.certify == Certify::ExactGeometry { "exact_geometry" } else { "model" }.to_string());
        r.chain_normals = Some(snake(&settings.chain_normals));
        r.bound_states = Some(snake(&settings.bound_states));
        r.step_gradient = Some(snake(&settings.step_gradient));
        r.sigma_source = Some(snake(&c.sigma_source));
        let problem = SafePlanProblem {
            scene: PlanScene {
                robot,
                model,
                certifier: certifier.as_ref().map(|m| m as &dyn DistanceModel),
                spheres: &spheres,
                sensing_sigma_m: sigma,
                noise_free: &p.noise_free,
                tip,
                goal_pose: &goal_pose,
            },
            world: &world,
            start: &p.start,
            goal: &p.goal,
        };
        let approach = (c.approach_m > 0.0).then(|| ApproachSettings {
            distance_m: c.approach_m,
            axis_in_tip: axis,
            ..Default::default()
        });
        let options = CandidateOptions {
            first: first.filter(|_| inflation == 0.0),
            seed: c.seed,
            max_attempts: c.candidates,
            rrt: &c.rrt,
            approach: approach.as_ref(),
        };
        let multi = plan_safe_candidates(&problem, &options, &settings);
        if let Some(e) = &multi.outcome.model_error {
            return Err(PlanError::Model(e.clone()));
        }
        r.start_bound = Some(multi.start_bound);
        r.goal_bound = Some(multi.goal_bound);
        r.seed = multi.seed;
        r.timings_s.insert("candidate_plan".into(), multi.extra_candidate_time_s);
        let out = multi.outcome;
        if out.status == SafePlanStatus::NoCandidate {
            // The path-file contract: a failed candidate search reports RRT-Connect's status.
            r.status = snake(&multi.candidate_status);
        } else {
            r.candidate = multi.candidate;
            r.approach_m = multi.approach_m;
            r.reversed = Some(out.reversed);
            let mut t = out.ccik_step_times_s.clone();
            t.sort_by(f64::total_cmp);
            r.ccik_median_s = t.get(t.len() / 2).copied();
            r.ccik_steps = Some(out.steps);
            r.path_length_rad = path_length(&out.path);
            r.waypoints = out.path;
            r.risk_bound = Some(out.risk_bound);
            r.waypoint_risk = out.waypoint_risk;
            r.status = snake(&out.status);
            r.failure = out.failure.as_ref().map(snake);
            r.attempts = Some(multi.attempts);
            r.attempt_failures = multi.attempt_failures.iter().map(snake).collect();
            r.final_position_error_m = Some(out.final_position_error_m);
            r.final_orientation_error_rad = Some(out.final_orientation_error_rad);
            r.timings_s.insert("model".into(), out.model_time_s);
            r.timings_s.insert("ccik".into(), out.ccik_time_s);
            r.timings_s.insert("safe_plan".into(), multi.safe_time_s);
        }
        r.timings_s.insert("total".into(), t0.elapsed().as_secs_f64());
        Ok(r)
    }
}
