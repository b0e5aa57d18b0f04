//! Inference: μ, σ and ∂μ/∂q of the trained network for one configuration and many points, or
//! many configurations and one point (§IV-B uses them in Prob. 2).

use std::path::Path;

use rayon::prelude::*;
use ssdf_robot::RobotModel;

use crate::link_frame_sdf::LinkFrameSdf;
use crate::mlp::{encode_rows, input_dim, Cache, StochasticSdfNet};
use crate::train::{read_config, ModelConfig};

use crate::ModelError;

/// μ, σ and ∂μ/∂q for a batch of (configuration, point) rows, K links each.
#[derive(Clone, Debug, Default)]
pub struct DistanceEval {
    /// Rows evaluated.
    pub rows: usize,
    /// Links per row (K).
    pub n_links: usize,
    /// Joints (n).
    pub dof: usize,
    /// `mean[r·K + k]`: μ_k (m).
    pub mean: Vec<f64>,
    /// `std[r·K + k]`: σ_k (m).
    pub std: Vec<f64>,
    /// `dmean_dq[(r·K + k)·n + i]`: ∂μ_k/∂q_i (m/rad or m/m).
    pub dmean_dq: Vec<f64>,
}

impl DistanceEval {
    /// μ of row `r`, link `k`.
    pub fn mean(&self, r: usize, k: usize) -> f64 {
        self.mean[r * self.n_links + k]
    }
    /// σ of row `r`, link `k`.
    pub fn std(&self, r: usize, k: usize) -> f64 {
        self.std[r * self.n_links + k]
    }
    /// ∂μ/∂q of row `r`, link `k` (n values).
    pub fn dmean_dq(&self, r: usize, k: usize) -> &[f64] {
        let i = (r * self.n_links + k) * self.dof;
        &self.dmean_dq[i..i + self.dof]
    }
}

/// ∂μ/∂q for chosen (point, link) pairs ([`DistanceModel::eval_pair_jacobians`]).
#[derive(Clone, Debug, Default)]
pub struct PairGradients {
    /// Joints (n).
    pub dof: usize,
    /// `dmean_dq[p·n + i]`: ∂μ/∂q_i of pair p (m/rad or m/m).
    pub dmean_dq: Vec<f64>,
    /// `dmean_dx[p·3 + a]`: ∂μ/∂x_a of pair p at its point (base frame, unitless), where the
    /// model provides it ([`NeuralSdf`] does, from the same reverse pass); empty otherwise.
    pub dmean_dx: Vec<f64>,
}

impl PairGradients {
    /// ∂μ/∂q of pair `p` (n values).
    pub fn dq(&self, p: usize) -> &[f64] {
        &self.dmean_dq[p * self.dof..(p + 1) * self.dof]
    }
}

/// A stochastic distance model: what the planner needs, whether it comes from the network or
/// from an oracle (true geometry with known σ).
pub trait DistanceModel: Sync {
    /// Names of the K links, in output order.
    fn link_names(&self) -> &[String];
    /// Joints n.
    fn dof(&self) -> usize;
    /// Evaluates μ, σ, ∂μ/∂q for configuration `q` (n values) at every point (base frame, m).
    fn eval_points(&self, q: &[f64], points: &[[f64; 3]], out: &mut DistanceEval) -> Result<(), ModelError>;
    /// μ and σ only (`dmean_dq` may be left empty): the planner screens pairs with it before
    /// asking for Jacobians. The default computes everything.
    fn eval_points_no_jacobian(
        &self,
        q: &[f64],
        points: &[[f64; 3]],
        out: &mut DistanceEval,
    ) -> Result<(), ModelError> {
        self.eval_points(q, points, out)
    }
    /// μ and σ of every link at every point (into `out`; `dmean_dq` may be left empty) and ∂μ/∂q
    /// for each (point index, link index) of `pairs` (into `grads`, in the order of `pairs`):
    /// what a planner step needs where only some pairs are close. The default takes them from
    /// [`Self::eval_points`]; [`NeuralSdf`] runs one reverse-mode pass per pair instead of
    /// eight forward-mode tangents per point.
    fn eval_pair_jacobians(
        &self,
        q: &[f64],
        points: &[[f64; 3]],
        pairs: &[(usize, usize)],
        out: &mut DistanceEval,
        grads: &mut PairGradients,
    ) -> Result<(), ModelError> {
        self.eval_points(q, points, out)?;
        check_pairs(pairs, points.len(), out.n_links)?;
        grads.dof = out.dof;
        grads.dmean_dq.clear();
        grads.dmean_dx.clear();
        for &(r, k) in pairs {
            grads.dmean_dq.extend_from_slice(out.dmean_dq(r, k));
        }
        Ok(())
    }
    /// μ and σ of every link at every point (into `out`, without Jacobians), then ∂μ/∂q for
    /// the (point index, link index) pairs that `select` chooses from those values (into
    /// `grads`, in its order): a planner's screening and its step's gradients in one call.
    /// The default runs [`Self::eval_points_no_jacobian`], then [`Self::eval_pair_jacobians`]
    /// on the points the pairs name; [`NeuralSdf`] keeps the forward pass's activations, so
    /// that the chosen points are not evaluated twice.
    fn eval_points_select_pairs(
        &self,
        q: &[f64],
        points: &[[f64; 3]],
        select: &mut dyn FnMut(&DistanceEval) -> Vec<(usize, usize)>,
        out: &mut DistanceEval,
        grads: &mut PairGradients,
    ) -> Result<(), ModelError> {
        self.eval_points_no_jacobian(q, points, out)?;
        let pairs = select(out);
        check_pairs(&pairs, points.len(), out.n_links)?;
        let mut row_of = vec![usize::MAX; points.len()];
        let mut sub = Vec::new();
        for &(r, _) in &pairs {
            if row_of[r] == usize::MAX {
                row_of[r] = sub.len();
                sub.push(points[r]);
            }
        }
        let remapped: Vec<(usize, usize)> = pairs.iter().map(|&(r, k)| (row_of[r], k)).collect();
        if remapped.is_empty() {
            grads.dof = out.dof;
            grads.dmean_dq.clear();
            grads.dmean_dx.clear();
            return Ok(());
        }
        self.eval_pair_jacobians(q, &sub, &remapped, &mut DistanceEval::default(), grads)
    }
}

/// Every μ, σ and ∂μ/∂q of `out` is finite (weights that overflow give inf or NaN: no bound
/// computed from them means anything).
pub(crate) fn check_outputs(out: &DistanceEval) -> Result<(), ModelError> {
    match out.mean.iter().chain(&out.std).chain(&out.dmean_dq).find(|v| !v.is_finite()) {
        Some(v) => Err(ModelError::Format {
            path: "model".into(),
            message: format!("the network's output holds a non-finite value ({v}): its weights are unusable"),
        }),
        None => Ok(()),
    }
}

/// Every pair names an existing point and link (`points` × `links`).
pub fn check_pairs(pairs: &[(usize, usize)], points: usize, links: usize) -> Result<(), ModelError> {
    match pairs.iter().find(|&&(r, k)| r >= points || k >= links) {
        Some(&(r, k)) => Err(ModelError::Settings {
            field: "pairs",
            message: format!("pair (point {r}, link {k}) outside {points} points × {links} links"),
        }),
        None => Ok(()),
    }
}

/// A trained model with its configuration: the paper's network (one MLP on (q, x), §V-A) or
/// the link-frame model (one network per link behind the exact kinematics,
/// [`crate::link_frame`]); [`NeuralSdf::load`] reads either from its `config.json`.
#[derive(Clone, Debug)]
pub struct NeuralSdf {
    /// Its `config.json`.
    pub config: ModelConfig,
    /// Per joint: continuous (2π-periodic), so the paper network's inputs are wrapped into
    /// [−π, π] — the range the training configurations were drawn from — before encoding.
    /// Set by [`NeuralSdf::for_robot`]; empty = no wrapping. Without it a planner's path that
    /// winds a continuous joint past ±π (allowed: the geometry is periodic) would query the
    /// network far outside its training distribution. (The link-frame model goes through the
    /// exact kinematics, periodic by construction.)
    pub periodic: Vec<bool>,
    arch: Arch,
}

/// The two architectures.
#[derive(Clone, Debug)]
enum Arch {
    Paper(StochasticSdfNet),
    LinkFrame(LinkFrameSdf),
}

/// Most rows per parallel chunk: a planner's call of ~360 rows runs as two chunks of 180, and the
/// matrix products run more efficiently on taller blocks (per-row cost 4.7 → 3.3 µs from 128 to
/// 512 rows; `docs/history.md`).
const CHUNK: usize = 256;

/// Rows per parallel chunk: at most [`CHUNK`], and a chunk count that is a multiple of the
/// thread count, so that every core gets the same number of rows (a planner's calls hold a few
/// hundred points: 270 rows in chunks of 128 would leave one core a third idle).
fn chunk_rows(rows: usize) -> usize {
    let threads = rayon::current_num_threads().max(1);
    let chunks = rows.div_ceil(CHUNK).div_ceil(threads) * threads;
    rows.div_ceil(chunks.max(1)).clamp(1, CHUNK)
}

/// The largest validation μ error (mean absolute, all links, m) of a model that
/// [`NeuralSdf::check_accuracy`] accepts for planning: the shipped Fetch model records 3.1 mm;
/// a model 10 × worse would make every bound it gives meaningless.
pub const MAX_PLANNING_VAL_MAE_M: f64 = 0.03;

/// The shipped model for the built-in Fetch: `models/fetch` of the source tree this library was
/// built from (found the same way from any working directory).
pub fn shipped_model_dir() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/fetch")
}

impl NeuralSdf {
    /// Loads a model directory (`config.json` + `model.safetensors`) of either architecture
    /// (`architecture.kind`). Every weight must be finite. A link-frame model evaluates only
    /// once its robot is attached ([`NeuralSdf::for_robot`]).
    pub fn load(dir: &Path) -> Result<Self, ModelError> {
        let config = read_config(dir)?;
        config.check_checkpoint_file(dir, "model.safetensors")?;
        let arch = match config.architecture.kind.as_str() {
            "paper" => Arch::Paper(StochasticSdfNet::load(
                &dir.join("model.safetensors"),
                config.joint_names.len(),
                config.link_names.len(),
            )?),
            crate::link_frame_train::LINK_FRAME_KIND => {
                Arch::LinkFrame(crate::link_frame_train::load_link_frame(dir, &config)?)
            }
            other => {
                return Err(ModelError::Format {
                    path: dir.join("config.json").display().to_string(),
                    message: format!("unknown architecture kind '{other}' (known: paper, link-frame)"),
                })
            }
        };
        Ok(Self { config, periodic: Vec::new(), arch })
    }

    /// A model of the paper's architecture from its network and configuration.
    pub fn from_paper_net(net: StochasticSdfNet, config: ModelConfig) -> Self {
        Self { config, periodic: Vec::new(), arch: Arch::Paper(net) }
    }

    /// The paper's network, for a model of that architecture.
    pub fn paper_net(&self) -> Option<&StochasticSdfNet> {
        match &self.arch {
            Arch::Paper(n) => Some(n),
            Arch::LinkFrame(_) => None,
        }
    }

    /// The link-frame networks, for a model of that architecture.
    pub fn link_frame(&self) -> Option<&LinkFrameSdf> {
        match &self.arch {
            Arch::LinkFrame(m) => Some(m),
            Arch::Paper(_) => None,
        }
    }

    /// `"paper"` or `"link-frame"`.
    pub fn kind(&self) -> &str {
        &self.config.architecture.kind
    }

    /// The model's `config.json`.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// Refuses a model whose recorded validation error of μ (`config.json`'s
    /// `last_epoch.val_mean_mae_m`, mean over all links) exceeds `max_mae_m` (use
    /// [`MAX_PLANNING_VAL_MAE_M`]), or that records no epoch: its bound would not mean anything.
    pub fn check_accuracy(&self, max_mae_m: f64) -> Result<(), ModelError> {
        let fmt = |message: String| Err(ModelError::Format { path: "model".into(), message });
        match &self.config.last_epoch {
            None => fmt("records no trained epoch (config.json has no last_epoch): train it first".into()),
            Some(e) if e.val_mean_mae_m.is_nan() || e.val_mean_mae_m > max_mae_m => fmt(format!(
                "its recorded validation error of μ is {:.1} mm (epoch {}), above the {:.0} mm a planning model may have: its risk bounds would \
                 not mean anything (train it longer; `--allow-inaccurate-model` plans with it anyway)",
                e.val_mean_mae_m * 1e3,
                e.epoch,
                max_mae_m * 1e3
            )),
            Some(_) => Ok(()),
        }
    }

    /// [`NeuralSdf::check_robot`], then wraps the robot's continuous joints into [−π, π] on
    /// every evaluation (exact: the robot's geometry is 2π-periodic in them).
    /// For a link-frame model, also checks that every link's geometry lies within the
    /// enclosing sphere the model was trained with (to 1 mm) and attaches the robot, whose
    /// kinematics put the points into the link frames.
    pub fn for_robot(mut self, robot: &RobotModel) -> Result<Self, ModelError> {
        self.check_robot(robot)?;
        if let Arch::LinkFrame(m) = &mut self.arch {
            let spec = self.config.link_frame.as_ref().expect("checked on load");
            let regions = crate::link_frame_train::link_regions(robot)?;
            for (want, have) in spec.links.iter().zip(&regions) {
                let offset = (0..3).map(|a| (want.centre_in_link_m[a] - have.centre_in_link_m[a]).powi(2)).sum::<f64>();
                if offset.sqrt() + have.radius_m > want.radius_m + 1e-3 {
                    return Err(ModelError::Format {
                        path: "model".into(),
                        message: format!(
                            "link '{}' of robot '{}' reaches outside the sphere the model was trained on (centre {:?}, \
                             radius {:.4} m; the robot's: centre {:?}, radius {:.4} m): another geometry",
                            want.link,
                            robot.name(),
                            want.centre_in_link_m,
                            want.radius_m,
                            have.centre_in_link_m,
                            have.radius_m
                        ),
                    });
                }
            }
            m.attach(robot, robot.distance_links().to_vec());
        }
        self.periodic = robot
            .group()
            .iter()
            .map(|&j| robot.joints()[j].kind == ssdf_robot::JointKind::Continuous && robot.joints()[j].limits.is_none())
            .collect();
        Ok(self)
    }

    /// The sensing noise σ (m) the model was trained for: its dataset's noisy samples are
    /// N(d, σ²) (§IV-A), so its σ head predicts that noise (plus its own error) and nothing else.
    pub fn trained_sigma_m(&self) -> f64 {
        self.config.dataset.settings.sigma_m
    }

    /// Checks that a problem senses with the σ the model was trained for
    /// ([`NeuralSdf::trained_sigma_m`], to 1e-9 m): with another σ every risk the model
    /// predicts, hence the planner's bound, is the wrong noise's.
    pub fn check_sigma(&self, sigma_m: f64) -> Result<(), ModelError> {
        let trained = self.trained_sigma_m();
        if (trained - sigma_m).abs() > 1e-9 {
            return Err(ModelError::Format {
                path: "model".into(),
                message: format!(
                    "trained for sensing noise σ = {trained} m, but the problem senses with σ = {sigma_m} m: its risks \
                     would be those of the wrong noise (plan with `--model oracle`, or train a model on \
                     `ssdf dataset --sigma {sigma_m}`)"
                ),
            });
        }
        Ok(())
    }

    /// The robot with the model's links as its distance links, where the robot has links of
    /// those names (a URDF robot's default distance links are every link with geometry; a
    /// model may cover only the ones its group moves — the planner covers the rest with the
    /// exact geometry). Unchanged where a name is missing ([`Self::check_robot`] then says so).
    pub fn robot_with_model_links(&self, robot: &RobotModel) -> Result<RobotModel, ModelError> {
        if self.config.link_names.iter().all(|n| robot.link_index(n).is_ok()) {
            Ok(robot.clone().with_distance_links(&self.config.link_names)?)
        } else {
            Ok(robot.clone())
        }
    }

    /// Checks that the model was trained for this robot: same planning-group joints and the
    /// model's links are the robot's distance links, in order.
    pub fn check_robot(&self, robot: &RobotModel) -> Result<(), ModelError> {
        let joints: Vec<String> = robot.group_joint_names().iter().map(|s| s.to_string()).collect();
        let links: Vec<String> = robot.distance_links().iter().map(|&l| robot.links()[l].name.clone()).collect();
        if joints != self.config.joint_names || links != self.config.link_names {
            return Err(ModelError::Format {
                path: "model".into(),
                message: format!(
                    "trained for robot '{}' with joints [{}] and links [{}], but the robot '{}' has joints [{}] and distance links [{}]",
                    self.config.robot,
                    self.config.joint_names.join(", "),
                    self.config.link_names.join(", "),
                    robot.name(),
                    joints.join(", "),
                    links.join(", ")
                ),
            });
        }
        Ok(())
    }

    /// Evaluates rows of (q, x) pairs: `qs` is `[rows, n]`, `points` `[rows]`.
    pub fn eval_rows(&self, qs: &[f64], points: &[[f64; 3]], out: &mut DistanceEval) -> Result<(), ModelError> {
        self.eval_rows_opt(qs, points, true, out)
    }

    /// [`NeuralSdf::eval_rows`], optionally without ∂μ/∂q (8× cheaper; `dmean_dq` left empty).
    pub fn eval_rows_opt(
        &self,
        qs: &[f64],
        points: &[[f64; 3]],
        with_jacobian: bool,
        out: &mut DistanceEval,
    ) -> Result<(), ModelError> {
        let net = match &self.arch {
            Arch::Paper(net) => net,
            Arch::LinkFrame(m) => return m.eval_rows(qs, points, with_jacobian, out),
        };
        let n = net.n_q;
        let k = net.n_links;
        let rows = points.len();
        if qs.len() != rows * n {
            return Err(ModelError::Settings {
                field: "q",
                message: format!("expected {} values, got {}", rows * n, qs.len()),
            });
        }
        if let Some(v) = qs.iter().chain(points.iter().flatten()).find(|v| !v.is_finite()) {
            return Err(ModelError::Settings { field: "input", message: format!("non-finite value {v}") });
        }
        out.rows = rows;
        out.n_links = k;
        out.dof = n;
        out.mean.resize(rows * k, 0.0);
        out.std.resize(rows * k, 0.0);
        out.dmean_dq.resize(if with_jacobian { rows * k * n } else { 0 }, 0.0);
        let d = input_dim(n);
        let chunk = chunk_rows(rows);
        let jac_chunk = if with_jacobian { chunk * k * n } else { 1 };
        let mut empty: Vec<f64> = Vec::new();
        let jac_out: &mut Vec<f64> = if with_jacobian { &mut out.dmean_dq } else { &mut empty };
        // An empty Jacobian output still needs one (empty) chunk per point chunk to zip with.
        let n_chunks = rows.div_ceil(chunk);
        if !with_jacobian {
            jac_out.resize(n_chunks, 0.0);
        }
        out.mean
            .par_chunks_mut(chunk * k)
            .zip(out.std.par_chunks_mut(chunk * k))
            .zip(jac_out.par_chunks_mut(jac_chunk))
            .zip(points.par_chunks(chunk).zip(qs.par_chunks(chunk * n)))
            .for_each_init(
                || (Cache::default(), Vec::new(), Vec::new(), Vec::new()),
                |(cache, input, qf, jac), (((mean, std), dq), (pts, qrows))| {
                    let r = pts.len();
                    input.resize(r * d, 0.0);
                    qf.clear();
                    qf.extend(qrows.iter().enumerate().map(|(i, &v)| self.wrapped(i % n, v)));
                    let qf: &[f32] = qf;
                    encode_rows(
                        r,
                        |i| &qf[i * n..(i + 1) * n],
                        |i| [pts[i][0] as f32, pts[i][1] as f32, pts[i][2] as f32],
                        input,
                    );
                    net.forward(input, r, cache, 1);
                    if with_jacobian {
                        jac.resize(r * k * n, 0.0);
                        net.mean_jacobian_q(qf, cache, jac, 1);
                        for (o, v) in dq.iter_mut().zip(jac.iter()) {
                            *o = *v as f64;
                        }
                    }
                    for (o, v) in mean.iter_mut().zip(&cache.mean) {
                        *o = *v as f64;
                    }
                    for (o, v) in std.iter_mut().zip(&cache.std) {
                        *o = *v as f64;
                    }
                },
            );
        check_outputs(out)
    }

    /// One configuration × many points, optionally without ∂μ/∂q (the planner's calls: the
    /// link-frame model skips the networks of the pairs far from their link,
    /// [`LinkFrameSdf::eval_rows_skip`]).
    fn eval_one_config(
        &self,
        q: &[f64],
        points: &[[f64; 3]],
        with_jacobian: bool,
        out: &mut DistanceEval,
    ) -> Result<(), ModelError> {
        if q.len() != self.dof() {
            return Err(ModelError::Settings {
                field: "q",
                message: format!("the model has {} joints, got {} values", self.dof(), q.len()),
            });
        }
        let qs: Vec<f64> = q.iter().copied().cycle().take(q.len() * points.len()).collect();
        match &self.arch {
            Arch::LinkFrame(m) => m.eval_rows_skip(&qs, points, with_jacobian, m.planner_skip_m(), out),
            Arch::Paper(_) => self.eval_rows_opt(&qs, points, with_jacobian, out),
        }
    }

    /// Many configurations (`[m, n]`) × one point.
    pub fn eval_configs(&self, qs: &[f64], point: [f64; 3], out: &mut DistanceEval) -> Result<(), ModelError> {
        let m = qs.len() / self.dof().max(1);
        self.eval_rows(qs, &vec![point; m], out)
    }
}

impl NeuralSdf {
    /// Joint `i`'s value as the network takes it: wrapped into [−π, π] where the joint is
    /// continuous ([`NeuralSdf::periodic`]).
    fn wrapped(&self, i: usize, v: f64) -> f32 {
        if self.periodic.get(i).copied().unwrap_or(false) {
            let tau = std::f64::consts::TAU;
            (v - tau * (v / tau).round()) as f32
        } else {
            v as f32
        }
    }

    /// The network's inputs for `q` ([`Self::wrapped`] per joint).
    fn wrapped_q(&self, q: &[f64]) -> Vec<f32> {
        q.iter().enumerate().map(|(i, &v)| self.wrapped(i, v)).collect()
    }
}

impl DistanceModel for NeuralSdf {
    fn link_names(&self) -> &[String] {
        &self.config.link_names
    }
    fn dof(&self) -> usize {
        self.config.joint_names.len()
    }
    fn eval_points(&self, q: &[f64], points: &[[f64; 3]], out: &mut DistanceEval) -> Result<(), ModelError> {
        self.eval_one_config(q, points, true, out)
    }
    fn eval_points_no_jacobian(
        &self,
        q: &[f64],
        points: &[[f64; 3]],
        out: &mut DistanceEval,
    ) -> Result<(), ModelError> {
        self.eval_one_config(q, points, false, out)
    }
    /// One forward pass over the points and one reverse-mode pass per pair
    /// ([`StochasticSdfNet::mean_gradients_pairs`]), in chunks of points on all cores.
    fn eval_pair_jacobians(
        &self,
        q: &[f64],
        points: &[[f64; 3]],
        pairs: &[(usize, usize)],
        out: &mut DistanceEval,
        grads: &mut PairGradients,
    ) -> Result<(), ModelError> {
        self.eval_points_select_pairs(q, points, &mut |_| pairs.to_vec(), out, grads)
    }
    /// The forward pass in chunks of points on all cores, keeping each chunk's activations;
    /// then one reverse-mode pass per chosen pair on its chunk's activations.
    fn eval_points_select_pairs(
        &self,
        q: &[f64],
        points: &[[f64; 3]],
        select: &mut dyn FnMut(&DistanceEval) -> Vec<(usize, usize)>,
        out: &mut DistanceEval,
        grads: &mut PairGradients,
    ) -> Result<(), ModelError> {
        let net = match &self.arch {
            Arch::Paper(net) => net,
            Arch::LinkFrame(m) => return m.eval_select(q, points, select, out, grads),
        };
        let n = net.n_q;
        let k = net.n_links;
        if q.len() != n {
            return Err(ModelError::Settings {
                field: "q",
                message: format!("the model has {n} joints, got {} values", q.len()),
            });
        }
        if let Some(v) = q.iter().chain(points.iter().flatten()).find(|v| !v.is_finite()) {
            return Err(ModelError::Settings { field: "input", message: format!("non-finite value {v}") });
        }
        let qf = self.wrapped_q(q);
        let d = input_dim(n);
        let chunk = chunk_rows(points.len());
        let forwards: Vec<(Cache, Vec<[f32; 3]>)> = points
            .par_chunks(chunk)
            .map(|pts| {
                let r = pts.len();
                let mut input = vec![0.0f32; r * d];
                let xs: Vec<[f32; 3]> = pts.iter().map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]).collect();
                encode_rows(r, |_| &qf, |i| xs[i], &mut input);
                let mut cache = Cache::default();
                net.forward(&input, r, &mut cache, 1);
                (cache, xs)
            })
            .collect();
        out.rows = points.len();
        out.n_links = k;
        out.dof = n;
        out.mean.clear();
        out.std.clear();
        out.dmean_dq.clear();
        for (cache, _) in &forwards {
            out.mean.extend(cache.mean.iter().map(|&v| v as f64));
            out.std.extend(cache.std.iter().map(|&v| v as f64));
        }
        check_outputs(out)?;
        let pairs = select(out);
        check_pairs(&pairs, points.len(), k)?;
        // Pairs per chunk of points, with their positions in `pairs`.
        let mut by_chunk: Vec<Vec<(usize, (usize, usize))>> = vec![Vec::new(); forwards.len()];
        for (i, &(r, kk)) in pairs.iter().enumerate() {
            by_chunk[r / chunk].push((i, (r % chunk, kk)));
        }
        let results: Vec<Vec<f32>> = forwards
            .par_iter()
            .zip(by_chunk.par_iter())
            .map(|((cache, xs), local)| {
                if local.is_empty() {
                    return Vec::new();
                }
                let q_rows: Vec<f32> = qf.iter().copied().cycle().take(xs.len() * n).collect();
                let lp: Vec<(usize, usize)> = local.iter().map(|&(_, p)| p).collect();
                let mut dqx = vec![0.0f32; lp.len() * (n + 3)];
                net.mean_gradients_pairs(&q_rows, xs, &lp, cache, &mut dqx, 1);
                dqx
            })
            .collect();
        grads.dof = n;
        grads.dmean_dq.clear();
        grads.dmean_dq.resize(pairs.len() * n, 0.0);
        grads.dmean_dx.clear();
        grads.dmean_dx.resize(pairs.len() * 3, 0.0);
        for (dq, local) in results.iter().zip(&by_chunk) {
            for (j, &(i, _)) in local.iter().enumerate() {
                let row = &dq[j * (n + 3)..(j + 1) * (n + 3)];
                for (o, &v) in grads.dmean_dq[i * n..(i + 1) * n].iter_mut().zip(&row[..n]) {
                    *o = v as f64;
                }
                for (o, &v) in grads.dmean_dx[i * 3..(i + 1) * 3].iter_mut().zip(&row[n..]) {
                    *o = v as f64;
                }
            }
        }
        Ok(())
    }
}
