//! Diagnostic: how free is the neighbourhood of the pre-grasp state (fraction of random
//! straight motions of a given length that are valid), and which contact blocks them.
#![allow(missing_docs)]
use rand::{Rng, SeedableRng};
use ssdf_plan::{approach_states, ApproachSettings};
use ssdf_scene::{CollisionWorld, Problem};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    for f in &args[1..] {
        let p = Problem::read(std::path::Path::new(f)).unwrap();
        let robot = p.robot.load().unwrap();
        let world = CollisionWorld::new(&p.noise_free, &p.sphere_list(), 0.0);
        let free = CollisionWorld::new(&p.noise_free, &[], 0.0);
        let bare = CollisionWorld::new(&[], &[], 0.0);
        let tip = robot.tip_link().unwrap();
        let mut poses = robot.new_poses();
        robot.fk(&p.goal, &mut poses).unwrap();
        let goal_pose = *poses.world_from_link(tip);
        let st = approach_states(&robot, &world, tip, &p.goal, &goal_pose, &ApproachSettings::default());
        let q0 = st.map(|s| s[0].clone()).unwrap_or(p.goal.clone());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut line = format!("{f}:");
        for len in [0.1, 0.3, 1.0] {
            let mut ok = [0; 3];
            let n = 2000;
            let mut q = vec![0.0; 8];
            for _ in 0..n {
                robot.sample_configuration(&mut rng, &mut q);
                let d = q.iter().zip(&q0).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt();
                let qe: Vec<f64> = q0.iter().zip(&q).map(|(a, b)| a + (b - a) * len / d).collect();
                for (k, w) in [&world, &free, &bare].iter().enumerate() {
                    if w.motion_valid(&robot, &q0, &qe, &mut poses) {
                        ok[k] += 1;
                    }
                }
            }
            line += &format!(
                " | len {len}: all {:.3} no-spheres {:.3} self-only {:.3}",
                ok[0] as f64 / n as f64,
                ok[1] as f64 / n as f64,
                ok[2] as f64 / n as f64
            );
            let _ = rng.gen::<u8>();
        }
        println!("{line}");
    }
}
