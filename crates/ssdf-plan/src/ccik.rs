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
//! * Working set: the Newton iterations run over the kept pairs whose tail is ≥ 1e-12 at
//!   Δq = 0 (typically tens of the ~1000 kept pairs); any kept pair reaching that at the
//!   solution joins and the step is solved again (a pair left out moves the optimum by
//!   ~h·φ(x)/σ, ≈ 1e-7 per pair). Measured on problem 0 (exact geometry): 13× less CCIK time
//!   per plan (1.18 → 0.09 s), the path's bound unchanged to 4 digits.
//! * Barrier start: the minimiser of (w/2)‖Δq‖² − Σ log(c − aᵀΔq) over the linear rows alone
//!   (`precentre`, w = 1e6: ~1 mm off every row Δq = 0 sits on — a waypoint on a joint limit,
//!   a shape at its clearance margin — and otherwise Δq = 0; from a 1e-9 sliver the barrier's
//!   Newton steps, each evaluating every pair, only double the distance: ~25 of them), and
//!   the first barrier weight from the gap estimate f(0) − min of the quadratic; centring
//!   stops at a Newton decrement λ² below 1e-6 or 1e-3 · gap tolerance · t (a fixed 1e-6 is
//!   below the barrier objective's rounding at the last weights, ~1e8, where the line search
//!   crept on in steps of 1e-6 to the iteration limit).
//! * Predictor: after each centring of phase 2 the iterate moves along the central path's
//!   tangent to its first-order prediction at the next weight (dx/dt = −H⁻¹∇f at a centre,
//!   extrapolated in 1/t), where that lowers the next barrier objective: the later centrings
//!   then need 1–3 Newton steps instead of 5–8.
//! * Measured on paper problems 0, 21 and 43 (network, whole plans): the three together cut
//!   the CCIK's Newton steps per plan by ~45 % (5527 → 3096 on problem 21) with the same paths
//!   (Δq to 1e-5 rad); with the n = 8 Hessian on fixed-size arrays (the same sums, bit for
//!   bit), CCIK time per plan 0.25 → 0.13 s on problem 21 (`docs/history.md`).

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
    /// Working-set cut-off: the barrier iterations see only the kept pairs whose tail
    /// G(x_p), x_p = (μ − r + ∇μᵀΔq)/σ, is at least this at Δq = 0 or at a previous round's
    /// solution; rounds repeat until no kept pair outside the set reaches it at the
    /// solution. The returned risk is the Boole sum over every kept pair. 0 = all pairs.
    /// Default 1e-12 (x ≈ 7 with the exact tail: such a pair moves the optimum by
    /// ~h·φ(7)/σ ≈ 1e-7 per pair).
    pub working_set_tail: f64,
    /// After each centring of phase 2, step along the central path's tangent to its predicted
    /// point at the next barrier weight (where that lowers the next barrier objective) before
    /// centring again. Default true: the same optimum in fewer Newton steps.
    pub predictor: bool,
}

impl Default for CcikSettings {
    fn default() -> Self {
        Self {
            screen_fraction: 1e-3,
            barrier_growth: 50.0,
            gap_tolerance: 1e-7,
            max_newton: 60,
            working_set_tail: 1e-12,
            predictor: true,
        }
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
    /// Newton iterations (both phases, all rounds).
    pub newton_iterations: usize,
    /// Pairs in the final working set.
    pub working_set: usize,
    /// Working-set rounds (solves).
    pub rounds: usize,
}

/// The kept pairs in flat arrays (gradients row-major, `n` per pair): the inner loops of the
/// Newton iterations run over contiguous memory.
struct Kept {
    n: usize,
    margin: Vec<f64>,
    inv_sigma: Vec<f64>,
    grads: Vec<f64>,
}

/// Pairs per parallel chunk; fewer than two chunks' worth run on the calling thread.
const CHUNK: usize = 256;

impl Kept {
    fn new(prob: &CcikProblem, idx: &[usize]) -> Self {
        Kept {
            n: prob.lower.len(),
            margin: idx.iter().map(|&i| prob.pairs[i].margin_m).collect(),
            inv_sigma: idx.iter().map(|&i| 1.0 / prob.pairs[i].sigma_m).collect(),
            grads: idx.iter().flat_map(|&i| prob.pairs[i].grad.iter().copied()).collect(),
        }
    }

    fn len(&self) -> usize {
        self.margin.len()
    }

    #[inline]
    fn x(&self, i: usize, dq: &[f64]) -> f64 {
        let gr = &self.grads[i * self.n..(i + 1) * self.n];
        (self.margin[i] + gr.iter().zip(dq).map(|(a, b)| a * b).sum::<f64>()) * self.inv_sigma[i]
    }

    /// (S, ∇S, ∇²S) at dq; parallel over chunks of pairs when there are many.
    fn eval(&self, bound: RiskBound, dq: &DVector<f64>, want_hess: bool) -> (f64, DVector<f64>, DMatrix<f64>) {
        let m = self.len();
        let n = self.n;
        let (s, g, h) = if m <= 2 * CHUNK {
            self.eval_range(bound, dq.as_slice(), want_hess, 0..m)
        } else {
            // Chunk results are collected in order and summed sequentially: bit-reproducible
            // whatever the thread count.
            let parts: Vec<_> = (0..m.div_ceil(CHUNK))
                .into_par_iter()
                .map(|c| self.eval_range(bound, dq.as_slice(), want_hess, c * CHUNK..((c + 1) * CHUNK).min(m)))
                .collect();
            parts
                .into_iter()
                .reduce(|mut a, b| {
                    a.0 += b.0;
                    a.1.iter_mut().zip(&b.1).for_each(|(x, y)| *x += y);
                    a.2.iter_mut().zip(&b.2).for_each(|(x, y)| *x += y);
                    a
                })
                .expect("at least one chunk")
        };
        let mut hm = DMatrix::zeros(n, if want_hess { n } else { 0 });
        if want_hess {
            for a in 0..n {
                for b in a..n {
                    hm[(a, b)] = h[a * n + b];
                    hm[(b, a)] = h[a * n + b];
                }
            }
        }
        (s, DVector::from_vec(g), hm)
    }

    /// (S, ∇S, upper triangle of ∇²S row-major in an n × n array) over a range of pairs.
    fn eval_range(
        &self,
        bound: RiskBound,
        dq: &[f64],
        want_hess: bool,
        range: std::ops::Range<usize>,
    ) -> (f64, Vec<f64>, Vec<f64>) {
        let n = self.n;
        if n == 8 {
            return self.eval_range_fixed::<8>(bound, dq, want_hess, range);
        }
        let mut s = 0.0;
        let mut g = vec![0.0; n];
        let mut h = vec![0.0; if want_hess { n * n } else { 0 }];
        for i in range {
            let gr = &self.grads[i * n..(i + 1) * n];
            let x = self.x(i, dq);
            let (v, d1, d2) = bound.eval(x);
            s += v;
            let c1 = d1 * self.inv_sigma[i];
            g.iter_mut().zip(gr).for_each(|(gk, a)| *gk += c1 * a);
            if want_hess && d2 > 0.0 {
                let c2 = d2 * self.inv_sigma[i] * self.inv_sigma[i];
                for a in 0..n {
                    let ca = c2 * gr[a];
                    h[a * n + a..(a + 1) * n].iter_mut().zip(&gr[a..]).for_each(|(hb, gb)| *hb += ca * gb);
                }
            }
        }
        (s, g, h)
    }

    /// [`Self::eval_range`] for n = N known at compile time (the arm's 8 joints): the same
    /// operations in the same order (bit-identical), on fixed-size arrays the compiler
    /// vectorises; the full n × n outer product instead of its upper triangle.
    fn eval_range_fixed<const N: usize>(
        &self,
        bound: RiskBound,
        dq: &[f64],
        want_hess: bool,
        range: std::ops::Range<usize>,
    ) -> (f64, Vec<f64>, Vec<f64>) {
        let dq: &[f64; N] = dq.try_into().expect("N joints");
        let mut s = 0.0;
        let mut g = [0.0; N];
        let mut h = [[0.0; N]; N];
        for i in range {
            let gr: &[f64; N] = self.grads[i * N..(i + 1) * N].try_into().expect("N per pair");
            let mut dot = 0.0;
            for k in 0..N {
                dot += gr[k] * dq[k];
            }
            let x = (self.margin[i] + dot) * self.inv_sigma[i];
            let (v, d1, d2) = bound.eval(x);
            s += v;
            let c1 = d1 * self.inv_sigma[i];
            for k in 0..N {
                g[k] += c1 * gr[k];
            }
            if want_hess && d2 > 0.0 {
                let c2 = d2 * self.inv_sigma[i] * self.inv_sigma[i];
                for a in 0..N {
                    let ca = c2 * gr[a];
                    for b in 0..N {
                        h[a][b] += ca * gr[b];
                    }
                }
            }
        }
        let hv = if want_hess { h.iter().flatten().copied().collect() } else { Vec::new() };
        (s, g.to_vec(), hv)
    }

    fn value(&self, bound: RiskBound, dq: &DVector<f64>) -> f64 {
        let m = self.len();
        let dq = dq.as_slice();
        if m > 2 * CHUNK {
            let parts: Vec<f64> = (0..m.div_ceil(CHUNK))
                .into_par_iter()
                .map(|c| (c * CHUNK..((c + 1) * CHUNK).min(m)).map(|i| bound.value(self.x(i, dq))).sum())
                .collect();
            return parts.iter().sum();
        }
        (0..m).map(|i| bound.value(self.x(i, dq))).sum()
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
    kept: &'a Kept,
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
        Some(self.phi_at(t, x, s))
    }

    /// The barrier objective at a strictly feasible x whose risk sum S(x) = s is known.
    fn phi_at(&self, t: f64, x: &DVector<f64>, s: f64) -> f64 {
        let mut v = t * self.objective(x, s);
        for (a, c) in &self.rows {
            v -= (c - a.dot(x)).ln();
        }
        if !self.phase1 {
            v -= (self.budget - s).ln();
        }
        v
    }

    /// Phase 2's outer loop from barrier weight `t` (m constraints): centre, grow t, until the
    /// duality gap m/t is below the tolerance; returns the final t.
    /// After each centring the iterate is moved along the central path's tangent to its
    /// predicted point at the next weight (see [`Self::centre`]) where that lowers the next
    /// barrier objective.
    fn phase2(&self, settings: &CcikSettings, m: f64, x: &mut DVector<f64>, mut t: f64, iters: &mut usize) -> f64 {
        let mu = settings.barrier_growth;
        loop {
            let tangent = self.centre(t, x, settings, iters, None);
            if m / t < settings.gap_tolerance {
                return t;
            }
            t *= mu;
            if let (Some(d), true) = (tangent, settings.predictor) {
                if let Some(v0) = self.phi(t, x) {
                    let mut a = 1.0;
                    for _ in 0..4 {
                        let cand = &*x + &d * a;
                        if matches!(self.phi(t, &cand), Some(v) if v < v0) {
                            *x = cand;
                            break;
                        }
                        a *= 0.5;
                    }
                }
            }
        }
    }

    /// Newton centring at barrier weight t from a strictly feasible x. Phase 2, centred:
    /// returns the step to the central path's first-order prediction at weight μt. On the
    /// central path t∇f + ∇B = 0, so dx/dt = −H⁻¹∇f with H the Newton Hessian; in s = 1/t
    /// (in which the path is smooth, x(s) ≈ x* + c·s) the step from s = 1/t to 1/(μt) is
    /// −(1 − 1/μ)·t·H⁻¹∇f, from the Cholesky factor at hand.
    ///
    /// Centring stops at a Newton decrement λ² below 1e-6, or in phase 2 below 1e-3 of the gap
    /// tolerance times t (an objective within 1e-3 of that tolerance of the centre's: at the
    /// last weights, ~1e8, a fixed 1e-6 is below the rounding of the barrier objective, and the
    /// line search would creep along in steps of ~1e-6 to the iteration limit).
    fn centre(
        &self,
        t: f64,
        x: &mut DVector<f64>,
        settings: &CcikSettings,
        iters: &mut usize,
        stop_below: Option<f64>,
    ) -> Option<DVector<f64>> {
        let n = x.len();
        let mu = settings.barrier_growth;
        let tol = if self.phase1 { 1e-6 } else { (1e-3 * settings.gap_tolerance * t).max(1e-6) };
        for _ in 0..settings.max_newton {
            *iters += 1;
            let (s, gs, hs) = self.kept.eval(self.prob.bound, x, true);
            if let Some(stop) = stop_below {
                if s < stop {
                    return None;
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
            // In place (the same operations as grad += a/u, hess += a·aᵀ/u², without the
            // temporaries).
            for (a, c) in &self.rows {
                let slack = c - a.dot(x);
                let s2 = slack * slack;
                for i in 0..n {
                    grad[i] += a[i] / slack;
                    if a[i] != 0.0 {
                        for j in 0..n {
                            hess[(j, i)] += a[j] * a[i] / s2;
                        }
                    }
                }
            }
            if !self.phase1 {
                let slack = self.budget - s;
                grad += &gs / slack;
                hess += &hs / slack + &gs * gs.transpose() / (slack * slack);
            }
            for i in 0..n {
                hess[(i, i)] += 1e-12;
            }
            let chol = hess.clone().cholesky()?;
            let step = -chol.solve(&grad);
            let decrement = -grad.dot(&step);
            if decrement < tol {
                if self.phase1 {
                    return None;
                }
                let grad_f = &self.prob.p_quad * &*x + &self.prob.p_lin + &gs * self.prob.h;
                return Some(-chol.solve(&grad_f) * ((1.0 - 1.0 / mu) * t));
            }
            let phi0 = self.phi_at(t, x, s);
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
                return None;
            }
        }
        None
    }
}

/// Weight of the proximity term in [`precentre`] (per rad²): a row at the origin ends about
/// 1/√w = 1 mm (rad) away; a row 0.15 away moves the point by ~1/(0.15·w) ≈ 7e-6.
const PRECENTRE_WEIGHT: f64 = 1e6;

/// The minimiser of (w/2)‖x‖² − Σ_i log(c_i − a_iᵀx) over the linear rows alone (c_i > 0, so
/// Δq = 0 is strictly inside), by damped Newton from 0: a point near Δq = 0 whose slack to
/// every row it sat on is ~1/√w. Costs no risk evaluations (rows × n² per iteration).
fn precentre(rows: &[(DVector<f64>, f64)], n: usize) -> DVector<f64> {
    let w = PRECENTRE_WEIGHT;
    let mut x = DVector::zeros(n);
    let psi = |x: &DVector<f64>| -> Option<f64> {
        let mut v = 0.5 * w * x.norm_squared();
        for (a, c) in rows {
            let u = c - a.dot(x);
            if u <= 0.0 {
                return None;
            }
            v -= u.ln();
        }
        Some(v)
    };
    for _ in 0..100 {
        let mut grad = &x * w;
        let mut hess = DMatrix::from_diagonal_element(n, n, w);
        for (a, c) in rows {
            let u = c - a.dot(&x);
            grad += a / u;
            hess += a * a.transpose() / (u * u);
        }
        let Some(chol) = hess.cholesky() else { break };
        let step = -chol.solve(&grad);
        let decrement = -grad.dot(&step);
        if decrement < 1e-8 {
            break;
        }
        let Some(v0) = psi(&x) else { break };
        let mut a = 1.0;
        let mut moved = false;
        for _ in 0..60 {
            let cand = &x + &step * a;
            if matches!(psi(&cand), Some(v) if v <= v0 - 0.25 * a * decrement) {
                x = cand;
                moved = true;
                break;
            }
            a *= 0.5;
        }
        if !moved {
            break;
        }
    }
    x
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
    // Solve with a hair less budget so the returned step meets S ≤ Δ strictly.
    let budget = (prob.budget - screened) * (1.0 - 1e-9);
    let all = Kept::new(prob, &kept_idx);
    // Working set: the pairs with a tail ≥ `working_set_tail` at Δq = 0; after each solve,
    // every kept pair reaching it at the solution joins, until none is missing (or all are in).
    let x_of = |i: usize, dq: &[f64]| -> f64 {
        let p = &prob.pairs[i];
        (p.margin_m + p.grad.iter().zip(dq).map(|(a, b)| a * b).sum::<f64>()) / p.sigma_m
    };
    let zero = vec![0.0; n];
    let mut in_set = vec![false; kept_idx.len()];
    for (w, &i) in in_set.iter_mut().zip(&kept_idx) {
        *w = prob.bound.value(x_of(i, &zero)) >= settings.working_set_tail;
    }
    let mut iters = 0;
    let mut rounds = 0;
    let mut warm: Option<(DVector<f64>, f64)> = None;
    let mut first_min_risk = None;
    loop {
        rounds += 1;
        let subset: Vec<usize> = kept_idx.iter().zip(&in_set).filter(|(_, &w)| w).map(|(&i, _)| i).collect();
        let kept = Kept::new(prob, &subset);
        let r = solve_reduced(prob, settings, &kept, &rows, budget, &mut iters, warm.as_ref().map(|(x, t)| (x, *t)));
        let Reduced::Solved { x, min_risk, t } = r else {
            // The working set's own minimum risk exceeds the budget: so does the full set's.
            let Reduced::Infeasible { x, risk } = r else { unreachable!() };
            return CcikSolution {
                status: CcikStatus::Infeasible,
                dq: vec![0.0; n],
                risk: risk + screened,
                screened_risk: screened,
                min_risk: Some(risk + screened),
                min_risk_dq: Some(x),
                objective: f64::INFINITY,
                pairs_kept: kept_idx.len(),
                pairs_screened: n_screened,
                newton_iterations: iters,
                working_set: subset.len(),
                rounds,
            };
        };
        // A warm-started round runs no phase 1: the minimum risk found by an earlier one stands.
        let min_risk = min_risk.or(first_min_risk);
        first_min_risk = min_risk;
        let mut missing = false;
        for (w, &i) in in_set.iter_mut().zip(&kept_idx) {
            if !*w && prob.bound.value(x_of(i, x.as_slice())) >= settings.working_set_tail {
                *w = true;
                missing = true;
            }
        }
        let s = all.value(prob.bound, &x);
        if (missing || s >= budget) && subset.len() < kept_idx.len() {
            if !missing {
                // Within the cut-off everywhere but over budget by the pairs beyond it: take all.
                in_set.iter_mut().for_each(|w| *w = true);
            }
            warm = Some((x, t));
            continue;
        }
        // The reported risk is the Boole sum over every kept pair (not only the working set).
        let risk = s + screened;
        return CcikSolution {
            status: if s < budget / (1.0 - 1e-9) { CcikStatus::Solved } else { CcikStatus::Infeasible },
            objective: 0.5 * x.dot(&(&prob.p_quad * &x)) + prob.p_lin.dot(&x) + prob.h * risk,
            dq: x.iter().copied().collect(),
            risk,
            screened_risk: screened,
            min_risk: min_risk.map(|v| v + screened),
            min_risk_dq: min_risk.map(|_| x.iter().copied().collect()),
            pairs_kept: kept_idx.len(),
            pairs_screened: n_screened,
            newton_iterations: iters,
            working_set: subset.len(),
            rounds,
        };
    }
}

enum Reduced {
    /// `t`: the barrier weight it ended at (a warm start for the next round).
    Solved {
        x: DVector<f64>,
        min_risk: Option<f64>,
        t: f64,
    },
    Infeasible {
        x: Vec<f64>,
        risk: f64,
    },
}

/// Phase 1 (if needed) and phase 2 of the barrier method on one set of pairs. `warm`: the
/// previous working-set round's solution and final barrier weight; where it is strictly
/// feasible for this set, phase 2 resumes from it one barrier step back instead of starting
/// over from Δq = 0 (the added pairs are those whose tails just reached the cut-off, so the
/// optimum moves little).
fn solve_reduced(
    prob: &CcikProblem,
    settings: &CcikSettings,
    kept: &Kept,
    rows: &[(DVector<f64>, f64)],
    budget: f64,
    iters: &mut usize,
    warm: Option<(&DVector<f64>, f64)>,
) -> Reduced {
    let n = prob.lower.len();
    let m = rows.len() as f64 + 1.0;
    if let Some((x0, t0)) = warm {
        if rows.iter().all(|(a, c)| a.dot(x0) < *c) && kept.value(prob.bound, x0) < budget {
            let b2 = Barrier { prob, kept, rows: rows.to_vec(), phase1: false, budget };
            let mut x = x0.clone();
            let t = b2.phase2(settings, m, &mut x, t0 / settings.barrier_growth, iters);
            return Reduced::Solved { x, min_risk: None, t };
        }
    }
    // Start near Δq = 0, pushed off the rows it sits on or near ([`precentre`]: a waypoint on
    // a joint limit, or a shape at its clearance margin, leaves a 1e-9 sliver, and from there
    // the barrier's Newton steps, each evaluating every pair, only double the distance).
    let mut x = precentre(rows, n);
    let (s_nudged, s_zero) = (kept.value(prob.bound, &x), kept.value(prob.bound, &DVector::zeros(n)));
    if rows.iter().any(|(a, c)| a.dot(&x) >= *c) || (s_zero < 0.5 * budget && s_nudged >= 0.5 * budget) {
        x = DVector::zeros(n);
    }
    let s0 = kept.value(prob.bound, &x);
    let mut min_risk = None;
    if s0 >= 0.5 * budget {
        // Phase 1: find a strictly feasible point (or prove infeasibility).
        let b1 = Barrier { prob, kept, rows: rows.to_vec(), phase1: true, budget };
        let mut t = 1.0 / budget.max(1e-12);
        loop {
            b1.centre(t, &mut x, settings, iters, Some(0.5 * budget));
            let s = kept.value(prob.bound, &x);
            if s < 0.5 * budget || (m - 1.0) / t < 1e-3 * budget.max(1e-15) {
                break;
            }
            t *= settings.barrier_growth;
        }
        let s = kept.value(prob.bound, &x);
        min_risk = Some(s);
        if s >= budget {
            return Reduced::Infeasible { x: x.iter().copied().collect(), risk: s };
        }
    }
    // Phase 2. The first barrier weight from the gap estimate f(x₀) − min ½xᵀPx + pᵀx
    // (Boyd & Vandenberghe §11.3.1), at least the objective's scale.
    let b2 = Barrier { prob, kept, rows: rows.to_vec(), phase1: false, budget };
    let scale = 1.0 + prob.p_quad.amax() + prob.p_lin.amax() + prob.h;
    let f0 = b2.objective(&x, kept.value(prob.bound, &x));
    let f_lb = prob.p_quad.clone().cholesky().map(|c| -0.5 * prob.p_lin.dot(&c.solve(&prob.p_lin)));
    let t0 = match f_lb {
        Some(lb) if f0 - lb > 0.0 => (m / (f0 - lb)).max(1.0 / scale),
        _ => 1.0 / scale,
    };
    let t = b2.phase2(settings, m, &mut x, t0, iters);
    Reduced::Solved { x, min_risk, t }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn precentre_moves_off_tight_rows_and_stays_near_the_origin() {
        let n = 8;
        let unit = |i: usize, s: f64| {
            let mut a = DVector::zeros(n);
            a[i] = s;
            a
        };
        let general = DVector::from_iterator(n, (0..n).map(|i| 0.3 - 0.1 * i as f64));
        // Two rows the origin sits on (slack 1e-9), one far away.
        let rows = vec![(unit(0, 1.0), 1e-9), (general.clone(), 1e-9), (unit(3, -1.0), 0.15)];
        let x = precentre(&rows, n);
        for (a, c) in &rows[..2] {
            let slack = c - a.dot(&x);
            // The minimiser of (w/2)‖x‖² − Σ log(slack) puts a tight row ~1/√w = 1 mm away.
            assert!(slack > 3e-4 && slack < 3e-3, "slack {slack}");
        }
        assert!(x.norm() < 5e-3, "moved {}", x.norm());
        // The far row pushes by ~1/(0.15·w): x₃ is essentially untouched.
        assert!(x[3].abs() < 1e-4, "x3 = {}", x[3]);
        // Only far rows: the origin itself.
        let x = precentre(&[(unit(2, 1.0), 0.2)], n);
        assert!(x.norm() < 1e-5, "{}", x.norm());
    }
}
