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
//!   evaluation counts them exactly (`docs/history.md` measures what this saves). (4)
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

mod alg1;
mod candidates;
mod evaluator;
mod settings;
mod tuning;

pub use alg1::*;
pub use candidates::*;
pub(crate) use evaluator::rigid_gradient;
use evaluator::*;
pub use settings::*;
pub use ssdf_scene::densify;
pub use tuning::*;
