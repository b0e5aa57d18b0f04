//! The paper's accuracy protocol (§V-A): distances between the robot links and random points,
//! evaluated at the waypoints of random discretised joint-space paths; mean absolute error of μ
//! against the true distance and of σ against the sensor's true σ, per link, split near/far.

use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use ssdf_robot::RobotModel;

use crate::infer::{DistanceEval, NeuralSdf};
use crate::ModelError;

/// Evaluation settings.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct EvalSettings {
    /// Random paths (the paper: 1000).
    pub n_paths: usize,
    /// Waypoints per path (the paper's Fig. 2: 500).
    pub waypoints: usize,
    /// Points per path (uniform in the dataset's workspace box).
    pub points_per_path: usize,
    /// A distance with |d| ≤ this is "near" (m).
    pub near_threshold_m: f64,
    /// Seed.
    pub seed: u64,
}

impl Default for EvalSettings {
    fn default() -> Self {
        Self { n_paths: 1000, waypoints: 500, points_per_path: 1, near_threshold_m: 0.1, seed: 1 }
    }
}

impl EvalSettings {
    /// Checks the fields.
    pub fn validate(&self) -> Result<(), ModelError> {
        if self.n_paths == 0 || self.waypoints < 2 || self.points_per_path == 0 {
            return Err(ModelError::Settings {
                field: "eval",
                message: "need ≥ 1 path, ≥ 2 waypoints, ≥ 1 point".into(),
            });
        }
        if !(self.near_threshold_m.is_finite() && self.near_threshold_m > 0.0) {
            return Err(ModelError::Settings { field: "near_threshold_m", message: "must be positive".into() });
        }
        Ok(())
    }
}

/// Errors for one link.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LinkEval {
    /// Link name.
    pub link: String,
    /// Mean |μ − d| (m), all evaluations.
    pub mean_mae_m: f64,
    /// Mean |σ − σ_true| (m).
    pub std_mae_m: f64,
    /// Mean |μ − d| for |d| ≤ near threshold.
    pub near_mean_mae_m: f64,
    /// Mean |σ − σ_true| near.
    pub near_std_mae_m: f64,
    /// Mean |μ − d| far.
    pub far_mean_mae_m: f64,
    /// Mean |σ − σ_true| far.
    pub far_std_mae_m: f64,
    /// 99th percentile of |μ − d| near (m).
    #[serde(default)]
    pub near_p99_mean_err_m: f64,
    /// Near evaluations.
    pub n_near: usize,
    /// Far evaluations.
    pub n_far: usize,
}

/// One path's profiles, for the Fig. 2-style plot.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct PathProfile {
    /// The point (base frame, m).
    pub point: [f64; 3],
    /// Per link (same order as `links`): true distance at each waypoint.
    pub true_distance_m: Vec<Vec<f64>>,
    /// Predicted μ.
    pub mean_m: Vec<Vec<f64>>,
    /// Predicted σ.
    pub std_m: Vec<Vec<f64>>,
}

/// The evaluation result.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct EvalReport {
    /// Settings used.
    pub settings: EvalSettings,
    /// The sensor σ the model should predict (m).
    pub true_sigma_m: f64,
    /// (path, waypoint, point) evaluations per link.
    pub n_evaluations: usize,
    /// Per-link figures.
    pub links: Vec<LinkEval>,
    /// The example path (the one whose gripper distance varies most).
    pub example: PathProfile,
}

/// The `p` quantile of `v` (nearest rank; NaN when empty).
fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

/// Runs the protocol. `workspace` is the box points are drawn from (the dataset's).
pub fn evaluate(
    model: &NeuralSdf,
    robot: &RobotModel,
    true_sigma_m: f64,
    workspace: ([f64; 3], [f64; 3]),
    settings: &EvalSettings,
) -> Result<EvalReport, ModelError> {
    settings.validate()?;
    let model = &model.clone().for_robot(robot)?;
    let links = robot.distance_links().to_vec();
    let k = links.len();
    let n = robot.dof();
    let w = settings.waypoints;
    // The link whose distance variation picks the example path: the gripper if present.
    let g = links.iter().position(|&l| robot.links()[l].name == "gripper_link").unwrap_or(k - 1);
    struct PathOut {
        abs_mu: Vec<(f64, f64, bool)>, // per (waypoint, point, link): |μ−d|, |σ−σ*|, near
        profile: PathProfile,
        range: f64,
    }
    let per_path: Vec<Result<PathOut, ModelError>> = (0..settings.n_paths)
        .into_par_iter()
        .map(|pi| {
            let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
            rng.set_stream(pi as u64);
            let mut a = vec![0.0; n];
            let mut b = vec![0.0; n];
            robot.sample_configuration(&mut rng, &mut a);
            robot.sample_configuration(&mut rng, &mut b);
            let qs: Vec<f64> = (0..w)
                .flat_map(|i| {
                    let t = i as f64 / (w - 1) as f64;
                    a.iter().zip(&b).map(move |(x, y)| x + t * (y - x)).collect::<Vec<_>>()
                })
                .collect();
            let mut poses = robot.new_poses();
            let mut abs_mu = Vec::with_capacity(w * k * settings.points_per_path);
            let mut profile = None;
            let mut range = 0.0;
            for _ in 0..settings.points_per_path {
                let (lo, hi) = workspace;
                let p = [rng.gen_range(lo[0]..hi[0]), rng.gen_range(lo[1]..hi[1]), rng.gen_range(lo[2]..hi[2])];
                let mut e = DistanceEval::default();
                model.eval_rows_opt(&qs, &vec![p; w], false, &mut e)?;
                let mut truth = vec![vec![0.0; w]; k];
                for i in 0..w {
                    robot.fk_unchecked(&qs[i * n..(i + 1) * n], &mut poses);
                    for (j, &l) in links.iter().enumerate() {
                        let d = robot.signed_distance(&poses, l, &Point3::from(p));
                        truth[j][i] = d;
                        abs_mu.push((
                            (e.mean(i, j) - d).abs(),
                            (e.std(i, j) - true_sigma_m).abs(),
                            d.abs() <= settings.near_threshold_m,
                        ));
                    }
                }
                if profile.is_none() {
                    let (mn, mx) =
                        truth[g].iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
                    range = mx - mn;
                    profile = Some(PathProfile {
                        point: p,
                        mean_m: (0..k).map(|j| (0..w).map(|i| e.mean(i, j)).collect()).collect(),
                        std_m: (0..k).map(|j| (0..w).map(|i| e.std(i, j)).collect()).collect(),
                        true_distance_m: truth,
                    });
                }
            }
            Ok(PathOut { abs_mu, profile: profile.expect("at least one point"), range })
        })
        .collect();
    let per_path = per_path.into_iter().collect::<Result<Vec<_>, _>>()?;
    let mut near_errors: Vec<Vec<f64>> = vec![Vec::new(); k];
    let mut sums = vec![[0.0f64; 6]; k];
    let mut counts = vec![[0usize; 2]; k];
    for p in &per_path {
        for (idx, &(em, es, near)) in p.abs_mu.iter().enumerate() {
            let j = idx % k;
            let s = &mut sums[j];
            s[0] += em;
            s[1] += es;
            if near {
                near_errors[j].push(em);
                s[2] += em;
                s[3] += es;
                counts[j][0] += 1;
            } else {
                s[4] += em;
                s[5] += es;
                counts[j][1] += 1;
            }
        }
    }
    let div = |a: f64, c: usize| if c > 0 { a / c as f64 } else { f64::NAN };
    let link_evals = (0..k)
        .map(|j| {
            let (nn, nf) = (counts[j][0], counts[j][1]);
            LinkEval {
                link: robot.links()[links[j]].name.clone(),
                mean_mae_m: div(sums[j][0], nn + nf),
                std_mae_m: div(sums[j][1], nn + nf),
                near_mean_mae_m: div(sums[j][2], nn),
                near_std_mae_m: div(sums[j][3], nn),
                far_mean_mae_m: div(sums[j][4], nf),
                far_std_mae_m: div(sums[j][5], nf),
                near_p99_mean_err_m: percentile(&mut near_errors[j], 0.99),
                n_near: nn,
                n_far: nf,
            }
        })
        .collect();
    let best = per_path
        .iter()
        .max_by(|a, b| a.range.partial_cmp(&b.range).unwrap_or(std::cmp::Ordering::Equal))
        .expect("at least one path");
    Ok(EvalReport {
        settings: settings.clone(),
        true_sigma_m,
        n_evaluations: settings.n_paths * settings.waypoints * settings.points_per_path,
        links: link_evals,
        example: best.profile.clone(),
    })
}
