//! Criterion benchmarks: FK, a state check of free states (the candidates' world, spheres × 1.4)
//! and of random states against ~700 (a generated problem) and 1000 spheres with the broad phase
//! (clearance fields, grid) vs the brute-force reference, and IK on the 50 generated goals
//! (success rate and time, printed once); a world of 10⁵ sensed spheres spread over 100 m (the
//! collision grid must stay bounded: build time, resident memory, state check against the
//! generated problem's world). Seeds are fixed and printed.
//!
//! Run: `cargo bench -p ssdf-scene --bench scene`
#![allow(missing_docs)]

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ssdf_robot::RobotModel;
use ssdf_scene::{generate, solve_ik, CollisionWorld, GenerateOutcome, GeneratorSettings, IkSettings, IkStatus};

fn bench(c: &mut Criterion) {
    let robot = RobotModel::fetch();
    let GenerateOutcome::Generated(p, _) = generate(&robot, 0, &GeneratorSettings::default()) else { panic!("seed 0") };
    let world = CollisionWorld::new(&p.noise_free, &p.sphere_list(), 0.0);
    // 1000 spheres of 2–4 cm around the table top.
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let thousand: Vec<([f64; 3], f64)> = (0..1000)
        .map(|_| {
            ([rng.gen_range(0.4..1.4), rng.gen_range(-0.6..0.6), rng.gen_range(0.72..1.1)], rng.gen_range(0.02..0.04))
        })
        .collect();
    let world_1000 = CollisionWorld::new(&p.noise_free, &thousand, 0.0);
    eprintln!("seeds: problem 0, spheres 1, configurations 2; spheres in problem 0: {}", world.sphere_count());
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut q = vec![0.0; 8];
    let configs: Vec<Vec<f64>> = (0..256)
        .map(|_| {
            robot.sample_configuration(&mut rng, &mut q);
            q.clone()
        })
        .collect();
    let mut poses = robot.new_poses();
    // Free states of the candidates' world (spheres × 1.4): most states RRT-Connect checks are
    // free, and a free state is the full check (no early exit at a first contact).
    let world_14 = CollisionWorld::new(&p.noise_free, &p.sphere_list(), 0.4);
    let mut free: Vec<Vec<f64>> = Vec::new();
    while free.len() < 256 {
        robot.sample_configuration(&mut rng, &mut q);
        let t = rng.gen_range(0.0..0.5);
        let near_start: Vec<f64> = p.start.iter().zip(&q).map(|(a, b)| a + t * (b - a)).collect();
        if world_14.config_valid(&robot, &near_start, &mut poses) {
            free.push(near_start);
        }
    }
    // Building a world (the sphere grid and clearance field): once per plan and method.
    c.bench_function("world_build_706_spheres_x1.4", |b| {
        b.iter(|| black_box(CollisionWorld::new(&p.noise_free, &p.sphere_list(), 0.4).sphere_count()))
    });
    let mut i = 0;
    c.bench_function("fk", |b| {
        b.iter(|| {
            i = (i + 1) % free.len();
            robot.fk_unchecked(&free[i], &mut poses);
            black_box(&poses);
        })
    });
    c.bench_function("state_check_free_states_grid", |b| {
        b.iter(|| {
            i = (i + 1) % free.len();
            robot.fk_unchecked(&free[i], &mut poses);
            black_box(world_14.state_valid(&robot, &poses))
        })
    });
    c.bench_function("state_check_free_states_brute_force", |b| {
        b.iter(|| {
            i = (i + 1) % free.len();
            robot.fk_unchecked(&free[i], &mut poses);
            black_box(world_14.state_valid_brute_force(&robot, &poses))
        })
    });
    for (name, w) in [("state_check_706_spheres", &world), ("state_check_1000_spheres", &world_1000)] {
        c.bench_function(&format!("{name}_grid"), |b| {
            b.iter(|| {
                i = (i + 1) % configs.len();
                robot.fk_unchecked(&configs[i], &mut poses);
                black_box(w.state_valid(&robot, &poses))
            })
        });
        c.bench_function(&format!("{name}_brute_force"), |b| {
            b.iter(|| {
                i = (i + 1) % configs.len();
                robot.fk_unchecked(&configs[i], &mut poses);
                black_box(w.state_valid_brute_force(&robot, &poses))
            })
        });
    }

    // 10⁵ sensed spheres spread uniformly over a 100 m cube around the robot, plus the
    // generated problem's: memory and time must stay bounded.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut spread = p.sphere_list();
    spread.extend((0..100_000).map(|_| {
        (
            [rng.gen_range(-50.0..50.0), rng.gen_range(-50.0..50.0), rng.gen_range(-50.0..50.0)],
            rng.gen_range(0.01..0.04),
        )
    }));
    let rss_before = resident_mib();
    let t0 = Instant::now();
    let world_spread = CollisionWorld::new(&p.noise_free, &spread, 0.0);
    let build_s = t0.elapsed().as_secs_f64();
    eprintln!(
        "world of {} spheres over 100 m (seed 3): built in {build_s:.2} s, resident memory +{:.0} MiB",
        world_spread.sphere_count(),
        resident_mib() - rss_before
    );
    c.bench_function("state_check_1e5_spheres_over_100m_grid", |b| {
        b.iter(|| {
            i = (i + 1) % configs.len();
            robot.fk_unchecked(&configs[i], &mut poses);
            black_box(world_spread.state_valid(&robot, &poses))
        })
    });
    drop(world_spread);

    // IK on the 50 generated goals (targets from seeds 0..49), collision-checked.
    let settings = GeneratorSettings::default();
    let tip = robot.tip_link().unwrap();
    let (mut solved, mut total_s, mut times) = (0, 0.0, Vec::new());
    for seed in 0..50 {
        let GenerateOutcome::Generated(p, _) = generate(&robot, seed, &settings) else { continue };
        let w = CollisionWorld::new(&p.noise_free, &p.sphere_list(), 0.0);
        let target = p.goal_pose.as_ref().unwrap().pose.isometry();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let t0 = Instant::now();
        let out = solve_ik(&robot, tip, &target, Some(&w), Some(&p.start), &IkSettings::default(), &mut rng);
        let dt = t0.elapsed().as_secs_f64();
        total_s += dt;
        times.push(dt);
        solved += (out.status == IkStatus::Solved) as usize;
    }
    times.sort_by(|a, b| a.partial_cmp(b).unwrap());
    eprintln!(
        "IK on 50 generated goals (seed = problem seed, from the tuck start): {solved}/50 solved, median {:.2} ms, max {:.2} ms, total {:.3} s",
        1e3 * times[times.len() / 2],
        1e3 * times[times.len() - 1],
        total_s
    );
}

/// The process's resident memory (MiB, Linux `/proc/self/status`; 0 elsewhere).
fn resident_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("VmRSS:")).map(str::to_string))
        .and_then(|l| l.split_whitespace().nth(1).and_then(|kb| kb.parse::<f64>().ok()))
        .map_or(0.0, |kb| kb / 1024.0)
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(Duration::from_secs(2)).warm_up_time(Duration::from_millis(300));
    targets = bench
}
criterion_main!(benches);
