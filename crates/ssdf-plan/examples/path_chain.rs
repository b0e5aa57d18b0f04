//! Diagnostic: the chain (Hunter) and Boole bounds along a planned path, from the network and
//! from exact distances, and from the two mixed: network margins with exact normals, exact
//! margins with network normals — which of the network's μ, σ or ∇ₓμ makes its bound exceed the
//! exact one. Also the angle between the network's and the exact normals of the near pairs.
//!
//! Usage: cargo run --release -p ssdf-plan --example path_chain -- MODEL_DIR PROBLEM.json PATH.json
#![allow(missing_docs)]
use ssdf_model::{DistanceEval, DistanceModel, NeuralSdf};
use ssdf_plan::chain::{ChainBound, ChainEvent};
use ssdf_plan::{OracleDistance, RiskBound};
use ssdf_scene::Problem;

const H: f64 = 0.005;

/// Per pair: (sphere, link, x, normal) for one model at one state.
type Pair = (usize, usize, f64, Option<[f64; 3]>, f64, f64);

fn pairs(m: &dyn DistanceModel, q: &[f64], spheres: &[([f64; 3], f64)]) -> Vec<Pair> {
    let mut pts = Vec::new();
    for (c, _) in spheres {
        pts.push(*c);
        for axis in 0..3 {
            for s in [1.0, -1.0] {
                let mut p = *c;
                p[axis] += s * H;
                pts.push(p);
            }
        }
    }
    let mut e = DistanceEval::default();
    m.eval_points_no_jacobian(q, &pts, &mut e).unwrap();
    let mut out = Vec::new();
    for (si, (_, r)) in spheres.iter().enumerate() {
        for k in 0..e.n_links {
            let b = si * 7;
            let x = (e.mean(b, k) - r) / e.std(b, k);
            let g: [f64; 3] =
                std::array::from_fn(|a| (e.mean(b + 1 + 2 * a, k) - e.mean(b + 2 + 2 * a, k)) / (2.0 * H));
            let n = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
            let normal = (n > 0.1).then(|| [g[0] / n, g[1] / n, g[2] / n]);
            out.push((si, k, x, normal, e.mean(b, k) - r, e.std(b, k)));
        }
    }
    out
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let robot = ssdf_scene::RobotSpec::fetch().load().unwrap();
    let net = NeuralSdf::load(std::path::Path::new(&a[1])).unwrap().for_robot(&robot).unwrap();
    let oracle = OracleDistance::new(robot.clone(), 0.02);
    let problem = Problem::read(std::path::Path::new(&a[2])).unwrap();
    let path: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&a[3]).unwrap()).unwrap();
    let wps: Vec<Vec<f64>> = serde_json::from_value(path["waypoints"].clone()).unwrap();
    let spheres = problem.sphere_list();
    let g = |x: f64| RiskBound::Exact.value(x);
    let names = [
        "net",
        "net x + exact normals",
        "exact x + net normals",
        "exact",
        "net μ, σ = 2 cm, net normals",
        "exact μ, net σ, net normals",
    ];
    let mut chains = vec![ChainBound::new(); 6];
    let mut totals = [0.0f64; 6];
    let mut boole = [0.0f64; 2];
    let mut angles: Vec<f64> = Vec::new();
    for (j, q) in wps.iter().enumerate() {
        let pn = pairs(&net, q, &spheres);
        let po = pairs(&oracle, q, &spheres);
        let mut evs: Vec<Vec<ChainEvent>> = vec![Vec::new(); 6];
        for (n, o) in pn.iter().zip(&po) {
            let (si, k) = (n.0, n.1);
            if g(n.2).max(g(o.2)) < 1e-12 {
                continue;
            }
            boole[0] += g(n.2);
            boole[1] += g(o.2);
            if let (Some(a), Some(b)) = (n.3, o.3) {
                if o.2 < 4.0 {
                    angles.push((a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).clamp(-1.0, 1.0).acos().to_degrees());
                }
            }
            let variants = [(n.2, n.3), (n.2, o.3), (o.2, n.3), (o.2, o.3), (n.4 / 0.02, n.3), (o.4 / n.5, n.3)];
            for (v, (x, nr)) in variants.into_iter().enumerate() {
                evs[v].push(ChainEvent { sphere: si, link: k, x, p: g(x), normal: nr });
            }
        }
        for v in 0..6 {
            totals[v] += chains[v].commit(&evs[v]);
        }
        if std::env::var("TOP").is_ok() {
            let mut top: Vec<(f64, usize, usize, f64, f64)> =
                pn.iter().zip(&po).map(|(n, o)| (g(n.2) - g(o.2), n.0, n.1, n.2, o.2)).collect();
            top.sort_by(|a, b| b.0.abs().partial_cmp(&a.0.abs()).unwrap());
            for (gap, si, k, xn, xo) in top.iter().take(3) {
                println!("  wp {j} sphere {si} link {k}: tail gap {gap:.4}, x net {xn:.2}, x exact {xo:.2}");
            }
        }
        if j % 10 == 0 || j + 1 == wps.len() {
            println!(
                "waypoint {j:3}: chain {}",
                (0..6).map(|v| format!("{:.4}", totals[v])).collect::<Vec<_>>().join(" / ")
            );
        }
    }
    for v in 0..6 {
        println!("chain bound, {}: {:.4}", names[v], totals[v]);
    }
    println!("Boole sum: net {:.4}, exact {:.4}", boole[0], boole[1]);
    angles.sort_by(|a, b| a.partial_cmp(b).unwrap());
    if !angles.is_empty() {
        let q = |f: f64| angles[((angles.len() - 1) as f64 * f) as usize];
        println!(
            "angle network vs exact normal (pairs with exact x < 4, n = {}): median {:.1}°, p90 {:.1}°, max {:.1}°",
            angles.len(),
            q(0.5),
            q(0.9),
            q(1.0)
        );
    }
}
