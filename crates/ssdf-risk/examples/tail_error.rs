//! Diagnostic: how the network's errors inflate the Gaussian tails that the planner's bound
//! sums, at the planner's own query points, and whether averaging the network over the robot's
//! exact symmetries lowers them (`docs/history.md`).
//!
//! Reads path files (`ssdf plan --out`; the problem of the same file name in PROBLEM_DIR) and,
//! at every waypoint, takes the (link, sensed sphere) pairs whose true centre distance is 0–15
//! cm. Per distance link it prints the mean absolute error of μ, plain and averaged over the
//! symmetric inputs, and five tail sums Σ G((·)/·) over the pairs: `tail_true` (exact
//! distance, σ* = 2 cm: what Monte-Carlo sees), `tail_net` (the network's μ and σ: what the
//! bound sums), `tail_avg` / `tail_shr` (the averaged μ with the mean σ / with σ² less the
//! spread the averaging removed), then the two halves of `tail_net`: the network's μ with σ*,
//! and the exact distance with the network's σ.
//!
//! Symmetries: the distance from a link distal to a joint to a point is unchanged when the
//! joint moves by a and the point moves with it (torso lift: x + a·axis, every distance link;
//! shoulder pan: x rotated by a about the pan axis, every link but the torso's). The network
//! learns this only approximately, so its errors at the moved inputs differ; their mean errs
//! less where those errors are independent. `--torso A --pan B --ring R`: shifts ±A·i m and
//! ±B·i rad for i = 1..R (default 0.04 m, 0.15 rad, 1 ring: 5 inputs per pair).
//!
//! Usage: cargo run --release -p ssdf-risk --example tail_error -- MODEL_DIR PROBLEM_DIR PATH... [--torso A] [--pan B] [--ring R]
#![allow(missing_docs)]
use nalgebra::{Point3, Rotation3, Unit};
use ssdf_model::{DistanceEval, DistanceModel, NeuralSdf};

fn tail(x: f64) -> f64 {
    ssdf_plan::RiskBound::Exact.value(x)
}

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let mut torso = 0.04;
    let mut pan = 0.15;
    let mut ring = 1usize;
    let mut i = 0;
    while i < args.len() {
        match args[i].as_str() {
            "--torso" => {
                torso = args[i + 1].parse().unwrap();
                args.drain(i..i + 2);
            }
            "--pan" => {
                pan = args[i + 1].parse().unwrap();
                args.drain(i..i + 2);
            }
            "--ring" => {
                ring = args[i + 1].parse().unwrap();
                args.drain(i..i + 2);
            }
            _ => i += 1,
        }
    }
    let robot = ssdf_scene::RobotSpec::fetch().load().unwrap();
    let model = NeuralSdf::load(std::path::Path::new(&args[0])).unwrap().for_robot(&robot).unwrap();
    let prob_dir = std::path::Path::new(&args[1]);
    let links = robot.distance_links().to_vec();
    let k = links.len();
    let group = robot.group().to_vec();
    let (j_torso, j_pan) = (group[0], group[1]);
    let bounds = robot.group_bounds();
    // transforms (dt, dpan)
    let mut shifts: Vec<(f64, f64)> = vec![(0.0, 0.0)];
    for r in 1..=ring {
        let f = r as f64;
        shifts.extend([(f * torso, 0.0), (-f * torso, 0.0), (0.0, f * pan), (0.0, -f * pan)]);
    }
    let m = shifts.len();
    // per link: n, sum|e| plain, sum|e| avg, sum tail true, sum tail plain, sum tail avg (σ mean), sum tail avg (σ shrunk)
    let mut acc = vec![[0.0f64; 9]; k];
    let mut poses = robot.new_poses();
    let mut e = DistanceEval::default();
    for path_file in &args[2..] {
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path_file).unwrap()).unwrap();
        let name = std::path::Path::new(path_file).file_name().unwrap();
        let p = ssdf_scene::Problem::read(&prob_dir.join(name)).unwrap();
        let spheres: Vec<([f64; 3], f64)> = p.sensed_spheres.iter().map(|s| (s.centre, s.radius_m)).collect();
        let wps: Vec<Vec<f64>> = serde_json::from_value(v["waypoints"].clone()).unwrap();
        for q in &wps {
            robot.fk(q, &mut poses).unwrap();
            // which spheres are near any link (true distance 0..0.15 from the centre minus radius)
            let mut near: Vec<usize> = Vec::new();
            let mut truth: Vec<Vec<f64>> = Vec::new();
            for (si, (c, _)) in spheres.iter().enumerate() {
                let d: Vec<f64> = links.iter().map(|&l| robot.signed_distance(&poses, l, &Point3::from(*c))).collect();
                if d.iter().any(|&d| (0.0..0.15).contains(&d)) {
                    near.push(si);
                    truth.push(d);
                }
            }
            if near.is_empty() {
                continue;
            }
            // network under each transform: mus[t][row][link]
            let mut mus = vec![vec![vec![0.0; k]; near.len()]; m];
            let mut sds = vec![vec![vec![0.0; k]; near.len()]; m];
            let mut valid = vec![true; m];
            for (t, &(dt, dp)) in shifts.iter().enumerate() {
                let mut q2 = q.clone();
                q2[0] += dt;
                q2[1] += dp;
                if q2[0] < bounds[0].0 || q2[0] > bounds[0].1 || q2[1] < bounds[1].0 || q2[1] > bounds[1].1 {
                    valid[t] = false;
                    continue;
                }
                // torso axis in world, pan origin/axis in world at q
                let jt = &robot.joints()[j_torso];
                let wt = poses.world_from_link(jt.parent) * jt.parent_from_joint;
                let at = wt.rotation * jt.axis.into_inner();
                let jp = &robot.joints()[j_pan];
                let wp = poses.world_from_link(jp.parent) * jp.parent_from_joint;
                let ap = Unit::new_normalize(wp.rotation * jp.axis.into_inner());
                let op = Point3::from(wp.translation.vector);
                let rot = Rotation3::from_axis_angle(&ap, dp);
                let pts: Vec<[f64; 3]> = near
                    .iter()
                    .map(|&si| {
                        let x = Point3::from(spheres[si].0);
                        // the pan origin moves with the torso too
                        let y = op + rot * (x - op) + at * dt;
                        [y.x, y.y, y.z]
                    })
                    .collect();
                model.eval_points(&q2, &pts, &mut e).unwrap();
                for row in 0..near.len() {
                    for j in 0..k {
                        mus[t][row][j] = e.mean(row, j);
                        sds[t][row][j] = e.std(row, j);
                    }
                }
            }
            for (row, &si) in near.iter().enumerate() {
                let r = spheres[si].1;
                for j in 0..k {
                    let d = truth[row][j];
                    if !(0.0..0.15).contains(&d) {
                        continue;
                    }
                    // link 0 (torso) is not invariant under pan: only torso shifts
                    let ts: Vec<usize> = (0..m).filter(|&t| valid[t] && (j > 0 || shifts[t].1 == 0.0)).collect();
                    let mu0 = mus[0][row][j];
                    let sd0 = sds[0][row][j];
                    let n = ts.len() as f64;
                    let mu_a = ts.iter().map(|&t| mus[t][row][j]).sum::<f64>() / n;
                    let sd_a = ts.iter().map(|&t| sds[t][row][j]).sum::<f64>() / n;
                    let v = ts.iter().map(|&t| (mus[t][row][j] - mu_a).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
                    let s2 = ts.iter().map(|&t| sds[t][row][j].powi(2)).sum::<f64>() / n;
                    let sd_s = (s2 - v * (1.0 - 1.0 / n)).max(0.02f64.powi(2) * 0.81).sqrt();
                    let a = &mut acc[j];
                    a[0] += 1.0;
                    a[1] += (mu0 - d).abs();
                    a[2] += (mu_a - d).abs();
                    a[3] += tail((d - r) / 0.02);
                    a[4] += tail((mu0 - r) / sd0);
                    a[5] += tail((mu_a - r) / sd_a);
                    a[6] += tail((mu_a - r) / sd_s);
                    a[7] += tail((mu0 - r) / 0.02);
                    a[8] += tail((d - r) / sd0);
                }
            }
        }
    }
    println!("{m} transforms (torso ±{torso} m, pan ±{pan} rad, {ring} ring)");
    println!(
        "{:>24} {:>7} {:>9} {:>9} {:>10} {:>10} {:>10} {:>10}",
        "link", "n", "mae", "mae_avg", "tail_true", "tail_net", "tail_avg", "tail_shr"
    );
    println!("(mu_net, sigma*) and (d, sigma_net) tails follow");
    let mut tot = [0.0; 9];
    for (j, a) in acc.iter().enumerate() {
        for i in 0..9 {
            tot[i] += a[i];
        }
        println!(
            "{:>24} {:>7} {:>9.2} {:>9.2} {:>10.4} {:>10.4} {:>10.4} {:>10.4}",
            robot.links()[links[j]].name,
            a[0],
            1e3 * a[1] / a[0].max(1.0),
            1e3 * a[2] / a[0].max(1.0),
            a[3],
            a[4],
            a[5],
            a[6]
        );
        println!("{:>24} mu_net/sigma* {:>10.4}  d/sigma_net {:>10.4}", "", a[7], a[8]);
    }
    println!(
        "{:>24} {:>7} {:>9.2} {:>9.2} {:>10.4} {:>10.4} {:>10.4} {:>10.4}",
        "all",
        tot[0],
        1e3 * tot[1] / tot[0],
        1e3 * tot[2] / tot[0],
        tot[3],
        tot[4],
        tot[5],
        tot[6]
    );
    println!("{:>24} mu_net/sigma* {:>10.4}  d/sigma_net {:>10.4}", "", tot[7], tot[8]);
}
