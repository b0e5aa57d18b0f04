//! Diagnostic: the Boole sum of per-pair tails G((μ − r)/σ) at each paper problem's goal
//! configuration, with the network and with exact distances, and which pairs make the
//! difference (the largest network-minus-oracle tail gaps, with both models' μ and σ).
//!
//! Usage: cargo run --release -p ssdf-plan --example goal_bound -- MODEL_DIR [COUNT]
#![allow(missing_docs)]
use ssdf_model::{DistanceEval, DistanceModel, NeuralSdf};
use ssdf_plan::{OracleDistance, RiskBound};
use ssdf_scene::generator::{generate, GenerateOutcome, GeneratorSettings};

/// (tail gap, problem, sphere, link, μ network, μ exact, σ network, radius)
type Gap = (f64, u64, usize, usize, f64, f64, f64, f64);

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let count: u64 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(50);
    let robot = ssdf_scene::RobotSpec::fetch().load().unwrap();
    let net = NeuralSdf::load(std::path::Path::new(&args[1])).unwrap().for_robot(&robot).unwrap();
    let oracle = OracleDistance::new(robot.clone(), 0.02);
    let g = |x: f64| RiskBound::Exact.value(x);
    let (mut en, mut eo) = (DistanceEval::default(), DistanceEval::default());
    let mut gaps: Vec<Gap> = Vec::new();
    let (mut tot_n, mut tot_o, mut tot_mu) = (0.0, 0.0, 0.0);
    for seed in 0..count {
        let p = match generate(&robot, seed, &GeneratorSettings::default()) {
            GenerateOutcome::Generated(p, _) => p,
            _ => continue,
        };
        let pts: Vec<[f64; 3]> = p.sensed_spheres.iter().map(|s| s.centre).collect();
        net.eval_points_no_jacobian(&p.goal, &pts, &mut en).unwrap();
        oracle.eval_points_no_jacobian(&p.goal, &pts, &mut eo).unwrap();
        let (mut sn, mut so, mut smu) = (0.0, 0.0, 0.0);
        for (si, s) in p.sensed_spheres.iter().enumerate() {
            for k in 0..en.n_links {
                let tn = g((en.mean(si, k) - s.radius_m) / en.std(si, k));
                let to = g((eo.mean(si, k) - s.radius_m) / eo.std(si, k));
                // Network μ with the sensor's σ: how much is the σ head's doing.
                let tmu = g((en.mean(si, k) - s.radius_m) / 0.02);
                sn += tn;
                so += to;
                smu += tmu;
                gaps.push((tn - to, seed, si, k, en.mean(si, k), eo.mean(si, k), en.std(si, k), s.radius_m));
            }
        }
        println!("problem {seed}: goal Boole sum network {sn:.4}, network μ with σ = 2 cm {smu:.4}, exact {so:.4}");
        tot_n += sn;
        tot_o += so;
        tot_mu += smu;
    }
    println!(
        "mean: network {:.4}, network μ with σ = 2 cm {:.4}, exact {:.4}",
        tot_n / count as f64,
        tot_mu / count as f64,
        tot_o / count as f64
    );
    gaps.sort_by(|a, b| b.0.abs().partial_cmp(&a.0.abs()).unwrap());
    for (gap, seed, si, k, mn, mo, sd, r) in gaps.iter().take(25) {
        println!(
            "gap {gap:+.4}: problem {seed} sphere {si} link {k}: μ net {:.1} mm, exact {:.1} mm, σ net {:.1} mm, r {:.1} mm",
            mn * 1e3, mo * 1e3, sd * 1e3, r * 1e3
        );
    }
}
