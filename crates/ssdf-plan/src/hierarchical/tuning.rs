//! The planner's tuned constants, in one place, each with the one-line reason for its value (the
//! measurements behind them: `docs/history.md`).

#[allow(unused_imports)] // the doc links below name the settings and the driver
use super::*;

/// Retries of a step whose new waypoint breaks the budget, each with half the trust box (and
/// the risk allowance down to a quarter): enough to step around a sphere, few enough to fail fast.
pub(super) const MAX_RETRIES: usize = 4;

/// Default [`SafePlanSettings::goal_step_m`] (m): short goal steps stop a path that lags its
/// candidate from closing the gap in a few high-risk jumps.
pub const GOAL_STEP_M: f64 = 0.03;

/// Default [`SafePlanSettings::goal_step_rad`] (rad): the rotation counterpart of [`GOAL_STEP_M`].
pub const GOAL_STEP_RAD: f64 = 0.15;

/// Step of the chain normals' forward differences (m): as accurate as central differences for
/// the correlations, at a third of the points.
pub(super) const NORMAL_STEP_M: f64 = 0.005;

/// Default [`SafePlanSettings::step_reach_m`] (m): one step along the candidate's spacing moves
/// the hand ~5–10 cm; pairs beyond are still counted at the new waypoint.
pub const STEP_REACH_M: f64 = 0.05;

/// Chain events get normals only on spheres with a pair whose tail is at least this; the others
/// are counted in full (at most ~2e-7 per waypoint on a paper problem).
pub(super) const NORMAL_TAIL: f64 = 1e-7;

/// A deterministic row's margin never exceeds the goal configuration's own clearance minus this
/// (m): a grasp goal may sit closer to the table than the obstacle margin.
pub(super) const GOAL_CLEARANCE_SLACK_M: f64 = 1e-3;

/// Deterministic rows are added for shapes closer than this plus the step's reach (m): the
/// linearised clearance rows of the shapes a step can reach.
pub(super) const ROW_DISTANCE_M: f64 = 0.03;

/// Approach lengths of successive attempts of [`plan_safe_candidates`], as multiples of the
/// asked length (then repeated, with fresh seeds): different problems need different lengths.
pub const ATTEMPT_APPROACH_SCALES: [f64; 3] = [1.0, 1.5, 0.6];

/// Attempt k runs Alg. 1 with the risk weight h ([`SafePlanSettings::risk_weight`]) times
/// `ATTEMPT_RISK_WEIGHT_SCALES[k % 2]`: with the approach scales' period of 3, six attempts try
/// every pairing; which weight a problem near its budget's edge needs differs (chosen on held-out
/// problems 100..199).
pub const ATTEMPT_RISK_WEIGHT_SCALES: [f64; 2] = [1.0, 3.0];

/// Default sphere-radius inflation of the world the candidates are planned in (0.4 = radii ×
/// 1.4, the paper's 40 % baseline world): a candidate with clearance needs fewer risk-lowering
/// corrections from Alg. 1.
pub const CANDIDATE_INFLATION_DEFAULT: f64 = 0.4;

/// Default Alg. 1 attempts ([`crate::PlannerConfig::candidates`]): each attempt after the first
/// runs only where the ones before failed, so more attempts cost time only on hard problems.
pub const CANDIDATES_DEFAULT: usize = 6;
