//! Diagnostic: where does the collision probability of one configuration (default: the
//! problem's goal) come from? For every sensed sphere, P(sphere hits any robot collision sphere)
//! by per-sphere sampling; summed by object and by robot link.
//!
//! Usage: cargo run --release -p ssdf-risk --example goal_breakdown -- PROBLEM.json [start|goal]
#![allow(missing_docs)]
use std::collections::BTreeMap;

use nalgebra::Point3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use ssdf_scene::Problem;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let p = Problem::read(std::path::Path::new(&args[1])).unwrap();
    let which = args.get(2).map(String::as_str).unwrap_or("goal");
    let q = if which == "start" { p.start.clone() } else { p.goal.clone() };
    let robot = p.robot.load().unwrap();
    let sigma = p.sensing.sigma_m();
    let mut poses = robot.new_poses();
    robot.fk(&q, &mut poses).unwrap();
    let mut rs = Vec::new();
    for (l, link) in robot.links().iter().enumerate() {
        for s in &link.shapes {
            let (c, r) = s.bounding_sphere_in_link();
            rs.push((poses.world_from_link(l) * c, r, link.name.clone()));
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let n = 4000;
    let mut by_obj: BTreeMap<String, f64> = BTreeMap::new();
    let mut by_link: BTreeMap<String, f64> = BTreeMap::new();
    let mut miss = 1.0;
    let mut min_margin: BTreeMap<String, f64> = BTreeMap::new();
    for s in &p.sensed_spheres {
        let c = Point3::from(s.centre);
        let m = rs.iter().map(|(p, r, _)| (c - p).norm() - r - s.radius_m).fold(f64::INFINITY, f64::min);
        let e = min_margin.entry(s.object.clone()).or_insert(f64::INFINITY);
        *e = e.min(m);
        if m > 6.0 * sigma {
            continue;
        }
        let mut hits = 0;
        let mut link_hits: BTreeMap<String, usize> = BTreeMap::new();
        for _ in 0..n {
            let d = Point3::new(
                c.x + sigma * {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    z
                },
                c.y + sigma * {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    z
                },
                c.z + sigma * {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    z
                },
            );
            let mut hit = false;
            for (pp, r, name) in &rs {
                if (d - pp).norm() <= r + s.radius_m {
                    *link_hits.entry(name.clone()).or_default() += 1;
                    hit = true;
                    break;
                }
            }
            hits += hit as usize;
        }
        let pr = hits as f64 / n as f64;
        miss *= 1.0 - pr;
        *by_obj.entry(s.object.clone()).or_default() += pr;
        for (k, v) in link_hits {
            *by_link.entry(k).or_default() += v as f64 / n as f64;
        }
    }
    println!("{} state: 1 - prod(1 - p_r) = {:.3}", which, 1.0 - miss);
    println!("by object (sum of p_r, min margin to observed sphere surface in cm):");
    for (k, v) in &by_obj {
        println!("  {k:12} {v:.3}  margin {:.1}", 100.0 * min_margin[k]);
    }
    println!("by link (sum of p_r):");
    for (k, v) in &by_link {
        println!("  {k:22} {v:.3}");
    }
}
