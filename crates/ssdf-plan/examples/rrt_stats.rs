//! Diagnostic: RRT-Connect statistics (attempts, samples, time) over problem files, to the
//! default approach's pre-grasp state (else the goal), for settings given as
//! `range:max_samples` pairs.
//!
//! Usage: cargo run --release -p ssdf-plan --example rrt_stats -- SEED RANGE:SAMPLES[,...] PROBLEM.json...
#![allow(missing_docs)]
use rand::SeedableRng;
use ssdf_plan::{approach_states, rrt_connect, ApproachSettings, RrtSettings};
use ssdf_scene::{CollisionWorld, Problem};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seed: u64 = args[1].parse().unwrap();
    let variants: Vec<(f64, usize)> = args[2]
        .split(',')
        .map(|v| {
            let (a, b) = v.split_once(':').unwrap();
            (a.parse().unwrap(), b.parse().unwrap())
        })
        .collect();
    let mut times = vec![Vec::new(); variants.len()];
    let mut fails = vec![0; variants.len()];
    for f in &args[3..] {
        let p = Problem::read(std::path::Path::new(f)).unwrap();
        let robot = p.robot.load().unwrap();
        let world = CollisionWorld::new(&p.noise_free, &p.sphere_list(), 0.0);
        let tip = robot.tip_link().unwrap();
        let mut poses = robot.new_poses();
        robot.fk(&p.goal, &mut poses).unwrap();
        let goal_pose = *poses.world_from_link(tip);
        let st = approach_states(&robot, &world, tip, &p.goal, &goal_pose, &ApproachSettings::default());
        let target = st.map(|s| s[0].clone()).unwrap_or(p.goal.clone());
        let mut line = format!("{f}:");
        for (k, &(range, max_samples)) in variants.iter().enumerate() {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let s = RrtSettings { range, max_samples, ..Default::default() };
            let o = rrt_connect(&robot, &world, &p.start, &target, &s, &mut rng);
            let t = o.plan_time_s + o.simplify_time_s;
            times[k].push(t);
            if o.status != ssdf_plan::RrtStatus::Solved {
                fails[k] += 1;
            }
            line += &format!(" | {:.3}s a{} s{} {}", t, o.attempts, o.samples, ssdf_plan::path_length(&o.path) as f32);
        }
        println!("{line}");
    }
    for (k, v) in variants.iter().enumerate() {
        let t = &mut times[k];
        t.sort_by(f64::total_cmp);
        let n = t.len();
        println!(
            "{v:?}: fails {} total {:.2} s median {:.3} p95 {:.3} max {:.3}",
            fails[k],
            t.iter().sum::<f64>(),
            t[n / 2],
            t[((n as f64 * 0.95).ceil() as usize).min(n) - 1],
            t[n - 1]
        );
    }
}
