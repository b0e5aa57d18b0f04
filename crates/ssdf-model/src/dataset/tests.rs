//! Unit tests of `dataset.rs`.
use super::*;

fn tiny() -> DatasetSettings {
    DatasetSettings { n_configs: 6, n_random: 20, n_near_per_link: 2, n_inside_per_link: 3, ..Default::default() }
}

/// The configuration of every row's first n values, per configuration block.
fn configurations(ds: &Dataset) -> Vec<Vec<f64>> {
    let mut out = Vec::new();
    let mut row = 0;
    for &c in &ds.header.rows_per_config {
        out.push(ds.row(row)[..ds.dof()].iter().map(|&v| v as f64).collect());
        row += c as usize;
    }
    out
}

#[test]
fn focus_configurations_are_used_at_their_rate_and_spread() {
    let model = RobotModel::fetch();
    let mid: Vec<f64> = model
        .group()
        .iter()
        .map(|&j| {
            let (lo, hi) = model.joints()[j].planning_bounds();
            0.5 * (lo + hi)
        })
        .collect();
    let mut other = mid.clone();
    other[1] += 0.3;
    let mut s = DatasetSettings { n_configs: 400, n_random: 1, n_near_per_link: 0, n_inside_per_link: 0, ..tiny() };
    s.focus_configurations = vec![mid.clone(), other.clone()];
    // Jitter 0, fraction 0.5: a configuration is exactly a focus one or uniform; the
    // uniform ones hit a focus configuration with probability 0.
    s.focus_jitter = 0.0;
    s.focus_fraction = 0.5;
    let ds = Dataset::generate(&model, &s, &|_| {}).unwrap();
    let rec = ds.header.settings.focus.as_ref().expect("focus recorded in the header");
    assert_eq!(rec.count, 2);
    assert!(ds.header.settings.focus_configurations.is_empty(), "the list itself is not in the header");
    let is_focus = |q: &[f64], f: &[f64]| q.iter().zip(f).all(|(a, b)| (a - b).abs() < 1e-6);
    let qs = configurations(&ds);
    let (mut n_mid, mut n_other) = (0, 0);
    for q in &qs {
        n_mid += is_focus(q, &mid) as usize;
        n_other += is_focus(q, &other) as usize;
    }
    // Binomial(400, 0.5) focus draws, each split Binomial(·, 0.5): 4-sd windows.
    assert!((n_mid + n_other).abs_diff(200) <= 40, "{n_mid} + {n_other}");
    assert!(n_mid.abs_diff(n_other) <= 60, "{n_mid} vs {n_other}");
    // Jitter 0.02 of each range around the middle, fraction 1: per joint the spread is
    // 0.02 × range (the clamp is 25 sd away).
    s.focus_configurations = vec![mid.clone()];
    s.focus_fraction = 1.0;
    s.focus_jitter = 0.02;
    let ds = Dataset::generate(&model, &s, &|_| {}).unwrap();
    let qs = configurations(&ds);
    for (i, &j) in model.group().iter().enumerate() {
        let joint = &model.joints()[j];
        let (lo, hi) = joint.planning_bounds();
        let want = 0.02 * (hi - lo);
        let n = qs.len() as f64;
        let mean = qs.iter().map(|q| q[i]).sum::<f64>() / n;
        let sd = (qs.iter().map(|q| (q[i] - mid[i]).powi(2)).sum::<f64>() / n).sqrt();
        assert!((mean - mid[i]).abs() < 4.0 * want / n.sqrt(), "{}: mean {mean} vs {}", joint.name, mid[i]);
        assert!((sd / want - 1.0).abs() < 0.15, "{}: sd {sd} vs {want}", joint.name);
        assert!(qs.iter().all(|q| q[i] >= lo && q[i] <= hi));
    }
}

#[test]
fn bad_focus_configurations_are_refused_by_name() {
    let model = RobotModel::fetch();
    let n = model.dof();
    let cases: Vec<(Vec<f64>, &str)> = vec![
        (vec![0.1; n - 1], "values"),
        (vec![9.0; n], "limit"),
        (
            {
                let mut q = vec![0.1; n];
                q[2] = f64::NAN;
                q
            },
            "non-finite",
        ),
    ];
    for (q, want) in cases {
        let s = DatasetSettings { focus_configurations: vec![q], ..tiny() };
        let e = Dataset::generate(&model, &s, &|_| {}).unwrap_err().to_string();
        assert!(e.contains("focus_configurations") && e.to_lowercase().contains(want), "{e}");
    }
    for (f, j) in [(1.5, 0.1), (0.5, -0.1), (0.5, f64::NAN)] {
        let s = DatasetSettings { focus_fraction: f, focus_jitter: j, ..tiny() };
        assert!(s.validate().is_err(), "fraction {f}, jitter {j}");
    }
}

#[test]
fn rows_hold_true_distances_and_noise_statistics() {
    let model = RobotModel::fetch();
    let ds = Dataset::generate(&model, &tiny(), &|_| {}).unwrap();
    let (n, k) = (ds.dof(), ds.n_links());
    assert_eq!(ds.header.n_rows, 6 * (20 + 11 * 5));
    assert_eq!(ds.header.shortfall, 0);
    let mut poses = model.new_poses();
    let mut z_sum = 0.0;
    let mut var_sum = 0.0;
    let mut count = 0.0;
    for i in 0..ds.header.n_rows {
        let r = ds.row(i);
        let q: Vec<f64> = r[..n].iter().map(|&v| v as f64).collect();
        model.fk(&q, &mut poses).unwrap();
        let p = Point3::new(r[n] as f64, r[n + 1] as f64, r[n + 2] as f64);
        for (j, &l) in model.distance_links().iter().enumerate() {
            // Independent reference: the robot model's own exact distance.
            let d = model.signed_distance(&poses, l, &p);
            assert!((r[n + 3 + j] as f64 - d).abs() < 1e-5);
            // Noisy mean ~ N(d, σ²/NS): standardised residual.
            z_sum += (r[n + 3 + k + j] as f64 - d) / (0.02 / 50f64.sqrt());
            var_sum += r[n + 3 + 2 * k + j] as f64;
            count += 1.0;
        }
    }
    assert!((z_sum / count).abs() < 0.1, "mean residual {}", z_sum / count);
    // E[biased var] = σ²(NS−1)/NS.
    let want = 0.0004 * 49.0 / 50.0;
    assert!((var_sum / count - want).abs() < 0.03 * want, "{} vs {want}", var_sum / count);
    // Near rows are within the margin, inside rows inside the link they were made for.
    assert!(ds.header.colliding_row_fraction > 0.2);
}

/// Near points lie within the margin of the link they were drawn for; with
/// `near_uniform_in_distance` at least a third of them in the first third of the margin
/// (measured 0.45; the distance to the link is at most that to the drawn shape), clearly
/// more than the volume-weighted ball sampler puts there (0.26). Distances from the robot
/// model.
#[test]
fn near_points_cover_the_margin() {
    let model = RobotModel::fetch();
    let k = model.distance_links().len();
    let fraction_close = |uniform: bool| {
        let s = DatasetSettings {
            n_configs: 8,
            n_random: 0,
            n_near_per_link: 30,
            n_inside_per_link: 0,
            near_margin_m: 0.1,
            near_uniform_in_distance: uniform,
            ..Default::default()
        };
        let ds = Dataset::generate(&model, &s, &|_| {}).unwrap();
        assert_eq!(ds.header.shortfall, 0);
        let n = ds.dof();
        let mut poses = model.new_poses();
        let (mut close, mut total) = (0, 0);
        for i in 0..ds.header.n_rows {
            let r = ds.row(i);
            let link = (i % (k * 30)) / 30;
            let q: Vec<f64> = r[..n].iter().map(|&v| v as f64).collect();
            model.fk(&q, &mut poses).unwrap();
            let p = Point3::new(r[n] as f64, r[n + 1] as f64, r[n + 2] as f64);
            let d = model.signed_distance(&poses, model.distance_links()[link], &p);
            assert!(d > 0.0 && d <= 0.1 + 1e-6, "row {i}: d = {d}");
            close += usize::from(d <= 0.1 / 3.0);
            total += 1;
        }
        close as f64 / total as f64
    };
    let (uniform, ball) = (fraction_close(true), fraction_close(false));
    assert!(uniform > 0.3 && uniform < 0.6, "uniform in distance: {uniform}");
    eprintln!("close fraction: uniform {uniform:.3}, ball {ball:.3}");
    assert!(ball < uniform - 0.1, "ball: {ball}, uniform {uniform}");
}

#[test]
fn deterministic_and_round_trips_and_detects_corruption() {
    let model = RobotModel::fetch();
    let a = Dataset::generate(&model, &tiny(), &|_| {}).unwrap();
    let b = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| Dataset::generate(&model, &tiny(), &|_| {}).unwrap());
    assert_eq!(a.rows, b.rows);
    let dir = std::env::temp_dir().join(format!("ssdf-ds-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("d.ssdfd");
    a.write(&p).unwrap();
    let r = Dataset::read(&p).unwrap();
    assert_eq!(r.rows, a.rows);
    assert_eq!(r.header, a.header);
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() - 10]).unwrap();
    assert!(Dataset::read(&p).unwrap_err().to_string().contains("truncated"));
    let mut bad = bytes.clone();
    let last = bad.len() - 3;
    bad[last] ^= 0x55;
    std::fs::write(&p, &bad).unwrap();
    assert!(Dataset::read(&p).unwrap_err().to_string().contains("corrupt"));
    std::fs::write(&p, b"hello").unwrap();
    assert!(Dataset::read(&p).unwrap_err().to_string().contains("signature"));
    std::fs::remove_dir_all(&dir).ok();
    assert!(DatasetSettings { sigma_m: -1.0, ..Default::default() }.validate().is_err());
}

/// `near_per_link_override`: the named link gets its own count of near points (rows per
/// configuration by counting, and that many rows within the margin of that link), and a
/// name that is not a distance link is refused.
#[test]
fn near_override_counts_and_unknown_names() {
    let robot = RobotModel::fetch();
    let mut s = DatasetSettings {
        n_configs: 3,
        n_random: 5,
        n_near_per_link: 2,
        n_inside_per_link: 1,
        near_margin_m: 0.05,
        ..Default::default()
    };
    s.near_per_link_override.insert("gripper_link".into(), 40);
    let ds = Dataset::generate(&robot, &s, &|_| {}).unwrap();
    let k = ds.n_links();
    assert_eq!(k, 11);
    for &c in &ds.header.rows_per_config {
        assert_eq!(c as usize, 5 + 2 * (k - 1) + 40 + k);
    }
    let g = ds.header.link_names.iter().position(|n| n == "gripper_link").unwrap();
    let n = ds.dof();
    let near_gripper = (0..ds.header.n_rows)
        .filter(|&r| (0.0..=0.05).contains(&ds.row(r)[n + 3 + g]) && ds.row(r)[n + 3 + g] > 0.0)
        .count();
    assert!(near_gripper >= 3 * 40, "{near_gripper} rows near the gripper");
    s.near_per_link_override.insert("no_such_link".into(), 1);
    let e = Dataset::generate(&robot, &s, &|_| {}).unwrap_err().to_string();
    assert!(e.contains("no_such_link") && e.contains("distance links"), "{e}");
}

/// Both ways of drawing the statistics have the law of n samples: mean N(d, σ²/n) and
/// E[v] = σ²(n−1)/n, Var[v] = 2σ⁴(n−1)/n² — checked against those formulas (not against
/// each other) on either side of the switch.
#[test]
fn noisy_statistics_have_the_law_of_n_samples() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (d, sigma) = (0.1, 0.02);
    for n in [50usize, DIRECT_STATISTICS_ABOVE, DIRECT_STATISTICS_ABOVE + 1, 5000] {
        let trials = 20_000;
        let (mut zs, mut z2, mut vs, mut v2) = (0.0, 0.0, 0.0, 0.0);
        for _ in 0..trials {
            let (m, v) = noisy_statistics(d, sigma, n, &mut rng);
            let z = (m - d) / (sigma / (n as f64).sqrt());
            zs += z;
            z2 += z * z;
            vs += v;
            v2 += v * v;
        }
        let t = trials as f64;
        let (z_mean, z_var) = (zs / t, z2 / t - (zs / t).powi(2));
        let nf = n as f64;
        let (v_mean_want, v_var_want) = (sigma * sigma * (nf - 1.0) / nf, 2.0 * sigma.powi(4) * (nf - 1.0) / (nf * nf));
        let (v_mean, v_var) = (vs / t, v2 / t - (vs / t).powi(2));
        assert!(z_mean.abs() < 0.04 && (z_var - 1.0).abs() < 0.05, "n {n}: z mean {z_mean}, var {z_var}");
        // The mean of v to 5 of its own standard errors; its variance to 6 %.
        assert!((v_mean - v_mean_want).abs() < 5.0 * (v_var_want / t).sqrt(), "n {n}: E v {v_mean} vs {v_mean_want}");
        assert!((v_var / v_var_want - 1.0).abs() < 0.06, "n {n}: Var v {v_var} vs {v_var_want}");
    }
}

/// The reach box of a one-joint arm (a 5 cm sphere 0.5 m out, turning about z through ±π/2)
/// against its analytic extent, and the built-in Fetch's against every shape at other random
/// configurations than the ones it was built from.
#[test]
fn reach_box_covers_the_robot_and_no_more_than_its_reach() {
    let urdf = r#"<robot name="one"><link name="base"/><link name="arm"><collision><origin xyz="0.5 0 0"/><geometry><sphere radius="0.05"/></geometry></collision></link>
  <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/><limit lower="-1.5707963" upper="1.5707963" effort="1" velocity="1"/></joint></robot>"#;
    let arm = RobotModel::from_urdf_str(urdf, "one.urdf", std::path::Path::new("."), &Default::default()).unwrap();
    let (lo, hi) = reach_box(&arm, 4000, 0.1, 0);
    // x ∈ [−0.05, 0.55], y ∈ [−0.55, 0.55], z ∈ [−0.05, 0.05], each widened by the 0.1 m margin.
    let want_lo = [-0.15, -0.65, -0.15];
    let want_hi = [0.65, 0.65, 0.15];
    for a in 0..3 {
        assert!((lo[a] - want_lo[a]).abs() < 0.01 && (hi[a] - want_hi[a]).abs() < 0.01, "axis {a}: {lo:?} {hi:?}");
    }
    let fetch = RobotModel::fetch();
    let (lo, hi) = reach_box(&fetch, 2000, 0.05, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let (mut q, mut poses) = (vec![0.0; fetch.dof()], fetch.new_poses());
    for _ in 0..200 {
        fetch.sample_configuration(&mut rng, &mut q);
        fetch.fk_unchecked(&q, &mut poses);
        for (l, link) in fetch.links().iter().enumerate() {
            for (c, shape) in poses.shape_centres_in_world(l).iter().zip(&link.shapes) {
                let r = shape.bounding_sphere_in_link().1;
                for a in 0..3 {
                    assert!(c[a] - r >= lo[a] && c[a] + r <= hi[a], "link {} leaves the box on axis {a}", link.name);
                }
            }
        }
    }
}
