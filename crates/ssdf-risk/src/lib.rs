//! # ssdf-risk
//!
//! Monte-Carlo risk of a path (§V-B): each sample draws every sensed sphere centre from
//! N(observed centre, σ²I₃); a sample counts as a collision if any state of the path — the
//! waypoints and the straight segments between them at the collision checker's resolution
//! ([`ssdf_scene::MOTION_RESOLUTION`]) — touches a sampled sphere. Noise-free obstacles and
//! self-collision are deterministic: a path that touches them has risk 1.
//!
//! Culling: a sphere whose observed centre is farther than `r + R + cull_sigmas·σ` from every
//! robot shape's bounding sphere (radius R) at every path state can only collide if its noise
//! exceeds `cull_sigmas·σ` in norm; the summed probability of that, Σ P(χ₃ > cull_sigmas), is
//! reported as `culled_tail_bound` (negligible at the default 8σ: 2.3e-13 per sphere).
//!
//! Two estimators: [`mc_risk`] samples whole scenes; [`per_sphere_risk`] uses the independence
//! of the spheres: P(no collision) = Π_r P(sphere r misses the swept path), each factor estimated
//! by sampling that sphere alone. They are independent codes for the same quantity.

use nalgebra::Point3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use ssdf_robot::{Geometry, RobotModel};
use ssdf_scene::{CollisionWorld, Obstacle, MOTION_RESOLUTION};

/// The robot's geometry along a path: world-frame shapes at every checked state.
pub struct SweptPath {
    /// For spheres-only robots: (centre, radius) of every robot sphere at every state.
    spheres: Vec<(Point3<f64>, f64)>,
    /// For other robots: the configurations, checked with exact link distances.
    states: Vec<Vec<f64>>,
    spheres_only: bool,
    /// Number of states checked.
    pub n_states: usize,
}

/// Index in [`path_states`] of each waypoint of `path`.
pub fn waypoint_state_indices(path: &[Vec<f64>]) -> Vec<usize> {
    let mut out = vec![0];
    let mut at = 0;
    for w in path.windows(2) {
        at += ssdf_scene::segment_steps(&w[0], &w[1], MOTION_RESOLUTION);
        out.push(at);
    }
    out
}

/// States of a path at the checker's resolution (waypoints included).
pub fn path_states(path: &[Vec<f64>]) -> Vec<Vec<f64>> {
    ssdf_scene::densify(path, MOTION_RESOLUTION)
}

impl SweptPath {
    /// Computes the swept geometry of `path`.
    pub fn new(robot: &RobotModel, path: &[Vec<f64>]) -> Self {
        let states = path_states(path);
        let spheres_only =
            robot.links().iter().all(|l| l.shapes.iter().all(|s| matches!(s.geometry, Geometry::Sphere { .. })));
        let mut spheres = Vec::new();
        if spheres_only {
            let mut poses = robot.new_poses();
            for q in &states {
                robot.fk_unchecked(q, &mut poses);
                for (l, link) in robot.links().iter().enumerate() {
                    let w = poses.world_from_link(l);
                    for s in &link.shapes {
                        let (c, r) = s.bounding_sphere_in_link();
                        spheres.push((w * c, r));
                    }
                }
            }
        }
        Self { n_states: states.len(), spheres, states, spheres_only }
    }
}

/// Monte-Carlo settings.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct RiskSettings {
    /// Samples (the paper: 20,000).
    pub samples: usize,
    /// Seed.
    pub seed: u64,
    /// Culling distance in σ.
    pub cull_sigmas: f64,
}

impl Default for RiskSettings {
    fn default() -> Self {
        Self { samples: 20_000, seed: 0, cull_sigmas: 8.0 }
    }
}

/// The estimate.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RiskEstimate {
    /// Estimated collision probability.
    pub risk: f64,
    /// Wilson 95 % interval.
    pub ci95: [f64; 2],
    /// Samples.
    pub samples: usize,
    /// Colliding samples (whole-scene estimator).
    pub collisions: usize,
    /// Spheres that can reach the path (after culling).
    pub spheres_near: usize,
    /// Upper bound of the probability mass removed by culling.
    pub culled_tail_bound: f64,
    /// Path states checked.
    pub states: usize,
    /// Whether the path touches a noise-free obstacle or itself (then risk = 1).
    pub deterministic_collision: bool,
}

/// Wilson score 95 % interval for k successes in n trials.
pub fn wilson95(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let z = 1.959_963_984_540_054;
    let nf = n as f64;
    let p = k as f64 / nf;
    let denom = 1.0 + z * z / nf;
    let centre = (p + z * z / (2.0 * nf)) / denom;
    let half = z * (p * (1.0 - p) / nf + z * z / (4.0 * nf * nf)).sqrt() / denom;
    // At k = 0 (k = n) the exact lower (upper) end is 0 (1); rounding would leave ~1e-19.
    let lo = if k == 0 { 0.0 } else { (centre - half).clamp(0.0, p) };
    let hi = if k >= n { 1.0 } else { (centre + half).clamp(p, 1.0) };
    [lo, hi]
}

/// P(‖N(0, I₃)‖ > k): the chi distribution tail with 3 degrees of freedom.
fn chi3_tail(k: f64) -> f64 {
    let phi = (-0.5 * k * k).exp() / (2.0 * std::f64::consts::PI).sqrt();
    // 2·Q(k) + 2kφ(k); Q via a bound Q(k) ≤ φ(k)/k for k > 0.
    2.0 * phi / k + 2.0 * k * phi
}

struct Near {
    centre: Point3<f64>,
    radius: f64,
    /// Indices into SweptPath::spheres (or states) that this sphere can reach, nearest first.
    candidates: Vec<u32>,
    /// Clearance of the observed sphere from the swept path (m): a draw displaced by less
    /// cannot touch it (triangle inequality / 1-Lipschitz distance), so it is rejected
    /// without looking at the candidates.
    clearance_m: f64,
}

fn near_spheres(
    robot: &RobotModel,
    swept: &SweptPath,
    spheres: &[([f64; 3], f64)],
    sigma: f64,
    cull: f64,
) -> (Vec<Near>, f64) {
    let reach_extra = cull * sigma;
    // Spheres in parallel; results kept in sphere order.
    let found: Vec<Option<Near>> = spheres
        .par_iter()
        .map_init(
            || robot.new_poses(),
            |poses, (c, r)| {
                let c = Point3::from(*c);
                // (candidate, clearance of the observed sphere from it)
                let mut cand: Vec<(u32, f64)> = Vec::new();
                if swept.spheres_only {
                    for (i, (p, rr)) in swept.spheres.iter().enumerate() {
                        let gap = (c - p).norm() - r - rr;
                        if gap <= reach_extra {
                            cand.push((i as u32, gap));
                        }
                    }
                } else {
                    for (i, q) in swept.states.iter().enumerate() {
                        robot.fk_unchecked(q, poses);
                        let min_d = (0..robot.links().len())
                            .filter(|&l| !robot.links()[l].shapes.is_empty())
                            .map(|l| robot.signed_distance(poses, l, &c))
                            .fold(f64::INFINITY, f64::min);
                        if min_d - r <= reach_extra {
                            cand.push((i as u32, min_d - r));
                        }
                    }
                }
                if cand.is_empty() {
                    return None;
                }
                cand.sort_by(|a, b| a.1.total_cmp(&b.1));
                let clearance_m = cand[0].1;
                Some(Near {
                    centre: c,
                    radius: *r,
                    candidates: cand.into_iter().map(|(i, _)| i).collect(),
                    clearance_m,
                })
            },
        )
        .collect();
    let culled = found.iter().filter(|n| n.is_none()).count() as f64 * chi3_tail(cull);
    (found.into_iter().flatten().collect(), culled)
}

fn hits(
    robot: &RobotModel,
    swept: &SweptPath,
    near: &Near,
    centre: &Point3<f64>,
    poses: &mut ssdf_robot::LinkPoses,
) -> bool {
    if (centre - near.centre).norm() < near.clearance_m {
        return false;
    }
    if swept.spheres_only {
        near.candidates.iter().any(|&i| {
            let (p, rr) = &swept.spheres[i as usize];
            (centre - p).norm_squared() <= (near.radius + rr).powi(2)
        })
    } else {
        near.candidates.iter().any(|&i| {
            robot.fk_unchecked(&swept.states[i as usize], poses);
            (0..robot.links().len())
                .filter(|&l| !robot.links()[l].shapes.is_empty())
                .any(|l| robot.signed_distance(poses, l, centre) <= near.radius)
        })
    }
}

fn sample_centre(c: &Point3<f64>, sigma: f64, rng: &mut ChaCha8Rng) -> Point3<f64> {
    let n: [f64; 3] = [StandardNormal.sample(rng), StandardNormal.sample(rng), StandardNormal.sample(rng)];
    Point3::new(c.x + sigma * n[0], c.y + sigma * n[1], c.z + sigma * n[2])
}

/// Deterministic part: does any path state touch a noise-free obstacle or itself?
pub fn deterministic_collision(robot: &RobotModel, noise_free: &[Obstacle], path: &[Vec<f64>]) -> bool {
    let world = CollisionWorld::new(noise_free, &[], 0.0);
    let mut poses = robot.new_poses();
    path_states(path).iter().any(|q| {
        robot.fk_unchecked(q, &mut poses);
        !world.state_valid(robot, &poses)
    })
}

/// Swept geometry, the deterministic check, and the spheres that can reach the path.
fn prepare(
    robot: &RobotModel,
    noise_free: &[Obstacle],
    spheres: &[([f64; 3], f64)],
    sigma_m: f64,
    path: &[Vec<f64>],
    s: &RiskSettings,
) -> (SweptPath, bool, Vec<Near>, f64) {
    let swept = SweptPath::new(robot, path);
    let det = deterministic_collision(robot, noise_free, path);
    let (near, culled) = near_spheres(robot, &swept, spheres, sigma_m, s.cull_sigmas);
    (swept, det, near, culled)
}

/// Whole-scene Monte-Carlo risk of `path`.
pub fn mc_risk(
    robot: &RobotModel,
    noise_free: &[Obstacle],
    spheres: &[([f64; 3], f64)],
    sigma_m: f64,
    path: &[Vec<f64>],
    s: &RiskSettings,
) -> RiskEstimate {
    let (swept, det, near, culled) = prepare(robot, noise_free, spheres, sigma_m, path, s);
    if det {
        return RiskEstimate {
            risk: 1.0,
            ci95: [1.0, 1.0],
            samples: s.samples,
            collisions: s.samples,
            spheres_near: near.len(),
            culled_tail_bound: culled,
            states: swept.n_states,
            deterministic_collision: true,
        };
    }
    const CHUNK: usize = 256;
    let n_chunks = s.samples.div_ceil(CHUNK);
    let collisions: usize = (0..n_chunks)
        .into_par_iter()
        .map(|ci| {
            let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
            rng.set_stream(ci as u64);
            let mut poses = robot.new_poses();
            let n = CHUNK.min(s.samples - ci * CHUNK);
            (0..n)
                .filter(|_| {
                    // Draw every near sphere (fixed count per sample keeps streams aligned).
                    let mut hit = false;
                    for sp in &near {
                        let c = sample_centre(&sp.centre, sigma_m, &mut rng);
                        if !hit && hits(robot, &swept, sp, &c, &mut poses) {
                            hit = true;
                        }
                    }
                    hit
                })
                .count()
        })
        .sum();
    RiskEstimate {
        risk: collisions as f64 / s.samples.max(1) as f64,
        ci95: wilson95(collisions, s.samples),
        samples: s.samples,
        collisions,
        spheres_near: near.len(),
        culled_tail_bound: culled,
        states: swept.n_states,
        deterministic_collision: false,
    }
}

/// The independent estimator: 1 − Π_r (1 − p̂_r), each p̂_r from `s.samples` draws of sphere r
/// alone; the interval combines per-sphere Wilson intervals (conservative).
pub fn per_sphere_risk(
    robot: &RobotModel,
    noise_free: &[Obstacle],
    spheres: &[([f64; 3], f64)],
    sigma_m: f64,
    path: &[Vec<f64>],
    s: &RiskSettings,
) -> RiskEstimate {
    let (swept, det, near, culled) = prepare(robot, noise_free, spheres, sigma_m, path, s);
    let per: Vec<usize> = near
        .par_iter()
        .enumerate()
        .map(|(i, sp)| {
            let mut rng = ChaCha8Rng::seed_from_u64(s.seed ^ 0x5eed);
            rng.set_stream(i as u64);
            let mut poses = robot.new_poses();
            (0..s.samples)
                .filter(|_| hits(robot, &swept, sp, &sample_centre(&sp.centre, sigma_m, &mut rng), &mut poses))
                .count()
        })
        .collect();
    let (mut miss, mut miss_lo, mut miss_hi) = (1.0, 1.0, 1.0);
    for &k in &per {
        let [lo, hi] = wilson95(k, s.samples);
        miss *= 1.0 - k as f64 / s.samples as f64;
        miss_lo *= 1.0 - hi;
        miss_hi *= 1.0 - lo;
    }
    let risk = if det { 1.0 } else { 1.0 - miss };
    RiskEstimate {
        risk,
        ci95: if det { [1.0, 1.0] } else { [1.0 - miss_hi, 1.0 - miss_lo] },
        samples: s.samples,
        collisions: per.iter().sum(),
        spheres_near: near.len(),
        culled_tail_bound: culled,
        states: swept.n_states,
        deterministic_collision: det,
    }
}

#[cfg(test)]
mod index_tests {
    use super::*;

    #[test]
    fn waypoint_indices_point_at_the_waypoints_in_the_states() {
        let path = vec![vec![0.0, 0.0], vec![0.3, -0.1], vec![0.3, -0.1 + 1e-4], vec![-1.0, 2.0]];
        let states = path_states(&path);
        let idx = waypoint_state_indices(&path);
        assert_eq!(idx.len(), path.len());
        assert_eq!(*idx.last().unwrap(), states.len() - 1);
        for (j, &i) in idx.iter().enumerate() {
            for (a, b) in states[i].iter().zip(&path[j]) {
                assert!((a - b).abs() < 1e-12, "waypoint {j} at state {i}");
            }
        }
    }
}
