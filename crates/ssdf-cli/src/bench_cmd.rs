//! `ssdf bench`: the paper's experiment on a problem set.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use ssdf_bench::{run_problem, write_outputs, BenchSettings};
use ssdf_model::NeuralSdf;
use ssdf_plan::{DistanceSource, SafePlanner};
use ssdf_robot::RobotModel;
use ssdf_scene::{from_mbm, generate, CoveringSettings, GenerateOutcome, GeneratorSettings, Problem};

use crate::model_cmd::default_model_dir;

/// Problem sets.
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum Set {
    /// Generated tabletop problems with the paper's perturbations (seeds first..first + count).
    Paper,
    /// MotionBenchMaker table_pick (needs the shared problems or --mbm-dir).
    MbmTablePick,
    /// MotionBenchMaker table_under_pick.
    MbmTableUnderPick,
    /// Problem files in a folder (`--problems`): every `*.json` there, in name order, as
    /// `ssdf scene generate` and `ssdf scene from-mbm` write them (the built-in Fetch).
    Dir,
}

/// Sensing noise σ (m) of the built-in sets: the generator's default (the paper's 2 cm) and the
/// one MotionBenchMaker scenes are imported with.
const BUILT_IN_SIGMA_M: f64 = 0.02;

/// The `--set` value's name, as typed.
fn set_name(s: Set) -> String {
    s.to_possible_value().map(|v| v.get_name().to_string()).unwrap_or_default()
}

/// Arguments of `ssdf bench`.
///
/// Example: ssdf bench --set paper --count 50 --out results/paper
///          ssdf bench --set paper --first 200 --count 100 --out results/held-out
///          ssdf bench --set mbm-table-pick --count 10 --mbm-dir ../shared/benchmarks/motionbenchmaker-fetch --out results/mbm
///          ssdf bench --set dir --problems my-problems/ --out results/mine
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct BenchArgs {
    /// Problem set.
    #[arg(long, value_enum, default_value_t = Set::Paper)]
    set: Set,
    /// Problems (default 50; with `--set dir`, every file from `--first` on).
    #[arg(long)]
    count: Option<usize>,
    /// The first problem: the paper set's generator seed, the MotionBenchMaker scene number − 1,
    /// or the position in `--problems`' name order. `--first 200 --count 100` benchmarks
    /// generated problems outside the paper set (0..49) that no default was chosen on.
    #[arg(long, default_value_t = 0)]
    first: usize,
    /// With `--set dir`: the folder of problem files (`*.json`).
    #[arg(long, value_name = "DIR")]
    problems: Option<PathBuf>,
    /// Risk budget of the proposed planner.
    #[arg(long, default_value_t = 0.1)]
    risk: f64,
    /// Monte-Carlo samples per path.
    #[arg(long, default_value_t = 20_000)]
    samples: usize,
    /// Seed of the planners and Monte-Carlo.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Model folder for the proposed planner (default: the shipped models/fetch), or `oracle`
    /// (exact robot geometry, σ = 2 cm: the planner with a perfect model).
    #[arg(long, value_name = "DIR")]
    model: Option<PathBuf>,
    /// Skip the proposed planner (baselines only).
    #[arg(long)]
    no_proposed: bool,
    /// Skip the inflated baselines (the proposed planner only).
    #[arg(long, conflicts_with = "no_proposed")]
    no_baselines: bool,
    /// Margin (m) subtracted from the network's distances in the proposed planner (its own error
    /// near contact; default 0 = the paper's formulation, see `ssdf plan --model-margin`).
    #[arg(long)]
    model_margin: Option<f64>,
    /// What bounds the proposed planner's risk: `model` (the paper) or `exact` (the robot's
    /// exact geometry settles the bound, the model chooses the steps; see `ssdf plan --certify`).
    #[arg(long, value_enum, default_value_t = crate::plan_cmd::CertifyArg::Model)]
    certify: crate::plan_cmd::CertifyArg,
    /// How the proposed planner adds up waypoint risks (auto = chain: Hunter's bound; boole:
    /// the paper's sum).
    #[arg(long, value_enum, default_value_t = crate::plan_cmd::AccountingArg::Auto)]
    risk_accounting: crate::plan_cmd::AccountingArg,
    /// Which end of each candidate the proposed planner starts from (auto: reverse with a
    /// network, both with `--model oracle`; both: from the goal back, then from the start where
    /// that fails; see `ssdf plan --direction`).
    #[arg(long, value_enum, default_value_t = crate::plan_cmd::DirectionArg::Auto)]
    direction: crate::plan_cmd::DirectionArg,
    /// Alg. 1 attempts for the proposed planner, until one is solved: attempt k plans a fresh
    /// RRT-Connect candidate (seed + k) ending with the straight approach at 1, 1.5, 0.6 × the
    /// `--approach` length (repeating).
    #[arg(long, default_value_t = crate::plan_cmd::CANDIDATES_DEFAULT)]
    candidates: usize,
    /// The proposed planner's candidates end with a straight approach of this length (m) along
    /// the tool's approach axis (the problem's, else the robot's) in the goal's orientation; 0 = RRT-Connect straight to the goal.
    #[arg(long, default_value_t = crate::plan_cmd::APPROACH_DEFAULT_M)]
    approach: f64,
    /// Sphere radius inflation of the world the proposed planner's candidates are planned in
    /// (0.4 = radii × 1.4; 0 = the sensed spheres, the paper; see `ssdf plan --candidate-inflation`).
    #[arg(long, default_value_t = ssdf_plan::CANDIDATE_INFLATION_DEFAULT)]
    candidate_inflation: f64,
    /// The proposed planner's settings (as `ssdf plan`'s).
    #[command(flatten)]
    overrides: crate::plan_cmd::PlannerOverrides,
    /// Folder holding table_pick_fetch/ and table_under_pick_fetch/.
    #[arg(long, value_name = "DIR", default_value = "../shared/benchmarks/motionbenchmaker-fetch")]
    mbm_dir: PathBuf,
    /// Output folder.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
}

/// Runs `ssdf bench`.
pub fn run(a: BenchArgs) -> Result<()> {
    if a.count == Some(0) || a.samples == 0 {
        bail!("--count and --samples must be at least 1");
    }
    let robot = RobotModel::fetch();
    // `--set dir`: every problem read (and checked) before anything runs or is written.
    let loaded = match (a.set, &a.problems) {
        (Set::Dir, Some(dir)) => Some(read_problem_dir(dir, a.first, a.count)?),
        (Set::Dir, None) => bail!("--set dir needs --problems DIR (a folder of problem files)"),
        (_, Some(_)) => bail!("--problems is read with --set dir only (got --set {})", set_name(a.set)),
        (_, None) => None,
    };
    let count = match &loaded {
        Some(l) => l.len(),
        None => a.count.unwrap_or(50),
    };
    let source = if a.no_proposed {
        None
    } else {
        let dir = a.model.clone().unwrap_or_else(default_model_dir);
        if dir.as_os_str() == "oracle" {
            // The exact geometry with each problem's own σ.
            Some(DistanceSource::ExactGeometry)
        } else {
            let m = NeuralSdf::load(&dir).with_context(|| format!("--model {}", dir.display()))?;
            // Every problem's σ against the model's, before anything runs: the generated and
            // MotionBenchMaker sets sense with σ = 2 cm, problem files with their own.
            match &loaded {
                Some(l) => {
                    for p in l {
                        m.check_sigma(p.sensing.sigma_m())
                            .with_context(|| format!("--model {} with problem {}", dir.display(), p.name))?;
                    }
                }
                None => m.check_sigma(BUILT_IN_SIGMA_M).with_context(|| format!("--model {}", dir.display()))?,
            }
            Some(DistanceSource::Network(Box::new(m)))
        }
    };
    let family = match a.set {
        Set::MbmTablePick => Some("table_pick_fetch"),
        Set::MbmTableUnderPick => Some("table_under_pick_fetch"),
        Set::Paper | Set::Dir => None,
    };
    if let Some(f) = family {
        if !a.mbm_dir.join(f).is_dir() {
            bail!(
                "--mbm-dir {}: no {f}/ folder (pass the folder holding the MotionBenchMaker problems)",
                a.mbm_dir.display()
            );
        }
    }
    let settings = BenchSettings {
        risk_budget: a.risk,
        mc_samples: a.samples,
        seed: a.seed,
        proposed: !a.no_proposed,
        inflations: if a.no_baselines { Vec::new() } else { BenchSettings::default().inflations },
        model_margin_m: a.model_margin.unwrap_or(BenchSettings::default().model_margin_m),
        risk_accounting: a.risk_accounting.setting(),
        candidates: a.candidates,
        approach_m: a.approach,
        direction: a.direction.setting(a.model.as_deref() == Some(std::path::Path::new("oracle"))),
        candidate_inflation: a.candidate_inflation,
        certify_exact: a.certify == crate::plan_cmd::CertifyArg::Exact
            && a.model.as_deref() != Some(std::path::Path::new("oracle")),
        spacing_rad: a.overrides.spacing,
        trust_region: a.overrides.trust_region,
        risk_weight: a.overrides.risk_weight,
        candidate_weight: a.overrides.candidate_weight,
        chain_normals: a.overrides.chain_normals.map(crate::plan_cmd::NormalsArg::setting),
        step_gradient: a.overrides.step_gradient.map(crate::plan_cmd::GradientArg::setting),
        sensing_sigma: a.overrides.sigma_source == Some(crate::plan_cmd::SigmaSourceArg::Sensing),
        bound_states: a.overrides.bound_states.map(crate::plan_cmd::BoundStatesArg::setting),
    };
    if settings.candidates == 0 {
        bail!("--candidates must be ≥ 1");
    }
    if !(settings.model_margin_m.is_finite() && settings.model_margin_m >= 0.0) {
        bail!("--model-margin must be ≥ 0 m, got {}", settings.model_margin_m);
    }
    let config = settings.planner_config();
    config.validate().context(
        "planner settings (--risk, --candidate-inflation, --approach, --candidates, --spacing, --trust-region, \
         --risk-weight, --candidate-weight, --model-margin)",
    )?;
    let planner = match source {
        Some(source) => Some(
            SafePlanner::new(robot.clone(), source, config)
                .with_context(|| format!("--model {}", a.model.as_deref().unwrap_or(&default_model_dir()).display()))?,
        ),
        None => None,
    };
    std::fs::create_dir_all(&a.out).with_context(|| format!("--out: cannot create {}", a.out.display()))?;
    let bar = ProgressBar::new(count as u64);
    bar.set_style(
        ProgressStyle::with_template("bench [{bar:30}] {pos}/{len} problems ({eta} left)")
            .expect("template")
            .progress_chars("=> "),
    );
    let t0 = Instant::now();
    let mut rows = Vec::new();
    for n in 0..count {
        let i = a.first + n;
        let problem: Problem = match (family, &loaded) {
            (_, Some(l)) => l[n].clone(),
            (None, None) => {
                match generate(&robot, i as u64, &GeneratorSettings { sigma_m: BUILT_IN_SIGMA_M, ..Default::default() })
                {
                    GenerateOutcome::Generated(p, _) => *p,
                    GenerateOutcome::Failed { last_reason, .. } => bail!("generator seed {i}: {last_reason}"),
                }
            }
            (Some(f), None) => {
                let d = a.mbm_dir.join(f);
                from_mbm(
                    &robot,
                    &d.join(format!("scene{:04}.yaml", i + 1)),
                    &d.join(format!("request{:04}.yaml", i + 1)),
                    BUILT_IN_SIGMA_M,
                    &CoveringSettings::default(),
                    i as u64,
                )?
            }
        };
        let new = run_problem(&robot, planner.as_ref(), &problem, &settings)?;
        if !std::io::stderr().is_terminal() {
            // No progress bar without a terminal (logs, CI): one line per problem instead.
            let brief: Vec<String> =
                new.iter().map(|r| format!("{} {} {:.3}", r.method, r.status, r.mc_risk)).collect();
            eprintln!(
                "[{}/{}] {} ({:.0} s): {}",
                n + 1,
                count,
                problem.name,
                t0.elapsed().as_secs_f64(),
                brief.join(", ")
            );
        }
        rows.extend(new);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let header = format!(
        "Set `{}`{}, {} problems{}, Δ = {}, {} Monte-Carlo samples per path, seed {}; built-in Fetch; proposed: model {}, model margin {} m, {:?} risk accounting, risk certified by {}, up to {} candidates, approach {} m, candidate inflation {}; {:.0} s in all on this machine.",
        set_name(a.set),
        a.problems.as_ref().map_or(String::new(), |d| format!(" ({})", d.display())),
        count,
        if a.first > 0 { format!(" from number {}", a.first) } else { String::new() },
        a.risk,
        a.samples,
        a.seed,
        a.model.as_deref().map_or("models/fetch (shipped)".to_string(), |m| m.display().to_string()),
        settings.model_margin_m,
        settings.risk_accounting,
        if settings.certify_exact { "the exact geometry" } else { "the model" },
        settings.candidates,
        settings.approach_m,
        settings.candidate_inflation,
        t0.elapsed().as_secs_f64()
    );
    let overrides: Vec<String> = [
        ("waypoint spacing", settings.spacing_rad, "rad"),
        ("trust region", settings.trust_region, "rad"),
        ("risk weight h", settings.risk_weight, ""),
        ("candidate weight", settings.candidate_weight, "per rad²"),
    ]
    .iter()
    .filter_map(|(name, v, unit)| v.map(|v| format!("{name} {v} {unit}").trim_end().to_string()))
    .chain(settings.chain_normals.map(|n| format!("chain normals from the {}", crate::plan_cmd::snake(&n))))
    .chain(settings.step_gradient.map(|g| format!("step gradient {}", crate::plan_cmd::snake(&g))))
    .chain(settings.sensing_sigma.then(|| "every pair's σ = the problem's sensing σ".to_string()))
    .chain(
        (settings.bound_states == Some(ssdf_plan::BoundStates::Waypoints))
            .then(|| "bound over the waypoints only (approximate)".to_string()),
    )
    .collect();
    let header = if overrides.is_empty() {
        header
    } else {
        format!("{header} Planner settings changed from their defaults: {}.", overrides.join(", "))
    };
    write_outputs(&a.out, &rows, &header, a.risk)?;
    eprintln!(
        "wrote raw.csv, summary.md, risk_cdf.png, calibration.png to {} ({:.0} s)",
        a.out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The problem files of `--set dir`: every `*.json` in `dir`, in name order, from position
/// `first`, at most `count`; each read and checked (a file that is not a problem of the
/// built-in Fetch is an error naming it).
fn read_problem_dir(dir: &std::path::Path, first: usize, count: Option<usize>) -> Result<Vec<Problem>> {
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("--problems {}: cannot read the folder", dir.display()))?;
    let mut files: Vec<PathBuf> = Vec::new();
    for e in entries {
        let p = e.with_context(|| format!("--problems {}", dir.display()))?.path();
        if p.is_file() && p.extension().is_some_and(|x| x == "json") {
            files.push(p);
        }
    }
    files.sort();
    if files.is_empty() {
        bail!("--problems {}: no problem files (*.json) there", dir.display());
    }
    if first >= files.len() {
        bail!("--first {first}: --problems {} holds {} problem files", dir.display(), files.len());
    }
    let take = count.unwrap_or(usize::MAX);
    files
        .iter()
        .skip(first)
        .take(take)
        .map(|f| {
            let p = Problem::read(f).context("--problems")?;
            if p.robot != ssdf_scene::RobotSpec::fetch() {
                bail!(
                    "{}: robot {}; `ssdf bench` plans for the built-in Fetch (plan other robots with `ssdf plan`)",
                    f.display(),
                    p.robot
                );
            }
            Ok(p)
        })
        .collect()
}
