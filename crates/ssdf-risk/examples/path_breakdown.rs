//! Diagnostic: per waypoint of a planned path, the planner's waypoint bound next to an
//! independent estimate from the true robot geometry (`ssdf_scene::state_risk_estimate`) and
//! the Monte-Carlo risk of that single state.
//!
//! Usage: cargo run --release -p ssdf-risk --example path_breakdown -- PROBLEM.json PATH.json
#![allow(missing_docs)]
use ssdf_risk::{mc_risk, RiskSettings};
use ssdf_scene::{state_risk_estimate, Problem};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let p = Problem::read(std::path::Path::new(&args[1])).unwrap();
    let path: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&args[2]).unwrap()).unwrap();
    let robot = p.robot.load().unwrap();
    let spheres = p.sphere_list();
    let sigma = p.sensing.sigma_m();
    let wps: Vec<Vec<f64>> = serde_json::from_value(path["waypoints"].clone()).unwrap();
    let bounds: Vec<f64> = serde_json::from_value(path["waypoint_risk"].clone()).unwrap_or_default();
    let s = RiskSettings { samples: 4000, ..Default::default() };
    println!("{:>4} {:>10} {:>10} {:>10}", "wp", "bound", "estimate", "mc_state");
    for (i, q) in wps.iter().enumerate() {
        let est = state_risk_estimate(&robot, q, &spheres, sigma);
        let mc = mc_risk(&robot, &p.noise_free, &spheres, sigma, std::slice::from_ref(q), &s).risk;
        let b = bounds.get(i).copied().unwrap_or(f64::NAN);
        if est > 1e-4 || b > 1e-4 || mc > 0.0 {
            println!("{i:>4} {b:>10.2e} {est:>10.2e} {mc:>10.4}");
        }
    }
}
