//! Training data for the stochastic SDF (§V-A): random configurations, points uniform in the
//! workspace, near and inside each link, the true signed distance to each distance link, and
//! |NS| noisy samples N(d, σ²) per distance.
//!
//! The noisy samples enter the loss only through the Gaussian negative log-likelihood, whose sum
//! over samples depends on them only through their mean and (biased) variance — so each row
//! stores those two sufficient statistics per link instead of all |NS| values, and the training
//! loss is exactly the NLL of all samples.
//!
//! File format (`.ssdfd`): the 8 bytes `SSDFDATA`, a little-endian `u32` format version (1), a
//! `u64` header length, the header as JSON ([`DatasetHeader`]), then `n_rows × row_floats`
//! little-endian f32 values. Row layout: q (n), x (3, base frame, m), true distance (K, m),
//! noisy-sample mean (K, m), noisy-sample variance (K, m²).

use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal, UnitBall, UnitSphere};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use ssdf_robot::RobotModel;

use crate::ModelError;

const MAGIC: &[u8; 8] = b"SSDFDATA";
const VERSION: u32 = 1;

/// Dataset generation settings; the defaults are the paper's (§V-A).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct DatasetSettings {
    /// |Q|: configurations, uniform within the joint limits (continuous joints in [−π, π]).
    pub n_configs: usize,
    /// |P_R|: points per configuration uniform in the workspace box.
    pub n_random: usize,
    /// |P_N| / K: points per link within `near_margin_m` outside its surface.
    pub n_near_per_link: usize,
    /// |P_I| / K: points per link inside it.
    pub n_inside_per_link: usize,
    /// |NS|: noisy distance samples per (point, link).
    pub n_noisy: usize,
    /// σ of the simulated sensor noise on distances (m).
    pub sigma_m: f64,
    /// How far outside a link surface "near" points lie at most (m).
    pub near_margin_m: f64,
    /// How near points are drawn. `false` (the shipped model's datasets): uniform in the ball of
    /// radius r + `near_margin_m` around one of the link's shapes (bounding sphere of radius r),
    /// kept when 0 < d ≤ `near_margin_m` — the density grows with the distance, so with a wide
    /// margin most points lie far out. `true`: a uniform direction at distance r + U·margin
    /// from the shape's centre (U uniform in (0, 1)), kept under the same test — about
    /// uniform in the distance to the surface, so a wide margin still covers contact.
    #[serde(default)]
    pub near_uniform_in_distance: bool,
    /// Near points per link for the links named here instead of `n_near_per_link` (link name
    /// → count), e.g. more near the hand, whose distances decide a grasp's risk bound. Every
    /// name must be one of the robot's distance links. Empty (the default) = the paper's
    /// uniform count.
    #[serde(default)]
    pub near_per_link_override: std::collections::BTreeMap<String, usize>,
    /// Workspace box minimum corner (base frame, m).
    pub workspace_min_m: [f64; 3],
    /// Workspace box maximum corner (base frame, m).
    pub workspace_max_m: [f64; 3],
    /// RNG seed; configuration i uses stream i, so the data do not depend on thread count.
    pub seed: u64,
    /// Task focus: configurations (planning-group order) around which a fraction
    /// `focus_fraction` of the |Q| configurations is drawn instead of uniformly — e.g. the
    /// waypoints of paths planned on problems like the ones the model will serve, so the
    /// network is most accurate where a planner asks. Empty (the default, the paper) = every
    /// configuration uniform in the limits. Every entry must have the group's length, finite
    /// values and lie within the joint limits (continuous joints are wrapped). Not written to
    /// headers (they can hold tens of thousands): the header's [`Self::focus`] records their
    /// count, hash and source instead.
    #[serde(skip)]
    pub focus_configurations: Vec<Vec<f64>>,
    /// What the focus configurations were: filled in by [`Dataset::generate`] in the header's
    /// copy of the settings (count and hash; `source` is kept from here, e.g. the files they
    /// were read from). `None` without focus configurations.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub focus: Option<FocusRecord>,
    /// Probability that a configuration is drawn around a focus configuration (one of them
    /// uniformly at random) rather than uniformly in the limits; only used with focus
    /// configurations. The rest keep the model accurate elsewhere.
    #[serde(default = "default_focus_fraction")]
    pub focus_fraction: f64,
    /// Gaussian jitter added to a focus configuration, per joint, as a fraction of the joint's
    /// range (2π for continuous joints); the result is clamped into the limits (continuous
    /// joints wrapped into [−π, π]). 0 = the focus configurations themselves.
    #[serde(default = "default_focus_jitter")]
    pub focus_jitter: f64,
}

/// The record of a dataset's focus configurations kept in its header.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct FocusRecord {
    /// Number of focus configurations.
    pub count: usize,
    /// FNV-1a 64-bit hash of their values (as f32, in order), hex.
    pub fnv64: String,
    /// Where they came from (free text, e.g. the files they were read from).
    pub source: String,
}

fn default_focus_fraction() -> f64 {
    0.8
}

fn default_focus_jitter() -> f64 {
    0.03
}

impl Default for DatasetSettings {
    fn default() -> Self {
        Self {
            n_configs: 3000,
            n_random: 500,
            n_near_per_link: 10,
            n_inside_per_link: 20,
            n_noisy: 50,
            sigma_m: 0.02,
            near_margin_m: 0.03,
            near_uniform_in_distance: false,
            near_per_link_override: Default::default(),
            // Covers the Fetch arm's reach around the base (shoulder ≈ 1 m high, reach ≈ 1.1 m).
            workspace_min_m: [-0.5, -1.1, 0.0],
            workspace_max_m: [1.3, 1.1, 1.9],
            seed: 0,
            focus_configurations: Vec::new(),
            focus: None,
            focus_fraction: default_focus_fraction(),
            focus_jitter: default_focus_jitter(),
        }
    }
}

/// Most rows a dataset may hold (about 24 GB at the Fetch's 8 joints would be 10⁹ rows; this
/// keeps one well inside a 24 GB machine).
pub const MAX_DATASET_ROWS: u64 = 400_000_000;
/// Most noisy samples per point (their statistics are drawn in O(1) above 256, so more adds
/// nothing).
pub const MAX_NOISY: usize = 1_000_000_000;

impl DatasetSettings {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |field, message: String| Err(ModelError::Settings { field, message });
        if self.n_configs == 0 {
            return bad("n_configs", "must be at least 1".into());
        }
        if self.n_random
            + self.n_near_per_link
            + self.n_inside_per_link
            + self.near_per_link_override.values().sum::<usize>()
            == 0
        {
            return bad("n_random", "no points per configuration".into());
        }
        if self.n_noisy < 2 {
            return bad("n_noisy", format!("must be at least 2, got {}", self.n_noisy));
        }
        // Rows per configuration with every link's near and inside points (11 links for Fetch);
        // the whole dataset must fit in memory (12 + 2n f32 per row).
        let per_link = self.n_near_per_link.max(self.near_per_link_override.values().copied().max().unwrap_or(0))
            + self.n_inside_per_link;
        let per_config = (self.n_random as u128) + (per_link as u128) * 64;
        let rows = per_config.saturating_mul(self.n_configs as u128);
        if rows > MAX_DATASET_ROWS as u128 {
            return bad(
                "n_configs",
                format!(
                    "{} configurations × up to {per_config} points each exceed the {MAX_DATASET_ROWS} rows a dataset may hold",
                    self.n_configs
                ),
            );
        }
        if self.n_noisy > MAX_NOISY {
            return bad("n_noisy", format!("must be at most {MAX_NOISY}, got {}", self.n_noisy));
        }
        if !(self.sigma_m.is_finite() && self.sigma_m > 0.0) {
            return bad("sigma_m", format!("must be positive, got {}", self.sigma_m));
        }
        if !(self.near_margin_m.is_finite() && self.near_margin_m > 0.0) {
            return bad("near_margin_m", format!("must be positive, got {}", self.near_margin_m));
        }
        for a in 0..3 {
            let (lo, hi) = (self.workspace_min_m[a], self.workspace_max_m[a]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return bad("workspace_min_m", format!("axis {a}: need finite min < max, got [{lo}, {hi}]"));
            }
        }
        if !(0.0..=1.0).contains(&self.focus_fraction) {
            return bad("focus_fraction", format!("must lie in [0, 1], got {}", self.focus_fraction));
        }
        if !(self.focus_jitter.is_finite() && self.focus_jitter >= 0.0) {
            return bad("focus_jitter", format!("must be finite and ≥ 0, got {}", self.focus_jitter));
        }
        if let Some((i, q)) =
            self.focus_configurations.iter().enumerate().find(|(_, q)| q.iter().any(|v| !v.is_finite()))
        {
            return bad("focus_configurations", format!("configuration {i} has a non-finite value: {q:?}"));
        }
        Ok(())
    }
}

/// The metadata header of a dataset file.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct DatasetHeader {
    /// Always `ssdf-dataset`.
    pub format: String,
    /// ssdf version that wrote it.
    pub ssdf_version: String,
    /// Robot name.
    pub robot: String,
    /// Planning-group joint names (order of q).
    pub joint_names: Vec<String>,
    /// Distance link names (order of the K columns).
    pub link_names: Vec<String>,
    /// Generation settings.
    pub settings: DatasetSettings,
    /// Rows per configuration (points that were generated; near/inside sampling can fall short
    /// for a link that is too thin, see `shortfall`).
    pub rows_per_config: Vec<u32>,
    /// Total rows.
    pub n_rows: usize,
    /// f32 values per row: n + 3 + 3K.
    pub row_floats: usize,
    /// Fraction of (row, link) distances that are negative (inside), per link.
    pub inside_fraction_per_link: Vec<f64>,
    /// Fraction of rows inside at least one link (the paper: "roughly balanced").
    pub colliding_row_fraction: f64,
    /// Near/inside points that could not be placed (rejection sampling gave up).
    pub shortfall: usize,
    /// FNV-1a 64-bit hash of the row bytes, hex.
    pub data_fnv64: String,
}

/// A dataset in memory.
#[derive(Clone, Debug)]
pub struct Dataset {
    /// Metadata.
    pub header: DatasetHeader,
    /// Rows, `n_rows × row_floats`.
    pub rows: Vec<f32>,
}

/// FNV-1a 64-bit hash of f32 values' little-endian bytes.
pub fn fnv64(values: &[f32]) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for v in values {
        for b in v.to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x100000001b3);
        }
    }
    h
}

impl Dataset {
    /// Number of joints n.
    pub fn dof(&self) -> usize {
        self.header.joint_names.len()
    }
    /// Number of links K.
    pub fn n_links(&self) -> usize {
        self.header.link_names.len()
    }
    /// Row `i`.
    pub fn row(&self, i: usize) -> &[f32] {
        let w = self.header.row_floats;
        &self.rows[i * w..(i + 1) * w]
    }

    /// Generates a dataset for `model`'s planning group and distance links. `progress` is called
    /// (from worker threads) with the number of configurations finished so far.
    pub fn generate(
        model: &RobotModel,
        settings: &DatasetSettings,
        progress: &(dyn Fn(usize) + Sync),
    ) -> Result<Self, ModelError> {
        settings.validate()?;
        let links = model.distance_links().to_vec();
        if links.is_empty() {
            return Err(ModelError::Settings { field: "robot", message: "the robot has no distance links".into() });
        }
        let names: Vec<&str> = links.iter().map(|&l| model.links()[l].name.as_str()).collect();
        if let Some(bad) = settings.near_per_link_override.keys().find(|n| !names.contains(&n.as_str())) {
            return Err(ModelError::Settings {
                field: "near_per_link_override",
                message: format!("'{bad}' is not one of the robot's distance links ({})", names.join(", ")),
            });
        }
        let n = model.dof();
        for (i, q) in settings.focus_configurations.iter().enumerate() {
            if q.len() != n {
                return Err(ModelError::Settings {
                    field: "focus_configurations",
                    message: format!(
                        "configuration {i} has {} values, the planning group has {n} joints ({})",
                        q.len(),
                        model.group_joint_names().join(", ")
                    ),
                });
            }
            model.check_configuration(q).map_err(|e| ModelError::Settings {
                field: "focus_configurations",
                message: format!("configuration {i}: {e}"),
            })?;
        }
        let k = links.len();
        let row_floats = n + 3 + 3 * k;
        let done = AtomicUsize::new(0);
        let per_config: Vec<(Vec<f32>, usize)> = (0..settings.n_configs)
            .into_par_iter()
            .map(|ci| {
                let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
                rng.set_stream(ci as u64);
                let out = one_config(model, &links, settings, &mut rng, row_floats);
                progress(done.fetch_add(1, Ordering::Relaxed) + 1);
                out
            })
            .collect();
        let mut rows = Vec::new();
        let mut rows_per_config = Vec::with_capacity(per_config.len());
        let mut shortfall = 0;
        for (r, s) in per_config {
            rows_per_config.push((r.len() / row_floats) as u32);
            rows.extend_from_slice(&r);
            shortfall += s;
        }
        let n_rows = rows.len() / row_floats;
        let mut inside = vec![0usize; k];
        let mut colliding = 0usize;
        for r in rows.chunks(row_floats) {
            let d = &r[n + 3..n + 3 + k];
            let mut any = false;
            for (c, &v) in inside.iter_mut().zip(d) {
                if v < 0.0 {
                    *c += 1;
                    any = true;
                }
            }
            colliding += any as usize;
        }
        let header = DatasetHeader {
            format: "ssdf-dataset".into(),
            ssdf_version: env!("CARGO_PKG_VERSION").into(),
            robot: model.name().into(),
            joint_names: model.group_joint_names().iter().map(|s| s.to_string()).collect(),
            link_names: links.iter().map(|&l| model.links()[l].name.clone()).collect(),
            settings: {
                let mut recorded = settings.clone();
                recorded.focus = (!settings.focus_configurations.is_empty()).then(|| {
                    let flat: Vec<f32> = settings.focus_configurations.iter().flatten().map(|&v| v as f32).collect();
                    FocusRecord {
                        count: settings.focus_configurations.len(),
                        fnv64: format!("{:016x}", fnv64(&flat)),
                        source: settings.focus.as_ref().map(|f| f.source.clone()).unwrap_or_default(),
                    }
                });
                recorded.focus_configurations = Vec::new();
                recorded
            },
            rows_per_config,
            n_rows,
            row_floats,
            inside_fraction_per_link: inside.iter().map(|&c| c as f64 / n_rows.max(1) as f64).collect(),
            colliding_row_fraction: colliding as f64 / n_rows.max(1) as f64,
            shortfall,
            data_fnv64: format!("{:016x}", fnv64(&rows)),
        };
        Ok(Self { header, rows })
    }

    /// Writes the dataset to `path` (via a temporary file, so no partial file is left behind).
    pub fn write(&self, path: &Path) -> Result<(), ModelError> {
        let io = |source| ModelError::Io { path: path.display().to_string(), source };
        let header = serde_json::to_vec(&self.header).expect("header serialises");
        let tmp = path.with_extension("partial");
        {
            let mut f = std::io::BufWriter::new(std::fs::File::create(&tmp).map_err(io)?);
            f.write_all(MAGIC).map_err(io)?;
            f.write_all(&VERSION.to_le_bytes()).map_err(io)?;
            f.write_all(&(header.len() as u64).to_le_bytes()).map_err(io)?;
            f.write_all(&header).map_err(io)?;
            let mut buf = Vec::with_capacity(self.rows.len() * 4);
            for v in &self.rows {
                buf.extend_from_slice(&v.to_le_bytes());
            }
            f.write_all(&buf).map_err(io)?;
            f.flush().map_err(io)?;
        }
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// Reads and verifies a dataset file (magic, version, sizes, hash).
    pub fn read(path: &Path) -> Result<Self, ModelError> {
        let p = path.display().to_string();
        let fmt = |message: String| ModelError::Format { path: p.clone(), message };
        let bytes = std::fs::read(path).map_err(|source| ModelError::Io { path: p.clone(), source })?;
        if bytes.len() < 20 || &bytes[..8] != MAGIC {
            return Err(fmt("not an ssdf dataset (missing SSDFDATA signature)".into()));
        }
        let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
        if version != VERSION {
            return Err(fmt(format!("dataset format version {version}, this ssdf reads version {VERSION}")));
        }
        let hlen = u64::from_le_bytes(bytes[12..20].try_into().expect("8 bytes")) as usize;
        let body =
            20usize.checked_add(hlen).filter(|&e| e <= bytes.len()).ok_or_else(|| fmt("truncated header".into()))?;
        let header: DatasetHeader =
            serde_json::from_slice(&bytes[20..body]).map_err(|e| fmt(format!("corrupt header: {e}")))?;
        let want = header.n_rows * header.row_floats * 4;
        if bytes.len() - body != want {
            return Err(fmt(format!(
                "truncated or padded data: {} bytes of rows, header says {} rows × {} floats = {want} bytes",
                bytes.len() - body,
                header.n_rows,
                header.row_floats
            )));
        }
        if header.row_floats != header.joint_names.len() + 3 + 3 * header.link_names.len() {
            return Err(fmt("row width does not match the joint and link counts".into()));
        }
        let rows: Vec<f32> =
            bytes[body..].chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect();
        let h = format!("{:016x}", fnv64(&rows));
        if h != header.data_fnv64 {
            return Err(fmt(format!("corrupt data: hash {h} does not match the header's {}", header.data_fnv64)));
        }
        Ok(Self { header, rows })
    }
}

/// A configuration near `base`: per joint `base + jitter · range · N(0, 1)`, clamped into the
/// joint's limits (continuous joints wrapped into [−π, π], their range taken as 2π).
fn focus_configuration(model: &RobotModel, base: &[f64], jitter: f64, rng: &mut ChaCha8Rng, q: &mut [f64]) {
    use std::f64::consts::{PI, TAU};
    for ((v, &b), &j) in q.iter_mut().zip(base).zip(model.group()) {
        let joint = &model.joints()[j];
        let (lo, hi) = joint.planning_bounds();
        let continuous = joint.kind == ssdf_robot::JointKind::Continuous && joint.limits.is_none();
        let range = if continuous { TAU } else { hi - lo };
        let z: f64 = StandardNormal.sample(rng);
        let x = b + jitter * range * z;
        *v = if continuous { (x + PI).rem_euclid(TAU) - PI } else { x.clamp(lo, hi) };
    }
}

/// Rows for one configuration; returns (rows, shortfall).
fn one_config(
    model: &RobotModel,
    links: &[usize],
    s: &DatasetSettings,
    rng: &mut ChaCha8Rng,
    row_floats: usize,
) -> (Vec<f32>, usize) {
    let n = model.dof();
    let k = links.len();
    let mut q = vec![0.0; n];
    if !s.focus_configurations.is_empty() && rng.gen_bool(s.focus_fraction) {
        let base = &s.focus_configurations[rng.gen_range(0..s.focus_configurations.len())];
        focus_configuration(model, base, s.focus_jitter, rng, &mut q);
    } else {
        model.sample_configuration(rng, &mut q);
    }
    let mut poses = model.new_poses();
    model.fk_unchecked(&q, &mut poses);
    let mut points: Vec<Point3<f64>> = Vec::new();
    for _ in 0..s.n_random {
        points.push(Point3::new(
            rng.gen_range(s.workspace_min_m[0]..s.workspace_max_m[0]),
            rng.gen_range(s.workspace_min_m[1]..s.workspace_max_m[1]),
            rng.gen_range(s.workspace_min_m[2]..s.workspace_max_m[2]),
        ));
    }
    let mut shortfall = 0;
    for &l in links {
        let shapes = &model.links()[l].shapes;
        let n_near = s.near_per_link_override.get(&model.links()[l].name).copied().unwrap_or(s.n_near_per_link);
        for (count, inside) in [(n_near, false), (s.n_inside_per_link, true)] {
            for _ in 0..count {
                let mut placed = false;
                for _ in 0..2000 {
                    let shape = &shapes[rng.gen_range(0..shapes.len())];
                    let (c, r) = shape.bounding_sphere_in_link();
                    let p_link = if !inside && s.near_uniform_in_distance {
                        let dir: [f64; 3] = UnitSphere.sample(rng);
                        c + nalgebra::Vector3::from(dir) * (r + rng.gen::<f64>() * s.near_margin_m)
                    } else {
                        let reach = if inside { r } else { r + s.near_margin_m };
                        let u: [f64; 3] = UnitBall.sample(rng);
                        c + nalgebra::Vector3::from(u) * reach
                    };
                    let p = poses.world_from_link(l) * p_link;
                    let d = model.signed_distance(&poses, l, &p);
                    if (inside && d < 0.0) || (!inside && d > 0.0 && d <= s.near_margin_m) {
                        points.push(p);
                        placed = true;
                        break;
                    }
                }
                shortfall += !placed as usize;
            }
        }
    }
    let mut d = vec![0.0; points.len() * k];
    for (i, p) in points.iter().enumerate() {
        for (j, &l) in links.iter().enumerate() {
            d[i * k + j] = model.signed_distance(&poses, l, p);
        }
    }
    let mut rows = Vec::with_capacity(points.len() * row_floats);
    for (i, p) in points.iter().enumerate() {
        rows.extend(q.iter().map(|&v| v as f32));
        rows.extend([p.x as f32, p.y as f32, p.z as f32]);
        let di = &d[i * k..(i + 1) * k];
        rows.extend(di.iter().map(|&v| v as f32));
        let mut means = Vec::with_capacity(k);
        let mut vars = Vec::with_capacity(k);
        for &true_d in di {
            let (m, v) = noisy_statistics(true_d, s.sigma_m, s.n_noisy, rng);
            means.push(m as f32);
            vars.push(v as f32);
        }
        rows.extend(means);
        rows.extend(vars);
    }
    (rows, shortfall)
}

/// Above this |NS| the sufficient statistics are drawn directly instead of summing the samples.
pub const DIRECT_STATISTICS_ABOVE: usize = 256;

/// The mean and biased variance of `n` noisy samples N(d, σ²) (§V-A's |NS| samples).
///
/// For `n ≤` [`DIRECT_STATISTICS_ABOVE`] the samples are drawn one by one and summed (the
/// datasets of the shipped model's earlier stages were made so; this keeps them reproducible
/// bit for bit). Above it the two statistics are drawn from their exact joint law instead, in
/// O(1): the mean ~ N(d, σ²/n) and, independently of it, n·v/σ² ~ χ²(n − 1) (Cochran's
/// theorem) — the same distribution, so a large |NS| (label noise σ/√n on the mean) costs no
/// more to generate than a small one.
pub fn noisy_statistics(true_d: f64, sigma_m: f64, n: usize, rng: &mut impl Rng) -> (f64, f64) {
    if n <= DIRECT_STATISTICS_ABOVE {
        let (mut sum, mut sum_sq) = (0.0f64, 0.0f64);
        for _ in 0..n {
            let z: f64 = StandardNormal.sample(rng);
            let v = true_d + sigma_m * z;
            sum += v;
            sum_sq += v * v;
        }
        let m = sum / n as f64;
        return (m, (sum_sq / n as f64 - m * m).max(0.0));
    }
    let nf = n as f64;
    let z: f64 = StandardNormal.sample(rng);
    let chi2 = rand_distr::ChiSquared::new(nf - 1.0).expect("n − 1 > 0").sample(rng);
    (true_d + sigma_m * z / nf.sqrt(), sigma_m * sigma_m * chi2 / nf)
}

/// The box (base frame, m) that every collision shape of `robot` stays in over its planning
/// group's range, plus `margin_m`: each shape's bounding sphere at `samples` random
/// configurations (seeded by `seed`). The uniform points of a URDF robot's dataset are drawn in
/// it (the built-in Fetch keeps the paper's box).
pub fn reach_box(robot: &RobotModel, samples: usize, margin_m: f64, seed: u64) -> ([f64; 3], [f64; 3]) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    let mut poses = robot.new_poses();
    let mut q = vec![0.0; robot.dof()];
    for k in 0..samples.max(1) {
        if k > 0 {
            robot.sample_configuration(&mut rng, &mut q);
        }
        robot.fk_unchecked(&q, &mut poses);
        for (l, link) in robot.links().iter().enumerate() {
            for (c, shape) in poses.shape_centres_in_world(l).iter().zip(&link.shapes) {
                let r = shape.bounding_sphere_in_link().1;
                for a in 0..3 {
                    lo[a] = lo[a].min(c[a] - r);
                    hi[a] = hi[a].max(c[a] + r);
                }
            }
        }
    }
    if !lo[0].is_finite() {
        return ([-margin_m; 3], [margin_m; 3]);
    }
    (lo.map(|v| v - margin_m), hi.map(|v| v + margin_m))
}

#[cfg(test)]
mod tests;
