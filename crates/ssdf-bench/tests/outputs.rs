//! `write_outputs` against hand-computed statistics.
use ssdf_bench::{percentile, write_outputs, Row};

fn row(problem: &str, method: &str, success: bool, risk: f64, bound: f64, goal_error_m: f64) -> Row {
    Row {
        problem: problem.into(),
        method: method.into(),
        status: if success { "solved".into() } else { "infeasible".into() },
        success,
        ee_displacement_m: 1.0,
        path_length_rad: 2.0,
        mc_risk: risk,
        mc_ci_lo: risk - 0.01,
        mc_ci_hi: risk + 0.01,
        risk_bound: bound,
        initial_risk: f64::NAN,
        time_candidate_s: 0.5,
        time_safe_s: 0.0,
        time_total_s: 0.5,
        seed: 7,
        goal_error_m,
        approach_m: if method == "proposed" && problem != "c" { 0.2 } else { f64::NAN },
        reversed: method == "proposed" && problem != "b",
        candidate_inflation: if method == "proposed" && problem == "a" { 0.4 } else { 0.0 },
        goal_risk: f64::NAN,
        failure: String::new(),
        attempts: 0,
        waypoints: if success { 5 } else { 0 },
        ccik_steps: 0,
        ccik_step_median_s: f64::NAN,
    }
}

#[test]
fn summary_and_csv_hold_the_rows_statistics() {
    let dir = std::env::temp_dir().join(format!("ssdf-bench-out-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rows = vec![
        row("a", "inflated_0", true, 0.2, f64::NAN, f64::NAN),
        row("b", "inflated_0", true, 0.4, f64::NAN, f64::NAN),
        row("c", "inflated_0", true, 0.9, f64::NAN, f64::NAN),
        row("d", "inflated_0", false, f64::NAN, f64::NAN, f64::NAN),
        row("a", "proposed", true, 0.05, 0.1, 0.0),
        row("b", "proposed", false, 0.02, 0.1, 0.3),
        row("c", "proposed", false, 0.5, 0.1, 0.1),
    ];
    let mut rows = rows;
    // Proposed total times 0.5, 3.0, 1.0 (Alg. 1 0.2, 2.0, 0.4): nearest-rank median = the
    // 2nd smallest (1.0), p95 = the 3rd (3.0).
    for (r, (t, s)) in rows[4..].iter_mut().zip([(0.5, 0.2), (3.0, 2.0), (1.0, 0.4)]) {
        r.time_total_s = t;
        r.time_safe_s = s;
    }
    // Goal risks of the proposed rows: 0.05, 0.2, NaN (unknown) → 1 of 2 within Δ = 0.1.
    rows[4].goal_risk = 0.05;
    rows[5].goal_risk = 0.2;
    rows[4].attempts = 1;
    rows[5].attempts = 6;
    rows[5].failure = "step_infeasible".into();
    rows[6].attempts = 6;
    rows[6].failure = "budget_spent".into();
    // Kept runs: 30, 12, 20 CCIK steps with medians 2, 1, 4 ms → 62 in all, median 20 per run,
    // median of medians 2 ms (1 to 4); waypoints 31, 9 (partial), 14 → median 14, solved: 31.
    for (r, (steps, med, wp)) in rows[4..].iter_mut().zip([(30, 2e-3, 31), (12, 1e-3, 9), (20, 4e-3, 14)]) {
        r.ccik_steps = steps;
        r.ccik_step_median_s = med;
        r.waypoints = wp;
    }
    write_outputs(&dir, &rows, "test header", 0.1).unwrap();
    let md = std::fs::read_to_string(dir.join("summary.md")).unwrap();
    // Solved inflated_0 risks 0.2, 0.4, 0.9: mean 0.5, population sd √(0.26/3) = 0.294.
    assert!(md.contains("| inflated_0 | 3/4 |"), "{md}");
    assert!(md.contains("0.50 ± 0.29"), "{md}");
    assert!(md.contains("MC risk ≤ bound (within the 95 % interval) on 1 of 1 solved problems."), "{md}");
    // Unsolved proposed: goal errors 0.3, 0.1 → median (upper) 0.3; risks 0.02, 0.5; the
    // second (lo 0.49 > bound 0.1) violates.
    assert!(md.contains("Unsolved proposed runs (2): median distance left to the goal 0.300 m"), "{md}");
    assert!(md.contains("on 1 of 2."), "{md}");
    assert!(md.contains("Unsolved runs of Alg. 1 stopped for: budget_spent 1, step_infeasible 1."), "{md}");
    // Approach on a and b (0.2 m each), solved among them: a.
    assert!(md.contains("straight approach: 2 of 3 (mean tip travel 0.200 m; solved among them: 1)"), "{md}");
    assert!(
        md.contains("(all 3 runs, solved or not; nearest-rank percentiles): total median 1.00 s, p95 3.00 s, max 3.00 s; Alg. 1 alone median 0.40 s, p95 2.00 s."),
        "{md}"
    );
    assert!(
        md.contains("CCIK steps (Prob. 2) of the kept runs: 62 in all, median 20 per run; step time median 2.00 ms (the median of the 3 runs' own medians; from 1.00 to 4.00 ms). Waypoints per returned path: median 14 (solved: 31)."),
        "{md}"
    );
    // Reversed: a (solved) and c.
    assert!(md.contains("planned from the goal back: 2 of 3 (solved among them: 1)."), "{md}");
    let csv = std::fs::read_to_string(dir.join("raw.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 1 + rows.len());
    assert!(
        lines[0].starts_with("problem,method,status,success,")
            && lines[0]
                .ends_with(",seed,goal_error_m,approach_m,reversed,candidate_inflation,goal_risk,failure,attempts,waypoints,ccik_steps,ccik_step_median_s")
    );
    let c = lines.iter().find(|l| l.starts_with("c,proposed,")).expect("row c/proposed");
    assert!(
        c.starts_with("c,proposed,infeasible,false,")
            && c.ends_with(",7,0.100000,NaN,true,0.000000,NaN,budget_spent,6,14,20,0.004000"),
        "{c}"
    );
    let b = lines.iter().find(|l| l.starts_with("b,proposed,")).expect("row b/proposed");
    assert!(b.ends_with(",0.200000,false,0.000000,0.200000,step_infeasible,6,9,12,0.001000"), "{b}");
    let a = lines.iter().find(|l| l.starts_with("a,proposed,")).expect("row a/proposed");
    assert!(a.ends_with(",true,0.400000,0.050000,,1,31,30,0.002000"), "{a}");
    assert!(md.contains("within the budget Δ = 0.1: 1 of 2 (a path ending at the goal configuration cannot solve the others within Δ; one reaching the goal pose in another arm configuration may); median goal risk 0.0500."), "{md}");
    assert!(md.contains("Candidate sphere inflation used: 0.4 on 1, 0 on 2 "), "{md}");
    for f in ["risk_cdf.png", "calibration.png"] {
        assert!(std::fs::metadata(dir.join(f)).unwrap().len() > 1000, "{f}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Nearest rank against hand-counted ranks: 20 values 1..=20, p95 = the 19th, p50 = the 10th.
#[test]
fn percentile_is_the_nearest_rank() {
    let v: Vec<f64> = (1..=20).rev().map(f64::from).collect();
    assert_eq!(percentile(&v, 0.95), 19.0);
    assert_eq!(percentile(&v, 0.5), 10.0);
    assert_eq!(percentile(&v, 1.0), 20.0);
    assert_eq!(percentile(&[f64::NAN, 2.0], 0.5), 2.0);
    assert!(percentile(&[], 0.5).is_nan());
}
