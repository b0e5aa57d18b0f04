//! Diagnostic: at one waypoint of a path, the network's μ and σ next to the true distance for
//! the (link, sphere) pairs closest to touching.
//!
//! Usage: cargo run --release -p ssdf-risk --example model_vs_truth -- PROBLEM.json PATH.json WAYPOINT MODEL_DIR
#![allow(missing_docs)]
use nalgebra::Point3;
use ssdf_model::{DistanceEval, DistanceModel, NeuralSdf};
use ssdf_scene::Problem;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let p = Problem::read(std::path::Path::new(&args[1])).unwrap();
    let path: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&args[2]).unwrap()).unwrap();
    let i: usize = args[3].parse().unwrap();
    let robot = p.robot.load().unwrap();
    let model = NeuralSdf::load(std::path::Path::new(&args[4])).unwrap().for_robot(&robot).unwrap();
    let wps: Vec<Vec<f64>> = serde_json::from_value(path["waypoints"].clone()).unwrap();
    let q = &wps[i];
    let mut poses = robot.new_poses();
    robot.fk(q, &mut poses).unwrap();
    let pts: Vec<[f64; 3]> = p.sensed_spheres.iter().map(|s| s.centre).collect();
    let mut e = DistanceEval::default();
    model.eval_points(q, &pts, &mut e).unwrap();
    let mut rows = Vec::new();
    for (si, s) in p.sensed_spheres.iter().enumerate() {
        for (k, &l) in robot.distance_links().iter().enumerate() {
            let d = robot.signed_distance(&poses, l, &Point3::from(s.centre));
            rows.push((
                d - s.radius_m,
                e.mean(si, k) - s.radius_m,
                e.std(si, k),
                robot.links()[l].name.clone(),
                s.object.clone(),
            ));
        }
    }
    rows.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap());
    println!("{:>9} {:>9} {:>8}  link / object", "true_m", "model_m", "sigma");
    for r in rows.iter().take(15) {
        println!("{:>9.4} {:>9.4} {:>8.4}  {} / {}", r.0, r.1, r.2, r.3, r.4);
    }
    // Links without a model output (not distance links) that touch spheres.
    let others: Vec<usize> = (0..robot.links().len())
        .filter(|l| !robot.distance_links().contains(l) && !robot.links()[*l].shapes.is_empty())
        .collect();
    for l in others {
        let m = p
            .sensed_spheres
            .iter()
            .map(|s| robot.signed_distance(&poses, l, &Point3::from(s.centre)) - s.radius_m)
            .fold(f64::INFINITY, f64::min);
        if m < 0.06 {
            println!("not modelled: {} at {:.4} m", robot.links()[l].name, m);
        }
    }
}
