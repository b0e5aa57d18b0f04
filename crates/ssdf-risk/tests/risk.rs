//! Monte-Carlo risk against independent references: an analytic case (a sphere near a huge
//! robot sphere: P ≈ Q(d/σ)), the independent per-sphere estimator on real planned paths, and
//! a naive brute-force sampler without culling.

use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use ssdf_plan::{rrt_connect, RrtSettings, RrtStatus};
use ssdf_risk::{mc_risk, path_states, per_sphere_risk, wilson95, RiskSettings};
use ssdf_robot::RobotModel;
use ssdf_scene::{generate, CollisionWorld, GenerateOutcome, GeneratorSettings};

fn within(a: &ssdf_risk::RiskEstimate, b: &ssdf_risk::RiskEstimate) -> bool {
    // Intervals overlap.
    a.ci95[0] <= b.ci95[1] && b.ci95[0] <= a.ci95[1]
}

#[test]
fn estimators_agree_on_planned_paths_and_with_brute_force() {
    let robot = RobotModel::fetch();
    let mut checked = 0;
    for seed in [0u64, 1, 4] {
        let GenerateOutcome::Generated(p, _) = generate(&robot, seed, &GeneratorSettings::default()) else { panic!() };
        let world = CollisionWorld::new(&p.noise_free, &p.sphere_list(), 0.0);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let settings = RrtSettings { time_limit_s: f64::INFINITY, ..Default::default() };
        let out = rrt_connect(&robot, &world, &p.start, &p.goal, &settings, &mut rng);
        if out.status != RrtStatus::Solved {
            continue;
        }
        let s = RiskSettings { samples: 4000, seed: 3, ..Default::default() };
        let sigma = p.sensing.sigma_m();
        let a = mc_risk(&robot, &p.noise_free, &p.sphere_list(), sigma, &out.path, &s);
        let b = per_sphere_risk(&robot, &p.noise_free, &p.sphere_list(), sigma, &out.path, &s);
        assert!(within(&a, &b), "seed {seed}: scene {:?} vs per-sphere {:?}", a, b);
        assert!(a.culled_tail_bound < 1e-9);
        // Brute force: sample every sphere, check every state with the collision world.
        let states = path_states(&out.path);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(99);
        let mut poses = robot.new_poses();
        let n = 300;
        let mut k = 0;
        for _ in 0..n {
            let sampled: Vec<([f64; 3], f64)> = p
                .sphere_list()
                .iter()
                .map(|(c, r)| {
                    let e: [f64; 3] = std::array::from_fn(|_| {
                        sigma * <StandardNormal as Distribution<f64>>::sample(&StandardNormal, &mut rng)
                    });
                    ([c[0] + e[0], c[1] + e[1], c[2] + e[2]], *r)
                })
                .collect();
            let w = CollisionWorld::new(&p.noise_free, &sampled, 0.0);
            if states.iter().any(|q| !w.config_valid(&robot, q, &mut poses)) {
                k += 1;
            }
        }
        let bf = wilson95(k, n);
        assert!(bf[0] <= a.ci95[1] && a.ci95[0] <= bf[1], "seed {seed}: brute force {k}/{n} vs {:?}", a);
        eprintln!(
            "seed {seed}: MC risk {:.4} {:?}, per-sphere {:.4} {:?}, brute force {k}/{n}",
            a.risk, a.ci95, b.risk, b.ci95
        );
        checked += 1;
    }
    assert!(checked >= 2);
}

/// Wilson's interval against closed forms: k = 0 → [0, z²/(n + z²)], k = n → [n/(n + z²), 1],
/// and the textbook 5 of 100 → [0.0215, 0.1118]; the estimate always inside its interval.
#[test]
fn wilson_interval_matches_closed_forms() {
    let z2 = 1.959_963_984_540_054f64.powi(2);
    let [lo, hi] = wilson95(0, 2000);
    assert_eq!(lo, 0.0);
    assert!((hi - z2 / (2000.0 + z2)).abs() < 1e-12, "{hi}");
    let [lo, hi] = wilson95(2000, 2000);
    assert_eq!(hi, 1.0);
    assert!((lo - 2000.0 / (2000.0 + z2)).abs() < 1e-12, "{lo}");
    let [lo, hi] = wilson95(5, 100);
    assert!((lo - 0.0215).abs() < 1e-4 && (hi - 0.1118).abs() < 1e-4, "{lo} {hi}");
    for (k, n) in [(0, 1), (1, 1), (1, 3), (7, 20000), (19999, 20000)] {
        let [lo, hi] = wilson95(k, n);
        let p = k as f64 / n as f64;
        assert!(lo <= p && p <= hi && (0.0..=1.0).contains(&lo) && hi <= 1.0, "{k}/{n}: [{lo}, {hi}]");
    }
}

#[test]
fn analytic_half_space_case() {
    // A robot made of one huge sphere (R = 50 m) at the origin: a sensed sphere (r = 1 cm)
    // observed with its surface 2 cm outside collides when its noise along the normal exceeds
    // 2 cm: P = Q(1) = 0.158655 (curvature effect ~σ²/R, negligible).
    let urdf = r#"<robot name="ball"><link name="b"><collision><geometry><sphere radius="50"/></geometry></collision></link>
      <link name="c"/><joint name="j" type="prismatic"><parent link="b"/><child link="c"/><axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#;
    let robot = RobotModel::from_urdf_str(urdf, "ball", std::path::Path::new("."), &Default::default()).unwrap();
    let spheres = [([50.0 + 0.01 + 0.02, 0.0, 0.0], 0.01)];
    let path = vec![vec![0.0], vec![0.0]];
    let s = RiskSettings { samples: 40_000, seed: 5, ..Default::default() };
    let a = mc_risk(&robot, &[], &spheres, 0.02, &path, &s);
    let want = 0.158_655_25;
    assert!(a.ci95[0] <= want && want <= a.ci95[1], "{a:?}");
    let b = per_sphere_risk(&robot, &[], &spheres, 0.02, &path, &s);
    assert!(b.ci95[0] <= want && want <= b.ci95[1], "{b:?}");
}

/// The generator keeps only problems whose goal state is safe by its estimate
/// 1 − Π(1 − Q(m_r/σ)); the Monte-Carlo risk of the goal state alone (independent: sampled
/// sphere positions against the robot's spheres) must agree that the goal is safe.
#[test]
fn generated_goals_are_safe_by_monte_carlo() {
    let robot = RobotModel::fetch();
    let settings = GeneratorSettings::default();
    let max = settings.max_goal_risk.expect("the default set filters goals");
    for seed in 0u64..4 {
        let GenerateOutcome::Generated(p, _) = generate(&robot, seed, &settings) else { panic!("seed {seed}") };
        let spheres = p.sphere_list();
        let sigma = p.sensing.sigma_m();
        let est = ssdf_scene::state_risk_estimate(&robot, &p.goal, &spheres, sigma);
        assert!(est <= max, "seed {seed}: estimate {est}");
        let s = RiskSettings { samples: 20_000, seed, ..Default::default() };
        let mc = mc_risk(&robot, &p.noise_free, &spheres, sigma, &[p.goal.clone(), p.goal.clone()], &s);
        assert!(mc.ci95[0] <= 2.0 * max, "seed {seed}: goal-state MC risk {} {:?} (estimate {est})", mc.risk, mc.ci95);
    }
}
