//! Diagnostic: the network's error where a planner goes — at every waypoint of the given path
//! files (e.g. the exact-geometry planner's paths, `ssdf plan --model oracle`), for every
//! (distance link, sensed sphere centre) pair with the centre 0–10 cm from the link: per link
//! the mean absolute error, the mean signed error (> 0: the network places the sphere too far,
//! the optimistic side) and the 95th percentile of the absolute error.
//!
//! Usage: cargo run --release -p ssdf-risk --example path_error -- MODEL_DIR PROBLEM_DIR PATH_DIR
//! (paths are matched to problems by file name).
#![allow(missing_docs)]
use nalgebra::Point3;
use ssdf_model::{DistanceEval, DistanceModel, NeuralSdf};
use ssdf_scene::Problem;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let robot = ssdf_scene::RobotSpec::fetch().load().unwrap();
    let model = NeuralSdf::load(std::path::Path::new(&args[1])).unwrap().for_robot(&robot).unwrap();
    let mut files: Vec<_> = std::fs::read_dir(&args[3]).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    let k_links = robot.distance_links().len();
    let mut errs: Vec<Vec<f64>> = vec![Vec::new(); k_links];
    let mut poses = robot.new_poses();
    let mut e = DistanceEval::default();
    let mut n_paths = 0;
    for f in &files {
        let p = Problem::read(&std::path::Path::new(&args[2]).join(f.file_name().unwrap())).unwrap();
        let path: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(f).unwrap()).unwrap();
        let wps: Vec<Vec<f64>> = serde_json::from_value(path["waypoints"].clone()).unwrap();
        let pts: Vec<[f64; 3]> = p.sensed_spheres.iter().map(|s| s.centre).collect();
        n_paths += 1;
        for q in &wps {
            robot.fk(q, &mut poses).unwrap();
            model.eval_points(q, &pts, &mut e).unwrap();
            for (si, s) in p.sensed_spheres.iter().enumerate() {
                for (k, &l) in robot.distance_links().iter().enumerate() {
                    let d = robot.signed_distance(&poses, l, &Point3::from(s.centre));
                    if (0.0..0.10).contains(&d) {
                        errs[k].push(e.mean(si, k) - d);
                    }
                }
            }
        }
    }
    println!("{n_paths} paths");
    println!("{:<24} {:>8} {:>8} {:>8} {:>8}", "link", "n", "mae_mm", "bias_mm", "p95_mm");
    for (k, &l) in robot.distance_links().iter().enumerate() {
        let v = &mut errs[k];
        if v.is_empty() {
            continue;
        }
        let n = v.len() as f64;
        let mae = v.iter().map(|x| x.abs()).sum::<f64>() / n;
        let bias = v.iter().sum::<f64>() / n;
        let mut a: Vec<f64> = v.iter().map(|x| x.abs()).collect();
        a.sort_by(|x, y| x.partial_cmp(y).unwrap());
        let p95 = a[((0.95 * n) as usize).min(a.len() - 1)];
        println!(
            "{:<24} {:>8} {:>8.2} {:>8.2} {:>8.2}",
            robot.links()[l].name,
            v.len(),
            1e3 * mae,
            1e3 * bias,
            1e3 * p95
        );
    }
}
