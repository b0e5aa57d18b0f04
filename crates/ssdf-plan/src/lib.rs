//! # ssdf-plan
//!
//! Planning (§IV-B, §IV-C): the chance-constrained IK step as an exact convex program in Δq
//! ([`ccik`]), with the per-pair risk functions in [`tail`]. The entry point is
//! [`SafePlanner`] ([`planner`]): `SafePlanner::new(robot, source, config)?.plan(&problem)?`.

pub mod approach;
pub mod ccik;
pub mod chain;
pub mod error;
pub mod hierarchical;
pub mod oracle;
pub mod planner;
pub mod rrt_connect;
pub mod tail;
pub mod whole_robot;

pub use approach::{approach_states, candidate_with_approach, plan_to_approach, ApproachSettings};
pub use ccik::{boole_sum, solve_ccik, CcikProblem, CcikSettings, CcikSolution, CcikStatus, RiskPair};
pub use chain::{bvn_upper, ChainBound, ChainEvent, PendingWaypoint};
pub use error::PlanError;
pub use hierarchical::{
    attempt_settings, candidate_world, densify, endpoint_bounds, plan_safe, plan_safe_candidates, AlgRun, BoundStates,
    CandidateOptions, CandidatesOutcome, ChainNormals, PairSigma, PlanDirection, PlanScene, RiskAccounting,
    SafePlanFailure, SafePlanOutcome, SafePlanProblem, SafePlanSettings, SafePlanStatus, StepGradient,
    ATTEMPT_APPROACH_SCALES, ATTEMPT_RISK_WEIGHT_SCALES, CANDIDATES_DEFAULT, CANDIDATE_INFLATION_DEFAULT, GOAL_STEP_M,
    GOAL_STEP_RAD,
};
pub use oracle::OracleDistance;
pub use planner::{Certify, DistanceSource, PlanMethod, PlanReport, PlannerConfig, SafePlanner, SigmaSource};
pub use rrt_connect::{path_length, rrt_connect, simplify, RrtOutcome, RrtSettings, RrtStatus};
pub use tail::{erfc, normal_tail, RiskBound};
pub use whole_robot::{model_columns, residual_columns, residual_links, Column, WholeRobotModel};

/// The README's library example, compiled and run as a doctest (`cargo test --doc`).
#[cfg(doctest)]
#[doc = include_str!("../../../README.md")]
struct ReadmeExample;
