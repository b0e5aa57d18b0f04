//! Data and training of the link-frame model ([`crate::link_frame`]): per distance link,
//! points in the link's own frame (no configurations needed) with the true distance to the
//! link's geometry and the paper's noisy-sample targets (§V-A: |NS| samples N(d, σ²), kept as
//! their mean and variance), and the paper's loss (§IV-A: the NLL of every noisy sample plus
//! a KL term to N(0, 1 m²) weighted 1/|NS|) minimised with Adam, each link's network on its
//! own (the links train in parallel, one per core).
//!
//! Points per link (centre c, enclosing radius R, near region N, reach):
//! * near the surface: uniform in the ball of one of the link's shapes grown by the surface
//!   margin, kept where 0 ≤ d ≤ margin;
//! * inside: the same balls, kept where d < 0;
//! * the near region: uniform in the ball of radius R + N around c;
//! * the far field: uniform directions, |y − c| log-uniform in [R + N, reach].

use std::path::Path;
use std::time::Instant;

use nalgebra::{Point3, Vector3};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use ssdf_robot::RobotModel;

use crate::dataset::{fnv64, noisy_statistics, DatasetSettings};
use crate::link_frame::{std_of, Encoding, LinkAdam, LinkCache, LinkNet};
use crate::link_frame_sdf::LinkFrameSdf;
use crate::mlp::{Linear, STD_FLOOR_M};
use crate::train::{Architecture, Checkpoint, DatasetRef, EpochReport, LrSchedule, ModelConfig, TrainSettings};
use crate::weights::{read_tensor, to_safetensors, write_atomic};
use crate::ModelError;

/// Architecture `kind` of the link-frame model in `config.json`.
pub const LINK_FRAME_KIND: &str = "link-frame";

/// Settings of a link-frame model: architecture, data and training. Defaults: the shipped
/// Fetch model's.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct LinkFrameSettings {
    /// Hidden width of each link's network.
    pub hidden: usize,
    /// Hidden ReLU layers.
    pub depth: usize,
    /// Fourier octaves L of the encoding (3 + 6L inputs).
    pub octaves: usize,
    /// The near region N (m): the encoding's scale is S = R + N, and the distances within it
    /// are the ones a planner's risk is made of.
    pub near_region_m: f64,
    /// Radius of the training region around each link's centre (m); beyond it the model
    /// answers the distance to the link's enclosing sphere (a lower bound). The default covers
    /// every point within the Fetch's reach from any link.
    pub reach_m: f64,
    /// Training points per link.
    pub rows_per_link: usize,
    /// Validation points per link (drawn like the training points, from another stream).
    pub validation_rows_per_link: usize,
    /// Fraction of the points near the surface (0 ≤ d ≤ `surface_margin_m`).
    pub fraction_surface: f64,
    /// Fraction inside the link (d < 0).
    pub fraction_inside: f64,
    /// Fraction in the far field (beyond the near region, up to the reach); the rest is
    /// uniform in the near region.
    pub fraction_far: f64,
    /// The surface band's width (m).
    pub surface_margin_m: f64,
    /// |NS|: noisy distance samples per point (their mean and variance are drawn from their
    /// exact joint law, O(1) per point; the mean's label noise is σ/√|NS|).
    pub n_noisy: usize,
    /// σ of the simulated sensor noise on distances (m).
    pub sigma_m: f64,
    /// Epochs (passes over each link's points).
    pub epochs: usize,
    /// Points per Adam step.
    pub batch_size: usize,
    /// Initial Adam learning rate; cosine decay per step to `final_learning_rate`.
    pub learning_rate: f32,
    /// The learning rate of the last step.
    pub final_learning_rate: f32,
    /// Initial σ of the std heads (m).
    pub initial_std_m: f32,
    /// Seed of the data (link k: stream k, validation 1000 + k), initialisation and shuffling.
    pub seed: u64,
}

impl Default for LinkFrameSettings {
    fn default() -> Self {
        Self {
            hidden: 128,
            depth: 3,
            octaves: 6,
            near_region_m: 0.15,
            reach_m: 3.5,
            rows_per_link: 1_500_000,
            validation_rows_per_link: 20_000,
            fraction_surface: 0.3,
            fraction_inside: 0.1,
            fraction_far: 0.3,
            surface_margin_m: 0.03,
            n_noisy: 1000,
            sigma_m: 0.02,
            epochs: 12,
            batch_size: 512,
            learning_rate: 2e-3,
            final_learning_rate: 2e-5,
            initial_std_m: 0.05,
            seed: 0,
        }
    }
}

/// Most points per link.
pub const MAX_ROWS_PER_LINK: usize = 50_000_000;

impl LinkFrameSettings {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |field, message: String| Err(ModelError::Settings { field, message });
        if !(1..=4096).contains(&self.hidden) {
            return bad("hidden", format!("must be in [1, 4096], got {}", self.hidden));
        }
        if !(1..=16).contains(&self.depth) {
            return bad("depth", format!("must be in [1, 16], got {}", self.depth));
        }
        if self.octaves > 16 {
            return bad("octaves", format!("must be at most 16, got {}", self.octaves));
        }
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(self.near_region_m) || self.near_region_m > 10.0 {
            return bad("near_region_m", format!("must be in (0, 10] m, got {}", self.near_region_m));
        }
        if !pos(self.reach_m) || self.reach_m > 100.0 {
            return bad("reach_m", format!("must be in (0, 100] m, got {}", self.reach_m));
        }
        if self.rows_per_link == 0 || self.rows_per_link > MAX_ROWS_PER_LINK {
            return bad("rows_per_link", format!("must be in [1, {MAX_ROWS_PER_LINK}], got {}", self.rows_per_link));
        }
        if self.validation_rows_per_link == 0 || self.validation_rows_per_link > MAX_ROWS_PER_LINK {
            return bad(
                "validation_rows_per_link",
                format!("must be in [1, {MAX_ROWS_PER_LINK}], got {}", self.validation_rows_per_link),
            );
        }
        for (field, v) in [
            ("fraction_surface", self.fraction_surface),
            ("fraction_inside", self.fraction_inside),
            ("fraction_far", self.fraction_far),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(field, format!("must be in [0, 1], got {v}"));
            }
        }
        if self.fraction_surface + self.fraction_inside + self.fraction_far > 1.0 + 1e-12 {
            return bad("fraction_far", "the surface, inside and far fractions add up to more than 1".into());
        }
        if !pos(self.surface_margin_m) || self.surface_margin_m > 1.0 {
            return bad("surface_margin_m", format!("must be in (0, 1] m, got {}", self.surface_margin_m));
        }
        if self.n_noisy < 2 || self.n_noisy > crate::dataset::MAX_NOISY {
            return bad("n_noisy", format!("must be in [2, {}], got {}", crate::dataset::MAX_NOISY, self.n_noisy));
        }
        if !pos(self.sigma_m) || self.sigma_m > 1.0 {
            return bad("sigma_m", format!("must be in (0, 1] m, got {}", self.sigma_m));
        }
        if self.epochs == 0 || self.epochs > 100_000 {
            return bad("epochs", format!("must be in [1, 100000], got {}", self.epochs));
        }
        if self.batch_size == 0 || self.batch_size > 1 << 20 {
            return bad("batch_size", format!("must be in [1, {}], got {}", 1 << 20, self.batch_size));
        }
        for (field, v) in [("learning_rate", self.learning_rate), ("final_learning_rate", self.final_learning_rate)] {
            if !(v.is_finite() && v > 0.0 && v < 1.0) {
                return bad(field, format!("must be in (0, 1), got {v}"));
            }
        }
        if !(self.initial_std_m.is_finite() && self.initial_std_m > 0.0 && self.initial_std_m < 10.0) {
            return bad("initial_std_m", format!("must be in (0, 10) m, got {}", self.initial_std_m));
        }
        Ok(())
    }

    /// The learning rate of 0-based step `step` of `total` (cosine decay).
    fn learning_rate_at(&self, step: u64, total: u64) -> f32 {
        let t = if total > 1 { (step as f64 / (total - 1) as f64).min(1.0) } else { 1.0 } as f32;
        self.final_learning_rate
            + 0.5 * (self.learning_rate - self.final_learning_rate) * (1.0 + (std::f32::consts::PI * t).cos())
    }
}

/// One link's region: its enclosing sphere in its own frame.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LinkRegion {
    /// Link name.
    pub link: String,
    /// Centre c of the link's enclosing sphere, link frame (m).
    pub centre_in_link_m: [f64; 3],
    /// Its radius R (m).
    pub radius_m: f64,
}

/// What `config.json` records of a link-frame model ([`ModelConfig::link_frame`]).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LinkFrameSpec {
    /// Architecture, data and training settings.
    pub settings: LinkFrameSettings,
    /// Per distance link (output order), its region.
    pub links: Vec<LinkRegion>,
    /// Per link (output order), the last epoch's validation μ error (mean absolute, m).
    #[serde(default)]
    pub val_mean_mae_m: Vec<f64>,
}

/// The enclosing sphere of every distance link in its own frame, as the robot computes it
/// (the sphere its collision checks use), with the links' names.
pub fn link_regions(robot: &RobotModel) -> Result<Vec<LinkRegion>, ModelError> {
    let mut poses = robot.new_poses();
    let q: Vec<f64> = robot.group_bounds().iter().map(|&(lo, hi)| 0.5 * (lo.max(-3.0) + hi.min(3.0))).collect();
    robot.fk(&q, &mut poses)?;
    robot
        .distance_links()
        .iter()
        .map(|&l| {
            let link = &robot.links()[l];
            if link.shapes.is_empty() {
                return Err(ModelError::Settings {
                    field: "links",
                    message: format!("distance link '{}' has no collision geometry to learn", link.name),
                });
            }
            let (c, r) = poses.link_bound_in_world(l);
            let c = poses.world_from_link(l).inverse_transform_point(&c);
            Ok(LinkRegion { link: link.name.clone(), centre_in_link_m: [c.x, c.y, c.z], radius_m: r })
        })
        .collect()
}

/// One link's points: `[y0, y1, y2, d, m, v]` per row (link frame, m; the noisy samples' mean
/// and biased variance).
pub struct LinkData {
    /// Training rows, 6 values each.
    pub train: Vec<f32>,
    /// Validation rows.
    pub val: Vec<f32>,
}

/// Values per data row.
const ROW: usize = 6;

/// A uniform direction.
fn direction(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v: Vector3<f64> =
            Vector3::new(StandardNormal.sample(rng), StandardNormal.sample(rng), StandardNormal.sample(rng));
        let n = v.norm();
        if n > 1e-9 {
            return v / n;
        }
    }
}

/// Draws `rows` points for link `link` of `robot` (region `region`) with stream `stream`.
fn draw_points(
    robot: &RobotModel,
    link: usize,
    region: &LinkRegion,
    s: &LinkFrameSettings,
    rows: usize,
    stream: u64,
) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
    rng.set_stream(stream);
    let shapes = &robot.links()[link].shapes;
    let dist = |p: &Point3<f64>| shapes.iter().map(|sh| sh.signed_distance_in_link(p)).fold(f64::INFINITY, f64::min);
    let c = Vector3::from(region.centre_in_link_m);
    let near = region.radius_m + s.near_region_m;
    let reach = s.reach_m.max(near * 1.001);
    let n_surface = (rows as f64 * s.fraction_surface).round() as usize;
    let n_inside = (rows as f64 * s.fraction_inside).round() as usize;
    let n_far = (rows as f64 * s.fraction_far).round() as usize;
    let mut out = Vec::with_capacity(rows * ROW);
    let mut push = |p: Point3<f64>, d: f64, rng: &mut ChaCha8Rng| {
        let (m, v) = noisy_statistics(d, s.sigma_m, s.n_noisy, rng);
        out.extend_from_slice(&[p.x as f32, p.y as f32, p.z as f32, d as f32, m as f32, v as f32]);
    };
    for i in 0..rows {
        let (p, d) = if i < n_surface + n_inside {
            let want_inside = i >= n_surface;
            // Rejection from one shape's grown ball; after many misses, any point of that ball.
            let mut found = None;
            for _ in 0..1000 {
                let sh = &shapes[rng.gen_range(0..shapes.len())];
                let (sc, sr) = sh.bounding_sphere_in_link();
                let r = (sr + s.surface_margin_m) * rng.gen::<f64>().cbrt();
                let p = sc + direction(&mut rng) * r;
                let d = dist(&p);
                if (want_inside && d < 0.0) || (!want_inside && (0.0..=s.surface_margin_m).contains(&d)) {
                    found = Some((p, d));
                    break;
                }
            }
            match found {
                Some(f) => f,
                None => {
                    let p = Point3::from(c + direction(&mut rng) * near * rng.gen::<f64>().cbrt());
                    (p, dist(&p))
                }
            }
        } else if i < n_surface + n_inside + n_far {
            let t = near * (rng.gen::<f64>() * (reach / near).ln()).exp();
            let p = Point3::from(c + direction(&mut rng) * t);
            (p, dist(&p))
        } else {
            let p = Point3::from(c + direction(&mut rng) * near * rng.gen::<f64>().cbrt());
            (p, dist(&p))
        };
        push(p, d, &mut rng);
    }
    out
}

/// Generates every link's points (links in parallel; the data do not depend on the thread
/// count).
pub fn generate_link_data(robot: &RobotModel, s: &LinkFrameSettings) -> Result<Vec<LinkData>, ModelError> {
    s.validate()?;
    let regions = link_regions(robot)?;
    Ok(robot
        .distance_links()
        .par_iter()
        .zip(regions.par_iter())
        .enumerate()
        .map(|(k, (&l, region))| LinkData {
            train: draw_points(robot, l, region, s, s.rows_per_link, k as u64),
            val: draw_points(robot, l, region, s, s.validation_rows_per_link, 1000 + k as u64),
        })
        .collect())
}

/// Per row: ln σ + ((m − μ)² + v)/(2σ²) + w·KL(N(μ, σ²) ‖ N(0, 1)), with its gradients in μ and
/// σ (the paper's ELBO per noisy sample, §IV-A; w = 1/|NS|). Returns the loss without ½ ln 2π.
#[inline]
fn row_loss(mu: f32, s: f32, m: f32, v: f32, w: f32) -> (f64, f32, f32) {
    let e = m - mu;
    let sq = e * e + v;
    let s2 = s * s;
    let loss = s.ln() + sq / (2.0 * s2) + w * (-s.ln() + 0.5 * (s2 + mu * mu) - 0.5);
    let d_mu = -e / s2 + w * mu;
    let d_s = 1.0 / s - sq / (s2 * s) + w * (-1.0 / s + s);
    (loss as f64, d_mu, d_s)
}

/// A link-frame training run.
pub struct LinkFrameTrainer {
    /// The networks being trained (output order).
    pub nets: Vec<LinkNet>,
    adams: Vec<LinkAdam>,
    encodings: Vec<Encoding>,
    data: Vec<LinkData>,
    /// Per-epoch figures so far.
    pub history: Vec<EpochReport>,
    config: ModelConfig,
    spec: LinkFrameSpec,
}

fn encodings_of(regions: &[LinkRegion], s: &LinkFrameSettings) -> Vec<Encoding> {
    regions
        .iter()
        .map(|r| Encoding {
            centre_in_link: r.centre_in_link_m.map(|v| v as f32),
            radius_m: r.radius_m as f32,
            scale_m: (r.radius_m + s.near_region_m) as f32,
            octaves: s.octaves,
        })
        .collect()
}

impl LinkFrameTrainer {
    /// A new run for `robot`'s distance links: generates the data, initialises the networks.
    pub fn new(robot: &RobotModel, settings: LinkFrameSettings) -> Result<Self, ModelError> {
        settings.validate()?;
        let regions = link_regions(robot)?;
        let data = generate_link_data(robot, &settings)?;
        let encodings = encodings_of(&regions, &settings);
        let nets: Vec<LinkNet> = (0..regions.len())
            .map(|k| {
                let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
                rng.set_stream(2000 + k as u64);
                LinkNet::new(encodings[k].dim(), settings.hidden, settings.depth, settings.initial_std_m, &mut rng)
            })
            .collect();
        let adams = nets.iter().map(|n| LinkAdam::new(n, settings.learning_rate)).collect();
        let data_hash =
            data.iter().fold(0xcbf29ce484222325u64, |h, d| h.rotate_left(7) ^ fnv64(&d.train) ^ fnv64(&d.val));
        let spec = LinkFrameSpec { settings: settings.clone(), links: regions, val_mean_mae_m: Vec::new() };
        let config = ModelConfig {
            format: "ssdf-model".into(),
            version: 1,
            robot: robot.name().to_string(),
            joint_names: robot.group_joint_names().iter().map(|s| s.to_string()).collect(),
            link_names: spec.links.iter().map(|r| r.link.clone()).collect(),
            architecture: Architecture {
                kind: LINK_FRAME_KIND.into(),
                input_dim: encodings.first().map_or(0, |e| e.dim()),
                encoding: "per link: y = link_from_world · x, w = warp((y − c)/S), [w, sin(2^l π w), cos(2^l π w)]"
                    .into(),
                hidden: settings.hidden,
                depth: settings.depth,
                activation: "relu".into(),
                std_activation: "softplus + floor".into(),
                std_floor_m: STD_FLOOR_M,
                n_links: spec.links.len(),
            },
            training: TrainSettings {
                epochs: settings.epochs,
                learning_rate: settings.learning_rate,
                schedule: LrSchedule::Cosine,
                final_learning_rate: settings.final_learning_rate,
                batch_size: settings.batch_size,
                validation_fraction: 0.0,
                seed: settings.seed,
                initial_std_m: settings.initial_std_m,
                ..Default::default()
            },
            dataset: DatasetRef {
                path: "(link-frame points generated from the robot's geometry)".into(),
                data_fnv64: format!("{data_hash:016x}"),
                n_rows: settings.rows_per_link * spec.links.len(),
                settings: DatasetSettings {
                    n_noisy: settings.n_noisy,
                    sigma_m: settings.sigma_m,
                    seed: settings.seed,
                    ..Default::default()
                },
            },
            epochs_done: 0,
            optimizer_steps: 0,
            last_epoch: None,
            checkpoint: None,
            link_frame: Some(spec.clone()),
        };
        Ok(Self { nets, adams, encodings, data, history: Vec::new(), config, spec })
    }

    /// Resumes the run saved in `dir` for `robot` (the data are generated again from the
    /// recorded settings and checked by hash); `epochs` may extend it.
    pub fn resume(dir: &Path, robot: &RobotModel, epochs: Option<usize>) -> Result<Self, ModelError> {
        let config = crate::train::read_config(dir)?;
        let fmt = |message: String| ModelError::Format { path: dir.display().to_string(), message };
        let Some(spec) = config.link_frame.clone() else {
            return Err(fmt("holds a paper-architecture model, not a link-frame one".into()));
        };
        let mut settings = spec.settings.clone();
        if let Some(e) = epochs {
            settings.epochs = e;
        }
        let mut t = Self::new(robot, settings.clone())?;
        if t.config.dataset.data_fnv64 != config.dataset.data_fnv64 || t.spec.links != spec.links {
            return Err(fmt(format!(
                "was trained on data {} of links [{}]; this robot gives {} of links [{}]",
                config.dataset.data_fnv64,
                spec.links.iter().map(|r| r.link.as_str()).collect::<Vec<_>>().join(", "),
                t.config.dataset.data_fnv64,
                t.spec.links.iter().map(|r| r.link.as_str()).collect::<Vec<_>>().join(", ")
            )));
        }
        config.check_checkpoint_file(dir, "model.safetensors")?;
        config.check_checkpoint_file(dir, "optimizer.safetensors")?;
        let model = load_link_frame(dir, &config)?;
        t.nets = model.nets;
        let opt_path = dir.join("optimizer.safetensors");
        let p = opt_path.display().to_string();
        let bytes = std::fs::read(&opt_path).map_err(|source| ModelError::Io { path: p.clone(), source })?;
        let st = safetensors::SafeTensors::deserialize(&bytes)
            .map_err(|e| ModelError::Format { path: p.clone(), message: e.to_string() })?;
        let s = &t.spec.settings;
        for (k, adam) in t.adams.iter_mut().enumerate() {
            let (link, d_in) = (&spec.links[k].link, t.encodings[k].dim());
            for (prefix, moments) in [("m.", &mut adam.m), ("v.", &mut adam.v)] {
                let n = read_net(&st, prefix, link, d_in, s.hidden, s.depth, &p)?;
                *moments = n.all_layers().map(|l| (l.weight.clone(), l.bias.clone())).collect();
            }
            adam.step = config.optimizer_steps;
        }
        t.history = match std::fs::read_to_string(dir.join("train_log.json")) {
            Ok(text) => serde_json::from_str(&text).map_err(|e| ModelError::Format {
                path: dir.join("train_log.json").display().to_string(),
                message: e.to_string(),
            })?,
            Err(_) => Vec::new(),
        };
        t.spec.val_mean_mae_m = spec.val_mean_mae_m;
        Ok(t)
    }

    /// Epochs completed.
    pub fn epochs_done(&self) -> usize {
        self.history.len()
    }
    /// Epochs asked for.
    pub fn epochs_total(&self) -> usize {
        self.spec.settings.epochs
    }
    /// Training points over all links.
    pub fn n_train(&self) -> usize {
        self.data.iter().map(|d| d.train.len() / ROW).sum()
    }
    /// Parameters over all links.
    pub fn parameter_count(&self) -> usize {
        self.nets.iter().map(LinkNet::parameter_count).sum()
    }

    /// One epoch of every link (in parallel); `progress(done_points, total_points)` is called
    /// every few steps from the workers.
    pub fn run_epoch(&mut self, progress: &(dyn Fn(usize, usize) + Sync)) -> EpochReport {
        let t0 = Instant::now();
        let epoch = self.history.len() + 1;
        let s = self.spec.settings.clone();
        let w = 1.0 / s.n_noisy as f32;
        let total = self.n_train();
        let done = std::sync::atomic::AtomicUsize::new(0);
        let steps_per_epoch = (s.rows_per_link.div_ceil(s.batch_size)) as u64;
        let total_steps = steps_per_epoch * s.epochs as u64;
        let mut last_lr = s.learning_rate;
        let losses: Vec<f64> = self
            .nets
            .par_iter_mut()
            .zip(self.adams.par_iter_mut())
            .zip(self.data.par_iter())
            .zip(self.encodings.par_iter())
            .enumerate()
            .map(|(k, (((net, adam), data), enc))| {
                let n = data.train.len() / ROW;
                let mut order: Vec<u32> = (0..n as u32).collect();
                let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
                rng.set_stream(((epoch as u64) << 20) + 3000 + k as u64);
                order.shuffle(&mut rng);
                let mut cache = LinkCache::default();
                let mut grads = net.zero_grads();
                let (mut loss_sum, mut steps) = (0.0, 0usize);
                let d = enc.dim();
                let mut d_out = Vec::new();
                for batch in order.chunks(s.batch_size) {
                    adam.lr = s.learning_rate_at(adam.step, total_steps);
                    let rows = batch.len();
                    cache.input.resize(rows * d, 0.0);
                    for (b, &r) in batch.iter().enumerate() {
                        let row = &data.train[r as usize * ROW..r as usize * ROW + 3];
                        enc.features(enc.warp([row[0], row[1], row[2]]).0, &mut cache.input[b * d..(b + 1) * d]);
                    }
                    net.forward(rows, &mut cache);
                    d_out.resize(rows * 2, 0.0);
                    let scale = 1.0 / rows as f32;
                    let mut l = 0.0;
                    for (b, &r) in batch.iter().enumerate() {
                        let row = &data.train[r as usize * ROW..(r as usize + 1) * ROW];
                        let (mu, sd, os) = predict(enc, &cache.out[2 * b..2 * b + 2], [row[0], row[1], row[2]]);
                        let (li, dmu, ds) = row_loss(mu, sd, row[4], row[5], w);
                        l += li;
                        d_out[2 * b] = scale * dmu * enc.scale_m;
                        d_out[2 * b + 1] = scale * ds * sigmoid(os);
                    }
                    for (gw, gb) in grads.iter_mut() {
                        gw.fill(0.0);
                        gb.fill(0.0);
                    }
                    net.backward(&mut cache, &d_out, &mut grads);
                    adam.update(net, &grads);
                    loss_sum += l / rows as f64;
                    steps += 1;
                    let so_far = done.fetch_add(rows, std::sync::atomic::Ordering::Relaxed) + rows;
                    if steps % 20 == 0 {
                        progress(so_far, total);
                    }
                }
                loss_sum / steps.max(1) as f64
            })
            .collect();
        if let Some(a) = self.adams.first() {
            last_lr = a.lr.min(last_lr);
        }
        let train_time = t0.elapsed().as_secs_f64();
        let val = self.validate();
        let k = self.nets.len().max(1) as f64;
        self.spec.val_mean_mae_m = val.iter().map(|v| v.1).collect();
        let report = EpochReport {
            epoch,
            train_loss: losses.iter().sum::<f64>() / k,
            val_loss: val.iter().map(|v| v.0).sum::<f64>() / k,
            val_mean_mae_m: val.iter().map(|v| v.1).sum::<f64>() / k,
            val_std_mae_m: val.iter().map(|v| v.2).sum::<f64>() / k,
            rows_per_s: total as f64 / train_time,
            learning_rate: last_lr,
            time_s: t0.elapsed().as_secs_f64(),
        };
        self.history.push(report.clone());
        report
    }

    /// Per link: validation loss, mean |μ − d| and mean |σ − σ_true| (m).
    pub fn validate(&self) -> Vec<(f64, f64, f64)> {
        let s = &self.spec.settings;
        let w = 1.0 / s.n_noisy as f32;
        self.nets
            .par_iter()
            .zip(self.data.par_iter())
            .zip(self.encodings.par_iter())
            .map(|((net, data), enc)| {
                let mut cache = LinkCache::default();
                let d = enc.dim();
                let (mut loss, mut mae, mut smae, mut count) = (0.0, 0.0, 0.0, 0usize);
                for chunk in data.val.chunks(4096 * ROW) {
                    let rows = chunk.len() / ROW;
                    cache.input.resize(rows * d, 0.0);
                    for b in 0..rows {
                        let y = [chunk[b * ROW], chunk[b * ROW + 1], chunk[b * ROW + 2]];
                        enc.features(enc.warp(y).0, &mut cache.input[b * d..(b + 1) * d]);
                    }
                    net.forward(rows, &mut cache);
                    for b in 0..rows {
                        let row = &chunk[b * ROW..(b + 1) * ROW];
                        let (mu, sd, _) = predict(enc, &cache.out[2 * b..2 * b + 2], [row[0], row[1], row[2]]);
                        loss += row_loss(mu, sd, row[4], row[5], w).0;
                        mae += (mu - row[3]).abs() as f64;
                        smae += (sd - s.sigma_m as f32).abs() as f64;
                    }
                    count += rows;
                }
                let c = count.max(1) as f64;
                (loss / c, mae / c, smae / c)
            })
            .collect()
    }

    /// Writes the model folder: `model.safetensors`, `optimizer.safetensors`, then
    /// `config.json` (naming both files' hashes), then `train_log.json`, each atomically.
    pub fn save(&mut self, dir: &Path) -> Result<(), ModelError> {
        std::fs::create_dir_all(dir).map_err(|source| ModelError::Io { path: dir.display().to_string(), source })?;
        let mut tensors: Vec<(String, Vec<usize>, Vec<f32>)> = Vec::new();
        let mut opt: Vec<(String, Vec<usize>, Vec<f32>)> = Vec::new();
        for (k, (net, adam)) in self.nets.iter().zip(&self.adams).enumerate() {
            let link = &self.spec.links[k].link;
            tensors.extend(named_tensors(link, net));
            let m_net = with_params(net, &adam.m);
            let v_net = with_params(net, &adam.v);
            for (prefix, n) in [("m", &m_net), ("v", &v_net)] {
                for (name, shape, values) in named_tensors(link, n) {
                    opt.push((format!("{prefix}.{name}"), shape, values));
                }
            }
        }
        let bytes = to_safetensors(&refs(&tensors))?;
        write_atomic(&dir.join("model.safetensors"), &bytes)?;
        let weights_fnv64 = crate::weights::bytes_fnv64(&bytes);
        let opt_bytes = to_safetensors(&refs(&opt))?;
        write_atomic(&dir.join("optimizer.safetensors"), &opt_bytes)?;
        self.config.checkpoint =
            Some(Checkpoint { weights_fnv64, optimizer_fnv64: crate::weights::bytes_fnv64(&opt_bytes) });
        self.config.epochs_done = self.history.len();
        self.config.optimizer_steps = self.adams.first().map_or(0, |a| a.step);
        self.config.last_epoch = self.history.last().cloned();
        self.config.training.epochs = self.spec.settings.epochs;
        self.spec.settings.epochs = self.spec.settings.epochs.max(self.history.len());
        self.config.link_frame = Some(self.spec.clone());
        write_atomic(&dir.join("config.json"), serde_json::to_string_pretty(&self.config).expect("json").as_bytes())?;
        write_atomic(&dir.join("train_log.json"), serde_json::to_string_pretty(&self.history).expect("json").as_bytes())
    }
}

#[inline]
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// μ, σ and o_σ of one point from its head outputs (inside the training region).
#[inline]
fn predict(enc: &Encoding, o: &[f32], y: [f32; 3]) -> (f32, f32, f32) {
    let c = enc.centre_in_link;
    let u = [y[0] - c[0], y[1] - c[1], y[2] - c[2]];
    let t = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
    (t - enc.radius_m + enc.scale_m * o[0], std_of(o[1]), o[1])
}

fn refs(t: &[(String, Vec<usize>, Vec<f32>)]) -> Vec<(String, Vec<usize>, &[f32])> {
    t.iter().map(|(n, s, v)| (n.clone(), s.clone(), &v[..])).collect()
}

/// A copy of `net` with the given per-layer values in place of its parameters (to name the
/// optimiser's moments like the weights).
fn with_params(net: &LinkNet, values: &[(Vec<f32>, Vec<f32>)]) -> LinkNet {
    let mut n = net.clone();
    for (l, (w, b)) in n.all_layers_mut().zip(values) {
        l.weight.clone_from(w);
        l.bias.clone_from(b);
    }
    n
}

/// The tensors of `link`'s network, PyTorch `nn.Linear` names and layout:
/// `links.<link>.layers.<i>.{weight,bias}`, `links.<link>.mean.{weight,bias}` (`[1, hidden]`,
/// `[1]`) and `links.<link>.std.{weight,bias}`.
fn named_tensors(link: &str, net: &LinkNet) -> Vec<(String, Vec<usize>, Vec<f32>)> {
    let mut out = Vec::new();
    for (i, l) in net.layers.iter().enumerate() {
        out.push((format!("links.{link}.layers.{i}.weight"), vec![l.n_out, l.n_in], l.weight.clone()));
        out.push((format!("links.{link}.layers.{i}.bias"), vec![l.n_out], l.bias.clone()));
    }
    let h = net.hidden();
    for (row, name) in ["mean", "std"].iter().enumerate() {
        out.push((format!("links.{link}.{name}.weight"), vec![1, h], net.head.weight[row * h..(row + 1) * h].to_vec()));
        out.push((format!("links.{link}.{name}.bias"), vec![1], vec![net.head.bias[row]]));
    }
    out
}

/// Reads one link's network (or optimiser moments, with `prefix` "m." / "v.") named as
/// [`named_tensors`] writes them.
fn read_net(
    st: &safetensors::SafeTensors<'_>,
    prefix: &str,
    link: &str,
    d_in: usize,
    hidden: usize,
    depth: usize,
    p: &str,
) -> Result<LinkNet, ModelError> {
    let mut layers = Vec::with_capacity(depth);
    let mut n_in = d_in;
    for i in 0..depth {
        let weight = read_tensor(st, &format!("{prefix}links.{link}.layers.{i}.weight"), &[hidden, n_in], p)?;
        let bias = read_tensor(st, &format!("{prefix}links.{link}.layers.{i}.bias"), &[hidden], p)?;
        layers.push(Linear { n_in, n_out: hidden, weight, bias });
        n_in = hidden;
    }
    let mut weight = read_tensor(st, &format!("{prefix}links.{link}.mean.weight"), &[1, hidden], p)?;
    weight.extend(read_tensor(st, &format!("{prefix}links.{link}.std.weight"), &[1, hidden], p)?);
    let mut bias = read_tensor(st, &format!("{prefix}links.{link}.mean.bias"), &[1], p)?;
    bias.extend(read_tensor(st, &format!("{prefix}links.{link}.std.bias"), &[1], p)?);
    Ok(LinkNet { layers, head: Linear { n_in: hidden, n_out: 2, weight, bias } })
}

/// Loads the networks of a link-frame model folder whose `config.json` is `config`.
pub fn load_link_frame(dir: &Path, config: &ModelConfig) -> Result<LinkFrameSdf, ModelError> {
    let path = dir.join("model.safetensors");
    let p = path.display().to_string();
    let fmt = |message: String| ModelError::Format { path: dir.join("config.json").display().to_string(), message };
    let Some(spec) = &config.link_frame else {
        return Err(fmt("architecture 'link-frame' without its 'link_frame' record".into()));
    };
    spec.settings.validate()?;
    let names: Vec<&str> = spec.links.iter().map(|r| r.link.as_str()).collect();
    if names != config.link_names.iter().map(String::as_str).collect::<Vec<_>>() {
        return Err(fmt(format!(
            "link_frame.links [{}] differ from link_names [{}]",
            names.join(", "),
            config.link_names.join(", ")
        )));
    }
    for r in &spec.links {
        if !(r.radius_m.is_finite() && r.radius_m > 0.0 && r.centre_in_link_m.iter().all(|v| v.is_finite())) {
            return Err(fmt(format!(
                "link '{}' has an invalid region (centre {:?}, radius {})",
                r.link, r.centre_in_link_m, r.radius_m
            )));
        }
    }
    let bytes = std::fs::read(&path).map_err(|source| ModelError::Io { path: p.clone(), source })?;
    let st = safetensors::SafeTensors::deserialize(&bytes)
        .map_err(|e| ModelError::Format { path: p.clone(), message: format!("not a safetensors file: {e}") })?;
    let s = &spec.settings;
    let encodings = encodings_of(&spec.links, s);
    let mut nets = Vec::with_capacity(spec.links.len());
    for (k, r) in spec.links.iter().enumerate() {
        nets.push(read_net(&st, "", &r.link, encodings[k].dim(), s.hidden, s.depth, &p)?);
    }
    let expected: usize = nets.iter().map(|n| n.layers.len() * 2 + 4).sum();
    if st.len() != expected {
        return Err(ModelError::Format {
            path: p,
            message: format!("holds {} tensors; the config's {} links need {expected}", st.len(), nets.len()),
        });
    }
    Ok(LinkFrameSdf::new(nets, encodings, s.reach_m as f32, s.sigma_m as f32))
}
