//! The chance-constrained IK step (Prob. 2/3) solved exactly as a smooth convex program in the
//! joint step Δq alone.
//!
//! At an optimum of Prob. 3 every per-pair risk γ_p equals the tail of its own margin,
//! γ_p = G(x_p(Δq)) with x_p = (μ_p − r_p + ∇μ_pᵀΔq)/σ_p, and the pose slack is δ = JΔq − b. With
//! these eliminated, Prob. 2 becomes
//!
//!   min ½ΔqᵀPΔq + pᵀΔq + h·S(Δq)   s.t.  S(Δq) = Σ_p G(x_p(Δq)) ≤ Δ_j,  AΔq ≤ c,
//!
//! with P = 2(Q + JᵀDJ), p = −2JᵀDb (the tracking cost ΔqᵀQΔq + δᵀDδ), the rows AΔq ≤ c holding
//! the trust box, the joint limits and the linearised noise-free obstacle constraints. S is
//! convex, so a log-barrier Newton method finds the global optimum; no integer variables.
//!
//! * Phase 1 minimises S alone over the rows; min S > Δ_j means the step is infeasible.
//! * Screening: a pair whose worst case over the box, G(x_min), is tiny is removed and G(x_min)
//!   (an upper bound of its risk anywhere in the box) is added to the reported risk, smallest
//!   first while their sum stays ≤ ε·Δ_j (ε = 1e-3). The reported risk is S(Δq*) over the kept
//!   pairs plus that screened mass: an honest Boole bound.

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::tail::RiskBound;

/// One link–sphere pair: margin μ − r (m), σ (m), ∇μ with respect to q (n values).
#[derive(Clone, Debug)]
pub struct RiskPair {
    /// μ_kr − r_r (m).
    pub margin_m: f64,
    /// σ_kr (m), > 0.
    pub sigma_m: f64,
    /// ∂μ_kr/∂q (n values).
    pub grad: Vec<f64>,
}

/// One CCIK instance.
#[derive(Clone, Debug)]
pub struct CcikProblem {
    /// Quadratic term P (n × n, symmetric positive definite).
    pub p_quad: DMatrix<f64>,
    /// Linear term p (n).
    pub p_lin: DVector<f64>,
    /// Weight h of the risk in the objective (the paper's "minimum risk per waypoint").
    pub h: f64,
    /// The chance-constraint pairs.
    pub pairs: Vec<RiskPair>,
    /// Lower bound of Δq (trust box ∩ joint limits); must be < 0 < upper (Δq = 0 strictly inside).
    pub lower: Vec<f64>,
    /// Upper bound of Δq.
    pub upper: Vec<f64>,
    /// Extra linear rows aᵀΔq ≤ c (linearised deterministic obstacle constraints).
    pub rows: Vec<(Vec<f64>, f64)>,
    /// Risk budget Δ_j for this step.
    pub budget: f64,
    /// Per-pair risk function.
    pub bound: RiskBound,
}

impl CcikProblem {
    /// Builds P and p from the tracking cost ΔqᵀQΔq + δᵀDδ with δ = JΔq − b (Q, D diagonal).
    pub fn tracking(
        q_diag: &[f64],
        d_diag: &[f64; 6],
        jac: &DMatrix<f64>,
        b: &[f64; 6],
    ) -> (DMatrix<f64>, DVector<f64>) {
        let n = q_diag.len();
        let d = DMatrix::from_diagonal(&DVector::from_column_slice(d_diag));
        let jt_d = jac.transpose() * &d;
        let p = 2.0 * (DMatrix::from_diagonal(&DVector::from_column_slice(q_diag)) + &jt_d * jac);
        let lin = -2.0 * (jt_d * DVector::from_column_slice(b));
        debug_assert_eq!(p.nrows(), n);
        (p, lin)
    }
}

/// Solver settings.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct CcikSettings {
    /// Screening fraction ε of the budget.
    pub screen_fraction: f64,
    /// Barrier parameter growth per outer iteration.
    pub barrier_growth: f64,
    /// Duality-gap tolerance (absolute, objective units).
    pub gap_tolerance: f64,
    /// Newton iterations per centring.
    pub max_newton: usize,
}

impl Default for CcikSettings {
    fn default() -> Self {
        Self { screen_fraction: 1e-3, barrier_growth: 50.0, gap_tolerance: 1e-7, max_newton: 60 }
    }
}

/// Outcome status.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CcikStatus {
    /// Optimal Δq found with S ≤ Δ_j.
    Solved,
    /// No Δq in the box meets the risk budget (min S > Δ_j).
    Infeasible,
}

/// Result and statistics.
#[derive(Clone, Debug)]
pub struct CcikSolution {
    /// Status.
    pub status: CcikStatus,
    /// The step (zeros when infeasible: the phase-1 minimiser is in `min_risk_dq`).
    pub dq: Vec<f64>,
    /// The step's risk bound: Σ G over kept pairs at `dq` + the screened mass.
    pub risk: f64,
    /// Screened mass included in `risk`.
    pub screened_risk: f64,
    /// The smallest risk reachable in the box (phase 1; only computed when needed).
    pub min_risk: Option<f64>,
    /// The phase-1 minimiser.
    pub min_risk_dq: Option<Vec<f64>>,
    /// Objective ½ΔqᵀPΔq + pᵀΔq + h·risk at `dq`.
    pub objective: f64,
    /// Pairs kept after screening.
    pub pairs_kept: usize,
    /// Pairs screened out.
    pub pairs_screened: usize,
    /// Newton iterations (both phases).
    pub newton_iterations: usize,
}

struct Kept<'a> {
    margin: Vec<f64>,
    inv_sigma: Vec<f64>,
    grads: Vec<&'a [f64]>,
}

impl Kept<'_> {
    /// (S, ∇S, ∇²S) at dq; parallel over chunks of pairs when there are many.
    fn eval(&self, bound: RiskBound, dq: &DVector<f64>, want_hess: bool) -> (f64, DVector<f64>, DMatrix<f64>) {
        const CHUNK: usize = 256;
        let m = self.margin.len();
        if m <= 2 * CHUNK {
            return self.eval_range(bound, dq, want_hess, 0..m);
        }
        // Chunk results are collected in order and summed sequentially: bit-reproducible
        // whatever the thread count.
        let parts: Vec<_> = (0..m.div_ceil(CHUNK))
            .into_par_iter()
            .map(|c| self.eval_range(bound, dq, want_hess, c * CHUNK..((c + 1) * CHUNK).min(m)))
            .collect();
        parts.into_iter().reduce(|a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2)).expect("at least one chunk")
    }

    fn eval_range(
        &self,
        bound: RiskBound,
        dq: &DVector<f64>,
        want_hess: bool,
        range: std::ops::Range<usize>,
    ) -> (f64, DVector<f64>, DMatrix<f64>) {
        let n = dq.len();
        let mut s = 0.0;
        let mut g = DVector::zeros(n);
        let mut hm = DMatrix::zeros(n, if want_hess { n } else { 0 });
        for i in range {
            let gr = self.grads[i];
            let x = (self.margin[i] + gr.iter().zip(dq.iter()).map(|(a, b)| a * b).sum::<f64>()) * self.inv_sigma[i];
            let (v, d1, d2) = bound.eval(x);
            s += v;
            let c1 = d1 * self.inv_sigma[i];
            for k in 0..n {
                g[k] += c1 * gr[k];
            }
            if want_hess && d2 > 0.0 {
                let c2 = d2 * self.inv_sigma[i] * self.inv_sigma[i];
                for a in 0..n {
                    let ca = c2 * gr[a];
                    for b in a..n {
                        hm[(a, b)] += ca * gr[b];
                    }
                }
            }
        }
        if want_hess {
            for a in 0..n {
                for b in 0..a {
                    hm[(a, b)] = hm[(b, a)];
                }
            }
        }
        (s, g, hm)
    }

    fn value(&self, bound: RiskBound, dq: &DVector<f64>) -> f64 {
        let term = |i: usize| {
            let x = (self.margin[i] + self.grads[i].iter().zip(dq.iter()).map(|(a, b)| a * b).sum::<f64>())
                * self.inv_sigma[i];
            bound.value(x)
        };
        if self.margin.len() > 512 {
            let m = self.margin.len();
            let parts: Vec<f64> = (0..m.div_ceil(256))
                .into_par_iter()
                .map(|c| (c * 256..((c + 1) * 256).min(m)).map(term).sum())
                .collect();
            return parts.iter().sum();
        }
        (0..self.margin.len())
            .map(|i| {
                let x = (self.margin[i] + self.grads[i].iter().zip(dq.iter()).map(|(a, b)| a * b).sum::<f64>())
                    * self.inv_sigma[i];
                bound.value(x)
            })
            .sum()
    }
}

/// Evaluates Σ_p G(x_p(Δq)) over all pairs (no screening): the exact Boole sum for a step.
pub fn boole_sum(pairs: &[RiskPair], bound: RiskBound, dq: &[f64]) -> f64 {
    pairs
        .iter()
        .map(|p| bound.value((p.margin_m + p.grad.iter().zip(dq).map(|(a, b)| a * b).sum::<f64>()) / p.sigma_m))
        .sum()
}

/// A barrier problem: t·(½xᵀPx + pᵀx + h·S) − w·log(Δ' − S) − Σ log(c − Ax).
struct Barrier<'a> {
    prob: &'a CcikProblem,
    kept: &'a Kept<'a>,
    rows: Vec<(DVector<f64>, f64)>,
    /// Objective weights (phase 1: P = 0, p = 0, h = 1, no risk row).
    phase1: bool,
    budget: f64,
}

impl Barrier<'_> {
    fn feasible(&self, x: &DVector<f64>) -> Option<f64> {
        for (a, c) in &self.rows {
            if a.dot(x) >= *c {
                return None;
            }
        }
        let s = self.kept.value(self.prob.bound, x);
        if !self.phase1 && s >= self.budget {
            return None;
        }
        Some(s)
    }

    fn objective(&self, x: &DVector<f64>, s: f64) -> f64 {
        if self.phase1 {
            s
        } else {
            0.5 * x.dot(&(&self.prob.p_quad * x)) + self.prob.p_lin.dot(x) + self.prob.h * s
        }
    }

    fn phi(&self, t: f64, x: &DVector<f64>) -> Option<f64> {
        let s = self.feasible(x)?;
        let mut v = t * self.objective(x, s);
        for (a, c) in &self.rows {
            v -= (c - a.dot(x)).ln();
        }
        if !self.phase1 {
            v -= (self.budget - s).ln();
        }
        Some(v)
    }

    /// Newton centring at barrier weight t from a strictly feasible x.
    fn centre(&self, t: f64, x: &mut DVector<f64>, max_newton: usize, iters: &mut usize, stop_below: Option<f64>) {
        let n = x.len();
        for _ in 0..max_newton {
            *iters += 1;
            let (s, gs, hs) = self.kept.eval(self.prob.bound, x, true);
            if let Some(stop) = stop_below {
                if s < stop {
                    return;
                }
            }
            let (mut grad, mut hess) = if self.phase1 {
                (gs.clone() * t, hs.clone() * t)
            } else {
                (
                    (&self.prob.p_quad * &*x + &self.prob.p_lin + &gs * self.prob.h) * t,
                    (&self.prob.p_quad + &hs * self.prob.h) * t,
                )
            };
            for (a, c) in &self.rows {
                let slack = c - a.dot(x);
                grad += a / slack;
                hess += a * a.transpose() / (slack * slack);
            }
            if !self.phase1 {
                let slack = self.budget - s;
                grad += &gs / slack;
                hess += &hs / slack + &gs * gs.transpose() / (slack * slack);
            }
            for i in 0..n {
                hess[(i, i)] += 1e-12;
            }
            let Some(chol) = hess.clone().cholesky() else { return };
            let step = -chol.solve(&grad);
            let decrement = -grad.dot(&step);
            if decrement < 1e-14 {
                return;
            }
            let phi0 = self.phi(t, x).unwrap_or(f64::INFINITY);
            let mut a = 1.0;
            let mut moved = false;
            for _ in 0..60 {
                let cand = &*x + &step * a;
                if let Some(v) = self.phi(t, &cand) {
                    if v <= phi0 - 0.25 * a * decrement {
                        *x = cand;
                        moved = true;
                        break;
                    }
                }
                a *= 0.5;
            }
            if !moved {
                return;
            }
        }
    }
}

/// Solves one CCIK step (see the module docs).
pub fn solve_ccik(prob: &CcikProblem, settings: &CcikSettings) -> CcikSolution {
    let n = prob.lower.len();
    // Screening.
    let mut bounds: Vec<(f64, usize)> = prob
        .pairs
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let worst: f64 =
                p.grad.iter().zip(prob.lower.iter().zip(&prob.upper)).map(|(g, (lo, hi))| (g * lo).min(g * hi)).sum();
            (prob.bound.value((p.margin_m + worst) / p.sigma_m), i)
        })
        .collect();
    bounds.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap_or(std::cmp::Ordering::Equal));
    let mut screened = 0.0;
    let mut n_screened = 0;
    for &(b, _) in &bounds {
        if screened + b > settings.screen_fraction * prob.budget {
            break;
        }
        screened += b;
        n_screened += 1;
    }
    let kept_idx: Vec<usize> = bounds[n_screened..].iter().map(|&(_, i)| i).collect();
    let kept = Kept {
        margin: kept_idx.iter().map(|&i| prob.pairs[i].margin_m).collect(),
        inv_sigma: kept_idx.iter().map(|&i| 1.0 / prob.pairs[i].sigma_m).collect(),
        grads: kept_idx.iter().map(|&i| &prob.pairs[i].grad[..]).collect(),
    };
    // Rows: box and extra rows; a row infeasible at Δq = 0 is relaxed to "no deeper".
    let mut rows: Vec<(DVector<f64>, f64)> = Vec::with_capacity(2 * n + prob.rows.len());
    for i in 0..n {
        let mut e = DVector::zeros(n);
        e[i] = 1.0;
        rows.push((e.clone(), prob.upper[i]));
        rows.push((-e, -prob.lower[i]));
    }
    for (a, c) in &prob.rows {
        rows.push((DVector::from_column_slice(a), c.max(1e-9)));
    }
    let m = rows.len() as f64 + 1.0;
    // Solve with a hair less budget so the returned step meets S ≤ Δ strictly.
    let budget = (prob.budget - screened) * (1.0 - 1e-9);
    let mut iters = 0;
    let mut x = DVector::zeros(n);
    let s0 = kept.value(prob.bound, &x);
    let mut min_risk = None;
    let mut min_risk_dq = None;
    if s0 >= 0.5 * budget {
        // Phase 1: find a strictly feasible point (or prove infeasibility).
        let b1 = Barrier { prob, kept: &kept, rows: rows.clone(), phase1: true, budget };
        let mut t = 1.0 / budget.max(1e-12);
        loop {
            b1.centre(t, &mut x, settings.max_newton, &mut iters, Some(0.5 * budget));
            let s = kept.value(prob.bound, &x);
            if s < 0.5 * budget || (m - 1.0) / t < 1e-3 * budget.max(1e-15) {
                break;
            }
            t *= settings.barrier_growth;
        }
        let s = kept.value(prob.bound, &x);
        min_risk = Some(s + screened);
        min_risk_dq = Some(x.iter().copied().collect());
        if s >= budget {
            return CcikSolution {
                status: CcikStatus::Infeasible,
                dq: vec![0.0; n],
                risk: s + screened,
                screened_risk: screened,
                min_risk,
                min_risk_dq,
                objective: f64::INFINITY,
                pairs_kept: kept_idx.len(),
                pairs_screened: n_screened,
                newton_iterations: iters,
            };
        }
    }
    // Phase 2.
    let b2 = Barrier { prob, kept: &kept, rows, phase1: false, budget };
    let scale = 1.0 + prob.p_quad.amax() + prob.p_lin.amax() + prob.h;
    let mut t = 1.0 / scale;
    loop {
        b2.centre(t, &mut x, settings.max_newton, &mut iters, None);
        if m / t < settings.gap_tolerance {
            break;
        }
        t *= settings.barrier_growth;
    }
    let s = kept.value(prob.bound, &x);
    let risk = s + screened;
    CcikSolution {
        status: CcikStatus::Solved,
        objective: 0.5 * x.dot(&(&prob.p_quad * &x)) + prob.p_lin.dot(&x) + prob.h * risk,
        dq: x.iter().copied().collect(),
        risk,
        screened_risk: screened,
        min_risk,
        min_risk_dq,
        pairs_kept: kept_idx.len(),
        pairs_screened: n_screened,
        newton_iterations: iters,
    }
}
