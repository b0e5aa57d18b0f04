//! The settings of Alg. 1 ([`SafePlanSettings`]), its option enums and its outcome types.

use super::*;

/// Settings of the hierarchical planner.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct SafePlanSettings {
    /// Path risk budget Δ (the paper: 0.1).
    pub risk_budget: f64,
    /// Candidate path waypoint spacing after densification (rad, joint-space norm).
    pub waypoint_spacing_rad: f64,
    /// Trust region: |Δq_i| ≤ this per step (rad or m).
    pub trust_region: f64,
    /// Q = joint_weight · I.
    pub joint_weight: f64,
    /// D weight of the position slack (per m²).
    pub position_weight: f64,
    /// D weight of the orientation slack (per rad²).
    pub orientation_weight: f64,
    /// h: weight of the step's risk in the objective while following the candidate. Large =
    /// the paper's "minimum risk for each waypoint": the step leaves the candidate's tip pose
    /// (slack δ) rather than spend risk. Default 3000, measured with exact geometry on the
    /// paper set (both directions, 6 attempts): h = 300 / 1000 / 3000 / 10⁴ solved 47 / 47 / 49
    /// / 48 of 50 with mean Monte-Carlo risk 0.024 / 0.020 / 0.016 / 0.013 (at 10⁴ two
    /// paths lag too far behind their candidate to converge). [`plan_safe_candidates`] scales
    /// it per attempt by [`ATTEMPT_RISK_WEIGHT_SCALES`] (× 1, 3, 1, 3, …).
    pub risk_weight: f64,
    /// h after the candidate's end, while the tip is driven onto the goal pose: small, so the
    /// steps converge on the goal (the chance constraint still caps their risk).
    pub goal_risk_weight: f64,
    /// Per-pair risk bound.
    pub bound: RiskBound,
    /// How the waypoints' risks add up to the path bound. Default: the paper's Boole sum;
    /// [`RiskAccounting::Chain`] is tighter (1.8× the Monte-Carlo risk instead of 5–8× with
    /// exact distances, median over the paper set) but only as safe as the distance model near
    /// contact.
    pub risk_accounting: RiskAccounting,
    /// Subtracted from every network distance μ before its tail is taken (m): a margin for the
    /// model's own error near contact, which the paper's bound assumes to be zero. Default 0,
    /// the paper's formulation: the network's σ head already widens the tail where its μ errs
    /// (σ² ≈ σ*² + error², `docs/history.md`); with chain accounting and reverse
    /// planning every solved path of the paper set is within its bound without a margin
    /// (`docs/history.md`).
    pub model_margin_m: f64,
    /// Culling threshold in units of σ_cull.
    pub cull_sigmas: f64,
    /// ∂μ/∂q is computed only for the kept pairs whose tail G((μ − r − model margin)/σ) at
    /// the current waypoint is at least this; the other kept pairs enter the CCIK step as
    /// constants (the new waypoint's fresh evaluation counts them in full, and a
    /// waypoint that breaks the budget is retried). Default 1e-15 (x ≈ 7.9 with the exact
    /// tail: 16 cm at σ = 2 cm, more than one step moves a link). 0 = every kept pair.
    pub jacobian_tail: f64,
    /// Clearance kept from noise-free obstacles and between self-collision pairs (m): the
    /// constraints hold at the waypoints, the margin protects the segments between them.
    pub obstacle_margin_m: f64,
    /// Goal position tolerance of the tip (m).
    pub goal_position_tolerance_m: f64,
    /// Goal orientation tolerance (rad).
    pub goal_orientation_tolerance_rad: f64,
    /// Steps allowed after the candidate's end to reach the goal pose.
    pub max_goal_steps: usize,
    /// Longest tip move one goal step aims for (m): after the candidate's end each step's
    /// target is the goal pose moved toward the tip's current pose so that it lies at most this
    /// far (and [`Self::goal_step_rad`]) away. 0 = aim at the goal pose itself (Alg. 1 as
    /// written).
    pub goal_step_m: f64,
    /// Largest tip rotation one goal step aims for (rad); see [`Self::goal_step_m`].
    pub goal_step_rad: f64,
    /// Which end Alg. 1 starts from ([`PlanDirection`]).
    pub direction: PlanDirection,
    /// w_c: weight (per rad²) of a pull towards the candidate's next configuration while
    /// following it, w_c‖q_j + Δq − q^c_{j+1}‖² added to Prob. 2's objective. 0 = the paper's
    /// tip-pose tracking only, which leaves the arm's redundancy free: the configuration then
    /// drifts from the candidate's. Default 30, measured with exact geometry on the paper set
    /// (both directions, 6 attempts): w_c = 0 / 1 / 10 / 30 / 100 all solved 49 of 50, mean
    /// joint-space path length 14.0 / 11.6 / 10.3 / 9.5 / 9.0 rad, mean Monte-Carlo risk 0.016 /
    /// 0.016 / 0.015 / 0.016 / 0.017; with the shipped network (partial paths, none solved) w_c
    /// = 0 → 30 cut the paths above their bound from 9 to 2 of 50.
    pub candidate_weight: f64,
    /// The longest move of a link that culling assumes for one step (m); `None` = the trust
    /// box's own first-order bound (0.15 rad on all 8 joints at once: up to 0.7 m for the
    /// gripper, so every sphere of a tabletop scene is kept). Culling only chooses which pairs
    /// the step sees and which the network evaluates: a culled pair's tail is still bounded at
    /// its waypoint (its margin minus this reach), every new waypoint is evaluated afresh (a
    /// step that brought a culled pair close pays for it there, and is retried if that breaks
    /// the budget), so the reported bound does not depend on it.
    pub step_reach_m: Option<f64>,
    /// Where the chain bound's unit normals come from (chain accounting only): the correlation
    /// of two events of one sphere ([`crate::chain`]).
    pub chain_normals: ChainNormals,
    /// How each pair's ∂μ/∂q in the CCIK step (Prob. 2's linearised margins) is taken from
    /// the stochastic SDF.
    pub step_gradient: StepGradient,
    /// Which σ each (link, sphere) pair's tail uses, in the steps and in the bound:
    /// [`PairSigma::Model`] (the paper) or the problem's own sensing σ.
    #[serde(default)]
    pub pair_sigma: PairSigma,
    /// Which states of the path the bound covers ([`BoundStates`]).
    #[serde(default)]
    pub bound_states: BoundStates,
    /// The CCIK solver's settings.
    pub ccik: CcikSettings,
}

/// Which states of a path its risk bound covers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum BoundStates {
    /// Every state `ssdf risk` checks: the waypoints and the states between them at the
    /// collision checker's resolution ([`ssdf_scene::MOTION_RESOLUTION`], 1/32 rad). Each new
    /// waypoint settles its segment's states with it, so a step whose segment breaks the budget
    /// is retried like one whose waypoint does. A bound on the Monte-Carlo risk as `ssdf risk`
    /// measures it (up to the distance model's own accuracy).
    #[default]
    Checked,
    /// The waypoints only (the paper's Eq. 6: a sum over waypoints): 2–3 × faster, but the states
    /// between waypoints (0.15 rad apart) are not bounded, so the bound is approximate for
    /// the path `ssdf risk` measures.
    Waypoints,
}

/// Which σ the per-pair tails G((μ_kr − r)/σ_kr) of Prob. 2 and of the path bound use.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "source", rename_all = "snake_case")]
pub enum PairSigma {
    /// The stochastic SDF's σ head (the paper's formulation). Trained on noisy samples around
    /// an imperfect mean, it learns σ² ≈ σ*² + e² (σ* the sensing noise, e its own μ error,
    /// `docs/history.md`): the tails widen where the network is unsure.
    #[default]
    Model,
    /// The problem's sensing σ for every pair; μ still comes from the model. This trusts the
    /// model's μ: its errors are no longer hedged by a wider σ. Measured with the shipped
    /// network on 250 generated problems (`docs/history.md`): 237 solved against
    /// 227 with [`PairSigma::Model`], 1 solved path above its bound (236 of 237 within), mean
    /// Monte-Carlo risk of the solved 0.018–0.021 against 0.013–0.015; on MotionBenchMaker's
    /// own problems, off the network's training focus, 4 of 19 solved paths above their bound
    /// against 1 of 18.
    Sensing {
        /// The sensing model's per-axis σ (m), the problem's `sensing.sigma_m`.
        sigma_m: f64,
    },
}

impl PairSigma {
    /// The σ (m) a pair uses, given the model's σ for it.
    pub fn of(&self, model_sigma_m: f64) -> f64 {
        match *self {
            PairSigma::Model => model_sigma_m.max(1e-6),
            PairSigma::Sensing { sigma_m } => sigma_m,
        }
    }
}

/// How Prob. 2's per-pair gradients ∂μ_kr/∂q are taken from the stochastic SDF. The bound
/// never depends on it: every waypoint's risk is the model's fresh μ and σ there.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum StepGradient {
    /// The rigid-body chain rule on the model's spatial gradient: link k is rigid, so its
    /// distance to a fixed point x obeys ∂d_k/∂q = −∇ₓd_kᵀ J_k(q, x), J_k the velocity
    /// Jacobian of the point x attached to link k (exact kinematics); with n̂ = ∇ₓμ/|∇ₓμ| from
    /// the network's reverse pass at the sensed centre (a distance has |∇ₓd| = 1 outside the
    /// link), ∂μ/∂q ≈ −n̂ᵀ J_k. The network's direct ∂μ/∂q errs systematically where it errs
    /// in q — the steps then lower the risk the network sees more than the true one (they
    /// chase its errors, `docs/history.md`); its slope in x is learned over points
    /// spread all around each link (measured against [`StepGradient::Model`]:
    /// `docs/history.md`). A model that gives no ∇ₓμ (or one shorter than 0.1) falls
    /// back to its ∂μ/∂q; for exact distances (`--model oracle`) the two are the same.
    Rigid,
    /// The model's own ∂μ/∂q (reverse mode through the encoding), the paper's form.
    Model,
    /// The rigid-body chain rule on the robot's *known* geometry (the default): −n̂ᵀ J_k(x)
    /// with n̂ the unit normal of link k's exact signed distance at the sensed centre, as
    /// `--model oracle` computes its ∂d/∂q. The uncertainty is in the world, not in the robot:
    /// the robot's shape is known (the network is trained from it), so the direction in which
    /// a step moves a link away from a sensed sphere needs no learned model, while every
    /// pair's μ and σ — hence every waypoint's risk and the reported bound — are still the
    /// stochastic SDF's, fresh at every waypoint. It needs no reverse pass through the
    /// network. Against [`StepGradient::Rigid`] it solves as many paper problems at a lower
    /// Monte-Carlo risk and more held-out ones (`docs/history.md`).
    #[default]
    Geometry,
}

/// Where [`RiskAccounting::Chain`]'s unit normals n̂ = ∇ₓd/|∇ₓd| come from. Two events of one
/// sphere (two links, or one link at two waypoints) are driven by the same random centre c;
/// linearised in c, their standardised distances are jointly Gaussian with correlation
/// ρ = n̂_iᵀn̂_p, which sets P(A_i ∩ A_p) in Hunter's bound. The events' own probabilities
/// P(A_i) — the paper's quantity — always come from the distance model (μ, σ).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ChainNormals {
    /// Forward differences (+5 mm) of the robot's exact link geometry at the sensed centre: the
    /// correlation is a property of the sensing model and of the robot's known shape, which
    /// the stochastic SDF does not model (it gives each pair's μ and σ, not their joint law);
    /// no network points. It solves more and bounds tighter than [`ChainNormals::Model`]
    /// (`docs/history.md`). With exact distances (`--model oracle`) both are the same.
    #[default]
    Geometry,
    /// Forward differences (+5 mm) of the distance model's μ: the
    /// network's slope in the point, kinked and off by its own errors, so it understates the
    /// correlation of events that are nearly the same event.
    Model,
}

impl Default for SafePlanSettings {
    fn default() -> Self {
        Self {
            risk_budget: 0.1,
            waypoint_spacing_rad: 0.15,
            trust_region: 0.15,
            joint_weight: 1.0,
            position_weight: 1000.0,
            orientation_weight: 100.0,
            risk_weight: 3000.0,
            goal_risk_weight: 1.0,
            bound: RiskBound::Exact,
            risk_accounting: RiskAccounting::Boole,
            model_margin_m: 0.0,
            cull_sigmas: 6.0,
            jacobian_tail: 1e-15,
            obstacle_margin_m: 0.01,
            goal_position_tolerance_m: 1e-3,
            goal_orientation_tolerance_rad: 0.01,
            max_goal_steps: 60,
            goal_step_m: GOAL_STEP_M,
            goal_step_rad: GOAL_STEP_RAD,
            direction: PlanDirection::Both,
            candidate_weight: 30.0,
            step_reach_m: Some(STEP_REACH_M),
            chain_normals: ChainNormals::Geometry,
            step_gradient: StepGradient::Geometry,
            pair_sigma: PairSigma::Model,
            bound_states: BoundStates::Checked,
            // A looser duality gap than the solver's own default (1e-7): Alg. 1's objectives are
            // ~10–1000 (pose weights 1000 per m²), so 1e-5 is a relative 1e-6–1e-8, Δq moves
            // by ~1e-4 rad, and the risk of the returned Δq is still evaluated exactly (Boole
            // sum, then the fresh evaluation at the new waypoint). Measured on paper problem 0
            // (exact geometry, reverse): the same path and bound to 5 digits, CCIK time per plan
            // 0.19 → 0.09 s.
            ccik: CcikSettings { gap_tolerance: 1e-5, ..CcikSettings::default() },
        }
    }
}

impl SafePlanSettings {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), crate::PlanError> {
        use crate::error::check;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        check(pos(self.risk_budget) && self.risk_budget < 1.0, "risk_budget", || {
            format!("must be in (0, 1), got {}", self.risk_budget)
        })?;
        // Below 1e-3 rad a candidate densifies into millions of waypoints (`--spacing 1e-9` once
        // aborted on memory); above π nothing is left to densify.
        check((1e-3..=std::f64::consts::PI).contains(&self.waypoint_spacing_rad), "waypoint_spacing_rad", || {
            format!("must be in [0.001, π] rad, got {}", self.waypoint_spacing_rad)
        })?;
        check(pos(self.trust_region) && self.trust_region <= std::f64::consts::PI, "trust_region", || {
            format!("must be in (0, π] rad, got {}", self.trust_region)
        })?;
        for (f, v) in [
            ("joint_weight", self.joint_weight),
            ("position_weight", self.position_weight),
            ("orientation_weight", self.orientation_weight),
            ("risk_weight", self.risk_weight),
            ("goal_risk_weight", self.goal_risk_weight),
            ("obstacle_margin_m", self.obstacle_margin_m),
            ("model_margin_m", self.model_margin_m),
            ("goal_step_m", self.goal_step_m),
            ("candidate_weight", self.candidate_weight),
        ] {
            check(nonneg(v) && v <= 1e12, f, || format!("must be in [0, 1e12], got {v}"))?;
        }
        check(self.max_goal_steps <= 100_000, "max_goal_steps", || {
            format!("must be ≤ 100000, got {}", self.max_goal_steps)
        })?;
        check(pos(self.joint_weight), "joint_weight", || "must be > 0 (it makes each step strictly convex)".into())?;
        check(pos(self.cull_sigmas), "cull_sigmas", || format!("must be > 0, got {}", self.cull_sigmas))?;
        check(nonneg(self.jacobian_tail) && self.jacobian_tail < 1.0, "jacobian_tail", || {
            format!("must be in [0, 1), got {}", self.jacobian_tail)
        })?;
        if let PairSigma::Sensing { sigma_m } = self.pair_sigma {
            check(pos(sigma_m), "pair_sigma.sigma_m", || format!("must be > 0 m, got {sigma_m}"))?;
        }
        if let Some(r) = self.step_reach_m {
            check(nonneg(r), "step_reach_m", || format!("must be ≥ 0 m, got {r}"))?;
        }
        check(pos(self.goal_step_rad), "goal_step_rad", || format!("must be > 0, got {}", self.goal_step_rad))?;
        check(pos(self.goal_position_tolerance_m), "goal_position_tolerance_m", || {
            format!("must be > 0, got {}", self.goal_position_tolerance_m)
        })?;
        check(pos(self.goal_orientation_tolerance_rad), "goal_orientation_tolerance_rad", || {
            format!("must be > 0, got {}", self.goal_orientation_tolerance_rad)
        })
    }
}

/// How the per-waypoint risks add up to the path's bound.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RiskAccounting {
    /// The paper's Boole sum over waypoints, links and spheres (Alg. 1 as written): each
    /// waypoint's risk is the larger of its step's linearised Σ_kr G(x_kr) and that sum
    /// re-evaluated at the waypoint.
    Boole,
    /// Hunter's bound over the path ([`crate::chain`]): each waypoint adds Σ_i [P(A_i) −
    /// P(A_i ∩ A_parent(i))], re-evaluated at the waypoint; every CCIK step still constrains
    /// its full Boole sum Σ_kr G(x_kr) ≤ the remaining budget, which is at least the increment,
    /// so the path bound stays ≤ Δ.
    Chain,
    /// [`RiskAccounting::Chain`] with parents only among the previous and the current
    /// waypoint's events ([`ChainBound::previous_only`]): looser where a path comes back to a
    /// sphere.
    ChainPrevious,
}

/// Which end of the candidate Alg. 1 starts from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlanDirection {
    /// Alg. 1 as written: from the start configuration along the candidate, then steps that
    /// drive the tip onto the goal pose.
    Forward,
    /// From the goal configuration (the candidate's end) back along the reversed candidate, then
    /// steps that drive the arm onto the start configuration in joint space; the path is
    /// returned start first. A collision probability does not depend on the direction a path
    /// is traversed, and the bound of Prob. 2 / Eq. 6 is a sum over its waypoints, so the
    /// result is as safe as a forward one; but the hard end — the grasp among the objects —
    /// is the exact goal configuration rather than the end of a chain of budget-limited steps,
    /// and the free start absorbs the steps that converge.
    Reverse,
    /// Reverse, then Forward on the same candidate if Reverse does not reach the start.
    Both,
}

/// Planner status.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SafePlanStatus {
    /// A path within the risk budget reaching the goal pose.
    Solved,
    /// A CCIK step had no solution within the remaining budget.
    Infeasible,
    /// The steps ended without the tip reaching the goal pose.
    GoalNotReached,
    /// No candidate path: RRT-Connect found none (only from [`plan_safe_candidates`]).
    NoCandidate,
}

/// Why a run of Alg. 1 stopped short of the goal ([`SafePlanOutcome::failure`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SafePlanFailure {
    /// The risk budget Δ was spent before the goal.
    BudgetSpent,
    /// A CCIK step (Prob. 2) had no solution within its risk allowance: the remaining budget
    /// (plus, with chain accounting, the current waypoint's own paid sum), scaled down on each
    /// retry of the step — after a retry or two even Δq = 0 may exceed it
    /// (`docs/history.md`).
    StepInfeasible,
    /// Every retry of a step (trust box halved each time) left a waypoint whose fresh bound
    /// broke the budget or whose segment touched a noise-free obstacle or the robot itself.
    RetriesExhausted,
    /// Reversed: the final step onto the start configuration was rejected.
    StartUnreachable,
    /// The step limit (candidate waypoints + `max_goal_steps`) ran out.
    StepLimit,
    /// The start configuration's own bound (every link, [`CandidatesOutcome::start_bound`])
    /// exceeds Δ: no path from it is within Δ. Reported before any planning.
    StartAboveBudget,
    /// The goal configuration's own bound ([`CandidatesOutcome::goal_bound`]) exceeds Δ.
    /// Reported before any planning.
    GoalAboveBudget,
    /// The distance model returned an error ([`SafePlanOutcome::model_error`]).
    ModelError,
}

/// Result, statistics and timings.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SafePlanOutcome {
    /// Status.
    pub status: SafePlanStatus,
    /// The safe path (waypoints, planning-group order), start first.
    pub path: Vec<Vec<f64>>,
    /// Risk bound of each waypoint (same length as `path`): its Boole sum, or with chain
    /// accounting its increment of the path's Hunter bound.
    pub waypoint_risk: Vec<f64>,
    /// Σ waypoint_risk.
    pub risk_bound: f64,
    /// Index of the failing step, if infeasible.
    pub failed_step: Option<usize>,
    /// Why the run stopped short of the goal (`None` when solved).
    #[serde(default)]
    pub failure: Option<SafePlanFailure>,
    /// Final tip position error (m).
    pub final_position_error_m: f64,
    /// Final tip orientation error (rad).
    pub final_orientation_error_rad: f64,
    /// CCIK steps solved.
    pub steps: usize,
    /// Time in the distance model, the certifier's included (s).
    pub model_time_s: f64,
    /// Time in the CCIK solver (s).
    pub ccik_time_s: f64,
    /// Per-step CCIK times (s).
    pub ccik_step_times_s: Vec<f64>,
    /// Total time (s).
    pub total_time_s: f64,
    /// Mean (link, sphere) pairs per step after culling.
    pub mean_pairs_per_step: f64,
    /// Planned from the goal back ([`PlanDirection::Reverse`]). Solved: the path is as any
    /// other (start first, goal configuration last). Not solved: the partial path ends at the
    /// goal configuration and does not begin at the start; the final errors are those of its
    /// first waypoint's tip from the start's tip pose.
    #[serde(default)]
    pub reversed: bool,
    /// The distance model's error, where it failed (non-finite output, wrong input): the run
    /// stopped there with [`SafePlanFailure::ModelError`] and its bound means nothing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_error: Option<String>,
}
