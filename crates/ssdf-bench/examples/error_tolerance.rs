//! Diagnostic: how accurate must a distance model be for the proposed planner to match the
//! baselines' success? The exact robot geometry ([`OracleDistance`]) with a *systematic* error
//! field of known size added to every μ — a smooth random function of (q, x) per link, as a
//! network's errors are (random Fourier features with a Gaussian spectrum: RMS `e`,
//! correlation exp(−|Δx|²/2ℓx² − |Δq|²/2ℓq²)) — run through the planner exactly as the shipped
//! network is (the same settings, Alg. 1 from the goal back), on the paper set, with the
//! Monte-Carlo risk of every returned path.
//!
//! σ follows the stochastic SDF's σ head, which widens by the model's own error
//! (σ² ≈ σ*² + e², `docs/history.md`):
//! `widen` = √(σ*² + e²), `sensing` = σ* alone.
//!
//! Usage:
//!   cargo run --release -p ssdf-bench --example error_tolerance -- plan E_MM[,E_MM...] LX_M LQ_RAD widen|sensing [COUNT] [FIELD_SEED]
//!   cargo run --release -p ssdf-bench --example error_tolerance -- measure MODEL_DIR [SAMPLES]
//!   cargo run --release -p ssdf-bench --example error_tolerance -- scaled MODEL_DIR L1[,L2...] [COUNT] [FIRST] [all|hand|arm]
//! `scaled` runs the same planner on a given network's own errors scaled by λ: μ = exact +
//! λ (μ_net − exact), σ² = σ*² + λ² (σ_net² − σ*²) (λ = 1: the network, λ = 0: the exact
//! geometry), so that "this network, with half its errors" is measured with the errors' real
//! structure (their heavy tails, their sizes per link, their bias where the planner goes).
//! (FIRST: the generator seed of the first problem, as `ssdf bench --first`; 0 = the paper set;
//! `hand` scales only the wrist, gripper and finger links' errors and gives the others the exact
//! geometry, `arm` the reverse.)
//! `measure` estimates the shipped network's own error size and correlation lengths near the
//! hand (points 3–15 cm outside the wrist, gripper and finger links, random configurations),
//! to choose LX and LQ.
#![allow(missing_docs)]
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ssdf_bench::{run_problem, BenchSettings};
use ssdf_model::{DistanceEval, DistanceModel, ModelError, NeuralSdf};
use ssdf_plan::{DistanceSource, OracleDistance, PlanDirection, SafePlanner};
use ssdf_robot::{Geometry, RobotModel};
use ssdf_scene::generator::{generate, GenerateOutcome, GeneratorSettings};

const FEATURES: usize = 64;

/// One link's error field: f(q, x) = √(2/M) Σ cos(a·q + b·x + φ), E f² = 1.
struct Field {
    a: Vec<Vec<f64>>,
    b: Vec<[f64; 3]>,
    phi: Vec<f64>,
}

impl Field {
    fn new(dof: usize, lx: f64, lq: f64, rng: &mut ChaCha8Rng) -> Self {
        let mut normal = || {
            // Box–Muller: a standard normal from two uniforms.
            let (u, v): (f64, f64) = (rng.gen_range(f64::EPSILON..1.0), rng.gen());
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        };
        let a = (0..FEATURES).map(|_| (0..dof).map(|_| normal() / lq).collect()).collect();
        let b = (0..FEATURES).map(|_| [normal() / lx, normal() / lx, normal() / lx]).collect();
        let phi = (0..FEATURES).map(|_| std::f64::consts::TAU * rng.gen::<f64>()).collect();
        Self { a, b, phi }
    }

    /// f and, into `df_dq`, ∂f/∂q.
    fn eval(&self, q: &[f64], x: &[f64; 3], df_dq: &mut [f64]) -> f64 {
        let c = (2.0 / FEATURES as f64).sqrt();
        df_dq.fill(0.0);
        let mut f = 0.0;
        for m in 0..FEATURES {
            let arg = self.a[m].iter().zip(q).map(|(a, q)| a * q).sum::<f64>()
                + (0..3).map(|i| self.b[m][i] * x[i]).sum::<f64>()
                + self.phi[m];
            f += c * arg.cos();
            let s = -c * arg.sin();
            for (g, a) in df_dq.iter_mut().zip(&self.a[m]) {
                *g += s * a;
            }
        }
        f
    }
}

/// The exact geometry with `error_m` × a per-link field added to μ.
struct PerturbedOracle {
    inner: OracleDistance,
    fields: Vec<Field>,
    error_m: f64,
    widen_sigma: bool,
}

impl PerturbedOracle {
    fn edit(&self, q: &[f64], points: &[[f64; 3]], out: &mut DistanceEval, with_jacobian: bool) {
        let (k, n) = (out.n_links, out.dof);
        let mut df = vec![0.0; n];
        for (r, x) in points.iter().enumerate() {
            for (j, field) in self.fields.iter().enumerate().take(k) {
                let f = field.eval(q, x, &mut df);
                out.mean[r * k + j] += self.error_m * f;
                if self.widen_sigma {
                    let s = out.std[r * k + j];
                    out.std[r * k + j] = (s * s + self.error_m * self.error_m).sqrt();
                }
                if with_jacobian {
                    for (g, d) in out.dmean_dq[(r * k + j) * n..(r * k + j + 1) * n].iter_mut().zip(&df) {
                        *g += self.error_m * d;
                    }
                }
            }
        }
    }
}

impl DistanceModel for PerturbedOracle {
    fn link_names(&self) -> &[String] {
        self.inner.link_names()
    }
    fn dof(&self) -> usize {
        self.inner.dof()
    }
    fn eval_points(&self, q: &[f64], points: &[[f64; 3]], out: &mut DistanceEval) -> Result<(), ModelError> {
        self.inner.eval_points(q, points, out)?;
        self.edit(q, points, out, true);
        Ok(())
    }
}

/// Exact geometry plus λ × a network's own error (see `scaled` in the header).
struct ScaledNetwork {
    exact: OracleDistance,
    net: NeuralSdf,
    lambda: f64,
    sigma_m: f64,
    /// Links whose error is scaled; the others take the exact geometry (λ = 0).
    scaled_links: Vec<bool>,
}

impl DistanceModel for ScaledNetwork {
    fn link_names(&self) -> &[String] {
        self.exact.link_names()
    }
    fn dof(&self) -> usize {
        self.exact.dof()
    }
    fn eval_points(&self, q: &[f64], points: &[[f64; 3]], out: &mut DistanceEval) -> Result<(), ModelError> {
        let mut net = DistanceEval::default();
        self.net.eval_points(q, points, &mut net)?;
        self.exact.eval_points(q, points, out)?;
        let s2 = self.sigma_m * self.sigma_m;
        let k = out.n_links;
        let lambda_of = |i: usize| if self.scaled_links[i % k] { self.lambda } else { 0.0 };
        for i in 0..out.mean.len() {
            let l = lambda_of(i);
            out.mean[i] += l * (net.mean[i] - out.mean[i]);
            out.std[i] = (s2 + l * l * (net.std[i] * net.std[i] - s2)).sqrt();
        }
        let n = out.dof;
        for (i, (g, d)) in out.dmean_dq.iter_mut().zip(&net.dmean_dq).enumerate() {
            *g += lambda_of(i / n) * (d - *g);
        }
        Ok(())
    }
}

fn paper_set(robot: &RobotModel, first: u64, count: u64) -> Vec<ssdf_scene::Problem> {
    (first..first + count)
        .map(|i| match generate(robot, i, &GeneratorSettings::default()) {
            GenerateOutcome::Generated(p, _) => *p,
            GenerateOutcome::Failed { last_reason, .. } => panic!("seed {i}: {last_reason}"),
        })
        .collect()
}

/// The proposed planner as `ssdf bench` runs it with a model directory (direction auto =
/// reverse), alone, on `problems`: solved, solved above their bound, mean Monte-Carlo risk of
/// the solved, median bound / Monte-Carlo risk.
fn run_set(
    robot: &RobotModel,
    model: Box<dyn DistanceModel + Send>,
    problems: &[ssdf_scene::Problem],
) -> (usize, usize, f64, f64) {
    let settings = BenchSettings { inflations: Vec::new(), direction: PlanDirection::Reverse, ..Default::default() };
    let planner = SafePlanner::new(robot.clone(), DistanceSource::Custom(model), settings.planner_config()).unwrap();
    let (mut solved, mut above, mut risk_sum) = (0, 0, 0.0);
    let mut ratios = Vec::new();
    for p in problems {
        let rows = run_problem(robot, Some(&planner), p, &settings).unwrap();
        let r = rows.iter().find(|r| r.method == "proposed").expect("a proposed row");
        if r.success {
            solved += 1;
            risk_sum += r.mc_risk;
            if r.mc_ci_lo > r.risk_bound {
                above += 1;
            }
            ratios.push(r.risk_bound / r.mc_risk.max(1e-9));
        }
    }
    ratios.sort_by(f64::total_cmp);
    let med = ratios.get(ratios.len() / 2).copied().unwrap_or(f64::NAN);
    (solved, above, risk_sum / solved.max(1) as f64, med)
}

fn scaled(args: &[String]) {
    let robot = RobotModel::fetch();
    let lambdas: Vec<f64> = args[1].split(',').map(|s| s.parse().unwrap()).collect();
    let count: u64 = args.get(2).map_or(50, |s| s.parse().unwrap());
    let first: u64 = args.get(3).map_or(0, |s| s.parse().unwrap());
    let which = args.get(4).map_or("all", String::as_str);
    let is_hand = |n: &str| n.contains("wrist") || n.contains("gripper");
    let problems = paper_set(&robot, first, count);
    let sigma_m = GeneratorSettings::default().sigma_m;
    println!("links scaled: {which} (hand = wrist, gripper and finger links; arm = the others)");
    println!("| λ | solved | above bound | mean MC risk (solved) | median bound / MC | total time (s) |");
    println!("|---|---|---|---|---|---|");
    for &lambda in &lambdas {
        let net = NeuralSdf::load(std::path::Path::new(&args[0])).unwrap().for_robot(&robot).unwrap();
        let exact = OracleDistance::new(robot.clone(), sigma_m);
        let scaled_links = exact
            .link_names()
            .iter()
            .map(|n| match which {
                "all" => true,
                "hand" => is_hand(n),
                "arm" => !is_hand(n),
                other => panic!("links must be all, hand or arm, got {other}"),
            })
            .collect();
        let model = ScaledNetwork { exact, net, lambda, sigma_m, scaled_links };
        let t0 = std::time::Instant::now();
        let (solved, above, risk, med) = run_set(&robot, Box::new(model), &problems);
        println!(
            "| {lambda} | {solved} / {count} | {above} | {risk:.3} | {med:.1} | {:.0} |",
            t0.elapsed().as_secs_f64()
        );
    }
}

fn plan(args: &[String]) {
    let levels: Vec<f64> = args[0].split(',').map(|s| s.parse::<f64>().unwrap() * 1e-3).collect();
    let lx: f64 = args[1].parse().unwrap();
    let lq: f64 = args[2].parse().unwrap();
    let widen = match args[3].as_str() {
        "widen" => true,
        "sensing" => false,
        other => panic!("sigma mode must be widen or sensing, got {other}"),
    };
    let count: u64 = args.get(4).map_or(50, |s| s.parse().unwrap());
    let field_seed: u64 = args.get(5).map_or(0, |s| s.parse().unwrap());
    let robot = RobotModel::fetch();
    let problems = paper_set(&robot, 0, count);
    println!("| e (mm) | σ | ℓx (m) | ℓq (rad) | field seed | solved | above bound | mean MC risk (solved) | median bound / MC | total time (s) |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for &e in &levels {
        let mut rng = ChaCha8Rng::seed_from_u64(field_seed);
        let k = robot.distance_links().len();
        let fields = (0..k).map(|_| Field::new(robot.dof(), lx, lq, &mut rng)).collect();
        let model = PerturbedOracle {
            inner: OracleDistance::new(robot.clone(), GeneratorSettings::default().sigma_m),
            fields,
            error_m: e,
            widen_sigma: widen,
        };
        let t0 = std::time::Instant::now();
        let (solved, above, risk, med) = run_set(&robot, Box::new(model), &problems);
        println!(
            "| {:.1} | {} | {lx} | {lq} | {field_seed} | {solved} / {count} | {above} | {:.3} | {:.1} | {:.0} |",
            e * 1e3,
            if widen { "√(σ*² + e²)" } else { "σ*" },
            risk,
            med,
            t0.elapsed().as_secs_f64()
        );
    }
}

fn measure(args: &[String]) {
    let robot = RobotModel::fetch();
    let model = NeuralSdf::load(std::path::Path::new(&args[0])).unwrap().for_robot(&robot).unwrap();
    let samples: usize = args.get(1).map_or(4000, |s| s.parse().unwrap());
    let oracle = OracleDistance::new(robot.clone(), 0.02);
    let names: Vec<String> = model.link_names().to_vec();
    let hand: Vec<usize> = names
        .iter()
        .enumerate()
        .filter(|(_, n)| n.contains("wrist") || n.contains("gripper"))
        .map(|(i, _)| i)
        .collect();
    let links = robot.distance_links().to_vec();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (lo, hi): (Vec<f64>, Vec<f64>) = robot.group_bounds().into_iter().unzip();
    let mut poses = robot.new_poses();
    let (mut en, mut eo) = (DistanceEval::default(), DistanceEval::default());
    let err = |q: &[f64], x: [f64; 3], k: usize, en: &mut DistanceEval, eo: &mut DistanceEval| {
        model.eval_points(q, &[x], en).unwrap();
        oracle.eval_points(q, &[x], eo).unwrap();
        (en.mean(0, k) - eo.mean(0, k), eo.mean(0, k))
    };
    let dx_steps = [0.005, 0.01, 0.02, 0.05, 0.1];
    let dq_steps = [0.02, 0.05, 0.1, 0.2, 0.5];
    let mut base = Vec::new();
    let mut at_dx = vec![Vec::new(); dx_steps.len()];
    let mut at_dq = vec![Vec::new(); dq_steps.len()];
    let unit = |rng: &mut ChaCha8Rng, dim: usize| {
        let v: Vec<f64> = (0..dim).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let n = v.iter().map(|a| a * a).sum::<f64>().sqrt();
        v.into_iter().map(|a| a / n).collect::<Vec<f64>>()
    };
    while base.len() < samples {
        let q: Vec<f64> = lo.iter().zip(&hi).map(|(a, b)| rng.gen_range(*a..*b)).collect();
        robot.fk(&q, &mut poses).unwrap();
        let k = hand[rng.gen_range(0..hand.len())];
        let shapes = &robot.links()[links[k]].shapes;
        let s = &shapes[rng.gen_range(0..shapes.len())];
        let Geometry::Sphere { radius_m } = s.geometry else { continue };
        let c = poses.world_from_link(links[k]) * s.link_from_shape * nalgebra::Point3::origin();
        let dir = unit(&mut rng, 3);
        let r = radius_m + rng.gen_range(0.03..0.15);
        let x = [c.x + r * dir[0], c.y + r * dir[1], c.z + r * dir[2]];
        let (e0, d) = err(&q, x, k, &mut en, &mut eo);
        if !(0.03..0.15).contains(&d) {
            continue;
        }
        base.push(e0);
        for (i, &h) in dx_steps.iter().enumerate() {
            let u = unit(&mut rng, 3);
            let x1 = [x[0] + h * u[0], x[1] + h * u[1], x[2] + h * u[2]];
            at_dx[i].push(err(&q, x1, k, &mut en, &mut eo).0);
        }
        for (i, &h) in dq_steps.iter().enumerate() {
            let u = unit(&mut rng, q.len());
            let q1: Vec<f64> =
                q.iter().zip(&u).zip(lo.iter().zip(&hi)).map(|((q, u), (a, b))| (q + h * u).clamp(*a, *b)).collect();
            at_dq[i].push(err(&q1, x, k, &mut en, &mut eo).0);
        }
    }
    let rms = (base.iter().map(|e| e * e).sum::<f64>() / base.len() as f64).sqrt();
    let corr = |a: &[f64], b: &[f64]| {
        let n = a.len() as f64;
        let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
        let cov = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum::<f64>();
        let va = a.iter().map(|x| (x - ma) * (x - ma)).sum::<f64>();
        let vb = b.iter().map(|y| (y - mb) * (y - mb)).sum::<f64>();
        cov / (va * vb).sqrt()
    };
    let mean = base.iter().sum::<f64>() / base.len() as f64;
    println!(
        "{} samples, hand links ({}), points 3–15 cm from the link: error RMS {:.2} mm, mean {:+.2} mm",
        base.len(),
        hand.iter().map(|&k| names[k].as_str()).collect::<Vec<_>>().join(", "),
        rms * 1e3,
        mean * 1e3
    );
    for (i, h) in dx_steps.iter().enumerate() {
        println!("  |Δx| = {:.3} m: correlation {:.2}", h, corr(&base, &at_dx[i]));
    }
    for (i, h) in dq_steps.iter().enumerate() {
        println!("  |Δq| = {:.2} rad: correlation {:.2}", h, corr(&base, &at_dq[i]));
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("plan") if args.len() >= 5 => plan(&args[1..]),
        Some("measure") if args.len() >= 2 => measure(&args[1..]),
        Some("scaled") if args.len() >= 3 => scaled(&args[1..]),
        _ => {
            eprintln!("usage: error_tolerance plan E_MM[,..] LX_M LQ_RAD widen|sensing [COUNT] [FIELD_SEED]");
            eprintln!("       error_tolerance scaled MODEL_DIR L1[,..] [COUNT] [FIRST] [all|hand|arm]");
            eprintln!("       error_tolerance measure MODEL_DIR [SAMPLES]");
            std::process::exit(2);
        }
    }
}
