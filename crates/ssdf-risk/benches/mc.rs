//! Criterion benchmark of the Monte-Carlo risk (issue #6: a 200-waypoint path with 20,000
//! samples in ≤ 1 s): the whole-scene estimator against the independent per-sphere estimator
//! (the baseline, same path, same run), on generated problem 0 with an RRT-Connect path
//! (seed 0), forth and back, resampled to 200 waypoints 0.15 rad apart. Seeds are fixed and printed.
//!
//! Run: `cargo bench -p ssdf-risk --bench mc`
#![allow(missing_docs)]

use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use rand::SeedableRng;
use ssdf_plan::{rrt_connect, RrtSettings, RrtStatus};
use ssdf_risk::{mc_risk, path_states, per_sphere_risk, RiskSettings};
use ssdf_robot::RobotModel;
use ssdf_scene::{generate, CollisionWorld, GenerateOutcome, GeneratorSettings};

fn bench(c: &mut Criterion) {
    let robot = RobotModel::fetch();
    let GenerateOutcome::Generated(p, _) = generate(&robot, 0, &GeneratorSettings::default()) else { panic!("seed 0") };
    let spheres = p.sphere_list();
    let world = CollisionWorld::new(&p.noise_free, &spheres, 0.0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let rrt = rrt_connect(&robot, &world, &p.start, &p.goal, &RrtSettings::default(), &mut rng);
    assert_eq!(rrt.status, RrtStatus::Solved);
    // 200 waypoints 0.15 rad apart (the planner's spacing, ~30 rad in all): the RRT path
    // forth and back as often as needed, resampled along its joint-space length.
    let mut long = rrt.path.clone();
    let len = |p: &[Vec<f64>]| -> f64 {
        p.windows(2).map(|w| w[0].iter().zip(&w[1]).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt()).sum()
    };
    while len(&long) < 199.0 * 0.15 {
        let back: Vec<Vec<f64>> = long.iter().rev().skip(1).cloned().collect();
        long.extend(back);
    }
    let cum: Vec<f64> = std::iter::once(0.0)
        .chain(long.windows(2).scan(0.0, |acc, w| {
            *acc += w[0].iter().zip(&w[1]).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt();
            Some(*acc)
        }))
        .collect();
    let path: Vec<Vec<f64>> = (0..200)
        .map(|i| {
            let s = 0.15 * i as f64;
            let k = cum.partition_point(|&c| c <= s).clamp(1, cum.len() - 1);
            let t = if cum[k] > cum[k - 1] { ((s - cum[k - 1]) / (cum[k] - cum[k - 1])).clamp(0.0, 1.0) } else { 0.0 };
            long[k - 1].iter().zip(&long[k]).map(|(a, b)| a + t * (b - a)).collect()
        })
        .collect();
    let sigma = p.sensing.sigma_m();
    let s = RiskSettings { samples: 20_000, seed: 0, ..Default::default() };
    let t0 = Instant::now();
    let whole = mc_risk(&robot, &p.noise_free, &spheres, sigma, &path, &s);
    let t_whole = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    let per = per_sphere_risk(&robot, &p.noise_free, &spheres, sigma, &path, &s);
    let t_per = t0.elapsed().as_secs_f64();
    eprintln!(
        "seeds: problem 0, RRT 0, MC 0; 200 waypoints, {} states, {} spheres near; whole-scene {:.4} {:?} in {:.3} s; per-sphere {:.4} {:?} in {:.3} s; ratio {:.2}",
        path_states(&path).len(),
        whole.spheres_near,
        whole.risk,
        whole.ci95,
        t_whole,
        per.risk,
        per.ci95,
        t_per,
        t_whole / t_per
    );
    let mut g = c.benchmark_group("mc_200_waypoints_20k_samples");
    g.sample_size(10);
    g.bench_function("whole_scene", |b| b.iter(|| mc_risk(&robot, &p.noise_free, &spheres, sigma, &path, &s)));
    g.bench_function("per_sphere_baseline", |b| {
        b.iter(|| per_sphere_risk(&robot, &p.noise_free, &spheres, sigma, &path, &s))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
