//! The chance-constrained hierarchical planner (Alg. 1): a candidate path is densified into
//! waypoints; for each waypoint a CCIK step (Prob. 2, solved by [`crate::ccik`]) moves the robot
//! toward the next candidate waypoint's tip pose with all remaining risk available; the risk it
//! uses is subtracted; after the candidate's end, steps continue toward the goal pose until the
//! tip reaches it. The path risk bound is the sum of the waypoint bounds: with
//! [`RiskAccounting::Boole`] (the paper, default) each waypoint adds Σ_kr P(A_kr); with
//! [`RiskAccounting::Chain`] it adds only what its events add to Hunter's bound over
//! the path ([`crate::chain`]): the same sphere seen at consecutive waypoints and by several
//! links is counted once, not once per waypoint and link.
//!
//! Per step:
//! * **Culling**, in two stages. (1) Exact robot geometry, observed centres: a (link, sphere)
//!   pair is dropped when x_cull = (d_geo − r − reach_k − ε_model)/σ_cull ≥ `cull_sigmas`, where
//!   reach_k is how far link k is assumed to move in one step: the trust box's first-order
//!   bound (from the joint axes and the link's bounding sphere), capped at `step_reach_m`
//!   (5 cm; uncapped, the gripper's is 0.7 m and every sphere of a tabletop scene is kept);
//!   ε_model = 5 cm bounds the network's distance error and σ_cull = 3 cm its σ. (2) The
//!   network's own μ and σ (a forward pass without Jacobians, ~8× cheaper): a remaining pair is
//!   dropped when x = (μ − r − reach_k)/σ ≥ `cull_sigmas`. Either way the dropped pairs add
//!   Σ G(x) ≥ their tails at the waypoint to its risk (G(cull_sigmas + 4) ≥ G(x) for the far
//!   ones, so most of a scene's pairs cost no tail evaluation), so the bound stays honest; the reach
//!   only decides which pairs the step sees (a step that brings a dropped pair close pays for
//!   it at the new waypoint's fresh evaluation, and is retried if that breaks the budget).
//!   (3) Jacobians ∂μ/∂q (the expensive part of the network) are computed only for the kept
//!   pairs whose tail at the current waypoint is ≥ `jacobian_tail` (1e-15: within ~16 cm at
//!   σ = 2 cm), in the same model call as the network's screening
//!   ([`DistanceModel::eval_points_select_pairs`]; the network keeps its forward pass and
//!   runs one reverse-mode pass per pair instead of 8 forward-mode tangents per sphere for
//!   all 11 links); the other kept pairs enter the step as constants, and the new waypoint's fresh
//!   evaluation counts them exactly (`docs/RESULTS.md` point 5 measures what this saves). (4)
//!   Chain events
//!   get unit normals ∇ₓd by forward differences (+5 mm) of the robot's exact geometry
//!   ([`ChainNormals::Geometry`], the default) or of the model's μ ([`ChainNormals::Model`])
//!   on the spheres with a pair whose tail is ≥ 1e-7; the others are counted in full.
//! * **Step gradients**: each kept pair's ∂μ/∂q in Prob. 2 is the rigid-body chain rule
//!   −n̂ᵀJ_link(x) with n̂ the unit normal of the robot's exact link geometry at the sensed
//!   centre ([`StepGradient::Geometry`], the default: the robot's shape is known, the world's
//!   is not), or with n̂ = ∇ₓμ/|∇ₓμ| from the network's reverse pass
//!   ([`StepGradient::Rigid`]), or is the network's own ∂μ/∂q ([`StepGradient::Model`], the
//!   paper's form); the pair's μ and σ always come from the stochastic SDF, and the bound
//!   never depends on the gradient.
//! * **Risk of the waypoint itself**: the network is re-evaluated at every new waypoint; the
//!   waypoint's bound is, with Boole accounting, the larger of the linearised bound from its
//!   step and the Boole sum of the fresh evaluation; with chain accounting, what the fresh
//!   evaluation's events add to Hunter's bound (plus the culled tail mass in full). A waypoint
//!   whose fresh bound would break the budget is dropped and its step retried from the same
//!   waypoint with half the trust box (and half the risk allowance, down to a quarter), up to
//!   4 times per step (16 per plan), before the planner reports infeasible (goal not reached
//!   when the plan's retries run out).
//! * **Goal clearance**: a deterministic row never asks for more clearance than the goal
//!   configuration itself has (minus 1 mm): the bounding spheres are conservative, and a
//!   grasp goal may sit closer to the table than `obstacle_margin_m`.
//! * **Noise-free obstacles and self-collision** enter as linearised deterministic constraints
//!   on the robot's shapes (bounding spheres) near them: d + ∇dᵀΔq ≥ margin.

use std::time::Instant;

use nalgebra::{DMatrix, Isometry3, Matrix6xX, Point3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use ssdf_model::{DistanceEval, DistanceModel, PairGradients};
use ssdf_robot::{JointKind, LinkPoses, RobotModel};
use ssdf_scene::Obstacle;

use crate::ccik::{boole_sum, solve_ccik, CcikProblem, CcikSettings, CcikStatus, RiskPair};
use crate::chain::{ChainBound, ChainEvent};
use crate::tail::RiskBound;
use crate::whole_robot::{Column, WholeRobotModel};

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
    /// (σ² ≈ σ*² + error², `docs/RESULTS.md` point 4(n)); with chain accounting and reverse
    /// planning every solved path of the paper set is within its bound without a margin
    /// (`docs/RESULTS.md` point 4).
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
    /// `docs/RESULTS.md` point 4(n)): the tails widen where the network is unsure.
    #[default]
    Model,
    /// The problem's sensing σ for every pair; μ still comes from the model. This trusts the
    /// model's μ: its errors are no longer hedged by a wider σ. Measured with the shipped
    /// network on 250 generated problems (`docs/RESULTS.md` point 4(n)): 237 solved against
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
    /// chase its errors, `docs/RESULTS.md` point 4(k)); its slope in x is learned over points
    /// spread all around each link (measured against [`StepGradient::Model`]:
    /// `docs/RESULTS.md` point 4(l)). A model that gives no ∇ₓμ (or one shorter than 0.1) falls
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
    /// Monte-Carlo risk and more held-out ones (`docs/RESULTS.md` point 4(m)).
    #[default]
    Geometry,
}

/// [`StepGradient::Geometry`]: −n̂ᵀ J_link(x) with n̂ the unit gradient (central differences,
/// ±1 µm) of the column's exact signed distance (its link's, or one shape's) at
/// `point_in_world`, or `None` where it is degenerate (|∇ₓd| < 0.1, e.g. at a kink of the union
/// of shapes). `jac` is scratch.
pub(crate) fn geometry_gradient(
    robot: &RobotModel,
    poses: &LinkPoses,
    col: &Column,
    point_in_world: &Point3<f64>,
    jac: &mut Matrix6xX<f64>,
) -> Option<Vec<f64>> {
    let dx = crate::whole_robot::spatial_gradient(robot, poses, col, point_in_world);
    rigid_gradient(robot, poses, col.link, point_in_world, Some(&dx), jac)
}

/// [`StepGradient::Rigid`]: −n̂ᵀ J_link(x) with n̂ = `dmean_dx` normalised, or `None` when the
/// model gave no spatial gradient or a degenerate one (|∇ₓμ| < 0.1). `jac` is scratch.
pub(crate) fn rigid_gradient(
    robot: &RobotModel,
    poses: &LinkPoses,
    link: usize,
    point_in_world: &Point3<f64>,
    dmean_dx: Option<&[f64]>,
    jac: &mut Matrix6xX<f64>,
) -> Option<Vec<f64>> {
    let dx = dmean_dx?;
    let norm = (dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2]).sqrt();
    if !(norm >= 0.1 && norm.is_finite()) {
        return None;
    }
    robot.jacobian(poses, link, point_in_world, jac);
    Some((0..robot.dof()).map(|i| -(0..3).map(|a| dx[a] * jac[(a, i)]).sum::<f64>() / norm).collect())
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
    /// (`docs/RESULTS.md` point 4(k)). With exact distances (`--model oracle`) both are the same.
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
    /// (`docs/RESULTS.md` point 4(j)).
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

pub use ssdf_scene::densify;

/// Pose error [Δposition; rotation vector] from `current` to `target`.
fn pose_error(current: &Isometry3<f64>, target: &Isometry3<f64>) -> [f64; 6] {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    [dp.x, dp.y, dp.z, dr.x, dr.y, dr.z]
}

struct Step {
    pairs: Vec<RiskPair>,
    culled_mass: f64,
    fresh_risk: f64,
    /// The kept pairs as chain events (same order as `pairs`; empty with Boole accounting).
    events: Vec<ChainEvent>,
}

struct Planner<'a> {
    robot: &'a RobotModel,
    model: &'a dyn DistanceModel,
    spheres: &'a [([f64; 3], f64)],
    noise_free: &'a [Obstacle],
    s: &'a SafePlanSettings,
    /// The model's columns: the distance links, then any residual shapes.
    cols: Vec<Column>,
    model_time: f64,
    /// The first error the distance model returned (the run then stops: no bound is known).
    model_error: Option<String>,
}

impl<'a> Planner<'a> {
    /// A planner's per-waypoint evaluator over `model`'s columns: the robot's distance links,
    /// then its residual links where `model` has them ([`WholeRobotModel`]).
    fn new(
        robot: &'a RobotModel,
        model: &'a dyn DistanceModel,
        spheres: &'a [([f64; 3], f64)],
        noise_free: &'a [Obstacle],
        s: &'a SafePlanSettings,
    ) -> Self {
        // Columns by the model's output names; a model that names no links of this robot is
        // taken as the distance links, in order (the `DistanceModel` contract).
        let cols = crate::whole_robot::model_columns(robot, model)
            .unwrap_or_else(|_| robot.distance_links().iter().map(|&l| Column { link: l, shape: None }).collect());
        debug_assert_eq!(cols.len(), model.link_names().len());
        Planner { robot, model, spheres, noise_free, s, cols, model_time: 0.0, model_error: None }
    }

    /// The step of a waypoint the model could not evaluate: an infinite bound, so no waypoint
    /// settles on it; the error is kept for the outcome.
    fn failed(&mut self, e: ssdf_model::ModelError) -> Step {
        self.model_error.get_or_insert(e.to_string());
        Step { pairs: Vec::new(), culled_mass: f64::INFINITY, fresh_risk: f64::INFINITY, events: Vec::new() }
    }

    /// The bound of one configuration alone, as the path's ledger would settle it as its first
    /// waypoint: with chain accounting Hunter's bound over its events (the same sphere seen by
    /// several links counted about once) plus the culled tail mass, with Boole accounting the
    /// Boole sum over every pair.
    fn state_bound(&mut self, q: &[f64]) -> f64 {
        let mut poses = self.robot.new_poses();
        self.robot.fk_unchecked(q, &mut poses);
        let step = self.evaluate(q, &poses, false);
        match self.s.risk_accounting {
            RiskAccounting::Boole => step.fresh_risk,
            RiskAccounting::Chain | RiskAccounting::ChainPrevious => {
                ChainBound::new().propose(&step.events).0 + step.culled_mass
            }
        }
    }

    /// How far any point of each distance link may move in one step, as culling assumes: the
    /// trust box's first-order bound, capped at [`SafePlanSettings::step_reach_m`].
    fn reach(&self, poses: &LinkPoses) -> Vec<f64> {
        let tr = self.s.trust_region;
        self.cols
            .iter()
            .map(|col| {
                let l = col.link;
                let w = poses.world_from_link(l);
                let (c, rho) = bounding(self.robot, l);
                let c = w * c;
                let mut reach = 0.0;
                let mut cur = self.robot.links()[l].parent_joint;
                while let Some(j) = cur {
                    let joint = &self.robot.joints()[j];
                    if self.robot.group().contains(&j) {
                        reach += tr
                            * match joint.kind {
                                JointKind::Prismatic => 1.0,
                                JointKind::Revolute | JointKind::Continuous => {
                                    let o = poses.world_from_link(joint.parent) * joint.parent_from_joint;
                                    (c - Point3::from(o.translation.vector)).norm() + rho
                                }
                                JointKind::Fixed => 0.0,
                            };
                    }
                    cur = self.robot.links()[joint.parent].parent_joint;
                }
                match self.s.step_reach_m {
                    Some(cap) => reach.min(cap),
                    None => reach,
                }
            })
            .collect()
    }

    /// The waypoint's pairs, culled mass, fresh Boole sum and chain events; the pairs' ∂μ/∂q
    /// and the culling reach of one step ([`Self::reach`]) only `with_gradients` (a CCIK step
    /// is linearised at this state; a state evaluated only for the bound needs neither).
    fn evaluate(&mut self, q: &[f64], poses: &LinkPoses, with_gradients: bool) -> Step {
        // A state evaluated for its bound alone looks no step ahead: culling needs no reach.
        let reach = if with_gradients { self.reach(poses) } else { vec![0.0; self.cols.len()] };
        let k = self.cols.len();
        let bound = self.s.bound;
        // Each link's bounding sphere in the world: |p − c| − ρ ≤ d(p) is tried first, and the
        // exact distance is computed only where that lower bound does not cull the pair.
        let hulls: Vec<(Point3<f64>, f64)> = self
            .cols
            .iter()
            .map(|col| {
                let (c, rho) = match col.shape {
                    None => bounding(self.robot, col.link),
                    Some(s) => self.robot.links()[col.link].shapes[s].bounding_sphere_in_link(),
                };
                (poses.world_from_link(col.link) * c, rho)
            })
            .collect();
        // A culled pair adds its tail G(x) (x ≥ `cull_sigmas`); beyond cull_sigmas + 4 it adds
        // the constant G(cull_sigmas + 4) ≥ G(x) instead (≤ 1e-23 at the default 6: no tail to
        // evaluate for most of a scene's spheres).
        let far_x = self.s.cull_sigmas + 4.0;
        let far_tail = bound.value(far_x);
        let culled_tail = |x: f64| if x >= far_x { far_tail } else { bound.value(x) };
        // The residual shapes of one link ([`crate::whole_robot`]) stand side by side: the first
        // of each run carries the run's end and the link's enclosing sphere in the world, so a
        // sphere far from the whole link skips its shapes at once.
        let mut group_at: Vec<Option<(usize, Point3<f64>, f64)>> = vec![None; k];
        let mut j = 0;
        while j < k {
            let col = self.cols[j];
            let mut end = j + 1;
            while col.shape.is_some() && end < k && self.cols[end].link == col.link && self.cols[end].shape.is_some() {
                end += 1;
            }
            if col.shape.is_some() && end - j > 1 {
                let (c, rho) = bounding(self.robot, col.link);
                group_at[j] = Some((end, poses.world_from_link(col.link) * c, rho));
            }
            j = end;
        }
        // First pass (exact geometry), spheres in parallel (a fixed order of summation: per-sphere sums, then in
        // sphere order).
        let screened: Vec<(f64, Vec<bool>)> = self
            .spheres
            .par_iter()
            .map(|(c, r)| {
                let p = Point3::from(*c);
                let mut mask = vec![false; k];
                let mut mass = 0.0;
                let mut j = 0;
                while j < k {
                    if let Some((end, gc, grho)) = group_at[j] {
                        // reach is per link: the same for every shape of the run.
                        let x_lower = ((p - gc).norm() - grho - r - reach[j] - 0.05) / 0.03;
                        if x_lower >= self.s.cull_sigmas + 4.0 {
                            mass += far_tail * (end - j) as f64;
                            j = end;
                            continue;
                        }
                    }
                    let col = &self.cols[j];
                    let lower = (p - hulls[j].0).norm() - hulls[j].1;
                    let x_lower = (lower - r - reach[j] - 0.05) / 0.03;
                    if x_lower >= self.s.cull_sigmas + 4.0 {
                        mass += far_tail;
                        j += 1;
                        continue;
                    }
                    let d = col.distance(self.robot, poses, &p);
                    let x = (d - r - reach[j] - 0.05) / 0.03;
                    if x >= self.s.cull_sigmas {
                        mass += culled_tail(x);
                    } else {
                        mask[j] = true;
                    }
                    j += 1;
                }
                (mass, mask)
            })
            .collect();
        let mut culled_mass = 0.0;
        let mut keep: Vec<(usize, Vec<bool>)> = Vec::new();
        for (si, (mass, mask)) in screened.into_iter().enumerate() {
            culled_mass += mass;
            if mask.iter().any(|&m| m) {
                keep.push((si, mask));
            }
        }
        let t0 = Instant::now();
        // Second pass: screen with the network's μ and σ; then gradients (∂μ/∂q for the step, ∂μ/∂x
        // for the chain bound's normals) only for the kept pairs whose tail at the current
        // waypoint is ≥ `jacobian_tail`, in the same model call (the network keeps its forward
        // pass); the other kept pairs enter the step as constants (their fresh value at the
        // next waypoint counts in full).
        let mut e2 = DistanceEval::default();
        let mut g = PairGradients::default();
        // (sphere, mask, second-pass row)
        let mut kept: Vec<(usize, Vec<bool>, usize)> = Vec::with_capacity(keep.len());
        let mut grad_of: Vec<Option<usize>> = Vec::new();
        if !keep.is_empty() {
            let pts: Vec<[f64; 3]> = keep.iter().map(|(si, _)| self.spheres[*si].0).collect();
            let (s, spheres) = (self.s, self.spheres);
            let mut select = |e2: &DistanceEval| -> Vec<(usize, usize)> {
                let mut grad_pairs: Vec<(usize, usize)> = Vec::new();
                for (row, (si, mask)) in keep.iter().enumerate() {
                    let mut mask = mask.clone();
                    let r = spheres[*si].1;
                    for (j, m) in mask.iter_mut().enumerate() {
                        if *m {
                            let sd = s.pair_sigma.of(e2.std(row, j));
                            let margin = e2.mean(row, j) - r - s.model_margin_m;
                            let x = (margin - reach[j]) / sd;
                            if x >= s.cull_sigmas {
                                culled_mass += culled_tail(x);
                                *m = false;
                            }
                        }
                    }
                    if !mask.iter().any(|&m| m) {
                        continue;
                    }
                    let pair_tail = |j: usize| {
                        bound.value((e2.mean(row, j) - r - s.model_margin_m) / s.pair_sigma.of(e2.std(row, j)))
                    };
                    let near_sphere = mask.iter().enumerate().any(|(j, &m)| m && pair_tail(j) >= s.jacobian_tail);
                    for (j, &m) in mask.iter().enumerate() {
                        if m {
                            if near_sphere && pair_tail(j) >= s.jacobian_tail {
                                grad_of.push(Some(grad_pairs.len()));
                                grad_pairs.push((row, j));
                            } else {
                                grad_of.push(None);
                            }
                        }
                    }
                    kept.push((*si, mask, row));
                }
                if s.step_gradient == StepGradient::Geometry || !with_gradients {
                    // The network's reverse pass is not needed (`grad_of` keeps which pairs get
                    // a gradient).
                    grad_pairs.clear();
                }
                grad_pairs
            };
            if let Err(e) = self.model.eval_points_select_pairs(q, &pts, &mut select, &mut e2, &mut g) {
                return self.failed(e);
            }
        }
        self.model_time += t0.elapsed().as_secs_f64();
        let n = q.len();
        let mut jac = Matrix6xX::zeros(n);
        let mut pairs = Vec::with_capacity(grad_of.len());
        let mut it = grad_of.iter();
        for (si, mask, row) in &kept {
            let r = self.spheres[*si].1;
            for (j, &m) in mask.iter().enumerate() {
                if m {
                    let gp = it.next().expect("one entry per kept pair").filter(|_| with_gradients);
                    pairs.push(RiskPair {
                        margin_m: e2.mean(*row, j) - r - self.s.model_margin_m,
                        sigma_m: self.s.pair_sigma.of(e2.std(*row, j)),
                        grad: gp.map_or_else(
                            || vec![0.0; n],
                            |p| match self.s.step_gradient {
                                StepGradient::Rigid => rigid_gradient(
                                    self.robot,
                                    poses,
                                    self.cols[j].link,
                                    &Point3::from(self.spheres[*si].0),
                                    g.dmean_dx.get(3 * p..3 * p + 3),
                                    &mut jac,
                                )
                                .unwrap_or_else(|| g.dq(p).to_vec()),
                                StepGradient::Model => g.dq(p).to_vec(),
                                StepGradient::Geometry => geometry_gradient(
                                    self.robot,
                                    poses,
                                    &self.cols[j],
                                    &Point3::from(self.spheres[*si].0),
                                    &mut jac,
                                )
                                .unwrap_or_else(|| vec![0.0; n]),
                            },
                        ),
                    });
                }
            }
        }
        let fresh_risk = boole_sum(&pairs, bound, &vec![0.0; n]) + culled_mass;
        let events = if self.s.risk_accounting == RiskAccounting::Boole {
            Vec::new()
        } else {
            self.events(q, poses, &kept, &pairs)
        };
        Step { pairs, culled_mass, fresh_risk, events }
    }

    /// The kept pairs as chain events: margins from `pairs`; unit normals by forward
    /// differences (+`NORMAL_STEP_M` along each axis from the sphere centre: smoothed at the
    /// scale of the sensor's noise rather than at sub-millimetre kinks) of the robot's exact
    /// geometry or of the model's μ ([`SafePlanSettings::chain_normals`]; the model's take one
    /// Jacobian-free pass over 3 points per sphere, its centre μ from the waypoint's
    /// evaluation), for the spheres with a pair of tail ≥ `NORMAL_TAIL`. The other pairs get no
    /// normal, hence no parent: they are counted in full.
    fn events(
        &mut self,
        q: &[f64],
        poses: &LinkPoses,
        kept: &[(usize, Vec<bool>, usize)],
        pairs: &[RiskPair],
    ) -> Vec<ChainEvent> {
        let t0 = Instant::now();
        let bound = self.s.bound;
        let from_model = self.s.chain_normals == ChainNormals::Model;
        let mut normal_row: Vec<Option<usize>> = Vec::with_capacity(kept.len());
        let mut pts = Vec::new();
        let mut first = 0;
        for (si, mask, _) in kept {
            let count = mask.iter().filter(|&&m| m).count();
            let wanted = pairs[first..first + count].iter().any(|p| bound.value(p.margin_m / p.sigma_m) >= NORMAL_TAIL);
            first += count;
            normal_row.push(wanted.then_some(pts.len() / 3));
            if wanted && from_model {
                let c = self.spheres[*si].0;
                for axis in 0..3 {
                    let mut p = c;
                    p[axis] += NORMAL_STEP_M;
                    pts.push(p);
                }
            }
        }
        let mut e = DistanceEval::default();
        if from_model && !pts.is_empty() {
            if let Err(err) = self.model.eval_points_no_jacobian(q, &pts, &mut e) {
                self.model_error.get_or_insert(err.to_string());
                return Vec::new();
            }
            self.model_time += t0.elapsed().as_secs_f64();
        }
        let mut events = Vec::with_capacity(pairs.len());
        let mut it = pairs.iter();
        for ((si, mask, _), row) in kept.iter().zip(normal_row) {
            for (j, &m) in mask.iter().enumerate() {
                if !m {
                    continue;
                }
                let pair = it.next().expect("one pair per kept mask entry");
                let x = pair.margin_m / pair.sigma_m;
                let normal = row.and_then(|row| {
                    let g: [f64; 3] = if from_model {
                        let centre = pair.margin_m + self.spheres[*si].1 + self.s.model_margin_m;
                        std::array::from_fn(|axis| (e.mean(row * 3 + axis, j) - centre) / NORMAL_STEP_M)
                    } else {
                        let col = &self.cols[j];
                        let c = Point3::from(self.spheres[*si].0);
                        let d0 = col.distance(self.robot, poses, &c);
                        std::array::from_fn(|axis| {
                            let mut p = c;
                            p[axis] += NORMAL_STEP_M;
                            (col.distance(self.robot, poses, &p) - d0) / NORMAL_STEP_M
                        })
                    };
                    let norm = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
                    (norm > 0.1 && norm.is_finite()).then(|| [g[0] / norm, g[1] / norm, g[2] / norm])
                });
                events.push(ChainEvent { sphere: *si, link: j, x, p: bound.value(x), normal });
            }
        }
        events
    }

    /// The clearances the deterministic rows see, in their order: (shape, noise-free obstacle)
    /// and (self-collision shape pair), bounding spheres.
    fn clearances(&self, poses: &LinkPoses) -> (Vec<f64>, Vec<f64>) {
        let mut obstacle = Vec::new();
        for (l, link) in self.robot.links().iter().enumerate() {
            let w = poses.world_from_link(l);
            for shape in &link.shapes {
                let (c, r) = shape.bounding_sphere_in_link();
                let c = w * c;
                obstacle.extend(self.noise_free.iter().map(|o| o.signed_distance(&c) - r));
            }
        }
        let mut own = Vec::new();
        for &(la, lb) in self.robot.self_collision_pairs() {
            let (wa, wb) = (poses.world_from_link(la), poses.world_from_link(lb));
            for sa in &self.robot.links()[la].shapes {
                let (ca, ra) = sa.bounding_sphere_in_link();
                for sb in &self.robot.links()[lb].shapes {
                    let (cb, rb) = sb.bounding_sphere_in_link();
                    own.push((wa * ca - wb * cb).norm() - ra - rb);
                }
            }
        }
        (obstacle, own)
    }

    /// Linearised noise-free obstacle rows aᵀΔq ≤ c for robot shapes near them. Each row keeps
    /// `obstacle_margin_m`, or less where the goal configuration itself is closer (`goal`:
    /// its [`Self::clearances`]): bounding spheres are conservative, and a grasp goal may sit
    /// closer to the table than the margin.
    fn obstacle_rows(&self, poses: &LinkPoses, reach_all: f64, goal: &(Vec<f64>, Vec<f64>)) -> Vec<(Vec<f64>, f64)> {
        let n = self.robot.dof();
        let mut rows = Vec::new();
        let mut jac = Matrix6xX::zeros(n);
        // Never more than the goal's own clearance minus the slack, but never a penetration
        // where the goal is clear: at most half of a small positive goal clearance.
        let margin = |d_goal: Option<&f64>| {
            let m = self.s.obstacle_margin_m;
            d_goal.map_or(m, |&dg| {
                let g = dg - GOAL_CLEARANCE_SLACK_M;
                m.min(if dg > 0.0 { g.max(0.5 * dg) } else { g })
            })
        };
        let mut idx = 0usize;
        for (l, link) in self.robot.links().iter().enumerate() {
            let w = poses.world_from_link(l);
            for shape in &link.shapes {
                let (c, r) = shape.bounding_sphere_in_link();
                let c = w * c;
                for o in self.noise_free {
                    let d = o.signed_distance(&c) - r;
                    let m = margin(goal.0.get(idx));
                    idx += 1;
                    if d > ROW_DISTANCE_M + reach_all {
                        continue;
                    }
                    let h = 1e-6;
                    let grad_x = Vector3::new(
                        o.signed_distance(&(c + Vector3::x() * h)) - o.signed_distance(&(c - Vector3::x() * h)),
                        o.signed_distance(&(c + Vector3::y() * h)) - o.signed_distance(&(c - Vector3::y() * h)),
                        o.signed_distance(&(c + Vector3::z() * h)) - o.signed_distance(&(c - Vector3::z() * h)),
                    ) / (2.0 * h);
                    self.robot.jacobian(poses, l, &c, &mut jac);
                    let a: Vec<f64> = (0..n).map(|i| -(0..3).map(|k| grad_x[k] * jac[(k, i)]).sum::<f64>()).collect();
                    if a.iter().all(|v| v.abs() < 1e-12) {
                        continue; // a shape that no group joint moves
                    }
                    rows.push((a, (d - m).max(0.0)));
                }
            }
        }
        // Self-collision: the robot's self-collision link pairs, shape by shape (bounding
        // spheres), d + ∇dᵀΔq ≥ margin with ∇d = nᵀ(J_a − J_b), n the unit vector b → a.
        let mut jac_b = Matrix6xX::zeros(n);
        let mut idx = 0usize;
        for &(la, lb) in self.robot.self_collision_pairs() {
            let (wa, wb) = (poses.world_from_link(la), poses.world_from_link(lb));
            for sa in &self.robot.links()[la].shapes {
                let (ca, ra) = sa.bounding_sphere_in_link();
                let ca = wa * ca;
                for sb in &self.robot.links()[lb].shapes {
                    let (cb, rb) = sb.bounding_sphere_in_link();
                    let cb = wb * cb;
                    let dist = (ca - cb).norm();
                    let d = dist - ra - rb;
                    let m = margin(goal.1.get(idx));
                    idx += 1;
                    // Far pairs cannot meet within one step; overlapping bounding spheres of a
                    // valid state are an artefact of the approximation (meshes), not a contact.
                    if d > ROW_DISTANCE_M + reach_all || d < 0.0 || dist < 1e-9 {
                        continue;
                    }
                    let nrm = (ca - cb) / dist;
                    self.robot.jacobian(poses, la, &ca, &mut jac);
                    self.robot.jacobian(poses, lb, &cb, &mut jac_b);
                    let a: Vec<f64> =
                        (0..n).map(|i| -(0..3).map(|k| nrm[k] * (jac[(k, i)] - jac_b[(k, i)])).sum::<f64>()).collect();
                    if a.iter().all(|v| v.abs() < 1e-12) {
                        continue;
                    }
                    rows.push((a, (d - m).max(0.0)));
                }
            }
        }
        rows
    }
}

/// Retries of a step whose new waypoint breaks the budget (each halves its trust box, and its
/// risk allowance down to a quarter).
const MAX_RETRIES: usize = 4;

/// Default [`SafePlanSettings::goal_step_m`]. Measured with exact geometry on the paper set
/// (forward only, 6 attempts): unlimited goal steps solved 41 of 50 with mean Monte-Carlo risk
/// 0.035 (a path lagging 0.19 m behind its candidate closed the gap in four steps of up to 0.06
/// of risk each), 0.03 m: 40 with 0.025, 0.015 m: 39 with 0.023.
pub const GOAL_STEP_M: f64 = 0.03;
/// Default [`SafePlanSettings::goal_step_rad`].
pub const GOAL_STEP_RAD: f64 = 0.15;

/// Step of the normals' forward differences ∇ₓd ≈ (d(c + h e_a) − d(c))/h (m), of the exact
/// geometry or, with [`ChainNormals::Model`], of the model's μ from the waypoint's own μ at the
/// centre (3 model points per sphere). Central differences and longer steps solve the same
/// problems at up to twice the points (`docs/RESULTS.md` point 5).
const NORMAL_STEP_M: f64 = 0.005;

/// Default [`SafePlanSettings::step_reach_m`] (m). A step that follows the candidate's
/// 0.15 rad spacing moves the hand by ~5–10 cm; pairs the cap leaves out are still counted at
/// the new waypoint (and a step is retried where they break the budget). Against 10 cm: as
/// many solved, a quarter fewer network points per plan (`docs/RESULTS.md` point 5).
pub const STEP_REACH_M: f64 = 0.05;

/// Chain events get normals (and so parents) only on spheres with a pair whose tail is at least
/// this; the others are counted in full, at most this much per pair and waypoint (~2e-7 per
/// waypoint on a paper problem), for a third fewer normal points than at 1e-9.
const NORMAL_TAIL: f64 = 1e-7;

/// A deterministic row's margin never exceeds the goal configuration's clearance minus this (m).
const GOAL_CLEARANCE_SLACK_M: f64 = 1e-3;

/// Deterministic rows are added for shapes closer than this plus the step's reach (m).
const ROW_DISTANCE_M: f64 = 0.03;

fn bounding(robot: &RobotModel, link: usize) -> (Point3<f64>, f64) {
    let shapes = &robot.links()[link].shapes;
    if shapes.is_empty() {
        return (Point3::origin(), 0.0);
    }
    let c = shapes.iter().fold(Vector3::zeros(), |a, s| a + s.bounding_sphere_in_link().0.coords) / shapes.len() as f64;
    let c = Point3::from(c);
    let r = shapes
        .iter()
        .map(|s| (s.bounding_sphere_in_link().0 - c).norm() + s.bounding_sphere_in_link().1)
        .fold(0.0, f64::max);
    (c, r)
}

/// The path's risk ledger: settles each waypoint's bound on its fresh evaluation.
struct Ledger {
    chain: ChainBound,
    mode: RiskAccounting,
    budget: f64,
}

impl Ledger {
    /// Replaces the last waypoint's provisional risk (its step's linearised bound) by its bound
    /// on a fresh evaluation (`ev`) plus that of the states between it and the previous waypoint
    /// (`between`, in path order: the states `ssdf risk` checks on that segment); false (nothing
    /// changed) when that would break the budget.
    /// With `certified`, the steps come from the certifier and the step's linearised bound (the
    /// planning model's) does not enter.
    fn settle(
        &mut self,
        between: &[Step],
        ev: &Step,
        waypoint_risk: &mut [f64],
        spent: &mut f64,
        certified: bool,
    ) -> bool {
        let last = waypoint_risk.len() - 1;
        let mut chain = None;
        let fresh = match self.mode {
            RiskAccounting::Boole => {
                let segment: f64 = between.iter().map(|b| b.fresh_risk).sum();
                // Alg. 1 as written: the larger of the linearised and the fresh Boole sum.
                segment + if certified { ev.fresh_risk } else { ev.fresh_risk.max(waypoint_risk[last]) }
            }
            RiskAccounting::Chain | RiskAccounting::ChainPrevious => {
                let mut trial = if between.is_empty() { None } else { Some(self.chain.clone()) };
                let mut total = 0.0;
                for b in between {
                    let t = trial.as_mut().expect("cloned for the states between");
                    let (inc, pending) = t.propose(&b.events);
                    t.accept(pending);
                    total += inc + b.culled_mass;
                }
                let (inc, pending) = trial.as_ref().unwrap_or(&self.chain).propose(&ev.events);
                chain = Some((trial, pending));
                total + inc + ev.culled_mass
            }
        };
        let new_spent = *spent - waypoint_risk[last] + fresh;
        if last > 0 && (new_spent.is_nan() || new_spent > self.budget) {
            return false;
        }
        if let Some((trial, pending)) = chain {
            if let Some(t) = trial {
                self.chain = t;
            }
            self.chain.accept(pending);
        }
        *spent = new_spent;
        waypoint_risk[last] = fresh;
        true
    }
}

/// Runs Alg. 1. `spheres` are the sensed spheres (observed centre, radius); `tip` the IK link;
/// `goal_pose` the tip's target at the end; `candidate` a collision-free path from the start.
#[allow(clippy::too_many_arguments)]
pub fn plan_safe(
    robot: &RobotModel,
    model: &dyn DistanceModel,
    spheres: &[([f64; 3], f64)],
    sensing_sigma_m: f64,
    noise_free: &[Obstacle],
    candidate: &[Vec<f64>],
    tip: usize,
    goal_pose: &Isometry3<f64>,
    settings: &SafePlanSettings,
) -> SafePlanOutcome {
    plan_safe_certified(robot, model, None, spheres, sensing_sigma_m, noise_free, candidate, tip, goal_pose, settings)
}

/// [`plan_safe`] with a `certifier`: a second distance model that settles the risk ledger —
/// every waypoint's fresh evaluation, hence the bound that is budgeted and reported — while
/// `model` linearises the CCIK steps (Prob. 2's μ, σ, ∂μ/∂q). With the exact geometry
/// ([`crate::OracleDistance`]) as certifier the reported bound no longer depends on the
/// network's errors; the network still chooses the steps. `None` = `model` does both (the
/// paper).
#[allow(clippy::too_many_arguments)]
pub fn plan_safe_certified(
    robot: &RobotModel,
    model: &dyn DistanceModel,
    certifier: Option<&dyn DistanceModel>,
    spheres: &[([f64; 3], f64)],
    sensing_sigma_m: f64,
    noise_free: &[Obstacle],
    candidate: &[Vec<f64>],
    tip: usize,
    goal_pose: &Isometry3<f64>,
    settings: &SafePlanSettings,
) -> SafePlanOutcome {
    plan_safe_cancellable(
        robot,
        model,
        certifier,
        spheres,
        sensing_sigma_m,
        noise_free,
        candidate,
        tip,
        goal_pose,
        settings,
        &|| false,
    )
}

/// [`plan_safe_certified`] that stops at its next waypoint once `cancel` returns true (status
/// [`SafePlanStatus::GoalNotReached`], the partial path so far: a run whose outcome will not be
/// used); with a `cancel` that never returns true, [`plan_safe_certified`] itself.
#[allow(clippy::too_many_arguments)]
fn plan_safe_cancellable(
    robot: &RobotModel,
    model: &dyn DistanceModel,
    certifier: Option<&dyn DistanceModel>,
    spheres: &[([f64; 3], f64)],
    sensing_sigma_m: f64,
    noise_free: &[Obstacle],
    candidate: &[Vec<f64>],
    tip: usize,
    goal_pose: &Isometry3<f64>,
    settings: &SafePlanSettings,
    cancel: &(dyn Fn() -> bool + Sync),
) -> SafePlanOutcome {
    let inputs = AlgInputs {
        robot,
        model,
        certifier,
        spheres,
        sensing_sigma_m,
        noise_free,
        candidate,
        tip,
        goal_pose,
        settings,
        cancel,
    };
    let run = |reverse| plan_safe_one(&inputs, reverse);
    match settings.direction {
        PlanDirection::Forward => run(false),
        PlanDirection::Reverse => run(true),
        PlanDirection::Both => {
            let back = run(true);
            if back.status == SafePlanStatus::Solved || cancel() {
                return back;
            }
            let mut fwd = run(false);
            fwd.total_time_s += back.total_time_s;
            fwd.model_time_s += back.model_time_s;
            fwd.ccik_time_s += back.ccik_time_s;
            fwd
        }
    }
}

/// Joint-space weight of the steps that drive a reversed plan onto the start configuration.
const REVERSE_JOINT_WEIGHT: f64 = 100.0;
/// A reversed plan within this of the start configuration (rad, every joint) steps onto it.
const REVERSE_SNAP_RAD: f64 = 1e-3;

/// The inputs of [`plan_safe`], as one value for [`plan_safe_one`].
#[derive(Clone, Copy)]
struct AlgInputs<'a> {
    robot: &'a RobotModel,
    model: &'a dyn DistanceModel,
    certifier: Option<&'a dyn DistanceModel>,
    spheres: &'a [([f64; 3], f64)],
    /// The sensing σ (m): the residual links' pairs ([`crate::whole_robot`]).
    sensing_sigma_m: f64,
    noise_free: &'a [Obstacle],
    candidate: &'a [Vec<f64>],
    tip: usize,
    goal_pose: &'a Isometry3<f64>,
    settings: &'a SafePlanSettings,
    /// Asked before every step: true = stop (the run's outcome will not be used).
    cancel: &'a (dyn Fn() -> bool + Sync),
}

/// One run of Alg. 1 in one direction ([`PlanDirection`]).
fn plan_safe_one(inputs: &AlgInputs, reverse: bool) -> SafePlanOutcome {
    let AlgInputs {
        robot,
        model,
        certifier,
        spheres,
        sensing_sigma_m,
        noise_free,
        candidate,
        tip,
        goal_pose,
        settings,
        cancel,
    } = *inputs;
    let t_total = Instant::now();
    let n = robot.dof();
    // Every link with collision geometry is bounded: the distance links by the model, the
    // others by the exact geometry ([`crate::whole_robot`]).
    let whole = WholeRobotModel::wrap(robot, model, sensing_sigma_m);
    let whole_cert = certifier.and_then(|c| WholeRobotModel::wrap(robot, c, sensing_sigma_m));
    let model: &dyn DistanceModel = whole.as_ref().map_or(model, |w| w as &dyn DistanceModel);
    let certifier: Option<&dyn DistanceModel> = whole_cert.as_ref().map(|w| w as &dyn DistanceModel).or(certifier);
    let new_planner = |model| Planner::new(robot, model, spheres, noise_free, settings);
    let mut planner = new_planner(model);
    // The certifier's own evaluations settle the ledger (see [`plan_safe_certified`]).
    let mut cert_planner = certifier.map(new_planner);
    let certified = cert_planner.is_some();
    let mut way = densify(candidate, settings.waypoint_spacing_rad);
    if reverse {
        way.reverse();
    }
    // The goal configuration: the candidate's end (the first waypoint when reversed).
    let goal_q = if reverse { way[0].clone() } else { way[way.len() - 1].clone() };
    let end_q = way[way.len() - 1].clone();
    let bounds = robot.group_bounds();
    let limited: Vec<bool> = robot.group().iter().map(|&j| robot.joints()[j].limits.is_some()).collect();
    let mut poses = robot.new_poses();
    let mut target_poses = robot.new_poses();
    let deterministic = ssdf_scene::CollisionWorld::new(noise_free, &[], 0.0);
    let mut check_poses = robot.new_poses();
    let mut jac = Matrix6xX::zeros(n);
    let mut q = way[0].clone();
    let mut path = vec![q.clone()];
    let mut waypoint_risk = vec![0.0];
    let mut spent = 0.0;
    let chain = if settings.risk_accounting == RiskAccounting::ChainPrevious {
        ChainBound::previous_only()
    } else {
        ChainBound::new()
    };
    let mut ledger = Ledger { chain, mode: settings.risk_accounting, budget: settings.risk_budget };
    let mut ccik_times = Vec::new();
    let mut pairs_total = 0usize;
    let d_diag = [
        settings.position_weight,
        settings.position_weight,
        settings.position_weight,
        settings.orientation_weight,
        settings.orientation_weight,
        settings.orientation_weight,
    ];
    let mut status = SafePlanStatus::GoalNotReached;
    let mut failed_step = None;
    let mut failure = None;
    let total_steps = way.len() - 1 + settings.max_goal_steps;
    // The goal configuration's clearances (the candidate ends there).
    robot.fk_unchecked(&goal_q, &mut target_poses);
    let goal_clearance = planner.clearances(&target_poses);
    // The start's own risk.
    robot.fk_unchecked(&q, &mut poses);
    let mut cur = planner.evaluate(&q, &poses, true);
    pairs_total += cur.pairs.len();
    match cert_planner.as_mut() {
        Some(c) => ledger.settle(&[], &c.evaluate(&q, &poses, false), &mut waypoint_risk, &mut spent, true),
        None => ledger.settle(&[], &cur, &mut waypoint_risk, &mut spent, false),
    };
    // Backtracking: a step whose new waypoint's fresh bound breaks the budget is retried from
    // the same waypoint with its risk allowance halved, up to MAX_RETRIES times.
    let mut shrink = 1.0;
    let mut retries = 0usize;
    let mut iterations = 0usize;
    loop {
        let i = path.len() - 1; // the current waypoint's index
        if i >= total_steps || iterations >= total_steps + 4 * MAX_RETRIES || cancel() {
            break;
        }
        iterations += 1;
        robot.fk_unchecked(&q, &mut poses);
        // Target: the next candidate waypoint's tip pose, then the goal pose.
        let following = i + 1 < way.len();
        let target = if following {
            robot.fk_unchecked(&way[i + 1], &mut target_poses);
            *target_poses.world_from_link(tip)
        } else {
            *goal_pose
        };
        let err = pose_error(poses.world_from_link(tip), goal_pose);
        let pos_err = (err[0] * err[0] + err[1] * err[1] + err[2] * err[2]).sqrt();
        let rot_err = (err[3] * err[3] + err[4] * err[4] + err[5] * err[5]).sqrt();
        // Reversed, after the candidate: within REVERSE_SNAP_RAD of the start, step onto it.
        let snap = reverse && !following && q.iter().zip(&end_q).all(|(a, b)| (a - b).abs() <= REVERSE_SNAP_RAD);
        if !following
            && !reverse
            && pos_err <= settings.goal_position_tolerance_m
            && rot_err <= settings.goal_orientation_tolerance_rad
        {
            status = SafePlanStatus::Solved;
            break;
        }
        let remaining = settings.risk_budget - spent;
        if remaining <= 0.0 {
            status = SafePlanStatus::Infeasible;
            failure = Some(SafePlanFailure::BudgetSpent);
            failed_step = Some(i);
            break;
        }
        let mut b = pose_error(poses.world_from_link(tip), &target);
        if !following && settings.goal_step_m > 0.0 {
            let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
            let scale = (settings.goal_step_m / norm(&b[..3]).max(1e-12))
                .min(settings.goal_step_rad / norm(&b[3..]).max(1e-12))
                .min(1.0);
            b.iter_mut().for_each(|x| *x *= scale);
        }
        let p_tip = Point3::from(poses.world_from_link(tip).translation.vector);
        robot.jacobian(&poses, tip, &p_tip, &mut jac);
        let j = DMatrix::from_column_slice(6, n, jac.as_slice());
        let (p_quad, p_lin) = if reverse && !following {
            // Joint-space tracking of the start: min Δqᵀ(w_q I)Δq + W‖Δq − (q_start − q)‖².
            let w = REVERSE_JOINT_WEIGHT;
            let p = DMatrix::from_diagonal_element(n, n, 2.0 * (settings.joint_weight + w));
            let lin = nalgebra::DVector::from_iterator(n, end_q.iter().zip(&q).map(|(a, b)| -2.0 * w * (a - b)));
            (p, lin)
        } else {
            let (mut p, mut lin) = CcikProblem::tracking(&vec![settings.joint_weight; n], &d_diag, &j, &b);
            if following && settings.candidate_weight > 0.0 {
                // + w_c‖q + Δq − q^c_{j+1}‖²: stay near the candidate's configuration.
                let w = settings.candidate_weight;
                for k in 0..n {
                    p[(k, k)] += 2.0 * w;
                    lin[k] -= 2.0 * w * (way[i + 1][k] - q[k]);
                }
            }
            (p, lin)
        };
        let mut lower = vec![0.0; n];
        let mut upper = vec![0.0; n];
        // A retried step also shrinks its trust box: its linearisation was too coarse.
        let tr = settings.trust_region * shrink;
        for k in 0..n {
            if limited[k] {
                lower[k] = (-tr).max(bounds[k].0 - q[k]).min(-1e-9);
                upper[k] = tr.min(bounds[k].1 - q[k]).max(1e-9);
            } else {
                lower[k] = -tr;
                upper[k] = tr;
            }
        }
        // Rows only for shapes closer than ROW_DISTANCE_M + tr/2: a heuristic reach for one step
        // (linearised rows are approximate anyway); no final path in the 50-problem benchmark
        // touched the table or itself (MC risk < 1 on all of them).
        let reach_all = tr * 0.5;
        let rows = planner.obstacle_rows(&poses, reach_all, &goal_clearance);
        // The step's allowance for its linearised Boole sum. Boole accounting: the remaining
        // budget. Chain accounting: the next waypoint pays only what its events add to the
        // chain, so its Boole sum may exceed the remaining budget by about the current
        // waypoint's own (already paid) sum; the fresh settlement below enforces the budget.
        let carry = match settings.risk_accounting {
            RiskAccounting::Boole => 0.0,
            RiskAccounting::Chain | RiskAccounting::ChainPrevious => cur.fresh_risk - cur.culled_mass,
        };
        let budget = ((remaining + carry) * shrink.max(0.25) - cur.culled_mass).max(0.0);
        let prob = CcikProblem {
            p_quad,
            p_lin,
            h: if following { settings.risk_weight } else { settings.goal_risk_weight },
            pairs: cur.pairs.clone(),
            lower,
            upper,
            rows,
            budget,
            bound: settings.bound,
        };
        let (dq, step_risk) = if snap {
            (end_q.iter().zip(&q).map(|(a, b)| a - b).collect::<Vec<f64>>(), 0.0)
        } else {
            let t0 = Instant::now();
            let sol = solve_ccik(&prob, &settings.ccik);
            ccik_times.push(t0.elapsed().as_secs_f64());
            if sol.status == CcikStatus::Infeasible {
                status = SafePlanStatus::Infeasible;
                failure = Some(SafePlanFailure::StepInfeasible);
                failed_step = Some(i);
                break;
            }
            (sol.dq, sol.risk)
        };
        // The box keeps a 1e-9 sliver beyond a limit the waypoint sits on (the barrier needs an
        // interior): clamp, so no waypoint leaves the joint limits.
        let q_new: Vec<f64> = q
            .iter()
            .zip(&dq)
            .enumerate()
            .map(|(k, (a, d))| if limited[k] { (a + d).clamp(bounds[k].0, bounds[k].1) } else { a + d })
            .collect();
        // The deterministic rows hold to first order only: a step whose segment touches a
        // noise-free obstacle or the robot itself (at the collision checker's resolution) is
        // retried with half the trust box, like one whose new waypoint breaks the budget.
        let accepted = deterministic.motion_valid(robot, &q, &q_new, &mut check_poses) && {
            robot.fk_unchecked(&q_new, &mut poses);
            let ev = planner.evaluate(&q_new, &poses, true);
            pairs_total += ev.pairs.len();
            // The states between q and q_new that `ssdf risk` checks (the segment as the
            // returned path holds it: reversed runs are returned end first), for the bound.
            let (from, to) = if reverse { (&q_new, &q) } else { (&q, &q_new) };
            let steps = match settings.bound_states {
                BoundStates::Checked => ssdf_scene::segment_steps(from, to, ssdf_scene::MOTION_RESOLUTION),
                BoundStates::Waypoints => 1,
            };
            let bounder = cert_planner.as_mut().unwrap_or(&mut planner);
            let between: Vec<Step> = (1..steps)
                .map(|i| {
                    let t = i as f64 / steps as f64;
                    let s: Vec<f64> = from.iter().zip(to.iter()).map(|(a, b)| a + t * (b - a)).collect();
                    robot.fk_unchecked(&s, &mut check_poses);
                    bounder.evaluate(&s, &check_poses, false)
                })
                .collect();
            robot.fk_unchecked(&q_new, &mut poses);
            // Provisional: the step's linearised bound; settled on the fresh evaluation.
            waypoint_risk.push(step_risk + cur.culled_mass);
            spent += step_risk + cur.culled_mass;
            let before = spent - waypoint_risk[waypoint_risk.len() - 1];
            let settled = match cert_planner.as_mut() {
                Some(c) => {
                    let end = c.evaluate(&q_new, &poses, false);
                    ledger.settle(&between, &end, &mut waypoint_risk, &mut spent, certified)
                }
                None => ledger.settle(&between, &ev, &mut waypoint_risk, &mut spent, false),
            };
            if settled {
                q = q_new;
                path.push(q.clone());
                cur = ev;
                true
            } else {
                // The new waypoint's fresh bound breaks the budget: drop it, so the path keeps
                // its bound within Δ.
                waypoint_risk.pop();
                spent = before;
                false
            }
        };
        if accepted && snap {
            status = SafePlanStatus::Solved;
            break;
        } else if accepted {
            shrink = 1.0;
            retries = 0;
        } else if snap {
            status = SafePlanStatus::Infeasible;
            failure = Some(SafePlanFailure::StartUnreachable);
            failed_step = Some(i);
            break;
        } else {
            if retries >= MAX_RETRIES {
                status = SafePlanStatus::Infeasible;
                failure = Some(SafePlanFailure::RetriesExhausted);
                failed_step = Some(i);
                break;
            }
            retries += 1;
            shrink *= 0.5;
        }
    }
    if status == SafePlanStatus::GoalNotReached {
        failure = Some(SafePlanFailure::StepLimit);
    }
    let model_error = planner.model_error.take().or_else(|| cert_planner.as_mut().and_then(|c| c.model_error.take()));
    if model_error.is_some() {
        status = SafePlanStatus::Infeasible;
        failure = Some(SafePlanFailure::ModelError);
    }
    if reverse {
        path.reverse();
        waypoint_risk.reverse();
        failed_step = failed_step.map(|f| path.len() - 1 - f.min(path.len() - 1));
    }
    let err = if reverse && status != SafePlanStatus::Solved {
        // The loose end (the first waypoint) against the start's tip pose.
        robot.fk_unchecked(&end_q, &mut target_poses);
        robot.fk_unchecked(&path[0], &mut poses);
        pose_error(poses.world_from_link(tip), target_poses.world_from_link(tip))
    } else {
        robot.fk_unchecked(&path[path.len() - 1], &mut poses);
        pose_error(poses.world_from_link(tip), goal_pose)
    };
    let steps = ccik_times.len();
    SafePlanOutcome {
        status,
        risk_bound: waypoint_risk.iter().sum(),
        path,
        waypoint_risk,
        failed_step,
        failure,
        final_position_error_m: (err[0] * err[0] + err[1] * err[1] + err[2] * err[2]).sqrt(),
        final_orientation_error_rad: (err[3] * err[3] + err[4] * err[4] + err[5] * err[5]).sqrt(),
        steps,
        model_time_s: planner.model_time + cert_planner.as_ref().map_or(0.0, |c| c.model_time),
        ccik_time_s: ccik_times.iter().sum(),
        ccik_step_times_s: ccik_times,
        total_time_s: t_total.elapsed().as_secs_f64(),
        mean_pairs_per_step: pairs_total as f64 / (steps.max(1)) as f64,
        reversed: reverse,
        model_error,
    }
}

/// The problem [`plan_safe_candidates`] plans: robot, distance model, scene, endpoints.
#[derive(Clone, Copy)]
pub struct SafePlanProblem<'a> {
    /// The robot.
    pub robot: &'a RobotModel,
    /// The stochastic distance model (network or oracle).
    pub model: &'a dyn DistanceModel,
    /// Settles the risk ledger instead of `model` where given ([`plan_safe_certified`]).
    pub certifier: Option<&'a dyn DistanceModel>,
    /// Sensed spheres (observed centre in the world, radius m).
    pub spheres: &'a [([f64; 3], f64)],
    /// The sensing σ of the spheres' centres (m, the problem's `sensing.sigma_m`): the links the
    /// model does not cover are bounded from the exact geometry with it ([`crate::whole_robot`]).
    pub sensing_sigma_m: f64,
    /// Noise-free obstacles (the table).
    pub noise_free: &'a [Obstacle],
    /// The candidate planner's collision world (sensed spheres at the candidate inflation).
    pub world: &'a ssdf_scene::CollisionWorld,
    /// Start configuration (planning group).
    pub start: &'a [f64],
    /// Goal configuration.
    pub goal: &'a [f64],
    /// The tip link whose pose Alg. 1 tracks.
    pub tip: usize,
    /// The goal pose of the tip.
    pub goal_pose: &'a Isometry3<f64>,
}

/// How [`plan_safe_candidates`] makes its candidates.
#[derive(Clone, Copy)]
pub struct CandidateOptions<'a> {
    /// A candidate already planned to the goal with `seed`, used where no straight approach is
    /// asked for or built; `None` = planned here when needed.
    pub first: Option<&'a [Vec<f64>]>,
    /// RRT-Connect seed of the first attempt (attempt k uses seed + k).
    pub seed: u64,
    /// Alg. 1 attempts (≥ 1).
    pub max_attempts: usize,
    /// RRT-Connect settings.
    pub rrt: &'a crate::RrtSettings,
    /// The straight approach to the goal, if wanted.
    pub approach: Option<&'a crate::ApproachSettings>,
}

/// Approach lengths of successive attempts of [`plan_safe_candidates`], as multiples of the
/// asked length (then repeated, with fresh seeds). Measured with exact geometry on the paper
/// set, one attempt each (`docs/RESULTS.md`): 0.12 m solved 18, 0.2 m 29, 0.3 m 25 of 50 —
/// different problems: their union solved 38.
pub const ATTEMPT_APPROACH_SCALES: [f64; 3] = [1.0, 1.5, 0.6];

/// Attempt k of [`plan_safe_candidates`] runs Alg. 1 with the risk weight h
/// ([`SafePlanSettings::risk_weight`]) times `ATTEMPT_RISK_WEIGHT_SCALES[k % 2]`: with the
/// approach scales' period of 3, six attempts try every pairing of the three approach lengths
/// and the two weights. The weight trades following the candidate against lowering the risk
/// each step sees; which one a problem needs near its budget's edge differs from problem to
/// problem. Chosen on 100 held-out generated problems (seeds 100..199, not the benchmark's
/// 0..49): alternating [1, 3] solved 47 and 48 of the two sets of 50 against 43 and 45 with one
/// weight for all attempts (`docs/RESULTS.md` point 4(m)).
pub const ATTEMPT_RISK_WEIGHT_SCALES: [f64; 2] = [1.0, 3.0];

/// The settings attempt `k` of [`plan_safe_candidates`] runs Alg. 1 with: `settings` with the
/// risk weight scaled by [`ATTEMPT_RISK_WEIGHT_SCALES`]`[k % 2]`.
pub fn attempt_settings(settings: &SafePlanSettings, k: usize) -> SafePlanSettings {
    SafePlanSettings {
        risk_weight: settings.risk_weight * ATTEMPT_RISK_WEIGHT_SCALES[k % ATTEMPT_RISK_WEIGHT_SCALES.len()],
        ..settings.clone()
    }
}

/// Default sphere-radius inflation of the world the proposed planner's candidates are planned
/// in (0.4 = radii × 1.4, the paper's 40 % baseline world): a candidate with clearance needs
/// fewer risk-lowering corrections from Alg. 1. Measured with exact geometry on the paper set
/// (`ssdf bench --model oracle --no-baselines --candidate-inflation X`, 50 problems, 6 attempts,
/// docs/RESULTS.md): X = 0 / 0.2 / 0.3 / 0.4 / 0.6 solved 49 / 50 / 50 / 50 / 50, mean
/// Monte-Carlo risk 0.016 each, total planning time p95 2.30 / 1.93 / 2.86 / 1.81 / 3.51 s
/// (0.3 and 0.6 before a collision-check speed-up, which lowered the others by ~0.1–0.3 s).
pub const CANDIDATE_INFLATION_DEFAULT: f64 = 0.4;

/// The world the proposed planner's candidates are planned in: the sensed spheres with radii ×
/// (1 + `inflation`), or, where the start or the goal configuration touches those inflated
/// spheres (a grasp goal beside its object: 30 of MotionBenchMaker's 50 `table_pick` goals
/// at 0.4, 16 even at 0), half that inflation, then none. Returns the world and the inflation
/// used. Inflation is a preference for clearance, never a reason to find no candidate: with 0
/// the endpoints may still be invalid, and RRT-Connect reports that.
pub fn candidate_world(
    robot: &RobotModel,
    noise_free: &[ssdf_scene::Obstacle],
    spheres: &[([f64; 3], f64)],
    start: &[f64],
    goal: &[f64],
    inflation: f64,
) -> (ssdf_scene::CollisionWorld, f64) {
    let mut poses = robot.new_poses();
    for inf in [inflation, 0.5 * inflation] {
        if inf <= 0.0 {
            break;
        }
        let w = ssdf_scene::CollisionWorld::new(noise_free, spheres, inf);
        if w.config_valid(robot, start, &mut poses) && w.config_valid(robot, goal, &mut poses) {
            return (w, inf);
        }
    }
    (ssdf_scene::CollisionWorld::new(noise_free, spheres, 0.0), 0.0)
}

/// An approach's states (pre-grasp first, goal last) and its tip travel (m).
type ApproachLine = (Vec<Vec<f64>>, f64);

/// Result of [`plan_safe_candidates`].
#[derive(Clone, Debug)]
pub struct CandidatesOutcome {
    /// The kept attempt: the first solved one, else the one ending nearest the goal; status
    /// [`SafePlanStatus::NoCandidate`] (path = the start) when RRT-Connect found no candidate.
    pub outcome: SafePlanOutcome,
    /// Its candidate path (empty without a candidate).
    pub candidate: Vec<Vec<f64>>,
    /// Status of the RRT-Connect run behind the kept candidate (the failed run's status when
    /// there is no candidate; `Solved` for a `first` passed in).
    pub candidate_status: crate::RrtStatus,
    /// Its RRT-Connect seed.
    pub seed: u64,
    /// Tip travel of the straight approach that ends the candidate (m), `None` when the
    /// candidate goes straight to the goal (no approach asked for, or it could not be built).
    pub approach_m: Option<f64>,
    /// Candidates tried (each with one Alg. 1 run, or two with [`PlanDirection::Both`] where the
    /// reversed run fails).
    pub attempts: usize,
    /// Why each failed attempt's Alg. 1 run stopped, in order (a run without a reason — no
    /// candidate — is left out).
    pub attempt_failures: Vec<SafePlanFailure>,
    /// Time spent here planning candidates: the approach, RRT-Connect runs (s).
    pub extra_candidate_time_s: f64,
    /// Time spent in Alg. 1 over all attempts (s).
    pub safe_time_s: f64,
    /// Wall-clock time of the whole call (s). Two attempts run at a time, so this may be less
    /// than `extra_candidate_time_s + safe_time_s`, which sum the durations of the attempts
    /// up to the one kept.
    pub wall_time_s: f64,
    /// The start configuration's own bound, every link (the planner's accounting, as its first
    /// waypoint): above Δ, the call returns [`SafePlanFailure::StartAboveBudget`] at once.
    pub start_bound: f64,
    /// The goal configuration's own bound, likewise ([`SafePlanFailure::GoalAboveBudget`]).
    pub goal_bound: f64,
}

/// The bounds of `p`'s start and goal configurations alone, over every link of the robot (the
/// model's links and the residual links from the exact geometry, [`crate::whole_robot`]), in
/// `settings`' accounting; the certifier's where `p` has one. `Err`: the model's error.
pub fn endpoint_bounds(p: &SafePlanProblem, settings: &SafePlanSettings) -> Result<(f64, f64), String> {
    let model = p.certifier.unwrap_or(p.model);
    let whole = WholeRobotModel::wrap(p.robot, model, p.sensing_sigma_m);
    let model: &dyn DistanceModel = whole.as_ref().map_or(model, |w| w as &dyn DistanceModel);
    let mut planner = Planner::new(p.robot, model, p.spheres, p.noise_free, settings);
    let bounds = (planner.state_bound(p.start), planner.state_bound(p.goal));
    match planner.model_error {
        Some(e) => Err(e),
        None => Ok(bounds),
    }
}

/// The outcome of a call that planned nothing: the start alone, status
/// [`SafePlanStatus::NoCandidate`], the tip's error from the goal pose at the start.
fn no_candidate(
    robot: &RobotModel,
    start: &[f64],
    tip: usize,
    goal_pose: &Isometry3<f64>,
    seed: u64,
    candidate_status: crate::RrtStatus,
) -> CandidatesOutcome {
    let mut poses = robot.new_poses();
    robot.fk_unchecked(start, &mut poses);
    let e = pose_error(poses.world_from_link(tip), goal_pose);
    CandidatesOutcome {
        outcome: SafePlanOutcome {
            status: SafePlanStatus::NoCandidate,
            path: vec![start.to_vec()],
            waypoint_risk: vec![0.0],
            risk_bound: 0.0,
            failed_step: None,
            failure: None,
            final_position_error_m: (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt(),
            final_orientation_error_rad: (e[3] * e[3] + e[4] * e[4] + e[5] * e[5]).sqrt(),
            steps: 0,
            model_time_s: 0.0,
            ccik_time_s: 0.0,
            ccik_step_times_s: Vec::new(),
            total_time_s: 0.0,
            mean_pairs_per_step: 0.0,
            reversed: false,
            model_error: None,
        },
        candidate: Vec::new(),
        candidate_status,
        seed,
        approach_m: None,
        attempts: 0,
        attempt_failures: Vec::new(),
        extra_candidate_time_s: 0.0,
        safe_time_s: 0.0,
        wall_time_s: 0.0,
        start_bound: 0.0,
        goal_bound: 0.0,
    }
}

/// Alg. 1 over up to `max_attempts` RRT-Connect candidates: the first planned with `seed`,
/// then fresh candidates with seeds `seed + 1`, `seed + 2`, … on `world`, until one is solved.
/// Alg. 1 is local: a candidate whose approach to the goal is risky fails where another
/// route may not. With `approach`, every attempt's candidate (the first included, planned
/// with `seed`) is RRT-Connect to the pre-grasp state followed by the straight approach of
/// [`crate::approach`], attempt k with the length scaled by [`ATTEMPT_APPROACH_SCALES`]`[k % 3]`
/// and Alg. 1's risk weight by [`ATTEMPT_RISK_WEIGHT_SCALES`]`[k % 2]` ([`attempt_settings`]);
/// a candidate straight to the goal (`first`, or planned here with `seed`) is used only where
/// the approach cannot be built or the first attempt finds no route to the pre-grasp state.
/// An RRT-Connect run that times out ends the attempts.
///
/// Two workers (`rayon::join`) take the attempts in order, each the next one not yet taken as
/// soon as it is free, so attempt 1 runs beside attempt 0 and a short attempt never waits for a
/// long one (an attempt's RRT-Connect run uses one core, its Alg. 1 about 1.2 of 2). An attempt
/// above the lowest one solved so far, or above an RRT-Connect timeout, is not started, or is
/// stopped at its next sample or waypoint; the results are read in attempt order, so the
/// outcome is the sequential one (test `concurrent_attempts_equal_sequential_ones`), and the
/// call returns as soon as the lowest solved attempt's predecessors are done.
/// [`CandidatesOutcome::wall_time_s`] is the call's wall-clock time (against attempts in
/// pairs that wait for each other: the same paths, paper-set p95 about 25 % lower;
/// `docs/RESULTS.md` point 5).
pub fn plan_safe_candidates(
    p: &SafePlanProblem,
    c: &CandidateOptions,
    settings: &SafePlanSettings,
) -> CandidatesOutcome {
    use rand::SeedableRng;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::{Mutex, OnceLock};
    let SafePlanProblem {
        robot,
        model,
        certifier,
        spheres,
        sensing_sigma_m,
        noise_free,
        world,
        start,
        goal,
        tip,
        goal_pose,
    } = *p;
    let wall = Instant::now();
    // The endpoints' own bounds, over every link: an endpoint above Δ is reported before any
    // planning (no path through it is within Δ by the planner's own bound).
    let (start_bound, goal_bound) = match endpoint_bounds(p, settings) {
        Ok(b) => b,
        Err(e) => {
            let mut b = no_candidate(robot, start, tip, goal_pose, c.seed, crate::RrtStatus::Solved);
            b.outcome.status = SafePlanStatus::Infeasible;
            b.outcome.failure = Some(SafePlanFailure::ModelError);
            b.outcome.model_error = Some(e);
            return b;
        }
    };
    let endpoint_failure = if start_bound > settings.risk_budget {
        Some(SafePlanFailure::StartAboveBudget)
    } else if goal_bound > settings.risk_budget {
        Some(SafePlanFailure::GoalAboveBudget)
    } else {
        None
    };
    if let Some(failure) = endpoint_failure {
        let mut b = no_candidate(robot, start, tip, goal_pose, c.seed, crate::RrtStatus::Solved);
        b.outcome.status = SafePlanStatus::Infeasible;
        b.outcome.failure = Some(failure);
        b.outcome.waypoint_risk = vec![start_bound];
        b.outcome.risk_bound = start_bound;
        b.start_bound = start_bound;
        b.goal_bound = goal_bound;
        b.wall_time_s = wall.elapsed().as_secs_f64();
        return b;
    }
    let n_attempts = c.max_attempts.max(1);
    // The approach states of each length in the schedule (the goal fixes them), built on
    // first use by whichever attempt needs them first: None inside = could not be built.
    // (`approach_states` runs no rayon jobs, so a worker never waits inside another's
    // initialisation on the same thread: a rayon thread that waits may run queued jobs, and a
    // second `get_or_init` of one slot on one thread would deadlock.)
    let approaches: Vec<OnceLock<Option<ApproachLine>>> =
        (0..ATTEMPT_APPROACH_SCALES.len()).map(|_| OnceLock::new()).collect();
    let approach_time = Mutex::new(0.0f64);
    let approach_for = |k: usize| -> Option<ApproachLine> {
        let a = c.approach?;
        let slot = k % ATTEMPT_APPROACH_SCALES.len();
        approaches[slot]
            .get_or_init(|| {
                let t = Instant::now();
                let a =
                    crate::ApproachSettings { distance_m: a.distance_m * ATTEMPT_APPROACH_SCALES[slot], ..a.clone() };
                let st = crate::approach_states(robot, world, tip, goal, goal_pose, &a)
                    .map(|st| (st.clone(), crate::approach::tip_travel_m(robot, tip, &st)));
                *approach_time.lock().expect("no panics inside") += t.elapsed().as_secs_f64();
                st
            })
            .clone()
    };
    // The lowest attempt solved so far, and the lowest whose RRT-Connect run hit its time limit
    // (the attempts after it would not have run): attempts above either are not needed.
    let solved_at = AtomicUsize::new(usize::MAX);
    let timeout_at = AtomicUsize::new(usize::MAX);
    let not_needed = |k: usize| solved_at.load(Ordering::Relaxed) < k || timeout_at.load(Ordering::Relaxed) < k;
    // Alg. 1 on a candidate, stopped early once its attempt is not needed.
    let alg1 = |k: usize, path: &[Vec<f64>], sk: &SafePlanSettings| -> SafePlanOutcome {
        plan_safe_cancellable(
            robot,
            model,
            certifier,
            spheres,
            sensing_sigma_m,
            noise_free,
            path,
            tip,
            goal_pose,
            sk,
            &|| not_needed(k),
        )
    };
    // Attempt k: RRT-Connect (seed + k) to the pre-grasp state of attempt k's approach (or to
    // the goal), then Alg. 1 on it. Independent of every other attempt (its own seed, shared
    // inputs read only), so attempts may run at once.
    let run_attempt = |k: usize, states: &Option<ApproachLine>| -> Attempt {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(c.seed + k as u64);
        let cancel = || not_needed(k);
        let out = match states {
            Some((st, _)) => {
                crate::approach::plan_to_approach_cancellable(robot, world, start, st, c.rrt, &mut rng, &cancel)
            }
            None => crate::rrt_connect::rrt_connect_cancellable(robot, world, start, goal, c.rrt, &mut rng, &cancel),
        };
        let extra = out.plan_time_s + out.simplify_time_s;
        if out.status != crate::RrtStatus::Solved {
            return Attempt { rrt_status: out.status, candidate: None, extra, safe: 0.0 };
        }
        let run = alg1(k, &out.path, &attempt_settings(settings, k));
        let safe = run.total_time_s;
        let approach_m = states.as_ref().map(|(_, m)| *m);
        Attempt { rrt_status: out.status, candidate: Some((out.path, approach_m, run)), extra, safe }
    };
    // Attempt 0; its candidate straight to the goal (`first`, or planned here with `seed`) where
    // the approach cannot be built or no route to its pre-grasp state is found.
    let first_attempt = || -> Attempt {
        let states = approach_for(0);
        let mut extra = 0.0;
        if states.is_some() {
            let a = run_attempt(0, &states);
            if a.candidate.is_some() {
                return a;
            }
            extra = a.extra;
        }
        let (path, status) = match c.first {
            Some(f) => (Some(f.to_vec()), crate::RrtStatus::Solved),
            None => {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(c.seed);
                let cancel = || not_needed(0);
                let out =
                    crate::rrt_connect::rrt_connect_cancellable(robot, world, start, goal, c.rrt, &mut rng, &cancel);
                extra += out.plan_time_s + out.simplify_time_s;
                ((out.status == crate::RrtStatus::Solved).then_some(out.path), out.status)
            }
        };
        let Some(path) = path else {
            return Attempt { rrt_status: status, candidate: None, extra, safe: 0.0 };
        };
        let run = alg1(0, &path, settings);
        let safe = run.total_time_s;
        Attempt { rrt_status: status, candidate: Some((path, None, run)), extra, safe }
    };
    // Two workers take the attempts in order, each the next one not yet taken, as soon as it is
    // free; an attempt above the lowest solved one (or above an RRT-Connect timeout) is not
    // started, or is stopped where it is. Results are read in attempt order below, exactly as if
    // the attempts had run one after the other.
    let next = AtomicUsize::new(0);
    let results: Vec<Mutex<Option<Attempt>>> = (0..n_attempts).map(|_| Mutex::new(None)).collect();
    let worker = || loop {
        let k = next.fetch_add(1, Ordering::Relaxed);
        if k >= n_attempts || not_needed(k) {
            return;
        }
        let a = if k == 0 { first_attempt() } else { run_attempt(k, &approach_for(k)) };
        if a.rrt_status == crate::RrtStatus::Timeout {
            timeout_at.fetch_min(k, Ordering::Relaxed);
        }
        if a.candidate.as_ref().is_some_and(|(_, _, o)| o.status == SafePlanStatus::Solved) {
            solved_at.fetch_min(k, Ordering::Relaxed);
        }
        *results[k].lock().expect("no panics inside") = Some(a);
    };
    rayon::join(worker, worker);
    let mut extra = *approach_time.lock().expect("no panics inside");
    let mut safe = 0.0;
    let mut best: Option<CandidatesOutcome> = None;
    let mut tried = 0;
    let mut failures = Vec::new();
    let mut last_status = crate::RrtStatus::Solved;
    for (kk, slot) in results.into_iter().enumerate() {
        // An RRT-Connect run that hit its time limit ends the attempts: the next seeds face the
        // same scene (MotionBenchMaker table_pick scene 25 spent 6 × 10 s without this).
        if last_status == crate::RrtStatus::Timeout {
            break;
        }
        let a = slot.into_inner().expect("no panics inside").expect("every attempt up to the first solved one ran");
        tried = kk + 1;
        extra += a.extra;
        safe += a.safe;
        last_status = a.rrt_status;
        let Some((cand, approach_m, out)) = a.candidate else { continue };
        failures.extend(out.failure);
        let solved = out.status == SafePlanStatus::Solved;
        // A reversed partial path does not start at the start: any forward one is kept first.
        let key = |o: &SafePlanOutcome| (o.reversed, o.final_position_error_m);
        let better = best.as_ref().is_none_or(|b| key(&out) < key(&b.outcome));
        if solved || better {
            best = Some(CandidatesOutcome {
                outcome: out,
                candidate: cand,
                candidate_status: crate::RrtStatus::Solved,
                seed: c.seed + kk as u64,
                approach_m,
                attempts: 0,
                attempt_failures: Vec::new(),
                extra_candidate_time_s: 0.0,
                safe_time_s: 0.0,
                wall_time_s: 0.0,
                start_bound: 0.0,
                goal_bound: 0.0,
            });
        }
        if solved {
            let mut b = best.expect("just set");
            b.attempts = kk + 1;
            b.start_bound = start_bound;
            b.goal_bound = goal_bound;
            b.attempt_failures = failures;
            b.extra_candidate_time_s = extra;
            b.safe_time_s = safe;
            b.wall_time_s = wall.elapsed().as_secs_f64();
            return b;
        }
    }
    let mut b = best.unwrap_or_else(|| no_candidate(robot, start, tip, goal_pose, c.seed, last_status));
    b.attempts = if b.candidate.is_empty() { 0 } else { tried };
    b.start_bound = start_bound;
    b.goal_bound = goal_bound;
    b.attempt_failures = failures;
    b.extra_candidate_time_s = extra;
    b.safe_time_s = safe;
    b.wall_time_s = wall.elapsed().as_secs_f64();
    b
}

/// One attempt of [`plan_safe_candidates`]: its RRT-Connect status, its candidate with the
/// approach's tip travel and its Alg. 1 run (none without a candidate), and its times (s).
struct Attempt {
    rrt_status: crate::RrtStatus,
    candidate: Option<(Vec<Vec<f64>>, Option<f64>, SafePlanOutcome)>,
    extra: f64,
    safe: f64,
}
