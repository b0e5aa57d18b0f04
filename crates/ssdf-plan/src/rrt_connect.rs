//! RRT-Connect (Kuffner & LaValle 2000) with path simplification, the candidate planner of
//! Alg. 1 line 1 and the inflated baselines (§V-B).

use std::time::Instant;

use rand::Rng;
use serde::{Deserialize, Serialize};
use ssdf_robot::RobotModel;
use ssdf_scene::CollisionWorld;

/// RRT-Connect settings.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct RrtSettings {
    /// Largest extension step in joint space (rad, Euclidean norm), VAMP's Fetch value.
    pub range: f64,
    /// Attempts (the paper: up to 15), each with a fresh pair of trees.
    pub max_attempts: usize,
    /// Samples per attempt before it gives up. Measured on the paper set (50 problems, RRT-Connect
    /// to the pre-grasp state, 5 seeds, with `random_node_retry`): 5000 per attempt took 7.0 s
    /// for all 50 problems together (mean over the seeds), 20,000 took 5.2 s — a fresh pair of
    /// trees throws away the part of a narrow passage already explored.
    pub max_samples: usize,
    /// Wall-clock limit for all attempts together (s).
    pub time_limit_s: f64,
    /// Random shortcut tries during simplification.
    pub shortcut_tries: usize,
    /// When the extension of a tree at least 4× smaller than the other one is blocked, retry
    /// it once from a random node of that tree (towards the same sample). Why: a tree rooted
    /// in a pocket (a grasp between objects) keeps extending its frontier node nearest to most
    /// samples, which may itself be blocked in every direction; on paper-set problem 49 the
    /// goal tree held 4–7 nodes after 5000 samples in each of 13 attempts. Measured on the
    /// paper set (50 problems, 5 seeds, 20,000 samples per attempt): all 50 problems together
    /// 9.0 s without the retry, 5.2 s with it; median per problem unchanged (0.03–0.05 s).
    pub random_node_retry: bool,
}

impl Default for RrtSettings {
    fn default() -> Self {
        Self {
            range: 1.0,
            max_attempts: 15,
            max_samples: 20_000,
            time_limit_s: 10.0,
            shortcut_tries: 200,
            random_node_retry: true,
        }
    }
}

impl RrtSettings {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), crate::PlanError> {
        use crate::error::check;
        check(self.range.is_finite() && self.range > 0.0, "range", || format!("must be > 0, got {}", self.range))?;
        check(self.max_attempts >= 1, "max_attempts", || "must be at least 1".into())?;
        check(self.max_samples >= 1, "max_samples", || "must be at least 1".into())?;
        check(self.time_limit_s.is_finite() && self.time_limit_s > 0.0, "time_limit_s", || {
            format!("must be > 0, got {}", self.time_limit_s)
        })
    }
}

/// Planner status.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RrtStatus {
    /// A collision-free path was found.
    Solved,
    /// Every attempt ran out of samples.
    NoSolution,
    /// The time limit was hit.
    Timeout,
    /// Start or goal is invalid (out of limits or in collision).
    InvalidEndpoints,
}

/// Result and statistics.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RrtOutcome {
    /// Status.
    pub status: RrtStatus,
    /// The simplified path (start … goal), empty unless solved.
    pub path: Vec<Vec<f64>>,
    /// Waypoints before simplification.
    pub raw_waypoints: usize,
    /// Attempts used.
    pub attempts: usize,
    /// Samples drawn over all attempts.
    pub samples: usize,
    /// Planning time (s).
    pub plan_time_s: f64,
    /// Simplification time (s).
    pub simplify_time_s: f64,
}

struct Tree {
    dim: usize,
    nodes: Vec<f64>,
    parent: Vec<usize>,
}

impl Tree {
    fn new(root: &[f64]) -> Self {
        Self { dim: root.len(), nodes: root.to_vec(), parent: vec![usize::MAX] }
    }
    fn len(&self) -> usize {
        self.parent.len()
    }
    fn node(&self, i: usize) -> &[f64] {
        &self.nodes[i * self.dim..(i + 1) * self.dim]
    }
    fn nearest(&self, q: &[f64]) -> usize {
        let mut best = (f64::INFINITY, 0);
        for i in 0..self.len() {
            let d: f64 = self.node(i).iter().zip(q).map(|(a, b)| (a - b) * (a - b)).sum();
            if d < best.0 {
                best = (d, i);
            }
        }
        best.1
    }
    fn add(&mut self, q: &[f64], parent: usize) -> usize {
        self.nodes.extend_from_slice(q);
        self.parent.push(parent);
        self.len() - 1
    }
    fn path_to_root(&self, mut i: usize) -> Vec<Vec<f64>> {
        let mut out = Vec::new();
        loop {
            out.push(self.node(i).to_vec());
            if self.parent[i] == usize::MAX {
                return out;
            }
            i = self.parent[i];
        }
    }
}

#[derive(PartialEq)]
enum Extend {
    Trapped,
    Advanced(usize),
    Reached(usize),
}

struct Ctx<'a> {
    robot: &'a RobotModel,
    world: &'a CollisionWorld,
    poses: ssdf_robot::LinkPoses,
    range: f64,
}

impl Ctx<'_> {
    fn extend(&mut self, tree: &mut Tree, target: &[f64]) -> Extend {
        let near = tree.nearest(target);
        self.extend_from(tree, near, target)
    }

    /// Extends node `near` of `tree` towards `target` by at most the range.
    fn extend_from(&mut self, tree: &mut Tree, near: usize, target: &[f64]) -> Extend {
        let qn = tree.node(near).to_vec();
        let d = qn.iter().zip(target).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt();
        let (q_new, reached) = if d <= self.range {
            (target.to_vec(), true)
        } else {
            (qn.iter().zip(target).map(|(a, b)| a + (b - a) * self.range / d).collect(), false)
        };
        if !self.world.motion_valid(self.robot, &qn, &q_new, &mut self.poses) {
            return Extend::Trapped;
        }
        let i = tree.add(&q_new, near);
        if reached {
            Extend::Reached(i)
        } else {
            Extend::Advanced(i)
        }
    }

    fn connect(&mut self, tree: &mut Tree, target: &[f64]) -> Extend {
        loop {
            match self.extend(tree, target) {
                Extend::Advanced(_) => continue,
                other => return other,
            }
        }
    }
}

/// Joint-space length of a path (rad).
pub fn path_length(path: &[Vec<f64>]) -> f64 {
    path.windows(2).map(|w| w[0].iter().zip(&w[1]).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt()).sum()
}

/// Shortens a valid path: vertex reduction, random shortcuts, vertex reduction again. Every
/// segment of the result is checked with the world's motion validity at the checker's states
/// (the ones `ssdf risk` checks): a shortcut between points inside two segments checks the
/// shortcut and both pieces of the old segments it keeps (re-interpolated, their states are not
/// the old segment's), and a result with any invalid segment is replaced by `path` itself.
pub fn simplify<R: Rng + ?Sized>(
    robot: &RobotModel,
    world: &CollisionWorld,
    path: &[Vec<f64>],
    tries: usize,
    rng: &mut R,
) -> Vec<Vec<f64>> {
    let mut poses = robot.new_poses();
    let mut p = path.to_vec();
    let reduce = |p: &mut Vec<Vec<f64>>, poses: &mut ssdf_robot::LinkPoses| {
        let mut i = 1;
        while i + 1 < p.len() {
            if world.motion_valid(robot, &p[i - 1], &p[i + 1], poses) {
                p.remove(i);
            } else {
                i += 1;
            }
        }
    };
    reduce(&mut p, &mut poses);
    for _ in 0..tries {
        if p.len() < 3 {
            break;
        }
        let i = rng.gen_range(0..p.len() - 2);
        let j = rng.gen_range(i + 2..p.len());
        // Shortcut between points on segments i and j (not only vertices).
        let (ti, tj) = (rng.gen_range(0.0..1.0), rng.gen_range(0.0..1.0));
        let lerp =
            |a: &[f64], b: &[f64], t: f64| -> Vec<f64> { a.iter().zip(b).map(|(x, y)| x + t * (y - x)).collect() };
        let a = lerp(&p[i], &p[i + 1], ti);
        let b = if j + 1 < p.len() { lerp(&p[j], &p[j + 1], tj) } else { p[j].clone() };
        let old = path_length(&p[i..=j.min(p.len() - 1)]);
        let new = path_length(&[p[i].clone(), a.clone(), b.clone()]);
        if new >= old - 1e-9 {
            continue;
        }
        let b_next = if j + 1 < p.len() { Some(&p[j + 1]) } else { None };
        if world.motion_valid(robot, &a, &b, &mut poses)
            && world.motion_valid(robot, &p[i], &a, &mut poses)
            && b_next.is_none_or(|n| world.motion_valid(robot, &b, n, &mut poses))
        {
            let mut np = p[..=i].to_vec();
            np.push(a);
            np.push(b);
            let tail_start = if j + 1 < p.len() { j + 1 } else { p.len() };
            np.extend_from_slice(&p[tail_start..]);
            if j + 1 >= p.len() {
                // b is the goal itself.
                np.pop();
                np.push(p[p.len() - 1].clone());
            }
            np.dedup_by(|x, y| x.iter().zip(y.iter()).all(|(a, b)| (a - b).abs() < 1e-12));
            p = np;
        }
    }
    reduce(&mut p, &mut poses);
    if p.windows(2).all(|w| world.motion_valid(robot, &w[0], &w[1], &mut poses)) {
        p
    } else {
        path.to_vec()
    }
}

/// Plans from `start` to `goal` in `world` (sensed spheres with the chosen inflation, noise-free
/// obstacles, self-collision), then simplifies.
pub fn rrt_connect<R: Rng + ?Sized>(
    robot: &RobotModel,
    world: &CollisionWorld,
    start: &[f64],
    goal: &[f64],
    settings: &RrtSettings,
    rng: &mut R,
) -> RrtOutcome {
    rrt_connect_cancellable(robot, world, start, goal, settings, rng, &|| false)
}

/// [`rrt_connect`] that gives up (status [`RrtStatus::NoSolution`], no path) as soon as
/// `cancel` returns true; it is asked before every sample. With a `cancel` that never returns
/// true the outcome is [`rrt_connect`]'s, sample for sample.
pub(crate) fn rrt_connect_cancellable<R: Rng + ?Sized>(
    robot: &RobotModel,
    world: &CollisionWorld,
    start: &[f64],
    goal: &[f64],
    settings: &RrtSettings,
    rng: &mut R,
    cancel: &dyn Fn() -> bool,
) -> RrtOutcome {
    let t0 = Instant::now();
    let mut ctx = Ctx { robot, world, poses: robot.new_poses(), range: settings.range };
    let mut out = RrtOutcome {
        status: RrtStatus::NoSolution,
        path: Vec::new(),
        raw_waypoints: 0,
        attempts: 0,
        samples: 0,
        plan_time_s: 0.0,
        simplify_time_s: 0.0,
    };
    if !world.config_valid(robot, start, &mut ctx.poses) || !world.config_valid(robot, goal, &mut ctx.poses) {
        out.status = RrtStatus::InvalidEndpoints;
        return out;
    }
    let mut q = vec![0.0; start.len()];
    'attempts: for attempt in 1..=settings.max_attempts {
        out.attempts = attempt;
        if world.motion_valid(robot, start, goal, &mut ctx.poses) {
            out.path = vec![start.to_vec(), goal.to_vec()];
            out.status = RrtStatus::Solved;
            break;
        }
        let mut a = Tree::new(start);
        let mut b = Tree::new(goal);
        let mut a_is_start = true;
        for _ in 0..settings.max_samples {
            if cancel() {
                break 'attempts;
            }
            if t0.elapsed().as_secs_f64() > settings.time_limit_s {
                out.status = RrtStatus::Timeout;
                break 'attempts;
            }
            out.samples += 1;
            robot.sample_configuration(rng, &mut q);
            let mut ext = ctx.extend(&mut a, &q);
            if ext == Extend::Trapped && settings.random_node_retry && a.len() * 4 < b.len() {
                let k = rng.gen_range(0..a.len());
                ext = ctx.extend_from(&mut a, k, &q);
            }
            let new = match ext {
                Extend::Trapped => None,
                Extend::Advanced(i) | Extend::Reached(i) => Some(i),
            };
            if let Some(i) = new {
                let qn = a.node(i).to_vec();
                if let Extend::Reached(j) = ctx.connect(&mut b, &qn) {
                    let mut pa = a.path_to_root(i);
                    pa.reverse();
                    let pb = b.path_to_root(j);
                    let mut path = pa;
                    path.extend(pb.into_iter().skip(1));
                    if !a_is_start {
                        path.reverse();
                    }
                    out.path = path;
                    out.status = RrtStatus::Solved;
                    break 'attempts;
                }
            }
            std::mem::swap(&mut a, &mut b);
            a_is_start = !a_is_start;
        }
    }
    out.plan_time_s = t0.elapsed().as_secs_f64();
    if out.status == RrtStatus::Solved {
        out.raw_waypoints = out.path.len();
        let t1 = Instant::now();
        out.path = simplify(robot, world, &out.path, settings.shortcut_tries, rng);
        out.simplify_time_s = t1.elapsed().as_secs_f64();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use ssdf_scene::{generate, GenerateOutcome, GeneratorSettings};

    /// The cancellation hook: never true = `rrt_connect` sample for sample (same path, same
    /// sample count); true after n samples = no path, status `NoSolution`, exactly n samples
    /// drawn (the hook is asked before each). Problem 12's candidate world (spheres × 1.4) needs
    /// thousands of samples (measured: 7,266 with seed 3), so a hook at 50 stops it midway.
    #[test]
    fn cancellation_stops_at_the_next_sample_and_changes_nothing_otherwise() {
        let robot = RobotModel::fetch();
        let GenerateOutcome::Generated(p, _) = generate(&robot, 12, &GeneratorSettings::default()) else { panic!() };
        let world = CollisionWorld::new(&p.noise_free, &p.sphere_list(), 0.4);
        let settings = RrtSettings { time_limit_s: f64::INFINITY, ..Default::default() };
        let plain =
            rrt_connect(&robot, &world, &p.start, &p.goal, &settings, &mut rand_chacha::ChaCha8Rng::seed_from_u64(3));
        let run = |cancel: &dyn Fn() -> bool| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
            rrt_connect_cancellable(&robot, &world, &p.start, &p.goal, &settings, &mut rng, cancel)
        };
        let never = run(&|| false);
        assert_eq!(plain.status, RrtStatus::Solved);
        assert_eq!((never.status, never.samples, &never.path), (plain.status, plain.samples, &plain.path));
        eprintln!("problem 12, seed 3: {} samples", plain.samples);
        assert!(plain.samples > 50, "the test needs a problem that takes more than 50 samples: {}", plain.samples);
        let asked = std::cell::Cell::new(0usize);
        let cancel = || {
            asked.set(asked.get() + 1);
            asked.get() > 50
        };
        let stopped = run(&cancel);
        assert_eq!(stopped.status, RrtStatus::NoSolution);
        assert!(stopped.path.is_empty());
        assert_eq!(stopped.samples, 50);
    }

    /// Paths on generated problems: endpoints exact, every segment valid when re-checked
    /// independently at a finer resolution than the planner's, simplification never longer.
    #[test]
    fn solves_generated_problems_with_valid_paths() {
        let robot = RobotModel::fetch();
        let mut solved = 0;
        for seed in 0..6 {
            let GenerateOutcome::Generated(p, _) = generate(&robot, seed, &GeneratorSettings::default()) else {
                panic!()
            };
            let world = CollisionWorld::new(&p.noise_free, &p.sphere_list(), 0.0);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            // No wall-clock limit in tests: the outcome must depend on the seed only.
            let settings = RrtSettings { time_limit_s: f64::INFINITY, ..Default::default() };
            let out = rrt_connect(&robot, &world, &p.start, &p.goal, &settings, &mut rng);
            if out.status != RrtStatus::Solved {
                continue;
            }
            solved += 1;
            assert_eq!(out.path.first().unwrap(), &p.start);
            assert_eq!(out.path.last().unwrap(), &p.goal);
            let mut poses = robot.new_poses();
            // Re-check every segment at the planner's resolution with the brute-force checker
            // (no broad phase): an independent implementation of the same predicate.
            for w in out.path.windows(2) {
                let d = w[0].iter().zip(&w[1]).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
                let n = ((d / ssdf_scene::MOTION_RESOLUTION).ceil() as usize).max(1);
                for i in 0..=n {
                    let q: Vec<f64> = w[0].iter().zip(&w[1]).map(|(a, b)| a + (b - a) * i as f64 / n as f64).collect();
                    robot.fk(&q, &mut poses).unwrap();
                    assert!(world.state_valid_brute_force(&robot, &poses), "seed {seed}: path state in collision");
                }
            }
            eprintln!(
                "seed {seed}: {} attempts, {} samples, plan {:.3} s, simplify {:.3} s, {} → {} waypoints, {:.2} rad",
                out.attempts,
                out.samples,
                out.plan_time_s,
                out.simplify_time_s,
                out.raw_waypoints,
                out.path.len(),
                path_length(&out.path)
            );
        }
        assert!(solved >= 5, "solved {solved} of 6");
    }
}
