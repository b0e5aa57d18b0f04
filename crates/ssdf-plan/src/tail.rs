//! Per-pair risk functions G(x) of a normalised margin x = (μ − r + ∇μᵀΔq)/σ (§IV-C).
//!
//! * Exact: the Gaussian tail 1 − Φ(x) — Boole's bound with exact per-pair probabilities.
//! * Logistic: 1/(1 + exp(x/c)), c = √(π/8), the inverse of the paper's conservative quantile
//!   bound √(π/8)·logit(1 − γ) ≥ Φ⁻¹(1 − γ) (Eq. 7).
//!
//! Both are convex and decreasing for x ≥ 0; for x < 0 they are extended by their tangent at 0
//! (convex, C¹), which lets iterates start infeasible. G, G′ and G″ are returned together.

use serde::{Deserialize, Serialize};

/// Which per-pair risk bound to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RiskBound {
    /// Gaussian tail 1 − Φ(x).
    Exact,
    /// The paper's logistic bound.
    Logistic,
    /// exp(−x): a loose but valid bound (exp(−x) ≥ ½e^{−x²/2} ≥ 1 − Φ(x) for x ≥ 0) whose
    /// chance constraint is exponential-cone representable; used to cross-check the solver
    /// against a conic solver.
    Exponential,
}

const INV_SQRT_2PI: f64 = 0.398_942_280_401_432_7;
/// √(π/8).
pub const LOGISTIC_SCALE: f64 = 0.626_657_068_657_750_1;
/// Relative safety factor on the erfc approximation (its fractional error is < 1.2e-7).
const ERFC_SAFETY: f64 = 1.0 + 2e-7;

/// Complementary error function (Numerical Recipes `erfcc`, fractional error < 1.2e-7).
pub fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let ans = t
        * (-z * z - 1.265_512_23
            + t * (1.000_023_68
                + t * (0.374_091_96
                    + t * (0.096_784_18
                        + t * (-0.186_288_06
                            + t * (0.278_868_07
                                + t * (-1.135_203_98
                                    + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77)))))))))
            .exp();
    if x >= 0.0 {
        ans
    } else {
        2.0 - ans
    }
}

/// Upper bound of the standard normal tail P(Z > x) = ½ erfc(x/√2).
pub fn normal_tail(x: f64) -> f64 {
    (0.5 * erfc(x / std::f64::consts::SQRT_2) * ERFC_SAFETY).min(1.0)
}

impl RiskBound {
    /// (G(x), G′(x), G″(x)).
    #[inline]
    pub fn eval(self, x: f64) -> (f64, f64, f64) {
        match self {
            RiskBound::Exact => {
                if x >= 0.0 {
                    let phi = INV_SQRT_2PI * (-0.5 * x * x).exp();
                    (normal_tail(x), -phi, x * phi)
                } else {
                    (0.5 * ERFC_SAFETY - INV_SQRT_2PI * x, -INV_SQRT_2PI, 0.0)
                }
            }
            RiskBound::Logistic => {
                let c = LOGISTIC_SCALE;
                if x >= 0.0 {
                    let e = (-x / c).exp();
                    let g = e / (1.0 + e); // = 1/(1 + exp(x/c))
                    let d1 = -g * (1.0 - g) / c;
                    let d2 = g * (1.0 - g) * (1.0 - 2.0 * g) / (c * c);
                    (g, d1, d2)
                } else {
                    (0.5 - 0.25 / c * x, -0.25 / c, 0.0)
                }
            }
            RiskBound::Exponential => {
                if x >= 0.0 {
                    let e = (-x).exp();
                    (e, -e, e)
                } else {
                    (1.0 - x, -1.0, 0.0)
                }
            }
        }
    }

    /// G(x) alone.
    #[inline]
    pub fn value(self, x: f64) -> f64 {
        self.eval(x).0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tail_matches_reference_values() {
        // Φ(−x) reference values (Abramowitz & Stegun table 26.1).
        for (x, p) in
            [(0.0, 0.5), (1.0, 0.158_655_253_9), (2.0, 0.022_750_131_9), (3.0, 0.001_349_898_0), (5.0, 2.866_515_7e-7)]
        {
            let t = normal_tail(x);
            assert!(t >= p && (t - p) / p < 3e-7, "x={x}: {t} vs {p}");
        }
    }

    #[test]
    fn derivatives_match_finite_differences_and_convexity() {
        for b in [RiskBound::Exact, RiskBound::Logistic, RiskBound::Exponential] {
            for x in [-1.0, -0.1, 0.3, 1.0, 2.5, 4.0] {
                let h = 1e-5;
                let (g, d1, d2) = b.eval(x);
                let fd1 = (b.value(x + h) - b.value(x - h)) / (2.0 * h);
                let fd2 = (b.eval(x + h).1 - b.eval(x - h).1) / (2.0 * h);
                assert!((fd1 - d1).abs() < 1e-6, "{b:?} x={x}: {fd1} vs {d1}");
                assert!((fd2 - d2).abs() < 1e-5, "{b:?} x={x}: {fd2} vs {d2}");
                assert!(d2 >= 0.0 && d1 < 0.0 && g > 0.0);
            }
        }
        // The logistic form is conservative: it never lies below the exact tail for x ≥ 0.
        for i in 0..400 {
            let x = i as f64 * 0.02;
            assert!(RiskBound::Logistic.value(x) >= RiskBound::Exact.value(x) * (1.0 - 5e-7), "x={x}");
            assert!(RiskBound::Exponential.value(x) >= RiskBound::Exact.value(x), "x={x}");
        }
    }
}
