//! A path-level risk bound tighter than the paper's Boole sum: Hunter's inequality over a
//! forest of collision events built greedily along the path.
//!
//! The paper (Prob. 2, Eq. 6) bounds the path's collision probability by Σ_j Σ_kr P(A_jkr),
//! A_jkr = "link k at waypoint j touches sensed sphere r". The same sphere near consecutive
//! waypoints is counted once per waypoint and once per link, although these events are nearly
//! the same event: they are driven by the same random sphere centre. Hunter's inequality
//! (Hunter 1976) is valid for any forest T over the events:
//!
//!   P(∪ A_i) ≤ Σ_i P(A_i) − Σ_{(i,p) ∈ T} P(A_i ∩ A_p).
//!
//! Built one waypoint at a time, each new event i attaches to one parent p among the events
//! already in the forest for the same sphere (its own link at the previous waypoint, the
//! other links at the previous waypoint, the links already placed at this waypoint, or, for
//! each link, that link's most likely event of this sphere at any earlier waypoint — so a path
//! that comes back to a sphere is not charged the whole approach again), so the edges always
//! form a forest and waypoint j adds Σ_i [P(A_i) − P(A_i ∩ A_p)] to the bound.
//!
//! The joint law of two events of the same sphere: the sphere centre c ~ N(ĉ, σ²I₃) and each
//! distance linearised in c, d_i(c) ≈ μ_i + n_iᵀ(c − ĉ) with n_i = ∇ₓd_i (by default from the
//! robot's exact link geometry, or from the model's μ: `SafePlanSettings::chain_normals`); the
//! standardised distances are then jointly Gaussian with
//! correlation ρ = n̂_iᵀn̂_p. With margins x_i = (μ_i − r)/σ_i, P(A_i ∩ A_p) =
//! Φ₂(−x_i, −x_p; ρ), computed by Genz's algorithm ([`bvn_upper`]). This is the same kind of
//! Gaussian model as the paper's per-pair one, extended by the correlation its single point
//! distribution implies; pairs without a usable gradient get no parent (counted in full).

use std::collections::HashMap;

use crate::tail::erfc;

/// Standard normal CDF Φ(x).
fn phi_cdf(x: f64) -> f64 {
    0.5 * erfc(-x / std::f64::consts::SQRT_2)
}

/// P(X > h, Y > k) for standard bivariate normal (X, Y) with correlation ρ: Genz's BVNU
/// (A. Genz, "Numerical computation of rectangular bivariate and trivariate normal and t
/// probabilities", Statistics and Computing 14, 2004), Gauss–Legendre in asin ρ for
/// |ρ| < 0.925 and Drezner–Wesolowsky's substitution near |ρ| = 1. Absolute error ~1e-7 here
/// (limited by [`erfc`]).
pub fn bvn_upper(h: f64, k: f64, r: f64) -> f64 {
    const W3: [f64; 3] = [0.171_324_492_379_170_5, 0.360_761_573_048_138_4, 0.467_913_934_572_690_4];
    const X3: [f64; 3] = [0.932_469_514_203_152_2, 0.661_209_386_466_264_7, 0.238_619_186_083_197];
    const W6: [f64; 6] = [
        0.047_175_336_386_511_77,
        0.106_939_325_995_318_3,
        0.160_078_328_543_346_4,
        0.203_167_426_723_065_9,
        0.233_492_536_538_354_7,
        0.249_147_045_813_402_9,
    ];
    const X6: [f64; 6] = [
        0.981_560_634_246_719_1,
        0.904_117_256_370_475,
        0.769_902_674_194_305,
        0.587_317_954_286_617_1,
        0.367_831_498_998_180_2,
        0.125_233_408_511_469_2,
    ];
    const W10: [f64; 10] = [
        0.017_614_007_139_152_12,
        0.040_601_429_800_386_94,
        0.062_672_048_334_109_06,
        0.083_276_741_576_704_75,
        0.101_930_119_817_240_4,
        0.118_194_531_961_518_4,
        0.131_688_638_449_176_6,
        0.142_096_109_318_382_1,
        0.149_172_986_472_603_7,
        0.152_753_387_130_725_9,
    ];
    const X10: [f64; 10] = [
        0.993_128_599_185_094_9,
        0.963_971_927_277_913_8,
        0.912_234_428_251_326,
        0.839_116_971_822_218_8,
        0.746_331_906_460_150_8,
        0.636_053_680_726_515,
        0.510_867_001_950_827_1,
        0.373_706_088_715_419_6,
        0.227_785_851_141_645_1,
        0.076_526_521_133_497_33,
    ];
    if h == f64::INFINITY || k == f64::INFINITY {
        return 0.0;
    }
    if h == f64::NEG_INFINITY {
        return if k == f64::NEG_INFINITY { 1.0 } else { phi_cdf(-k) };
    }
    if k == f64::NEG_INFINITY {
        return phi_cdf(-h);
    }
    let (w, x): (&[f64], &[f64]) = if r.abs() < 0.3 {
        (&W3, &X3)
    } else if r.abs() < 0.75 {
        (&W6, &X6)
    } else {
        (&W10, &X10)
    };
    // Nodes on [0, 2]: 1 − x and 1 + x, each with weight w.
    let nodes = || x.iter().zip(w).flat_map(|(&xi, &wi)| [(1.0 - xi, wi), (1.0 + xi, wi)]);
    let two_pi = 2.0 * std::f64::consts::PI;
    let mut hk = h * k;
    let mut bvn;
    if r.abs() < 0.925 {
        let hs = (h * h + k * k) / 2.0;
        let asr = r.asin() / 2.0;
        bvn = nodes()
            .map(|(xi, wi)| {
                let sn = (asr * xi).sin();
                wi * ((sn * hk - hs) / (1.0 - sn * sn)).exp()
            })
            .sum::<f64>();
        bvn = bvn * asr / two_pi + phi_cdf(-h) * phi_cdf(-k);
    } else {
        let mut k = k;
        if r < 0.0 {
            k = -k;
            hk = -hk;
        }
        bvn = 0.0;
        if r.abs() < 1.0 {
            let as_ = 1.0 - r * r;
            let mut a = as_.sqrt();
            let bs = (h - k) * (h - k);
            let c = (4.0 - hk) / 8.0;
            let d = (12.0 - hk) / 80.0;
            let asr = -(bs / as_ + hk) / 2.0;
            if asr > -100.0 {
                bvn = a * asr.exp() * (1.0 - c * (bs - as_) * (1.0 - d * bs) / 3.0 + c * d * as_ * as_);
            }
            if hk > -100.0 {
                let b = bs.sqrt();
                let sp = two_pi.sqrt() * phi_cdf(-b / a);
                bvn -= (-hk / 2.0).exp() * sp * b * (1.0 - c * bs * (1.0 - d * bs) / 3.0);
            }
            a /= 2.0;
            let mut sum = 0.0;
            for (xi, wi) in nodes() {
                let xs = (a * xi) * (a * xi);
                let asr = -(bs / xs + hk) / 2.0;
                if asr > -100.0 {
                    let sp = 1.0 + c * xs * (1.0 + 5.0 * d * xs);
                    let rs = (1.0 - xs).sqrt();
                    let ep = (-(hk / 2.0) * xs / ((1.0 + rs) * (1.0 + rs))).exp() / rs;
                    sum += wi * asr.exp() * (sp - ep);
                }
            }
            bvn = (a * sum - bvn) / two_pi;
        }
        if r > 0.0 {
            bvn += phi_cdf(-h.max(k));
        } else if h >= k {
            bvn = -bvn;
        } else {
            let l = if h < 0.0 { phi_cdf(k) - phi_cdf(h) } else { phi_cdf(-h) - phi_cdf(-k) };
            bvn = l - bvn;
        }
    }
    bvn.clamp(0.0, 1.0)
}

/// One (link, sphere) collision event at a waypoint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChainEvent {
    /// Sensed-sphere index.
    pub sphere: usize,
    /// Distance-link index (position in the robot's distance links).
    pub link: usize,
    /// Standardised margin x = (μ − r)/σ (the argument of the tail).
    pub x: f64,
    /// The event's probability bound G(x) used in the sum (≥ the Gaussian tail).
    pub p: f64,
    /// Unit gradient of the distance in the sphere centre, if usable.
    pub normal: Option<[f64; 3]>,
}

/// Events less likely than this are counted in full without looking for a parent.
const NEGLIGIBLE_EVENT: f64 = 1e-12;

/// A waypoint's events grouped by sphere, proposed but not yet accepted.
#[derive(Clone, Debug)]
pub struct PendingWaypoint(HashMap<usize, Vec<ChainEvent>>);

/// Relative safety factor applied to every subtracted intersection.
const INTERSECTION_SAFETY: f64 = 1.0 - 1e-6;

/// Accumulates Hunter's bound along a path, one waypoint at a time.
#[derive(Clone, Debug, Default)]
pub struct ChainBound {
    /// The previous waypoint's events, grouped by sphere.
    prev: HashMap<usize, Vec<ChainEvent>>,
    /// Per sphere, for each link that has seen it, the most likely of that link's events at
    /// the waypoints before: a parent for a later event of the same sphere when the path comes
    /// back to it (a waypoint that swings towards a sphere, away and back again would
    /// otherwise be charged the whole swing twice).
    peaks: HashMap<usize, Vec<ChainEvent>>,
    /// Whether `peaks` are parent candidates ([`ChainBound::new`]) or only the previous and
    /// the current waypoint's events ([`ChainBound::previous_only`]).
    use_peaks: bool,
}

/// P(A_a ∩ A_b) from the events' margins and normals (0 without normals), never above the
/// smaller Gaussian tail.
fn intersection(a: &ChainEvent, b: &ChainEvent) -> f64 {
    let (Some(na), Some(nb)) = (a.normal, b.normal) else { return 0.0 };
    let rho = (na[0] * nb[0] + na[1] * nb[1] + na[2] * nb[2]).clamp(-1.0, 1.0);
    let cap = phi_cdf(-a.x).min(phi_cdf(-b.x));
    (bvn_upper(a.x, b.x, rho) * INTERSECTION_SAFETY).min(cap).max(0.0)
}

impl ChainBound {
    /// A bound with no waypoints yet; parents among the previous waypoint's events, this
    /// waypoint's and each link's most likely earlier event of the sphere.
    pub fn new() -> Self {
        Self { use_peaks: true, ..Self::default() }
    }

    /// A bound with no waypoints yet whose parents are only the previous and the current
    /// waypoint's events (looser on paths that come back to a sphere).
    pub fn previous_only() -> Self {
        Self { use_peaks: false, ..Self::default() }
    }

    /// What a waypoint with `events` would add to the path bound (Σ P(A_i) − P(A_i ∩ A_parent)),
    /// without committing it; anything else (e.g. culled tail mass) is added by the caller.
    pub fn increment(&self, events: &[ChainEvent]) -> f64 {
        self.propose(events).0
    }

    /// Adds a waypoint's events to the forest; returns its increment.
    pub fn commit(&mut self, events: &[ChainEvent]) -> f64 {
        let (inc, pending) = self.propose(events);
        self.accept(pending);
        inc
    }

    /// The increment of a waypoint with `events`, and the waypoint ready to [`Self::accept`].
    pub fn propose(&self, events: &[ChainEvent]) -> (f64, PendingWaypoint) {
        let (inc, by_sphere) = self.build(events);
        (inc, PendingWaypoint(by_sphere))
    }

    /// Adds a proposed waypoint to the forest (it becomes the previous waypoint).
    pub fn accept(&mut self, pending: PendingWaypoint) {
        for (s, evs) in pending.0.iter().filter(|_| self.use_peaks) {
            let peaks = self.peaks.entry(*s).or_default();
            for e in evs {
                if e.p < NEGLIGIBLE_EVENT {
                    continue;
                }
                match peaks.iter_mut().find(|p| p.link == e.link) {
                    Some(p) if p.p >= e.p => {}
                    Some(p) => *p = *e,
                    None => peaks.push(*e),
                }
            }
        }
        self.prev = pending.0;
    }

    fn build(&self, events: &[ChainEvent]) -> (f64, HashMap<usize, Vec<ChainEvent>>) {
        let mut by_sphere: HashMap<usize, Vec<ChainEvent>> = HashMap::new();
        for e in events {
            by_sphere.entry(e.sphere).or_default().push(*e);
        }
        let mut total = 0.0;
        // Deterministic order of summation: spheres ascending.
        let mut keys: Vec<usize> = by_sphere.keys().copied().collect();
        keys.sort_unstable();
        for s in keys {
            let evs = by_sphere.get_mut(&s).expect("key from the map");
            evs.sort_by(|a, b| b.p.total_cmp(&a.p).then(a.link.cmp(&b.link)));
            let prev = self.prev.get(&s).map(Vec::as_slice).unwrap_or(&[]);
            let peaks = if self.use_peaks { self.peaks.get(&s).map(Vec::as_slice).unwrap_or(&[]) } else { &[] };
            for i in 0..evs.len() {
                if evs[i].p < NEGLIGIBLE_EVENT {
                    total += evs[i].p; // counted in full: not worth a parent
                    continue;
                }
                let best =
                    prev.iter().chain(peaks).chain(&evs[..i]).map(|p| intersection(&evs[i], p)).fold(0.0, f64::max);
                total += (evs[i].p - best).max(0.0);
            }
        }
        (total, by_sphere)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// P(X > h, Y > k) = ∫_h^∞ φ(x) Φ̄((k − ρx)/√(1 − ρ²)) dx by composite Simpson.
    fn reference(h: f64, k: f64, r: f64) -> f64 {
        let s = (1.0 - r * r).sqrt();
        let (a, b) = (h, h.max(0.0) + 12.0);
        let n = 400_000;
        let dx = (b - a) / n as f64;
        let f = |x: f64| {
            (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt() * 0.5 * erfc((k - r * x) / s / 2f64.sqrt())
        };
        let mut sum = f(a) + f(b);
        for i in 1..n {
            sum += f(a + i as f64 * dx) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        sum * dx / 3.0
    }

    #[test]
    fn bivariate_normal_matches_numerical_integration() {
        for &r in &[-0.95, -0.6, -0.2, 0.0, 0.25, 0.5, 0.8, 0.93, 0.99, 0.999] {
            for &h in &[-1.5, 0.0, 0.7, 2.0, 3.5] {
                for &k in &[-0.5, 0.0, 1.0, 2.2, 4.0] {
                    let got = bvn_upper(h, k, r);
                    let want = reference(h, k, r);
                    assert!((got - want).abs() < 2e-7 + 1e-5 * want, "h={h} k={k} r={r}: {got} vs {want}");
                }
            }
        }
        // Limits: independence and ρ → 1.
        assert!((bvn_upper(1.0, 2.0, 0.0) - phi_cdf(-1.0) * phi_cdf(-2.0)).abs() < 1e-9);
        assert!((bvn_upper(1.0, 2.0, 1.0) - phi_cdf(-2.0)).abs() < 1e-9);
    }

    /// Events "the sphere centre c ~ N(0, I₃) crosses a plane": A_i = {n_iᵀc < −x_i}. The
    /// chain bound must cover the true union probability (Monte-Carlo, an independent
    /// reference) and be far below Boole's sum when the planes are nearly parallel.
    #[test]
    fn chain_bound_covers_the_union_and_beats_boole() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        // Sphere 0 seen by two links along 12 waypoints, normals turning slowly; sphere 1
        // once, independent.
        let mut waypoints: Vec<Vec<ChainEvent>> = Vec::new();
        for j in 0..12 {
            let t = j as f64 * 0.08;
            let x0 = 2.0 + 0.1 * (j as f64 - 6.0).abs();
            let n0 = [t.cos(), t.sin(), 0.0];
            let n1 = [(t + 0.5).cos(), 0.0, (t + 0.5).sin()];
            let mut evs = vec![
                ChainEvent { sphere: 0, link: 0, x: x0, p: phi_cdf(-x0), normal: Some(n0) },
                ChainEvent { sphere: 0, link: 1, x: x0 + 0.4, p: phi_cdf(-x0 - 0.4), normal: Some(n1) },
            ];
            if j == 5 {
                evs.push(ChainEvent { sphere: 1, link: 0, x: 2.5, p: phi_cdf(-2.5), normal: Some([0.0, 0.0, 1.0]) });
            }
            waypoints.push(evs);
        }
        let mut chain = ChainBound::new();
        let mut bound = 0.0;
        let mut boole = 0.0;
        for evs in &waypoints {
            let preview = chain.increment(evs);
            let inc = chain.commit(evs);
            assert_eq!(preview, inc);
            bound += inc;
            boole += evs.iter().map(|e| e.p).sum::<f64>();
        }
        let samples = 400_000;
        let mut hits = 0usize;
        for _ in 0..samples {
            let c0: [f64; 3] = std::array::from_fn(|_| standard_normal(&mut rng));
            let c1: [f64; 3] = std::array::from_fn(|_| standard_normal(&mut rng));
            let hit = waypoints.iter().flatten().any(|e| {
                let c = if e.sphere == 0 { &c0 } else { &c1 };
                let n = e.normal.unwrap();
                n[0] * c[0] + n[1] * c[1] + n[2] * c[2] < -e.x
            });
            hits += hit as usize;
        }
        let p = hits as f64 / samples as f64;
        let se = (p * (1.0 - p) / samples as f64).sqrt();
        eprintln!("union (MC) {p:.5} ± {se:.5}, chain bound {bound:.5}, Boole {boole:.5}");
        assert!(bound >= p - 4.0 * se, "chain bound {bound} below the union probability {p} ± {se}");
        assert!(bound < 0.5 * boole, "chain {bound} vs Boole {boole}");
        assert!(bound < 1.6 * p, "chain {bound} should be close to the union {p}");
    }

    /// A path that swings towards a sphere, away and back, five times, with the same normal each
    /// time it is near: the swings are one event repeated, so the union is about the tail of
    /// the nearest approach. The bound must cover the union (Monte-Carlo) and, with the
    /// earlier peaks as parents, stay close to it — charged only by the previous waypoint, it
    /// would count every swing again (≈ 5× the union).
    #[test]
    fn chain_bound_returns_to_a_sphere_without_paying_twice() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut waypoints: Vec<Vec<ChainEvent>> = Vec::new();
        for j in 0..20 {
            // Near (x = 2) at even waypoints, far (x = 6) at odd ones; the far side faces
            // another way.
            let (x, n) = if j % 2 == 0 { (2.0, [1.0, 0.0, 0.0]) } else { (6.0, [0.0, 1.0, 0.0]) };
            waypoints.push(vec![ChainEvent { sphere: 0, link: 0, x, p: phi_cdf(-x), normal: Some(n) }]);
        }
        let mut chain = ChainBound::new();
        let bound: f64 = waypoints.iter().map(|e| chain.commit(e)).sum();
        let samples = 400_000;
        let mut hits = 0usize;
        for _ in 0..samples {
            let c: [f64; 3] = std::array::from_fn(|_| standard_normal(&mut rng));
            let hit = waypoints.iter().flatten().any(|e| {
                let n = e.normal.unwrap();
                n[0] * c[0] + n[1] * c[1] + n[2] * c[2] < -e.x
            });
            hits += hit as usize;
        }
        let p = hits as f64 / samples as f64;
        let se = (p * (1.0 - p) / samples as f64).sqrt();
        assert!(bound >= p - 4.0 * se, "chain bound {bound} below the union probability {p} ± {se}");
        assert!(bound < 1.2 * p, "chain {bound} should be close to the union {p}");
        let mut old = ChainBound::previous_only();
        let loose: f64 = waypoints.iter().map(|e| old.commit(e)).sum();
        assert!(loose > 5.0 * p, "previous-only parents pay every swing: {loose} vs union {p}");
    }

    fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
        // Box–Muller.
        let u: f64 = rng.gen_range(f64::EPSILON..1.0);
        let v: f64 = rng.gen();
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}
