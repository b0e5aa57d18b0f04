//! Unit tests of `train.rs`.
use super::*;

/// The paper's weights: 1 for every term.
fn plain() -> TermWeights {
    TermWeights { link: vec![1.0], far: None }
}

/// The analytic gradients of the loss against central finite differences in μ and σ.
#[test]
fn elbo_gradients_match_finite_differences() {
    let (m, v) = ([0.13f32], [0.00039f32]);
    for (mu, s) in [(0.1f32, 0.02f32), (0.2, 0.05), (-0.05, 0.01)] {
        let f = |mu: f32, s: f32| {
            let (mut a, mut b) = ([0.0], [0.0]);
            elbo_terms(&[mu], &[s], &m, &v, &[0.1], &plain(), 0.02, 0.0, 1.0, &mut a, &mut b, 1.0)
        };
        let (mut dm, mut ds) = ([0.0], [0.0]);
        elbo_terms(&[mu], &[s], &m, &v, &[0.1], &plain(), 0.02, 0.0, 1.0, &mut dm, &mut ds, 1.0);
        let h = 1e-4;
        let fd_m = (f(mu + h, s) - f(mu - h, s)) / (2.0 * h as f64);
        let fd_s = (f(mu, s + h) - f(mu, s - h)) / (2.0 * h as f64);
        assert!((fd_m - dm[0] as f64).abs() < 1e-2 * (1.0 + fd_m.abs()), "{fd_m} {}", dm[0]);
        assert!((fd_s - ds[0] as f64).abs() < 1e-2 * (1.0 + fd_s.abs()), "{fd_s} {}", ds[0]);
    }
}

/// Per-link loss weights: the weighted loss of two links against the paper's formula
/// written out here (NLL + w·KL per element, element i belonging to link i mod K), and its
/// gradients against central finite differences of that weighted loss.
#[test]
fn link_weights_scale_their_links_terms() {
    let (mean, std, m, v) = (
        [0.10f32, 0.20, 0.05, -0.02],
        [0.02f32, 0.03, 0.025, 0.02],
        [0.12f32, 0.18, 0.06, 0.0],
        [4e-4f32, 3e-4, 5e-4, 4e-4],
    );
    let (lw, w) = ([3.0f32, 0.5], 0.02f32);
    let d = [0.11f32, 0.19, 0.05, 0.0];
    let tw = TermWeights { link: lw.to_vec(), far: None };
    let formula = |mu: f32, s: f32, m: f32, v: f32| {
        let nll = (s as f64).ln()
            + (((m - mu) as f64).powi(2) + v as f64) / (2.0 * (s as f64).powi(2))
            + 0.5 * (2.0 * std::f64::consts::PI).ln();
        let kl = (1.0 / s as f64).ln() + ((s as f64).powi(2) + (mu as f64).powi(2)) / 2.0 - 0.5;
        nll + w as f64 * kl
    };
    let expected: f64 = (0..4).map(|i| lw[i % 2] as f64 * formula(mean[i], std[i], m[i], v[i])).sum();
    let (mut dm, mut ds) = ([0.0f32; 4], [0.0f32; 4]);
    let got = elbo_terms(&mean, &std, &m, &v, &d, &tw, w, 0.0, 1.0, &mut dm, &mut ds, 1.0);
    assert!((got - expected).abs() < 1e-4 * expected.abs(), "{got} vs {expected}");
    let h = 1e-4f32;
    for i in 0..4 {
        let f = |mu: f32, s: f32| {
            let (mut a, mut b) = ([0.0f32; 4], [0.0f32; 4]);
            let (mut mean, mut std) = (mean, std);
            (mean[i], std[i]) = (mu, s);
            elbo_terms(&mean, &std, &m, &v, &d, &tw, w, 0.0, 1.0, &mut a, &mut b, 1.0)
        };
        let fd_m = (f(mean[i] + h, std[i]) - f(mean[i] - h, std[i])) / (2.0 * h as f64);
        let fd_s = (f(mean[i], std[i] + h) - f(mean[i], std[i] - h)) / (2.0 * h as f64);
        assert!((fd_m - dm[i] as f64).abs() < 1e-2 * (1.0 + fd_m.abs()), "μ {i}: {fd_m} {}", dm[i]);
        assert!((fd_s - ds[i] as f64).abs() < 1e-2 * (1.0 + fd_s.abs()), "σ {i}: {fd_s} {}", ds[i]);
    }
}

/// The far-field weight: a term whose true |d| is above the threshold counts `weight`
/// times, on either side of the surface, and the link weights multiply it; checked against
/// the unweighted loss of each element alone (the sum of the parts, weighted by hand) and
/// its gradients against the unweighted element's gradients times the same weight.
#[test]
fn far_weight_scales_far_terms_only() {
    let (mean, std, m, v) = ([0.30f32, 0.05, -0.25, 0.19], [0.02f32; 4], [0.31f32, 0.06, -0.24, 0.21], [4e-4f32; 4]);
    let d = [0.31f32, 0.06, -0.24, 0.2];
    let tw = TermWeights { link: vec![2.0, 1.0], far: Some(FarLoss { distance_m: 0.2, weight: 0.1 }) };
    // Element 0: link 0, far → 2 × 0.1; 1: link 1, near → 1; 2: link 0, far inside → 0.2;
    // 3: link 1, |d| = 0.2 is not above the threshold → 1.
    let expected_w = [0.2f64, 1.0, 0.2, 1.0];
    let (mut dm, mut ds) = ([0.0f32; 4], [0.0f32; 4]);
    let got = elbo_terms(&mean, &std, &m, &v, &d, &tw, 0.02, 0.0, 1.0, &mut dm, &mut ds, 1.0);
    let mut want = 0.0;
    for i in 0..4 {
        let (mut a, mut b) = ([0.0f32], [0.0f32]);
        let alone =
            elbo_terms(&[mean[i]], &[std[i]], &[m[i]], &[v[i]], &[d[i]], &plain(), 0.02, 0.0, 1.0, &mut a, &mut b, 1.0);
        want += expected_w[i] * alone;
        assert!((dm[i] as f64 - expected_w[i] * a[0] as f64).abs() < 1e-4 * (1.0 + (a[0] as f64).abs()), "μ {i}");
        assert!((ds[i] as f64 - expected_w[i] * b[0] as f64).abs() < 1e-4 * (1.0 + (b[0] as f64).abs()), "σ {i}");
    }
    assert!((got - want).abs() < 1e-5 * want.abs().max(1.0), "{got} vs {want}");
    let bad =
        |f: FarLoss| TrainSettings { far_loss: Some(f), ..Default::default() }.validate().err().unwrap().to_string();
    assert!(bad(FarLoss { distance_m: 0.0, weight: 0.5 }).contains("far distance"));
    assert!(bad(FarLoss { distance_m: 0.2, weight: f32::NAN }).contains("far weight"));
}

/// A small dataset of the built-in Fetch: `configs` configurations, `random` uniform points
/// each, `per_link` near and inside points per link.
fn tiny_dataset(configs: usize, random: usize, per_link: usize) -> Dataset {
    let robot = ssdf_robot::RobotModel::fetch();
    let s = DatasetSettings {
        n_configs: configs,
        n_random: random,
        n_near_per_link: per_link,
        n_inside_per_link: per_link,
        ..Default::default()
    };
    Dataset::generate(&robot, &s, &|_| {}).unwrap()
}

/// `link_loss_weights` names are checked against the dataset's links, and values must be
/// positive; a known link gets its weight, the others 1.
#[test]
fn link_weights_are_checked_and_placed() {
    let ds = tiny_dataset(4, 10, 1);
    let with = |pairs: &[(&str, f32)]| TrainSettings {
        link_loss_weights: pairs.iter().map(|(n, w)| (n.to_string(), *w)).collect(),
        ..Default::default()
    };
    let e = Trainer::new(&ds, Path::new("d.ssdfd"), with(&[("nope_link", 2.0)])).err().unwrap().to_string();
    assert!(e.contains("nope_link") && e.contains("gripper_link"), "{e}");
    let e = Trainer::new(&ds, Path::new("d.ssdfd"), with(&[("gripper_link", 0.0)])).err().unwrap().to_string();
    assert!(e.contains("gripper_link") && e.contains("positive"), "{e}");
    let t = Trainer::new(&ds, Path::new("d.ssdfd"), with(&[("gripper_link", 4.0)])).unwrap();
    let k = ds.header.link_names.iter().position(|n| n == "gripper_link").unwrap();
    for (i, &w) in t.weights.link.iter().enumerate() {
        assert_eq!(w, if i == k { 4.0 } else { 1.0 });
    }
}

#[test]
fn cosine_schedule_endpoints() {
    let s = TrainSettings {
        epochs: 11,
        learning_rate: 1e-3,
        final_learning_rate: 1e-5,
        schedule: LrSchedule::Cosine,
        ..Default::default()
    };
    assert!((s.learning_rate_at(1) - 1e-3).abs() < 1e-9);
    assert!((s.learning_rate_at(6) - (1e-5 + 0.5 * (1e-3 - 1e-5))).abs() < 1e-8);
    assert!((s.learning_rate_at(11) - 1e-5).abs() < 1e-9);
    let c = TrainSettings::default();
    assert_eq!(c.learning_rate_at(7), 1e-4);
}

/// The optimum of the per-point loss is μ ≈ m and σ² ≈ v (up to the prior's small pull).
#[test]
fn elbo_optimum_is_the_sample_statistics() {
    let (m, v) = (0.3f32, 0.0004f32);
    let (mut mu, mut s) = (0.0f32, 0.1f32);
    for _ in 0..200_000 {
        let (mut dm, mut ds) = ([0.0], [0.0]);
        elbo_terms(&[mu], &[s], &[m], &[v], &[0.3], &plain(), 0.02, 0.0, 1.0, &mut dm, &mut ds, 1.0);
        mu -= 1e-5 * dm[0];
        s = (s - 1e-6 * ds[0]).max(1e-3);
    }
    assert!((mu - m).abs() < 1e-4, "{mu}");
    assert!((s - v.sqrt()).abs() / v.sqrt() < 0.02, "{s}");
}

/// The data-parallel gradient (micro-batches summed) against one single-threaded pass
/// over the whole batch, the plain definition of the batch gradient.
#[test]
fn micro_batch_gradients_equal_one_pass() {
    let ds = tiny_dataset(10, 60, 3);
    let t = Trainer::new(&ds, Path::new("d.ssdfd"), TrainSettings::default()).unwrap();
    let batch: Vec<u32> = t.train_rows.iter().copied().take(700).collect();
    assert_eq!(batch.len(), 700);
    // Reference: one pass, one thread.
    let (mut input, mut m, mut v, mut d) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut cache = Cache::default();
    t.fill_batch(&ds, &batch, &mut input, &mut m, &mut v, &mut d);
    t.net.forward(&input, batch.len(), &mut cache, 1);
    let (mut dm, mut dsd) = (Vec::new(), Vec::new());
    let want_loss = t.batch_loss(&cache, &m, &v, &d, &mut dm, &mut dsd, 1.0 / 700.0);
    let mut want = t.net.zero_grads();
    t.net.backward(&cache, &dm, &dsd, &mut want, 1);
    for n_workers in [1usize, 3, 4] {
        let mut workers: Vec<Worker> = (0..n_workers).map(|_| Worker::new(&t.net)).collect();
        let loss = t.batch_gradients(&ds, &batch, &mut workers, 1);
        assert!((loss - want_loss).abs() < 1e-6 * want_loss.abs().max(1.0), "{loss} vs {want_loss}");
        for (li, ((gw, gb), (ww, wb))) in workers[0].grads.layers.iter().zip(&want.layers).enumerate() {
            for (got, want) in [(gw, ww), (gb, wb)] {
                let scale = want.iter().fold(0.0f32, |a, b| a.max(b.abs()));
                assert!(scale > 0.0, "layer {li}: zero gradient");
                for (g, w) in got.iter().zip(want) {
                    assert!((g - w).abs() <= 1e-4 * scale, "{n_workers} workers, layer {li}: {g} vs {w}");
                }
            }
        }
    }
}
