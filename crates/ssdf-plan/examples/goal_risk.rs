//! Diagnostic: how low can the model's risk bound get while holding the goal *pose* (using the
//! arm's redundancy), starting from the problem's goal configuration? Runs Alg. 1's goal steps on
//! a path that sits at the goal with a huge budget, for three risk weights h, and prints the
//! waypoint risk reached and how far the tip had to leave the goal pose.
//!
//! Usage: cargo run --release -p ssdf-plan --example goal_risk -- PROBLEM.json MODEL_DIR
#![allow(missing_docs)]
use ssdf_model::NeuralSdf;
use ssdf_plan::{plan_safe, SafePlanSettings};
use ssdf_scene::Problem;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 3 {
        eprintln!("usage: goal_risk PROBLEM.json MODEL_DIR");
        std::process::exit(2);
    }
    let p = Problem::read(std::path::Path::new(&args[1])).unwrap();
    let robot = p.robot.load().unwrap();
    let model = NeuralSdf::load(std::path::Path::new(&args[2])).unwrap().for_robot(&robot).unwrap();
    let tip = robot.tip_link().unwrap();
    let mut poses = robot.new_poses();
    robot.fk(&p.goal, &mut poses).unwrap();
    let goal_pose = *poses.world_from_link(tip);
    for h in [1.0, 100.0, 1e4] {
        let s = SafePlanSettings {
            risk_budget: 50.0,
            risk_weight: h,
            max_goal_steps: 40,
            ccik: ssdf_plan::CcikSettings { screen_fraction: 0.0, ..Default::default() },
            ..Default::default()
        };
        // A "path" that sits at the goal: the steps only hold the pose and trade risk.
        let out = plan_safe(
            &ssdf_plan::AlgRun {
                scene: ssdf_plan::PlanScene {
                    robot: &robot,
                    model: &model,
                    certifier: None,
                    spheres: &p.sphere_list(),
                    sensing_sigma_m: p.sensing.sigma_m(),
                    noise_free: &p.noise_free,
                    tip,
                    goal_pose: &goal_pose,
                },
                candidate: &[p.goal.clone(), p.goal.clone()],
            },
            &s,
        );
        let r = &out.waypoint_risk;
        let min = r.iter().cloned().fold(f64::INFINITY, f64::min);
        println!(
            "h {h}: steps {}, first waypoint risk {:.4}, last {:.4}, min {:.4}, pose err {:.4} m",
            out.steps,
            r[0],
            r[r.len() - 1],
            min,
            out.final_position_error_m
        );
    }
}
