//! End-to-end on a tiny dataset: training lowers the loss and the μ error, the saved model
//! reloads bit-exactly, inference's ∂μ/∂q matches finite differences of inference itself
//! through the encoding, the per-pair reverse-mode ∂μ/∂q matches the forward-mode Jacobian,
//! and mismatched robots / corrupt files are rejected.

use ssdf_model::{Dataset, DatasetSettings, DistanceEval, DistanceModel, NeuralSdf, TrainSettings, Trainer};
use ssdf_robot::RobotModel;

fn tiny_dataset() -> Dataset {
    let s =
        DatasetSettings { n_configs: 40, n_random: 60, n_near_per_link: 3, n_inside_per_link: 3, ..Default::default() };
    Dataset::generate(&RobotModel::fetch(), &s, &|_| {}).unwrap()
}

#[test]
fn training_reduces_loss_and_model_round_trips() {
    let ds = tiny_dataset();
    let dir = std::env::temp_dir().join(format!("ssdf-model-it-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let settings = TrainSettings { epochs: 20, learning_rate: 1e-3, batch_size: 128, ..Default::default() };
    let mut t = Trainer::new(&ds, &dir.join("d.ssdfd"), settings).unwrap();
    let (loss0, mae0, _) = t.evaluate(&ds);
    for _ in 0..20 {
        t.run_epoch(&ds, &|_, _, _| {});
    }
    let (loss1, mae1, _) = t.evaluate(&ds);
    assert!(loss1 < loss0 - 1.0, "validation loss {loss0} -> {loss1}");
    assert!(mae1 < 0.6 * mae0, "validation |μ−d| {mae0} -> {mae1}");
    t.save(&dir).unwrap();

    // Resume continues from the saved state.
    let mut r = Trainer::resume(&dir, &ds, Some(21)).unwrap();
    assert_eq!(r.epochs_done(), 20);
    r.run_epoch(&ds, &|_, _, _| {});
    assert_eq!(r.epochs_done(), 21);

    let model = NeuralSdf::load(&dir).unwrap();
    model.check_robot(&RobotModel::fetch()).unwrap();
    for (a, b) in model.paper_net().unwrap().layers().iter().zip(t.net.layers()) {
        assert_eq!(a.weight, b.weight);
    }
    // A different planning group is a different robot for the model.
    let other = RobotModel::fetch().with_group(&["shoulder_pan_joint", "shoulder_lift_joint"]).unwrap();
    assert!(model.check_robot(&other).unwrap_err().to_string().contains("trained for robot"));

    // ∂μ/∂q against central differences of μ (f32 network: h = 1e-3, tolerance 2e-3 m/rad).
    let q = [0.1, 1.32, 1.4, -0.2, 1.72, 0.0, 1.66, 0.0];
    let pts = [[0.6, 0.1, 0.8], [0.2, -0.3, 1.1], [0.05, -0.13, 0.84]];
    let mut e = DistanceEval::default();
    model.eval_points(&q, &pts, &mut e).unwrap();
    for i in 0..8 {
        let (mut ep, mut em) = (DistanceEval::default(), DistanceEval::default());
        let mut qp = q;
        qp[i] += 1e-3;
        let mut qm = q;
        qm[i] -= 1e-3;
        model.eval_points(&qp, &pts, &mut ep).unwrap();
        model.eval_points(&qm, &pts, &mut em).unwrap();
        for r in 0..pts.len() {
            for k in 0..11 {
                let fd = (ep.mean(r, k) - em.mean(r, k)) / 2e-3;
                let an = e.dmean_dq(r, k)[i];
                assert!((fd - an).abs() < 2e-3 + 0.02 * fd.abs(), "row {r} link {k} q{i}: fd {fd} an {an}");
            }
        }
    }
    // Many configurations × one point agrees with one configuration × many points.
    let mut e2 = DistanceEval::default();
    model.eval_configs(&[q, q].concat(), pts[1], &mut e2).unwrap();
    assert!((e2.mean(1, 4) - e.mean(1, 4)).abs() < 1e-6);
    assert!(model.eval_points(&q[..7], &pts, &mut e2).is_err());

    // Bound to the robot, the continuous joints (upperarm roll, forearm roll, wrist roll) are
    // 2π-periodic inputs, as the geometry is: q and q ± 2π give the same μ, σ and ∂μ/∂q.
    let fetch = RobotModel::fetch();
    let continuous: Vec<usize> = fetch
        .group()
        .iter()
        .enumerate()
        .filter(|(_, &j)| fetch.joints()[j].kind == ssdf_robot::JointKind::Continuous)
        .map(|(i, _)| i)
        .collect();
    assert_eq!(continuous, vec![3, 5, 7], "Fetch's continuous joints in arm_with_torso");
    let bound = NeuralSdf::load(&dir).unwrap().for_robot(&fetch).unwrap();
    let mut wound = q;
    wound[3] -= std::f64::consts::TAU;
    wound[7] += 2.0 * std::f64::consts::TAU;
    let (mut a, mut b) = (DistanceEval::default(), DistanceEval::default());
    bound.eval_points(&q, &pts, &mut a).unwrap();
    bound.eval_points(&wound, &pts, &mut b).unwrap();
    for i in 0..a.mean.len() {
        assert!((a.mean[i] - b.mean[i]).abs() < 1e-5 && (a.std[i] - b.std[i]).abs() < 1e-5, "output {i}");
    }
    for i in 0..a.dmean_dq.len() {
        assert!((a.dmean_dq[i] - b.dmean_dq[i]).abs() < 1e-4, "jacobian {i}");
    }
    // The unbound model takes raw values (different outputs far outside the training range).
    model.eval_points(&wound, &pts, &mut b).unwrap();
    assert!((0..a.mean.len()).any(|i| (a.mean[i] - b.mean[i]).abs() > 1e-4));

    // Per-pair ∂μ/∂q (reverse mode) against the forward-mode Jacobian, over more points than
    // one chunk (128), pairs out of order and repeated, at a wound configuration (wrapping
    // applies to both); μ and σ as from `eval_points`.
    let many: Vec<[f64; 3]> = (0..300)
        .map(|i| {
            let t = i as f64 * 0.37;
            [0.3 + 0.4 * t.sin(), -0.5 + 0.003 * i as f64, 0.5 + 0.4 * (1.3 * t).cos()]
        })
        .collect();
    let pairs: Vec<(usize, usize)> =
        (0..120).map(|i| ((i * 37 + 11) % many.len(), (i * 5) % 11)).chain([(299, 10), (0, 0), (0, 0)]).collect();
    let (mut full, mut at_pairs) = (DistanceEval::default(), DistanceEval::default());
    let mut g = ssdf_model::PairGradients::default();
    bound.eval_points(&wound, &many, &mut full).unwrap();
    bound.eval_pair_jacobians(&wound, &many, &pairs, &mut at_pairs, &mut g).unwrap();
    assert_eq!(g.dmean_dq.len(), pairs.len() * 8);
    for r in 0..many.len() {
        for k in 0..11 {
            assert!((full.mean(r, k) - at_pairs.mean(r, k)).abs() < 1e-5, "μ row {r} link {k}");
            assert!((full.std(r, k) - at_pairs.std(r, k)).abs() < 1e-5, "σ row {r} link {k}");
        }
    }
    // Independent of how a batch is split into per-core chunks: every row of the 300-point
    // batch equals the same point evaluated alone (one row, one chunk).
    let mut one = DistanceEval::default();
    for r in (0..many.len()).step_by(7).chain([many.len() - 1]) {
        bound.eval_points(&wound, &many[r..r + 1], &mut one).unwrap();
        for k in 0..11 {
            assert!((full.mean(r, k) - one.mean(0, k)).abs() < 1e-5, "batched μ row {r} link {k}");
            assert!((full.std(r, k) - one.std(0, k)).abs() < 1e-5, "batched σ row {r} link {k}");
            for i in 0..8 {
                assert!((full.dmean_dq(r, k)[i] - one.dmean_dq(0, k)[i]).abs() < 1e-4, "batched ∂μ/∂q row {r}");
            }
        }
    }
    for (p, &(r, k)) in pairs.iter().enumerate() {
        for i in 0..8 {
            let (fwd, rev) = (full.dmean_dq(r, k)[i], g.dq(p)[i]);
            assert!((fwd - rev).abs() < 1e-4 * (1.0 + fwd.abs()), "pair {p} q{i}: forward {fwd} reverse {rev}");
        }
    }
    // ∂μ/∂x of each pair (the planner's rigid-body step gradient uses it) against differences
    // of μ in the point (±0.2 mm; f32 network, so a loose tolerance). A ReLU kink within h
    // bends one side: the central, forward or backward difference must match.
    assert_eq!(g.dmean_dx.len(), pairs.len() * 3);
    let h = 2e-4;
    let mu_at = |x: [f64; 3], k: usize| {
        let mut e = DistanceEval::default();
        bound.eval_points_no_jacobian(&wound, &[x], &mut e).unwrap();
        e.mean(0, k)
    };
    for (p, &(r, k)) in pairs.iter().enumerate().step_by(3) {
        let mu0 = mu_at(many[r], k);
        for a in 0..3 {
            let (mut plus, mut minus) = (many[r], many[r]);
            plus[a] += h;
            minus[a] -= h;
            let (mp, mm) = (mu_at(plus, k), mu_at(minus, k));
            let diffs = [(mp - mm) / (2.0 * h), (mp - mu0) / h, (mu0 - mm) / h];
            let rev = g.dmean_dx[3 * p + a];
            assert!(
                diffs.iter().any(|fd| (fd - rev).abs() < 1e-2 * (1.0 + fd.abs())),
                "pair {p} x{a}: differences {diffs:?}, reverse {rev}"
            );
        }
    }
    // Screening and gradients in one call: the pairs are chosen from the call's own μ (the
    // nearest link of every third point, and every link of the first point), and their
    // gradients must be the forward-mode Jacobian's; the same through the trait's default
    // (which evaluates the chosen points a second time), here by a wrapper that keeps only the
    // required methods.
    struct Plain<'a>(&'a NeuralSdf);
    impl ssdf_model::DistanceModel for Plain<'_> {
        fn link_names(&self) -> &[String] {
            self.0.link_names()
        }
        fn dof(&self) -> usize {
            self.0.dof()
        }
        fn eval_points(
            &self,
            q: &[f64],
            points: &[[f64; 3]],
            out: &mut DistanceEval,
        ) -> Result<(), ssdf_model::ModelError> {
            self.0.eval_points(q, points, out)
        }
    }
    let choose = |e: &DistanceEval| -> Vec<(usize, usize)> {
        let mut chosen: Vec<(usize, usize)> = (0..e.rows)
            .step_by(3)
            .map(|r| (r, (0..11).min_by(|&a, &b| e.mean(r, a).total_cmp(&e.mean(r, b))).unwrap()))
            .collect();
        chosen.extend((0..11).map(|k| (0, k)));
        chosen
    };
    for model in [&bound as &dyn ssdf_model::DistanceModel, &Plain(&bound)] {
        let (mut screened, mut g2) = (DistanceEval::default(), ssdf_model::PairGradients::default());
        let mut chosen = Vec::new();
        model
            .eval_points_select_pairs(
                &wound,
                &many,
                &mut |e| {
                    chosen = choose(e);
                    chosen.clone()
                },
                &mut screened,
                &mut g2,
            )
            .unwrap();
        assert_eq!(chosen, choose(&full), "the selection sees the call's own μ");
        assert_eq!(g2.dmean_dq.len(), chosen.len() * 8);
        for r in 0..many.len() {
            for k in 0..11 {
                assert!((full.mean(r, k) - screened.mean(r, k)).abs() < 1e-5, "screened μ row {r} link {k}");
            }
        }
        for (p, &(r, k)) in chosen.iter().enumerate() {
            for i in 0..8 {
                let (fwd, rev) = (full.dmean_dq(r, k)[i], g2.dq(p)[i]);
                assert!((fwd - rev).abs() < 1e-4 * (1.0 + fwd.abs()), "chosen pair {p} q{i}: {fwd} vs {rev}");
            }
        }
        let bad = model.eval_points_select_pairs(&wound, &many, &mut |_| vec![(300, 0)], &mut screened, &mut g2);
        assert!(bad.unwrap_err().to_string().contains("point 300"));
    }
    let err = bound.eval_pair_jacobians(&wound, &many, &[(300, 0)], &mut at_pairs, &mut g).unwrap_err();
    assert!(err.to_string().contains("point 300"), "{err}");
    assert!(bound.eval_pair_jacobians(&wound, &many, &[(0, 11)], &mut at_pairs, &mut g).is_err());

    // Corrupt weights are rejected with the file named.
    let w = dir.join("model.safetensors");
    let bytes = std::fs::read(&w).unwrap();
    std::fs::write(&w, &bytes[..100]).unwrap();
    let err = NeuralSdf::load(&dir).unwrap_err().to_string();
    assert!(err.contains("model.safetensors"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
