//! The planner's options shared by `ssdf plan` and `ssdf bench`: their value enums, the
//! overrides of the Alg. 1 settings, and the defaults.

use clap::{Args, ValueEnum};
use ssdf_plan::{ChainNormals, RiskAccounting, SafePlanSettings, SigmaSource, StepGradient};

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
    /// `chain` (the default's name, kept for scripts that pass it).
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

/// What settles the proposed planner's risk bound ([`ssdf_plan::Certify`]).
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum CertifyArg {
    /// The distance model (`--model`) both chooses the steps and bounds their risk (the paper).
    Model,
    /// The model chooses the steps; the robot's exact geometry with the problem's σ bounds
    /// every waypoint's risk (a no-op with `--model oracle`).
    Exact,
}

/// Which end Alg. 1 starts from ([`ssdf_plan::PlanDirection`]).
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum DirectionArg {
    /// `reverse` with a network, `both` with `--model oracle`.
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

/// Overrides of the proposed planner's settings, shared by `ssdf plan` and `ssdf bench`
/// (`None` = [`ssdf_plan::PlannerConfig::default`]'s).
#[derive(Args, Clone, Debug, Default)]
pub struct PlannerOverrides {
    /// Waypoint spacing of the densified candidate (rad; default 0.15).
    #[arg(long, help_heading = "Tuning")]
    pub spacing: Option<f64>,
    /// Trust region per CCIK step (rad; default 0.15).
    #[arg(long, help_heading = "Tuning")]
    pub trust_region: Option<f64>,
    /// Weight h of each step's risk while following the candidate (default 3000).
    ///
    /// Attempt k of `--candidates` uses h × 1, 3, 1, 3, …
    #[arg(long, help_heading = "Tuning")]
    pub risk_weight: Option<f64>,
    /// Pull towards the candidate's configurations (per rad²; default 30, 0 = the paper).
    ///
    /// 0 is the paper's tip-pose tracking only, which leaves the arm's redundancy free.
    #[arg(long, help_heading = "Tuning")]
    pub candidate_weight: Option<f64>,
    /// Where the chain bound's unit normals come from (default geometry).
    ///
    /// The normals set the correlation of two events of one sphere; the events' probabilities
    /// always come from the model. `geometry`: the robot's exact link geometry; `model`: the
    /// model's μ. The same with `--model oracle`.
    #[arg(long, value_enum, help_heading = "Tuning")]
    pub chain_normals: Option<NormalsArg>,
    /// How each CCIK step's ∂μ/∂q is taken (default geometry).
    ///
    /// `geometry`: the rigid-body chain rule −n̂ᵀJ_link(x), n̂ the robot's exact link normal at
    /// the sensed centre; `rigid`: the same with n̂ = ∇ₓμ/|∇ₓμ| from the model; `model`: the
    /// model's own ∂μ/∂q (the paper). Each pair's μ and σ always come from the model, and the
    /// bound never depends on the gradient.
    #[arg(long, value_enum, help_heading = "Tuning")]
    pub step_gradient: Option<GradientArg>,
    /// Which σ every pair's tail uses, in the steps and the bound (default model).
    ///
    /// `model`: the stochastic SDF's σ head (the paper), which also carries the network's own
    /// error; `sensing`: the problem's sensing σ with the network's μ, which trusts that μ.
    #[arg(long, value_enum, help_heading = "Risk bound")]
    pub sigma_source: Option<SigmaSourceArg>,
    /// Which states the bound covers (default checked).
    ///
    /// `checked`: every state `ssdf risk` checks, the waypoints and the states between them at
    /// 1/32 rad; `waypoints`: the waypoints only (the paper's sum; faster, but approximate for
    /// what `ssdf risk` measures). Recorded as `bound_states`.
    #[arg(long, value_enum, help_heading = "Risk bound")]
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

/// Default of `--approach` (m) on `plan` and `bench`.
pub const APPROACH_DEFAULT_M: f64 = ssdf_plan::approach::DEFAULT_DISTANCE_M;

/// Default Alg. 1 attempts of the proposed planner ([`ssdf_plan::PlannerConfig::default`]'s).
pub const CANDIDATES_DEFAULT: usize = ssdf_plan::CANDIDATES_DEFAULT;

impl PlannerOverrides {
    /// Applies the overrides to `alg`.
    pub fn apply(&self, alg: &mut SafePlanSettings) {
        if let Some(v) = self.spacing {
            alg.waypoint_spacing_rad = v;
        }
        if let Some(v) = self.trust_region {
            alg.trust_region = v;
        }
        if let Some(v) = self.risk_weight {
            alg.risk_weight = v;
        }
        if let Some(v) = self.candidate_weight {
            alg.candidate_weight = v;
        }
        if let Some(v) = self.chain_normals {
            alg.chain_normals = v.setting();
        }
        if let Some(v) = self.step_gradient {
            alg.step_gradient = v.setting();
        }
        if let Some(v) = self.bound_states {
            alg.bound_states = v.setting();
        }
    }

    /// The σ source asked for (`None`: the config's default).
    pub fn sigma_source(&self) -> Option<SigmaSource> {
        self.sigma_source.map(|s| match s {
            SigmaSourceArg::Model => SigmaSource::Model,
            SigmaSourceArg::Sensing => SigmaSource::Sensing,
        })
    }
}

/// `X,Y,Z` → an approach axis.
pub fn parse_axis(text: &str) -> std::result::Result<[f64; 3], String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|e| format!("{e}"))?;
    match v[..] {
        [x, y, z] if ssdf_robot::unit_axis([x, y, z]).is_some() => Ok([x, y, z]),
        _ => Err(format!("'{text}': three finite numbers X,Y,Z, not all zero")),
    }
}

/// `", risk bound B"` for the summary line: a bound above 1 says only that (a probability is at
/// most 1), and one over the waypoints only says it is approximate.
pub fn describe_bound(r: f64, states: Option<&str>) -> String {
    let approx = if states == Some("waypoints") { " (waypoints only: approximate)" } else { "" };
    if r >= 1.0 {
        format!(", risk bound 1 (the sum of its terms is {r:.3}: no information){approx}")
    } else {
        format!(", risk bound {r:.4}{approx}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ssdf_plan::PlannerConfig;

    /// The defaults: chain accounting for every model; from the goal back only with a
    /// network, both directions with exact geometry; the CLI's defaults are the library's.
    #[test]
    fn auto_defaults_resolve_per_model() {
        assert_eq!(AccountingArg::Auto.setting(), RiskAccounting::Chain);
        assert_eq!(AccountingArg::Boole.setting(), RiskAccounting::Boole);
        assert_eq!(DirectionArg::Auto.setting(false), ssdf_plan::PlanDirection::Reverse);
        assert_eq!(DirectionArg::Auto.setting(true), ssdf_plan::PlanDirection::Both);
        assert_eq!(DirectionArg::Forward.setting(false), ssdf_plan::PlanDirection::Forward);
        assert_eq!(SafePlanSettings::default().model_margin_m, 0.0);
        let d = PlannerConfig::default();
        assert_eq!(d.candidates, CANDIDATES_DEFAULT);
        assert_eq!(d.approach_m, APPROACH_DEFAULT_M);
        assert_eq!(d.alg.risk_accounting, AccountingArg::Auto.setting());
    }
}
