//! The reduced CCIK solver against Clarabel (an independent interior-point conic solver) on
//! random small instances shaped like the real step: with the exponential-cone-representable
//! bound γ_p ≥ exp(−x_p), both solve the same convex program, so optima must coincide; the
//! returned risk must be the exact Boole sum at the returned Δq; infeasible budgets must be
//! reported as such by both.
#![allow(non_snake_case, clippy::needless_range_loop)]

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ssdf_plan::{boole_sum, solve_ccik, CcikProblem, CcikSettings, CcikSolution, CcikStatus, RiskBound, RiskPair};

fn instance(rng: &mut ChaCha8Rng, n_pairs: usize, budget: f64) -> CcikProblem {
    let n = 8;
    let jac = DMatrix::from_fn(6, n, |_, _| rng.gen_range(-0.5..0.5));
    let b: [f64; 6] = std::array::from_fn(|_| rng.gen_range(-0.05..0.05));
    let (p_quad, p_lin) = CcikProblem::tracking(&[1.0; 8], &[10.0, 10.0, 10.0, 1.0, 1.0, 1.0], &jac, &b);
    let pairs = (0..n_pairs)
        .map(|_| {
            let mut g: Vec<f64> = (0..n).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let norm = g.iter().map(|v| v * v).sum::<f64>().sqrt();
            let scale = rng.gen_range(0.3..1.0) / norm;
            g.iter_mut().for_each(|v| *v *= scale);
            RiskPair { margin_m: rng.gen_range(0.05..0.15), sigma_m: 0.02, grad: g }
        })
        .collect();
    CcikProblem {
        p_quad,
        p_lin,
        h: 1.0,
        pairs,
        lower: vec![-0.1; n],
        upper: vec![0.1; n],
        rows: Vec::new(),
        budget,
        bound: RiskBound::Exponential,
    }
}

/// Clarabel on x = [Δq, γ]: min ½ΔqᵀPΔq + pᵀΔq + hΣγ, s.t. Σγ ≤ Δ, box, (−x_p, 1, γ_p) ∈ K_exp.
fn clarabel(prob: &CcikProblem) -> (SolverStatus, Vec<f64>, f64) {
    let n = prob.lower.len();
    let m = prob.pairs.len();
    let nv = n + m;
    let mut P = vec![vec![0.0; nv]; nv];
    for i in 0..n {
        for j in i..n {
            P[i][j] = prob.p_quad[(i, j)];
        }
    }
    let mut q = vec![0.0; nv];
    for i in 0..n {
        q[i] = prob.p_lin[i];
    }
    for v in q.iter_mut().skip(n) {
        *v = prob.h;
    }
    let mut A: Vec<Vec<f64>> = Vec::new();
    let mut bvec = Vec::new();
    // Nonnegative rows: Σγ ≤ Δ, Δq ≤ ub, −Δq ≤ −lb.
    let mut row = vec![0.0; nv];
    for v in row.iter_mut().skip(n) {
        *v = 1.0;
    }
    A.push(row);
    bvec.push(prob.budget);
    for i in 0..n {
        let mut r = vec![0.0; nv];
        r[i] = 1.0;
        A.push(r.clone());
        bvec.push(prob.upper[i]);
        r[i] = -1.0;
        A.push(r);
        bvec.push(-prob.lower[i]);
    }
    // The extra linear rows aᵀΔq ≤ c (c ≥ 1e-9, as the solver relaxes them).
    for (a, c) in &prob.rows {
        let mut r = vec![0.0; nv];
        r[..n].copy_from_slice(a);
        A.push(r);
        bvec.push(c.max(1e-9));
    }
    let mut cones: Vec<SupportedConeT<f64>> = vec![SupportedConeT::NonnegativeConeT(1 + 2 * n + prob.rows.len())];
    for (k, p) in prob.pairs.iter().enumerate() {
        // s1 = −x_p = −(margin + gᵀΔq)/σ: b = −margin/σ, A = g/σ.
        let mut r1 = vec![0.0; nv];
        for i in 0..n {
            r1[i] = p.grad[i] / p.sigma_m;
        }
        A.push(r1);
        bvec.push(-p.margin_m / p.sigma_m);
        A.push(vec![0.0; nv]);
        bvec.push(1.0);
        let mut r3 = vec![0.0; nv];
        r3[n + k] = -1.0;
        A.push(r3);
        bvec.push(0.0);
        cones.push(SupportedConeT::ExponentialConeT());
    }
    let Pm = CscMatrix::from(&P);
    let Am = CscMatrix::from(&A);
    let settings = DefaultSettings {
        verbose: false,
        tol_gap_abs: 1e-10,
        tol_gap_rel: 1e-10,
        tol_feas: 1e-10,
        ..DefaultSettings::default()
    };
    let mut solver = DefaultSolver::new(&Pm, &q, &Am, &bvec, &cones, settings).unwrap();
    solver.solve();
    let x = solver.solution.x.clone();
    (solver.solution.status, x[..n].to_vec(), solver.solution.obj_val)
}

/// A step our solver reports solved against Clarabel's answer on the same instance: Clarabel
/// solved it too, with the same Δq (to 1e-5) and objective (to 1e-7, relative).
fn assert_same_optimum(label: &str, ours: &CcikSolution, status: SolverStatus, dq: &[f64], obj: f64) {
    assert!(matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved), "{label}: clarabel {status:?}");
    let diff = ours.dq.iter().zip(dq).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(diff < 1e-5, "{label}: Δq differs by {diff}");
    assert!((ours.objective - obj).abs() < 1e-7 * (1.0 + obj.abs()), "{label}: {} vs {obj}", ours.objective);
}

#[test]
fn reduced_solver_matches_clarabel() {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let settings = CcikSettings { screen_fraction: 0.0, ..Default::default() };
    let mut compared = 0;
    for trial in 0..40 {
        let prob = instance(&mut rng, 3 + trial % 12, 0.1);
        let ours = solve_ccik(&prob, &settings);
        let (status, dq, obj) = clarabel(&prob);
        match ours.status {
            CcikStatus::Solved => {
                assert_same_optimum(&format!("trial {trial}"), &ours, status, &dq, obj);
                // The reported risk is the Boole sum at the returned step, within the budget.
                let sum = boole_sum(&prob.pairs, prob.bound, &ours.dq);
                assert!((ours.risk - sum).abs() < 1e-12 && ours.risk <= prob.budget, "trial {trial}");
                compared += 1;
            }
            CcikStatus::Infeasible => {
                assert!(
                    matches!(status, SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible),
                    "trial {trial}: {status:?}"
                );
            }
        }
    }
    assert!(compared >= 30, "only {compared} solved instances compared");
}

#[test]
fn infeasible_budget_is_detected_by_both() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut prob = instance(&mut rng, 10, 1e-9);
    for p in &mut prob.pairs {
        p.margin_m = 0.0;
    }
    let ours = solve_ccik(&prob, &CcikSettings::default());
    assert_eq!(ours.status, CcikStatus::Infeasible);
    assert!(ours.min_risk.unwrap() > prob.budget);
    let (status, _, _) = clarabel(&prob);
    assert!(matches!(status, SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible), "{status:?}");
}

#[test]
fn screening_keeps_the_bound_honest() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut prob = instance(&mut rng, 30, 0.1);
    prob.bound = RiskBound::Exact;
    // Add many far pairs (negligible but not zero).
    for _ in 0..200 {
        prob.pairs.push(RiskPair { margin_m: rng.gen_range(0.12..0.3), sigma_m: 0.02, grad: vec![0.1; 8] });
    }
    let sol = solve_ccik(&prob, &CcikSettings::default());
    assert_eq!(sol.status, CcikStatus::Solved);
    assert!(sol.pairs_screened > 100, "{} screened", sol.pairs_screened);
    let exact = boole_sum(&prob.pairs, prob.bound, &sol.dq);
    assert!(sol.risk >= exact - 1e-15, "reported {} < exact Boole sum {exact}", sol.risk);
    assert!(sol.risk <= prob.budget && sol.screened_risk <= 1e-3 * prob.budget + 1e-18);
}

/// The working set: instances with a few near pairs and many far ones (tails below the
/// working-set cut-off at Δq = 0, some of which the step brings closer). The solver iterates on
/// a subset, yet its optimum must be Clarabel's on the full instance and its risk the Boole
/// sum over every pair.
#[test]
fn working_set_matches_clarabel_on_the_full_problem() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let settings = CcikSettings { screen_fraction: 0.0, ..Default::default() };
    let (mut compared, mut subset_used, mut rounds_used) = (0, 0, 0);
    for trial in 0..12 {
        let mut prob = instance(&mut rng, 6 + trial % 4, 0.1);
        // Far pairs: x = margin/σ in 28..32 at Δq = 0 (exp(−x) < 1e-12, outside the working
        // set), ∇μᵀΔq up to 0.28 m in the ±0.1 box, so some come within the cut-off.
        for _ in 0..150 {
            let g: Vec<f64> = (0..8).map(|_| rng.gen_range(-0.35..0.35)).collect();
            prob.pairs.push(RiskPair { margin_m: rng.gen_range(0.56..0.64), sigma_m: 0.02, grad: g });
        }
        let ours = solve_ccik(&prob, &settings);
        assert_eq!(ours.status, CcikStatus::Solved, "trial {trial}");
        let (status, dq, obj) = clarabel(&prob);
        assert_same_optimum(&format!("trial {trial}"), &ours, status, &dq, obj);
        let sum = boole_sum(&prob.pairs, prob.bound, &ours.dq);
        assert!((ours.risk - sum).abs() < 1e-12 && ours.risk <= prob.budget, "trial {trial}");
        compared += 1;
        subset_used += usize::from(ours.working_set < prob.pairs.len());
        rounds_used += usize::from(ours.rounds > 1);
    }
    assert_eq!(compared, 12);
    assert!(subset_used >= 6, "the working set excluded pairs in only {subset_used} of 12 trials");
    assert!(rounds_used >= 1, "no trial needed a second round: the test does not exercise it");
}

/// Linear rows, some of them tight at Δq = 0 (slack 1e-9: a shape at its clearance margin,
/// which the solver's start moves off before the barrier iterations), the exact tail's shape
/// of risk, and both phase-2 variants (with and without the central-path predictor): every
/// optimum must be Clarabel's on the same instance (with the exponential bound, which Clarabel
/// can represent).
#[test]
fn tight_rows_and_predictor_match_clarabel() {
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let mut compared = 0;
    let mut active_rows = 0;
    for trial in 0..24 {
        let mut prob = instance(&mut rng, 4 + trial % 8, 0.1);
        for r in 0..(2 + trial % 4) {
            let a: Vec<f64> = (0..8).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let c = if r == 0 { 1e-9 } else { rng.gen_range(0.0..0.05) };
            prob.rows.push((a, c));
        }
        let (status, dq, obj) = clarabel(&prob);
        for predictor in [true, false] {
            let settings = CcikSettings { screen_fraction: 0.0, predictor, ..Default::default() };
            let ours = solve_ccik(&prob, &settings);
            match ours.status {
                CcikStatus::Solved => {
                    assert_same_optimum(&format!("trial {trial} (predictor {predictor})"), &ours, status, &dq, obj);
                    for (a, c) in &prob.rows {
                        let v: f64 = a.iter().zip(&ours.dq).map(|(x, y)| x * y).sum();
                        assert!(v < c.max(1e-9), "trial {trial}: row violated ({v} vs {c})");
                        active_rows += usize::from(c.max(1e-9) - v < 1e-4);
                    }
                    compared += 1;
                }
                CcikStatus::Infeasible => assert!(
                    matches!(status, SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible),
                    "trial {trial}: {status:?}"
                ),
            }
        }
    }
    assert!(compared >= 30, "only {compared} solved instances compared");
    assert!(active_rows >= 5, "only {active_rows} rows active at the optimum: the test does not exercise them");
}
