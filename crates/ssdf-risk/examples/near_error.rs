//! Diagnostic: the network's error at the sensed sphere centres of the paper set (the points the
//! planner queries), along the straight start→goal segment of each problem (21 states): per
//! distance link the mean absolute error for centres 0–10 cm from the link, the 12 worst
//! errors, and for two link groups (Fetch: torso..forearm, wrist..fingers) the error by band
//! of the true distance from the link surface to the centre.
//!
//! Usage: cargo run --release -p ssdf-risk --example near_error -- MODEL_DIR [COUNT]
#![allow(missing_docs)]
use nalgebra::Point3;
use ssdf_model::{DistanceEval, DistanceModel, NeuralSdf};
use ssdf_scene::generator::{generate, GenerateOutcome, GeneratorSettings};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let count: u64 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(50);
    let robot = ssdf_scene::RobotSpec::fetch().load().unwrap();
    let model = NeuralSdf::load(std::path::Path::new(&args[1])).unwrap().for_robot(&robot).unwrap();
    let edges = [-0.05, 0.0, 0.02, 0.04, 0.06, 0.08, 0.10, 0.15, 0.25];
    let nb = edges.len() - 1;
    // [group][bucket] -> (n, sum |err|, sum err, max |err|)
    let mut acc = vec![vec![(0usize, 0.0f64, 0.0f64, 0.0f64); nb]; 2];
    let mut poses = robot.new_poses();
    let mut per_link = vec![(0usize, 0.0f64); robot.distance_links().len()];
    let mut worst: Vec<(f64, f64, usize, u64, usize)> = Vec::new();
    let mut e = DistanceEval::default();
    for seed in 0..count {
        let p = match generate(&robot, seed, &GeneratorSettings::default()) {
            GenerateOutcome::Generated(p, _) => p,
            _ => continue,
        };
        let pts: Vec<[f64; 3]> = p.sensed_spheres.iter().map(|s| s.centre).collect();
        for t in 0..=20 {
            let a = t as f64 / 20.0;
            let q: Vec<f64> = p.start.iter().zip(&p.goal).map(|(s, g)| s + a * (g - s)).collect();
            robot.fk(&q, &mut poses).unwrap();
            model.eval_points(&q, &pts, &mut e).unwrap();
            for (si, s) in p.sensed_spheres.iter().enumerate() {
                for (k, &l) in robot.distance_links().iter().enumerate() {
                    let d = robot.signed_distance(&poses, l, &Point3::from(s.centre));
                    let Some(b) = (0..nb).find(|&b| d >= edges[b] && d < edges[b + 1]) else { continue };
                    let err = e.mean(si, k) - d;
                    let g = usize::from(k >= 6);
                    if (0.0..0.10).contains(&d) {
                        per_link[k].0 += 1;
                        per_link[k].1 += err.abs();
                        worst.push((err, d, k, seed, t));
                    }
                    let c = &mut acc[g][b];
                    c.0 += 1;
                    c.1 += err.abs();
                    c.2 += err;
                    c.3 = c.3.max(err.abs());
                }
            }
        }
    }
    for (k, c) in per_link.iter().enumerate() {
        println!("link {k}: n {} near mae {:.2} mm", c.0, 1e3 * c.1 / c.0.max(1) as f64);
    }
    worst.sort_by(|a, b| b.0.abs().partial_cmp(&a.0.abs()).unwrap());
    for w in worst.iter().take(12) {
        println!("err {:.1} mm at d {:.1} mm link {} seed {} t {}", 1e3 * w.0, 1e3 * w.1, w.2, w.3, w.4);
    }
    for (g, name) in ["torso..forearm", "wrist..fingers"].iter().enumerate() {
        println!("{name}");
        println!("{:>14} {:>8} {:>9} {:>9} {:>9}", "band_m", "n", "mae_mm", "bias_mm", "max_mm");
        for b in 0..nb {
            let c = acc[g][b];
            if c.0 == 0 {
                continue;
            }
            println!(
                "{:>6.2}..{:<6.2} {:>8} {:>9.2} {:>9.2} {:>9.1}",
                edges[b],
                edges[b + 1],
                c.0,
                1e3 * c.1 / c.0 as f64,
                1e3 * c.2 / c.0 as f64,
                1e3 * c.3
            );
        }
    }
}
