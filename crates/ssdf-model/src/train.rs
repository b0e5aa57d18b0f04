//! Training (§IV-A): minimise the negative ELBO — the Gaussian negative log-likelihood of all
//! noisy distance samples plus a KL term to a per-link Gaussian prior — with Adam.
//!
//! Per row and link, with network outputs μ, σ, the noisy samples' mean m and biased variance v
//! (|NS| samples), and the prior N(μ_p, σ_p²):
//!
//! * NLL (averaged over the |NS| samples, exact): log σ + ((m − μ)² + v) / (2σ²) + ½ log 2π
//! * KL(N(μ, σ²) ‖ N(μ_p, σ_p²)) = log(σ_p/σ) + (σ² + (μ − μ_p)²) / (2σ_p²) − ½
//!
//! loss = mean over rows of Σ_k λ_k [NLL + w·KL], with a weight λ_k per link, 1 unless
//! [`TrainSettings::link_loss_weights`] gives another (the paper weights every link alike; a
//! weight > 1 moves the shared trunk's capacity towards a link, e.g. the hand, which decides
//! a grasp's risk bound: `docs/history.md`), times φ for the terms whose true
//! distance |d| exceeds a threshold, 1 unless [`TrainSettings::far_loss`] gives another (a
//! φ < 1 moves capacity from the far field, which the planner's tails never see, to the
//! surroundings of the links). The paper gives only the form of the prior; we use
//! μ_p = 0 m, σ_p = 1 m (a broad prior over link distances in a ~2 m workspace) and w = 1/|NS|,
//! i.e. one KL term per |NS| noisy samples (the paper's "fixed number of samples"). With these
//! values the prior shifts the optimal μ by < 1e-5 m and σ by ≈ 1 % (w/2 relative).

use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::dataset::{Dataset, DatasetSettings};
use crate::mlp::{encode, input_dim, Adam, Cache, Grads, StochasticSdfNet, DEPTH, HIDDEN, STD_FLOOR_M};
use crate::weights::{read_tensor, to_safetensors, write_atomic};
use crate::ModelError;

/// Training settings; defaults are the paper's where it gives them (Adam, lr 1e-4, batch 512,
/// 500 epochs).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct TrainSettings {
    /// Epochs (passes over the training rows).
    pub epochs: usize,
    /// Adam learning rate (the initial one with a cosine schedule).
    pub learning_rate: f32,
    /// Learning-rate schedule over the epochs.
    pub schedule: LrSchedule,
    /// Learning rate reached at the last epoch with [`LrSchedule::Cosine`].
    pub final_learning_rate: f32,
    /// Rows per step.
    pub batch_size: usize,
    /// Fraction of configurations held out for validation (split by configuration, so no
    /// validation point shares a configuration with a training point).
    pub validation_fraction: f64,
    /// Seed for initialisation and shuffling.
    pub seed: u64,
    /// Prior mean μ_p of every link distance (m).
    pub prior_mean_m: f32,
    /// Prior std σ_p (m).
    pub prior_std_m: f32,
    /// KL weight w per row and link; `None` = 1/|NS| of the dataset.
    pub kl_weight: Option<f32>,
    /// Initial σ of the std head (m).
    pub initial_std_m: f32,
    /// Loss weight λ_k of named links (the others: 1); every name must be one of the dataset's
    /// links. Empty = the paper's loss.
    pub link_loss_weights: std::collections::BTreeMap<String, f32>,
    /// Loss weight of the (row, link) terms whose true distance is far from the link; `None`
    /// = 1 everywhere, the paper's loss.
    pub far_loss: Option<FarLoss>,
}

/// A loss weight for the far field ([`TrainSettings::far_loss`]): every (row, link) term whose
/// true distance |d| is above `distance_m` counts `weight` times. The planner's risk depends
/// only on the pairs within a few σ of contact (a 3–4 cm sphere plus 5 σ = 10 cm of a 2 cm
/// sensor), while most (row, link) terms of a dataset lie far from their link (a point near
/// the gripper is far from the torso): with `weight` < 1 the trunk spends less of its capacity
/// on fitting distances that never matter to a bound.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct FarLoss {
    /// Terms with |d| above this (m) are far.
    pub distance_m: f32,
    /// Their weight (> 0; 1 = the paper's loss).
    pub weight: f32,
}

/// Per (row, link) term loss weights: λ_k of every link (dataset link order) and the far-field
/// weight.
#[derive(Clone, Debug, PartialEq)]
struct TermWeights {
    link: Vec<f32>,
    far: Option<FarLoss>,
}

impl TermWeights {
    /// The weight of element i (link i mod K) whose true distance is `d`.
    #[inline]
    fn of(&self, i: usize, d: f32) -> f32 {
        let lw = self.link[i % self.link.len()];
        match self.far {
            Some(f) if d.abs() > f.distance_m => lw * f.weight,
            _ => lw,
        }
    }
}

impl Default for TrainSettings {
    fn default() -> Self {
        Self {
            epochs: 500,
            learning_rate: 1e-4,
            schedule: LrSchedule::Constant,
            final_learning_rate: 1e-5,
            batch_size: 512,
            validation_fraction: 0.05,
            seed: 0,
            prior_mean_m: 0.0,
            prior_std_m: 1.0,
            kl_weight: None,
            initial_std_m: 0.05,
            link_loss_weights: Default::default(),
            far_loss: None,
        }
    }
}

impl TrainSettings {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |field, message: String| Err(ModelError::Settings { field, message });
        if self.epochs == 0 {
            return bad("epochs", "must be at least 1".into());
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return bad("learning_rate", format!("must be positive, got {}", self.learning_rate));
        }
        if self.batch_size == 0 || self.batch_size > 1 << 20 {
            return bad("batch_size", format!("must be in [1, {}], got {}", 1 << 20, self.batch_size));
        }
        if !(0.0..1.0).contains(&self.validation_fraction) {
            return bad("validation_fraction", format!("must be in [0, 1), got {}", self.validation_fraction));
        }
        if !(self.final_learning_rate.is_finite() && self.final_learning_rate > 0.0) {
            return bad("final_learning_rate", format!("must be positive, got {}", self.final_learning_rate));
        }
        if !(self.prior_std_m.is_finite() && self.prior_std_m > 0.0) {
            return bad("prior_std_m", format!("must be positive, got {}", self.prior_std_m));
        }
        if !(self.initial_std_m.is_finite() && self.initial_std_m > 0.0) {
            return bad("initial_std_m", format!("must be positive, got {}", self.initial_std_m));
        }
        for (link, &w) in &self.link_loss_weights {
            if !(w.is_finite() && w > 0.0) {
                return bad("link_loss_weights", format!("the weight of link '{link}' must be positive, got {w}"));
            }
        }
        if let Some(f) = self.far_loss {
            if !(f.distance_m.is_finite() && f.distance_m > 0.0) {
                return bad("far_loss", format!("the far distance must be positive (m), got {}", f.distance_m));
            }
            if !(f.weight.is_finite() && f.weight > 0.0) {
                return bad("far_loss", format!("the far weight must be positive, got {}", f.weight));
            }
        }
        if let Some(w) = self.kl_weight {
            if !(w.is_finite() && w >= 0.0) {
                return bad("kl_weight", format!("must be >= 0, got {w}"));
            }
        }
        Ok(())
    }
}

/// How the learning rate changes over the epochs.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum LrSchedule {
    /// The same rate every epoch (the paper).
    Constant,
    /// Cosine decay from `learning_rate` (epoch 1) to `final_learning_rate` (last epoch).
    Cosine,
}

impl TrainSettings {
    /// Learning rate for 1-based `epoch`.
    pub fn learning_rate_at(&self, epoch: usize) -> f32 {
        match self.schedule {
            LrSchedule::Constant => self.learning_rate,
            LrSchedule::Cosine => {
                let t = if self.epochs > 1 { (epoch.saturating_sub(1)) as f32 / (self.epochs - 1) as f32 } else { 1.0 };
                let t = t.clamp(0.0, 1.0);
                self.final_learning_rate
                    + 0.5 * (self.learning_rate - self.final_learning_rate) * (1.0 + (std::f32::consts::PI * t).cos())
            }
        }
    }
}

/// Figures for one epoch.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct EpochReport {
    /// 1-based epoch number.
    pub epoch: usize,
    /// Mean training loss over the epoch's steps.
    pub train_loss: f64,
    /// Validation loss (same definition).
    pub val_loss: f64,
    /// Validation mean absolute error of μ against the true distance (m), all links.
    pub val_mean_mae_m: f64,
    /// Validation mean absolute error of σ against the dataset's σ (m).
    pub val_std_mae_m: f64,
    /// Training rows per second.
    pub rows_per_s: f64,
    /// Learning rate used in this epoch.
    #[serde(default)]
    pub learning_rate: f32,
    /// Wall time of the epoch (s).
    pub time_s: f64,
}

/// What a model directory's `config.json` holds.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ModelConfig {
    /// Always `ssdf-model`.
    pub format: String,
    /// Config version (1).
    pub version: u32,
    /// Robot name.
    pub robot: String,
    /// Planning-group joints (order of q).
    pub joint_names: Vec<String>,
    /// Distance links (order of the outputs).
    pub link_names: Vec<String>,
    /// Architecture description.
    pub architecture: Architecture,
    /// Training settings.
    pub training: TrainSettings,
    /// The dataset trained on.
    pub dataset: DatasetRef,
    /// Epochs completed.
    pub epochs_done: usize,
    /// Adam steps completed.
    pub optimizer_steps: u64,
    /// Last epoch's figures.
    pub last_epoch: Option<EpochReport>,
    /// The checkpoint this config was written with: the hashes of the weights and optimizer
    /// files saved before it ([`Trainer::save`] writes `config.json` last). A folder whose
    /// files do not match (a save interrupted between its files) is refused on load and on
    /// resume. Absent in folders written before it was recorded (then not checked).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint: Option<Checkpoint>,
    /// The link-frame model's record (architecture `kind` "link-frame": its settings and
    /// link regions); absent for the paper's architecture.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link_frame: Option<crate::link_frame_train::LinkFrameSpec>,
}

/// The file hashes a `config.json` was written with ([`ModelConfig::checkpoint`]).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Checkpoint {
    /// FNV-1a 64 of `model.safetensors`.
    pub weights_fnv64: String,
    /// FNV-1a 64 of `optimizer.safetensors`.
    pub optimizer_fnv64: String,
}

impl ModelConfig {
    /// Checks that `dir`'s `file` (`model.safetensors` or `optimizer.safetensors`) is the one
    /// this config was written with, where it records one.
    pub fn check_checkpoint_file(&self, dir: &Path, file: &str) -> Result<(), ModelError> {
        let Some(c) = &self.checkpoint else { return Ok(()) };
        let expected = if file == "model.safetensors" { &c.weights_fnv64 } else { &c.optimizer_fnv64 };
        let path = dir.join(file);
        let found = crate::weights::file_fnv64(&path)?;
        if &found != expected {
            return Err(ModelError::Format {
                path: path.display().to_string(),
                message: format!(
                    "does not match config.json (epoch {}: hash {expected}, the file's {found}): a save was \
                     interrupted between its files; retrain, or resume from a copy of an intact folder",
                    self.epochs_done
                ),
            });
        }
        Ok(())
    }
}

/// The network's shape, for other tools.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Architecture {
    /// `"paper"` (one network on (q, x), §V-A) or `"link-frame"` (one network per link on the
    /// point in the link's frame, [`crate::link_frame`]); absent in older folders = paper.
    #[serde(default = "paper_kind")]
    pub kind: String,
    /// Inputs: 3·(n + 3) (paper), 3 + 6L per link (link frame).
    pub input_dim: usize,
    /// `"q, x, sin(q, x), cos(q, x)"`.
    pub encoding: String,
    /// Hidden width.
    pub hidden: usize,
    /// Hidden layers.
    pub depth: usize,
    /// Hidden activation.
    pub activation: String,
    /// Std head: softplus(·) + floor.
    pub std_activation: String,
    /// The floor added to σ (m).
    pub std_floor_m: f32,
    /// Outputs per head (K).
    pub n_links: usize,
}

fn paper_kind() -> String {
    "paper".into()
}

/// Identifies the training data.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct DatasetRef {
    /// Path it was read from.
    pub path: String,
    /// Its data hash.
    pub data_fnv64: String,
    /// Its rows.
    pub n_rows: usize,
    /// Its generation settings.
    pub settings: DatasetSettings,
}

/// A training run: network, optimiser, split and history.
pub struct Trainer {
    /// The network being trained.
    pub net: StochasticSdfNet,
    adam: Adam,
    settings: TrainSettings,
    kl_weight: f32,
    /// λ_k of every link (dataset link order) and the far-field weight.
    weights: TermWeights,
    train_rows: Vec<u32>,
    val_rows: Vec<u32>,
    /// Per-epoch figures so far.
    pub history: Vec<EpochReport>,
    config: ModelConfig,
}

/// Gradients and loss of the negative ELBO for one batch (see the module docs); element i
/// belongs to link i mod K, K = `weights.link.len()`, and has the true distance `d[i]`.
#[allow(clippy::too_many_arguments)]
fn elbo_terms(
    mean: &[f32],
    std: &[f32],
    m: &[f32],
    v: &[f32],
    d: &[f32],
    weights: &TermWeights,
    w: f32,
    mu_p: f32,
    sd_p: f32,
    d_mean: &mut [f32],
    d_std: &mut [f32],
    scale: f32,
) -> f64 {
    let half_ln_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
    let mut loss = 0.0f64;
    for i in 0..mean.len() {
        let (mu, s) = (mean[i], std[i]);
        let e = m[i] - mu;
        let sq = e * e + v[i];
        let s2 = s * s;
        let sp2 = sd_p * sd_p;
        let nll = s.ln() as f64 + (sq / (2.0 * s2)) as f64 + half_ln_2pi;
        let kl = (sd_p / s).ln() + (s2 + (mu - mu_p).powi(2)) / (2.0 * sp2) - 0.5;
        let lw = weights.of(i, d[i]);
        loss += lw as f64 * (nll + (w * kl) as f64);
        d_mean[i] = lw * scale * (-e / s2 + w * (mu - mu_p) / sp2);
        d_std[i] = lw * scale * (1.0 / s - sq / (s2 * s) + w * (-1.0 / s + s / sp2));
    }
    loss
}

/// Rows of one worker's share of a training batch (see [`Trainer::run_epoch`]).
const MICRO_BATCH_ROWS: usize = 256;

/// One data-parallel worker's buffers.
struct Worker {
    input: Vec<f32>,
    m: Vec<f32>,
    v: Vec<f32>,
    d: Vec<f32>,
    cache: Cache,
    grads: Grads,
    dm: Vec<f32>,
    dsd: Vec<f32>,
}

impl Worker {
    fn new(net: &StochasticSdfNet) -> Self {
        Self {
            input: Vec::new(),
            m: Vec::new(),
            v: Vec::new(),
            d: Vec::new(),
            cache: Cache::default(),
            grads: net.zero_grads(),
            dm: Vec::new(),
            dsd: Vec::new(),
        }
    }
}

impl Trainer {
    /// Starts a new run on `ds`.
    pub fn new(ds: &Dataset, dataset_path: &Path, settings: TrainSettings) -> Result<Self, ModelError> {
        settings.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
        let net = StochasticSdfNet::new(ds.dof(), ds.n_links(), settings.initial_std_m, &mut rng);
        let adam = Adam::new(&net, settings.learning_rate);
        let config = ModelConfig {
            format: "ssdf-model".into(),
            version: 1,
            robot: ds.header.robot.clone(),
            joint_names: ds.header.joint_names.clone(),
            link_names: ds.header.link_names.clone(),
            architecture: Architecture {
                kind: paper_kind(),
                input_dim: input_dim(ds.dof()),
                encoding: "q, x, sin(q, x), cos(q, x)".into(),
                hidden: HIDDEN,
                depth: DEPTH,
                activation: "relu".into(),
                std_activation: "softplus + floor".into(),
                std_floor_m: STD_FLOOR_M,
                n_links: ds.n_links(),
            },
            training: settings.clone(),
            dataset: DatasetRef {
                path: dataset_path.display().to_string(),
                data_fnv64: ds.header.data_fnv64.clone(),
                n_rows: ds.header.n_rows,
                settings: ds.header.settings.clone(),
            },
            epochs_done: 0,
            optimizer_steps: 0,
            last_epoch: None,
            checkpoint: None,
            link_frame: None,
        };
        Self::assemble(ds, net, adam, settings, Vec::new(), config)
    }

    fn assemble(
        ds: &Dataset,
        net: StochasticSdfNet,
        adam: Adam,
        settings: TrainSettings,
        history: Vec<EpochReport>,
        config: ModelConfig,
    ) -> Result<Self, ModelError> {
        settings.validate()?;
        let mut link_weights = vec![1.0f32; ds.n_links()];
        for (link, &w) in &settings.link_loss_weights {
            let Some(k) = ds.header.link_names.iter().position(|n| n == link) else {
                return Err(ModelError::Settings {
                    field: "link_loss_weights",
                    message: format!(
                        "unknown link '{link}': the dataset's links are {}",
                        ds.header.link_names.join(", ")
                    ),
                });
            };
            link_weights[k] = w;
        }
        let n_cfg = ds.header.rows_per_config.len();
        let n_val_cfg = ((n_cfg as f64) * settings.validation_fraction).ceil() as usize;
        let n_val_cfg =
            if settings.validation_fraction > 0.0 { n_val_cfg.clamp(1, n_cfg.saturating_sub(1).max(1)) } else { 0 };
        let first_val_row: usize = ds.header.rows_per_config[..n_cfg - n_val_cfg].iter().map(|&c| c as usize).sum();
        let train_rows = (0..first_val_row as u32).collect();
        let val_rows = (first_val_row as u32..ds.header.n_rows as u32).collect();
        let kl_weight = settings.kl_weight.unwrap_or(1.0 / ds.header.settings.n_noisy as f32);
        let weights = TermWeights { link: link_weights, far: settings.far_loss };
        Ok(Self { net, adam, settings, kl_weight, weights, train_rows, val_rows, history, config })
    }

    /// Resumes a run from a model directory written by [`Trainer::save`]; the dataset must be
    /// the one it was trained on (checked by hash). `epochs` may extend the run.
    pub fn resume(dir: &Path, ds: &Dataset, epochs: Option<usize>) -> Result<Self, ModelError> {
        let config = read_config(dir)?;
        if config.dataset.data_fnv64 != ds.header.data_fnv64 {
            return Err(ModelError::Format {
                path: dir.display().to_string(),
                message: format!(
                    "was trained on dataset {} but the given dataset is {}",
                    config.dataset.data_fnv64, ds.header.data_fnv64
                ),
            });
        }
        config.check_checkpoint_file(dir, "model.safetensors")?;
        config.check_checkpoint_file(dir, "optimizer.safetensors")?;
        let net = StochasticSdfNet::load(&dir.join("model.safetensors"), ds.dof(), ds.n_links())?;
        let mut adam = Adam::new(&net, config.training.learning_rate);
        let opt_path = dir.join("optimizer.safetensors");
        let p = opt_path.display().to_string();
        let bytes = std::fs::read(&opt_path).map_err(|source| ModelError::Io { path: p.clone(), source })?;
        let st = safetensors::SafeTensors::deserialize(&bytes)
            .map_err(|e| ModelError::Format { path: p.clone(), message: e.to_string() })?;
        for (li, (name, shape, _)) in net.named_tensors().iter().enumerate() {
            let (layer, is_bias) = (li / 2, li % 2 == 1);
            let m = read_tensor(&st, &format!("m.{name}"), shape, &p)?;
            let v = read_tensor(&st, &format!("v.{name}"), shape, &p)?;
            if is_bias {
                adam.m.layers[layer].1 = m;
                adam.v.layers[layer].1 = v;
            } else {
                adam.m.layers[layer].0 = m;
                adam.v.layers[layer].0 = v;
            }
        }
        adam.step = config.optimizer_steps;
        let history: Vec<EpochReport> = match std::fs::read_to_string(dir.join("train_log.json")) {
            Ok(t) => serde_json::from_str(&t).map_err(|e| ModelError::Format {
                path: dir.join("train_log.json").display().to_string(),
                message: e.to_string(),
            })?,
            Err(_) => Vec::new(),
        };
        let mut settings = config.training.clone();
        if let Some(e) = epochs {
            settings.epochs = e;
        }
        let mut config = config;
        config.training = settings.clone();
        Self::assemble(ds, net, adam, settings, history, config)
    }

    /// Replaces the freshly initialised weights (before the first epoch) with given ones, for
    /// fine-tuning; the optimiser state starts from zero.
    pub fn set_initial_weights(&mut self, net: StochasticSdfNet) {
        self.adam = Adam::new(&net, self.settings.learning_rate);
        self.net = net;
    }

    /// Epochs completed.
    pub fn epochs_done(&self) -> usize {
        self.history.len()
    }
    /// Epochs asked for.
    pub fn epochs_total(&self) -> usize {
        self.settings.epochs
    }
    /// Training rows.
    pub fn n_train(&self) -> usize {
        self.train_rows.len()
    }
    /// Validation rows.
    pub fn n_val(&self) -> usize {
        self.val_rows.len()
    }

    fn fill_batch(
        &self,
        ds: &Dataset,
        rows: &[u32],
        input: &mut Vec<f32>,
        m: &mut Vec<f32>,
        v: &mut Vec<f32>,
        d: &mut Vec<f32>,
    ) {
        let (n, k) = (ds.dof(), ds.n_links());
        let di = input_dim(n);
        input.resize(rows.len() * di, 0.0);
        m.clear();
        v.clear();
        d.clear();
        for (b, &r) in rows.iter().enumerate() {
            let row = ds.row(r as usize);
            let x = [row[n], row[n + 1], row[n + 2]];
            encode(&row[..n], &x, &mut input[b * di..(b + 1) * di]);
            d.extend_from_slice(&row[n + 3..n + 3 + k]);
            m.extend_from_slice(&row[n + 3 + k..n + 3 + 2 * k]);
            v.extend_from_slice(&row[n + 3 + 2 * k..n + 3 + 3 * k]);
        }
    }

    /// Negative ELBO of the batch in `cache` (sum over rows); its gradients, scaled by `scale`,
    /// go into the reusable buffers `dm` and `dsd`.
    #[allow(clippy::too_many_arguments)]
    fn batch_loss(
        &self,
        cache: &Cache,
        m: &[f32],
        v: &[f32],
        d: &[f32],
        dm: &mut Vec<f32>,
        dsd: &mut Vec<f32>,
        scale: f32,
    ) -> f64 {
        dm.resize(m.len(), 0.0);
        dsd.resize(m.len(), 0.0);
        let s = &self.settings;
        elbo_terms(
            &cache.mean,
            &cache.std,
            m,
            v,
            d,
            &self.weights,
            self.kl_weight,
            s.prior_mean_m,
            s.prior_std_m,
            dm,
            dsd,
            scale,
        )
    }

    /// Loss and error figures on the validation rows.
    pub fn evaluate(&self, ds: &Dataset) -> (f64, f64, f64) {
        let threads = rayon::current_num_threads();
        let sigma = ds.header.settings.sigma_m as f32;
        let (mut input, mut m, mut v, mut d) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut cache = Cache::default();
        let (mut dm, mut dsd) = (Vec::new(), Vec::new());
        let (mut loss, mut mae_mu, mut mae_sd, mut count) = (0.0, 0.0, 0.0, 0usize);
        for chunk in self.val_rows.chunks(4096) {
            self.fill_batch(ds, chunk, &mut input, &mut m, &mut v, &mut d);
            self.net.forward(&input, chunk.len(), &mut cache, threads);
            loss += self.batch_loss(&cache, &m, &v, &d, &mut dm, &mut dsd, 0.0);
            for ((mu, sd), di) in cache.mean.iter().zip(&cache.std).zip(&d) {
                mae_mu += (mu - di).abs() as f64;
                mae_sd += (sd - sigma).abs() as f64;
            }
            count += chunk.len();
        }
        let k = ds.n_links() as f64;
        let c = count.max(1) as f64;
        (loss / c, mae_mu / (c * k), mae_sd / (c * k))
    }

    /// Negative ELBO (sum over rows) of the training rows `batch` and its gradient, scaled by
    /// 1 / batch size, left in `workers[0].grads`: each worker takes one micro-batch of equal
    /// share, runs forward and backward with `inner_threads`, and the workers' gradients are
    /// summed.
    fn batch_gradients(&self, ds: &Dataset, batch: &[u32], workers: &mut [Worker], inner_threads: usize) -> f64 {
        let micro = batch.len().div_ceil(workers.len()).max(1);
        let scale = 1.0 / batch.len() as f32;
        let used = batch.len().div_ceil(micro);
        let l: f64 = workers
            .par_iter_mut()
            .zip(batch.par_chunks(micro))
            .map(|(w, rows)| {
                self.fill_batch(ds, rows, &mut w.input, &mut w.m, &mut w.v, &mut w.d);
                self.net.forward(&w.input, rows.len(), &mut w.cache, inner_threads);
                let l = self.batch_loss(&w.cache, &w.m, &w.v, &w.d, &mut w.dm, &mut w.dsd, scale);
                for (gw, gb) in w.grads.layers.iter_mut() {
                    gw.fill(0.0);
                    gb.fill(0.0);
                }
                self.net.backward(&w.cache, &w.dm, &w.dsd, &mut w.grads, inner_threads);
                l
            })
            .sum();
        let (first, rest) = workers.split_at_mut(1);
        for other in &rest[..used - 1] {
            for ((gw, gb), (ow, ob)) in first[0].grads.layers.iter_mut().zip(&other.grads.layers) {
                gw.iter_mut().zip(ow).for_each(|(a, b)| *a += b);
                gb.iter_mut().zip(ob).for_each(|(a, b)| *a += b);
            }
        }
        l
    }

    /// Runs one epoch; `progress(done_rows, total_rows, running_loss)` is called every few steps.
    pub fn run_epoch(&mut self, ds: &Dataset, progress: &dyn Fn(usize, usize, f64)) -> EpochReport {
        let t0 = Instant::now();
        let epoch = self.history.len() + 1;
        self.adam.lr = self.settings.learning_rate_at(epoch);
        let threads = rayon::current_num_threads();
        let mut order = self.train_rows.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(self.settings.seed);
        rng.set_stream(1000 + epoch as u64);
        order.shuffle(&mut rng);
        // Data parallelism: each batch is split into micro-batches of at most
        // `MICRO_BATCH_ROWS` rows, one per worker, each worker runs its forward and backward
        // pass single-threaded, and the workers' gradients are summed before the Adam step.
        // The gradient is the batch's (a sum over rows), so this is the same step as one
        // pass over the whole batch up to floating-point summation order; on 2 cores it ran
        // 1.6× the rows/s of one pass with the matrix products themselves parallel (the
        // products at 512 × 256 are too small to split well). The split depends on the batch
        // size only, not on the number of threads, and the gradients are summed in a fixed
        // order.
        let bs = self.settings.batch_size;
        let n_workers = bs.div_ceil(MICRO_BATCH_ROWS).max(1);
        let inner_threads = (threads / n_workers).max(1);
        let mut workers: Vec<Worker> = (0..n_workers).map(|_| Worker::new(&self.net)).collect();
        let (mut loss_sum, mut steps) = (0.0, 0usize);
        for (bi, batch) in order.chunks(bs).enumerate() {
            let l = self.batch_gradients(ds, batch, &mut workers, inner_threads);
            loss_sum += l / batch.len() as f64;
            steps += 1;
            self.adam.update(&mut self.net, &workers[0].grads);
            if bi % 50 == 0 {
                progress((bi + 1) * bs, order.len(), loss_sum / steps as f64);
            }
        }
        let train_time = t0.elapsed().as_secs_f64();
        let (val_loss, val_mean_mae_m, val_std_mae_m) = self.evaluate(ds);
        let report = EpochReport {
            epoch,
            train_loss: loss_sum / steps.max(1) as f64,
            val_loss,
            val_mean_mae_m,
            val_std_mae_m,
            rows_per_s: order.len() as f64 / train_time,
            learning_rate: self.adam.lr,
            time_s: t0.elapsed().as_secs_f64(),
        };
        self.history.push(report.clone());
        report
    }

    /// Writes the model directory: `model.safetensors`, `optimizer.safetensors`, then
    /// `config.json` (with both files' hashes, [`ModelConfig::checkpoint`]), then
    /// `train_log.json`, each atomically.
    pub fn save(&mut self, dir: &Path) -> Result<(), ModelError> {
        std::fs::create_dir_all(dir).map_err(|source| ModelError::Io { path: dir.display().to_string(), source })?;
        let weights_fnv64 = self.net.save(&dir.join("model.safetensors"))?;
        let mut opt = Vec::new();
        for (li, (name, shape, _)) in self.net.named_tensors().into_iter().enumerate() {
            let (layer, is_bias) = (li / 2, li % 2 == 1);
            let (m, v) = if is_bias {
                (&self.adam.m.layers[layer].1, &self.adam.v.layers[layer].1)
            } else {
                (&self.adam.m.layers[layer].0, &self.adam.v.layers[layer].0)
            };
            opt.push((format!("m.{name}"), shape.clone(), &m[..]));
            opt.push((format!("v.{name}"), shape, &v[..]));
        }
        let opt_bytes = to_safetensors(&opt)?;
        write_atomic(&dir.join("optimizer.safetensors"), &opt_bytes)?;
        // config.json last: it names the files' hashes, so a save interrupted before it leaves
        // files that the older config does not match (refused on load), never a silent mix.
        self.config.checkpoint =
            Some(Checkpoint { weights_fnv64, optimizer_fnv64: crate::weights::bytes_fnv64(&opt_bytes) });
        self.config.epochs_done = self.history.len();
        self.config.optimizer_steps = self.adam.step;
        self.config.last_epoch = self.history.last().cloned();
        write_atomic(&dir.join("config.json"), serde_json::to_string_pretty(&self.config).expect("json").as_bytes())?;
        write_atomic(&dir.join("train_log.json"), serde_json::to_string_pretty(&self.history).expect("json").as_bytes())
    }
}

/// Reads and checks a model directory's `config.json`.
pub fn read_config(dir: &Path) -> Result<ModelConfig, ModelError> {
    let p: PathBuf = dir.join("config.json");
    let text =
        std::fs::read_to_string(&p).map_err(|source| ModelError::Io { path: p.display().to_string(), source })?;
    let c: ModelConfig = serde_json::from_str(&text).map_err(|e| ModelError::Format {
        path: p.display().to_string(),
        message: format!("not a model config: {e}"),
    })?;
    if c.format != "ssdf-model" || c.version != 1 {
        return Err(ModelError::Format {
            path: p.display().to_string(),
            message: format!("format '{}' version {} is not ssdf-model version 1", c.format, c.version),
        });
    }
    Ok(c)
}

#[cfg(test)]
mod tests;
